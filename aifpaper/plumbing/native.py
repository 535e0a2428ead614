"""The package's C libraries (the fused decoder kernel; render.c, agent.c and worlds.c): compiled on first use,
checked before every load.

Build: gcc (else cc) compiles a shipped source into build("kernels")/<stem>-<hash>.so (paths.build, so
$AIFPAPER_BUILD relocates it; a few seconds). The hash covers the source, the flags, `gcc --version` and the
machine type, so a stale library is never loaded. The library is compiled into a private temporary file in its
folder and renamed into place, then its SHA-256 is written beside it (<name>.sha256, in the format of
`sha256sum`, also by a rename).

Trust: before loading, `untrusted` checks the file without following links: a symbolic link, anything but a
regular file, a file another user owns, or one with no recorded SHA-256 or other bytes than recorded (a
truncated or overwritten library, which would kill the process with SIGBUS or SIGILL when loaded) is removed (a
link itself, never its target) and built again, with one warning naming the file and the reason. This guards
against corruption and against files planted by other users, not against a process of this user that rewrites
the folder between the check and the load.
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import platform
import shutil
import stat
import subprocess
from collections.abc import Callable, Sequence
from pathlib import Path

from . import atomic, paths


def compiler() -> tuple[str, str]:
    """(path, first line of --version) of gcc, else cc; FileNotFoundError where neither runs."""
    for name in ("gcc", "cc"):
        exe = shutil.which(name)
        if exe:
            out = subprocess.run([exe, "--version"], capture_output=True, text=True, timeout=30, check=True)
            return exe, out.stdout.splitlines()[0] if out.stdout else ""
    raise FileNotFoundError("no C compiler (gcc or cc) on PATH")


def library_path(source: Path, flags: Sequence[str]) -> tuple[Path, list[str]]:
    """Where the library of `source` built with `flags` by this compiler for this machine lives, and the compile
    command (source last)."""
    exe, version = compiler()
    parts = [source.read_text(), " ".join(flags), version, platform.machine()]
    key = hashlib.sha256("\n".join(parts).encode()).hexdigest()[:16]
    return paths.build("kernels", f"{source.stem}-{key}.so"), [exe, *flags, str(source)]


def record_path(path: Path) -> Path:
    """Where the SHA-256 of the library at `path` is recorded: <name>.sha256 beside it."""
    return path.with_name(f"{path.name}.sha256")


def sha256(path: str | os.PathLike) -> str:
    """The SHA-256 of a file's bytes, in hex."""
    with open(path, "rb") as f:
        return hashlib.file_digest(f, "sha256").hexdigest()


def _owner(st: os.stat_result) -> str | None:
    """Why a file of this status is not this user's (None: it is, or the platform has no user ids)."""
    if hasattr(os, "getuid") and st.st_uid != os.getuid():
        return f"is owned by uid {st.st_uid}, not by this user (uid {os.getuid()})"
    return None


def recorded(path: Path) -> str | None:
    """The SHA-256 recorded for the library at `path`, or None where there is no record this user wrote (a
    missing, linked, foreign or malformed <name>.sha256)."""
    record = record_path(path)
    try:
        st = os.lstat(record)
        text = record.read_text() if stat.S_ISREG(st.st_mode) and _owner(st) is None else ""
    except (OSError, UnicodeDecodeError):
        return None
    digest = text.split()[0].lower() if text.split() else ""
    return digest if len(digest) == 64 and all(c in "0123456789abcdef" for c in digest) else None


def untrusted(path: Path) -> str | None:
    """Why the library at `path` (which exists, perhaps as a dangling link) must not be loaded, or None: a
    symbolic link, not a regular file, another user's file, no recorded SHA-256, or not the bytes recorded.
    Never follows a link."""
    st = os.lstat(path)
    if stat.S_ISLNK(st.st_mode):
        return "is a symbolic link"
    if not stat.S_ISREG(st.st_mode):
        return "is not a regular file"
    if (why := _owner(st)) is not None:
        return why
    digest = recorded(path)
    if digest is None:
        return f"has no recorded SHA-256 ({record_path(path).name})"
    if sha256(path) != digest:
        return f"does not match its recorded SHA-256 ({record_path(path).name}): truncated or overwritten"
    return None


def _remove(path: Path) -> None:
    """Remove what is at `path`: a link itself (never its target), a file, or a folder; gone already is fine."""
    try:
        if stat.S_ISDIR(os.lstat(path).st_mode):
            shutil.rmtree(path)
        else:
            os.unlink(path)
    except FileNotFoundError:
        pass  # another process removed it first


def _build(path: Path, cmd: list[str]) -> None:
    """Compile the library into a private temporary file beside `path` (atomic.write: mkstemp in that
    folder, then a rename), then record its SHA-256 in record_path(path), also by a rename."""
    digest = []

    def compile_to(tmp: str) -> None:
        out = subprocess.run([*cmd[:-1], "-o", tmp, cmd[-1]], capture_output=True, text=True, timeout=300)
        if out.returncode:
            raise RuntimeError(f"{' '.join(cmd)} failed: {out.stderr.strip()[-2000:]}")
        digest.append(sha256(tmp))

    atomic.write(path, compile_to)
    atomic.write_text(record_path(path), f"{digest[0]}  {path.name}\n")


def load(source: Path, flags: Sequence[str], what: str, warn: Callable[[str, str], None]) -> ctypes.CDLL:
    """The library of `source` built with `flags`: built unless present and trusted (`untrusted`: else removed,
    warn(key, message) called with a message that names it as `what` and says why, and built again), then
    loaded. Raises where the build fails."""
    path, cmd = library_path(source, flags)
    if not os.path.lexists(path):
        _build(path, cmd)
    elif (why := untrusted(path)) is not None:
        warn(f"native-untrusted:{path}", f"aifpaper: {what} {path} {why}; removing it and building it again")
        _remove(path)
        try:
            _build(path, cmd)
        except Exception as err:
            raise RuntimeError(f"{path} {why}, was removed, and building it again failed: {err}") from err
    return ctypes.CDLL(str(path))


def torch_symbol(name: str) -> int:
    """The address of a function that the loaded libtorch_cpu exports (its Sleef and MKL routines, which ATen's
    CPU kernels call), so that compiled code calls the very function torch does; AttributeError where absent."""
    import torch

    lib = ctypes.CDLL(str(Path(torch.__file__).parent / "lib" / "libtorch_cpu.so"))  # already loaded: no new copy
    return ctypes.cast(getattr(lib, name), ctypes.c_void_p).value


class Library:
    """A shipped C source's library, built, checked and loaded on first use (`load`), the outcome (the library,
    or why there is none) kept for the process. declare(lib) sets the functions' argument and result types and
    may do one-time setup; any exception in building, loading or declaring makes the library unavailable."""

    def __init__(self, source: Path, flags: Sequence[str], what: str, warn: Callable[[str, str], None],
                 declare: Callable[[ctypes.CDLL], None]):  # fmt: skip
        self.source, self.flags, self.what, self.warn, self.declare = source, tuple(flags), what, warn, declare
        self._state: dict = {}

    def get(self) -> ctypes.CDLL | None:
        """The loaded library, or None where it cannot be had here (`why` says why)."""
        if "lib" not in self._state:
            try:
                lib = load(self.source, self.flags, self.what, self.warn)
                self.declare(lib)
                self._state.update(lib=lib, why=None)
            except Exception as err:  # no compiler, a compile error, an unwritable cache, a missing symbol
                self._state.update(lib=None, why=f"{type(err).__name__}: {err}")
        return self._state["lib"]

    def why(self) -> str | None:
        """Why `get` gives None (building it if not tried yet), or None where the library is there."""
        return None if self.get() is not None else self._state["why"]

    def forget(self, why: str | None = None) -> None:
        """Forget the outcome (the next `get` builds again), or with `why`, make the library unavailable for it."""
        self._state = {} if why is None else {"lib": None, "why": why}
