"""A fused C kernel for the heatmap decoder's forward pass and vector-Jacobian product: decoder_vjp without
autograd, about 10x faster per row on one thread.

fused.c computes, for each batch row alone, the prediction P = decoder(z) and g = J_D(z)^T (image - P) in one
pass: the separable heatmap factors, the three per-pixel layers, then back through them with the ReLU masks,
reduced over the pixels into g. Rows never interact and every row runs the same code in the same order, so a
row's bits depend neither on the batch size nor on its position (the project's batch invariance). It handles
`compact.HeatmapDecoder` with dec_width 32, 32 x 32 images, 1 <= K <= 8 objects and 0 <= F <= 8 free latents
(code specialised for F = 2 and K = 2, 3, 4: every shipped model), float32 on the CPU; `supports` says whether
a module qualifies. NaN and infinity propagate as in autograd.

Accuracy: P and g agree with autograd's to float32 rounding (relative 1e-6), except that (a) a pre-activation
within rounding of 0 may fall on the other side of a ReLU in one of the two computations, which moves g by up
to ~3e-3 relative in such rows (a few per thousand), and (b) for small errors (image close to P) g inherits
the rounding of P: autograd itself is then up to ~3e-5 (relative) from a float64 evaluation, and so is the
kernel; for the same e both agree to 1e-6.

Build: on first use gcc compiles fused.c into build("kernels")/fused-<hash>.so, checked before every load
(aifpaper.plumbing.native: the hash, the recorded SHA-256, the rebuild of an untrusted file). Flags: -O3
-std=gnu11 -fPIC -shared -ffp-contract=fast (a * b + c becomes one fused multiply-add wherever the ISA has one,
decided at compile time, hence alike for every row) plus the ISA of `isa_flags`. Under pinned numerics (the
default, aifpaper.numerics) that is AVX2 + FMA (-mavx2 -mfma) on every CPU that lists both, AVX-512 ones
included, so they all compute the same bits; else none (the compiler's default target). Under
AIFPAPER_NUMERICS=native it is AVX-512 where the CPU lists avx512f, avx512vl, avx512bw and avx512dq, else the
same. fused.c sets its vector width, and with it the order of its sums over lanes, from the ISA (16, 8 or 4
floats). No -ffast-math and no -march=native. Where the build fails the kernel is unavailable and
why_unavailable() says why (with no compiler at all, nothing is looked at).

$AIFPAPER_FUSED=0 at import (aifpaper.numerics.DECODER) turns the kernel off: available() is False and callers
fall back to autograd. A run that asks for autograd itself (run_trials(decoder="autograd")) leaves it on.
"""

from __future__ import annotations

import ctypes
import functools
import weakref
from pathlib import Path

import torch
from torch import nn

from .. import numerics
from ..plumbing import native
from ..plumbing.native import compiler
from .compact import HeatmapDecoder

SOURCE = Path(__file__).with_name("fused.c")
"""The kernel's source, shipped in the package."""
NAME = "the fused kernel's library"
"""How warnings name the library."""
ENV = numerics.FUSED_ENV
"""Environment variable: "0" (read once, at import) disables the kernel."""
WIDTH, SIDE, CHANNELS = 32, 32, 3
"""The hidden width, image side (pixels) and output channels the kernel is written for."""
MAX_OBJECTS, MAX_FREE = 8, 8
"""The most objects K and free latents F the kernel takes."""

ONE_BY_ONE = ((1, 1), (1, 1), (0, 0), (1, 1), 1)
"""kernel_size, stride, padding, dilation and groups of the decoder's convolutions."""

BASE_FLAGS = ("-O3", "-std=gnu11", "-fPIC", "-shared", "-ffp-contract=fast")
"""gcc flags on every machine (no -ffast-math: IEEE arithmetic in the source's order)."""
AVX512 = ("-mavx512f", "-mavx512vl", "-mavx512bw", "-mavx512dq", "-mavx2", "-mfma")
"""ISA flags where the CPU lists avx512f, avx512vl, avx512bw, avx512dq, avx2 and fma."""
AVX2 = ("-mavx2", "-mfma")
"""ISA flags where it lists avx2 and fma (but not all of AVX-512)."""

_PACKS: weakref.WeakKeyDictionary[nn.Module, tuple] = weakref.WeakKeyDictionary()
"""Per decoder: (its parameters' version key, the packed weights)."""


def cpu_flags(cpuinfo: str | None = None) -> set[str]:
    """The feature flags of the first CPU in /proc/cpuinfo (or the given text); empty where there is none."""
    if cpuinfo is None:
        try:
            cpuinfo = Path("/proc/cpuinfo").read_text()
        except OSError:
            return set()
    for line in cpuinfo.splitlines():
        key, _, value = line.partition(":")
        if key.strip() in ("flags", "Features"):
            return set(value.split())
    return set()


@functools.cache
def _machine_flags() -> frozenset[str]:
    """This machine's CPU feature flags, read once per process (every sweep cell's cache key names the ISA)."""
    return frozenset(cpu_flags())


def isa_flags(features: set[str] | None = None, native: bool | None = None) -> tuple[str, ...]:
    """The ISA flags for a CPU's features (default: this machine's). Pinned numerics (native False, the default
    unless $AIFPAPER_NUMERICS=native): AVX2 + FMA wherever the CPU lists both, so every such CPU computes the
    same bits; else none. Native: AVX-512 where listed, else AVX2 + FMA, else none."""
    f = _machine_flags() if features is None else features
    native = numerics.MODE == "native" if native is None else native
    if native and {"avx512f", "avx512vl", "avx512bw", "avx512dq", "avx2", "fma"} <= f:
        return AVX512
    if {"avx2", "fma"} <= f:
        return AVX2
    return ()


def isa_name(flags: tuple[str, ...]) -> str:
    """A short name for isa_flags' result: "avx512", "avx2+fma" or "generic"."""
    return {AVX512: "avx512", AVX2: "avx2+fma"}.get(tuple(flags), "generic")


@functools.cache
def _cc() -> str:
    try:
        return compiler()[1] or "unknown"
    except (OSError, FileNotFoundError, RuntimeError, ValueError) as err:
        return f"none ({type(err).__name__})"


def kernel_record() -> dict[str, str]:
    """The kernel's part of a run's numerics record (aifpaper.numerics.record's `kernel`): "kernel_isa", the ISA
    it is built for here ("avx2+fma" when pinned on a CPU that has both, the widest listed when native, else
    "generic"), and "cc", the first line of the C compiler's --version."""
    return {"kernel_isa": isa_name(isa_flags()), "cc": _cc()}


def _declare(lib: ctypes.CDLL) -> None:
    ptr, i32, i64 = ctypes.c_void_p, ctypes.c_int, ctypes.c_int64
    lib.aif_packed_size.argtypes, lib.aif_packed_size.restype = [i32, i32], i64
    lib.aif_pack.argtypes, lib.aif_pack.restype = [i32, i32, ctypes.c_float, *[ptr] * 11], i32
    lib.aif_vjp.argtypes, lib.aif_vjp.restype = [i64, i32, i32, *[ptr] * 5], i32
    lib.aif_fma_flops.argtypes, lib.aif_fma_flops.restype = [], i32
    lib.aif_fma_peak.argtypes, lib.aif_fma_peak.restype = [i64], ctypes.c_float


LIBRARY = native.Library(SOURCE, (*BASE_FLAGS, *isa_flags()), NAME, numerics.warn_once, _declare)
"""fused.c's library, built and checked on first use (aifpaper.plumbing.native); the outcome is kept for the
process."""


def library_path() -> tuple[Path, list[str]]:
    """Where the library for this source, compiler and CPU lives, and the compile command (source last)."""
    return native.library_path(LIBRARY.source, LIBRARY.flags)


def _reset() -> None:
    """Forget the build's outcome and the packed weights (tests: a fresh build, another environment)."""
    LIBRARY.forget()
    _PACKS.clear()


def disabled() -> bool:
    """Whether $AIFPAPER_FUSED was "0" when aifpaper was imported (aifpaper.numerics.DECODER is "autograd")."""
    return numerics.DECODER == "autograd"


def why_unavailable() -> str | None:
    """Why available() is False (disabled, no compiler, build error), or None when it is True."""
    if disabled():
        return f"disabled by ${ENV}=0"
    return LIBRARY.why()


def available() -> bool:
    """Whether the kernel can run here: not disabled by $AIFPAPER_FUSED=0, and the library builds and loads
    (tried once per process). Never raises."""
    return why_unavailable() is None


def _shape(decoder: nn.Module) -> tuple[int, int] | None:
    """(K, F) of a heatmap decoder the kernel handles, else None."""
    if type(decoder) is not HeatmapDecoder:
        return None
    net = decoder.net
    if len(net) != 5 or not (isinstance(net[1], nn.ReLU) and isinstance(net[3], nn.ReLU)):
        return None
    for conv, o in zip((net[0], net[2], net[4]), (WIDTH, WIDTH, CHANNELS)):
        if not isinstance(conv, nn.Conv2d) or conv.bias is None or conv.out_channels != o:
            return None
        if (conv.kernel_size, conv.stride, conv.padding, conv.dilation, conv.groups) != ONE_BY_ONE:
            return None
    K = decoder.K
    F = net[0].in_channels - K - 2
    if net[2].in_channels != WIDTH or net[4].in_channels != WIDTH or not (1 <= K <= MAX_OBJECTS and 0 <= F <= MAX_FREE):
        return None
    grids = (decoder.gu, decoder.gv, decoder.coord.grid)
    if [tuple(t.shape) for t in grids] != [(1, 1, 1, SIDE), (1, 1, SIDE, 1), (1, 2, SIDE, SIDE)]:
        return None
    tensors = [*decoder.parameters(), *grids]
    if any(t.dtype != torch.float32 or t.device.type != "cpu" for t in tensors):
        return None
    return K, F


def supports(decoder: nn.Module) -> bool:
    """Whether fused_vjp handles this decoder: a HeatmapDecoder (exactly, not a subclass) with dec_width 32,
    a 32 x 32 image, 1 <= K <= 8, 0 <= F <= 8, float32 parameters on the CPU. Training mode is irrelevant (the
    decoder has no dropout or batch norm). Cheap (microseconds) for a decoder fused_vjp has already run."""
    return type(decoder) is HeatmapDecoder and _fits(decoder, _key(decoder))


def _fits(decoder: HeatmapDecoder, key: tuple) -> bool:
    """`supports` for a heatmap decoder whose _key is `key`: packed with this key already, or of a shape the
    kernel handles."""
    hit = _PACKS.get(decoder)
    return (hit is not None and hit[0] == key) or _shape(decoder) is not None


def _key(decoder: HeatmapDecoder) -> tuple:
    """What the packed weights depend on: the decoder's submodules and each parameter's and buffer's storage,
    version, dtype and device (an optimizer step or load_state_dict bumps a version; replacing a module or a
    parameter changes the key). Read through the module dictionaries: attribute access would cost more than the
    kernel at batch 1. A write through `.data` bypasses the version counter: call _reset() after one."""
    mods = [*decoder._modules.values(), *decoder._modules["net"]._modules.values()]
    tensors = [t for m in (decoder, *mods) for t in (*m._parameters.values(), *m._buffers.values()) if t is not None]
    return tuple(map(id, mods)) + tuple((t.data_ptr(), t._version, t.dtype, t.is_cpu) for t in tensors)


def _packed(decoder: nn.Module, key: tuple | None = None) -> tuple[int, int, torch.Tensor]:
    """(K, F, the decoder's weights in the kernel's layout (aif_pack)), cached per decoder and repacked when
    _key changes (key: _key(decoder), where the caller has it); ValueError for a decoder that `supports`
    rejects."""
    if key is None and type(decoder) is HeatmapDecoder:
        key = _key(decoder)
    hit = _PACKS.get(decoder) if key is not None else None
    if hit is not None and hit[0] == key:
        return hit[1]
    shape = _shape(decoder)
    if shape is None:
        raise ValueError(f"fused_vjp: unsupported decoder {type(decoder).__name__} (see fused.supports)")
    K, F = shape
    lib = LIBRARY.get()
    with torch.no_grad():
        s2 = torch.exp(2 * decoder.log_s.detach()).item()
        grid = decoder.coord.grid[0]
        parts = [decoder.gu.flatten(), decoder.gv.flatten(), grid[0, 0, :], grid[1, :, 0]]
        for conv in (decoder.net[0], decoder.net[2], decoder.net[4]):
            parts += [conv.weight.flatten(1), conv.bias]
        parts = [p.detach().contiguous() for p in parts]
        out = torch.empty(lib.aif_packed_size(K, F), dtype=torch.float32)
        if lib.aif_pack(K, F, s2, *[p.data_ptr() for p in parts], out.data_ptr()):
            raise ValueError(f"fused_vjp: K = {K}, F = {F} out of range")
    _PACKS[decoder] = (key, (K, F, out))
    return K, F, out


def fused_vjp(decoder: nn.Module, z: torch.Tensor, image: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """decoder_vjp by the fused kernel: (P_v, g) with P_v = decoder(z) (B, 3, 32, 32) and g = J_D(z)^T (image -
    P_v) (B, L), both new contiguous float32 tensors.

    z: (B, L) float32 latents (latent units), L = 2K + F; image: (B, 3, 32, 32) float32 sensed images in [0, 1].
    The decoder must pass `supports`; ValueError otherwise, or when the shapes or dtypes do not fit, RuntimeError
    when the kernel is not available. Runs on the calling thread with the GIL released.
    """
    lib = None if disabled() else LIBRARY.get()
    if lib is None:
        raise RuntimeError(f"fused_vjp: the kernel is not available ({why_unavailable()})")
    return _vjp(lib, _packed(decoder), z, image)


def try_vjp(decoder: nn.Module, z: torch.Tensor, image: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor] | None:
    """fused_vjp(decoder, z, image) where `supports(decoder)` and the kernel is `available`, else None (the
    kernel left unbuilt for a decoder it cannot run): decoder_vjp's test and call in one, reading the packed
    weights' key once."""
    if type(decoder) is not HeatmapDecoder:
        return None
    key = _key(decoder)
    if not _fits(decoder, key) or not available():
        return None
    return _vjp(LIBRARY.get(), _packed(decoder, key), z, image)


def _vjp(lib: ctypes.CDLL, packed: tuple[int, int, torch.Tensor], z: torch.Tensor, image: torch.Tensor):
    """fused_vjp with the library and the decoder's packed weights in hand."""
    K, F, w = packed
    L, B = 2 * K + F, len(z)
    if z.shape != (B, L) or image.shape != (B, CHANNELS, SIDE, SIDE):
        raise ValueError(f"fused_vjp: z {tuple(z.shape)} and image {tuple(image.shape)} do not fit (B, {L}) and "
                         f"(B, {CHANNELS}, {SIDE}, {SIDE})")  # fmt: skip
    if z.dtype != torch.float32 or image.dtype != torch.float32 or z.device.type != "cpu" or image.device.type != "cpu":
        raise ValueError(f"fused_vjp: z and image must be float32 CPU tensors, not {z.dtype} / {image.dtype}")
    z, image = z.detach().contiguous(), image.detach().contiguous()
    pred = torch.empty(B, CHANNELS, SIDE, SIDE, dtype=torch.float32)
    g = torch.empty(B, L, dtype=torch.float32)
    if B and lib.aif_vjp(B, K, F, w.data_ptr(), z.data_ptr(), image.data_ptr(), pred.data_ptr(), g.data_ptr()):
        raise ValueError(f"fused_vjp: K = {K}, F = {F} out of range")
    return pred, g


def fma_loop(iterations: int) -> tuple[int, float]:
    """Run the library's FMA loop (aif_fma_peak in fused.c: independent chains of vector fused multiply-adds at
    the kernel's vector width) for `iterations` rounds on the calling thread, with the GIL released: (the FLOPs
    it did, a multiply-add counted as 2 per lane; its result, the sum of every lane). The bench times it for its
    peak. RuntimeError when the kernel is not available."""
    lib = None if disabled() else LIBRARY.get()
    if lib is None:
        raise RuntimeError(f"fma_loop: the kernel is not available ({why_unavailable()})")
    result = lib.aif_fma_peak(int(iterations))
    return max(int(iterations), 0) * lib.aif_fma_flops(), float(result)


def flops_per_row(decoder: nn.Module) -> int:
    """Floating-point operations per batch row of forward + VJP, a multiply-add counted as 2: at each of the
    32 x 32 pixels the three layers forward (C -> d -> d -> 3, C = K + F + 2 input channels, biases not counted)
    and backward to the K + F input channels that depend on z (the coordinate maps' gradients are not needed).
    The heatmaps, exponentials, ReLUs, e = image - P and the reductions into g are not counted (a few percent)."""
    conv = [m for m in decoder.net if isinstance(m, nn.Conv2d)]
    (c, d), (_, d2), (_, o) = [(m.in_channels, m.out_channels) for m in conv]
    n = decoder.gu.shape[-1] * decoder.gv.shape[-2]
    return 2 * n * (c * d + d * d2 + d2 * o + o * d2 + d2 * d + (c - 2) * d)
