"""Keep freed memory in the process during the trial loop (glibc's malloc only).

Each agent step allocates and frees the same tensors again. By default glibc serves blocks above a dynamic
threshold with mmap and returns them to the system on free, and trims the top of the heap when more than
128 kB is free there, so the next step faults the same pages in again (measured before this setting: tens of
page faults per agent-step). `settle()` raises both thresholds once per process, so freed blocks stay
mapped and are reused. The memory kept is at most what the largest step used. Elsewhere (macOS, musl,
Windows) it does nothing. Set AIFPAPER_MALLOPT=0 to leave the allocator as it is.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os
import sys

ENV = "AIFPAPER_MALLOPT"
M_TRIM_THRESHOLD = -1  # glibc's malloc.h parameter numbers
M_MMAP_THRESHOLD = -3
MMAP_THRESHOLD = 32 * 2**20
"""Blocks below this many bytes come from the heap (glibc's largest allowed value on 64-bit: 32 MiB)."""
TRIM_THRESHOLD = 256 * 2**20
"""Free memory at the heap top that glibc keeps before trimming, bytes."""

_state: dict[str, bool] = {}


def settle() -> bool:
    """Apply the thresholds once per process; True if glibc accepted both (now or before)."""
    if "done" in _state:
        return _state["done"]
    ok = False
    if sys.platform.startswith("linux") and os.environ.get(ENV, "1") != "0":
        try:
            libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
            mallopt = libc.mallopt
            mallopt.argtypes, mallopt.restype = [ctypes.c_int, ctypes.c_int], ctypes.c_int
            ok = bool(mallopt(M_MMAP_THRESHOLD, MMAP_THRESHOLD)) and bool(mallopt(M_TRIM_THRESHOLD, TRIM_THRESHOLD))
        except (OSError, AttributeError):  # not glibc
            ok = False
    _state["done"] = ok
    return ok
