"""Atomic file writes: a temporary file in the target's folder, then a rename, so an interrupt never leaves a
half-written file that a later run would trust (docs/decisions.md, decision 31)."""

from __future__ import annotations

import os
import tempfile
from collections.abc import Callable
from pathlib import Path


def write(path: str | os.PathLike, writer: Callable[[str], object]) -> Path:
    """Call writer(tmp) on a temporary path beside `path` (same suffix), then rename it onto `path`.

    On any exception, KeyboardInterrupt included, the temporary file is removed and `path` is untouched.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.stem}-", suffix=path.suffix)
    os.close(fd)
    try:
        writer(tmp)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)  # mkstemp makes 0600 files; give the usual permissions
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)
    return path


def write_text(path: str | os.PathLike, text: str) -> Path:
    """Write a text file atomically."""
    return write(path, lambda tmp: Path(tmp).write_text(text))
