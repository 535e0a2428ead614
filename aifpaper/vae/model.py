"""The VAE module (an encoder and a decoder from the registry) and what the rest of the package does with it:
the decoder's vector-Jacobian product (the agent's visual update) and the encoder means of a frame set."""

from __future__ import annotations

import weakref

import numpy as np
import torch
from torch import nn

from .. import numerics
from . import compact, fused, thesis  # noqa: F401  (importing them registers their networks)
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


def _vjp(decoder: nn.Module, z: torch.Tensor, image: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """decoder_vjp of one chunk, in one piece."""
    with torch.enable_grad():
        zl = z.detach().contiguous().requires_grad_(True)
        pred = decoder(zl)
        e_v = (image.contiguous() - pred).detach()
        (g,) = torch.autograd.grad(pred, zl, grad_outputs=e_v)
    return pred.detach(), g


ROW_CHUNK = 15
"""Rows per decoder call where the chunk is not probed. On one thread PyTorch computes 1x1 convolutions (the
heatmap decoder's) sample by sample below 16 rows and switches to oneDNN, whose rows differ in the last bits,
at 16, so chunks of up to 15 rows give the shipped decoders' rows their bits alone."""

_ALONE_CHUNKS: weakref.WeakKeyDictionary[nn.Module, dict] = weakref.WeakKeyDictionary()


def alone_chunk(decoder: nn.Module, z: torch.Tensor, image: torch.Tensor, limit: int = 32) -> int:
    """The largest chunk size c <= limit at which the decoder's forward + VJP gives every row of a chunk of
    1, 2, ..., c rows the bits of that row computed alone.

    Convolution and matrix kernels pick their algorithm by shape, and a larger batch may reduce in another
    order. Measured on one thread: the heatmap decoder gives 15 (ROW_CHUNK); the thesis ResNet and the
    upsampling decoder give 1 (their 3x3 convolutions switch to oneDNN at 2 rows, and a Linear layer reduces
    one row otherwise than several). The kernels depend on shapes, not values, so one probe on random rows
    per decoder, row shape, dtype, device, torch thread count and training mode (cached) decides; c = 1 always
    qualifies. The probe runs the decoder on extra batches, so it is for pure networks (the registry's), not
    for wrappers that count their calls.
    """
    key = (tuple(z.shape[1:]), tuple(image.shape[1:]), z.dtype, image.dtype, z.device, torch.get_num_threads(),
           decoder.training)  # fmt: skip
    known = _ALONE_CHUNKS.setdefault(decoder, {})
    if key not in known:
        g = torch.Generator().manual_seed(0)
        zp = (0.5 * torch.randn(limit, *key[0], generator=g)).to(z.device, z.dtype)
        ip = torch.rand(limit, *key[1], generator=g).to(image.device, image.dtype)
        alone = [_vjp(decoder, zp[:1], ip[:1])]
        c = 1
        while c < limit:
            alone.append(_vjp(decoder, zp[c : c + 1], ip[c : c + 1]))
            pred, grad = _vjp(decoder, zp[: c + 1], ip[: c + 1])
            if not all(torch.equal(pred[i], p[0]) and torch.equal(grad[i], q[0]) for i, (p, q) in enumerate(alone)):
                break
            c += 1
        known[key] = c
    return known[key]


def decoder_vjp(
    decoder: nn.Module, z: torch.Tensor, image: torch.Tensor, chunk: int | None = None, path: str | None = None
) -> tuple[torch.Tensor, torch.Tensor]:
    """Prediction and the visual prediction-error gradient for a batch (thesis Eq. 3.7, `vae.get_grad`).

    z: (B, L) latents; image: (B, C, H, W) sensed images in [0, 1].
    Returns (P_v, g): P_v = decoder(z) (B, C, H, W) and g = J_D(z)^T (image - P_v) (B, L), a
    vector-Jacobian product (no Jacobian is formed), summed over all C*H*W outputs.

    path: "auto", "fused" or "autograd" (aifpaper.numerics.DECODERS; None: numerics.DECODER). Under "auto" a
    heatmap decoder on the CPU runs in one fused pass (aifpaper.vae.fused: a compiled kernel, no autograd
    graph, each row on its own; about 10x faster than autograd at B = 256), unless the kernel cannot be built
    or AIFPAPER_FUSED=0; every other decoder, and any decoder on another device, goes through
    `autograd_vjp(decoder, z, image, chunk)`. "fused" where the kernel does not apply is a ValueError.
    """
    path = numerics.decoder_choice(path)
    on_cpu = z.device.type == image.device.type == "cpu" and z.dtype == image.dtype == torch.float32
    if path != "autograd" and on_cpu and (out := fused.try_vjp(decoder, z, image)) is not None:
        return out
    if path == "fused":
        raise ValueError(f"decoder_vjp: path 'fused' asked for, but {_not_fused(decoder, z.device)}")
    return autograd_vjp(decoder, z, image, chunk)


def _not_fused(decoder: nn.Module, device: torch.device | str) -> str:
    """Why the fused kernel does not run this decoder on this device (for an error message)."""
    why = decoder_path(decoder, device, "auto")
    return "it runs here" if why == "fused" else why.removeprefix("autograd (").removesuffix(")")


def decoder_path(decoder: nn.Module, device: torch.device | str = "cpu", path: str | None = None) -> str:
    """Which path decoder_vjp(..., path=path) takes for this decoder on this device: "fused", or
    "autograd (<why>)": asked for (path "autograd"), the kernel disabled ($AIFPAPER_FUSED=0), unavailable (no
    compiler, a failed build: the reason), an unsupported decoder, or another device. A heatmap decoder that
    wanted the kernel and did not get it warns once, naming the reason; path "fused" where the kernel does
    not apply is a ValueError."""
    path = numerics.decoder_choice(path)
    if path == "autograd":
        return "autograd (disabled by $AIFPAPER_FUSED=0)" if fused.disabled() else "autograd (asked for)"
    if path == "fused":
        got = decoder_path(decoder, device, "auto")
        if got != "fused":
            raise ValueError(f"decoder path 'fused' asked for, but {got.removeprefix('autograd (')[:-1]}")
        return got
    if torch.device(device).type != "cpu":
        return f"autograd ({torch.device(device).type} device)"
    if not fused.supports(decoder):
        return f"autograd (unsupported decoder {type(decoder).__name__})"
    why = fused.why_unavailable()
    if why is None:
        return "fused"
    if not fused.disabled():
        numerics.warn_once("fused", f"aifpaper: the fused decoder kernel is not available ({why}); "
                           "running autograd (slower, and other last bits)")  # fmt: skip
    return f"autograd ({why})"


def numerics_of(
    decoder: nn.Module, renderer: str, device: torch.device | str = "cpu", path: str | None = None
) -> dict[str, str]:
    """aifpaper.numerics.record for a run of this decoder on this device, asking for decoder path `path`
    (decoder_path), drawn by this renderer."""
    got = decoder_path(decoder, device, path)
    return numerics.record(got, renderer, fused.kernel_record() if got == "fused" else None)


def autograd_vjp(
    decoder: nn.Module, z: torch.Tensor, image: torch.Tensor, chunk: int | None = None
) -> tuple[torch.Tensor, torch.Tensor]:
    """decoder_vjp by autograd, for any decoder: one forward pass and one backward pass to the input.

    Rows run in chunks of `chunk` rows, default `alone_chunk` rows (15 for the heatmap decoder), so every
    row's bits are those it has alone, whatever the batch: a trial's log does not depend on the trials beside
    it. Chunks also keep the full-resolution activations in the CPU cache (measured: 5x slower per agent at
    B = 256 in one piece). A fixed chunk gives a row its bits alone only where alone_chunk would allow it.
    """
    with numerics.exact():
        c = alone_chunk(decoder, z, image) if chunk is None else chunk
        if len(z) <= c:
            return _vjp(decoder, z, image)
        parts = [_vjp(decoder, z[i : i + c], image[i : i + c]) for i in range(0, len(z), c)]
    return torch.cat([p for p, _ in parts]), torch.cat([g for _, g in parts])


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
