"""The fused kernel's library is loaded only when it is this user's and intact (vae.native.untrusted): a
truncated or overwritten library, a symbolic link planted under its name, a library without its recorded
SHA-256 and another user's file are removed and built again, with one warning naming the file and the reason;
where that build fails the kernel is unavailable, with the reason, and decoders fall back to autograd.

Each test has its own $AIFPAPER_BUILD holding a copy of one library built here, never the shared build
folder's. A damaged library is loaded in a subprocess, so that a crash (SIGBUS, SIGILL) shows as its exit
status; each test builds the library once at most (gcc: a few seconds).
"""

import os
import shutil
import struct
import subprocess
import sys
from pathlib import Path

import pytest

from aifpaper import numerics
from aifpaper import vae as V
from aifpaper.plumbing import native, paths
from aifpaper.vae import compact, fused, model

pytestmark = pytest.mark.skipif(not fused.available(), reason=f"fused kernel unavailable: {fused.why_unavailable()}")

CHILD = """
import torch
from aifpaper import vae as V
from aifpaper.vae import compact, fused
d = compact.HeatmapDecoder(V.VAEConfig(n_objects=2, n_free=2))
pred, g = fused.fused_vjp(d, torch.zeros(1, 6), torch.rand(1, 3, 32, 32))
assert pred.shape == (1, 3, 32, 32) and g.shape == (1, 6) and bool(g.isfinite().all())
print("OK", fused.library_path()[0])
"""
"""Run the kernel on a tiny input (loading, and if need be building, the library) and print OK and its path."""

RAW = "import ctypes, sys; print(ctypes.CDLL(sys.argv[1]).aif_packed_size(2, 2))"
"""Load a library with no check at all and call it (what the module did before it checked)."""


def text_offset(data: bytes) -> int:
    """The file offset of an ELF64 library's .text section (its code, run from its constructor on load), else
    the middle of the file."""
    if data[:5] != b"\x7fELF\x02":
        return len(data) // 2
    (table,) = struct.unpack_from("<Q", data, 0x28)
    size, count, names = struct.unpack_from("<HHH", data, 0x3A)
    headers = [struct.unpack_from("<IIQQQQ", data, table + i * size) for i in range(count)]
    strings = headers[names][4]
    return next((h[4] for h in headers if data[strings + h[0] : strings + h[0] + 6] == b".text\0"), len(data) // 2)


@pytest.fixture(scope="module")
def built(tmp_path_factory) -> Path:
    """One library built by the module into a temporary build folder (to copy from); its path."""
    build = tmp_path_factory.mktemp("kernel-build")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv(paths.BUILD_ENV, str(build))
        fused._reset()
        try:
            assert fused.available(), fused.why_unavailable()
            lib = fused.library_path()[0]
        finally:
            fused._reset()
    return lib


@pytest.fixture
def lib(built, tmp_path, monkeypatch) -> Path:
    """This test's $AIFPAPER_BUILD, holding a copy of the built library and its record; the library's path.
    The module's outcome and its warnings-once are fresh, and forgotten afterwards."""
    shutil.copytree(built.parent, tmp_path / "kernels")
    monkeypatch.setenv(paths.BUILD_ENV, str(tmp_path))
    monkeypatch.setattr(numerics, "_WARNED", set())
    fused._reset()
    yield tmp_path / "kernels" / built.name
    fused._reset()


def trusted(lib: Path, before: os.stat_result) -> None:
    """The library at `lib` is a regular file built anew (another file than `before`: the inode may be reused,
    the modification time is not), matching its record, with nothing else beside it."""
    st = os.lstat(lib)
    assert not lib.is_symlink() and lib.is_file()
    assert (st.st_ino, st.st_mtime_ns) != (before.st_ino, before.st_mtime_ns)
    assert native.recorded(lib) == native.sha256(lib) and native.untrusted(lib) is None
    assert sorted(p.name for p in lib.parent.iterdir()) == [lib.name, native.record_path(lib).name]


def load_in_child(lib: Path, reason: str) -> None:
    """The library `lib` (damaged) crashes a process that loads it unchecked; the module's own load in a
    subprocess exits 0, warns once naming the file and `reason`, and leaves a library built anew."""
    before = os.lstat(lib)
    raw = subprocess.run([sys.executable, "-c", RAW, str(lib)], capture_output=True, text=True, timeout=60)
    assert raw.returncode != 0  # a signal (negative) or a failed load: the damage is real
    child = subprocess.run([sys.executable, "-c", CHILD], capture_output=True, text=True, timeout=300)
    assert child.returncode == 0, (child.returncode, child.stderr[-2000:])
    assert child.stdout.split() == ["OK", str(lib)]
    warned = [line for line in child.stderr.splitlines() if "fused kernel's library" in line]
    assert len(warned) == 1 and str(lib) in warned[0] and reason in warned[0], child.stderr[-2000:]
    trusted(lib, before)


def test_built_library_has_its_record(built):
    digest = native.sha256(built)
    assert native.record_path(built).read_text() == f"{digest}  {built.name}\n"  # `sha256sum -c` reads it
    assert sorted(p.name for p in built.parent.iterdir()) == [built.name, f"{built.name}.sha256"]  # no temp file
    assert built.name == fused.library_path()[0].name  # keyed by the source, flags and compiler, not the folder


def test_truncated_library_is_rebuilt_not_loaded(lib):
    data = lib.read_bytes()
    lib.write_bytes(data[: len(data) // 2])
    load_in_child(lib, "does not match its recorded SHA-256")


def test_overwritten_library_is_rebuilt_not_loaded(lib):
    data = bytearray(lib.read_bytes())
    at = text_offset(bytes(data))
    data[at : at + 32] = b"\x0f\x0b" * 16  # 32 bytes of ud2 (SIGILL where run) over the start of the code
    lib.write_bytes(bytes(data))
    load_in_child(lib, "does not match its recorded SHA-256")


def test_planted_link_is_removed_not_followed(lib, tmp_path):
    """A link to an intact copy of the library (it matches the record): refused as a link, its target kept."""
    target = tmp_path / "elsewhere.so"
    shutil.copy2(lib, target)
    content = target.read_bytes()
    lib.unlink()
    lib.symlink_to(target)
    before = os.lstat(lib)
    with pytest.warns(RuntimeWarning, match="is a symbolic link") as seen:
        assert fused.available(), fused.why_unavailable()
    (w,) = [w for w in seen if "fused kernel's library" in str(w.message)]
    assert str(lib) in str(w.message) and "is a symbolic link" in str(w.message)
    assert target.read_bytes() == content and not target.is_symlink()
    trusted(lib, before)


def test_missing_record_means_a_rebuild(lib):
    native.record_path(lib).unlink()
    before = os.lstat(lib)
    with pytest.warns(RuntimeWarning, match=f"{lib.name} has no recorded SHA-256"):
        assert fused.available(), fused.why_unavailable()
    trusted(lib, before)


def test_another_users_library_is_rebuilt(lib, monkeypatch):
    """As if another user owned it (this user's id, as the module sees it, is another)."""
    uid = os.getuid()
    monkeypatch.setattr(os, "getuid", lambda: uid + 1)
    before = os.lstat(lib)
    with pytest.warns(RuntimeWarning, match=f"is owned by uid {uid}, not by this user"):
        assert fused.available(), fused.why_unavailable()
    monkeypatch.setattr(os, "getuid", lambda: uid)
    trusted(lib, before)


def test_failed_rebuild_falls_back_to_autograd(lib, monkeypatch):
    """A library without its record whose rebuild fails: not loaded, removed, and the reason reaches
    decoder_path. (Intact bytes: were it loaded after all, this process would not crash.)"""
    native.record_path(lib).unlink()
    run = subprocess.run

    def no_build(cmd, **kw):
        if "-shared" in cmd:
            return subprocess.CompletedProcess(cmd, 1, "", "fused.c: error: no space left on device")
        return run(cmd, **kw)

    monkeypatch.setattr(subprocess, "run", no_build)
    with pytest.warns(RuntimeWarning, match="has no recorded SHA-256"):
        assert not fused.available()
    why = fused.why_unavailable()
    assert str(lib) in why and "building it again failed" in why and "no space left on device" in why
    assert not os.path.lexists(lib)
    decoder = compact.HeatmapDecoder(V.VAEConfig())
    with pytest.warns(RuntimeWarning, match="the fused decoder kernel is not available"):
        assert model.decoder_path(decoder) == f"autograd ({why})"
