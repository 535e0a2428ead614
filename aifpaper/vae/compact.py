"""The compact networks: small convolutional encoders and decoders with the thesis's latent layout.

The shipped model pairs the gated keypoint encoder with the heatmap decoder, whose forward + vector-Jacobian
product costs about 0.7 ms per agent step (batch 1, one thread). Measured on short runs (the shipped model
card's "experiments"): CoordConv input channels alone changed nothing measurable, the 16x16 soft-argmax
keypoint head was slightly better (1.4x slower), and the gated full-resolution keypoints reached 0.34 / 0.37 px
mean, 1.10 / 1.16 px p95 on held-out frames. A small coordinate prior variance (0.001 rather than the thesis
1) and enough optimizer steps (batch 128, lr 2e-3, cosine decay) mattered for every encoder. With the
upsampling decoder the coordinates were as good but the decoded balls were faint blurs, and the agent's
perception error stayed near 3 px.
"""

from __future__ import annotations

import math

import torch
from torch import nn

from .. import camera as C
from .config import VAEConfig, register_decoder, register_encoder


class CoordChannels(nn.Module):
    """Append the x (column) and y (row) coordinate maps in [-1, 1]: (B, C, H, W) -> (B, C + 2, H, W)."""

    def __init__(self, size: int):
        super().__init__()
        g = torch.linspace(-1.0, 1.0, size)
        self.register_buffer("grid", torch.stack(torch.meshgrid(g, g, indexing="xy"))[None], persistent=False)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.cat([x, self.grid.expand(len(x), -1, -1, -1).to(x.dtype)], dim=1)


# --------------------------------------------------------------------------------------------------------
# Encoders: (B, 3, 32, 32) in [0, 1] -> (B, 2L) = [mu | logvar]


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


@register_encoder("conv", options=("width", "enc_hidden", "coord_channels"))
def conv_encoder(cfg: VAEConfig) -> nn.Sequential:
    """[CoordConv] three stride-2 3x3 convs c (16x16), 2c (8x8), 4c (4x4), ReLU, then a fully connected head
    4c*16 -> enc_hidden -> 2L."""
    coord = [CoordChannels(cfg.image_size)] if cfg.coord_channels else []
    c0 = 3 + 2 * cfg.coord_channels
    return nn.Sequential(*coord, nn.Conv2d(c0, cfg.width, 3, stride=2, padding=1), nn.ReLU(), *_head_16(cfg))


@register_encoder("keypoint", options=("width", "enc_hidden", "coord_channels"))
class KeypointEncoder(nn.Module):
    """The conv encoder with a soft-argmax keypoint per object added to the coordinate means.

    A 16x16 trunk ([CoordConv], conv c stride 2, conv c) feeds (a) a 1x1 conv to K heatmaps whose spatial
    softmax expectation over the 16x16 cell centres gives each object's (u, v) in latent units, and (b) the
    strided convs 2c (8x8), 4c (4x4) and the fully connected head of the conv encoder, whose 2L outputs are
    added to [keypoints, 0 | 0]: the head corrects the keypoints (e.g. for objects outside the view) and
    gives logvar.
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
        kp = soft_argmax(self.heat(h).flatten(2), self.cu, self.cv).flatten(1)  # (B, 2K) u0 v0 u1 v1
        return self.head(h) + torch.cat([kp, kp.new_zeros(len(x), self.n_pad)], dim=1)


def soft_argmax(logits: torch.Tensor, cu: torch.Tensor, cv: torch.Tensor) -> torch.Tensor:
    """The spatial-softmax expectation (B, K, 2) of grid positions (cu, cv) (N,) under logits (B, K, N), in the
    logits' dtype. Computed in float64 and rounded once: the exp of ATen's DEFAULT, AVX2 and AVX-512 builds
    and their sums' orders differ in the last float64 bits, which the rounding hides."""
    p = torch.softmax(logits.double(), dim=-1)
    return torch.stack([p @ cu.double(), p @ cv.double()], dim=-1).to(logits.dtype)


@register_encoder("gated_keypoint", options=("width", "enc_hidden"))
class GatedKeypointEncoder(nn.Module):
    """Coordinate means are soft-argmax keypoints at full resolution, gated by visibility.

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
        kp = soft_argmax(logits, self.cu, self.cv)  # (B, K, 2) latent units
        lse = torch.logsumexp(logits.double(), -1)  # float64, rounded once: alike in every ATen build
        vis = torch.sigmoid(self.gate[0].double() * lse + self.gate[1].double()).to(logits.dtype)  # (B, K)
        out = self.head(h)
        coords = kp + (1 - vis)[..., None] * out[:, : 2 * self.K].reshape(-1, self.K, 2)
        return torch.cat([coords.flatten(1), out[:, 2 * self.K :]], dim=1)


# --------------------------------------------------------------------------------------------------------
# Decoders: (B, L) -> (B, 3, 32, 32), the raw Gaussian mean (no output activation)


@register_decoder("upsample", options=("dec_width",))
def upsample_decoder(cfg: VAEConfig) -> nn.Sequential:
    """A fully connected head L -> 256 -> 4d x 4 x 4 (d = dec_width), then three (nearest x2 upsample, 3x3
    conv) stages 2d (8x8), d (16x16), 3 (32x32); ReLU between.

    Upsample + conv rather than transposed convs: at batch 1 on one thread it is the cheaper of the two
    (about 0.6 ms vs 0.8 ms for forward + VJP at d = 8)."""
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


@register_decoder("heatmap", options=("dec_width",))
class HeatmapDecoder(nn.Module):
    """A keypoint bottleneck. Each object's coordinate latents (u_k, v_k) become a Gaussian heatmap
    exp(-|x - (u_k, v_k)|^2 / (2 s^2)) over the pixel centres x (latent units, s learned, initially the balls'
    apparent radius 2.4 px); the heatmaps, the free latents as constant maps and two coordinate maps go
    through a per-pixel MLP (1x1 convs of d channels, ReLU) to the raw RGB mean.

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
