"""The VAE module (an encoder and a decoder from the registry) and what the rest of the package does with it:
the decoder's vector-Jacobian product (the agent's visual update) and the encoder means of a frame set."""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

from . import compact, thesis  # noqa: F401  (importing them registers their networks)
from .config import DECODERS, ENCODERS, VAEConfig


class VAE(nn.Module):
    """Encoder q(z | x) = N(mu, diag(exp(logvar))) and decoder p(x | z) = N(decoder(z), I).

    The encoder returns (mu, logvar), the log-variance: the sampling standard deviation is exp(logvar / 2)
    and the KL uses exp(logvar) as the variance.
    """

    def __init__(self, config: VAEConfig | None = None):
        """config: the networks and sizes (default: VAEConfig(), the compact networks)."""
        super().__init__()
        config = VAEConfig() if config is None else config
        self.config = config
        self.latent_dim = config.latent_dim
        self.encoder = ENCODERS[config.encoder](config)
        self.decoder = DECODERS[config.decoder](config)

    def encode(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Images (N, 3, H, W) float in [0, 1] -> (mu, logvar), each (N, L), latent units (log-variance)."""
        mu, logvar = self.encoder(x).chunk(2, dim=1)
        return mu, logvar

    def decode(self, z: torch.Tensor) -> torch.Tensor:
        """Latents (N, L) -> predicted images (N, 3, H, W), the raw Gaussian mean (not clipped to [0, 1])."""
        return self.decoder(z)

    def forward(
        self, x: torch.Tensor, eps: torch.Tensor | None = None
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(reconstruction (N, 3, H, W) of a sample z = mu + exp(logvar / 2) eps, mu, logvar)."""
        mu, logvar = self.encode(x)
        if eps is None:
            eps = torch.randn_like(mu)
        z = mu + torch.exp(0.5 * logvar) * eps
        return self.decode(z), mu, logvar

    def n_params(self) -> dict[str, int]:
        """Parameter counts {"encoder", "decoder", "total"}."""
        enc = sum(p.numel() for p in self.encoder.parameters())
        dec = sum(p.numel() for p in self.decoder.parameters())
        return {"encoder": enc, "decoder": dec, "total": enc + dec}


def decoder_vjp(
    decoder: nn.Module, z: torch.Tensor, image: torch.Tensor, chunk: int = 32
) -> tuple[torch.Tensor, torch.Tensor]:
    """Prediction and the visual prediction-error gradient for a batch (thesis Eq. 3.7, `vae.get_grad`).

    z: (B, L) latents; image: (B, C, H, W) sensed images in [0, 1].
    Returns (P_v, g): P_v = decoder(z) (B, C, H, W) and g = J_D(z)^T (image - P_v) (B, L), a
    vector-Jacobian product (no Jacobian is formed), summed over all C*H*W outputs.
    Batches run `chunk` rows at a time: the full-resolution activations of 32 agents stay in the CPU cache,
    and a larger batch is limited by memory traffic (measured: 3x slower per agent at B = 256 in one piece).
    """
    if len(z) > chunk:
        parts = [decoder_vjp(decoder, z[i : i + chunk], image[i : i + chunk], chunk) for i in range(0, len(z), chunk)]
        return torch.cat([p for p, _ in parts]), torch.cat([g for _, g in parts])
    with torch.enable_grad():
        zl = z.detach().requires_grad_(True)
        pred = decoder(zl)
        e_v = (image - pred).detach()
        (g,) = torch.autograd.grad(pred, zl, grad_outputs=e_v)
    return pred.detach(), g


def frame_images(frames, idx=slice(None)) -> torch.Tensor:
    """A FrameSet's uint8 images (selected by idx) as float (N, 3, H, W) in [0, 1]."""
    return torch.from_numpy(np.ascontiguousarray(frames.images[idx])).float() / 255.0


@torch.no_grad()
def encode_means(vae: VAE, frames, batch_size: int = 1000) -> torch.Tensor:
    """Encoder means (N, L) of a FrameSet's images, latent units."""
    was = vae.training
    vae.eval()
    out = torch.cat(
        [vae.encode(frame_images(frames, slice(i, i + batch_size)))[0] for i in range(0, len(frames), batch_size)]
    )
    vae.train(was)
    return out
