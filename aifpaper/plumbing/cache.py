"""Cache keys that cannot go stale, and cache entries that carry their own checksum.

Every cache key (sweep cells, dataset collections) holds `source_hash()`, a hash of the package's own source
files, instead of the version string: an edit to any code that could change a result makes new keys, and
old entries are simply never read again. Every JSON entry is {"key", "sha256", "data"}, the SHA-256 taken
over the key and the data, and `read_json` trusts an entry only when all of it checks out and its data passes
the caller's schema check (for sweep rows, `sweep_row`: types, allowed values and bounds that no computed row
can exceed).

The checksum catches accidental damage (a flipped byte, a truncated file, a hand edit); the schema check also
catches a forged entry whose checksum was recomputed, as long as the forged value is implausible (a reach
error of 12345 px, steps = "sixty"). Neither catches a plausible forgery: the checksum holds no secret.
"""

from __future__ import annotations

import functools
import hashlib
import json
import math
import shutil
import warnings
from collections.abc import Callable, Iterable, Mapping, Sequence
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


def read_json(
    path: str | Path,
    key: str,
    required: Iterable[str] = (),
    check: Callable[[Mapping], str | None] | None = None,
    root: str | Path | None = None,
) -> dict | None:
    """The data of an entry written by write_json, or None when there is none.

    An entry that is unreadable, not UTF-8, not JSON, not a regular file, for another key, fails its checksum,
    lacks one of the `required` fields or fails `check` (data -> None when it is plausible, else the reason,
    e.g. sweep_row) is removed with one warning naming the file and the reason, and None is returned (the
    caller recomputes it). A folder in the entry's place is removed with everything in it (a link to a folder:
    the link alone), with a warning saying so, only when it lies inside the cache folder `root` (default: the
    entry's own folder); otherwise ValueError naming it, and nothing is removed."""
    path = Path(path)
    if not path.exists():
        return None
    if path.is_dir():
        _remove_folder(path, Path(root) if root is not None else path.parent)
        return None
    if not path.is_file():
        problem = "not a regular file"  # a FIFO would block the read
    else:
        try:
            entry = json.loads(path.read_bytes().decode("utf-8"))
            problem = _problem(entry, key, tuple(required))
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
            problem = f"unreadable ({type(err).__name__})"
        if problem is None and check is not None:
            reason = check(entry["data"])
            problem = None if reason is None else f"implausible ({reason})"
    if problem is None:
        return entry["data"]
    warnings.warn(f"cache entry {path} is {problem}; removed it, recomputing", stacklevel=2)
    path.unlink(missing_ok=True)
    return None


def _remove_folder(path: Path, root: Path) -> None:
    """Remove a folder found where a cache entry belongs, if it lies inside the cache folder `root`."""
    real, top = path.resolve(), root.resolve()
    link = f" (a link to {real})" if path.is_symlink() else ""
    if top not in real.parents:
        raise ValueError(
            f"cache entry {path} is a folder{link} outside the cache folder {root}; not removed: move it away and rerun"
        )
    if path.is_symlink():
        warnings.warn(f"cache entry {path} is a link to the folder {real}; removed the link, recomputing", stacklevel=3)
        path.unlink()
    else:
        warnings.warn(
            f"cache entry {path} is a folder, not a file; removed it and everything in it (it is inside the cache "
            f"folder {root}), recomputing",
            stacklevel=3,
        )
        shutil.rmtree(path)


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


# --------------------------------------------------------------------------------------------------------
# What a sweep row may hold


STATUSES = ("ok", "diverged")
"""The statuses of a sweep row: "ok", or "diverged" (trial.run_trials with on_divergence="mark")."""
ROW_FIELDS = ("status", "error", "steps", "numerics")
"""The fields of a sweep row besides its metrics (sweep.summarize_log and run_batch)."""
REACH_FIELDS = ("reach_error", "reach_stability")
"""Metrics of the true distance r from the image centre (px): in [0, reach_max_px] (the std of values in
[0, R] is at most R / 2, so R bounds reach_stability with room to spare)."""
INDEX_FIELDS = ("reach_time",)
"""Metrics that are a row of the log: integers in [0, steps)."""
DISTANCE_FIELDS = ("perception_error", "perception_stability", "perception_error_other", "perception_stability_other")
"""Metrics of perception distances and their stds (px): finite and >= 0, with no upper bound, since a belief
may run arbitrarily far (finite) from the image before it diverges."""
RATE_FIELDS = ("opm",)
"""Mean of 1 / perception distance (1/px): in [0, inf], inf when one distance is exactly 0 (metrics._opm)."""
ANGLE_FIELDS = ("angle_std_other",)
"""Metrics of the std of an angle in [0, pi] (rad): in [0, ANGLE_STD_MAX]."""
ANGLE_STD_MAX = math.pi
"""Upper bound of ANGLE_FIELDS, rad: the std of angles in [0, pi] is at most pi / 2; pi leaves room."""
ALWAYS_DEFINED = ("reach_error", "perception_error")
"""Metrics that are a number on every row of status "ok" with steps >= 1 (both definitions)."""


def reach_max_px(clip_px: tuple[float, float], center: tuple[float, float]) -> float:
    """The farthest a true projection can lie from `center`, px: true positions are clipped to clip_px on both
    axes (camera.clip, decision 2), so the distance to the farthest corner of that square (36.77 px for the
    thesis camera's (-10, 42) and the centre (16, 16))."""
    lo, hi = clip_px
    return math.hypot(max(abs(lo - center[0]), abs(hi - center[0])), max(abs(lo - center[1]), abs(hi - center[1])))


def _whole(x) -> bool:
    return isinstance(x, int) and not isinstance(x, bool)


def _number(x) -> bool:
    return isinstance(x, int | float) and not isinstance(x, bool)


def sweep_row(
    fields: Sequence[str], steps_max: int, reach_px: float, record_fields: Sequence[str]
) -> Callable[[Mapping], str | None]:
    """The schema check of one cached sweep row, for read_json: row -> None when it is one a sweep could have
    computed, else the reason. fields: every field of the row (sweep.REQUIRED): ROW_FIELDS and the metrics,
    each a metrics.KEYS name with an optional "_vector" suffix. steps_max: the trial's length (a log has at
    most that many rows). reach_px: the bound of the reach metrics (reach_max_px of the trial's camera).
    record_fields: the keys of a numerics record (aifpaper.numerics.FIELDS; plumbing imports no model module).

    Rules: exactly `fields`, no other; "status" one of STATUSES; "error" None when "ok", a string otherwise;
    "steps" an integer (not a bool) in [0, steps_max]; "numerics" a dict with exactly the keys
    record_fields, every value a string; every metric None where it is undefined (and on every row not
    "ok" or of 0 steps; ALWAYS_DEFINED never None otherwise), else an int or float (not a bool or a string),
    not NaN, finite (RATE_FIELDS may be inf), within its bounds: REACH_FIELDS [0, reach_px] px, INDEX_FIELDS
    an integer in [0, steps), DISTANCE_FIELDS >= 0 px, RATE_FIELDS >= 0 1/px, ANGLE_FIELDS
    [0, ANGLE_STD_MAX] rad; a metric of another name only finite. Bounds allow 1e-9 relative for rounding.
    """
    fields, record_fields = tuple(fields), tuple(record_fields)
    metric_fields = [f for f in fields if f not in ROW_FIELDS]

    def check(row: Mapping) -> str | None:
        missing = [f for f in fields if f not in row]
        if missing:
            return f"missing the fields {missing}"
        extra = sorted(set(row) - set(fields))
        if extra:
            return f"holding fields no sweep row has: {extra}"
        status, error, steps, record = row["status"], row["error"], row["steps"], row["numerics"]
        if not isinstance(status, str) or status not in STATUSES:
            return f"status = {status!r}, not one of {', '.join(map(repr, STATUSES))}"
        if (status == "ok") != (error is None) or not (error is None or isinstance(error, str)):
            return f"error = {error!r} on a row of status {status!r} (None when 'ok', else a string)"
        if not _whole(steps) or not 0 <= steps <= steps_max:
            return f"steps = {steps!r}, not an integer in [0, {steps_max}]"
        if not isinstance(record, dict):
            return f"numerics = {record!r}, not a record of numerics.FIELDS"
        lacks, unknown = [k for k in record_fields if k not in record], sorted(set(record) - set(record_fields))
        if lacks:
            return f"numerics lacking the fields {lacks}"
        if unknown:
            return f"numerics holding fields numerics.FIELDS does not have: {unknown}"
        odd = [k for k, v in record.items() if not isinstance(v, str)]
        if odd:
            return f"numerics with values that are not strings: {odd}"
        undefined = status != "ok" or steps == 0
        for name in metric_fields:
            problem = _metric_problem(name, row[name], undefined, steps, reach_px)
            if problem is not None:
                return problem
        return None

    return check


def _metric_problem(name: str, v, undefined: bool, steps: int, reach_px: float) -> str | None:
    base = name.removesuffix("_vector")
    if v is None:
        if base in ALWAYS_DEFINED and not undefined:
            return f"{name} = None on a completed trial of {steps} steps"
        return None
    if undefined:
        return f"{name} = {v!r} on a row with no metrics (status not 'ok', or 0 steps)"
    if not _number(v):
        return f"{name} = {v!r}, not a number"
    if math.isnan(v) or (math.isinf(v) and not (base in RATE_FIELDS and v > 0)):
        return f"{name} = {v!r}, not finite"
    slack = 1 + 1e-9
    if base in INDEX_FIELDS:
        return None if _whole(v) and 0 <= v < steps else f"{name} = {v!r}, not an integer in [0, {steps})"
    if base in REACH_FIELDS:
        return None if 0 <= v <= reach_px * slack else f"{name} = {v!r} is outside [0, {reach_px:.4g}] px"
    if base in DISTANCE_FIELDS or base in RATE_FIELDS:
        return None if v >= 0 else f"{name} = {v!r} is negative"
    if base in ANGLE_FIELDS:
        return None if 0 <= v <= ANGLE_STD_MAX * slack else f"{name} = {v!r} is outside [0, pi] rad"
    return None
