"""The semi-supervised VAE of thesis §4.2 (thesis-model.md section 4; rulings 6, 7 and 13).

Latent layout (L = 2K + n_free): the coordinates (u, v) of object 0, then of object 1, ..., in normalised
latent units z = px / 16 - 1 (camera.pixels_to_latent), then the free latents. The "projections as prior"
semi-supervision is the KL term alone: the prior of each image is N(y, diag(prior_var)) with y the
normalised true (clipped) projections and 0 for the free latents.

Two architectures share the layout and the loss:

* ``arch="resnet"``: the thesis network exactly (pre-activation bottleneck ResNet with PositionalNorm,
  5.33 M encoder + 4.10 M decoder parameters for L = 6). About 30 ms per agent step on this CPU.
* ``arch="compact"`` (default): a small convolutional VAE whose decoder costs about 0.6 ms per agent step
  (one forward + one vector-Jacobian product at batch 1, one thread). Encoder options, measured on short
  runs (the shipped model card's "experiments"): CoordConv input channels (no measurable effect alone), a
  16x16 soft-argmax keypoint head (slightly better, 1.4x slower) and the full-resolution gated soft-argmax
  keypoints (``gated_keypoints=True``, the shipped model: 0.34 / 0.37 px mean, 1.10 / 1.16 px p95 on
  held-out frames). A small coordinate prior variance (0.001 rather than the thesis 1) and enough
  optimizer steps (batch 128, lr 2e-3, cosine decay) mattered for every encoder.

Encoder variance convention (ruling 7): the encoder returns (mu, logvar), the log-variance; the sampling
standard deviation is exp(logvar / 2), and the KL uses exp(logvar) as the variance.

Files: a checkpoint is ``<stem>.pt`` (a plain dict {"config", "state_dict"}, loadable with
torch.load(weights_only=True)), ``<stem>.card.json`` (the model card, holding the .pt SHA-256),
``<stem>.history.json`` and optionally ``<stem>.recon.npz``; the focus sets ``focus_<k>.csv`` sit beside it.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch
from torch import nn

from . import atomic
from . import camera as C
from .checks import integer, number
from .progress import bar as progress_bar

DATA = Path(__file__).resolve().parent.parent / "data"
DEFAULT_PATH = DATA / "vae_compact.pt"
BUILD = Path(os.environ.get("AIFPAPER_BUILD", Path(__file__).resolve().parent.parent / "build"))
LOG_2PI = math.log(2.0 * math.pi)
REGENERATE = (
    "regenerate it with `aifpaper train` (or the full profile of notebook 02), which writes the .pt, "
    ".card.json and focus_<k>.csv files together"
)
ARCHS = ("compact", "resnet")
SCHEDULES = ("constant", "cosine")


# --------------------------------------------------------------------------------------------------------
# Configuration


@dataclass(frozen=True)
class VAEConfig:
    """Architecture, loss and training settings. Defaults follow the thesis except `arch` (ruling on the
    VAE architecture choice); the shipped model's values are in its model card."""

    arch: str = "compact"
    """Network: "compact" (small conv VAE, the default) or "resnet" (the thesis network, §4.1-4.3)."""
    n_objects: int = 2
    """K, the number of objects with coordinate latents (2 per object). Valid: integer >= 1."""
    n_free: int = 2
    """Free (unsupervised) latents after the 2K coordinates. Valid: integer >= 0."""
    image_size: int = 32
    """Square input/output image side, pixels. Valid: 32 (both networks downsample 32 -> 2 or 4)."""
    width: int = 32
    """compact only: encoder base channels c (convs c, 2c, 4c). Valid: integer >= 4."""
    dec_width: int = 32
    """compact only: decoder channels d (the heatmap decoder's per-pixel MLP width; for the upsampling decoder,
    convs 2d, d, 3 after a 4d x 4 x 4 map). Valid: integer >= 2."""
    enc_hidden: int = 256
    """compact only: hidden units of the encoder's fully connected head. Valid: >= 8."""
    coord_channels: bool = True
    """compact only: append the x/y coordinate maps (CoordConv, values in [-1, 1]) to the encoder input."""
    keypoint_head: bool = False
    """compact only: add per-object soft-argmax keypoints (16x16 heatmaps) to the coordinate means."""
    heatmap_decoder: bool = True
    """compact only: render the coordinate latents as Gaussian heatmaps at full resolution and draw the image
    from them with a per-pixel MLP (HeatmapDecoder), instead of the fully connected + upsampling decoder."""
    gated_keypoints: bool = True
    """compact only: full-resolution soft-argmax keypoints with a visibility gate (GatedKeypointEncoder);
    takes precedence over keypoint_head."""
    prior_var_coord: float = 1.0
    """Prior variance of the 2K coordinate latents, latent units^2 (thesis 1.0; 1 latent unit = 16 px).
    Valid (0, inf)."""
    prior_var_free: float = 1.0
    """Prior variance of the free latents (thesis 1.0). Valid (0, inf)."""
    kl_weight: float = 2.0
    """beta_vae, the weight of the KL term (thesis 2). Valid [0, inf)."""
    lr: float = 1e-3
    """AdamW peak learning rate (thesis 1e-3). Valid (0, 1]."""
    lr_min: float = 1e-5
    """Final learning rate of the cosine schedule. Valid [0, lr]."""
    lr_schedule: str = "constant"
    """After warm-up: "constant" (thesis) or "cosine" (decay to lr_min at the last planned step)."""
    weight_decay: float = 1e-4
    """AdamW weight decay (thesis `--reg` 1e-4). Valid [0, inf)."""
    warmup_steps: int = 1000
    """Optimizer steps of linear warm-up from 0.01 lr to lr (thesis 1000). Valid: integer >= 0."""
    batch_size: int = 1024
    """Training batch size (thesis 1024). Valid: integer >= 1."""
    epochs: int = 250
    """Training epochs (thesis 250). Valid: integer >= 1."""
    val_fraction: float = 0.1
    """Fraction held out for validation when train() gets no validation frames (thesis 0.1). Valid [0, 1)."""
    seed: int = 0
    """Seed of the initialisation, the split, the shuffling and the sampling noise."""

    def __post_init__(self):
        def bad(name: str, valid: str):
            raise ValueError(f"VAEConfig.{name} = {getattr(self, name)!r} is outside the valid range: {valid}")

        if self.arch not in ARCHS:
            bad("arch", f"one of {ARCHS}")
        if self.lr_schedule not in SCHEDULES:
            bad("lr_schedule", f"one of {SCHEDULES}")
        for name, lo in (
            ("n_objects", 1),
            ("n_free", 0),
            ("width", 4),
            ("dec_width", 2),
            ("enc_hidden", 8),
            ("warmup_steps", 0),
            ("batch_size", 1),
            ("epochs", 1),
        ):
            integer("VAEConfig", name, getattr(self, name), lo)
        integer("VAEConfig", "seed", self.seed)
        if self.image_size != 32:
            bad("image_size", "32 pixels")
        for name in ("coord_channels", "keypoint_head", "gated_keypoints", "heatmap_decoder"):
            if not isinstance(getattr(self, name), bool):
                bad(name, "True or False")
        for name in ("prior_var_coord", "prior_var_free"):
            number("VAEConfig", name, getattr(self, name), 0.0, lo_open=True, unit=" latent units^2")
        for name in ("kl_weight", "weight_decay"):
            number("VAEConfig", name, getattr(self, name), 0.0)
        number("VAEConfig", "lr", self.lr, 0.0, 1.0, lo_open=True)
        if not (isinstance(self.lr_min, int | float) and 0 <= self.lr_min <= self.lr):
            bad("lr_min", f"[0, lr = {self.lr}]")
        if not (isinstance(self.val_fraction, int | float) and 0 <= self.val_fraction < 1):
            bad("val_fraction", "[0, 1)")

    @property
    def latent_dim(self) -> int:
        """L = 2 * n_objects + n_free."""
        return 2 * self.n_objects + self.n_free

    @property
    def n_coord(self) -> int:
        """Number of coordinate latents, 2 * n_objects."""
        return 2 * self.n_objects

    def prior_var(self) -> torch.Tensor:
        """Prior variances per latent (L,) float64: prior_var_coord for the 2K coordinates, then prior_var_free."""
        pv = [self.prior_var_coord] * self.n_coord + [self.prior_var_free] * self.n_free
        return torch.tensor(pv, dtype=torch.float64)


# --------------------------------------------------------------------------------------------------------
# The thesis network (thesis-model.md 4.1-4.3)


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


def resnet_encoder(latent_dim: int) -> nn.Sequential:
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
        nn.Linear(512, 2 * latent_dim),
    )


def resnet_decoder(latent_dim: int) -> nn.Sequential:
    """Thesis decoder (table 4.3): (B, L) -> (B, 3, 32, 32), raw Gaussian mean (no output activation)."""
    return nn.Sequential(
        nn.Linear(latent_dim, 512),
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


# --------------------------------------------------------------------------------------------------------
# The compact network


class CoordChannels(nn.Module):
    """Append the x (column) and y (row) coordinate maps in [-1, 1]: (B, C, H, W) -> (B, C + 2, H, W)."""

    def __init__(self, size: int):
        super().__init__()
        g = torch.linspace(-1.0, 1.0, size)
        self.register_buffer("grid", torch.stack(torch.meshgrid(g, g, indexing="xy"))[None], persistent=False)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.cat([x, self.grid.expand(len(x), -1, -1, -1).to(x.dtype)], dim=1)


def compact_encoder(cfg: VAEConfig) -> nn.Module:
    """(B, 3, 32, 32) -> (B, 2L): [CoordConv] three stride-2 3x3 convs c (16x16), 2c (8x8), 4c (4x4), ReLU,
    then a fully connected head 4c*16 -> enc_hidden -> 2L ([mu | logvar]); with cfg.keypoint_head, plus
    per-object soft-argmax keypoints (KeypointEncoder)."""
    if cfg.gated_keypoints:
        return GatedKeypointEncoder(cfg)
    if cfg.keypoint_head:
        return KeypointEncoder(cfg)
    c = cfg.width
    coord = [CoordChannels(cfg.image_size)] if cfg.coord_channels else []
    c0 = 3 + 2 * cfg.coord_channels
    return nn.Sequential(*coord, nn.Conv2d(c0, c, 3, stride=2, padding=1), nn.ReLU(), *_head_16(cfg))


def _head_16(cfg: VAEConfig) -> list[nn.Module]:
    """From c channels at 16x16: convs 2c (8x8) and 4c (4x4), stride 2, then 4c*16 -> enc_hidden -> 2L."""
    c = cfg.width
    return [
        nn.Conv2d(c, 2 * c, 3, stride=2, padding=1),
        nn.ReLU(),
        nn.Conv2d(2 * c, 4 * c, 3, stride=2, padding=1),
        nn.ReLU(),
        nn.Flatten(),
        nn.Linear(4 * c * 16, cfg.enc_hidden),
        nn.ReLU(),
        nn.Linear(cfg.enc_hidden, 2 * cfg.latent_dim),
    ]


class KeypointEncoder(nn.Module):
    """Compact encoder with a soft-argmax keypoint per object added to the coordinate means.

    A 16x16 trunk (conv c stride 2, conv c) feeds (a) a 1x1 conv to K heatmaps whose spatial softmax
    expectation over the 16x16 cell centres gives each object's (u, v) in latent units, and (b) the strided
    convs 2c (8x8), 4c (4x4) and the fully connected head of the plain encoder, whose 2L outputs are added to
    [keypoints, 0 | 0]: the head corrects the keypoints (e.g. for objects outside the view) and gives logvar.
    """

    def __init__(self, cfg: VAEConfig):
        super().__init__()
        c, K, L = cfg.width, cfg.n_objects, cfg.latent_dim
        self.coord = CoordChannels(cfg.image_size) if cfg.coord_channels else nn.Identity()
        c0 = 3 + 2 * cfg.coord_channels
        self.trunk = nn.Sequential(
            nn.Conv2d(c0, c, 3, stride=2, padding=1), nn.ReLU(), nn.Conv2d(c, c, 3, padding=1), nn.ReLU()
        )
        self.heat = nn.Conv2d(c, K, 1)
        self.head = nn.Sequential(*_head_16(cfg))
        s = cfg.image_size // 2
        centres = C.pixels_to_latent(torch.arange(s, dtype=torch.float32) * 2.0 + 1.0)  # cell centres
        self.register_buffer("cu", centres.repeat(s), persistent=False)  # (s*s,) row-major: u varies fastest
        self.register_buffer("cv", centres.repeat_interleave(s), persistent=False)
        self.n_pad = 2 * L - 2 * K

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        h = self.trunk(self.coord(x))
        p = torch.softmax(self.heat(h).flatten(2), dim=-1)  # (B, K, s*s)
        kp = torch.stack([p @ self.cu.to(p), p @ self.cv.to(p)], dim=-1).flatten(1)  # (B, 2K) u0 v0 u1 v1
        return self.head(h) + torch.cat([kp, kp.new_zeros(len(x), self.n_pad)], dim=1)


class GatedKeypointEncoder(nn.Module):
    """Compact encoder whose coordinate means are soft-argmax keypoints at full resolution, gated by visibility.

    A 32x32 trunk (CoordConv, two 3x3 convs of c channels) feeds K heatmaps (1x1 conv, learned temperature);
    the spatial-softmax expectation over the pixel centres is each object's (u, v) in latent units. A ball
    out of view has no peak to find, so a visibility gate p_k = sigmoid(w * logsumexp(logits_k) + b) (learned
    w, b) hands its coordinates to the strided-conv head: mu_k = keypoint_k + (1 - p_k) * head_k. The head
    also gives the free latents and every log-variance. Without the gate the head's corrections for balls
    out of view leak into the visible ones (measured: 1.0 px mean instead of 0.4 px).
    """

    def __init__(self, cfg: VAEConfig):
        super().__init__()
        c, K, L, s = cfg.width, cfg.n_objects, cfg.latent_dim, cfg.image_size
        self.K = K
        self.coord = CoordChannels(s)
        self.trunk = nn.Sequential(nn.Conv2d(5, c, 3, padding=1), nn.ReLU(), nn.Conv2d(c, c, 3, padding=1), nn.ReLU())
        self.heat = nn.Conv2d(c, K, 1)
        self.temp = nn.Parameter(torch.tensor(1.0))
        self.gate = nn.Parameter(torch.tensor([1.0, -3.0]))  # w, b of the visibility gate
        self.head = nn.Sequential(
            nn.Conv2d(c, c, 3, stride=2, padding=1),
            nn.ReLU(),
            nn.Conv2d(c, 2 * c, 3, stride=2, padding=1),
            nn.ReLU(),
            nn.Flatten(),
            nn.Linear(2 * c * (s // 4) ** 2, cfg.enc_hidden),
            nn.ReLU(),
            nn.Linear(cfg.enc_hidden, 2 * L),
        )
        centres = C.pixels_to_latent(torch.arange(s, dtype=torch.float32) + 0.5)  # pixel i covers [i, i+1)
        self.register_buffer("cu", centres.repeat(s), persistent=False)  # row-major: u varies fastest
        self.register_buffer("cv", centres.repeat_interleave(s), persistent=False)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        h = self.trunk(self.coord(x))
        logits = self.heat(h).flatten(2) * self.temp  # (B, K, H*W)
        p = torch.softmax(logits, dim=-1)
        kp = torch.stack([p @ self.cu, p @ self.cv], dim=-1)  # (B, K, 2) latent units
        vis = torch.sigmoid(self.gate[0] * torch.logsumexp(logits, -1) + self.gate[1])  # (B, K)
        out = self.head(h)
        coords = kp + (1 - vis)[..., None] * out[:, : 2 * self.K].reshape(-1, self.K, 2)
        return torch.cat([coords.flatten(1), out[:, 2 * self.K :]], dim=1)


class HeatmapDecoder(nn.Module):
    """(B, L) -> (B, 3, H, W): a keypoint bottleneck. Each object's coordinate latents (u_k, v_k) become a
    Gaussian heatmap exp(-|x - (u_k, v_k)|^2 / (2 s^2)) over the pixel centres x (latent units, s learned,
    initially the balls' apparent radius 2.4 px); the heatmaps, the free latents as constant maps and two
    coordinate maps go through a per-pixel MLP (1x1 convs of d channels, ReLU) to the raw RGB mean.

    The MLP learns the balls' colour, size (a threshold on the heatmap) and occlusions; where a ball is
    comes straight from its two latents, so the decoder's Jacobian with respect to them (what moves the
    agent's belief) is sharp.
    """

    def __init__(self, cfg: VAEConfig):
        super().__init__()
        K, d, n = cfg.n_objects, cfg.dec_width, cfg.image_size
        self.K = K
        self.coord = CoordChannels(n)
        centres = C.pixels_to_latent(torch.arange(n, dtype=torch.float32) + 0.5)  # pixel i covers [i, i+1)
        self.register_buffer("gu", centres.view(1, 1, 1, n), persistent=False)
        self.register_buffer("gv", centres.view(1, 1, n, 1), persistent=False)
        self.log_s = nn.Parameter(torch.tensor(math.log(2.4 / 16)))
        self.net = nn.Sequential(
            nn.Conv2d(K + cfg.n_free + 2, d, 1),
            nn.ReLU(),
            nn.Conv2d(d, d, 1),
            nn.ReLU(),
            nn.Conv2d(d, 3, 1),
        )

    def forward(self, z: torch.Tensor) -> torch.Tensor:
        B, K, n = len(z), self.K, self.gu.shape[-1]
        uv = z[:, : 2 * K].reshape(B, K, 2, 1, 1)
        d2 = (self.gu - uv[:, :, 0]) ** 2 + (self.gv - uv[:, :, 1]) ** 2  # (B, K, n, n)
        heat = torch.exp(-0.5 * d2 / torch.exp(2 * self.log_s))
        free = z[:, 2 * K :, None, None].expand(B, z.shape[1] - 2 * K, n, n)
        return self.net(self.coord(torch.cat([heat, free], dim=1)))


def compact_decoder(cfg: VAEConfig) -> nn.Module:
    """(B, L) -> (B, 3, 32, 32): a fully connected head L -> 256 -> 4d x 4 x 4 (d = dec_width), then three
    (nearest x2 upsample, 3x3 conv) stages 2d (8x8), d (16x16), 3 (32x32); ReLU between, raw mean output.

    Upsample + conv rather than transposed convs: at batch 1 on one thread it is the cheaper of the two
    (about 0.6 ms vs 0.8 ms for forward + VJP at d = 8)."""
    if cfg.heatmap_decoder:
        return HeatmapDecoder(cfg)
    d = cfg.dec_width
    return nn.Sequential(
        nn.Linear(cfg.latent_dim, 256),
        nn.ReLU(),
        nn.Linear(256, 4 * d * 16),
        nn.ReLU(),
        nn.Unflatten(1, (4 * d, 4, 4)),
        nn.Upsample(scale_factor=2),
        nn.Conv2d(4 * d, 2 * d, 3, padding=1),
        nn.ReLU(),
        nn.Upsample(scale_factor=2),
        nn.Conv2d(2 * d, d, 3, padding=1),
        nn.ReLU(),
        nn.Upsample(scale_factor=2),
        nn.Conv2d(d, 3, 3, padding=1),
    )


# --------------------------------------------------------------------------------------------------------
# The VAE


class VAE(nn.Module):
    """Encoder q(z | x) = N(mu, diag(exp(logvar))) and decoder p(x | z) = N(decoder(z), I)."""

    def __init__(self, config: VAEConfig = VAEConfig()):
        super().__init__()
        self.config = config
        self.latent_dim = config.latent_dim
        if config.arch == "resnet":
            self.encoder, self.decoder = resnet_encoder(self.latent_dim), resnet_decoder(self.latent_dim)
        else:
            self.encoder, self.decoder = compact_encoder(config), compact_decoder(config)

    def encode(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Images (N, 3, H, W) float in [0, 1] -> (mu, logvar), each (N, L), latent units (log-variance)."""
        mu, logvar = self.encoder(x).chunk(2, dim=1)
        return mu, logvar

    def decode(self, z: torch.Tensor) -> torch.Tensor:
        """Latents (N, L) -> predicted images (N, 3, H, W), the raw Gaussian mean (not clipped to [0, 1])."""
        return self.decoder(z)

    def forward(self, x: torch.Tensor, eps: torch.Tensor | None = None):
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


def loss(
    vae: VAE, x: torch.Tensor, prior_mean: torch.Tensor, eps: torch.Tensor | None = None
) -> dict[str, torch.Tensor]:
    """Thesis loss (§4.4, with ruling 7's log-variance), per image pixel-value: dict(total, recon, kl).

    x: (N, 3, H, W) in [0, 1]; prior_mean: (N, L) latent units; eps: optional (N, L) sampling noise.
    recon = mean_batch sum_CHW 0.5 (log 2 pi + (x - D(z))^2) / CHW (unit-variance Gaussian);
    kl = mean_batch sum_L KL(N(mu, exp(logvar)) || N(prior_mean, prior_var)) / CHW;
    total = recon + kl_weight * kl.
    """
    cfg = vae.config
    chw = x[0].numel()
    recon_x, mu, logvar = vae(x, eps)
    recon = (0.5 * (LOG_2PI + (x - recon_x) ** 2)).flatten(1).sum(1).mean() / chw
    pv = cfg.prior_var().to(mu)
    kl_per = 0.5 * (torch.log(pv) - logvar + (torch.exp(logvar) + (mu - prior_mean) ** 2) / pv - 1.0)
    kl = kl_per.sum(1).mean() / chw
    return {"total": recon + cfg.kl_weight * kl, "recon": recon, "kl": kl}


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


# --------------------------------------------------------------------------------------------------------
# Evaluation


def _images(frames, idx=slice(None)) -> torch.Tensor:
    return torch.from_numpy(np.ascontiguousarray(frames.images[idx])).float() / 255.0


@torch.no_grad()
def encode_means(vae: VAE, frames, batch_size: int = 1000) -> torch.Tensor:
    """Encoder means (N, L) of a FrameSet's images, latent units."""
    was = vae.training
    vae.eval()
    out = torch.cat(
        [vae.encode(_images(frames, slice(i, i + batch_size)))[0] for i in range(0, len(frames), batch_size)]
    )
    vae.train(was)
    return out


def coordinate_errors(vae: VAE, frames, batch_size: int = 1000) -> dict:
    """Pixel distances between the decoded coordinate latents and the true clipped projections.

    For each ball k: |latent_to_pixels(mu_k) - proj_k| (px) over the frames where ball k is visible.
    Returns {"per_ball": [{"mean", "p95", "max", "n"} per ball], "mean", "p95" (over all visible balls),
    "worst_mean", "worst_p95" (the worst ball's), "dist": [np.ndarray per ball]}.
    """
    K = vae.config.n_objects
    mu = encode_means(vae, frames, batch_size)[:, : 2 * K].reshape(-1, K, 2).numpy()
    d = np.linalg.norm(C.latent_to_pixels(mu) - frames.proj, axis=-1)
    dist = [d[frames.visible[:, k], k] for k in range(K)]

    def stats(a: np.ndarray) -> dict:
        if len(a) == 0:
            return {"mean": None, "p95": None, "max": None, "n": 0}
        return {
            "mean": float(a.mean()),
            "p95": float(np.percentile(a, 95)),
            "max": float(a.max()),
            "n": len(a),
        }

    per = [stats(a) for a in dist]
    allv = stats(np.concatenate(dist))
    return {
        "per_ball": per,
        "mean": allv["mean"],
        "p95": allv["p95"],
        "worst_mean": max(p["mean"] for p in per if p["n"]),
        "worst_p95": max(p["p95"] for p in per if p["n"]),
        "dist": dist,
    }


@torch.no_grad()
def reconstruct(vae: VAE, images: torch.Tensor) -> np.ndarray:
    """uint8 (N, 3, H, W) decodings of the encoder means of float images (N, 3, H, W) in [0, 1]."""
    was = vae.training
    vae.eval()
    out = vae.decode(vae.encode(images)[0]).clamp(0, 1).mul(255).round().to(torch.uint8).numpy()
    vae.train(was)
    return out


# --------------------------------------------------------------------------------------------------------
# Training


def lr_factor(cfg: VAEConfig, total_steps: int) -> Callable[[int], float]:
    """Multiplier of cfg.lr at optimizer step s: linear warm-up 0.01 -> 1, then constant or cosine."""

    def f(s: int) -> float:
        if s < cfg.warmup_steps:
            return 0.01 + 0.99 * s / cfg.warmup_steps
        if cfg.lr_schedule == "constant":
            return 1.0
        t = min(1.0, (s - cfg.warmup_steps) / max(1, total_steps - cfg.warmup_steps))
        lo = cfg.lr_min / cfg.lr
        return lo + (1.0 - lo) * 0.5 * (1.0 + math.cos(math.pi * t))

    return f


def _write_json(path: Path, obj):
    def w(tmp: str):
        with open(tmp, "w") as f:
            json.dump(obj, f, indent=1)
            f.write("\n")

    atomic.write(path, w)


def train(
    cfg: VAEConfig,
    frames_train,
    frames_val=None,
    progress: bool = True,
    history_epochs: Sequence[int] = (1, 2, 5, 10, 20, 50, 100, 250),
    out_dir: str | Path | None = None,
    max_minutes: float | None = None,
    n_recon: int = 8,
) -> tuple[VAE, dict]:
    """Train a VAE on a FrameSet; returns (vae in eval mode, history).

    frames_val: held-out FrameSet; if None, a val_fraction split of frames_train by cfg.seed (thesis 90/10).
    history_epochs: epochs (1-based) after which the reconstructions of n_recon fixed validation frames are
    stored (uint8); the last epoch is always stored. out_dir: if given, a checkpoint (same format as
    save_vae's .pt) is written there atomically after every epoch. max_minutes: stop after the first epoch
    that ends past this wall time (the lr schedule still assumes cfg.epochs).
    history: {"epochs": [{"epoch", "train_loss", "train_recon", "train_kl", "val_loss", "val_recon",
    "val_kl", "val_err_mean" [per ball, px], "val_err_p95" [per ball, px], "lr", "seconds"}], "recon":
    {epoch: uint8 (n_recon, 3, H, W)}, "recon_truth": uint8 (n_recon, 3, H, W), "wall_s", "stopped_early"}.
    """
    torch.manual_seed(cfg.seed)
    gen = torch.Generator().manual_seed(cfg.seed)
    if frames_val is None:
        perm = torch.randperm(len(frames_train), generator=gen).numpy()
        n_val = int(round(cfg.val_fraction * len(frames_train)))
        if n_val < 1:
            raise ValueError(
                f"train: val_fraction = {cfg.val_fraction} of {len(frames_train)} frames leaves no validation "
                "frames; pass frames_val or a larger val_fraction"
            )
        frames_val, frames_train = (
            frames_train.subset(np.sort(perm[:n_val])),
            frames_train.subset(np.sort(perm[n_val:])),
        )
    images = torch.from_numpy(frames_train.images)
    prior = torch.from_numpy(_prior(frames_train.proj, cfg))
    val_images, val_prior = _images(frames_val), torch.from_numpy(_prior(frames_val.proj, cfg))
    val_eps = torch.randn(len(frames_val), cfg.latent_dim, generator=gen)
    recon_idx = np.linspace(0, len(frames_val) - 1, min(n_recon, len(frames_val))).astype(int)

    vae = VAE(cfg)
    opt = torch.optim.AdamW(vae.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    steps_per_epoch = math.ceil(len(images) / cfg.batch_size)
    sched = torch.optim.lr_scheduler.LambdaLR(opt, lr_factor(cfg, cfg.epochs * steps_per_epoch))
    history: dict = {
        "epochs": [],
        "recon": {},
        "recon_truth": frames_val.images[recon_idx].copy(),
        "recon_val_index": recon_idx.tolist(),
        "stopped_early": False,
    }
    t0 = time.perf_counter()
    bar = progress_bar(range(1, cfg.epochs + 1), progress, desc=f"train vae ({cfg.arch})")
    for epoch in bar:
        te = time.perf_counter()
        vae.train()
        sums = {"total": 0.0, "recon": 0.0, "kl": 0.0}
        order = torch.randperm(len(images), generator=gen)
        for i in range(0, len(images), cfg.batch_size):
            idx = order[i : i + cfg.batch_size]
            x = images[idx].float() / 255.0
            eps = torch.randn(len(idx), cfg.latent_dim, generator=gen)
            parts = loss(vae, x, prior[idx], eps)
            opt.zero_grad(set_to_none=True)
            parts["total"].backward()
            opt.step()
            sched.step()
            for k in sums:
                sums[k] += parts[k].item() * len(idx)
        vae.eval()
        with torch.no_grad():
            vparts = {k: 0.0 for k in sums}
            for i in range(0, len(val_images), 1000):
                sl = slice(i, i + 1000)
                p = loss(vae, val_images[sl], val_prior[sl], val_eps[sl])
                for k in vparts:
                    vparts[k] += p[k].item() * len(val_images[sl])
        err = coordinate_errors(vae, frames_val)
        row = {
            "epoch": epoch,
            **{f"train_{k if k != 'total' else 'loss'}": v / len(images) for k, v in sums.items()},
            **{f"val_{k if k != 'total' else 'loss'}": v / len(val_images) for k, v in vparts.items()},
            "val_err_mean": [p["mean"] for p in err["per_ball"]],
            "val_err_p95": [p["p95"] for p in err["per_ball"]],
            "lr": opt.param_groups[0]["lr"],
            "seconds": time.perf_counter() - te,
        }
        history["epochs"].append(row)
        out_of_time = max_minutes is not None and time.perf_counter() - t0 > 60 * max_minutes
        if epoch in history_epochs or epoch == cfg.epochs or out_of_time:
            history["recon"][epoch] = reconstruct(vae, val_images[recon_idx])
        bar.set_postfix(loss=f"{row['val_loss']:.4f}", err=f"{err['worst_mean']:.2f}/{err['worst_p95']:.2f}px")
        if out_dir is not None:
            _save_pt(vae, Path(out_dir) / "checkpoint.pt")
        if out_of_time:
            history["stopped_early"] = True
            break
    history["wall_s"] = time.perf_counter() - t0
    vae.eval()
    return vae, history


def _prior(proj: np.ndarray, cfg: VAEConfig) -> np.ndarray:
    z = C.pixels_to_latent(np.asarray(proj, dtype=np.float32)).reshape(len(proj), -1)
    return np.concatenate([z, np.zeros((len(proj), cfg.n_free), np.float32)], axis=1)


# --------------------------------------------------------------------------------------------------------
# Checkpoints and model cards


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def _save_pt(vae: VAE, path: Path):
    blob = {
        "config": asdict(vae.config),
        "state_dict": {k: v.detach().clone() for k, v in vae.state_dict().items()},
    }
    atomic.write(path, lambda tmp: torch.save(blob, tmp))


def paths(path: str | Path | None = None) -> dict[str, Path]:
    """The files of a checkpoint (default: the shipped one): "pt", "card", "history", "recon" paths."""
    path = Path(path or DEFAULT_PATH)
    stem = path.with_suffix("")
    return {
        "pt": path,
        "card": Path(f"{stem}.card.json"),
        "history": Path(f"{stem}.history.json"),
        "recon": Path(f"{stem}.recon.npz"),
    }


def _jsonable(obj):
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    return obj


def save_vae(vae: VAE, path: str | Path, card: dict, history: dict | None = None) -> dict:
    """Write `<stem>.pt`, `<stem>.card.json` (card + generated fields) and, with history,
    `<stem>.history.json` and `<stem>.recon.npz`. All writes are atomic. Returns the card as written.

    The generated card fields: arch, config, latent_dim, latent_layout, params, prior variances, encoder
    variance convention, file name, size and SHA-256 of the .pt. Fields of `card` (e.g. dataset, epochs,
    wall_time_s, validation, experiments) are kept and override nothing generated.
    """
    p = paths(path)
    _save_pt(vae, p["pt"])
    cfg = vae.config
    K = cfg.n_objects
    full = {
        **_jsonable(card),
        "arch": cfg.arch,
        "config": asdict(cfg),
        "latent_dim": cfg.latent_dim,
        "latent_layout": [f"obj{k}_{a}" for k in range(K) for a in "uv"] + [f"free{j}" for j in range(cfg.n_free)],
        "latent_units": "coordinates z = px / 16 - 1 (camera.pixels_to_latent); free latents unitless",
        "params": vae.n_params(),
        "prior_var_coord": cfg.prior_var_coord,
        "prior_var_free": cfg.prior_var_free,
        "encoder_variance": "log-variance: encode() returns (mu, logvar); sampling std = exp(logvar / 2)",
        "decoder_output": "raw unit-variance Gaussian mean, no output activation",
        "file": p["pt"].name,
        "file_bytes": p["pt"].stat().st_size,
        "sha256": _sha256(p["pt"]),
    }
    _write_json(p["card"], full)
    if history is not None:
        _write_json(p["history"], _jsonable({k: v for k, v in history.items() if k not in ("recon", "recon_truth")}))
        if history.get("recon"):
            arrays = {f"epoch_{e}": a for e, a in history["recon"].items()}
            arrays["truth"] = history["recon_truth"]
            atomic.write(p["recon"], lambda tmp: np.savez_compressed(open(tmp, "wb"), **arrays))
    return full


def read_card(path: str | Path | None = None) -> dict:
    """The model card of a checkpoint (default: the shipped data/vae_compact.pt)."""
    p = paths(path or DEFAULT_PATH)
    if not p["card"].exists():
        raise FileNotFoundError(f"model card {p['card']} is missing (it belongs to {p['pt']}); {REGENERATE}")
    try:
        return json.loads(p["card"].read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise ValueError(f"model card {p['card']} is unreadable ({err}); {REGENERATE}") from err


def load_vae(path: str | Path | None = None, expect_arch: str | None = None, expect_latent: int | None = None) -> VAE:
    """Load a checkpoint written by save_vae (default: the shipped data/vae_compact.pt), in eval mode.

    Checks, each failing with an error naming the file, what was expected and the fix: the .pt and its card
    exist (FileNotFoundError); the .pt's SHA-256 equals the card's; the file loads (weights_only) and holds a
    config and a state dict; its arch and latent size match the card and expect_arch / expect_latent.
    """
    p = paths(path or DEFAULT_PATH)
    if not p["pt"].exists():
        raise FileNotFoundError(f"VAE checkpoint {p['pt']} is missing; {REGENERATE}")
    card = read_card(p["pt"])
    digest = _sha256(p["pt"])
    if digest != card.get("sha256"):
        raise ValueError(
            f"VAE checkpoint {p['pt']} has SHA-256 {digest[:16]}..., but its card {p['card'].name} expects "
            f"{str(card.get('sha256'))[:16]}... (the file is truncated, corrupt "
            f"or from another training run); {REGENERATE}"
        )
    try:
        blob = torch.load(p["pt"], map_location="cpu", weights_only=True)
        cfg = VAEConfig(**blob["config"])
        state = blob["state_dict"]
    except Exception as err:
        raise ValueError(
            f"VAE checkpoint {p['pt']} is unreadable ({type(err).__name__}: {err}); expected a dict with "
            f"'config' and 'state_dict' as written by aifpaper.vae.save_vae; {REGENERATE}"
        ) from err
    checks = [
        ("arch", cfg.arch, card.get("arch"), "its card"),
        ("latent size", cfg.latent_dim, card.get("latent_dim"), "its card"),
    ]
    if expect_arch is not None:
        checks.append(("arch", cfg.arch, expect_arch, "the caller"))
    if expect_latent is not None:
        checks.append(("latent size", cfg.latent_dim, expect_latent, "the caller"))
    for what, got, want, who in checks:
        if got != want:
            raise ValueError(f"VAE checkpoint {p['pt']} has {what} {got!r}, but {who} expects {want!r}; {REGENERATE}")
    vae = VAE(cfg)
    try:
        vae.load_state_dict(state)
    except RuntimeError as err:
        raise ValueError(f"VAE checkpoint {p['pt']} does not fit its config {cfg}: {err}; {REGENERATE}") from err
    return vae.eval()


# --------------------------------------------------------------------------------------------------------
# Focus sets (ruling 13)


def build_focus_sets(vae: VAE, frames, target_count: int = 500) -> tuple[list[torch.Tensor], list[float]]:
    """Encoder means of the frames whose object k is near the image centre, per object k.

    For each k the radius r_k (px) is the target_count-th smallest distance |proj_k - (W/2, H/2)|, so that
    about target_count frames (ties included) qualify. Returns (sets: K float32 tensors (N_k, L), radii_px).
    """
    K = vae.config.n_objects
    centre = np.array(C.DEFAULT.c, dtype=np.float64)
    mu = encode_means(vae, frames)
    sets, radii = [], []
    for k in range(K):
        d = np.linalg.norm(frames.proj[:, k].astype(np.float64) - centre, axis=-1)
        r = float(np.sort(d)[min(target_count, len(d)) - 1])
        sets.append(mu[torch.from_numpy(d <= r)].float().clone())
        radii.append(r)
    return sets, radii


def _focus_paths(vae_path: str | Path | None, K: int) -> list[Path]:
    parent = Path(vae_path or DEFAULT_PATH).parent
    return [parent / f"focus_{k}.csv" for k in range(K)]


def save_focus(sets: Sequence[torch.Tensor], radii: Sequence[float], vae_path: str | Path | None = None):
    """Write focus_<k>.csv (header-less N x L floats) beside the checkpoint; the card gets r, counts."""
    p = paths(vae_path or DEFAULT_PATH)
    for path, s in zip(_focus_paths(p["pt"], len(sets)), sets):
        atomic.write(path, lambda tmp, s=s: np.savetxt(tmp, s.numpy(), fmt="%.7g", delimiter=","))
    card = read_card(p["pt"])
    card["focus"] = {
        "files": [f"focus_{k}.csv" for k in range(len(sets))],
        "radius_px": [float(r) for r in radii],
        "counts": [len(s) for s in sets],
        "selection": "encoder means of the training frames whose object k's true projection is within "
        "radius_px of the image centre (16, 16)",
    }
    _write_json(p["card"], card)


def load_focus(vae_path: str | Path | None = None) -> list[torch.Tensor]:
    """The focus sets beside a checkpoint (default: the shipped one): K float32 tensors (N_k, L)."""
    p = paths(vae_path or DEFAULT_PATH)
    card = read_card(p["pt"])
    K, L = card["config"]["n_objects"], card["latent_dim"]
    out = []
    for path in _focus_paths(p["pt"], K):
        if not path.exists():
            raise FileNotFoundError(f"focus set {path} is missing (it belongs to {p['pt']}); {REGENERATE}")
        try:
            a = np.loadtxt(path, delimiter=",", dtype=np.float32, ndmin=2)
        except ValueError as err:
            raise ValueError(f"focus set {path} is unreadable ({err}); {REGENERATE}") from err
        if a.shape[1] != L:
            raise ValueError(
                f"focus set {path} has {a.shape[1]} columns, but {p['pt']} has latent size {L}; {REGENERATE}"
            )
        out.append(torch.from_numpy(a))
    return out
