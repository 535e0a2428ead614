"""The thesis network (docs/model.md, The VAE): a pre-activation bottleneck ResNet with PositionalNorm.

5.33 M encoder + 4.10 M decoder parameters for L = 6; about 30 ms per agent step on this CPU.
"""

from __future__ import annotations

import torch
from torch import nn

from .config import VAEConfig, register_decoder, register_encoder


class PositionalNorm(nn.LayerNorm):
    """LayerNorm over the channel dimension at every spatial location: (B, C, H, W) -> (B, C, H, W)."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return super().forward(x.permute(0, 2, 3, 1)).permute(0, 3, 1, 2)


def _pre(c: int) -> list[nn.Module]:
    return [PositionalNorm(c), nn.ReLU()]


class ResBlock(nn.Module):
    """Pre-activation bottleneck residual block (h = c_in / 2); scale in {"same", "down", "up"}."""

    def __init__(self, c_in: int, c_out: int, scale: str = "same"):
        super().__init__()
        h = c_in // 2
        mid = {
            "same": nn.Conv2d(h, h, 3, padding="same"),
            "down": nn.Conv2d(h, h, 3, stride=2, padding=1),
            "up": nn.ConvTranspose2d(h, h, 4, stride=2, padding=1),
        }[scale]
        self.main = nn.Sequential(*_pre(c_in), nn.Conv2d(c_in, h, 1), *_pre(h), mid, *_pre(h), nn.Conv2d(h, c_out, 1))
        if c_in == c_out and scale == "same":
            self.skip = nn.Identity()
        elif scale == "up":
            self.skip = nn.Sequential(*_pre(c_in), nn.Conv2d(c_in, c_out, 1), nn.Upsample(scale_factor=2))
        else:
            self.skip = nn.Sequential(*_pre(c_in), nn.Conv2d(c_in, c_out, 1, stride=2 if scale == "down" else 1))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.main(x) + self.skip(x)


def _group(c_in: int, c_out: int, scale: str, n_same: int) -> nn.Sequential:
    return nn.Sequential(ResBlock(c_in, c_out, scale), *[ResBlock(c_out, c_out) for _ in range(n_same)])


@register_encoder("resnet")
def resnet_encoder(cfg: VAEConfig) -> nn.Sequential:
    """Thesis encoder (table 4.2): (B, 3, 32, 32) -> (B, 2L) = [mu | logvar]."""
    return nn.Sequential(
        nn.Conv2d(3, 32, 3, padding="same"),
        _group(32, 64, "down", 4),
        _group(64, 128, "down", 4),
        _group(128, 256, "down", 4),
        _group(256, 512, "down", 4),
        *_pre(512),
        nn.AdaptiveAvgPool2d(1),
        nn.Flatten(),
        nn.Linear(512, 512),
        nn.ReLU(),
        nn.Linear(512, 2 * cfg.latent_dim),
    )


@register_decoder("resnet")
def resnet_decoder(cfg: VAEConfig) -> nn.Sequential:
    """Thesis decoder (table 4.3): (B, L) -> (B, 3, 32, 32), raw Gaussian mean (no output activation)."""
    return nn.Sequential(
        nn.Linear(cfg.latent_dim, 512),
        nn.ReLU(),
        nn.Linear(512, 2048),
        nn.Unflatten(1, (512, 2, 2)),
        _group(512, 256, "up", 4),
        _group(256, 128, "up", 5),
        _group(128, 64, "up", 5),
        _group(64, 32, "up", 5),
        *_pre(32),
        nn.Conv2d(32, 3, 3, padding="same"),
    )
