"""Cache keys that cannot go stale, and cache entries that carry their own checksum.

Every cache key (sweep cells, dataset collections) holds `source_hash()`, a hash of the package's own source
files, instead of the version string: an edit to any code that could change a result makes new keys, and
old entries are simply never read again. Every JSON entry is {"key", "sha256", "data"}, the SHA-256 taken
over the key and the data, and `read_json` trusts an entry only when all of it checks out.
"""

from __future__ import annotations

import functools
import hashlib
import json
import math
import warnings
from collections.abc import Iterable, Mapping
from pathlib import Path

import numpy as np

from . import atomic, paths


def jsonable(x):
    """A JSON-friendly copy: mappings with str keys, sequences and arrays as lists, numpy scalars as Python
    numbers, NaN as None (strict JSON has no NaN), containers recursively."""
    if isinstance(x, Mapping):
        return {str(k): jsonable(v) for k, v in x.items()}
    if isinstance(x, list | tuple | np.ndarray):
        return [jsonable(v) for v in x]
    if isinstance(x, float | np.floating):
        return None if math.isnan(x) else float(x)
    if isinstance(x, np.generic):
        return x.item()
    return x


PACKAGE = paths.PACKAGE
"""The package's source folder (aifpaper/), whose *.py files key every cache."""


def source_hash(root: str | Path | None = None) -> str:
    """SHA-256 (first 16 hex digits) of every *.py and *.c file under `root` (default: this package, computed
    once per process), each by its path relative to `root` and its bytes."""
    return _own_source_hash() if root is None else _tree_hash(Path(root))


@functools.cache
def _own_source_hash() -> str:
    return _tree_hash(PACKAGE)


def _tree_hash(root: Path) -> str:
    h = hashlib.sha256()
    for f in sorted([*root.rglob("*.py"), *root.rglob("*.c")]):
        h.update(f.relative_to(root).as_posix().encode() + b"\0")
        h.update(f.read_bytes())
        h.update(b"\0")
    return h.hexdigest()[:16]


def _digest(key: str, data) -> str:
    blob = json.dumps({"key": key, "data": data}, sort_keys=True)
    return hashlib.sha256(blob.encode()).hexdigest()


def write_json(path: str | Path, key: str, data: dict) -> None:
    """Write one entry atomically: {"key": key, "sha256": SHA-256 of key and data (as sorted-key JSON),
    "data": data}."""
    entry = {"key": key, "sha256": _digest(key, data), "data": data}
    atomic.write_text(path, json.dumps(entry))  # data in its own order: rows come back with their columns


def read_json(path: str | Path, key: str, required: Iterable[str] = ()) -> dict | None:
    """The data of an entry written by write_json, or None when there is none.

    An entry that is unreadable, not UTF-8, not JSON, for another key, fails its checksum or lacks one of
    the `required` fields is removed with a warning naming the file, and None is returned (the caller
    recomputes it)."""
    path = Path(path)
    if not path.exists():
        return None
    try:
        entry = json.loads(path.read_bytes().decode("utf-8"))
        problem = _problem(entry, key, tuple(required))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        problem = f"unreadable ({type(err).__name__})"
    if problem is None:
        return entry["data"]
    warnings.warn(f"cache entry {path} is {problem}; removed it, recomputing", stacklevel=2)
    path.unlink(missing_ok=True)
    return None


def _problem(entry, key: str, required: tuple[str, ...]) -> str | None:
    if not isinstance(entry, dict) or not isinstance(entry.get("data"), dict):
        return "not an entry of this cache"
    if entry.get("key") != key:
        return f"for another key ({entry.get('key')!r})"
    if entry.get("sha256") != _digest(key, entry["data"]):
        return "corrupt or edited (checksum mismatch)"
    missing = [k for k in required if k not in entry["data"]]
    if missing:
        return f"missing the fields {missing}"
    return None
