"""Pinned arithmetic: the same bits on every x86-64 CPU with AVX2 + FMA, and a record of what computed a run.

The agent loop is chaotic: a last-bit difference in one step becomes pixels within a few hundred steps. The
libraries under it pick their code by the CPU they find, and their code paths round differently:

- MKL (torch's matmul and linear layers) chooses a kernel per CPU and, on AVX-512 parts, per matrix shape, so
  rows of one batch can take different kernels. Its conditional numerical reproducibility fixes the code
  path. The instruction-set branches (``MKL_CBWR=AVX2`` ...) exist only on Intel processors; on AMD they fall
  back to ``AUTO``, which is the CPU's own path. ``COMPATIBLE`` is the one branch that every x86-64 CPU runs
  alike, so it is the pin.
- ATen's elementwise kernels come in a DEFAULT, an AVX2 and an AVX-512 build: their exp, atan2 and normal
  samplers round differently. Pinned to AVX2; the loop's own transcendental steps are computed in float64
  and rounded to float32 (the agent, the encoder, the noise), so they come out alike in every build.
- oneDNN (convolutions) JIT-compiles for the widest ISA and blocks for the caches it finds. It is capped at
  AVX2, and switched off while the agent encodes or runs autograd (`exact`), where ATen's own convolution
  calls the pinned MKL.
- numpy's SIMD dispatch (AVX-512 variants of its ufuncs) and OpenBLAS's kernel choice: capped at x86-64-v3
  (AVX2 + FMA) and the Haswell kernels.
- The fused decoder kernel (aifpaper.vae.fused) is compiled for AVX2 + FMA (``-mavx2 -mfma``) with a fixed
  contraction rule, whatever the CPU.
- The package's other C (render.c, agent.c, worlds.c) computes what the torch or numpy code it replaces
  computes, bit for bit: built without fused multiply-adds (``-ffp-contract=off``) and with no sum across
  vector lanes, it calls the library functions that code calls (ATen's AVX2 Sleef atan2, MKL's square root).

numpy and oneDNN read their settings when they load, and MKL on its first call, so they are set here, when
aifpaper is imported, before it imports numpy or torch (``os.environ.setdefault``: a variable the user set
wins, and is recorded). `check` verifies what took effect and warns, once and in one line, where a library
loaded first and kept its own choice.

``AIFPAPER_NUMERICS=native`` (read once, at import, as is ``AIFPAPER_FUSED``: `DECODER`) leaves every library
to its own choice and builds the kernel for the widest ISA the CPU lists: faster on some CPUs, and its results
are this machine's. Every record then says ``native``, and importing aifpaper warns once.

`record()` is the numerics of a run, written into every log's attrs, sweep cell keys, the bench JSON, model
cards and the reproduce summaries.
"""

from __future__ import annotations

import contextlib
import ctypes
import functools
import os
import platform
import warnings
from collections.abc import Iterator, Mapping
from importlib import metadata

ENV = "AIFPAPER_NUMERICS"
"""Environment variable: "pinned" (default) or "native"; read once, when aifpaper is imported."""
MODES = ("pinned", "native")
MKL_BRANCHES = {0: "OFF", 1: "BRANCH_OFF", 2: "AUTO", 3: "COMPATIBLE", 4: "SSE2", 6: "SSSE3", 7: "SSE4_1",
                8: "SSE4_2", 9: "AVX", 10: "AVX2", 12: "AVX512", 14: "AVX512_E1"}  # fmt: skip
"""mkl_cbwr_get's codes (MKL's mkl_cbwr.h); BRANCH_OFF is MKL's own per-CPU choice."""
MKL_COMPATIBLE = 3
"""The branch that every x86-64 CPU runs alike (SSE2 arithmetic, no FMA)."""
FIELDS = ("numerics", "decoder", "kernel_isa", "mkl", "aten", "onednn", "numpy_simd", "openblas", "torch", "cc",
          "renderer")  # fmt: skip
"""The keys of `record()`, in order."""


def _numpy_pin() -> str:
    """NPY_DISABLE_CPU_FEATURES for the installed numpy: its dispatch groups above x86-64-v3 (numpy >= 2.4 names
    them X86_V4, AVX512_ICL, AVX512_SPR; older ones AVX512F ... AVX512_SPR)."""
    try:
        major, minor = (int(x) for x in metadata.version("numpy").split(".")[:2])
    except (metadata.PackageNotFoundError, ValueError):
        return ""
    if (major, minor) >= (2, 4):
        return "X86_V4,AVX512_ICL,AVX512_SPR"
    return "AVX512F,AVX512CD,AVX512_KNL,AVX512_KNM,AVX512_SKX,AVX512_CLX,AVX512_CNL,AVX512_ICL,AVX512_SPR"


def _mode() -> str:
    mode = os.environ.get(ENV, "pinned").strip().lower() or "pinned"
    if mode not in MODES:
        raise ValueError(f"${ENV} = {os.environ[ENV]!r}; valid: {', '.join(MODES)}")
    return mode


MODE = _mode()
"""This process's numerics: "pinned" or "native"."""
FUSED_ENV = "AIFPAPER_FUSED"
"""Environment variable: "0" makes autograd the default decoder path; read once, when aifpaper is imported."""
DECODERS = ("auto", "fused", "autograd")
"""Decoder paths a run may ask for: "auto" (the fused kernel where it applies: a heatmap decoder on the CPU in
float32, the kernel built; autograd elsewhere), "fused" (the kernel or an error), "autograd" (always)."""
DECODER = "autograd" if os.environ.get(FUSED_ENV, "1").strip() == "0" else "auto"
"""The decoder path of a run that names none: "auto", or "autograd" where $AIFPAPER_FUSED=0 at import. The
package reads its numerics' environment variables ($AIFPAPER_NUMERICS, $AIFPAPER_FUSED) here and nowhere
else; a run's own choice is an argument (run_trials(decoder=, renderer=, device=))."""


def decoder_choice(decoder: str | None) -> str:
    """A run's decoder path: `decoder` checked against DECODERS; None: DECODER."""
    if decoder is None:
        return DECODER
    if decoder not in DECODERS:
        raise ValueError(f"decoder = {decoder!r}; valid: {', '.join(map(repr, DECODERS))} or None (the default)")
    return decoder


X86 = platform.machine().lower() in ("x86_64", "amd64")
PINS = {
    "MKL_CBWR": "COMPATIBLE",
    "ATEN_CPU_CAPABILITY": "avx2",
    "ONEDNN_MAX_CPU_ISA": "AVX2",
    "NPY_DISABLE_CPU_FEATURES": _numpy_pin(),
    "OPENBLAS_CORETYPE": "Haswell",
}
"""What pinned numerics set in the environment (unless already set) on x86-64."""


def _pin_environment() -> dict[str, str]:
    """Set PINS where unset (pinned numerics on x86-64); returns the variables that were already set otherwise."""
    if MODE != "pinned" or not X86:
        return {}
    late = {}
    for name, value in PINS.items():
        if not value:
            continue
        have = os.environ.setdefault(name, value)
        if have != value:
            late[name] = have
    return late


USER_SET = _pin_environment()
"""Pinned variables the user had set to something else (their value wins and is recorded)."""


def _torch_lib() -> ctypes.CDLL | None:
    """libtorch_cpu, where MKL lives (statically linked), or None."""
    import torch

    path = os.path.join(os.path.dirname(torch.__file__), "lib", "libtorch_cpu.so")
    try:
        return ctypes.CDLL(path)
    except OSError:
        return None


@functools.cache
def _mkl() -> tuple[object, object] | None:
    lib = _torch_lib()
    try:
        return lib.mkl_serv_cbwr_get, lib.mkl_serv_cbwr_set  # type: ignore[union-attr]
    except AttributeError:
        return None


def mkl_mode() -> str:
    """MKL's conditional-reproducibility branch now ("COMPATIBLE" when pinned), or "none" without MKL."""
    fns = _mkl()
    if fns is None:
        return "none"
    code = fns[0](1)  # MKL_CBWR_BRANCH
    return MKL_BRANCHES.get(code, str(code))


def _aten() -> str:
    import torch

    return torch.backends.cpu.get_cpu_capability()


@functools.cache
def _openblas() -> str:
    """The core type OpenBLAS (numpy's BLAS) chose, e.g. "Haswell"; "unknown" where it cannot be asked."""
    import glob

    import numpy

    libs = glob.glob(os.path.join(os.path.dirname(numpy.__file__) + ".libs", "*openblas*.so*"))
    for path in libs:
        try:
            lib = ctypes.CDLL(path)
        except OSError:
            continue
        for name in ("scipy_openblas_get_corename64_", "scipy_openblas_get_corename", "openblas_get_corename"):
            fn = getattr(lib, name, None)
            if fn is not None:
                fn.restype = ctypes.c_char_p
                return fn().decode()
    return "unknown"


def _numpy_simd() -> str:
    """numpy's widest x86 dispatch group in use ("X86_V3" = AVX2 + FMA when pinned), or its platform."""
    try:
        from numpy._core._multiarray_umath import __cpu_features__ as feats
    except ImportError:  # numpy < 2
        from numpy.core._multiarray_umath import __cpu_features__ as feats
    groups = ("AVX512_SPR", "AVX512_ICL", "X86_V4", "X86_V3", "X86_V2")  # numpy >= 2.4
    if "X86_V4" not in feats:
        groups = ("AVX512_SPR", "AVX512_ICL", "AVX512_SKX", "AVX512F", "AVX2", "AVX")
    for name in groups:
        if feats.get(name):
            return name
    return platform.machine()


def onednn() -> str:
    """oneDNN's state in the agent loop: "off" (pinned: `exact` disables it) or its ISA cap ("native")."""
    if MODE == "pinned":
        return "off"
    return os.environ.get("ONEDNN_MAX_CPU_ISA", "native")


_WARNED: set[str] = set()


def warn_once(key: str, message: str) -> None:
    """One warning per key and process, one line."""
    if key not in _WARNED:
        _WARNED.add(key)
        warnings.warn(message, RuntimeWarning, stacklevel=3)


def check() -> list[str]:
    """Verify that the pins took effect; each one that did not is warned about once (one line naming the fix)
    and returned. Nothing to check under native numerics or off x86-64."""
    if MODE != "pinned" or not X86:
        if MODE == "native":
            warn_once("native", f"aifpaper: {ENV}=native: the arithmetic is this CPU's own; results are not "
                      "bit-identical to the pinned ones or to another machine's")  # fmt: skip
        return []
    bad = []
    fns = _mkl()
    if fns is not None and fns[0](1) != MKL_COMPATIBLE and "MKL_CBWR" not in USER_SET:
        if fns[1](MKL_COMPATIBLE) != 0:  # MKL already ran: its branch can no longer change
            bad.append(f"MKL runs branch {mkl_mode()}, not COMPATIBLE (torch ran a matrix product before "
                       "aifpaper was imported): import aifpaper first, or set MKL_CBWR=COMPATIBLE")  # fmt: skip
    cap = _aten()
    if cap not in ("AVX2", "DEFAULT") and "ATEN_CPU_CAPABILITY" not in USER_SET:
        bad.append(f"ATen runs its {cap} kernels, not AVX2 (torch dispatched before aifpaper was imported): "
                   "import aifpaper first, or set ATEN_CPU_CAPABILITY=avx2")  # fmt: skip
    simd = _numpy_simd()
    if simd not in ("X86_V3", "X86_V2", "AVX2", "AVX") and "NPY_DISABLE_CPU_FEATURES" not in USER_SET:
        bad.append(f"numpy dispatches {simd} (numpy was imported before aifpaper): import aifpaper first, or set "
                   f"NPY_DISABLE_CPU_FEATURES='{PINS['NPY_DISABLE_CPU_FEATURES']}'")  # fmt: skip
    for msg in bad:
        warn_once(msg.split(" ")[0], "aifpaper: " + msg)
    return bad


def record(
    decoder: str | None = None, renderer: str | None = None, kernel: Mapping[str, str] | None = None
) -> dict[str, str]:
    """The numerics of a run: mode, decoder path (with its reason when autograd), the fused kernel's ISA, MKL's
    branch, ATen's capability, oneDNN, numpy's SIMD group, OpenBLAS's core, torch's version, the C compiler and
    the renderer. `decoder` and `renderer` are the run's own (None: "-"); `kernel` the fused kernel's
    "kernel_isa" and "cc" when the decoder is "fused" (aifpaper.vae.fused.kernel_record; else "-"). This module
    imports nothing else of aifpaper: the kernel reports itself."""
    import torch

    kernel = kernel if decoder == "fused" and kernel is not None else {}

    return {
        "numerics": MODE,
        "decoder": decoder or "-",
        "kernel_isa": kernel.get("kernel_isa", "-"),
        "mkl": mkl_mode(),
        "aten": _aten(),
        "onednn": onednn(),
        "numpy_simd": _numpy_simd(),
        "openblas": _openblas(),
        "torch": torch.__version__,
        "cc": kernel.get("cc", "-"),
        "renderer": renderer or "-",
    }


@contextlib.contextmanager
def exact() -> Iterator[None]:
    """oneDNN off for the block under pinned numerics (its kernels block for the caches they find); ATen's own
    convolutions then run through the pinned MKL. A no-op under native numerics."""
    import torch

    if MODE != "pinned":
        yield
        return
    was = torch.backends.mkldnn.enabled
    torch.backends.mkldnn.enabled = False
    try:
        yield
    finally:
        torch.backends.mkldnn.enabled = was


def differences(recorded: Mapping, now: Mapping) -> dict[str, tuple]:
    """Fields whose value differs between a recorded numerics dict and another (this process's, e.g.
    aifpaper.vae.model.numerics_of): name -> (recorded, now)."""
    return {k: (recorded.get(k), now.get(k)) for k in FIELDS if recorded.get(k) != now.get(k)}


def environment() -> dict[str, str]:
    """The pinned variables as they stand in this process (for a child process that does not import aifpaper
    first, e.g. a JupyterLab server whose kernels run the notebooks)."""
    return {name: os.environ[name] for name in PINS if name in os.environ} | {ENV: MODE}


def shell() -> str:
    """environment() as NAME=value words for `env` (no value has a space)."""
    return " ".join(f"{k}={v}" for k, v in environment().items())
