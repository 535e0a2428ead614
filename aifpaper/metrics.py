"""Reach, perception and object-permanence metrics of a trial log (thesis section 5, docs/model.md, Metrics).

A log is a DataFrame with one row per agent step; the metrics read only the columns ``true_u_<k>, true_v_<k>``
(true projection of object k) and ``est_u_<k>, est_v_<k>`` (believed position), in pixels of the 32 x 32 image
whose centre is (16, 16). Times are 0-based row indices of the log. Two definitions are offered:

* ``"original"``: the author's ``plot.py``. Perception error, perception stability and OPM use the difference
  of *radial* distances |r - rho|, with r = ||true - c|| and rho = ||est - c||. Reproduces the author's
  ``.txt`` summaries (on the original logs without their last row, see ``aifpaper.reference.load``).
* ``"vector"``: the thesis text. The same fields use the L2 distance e = ||true - est||.

Reach fields (they involve only the true position) and the angle std are the same under both definitions.
This module reads logs only; it imports nothing of the model.
"""

from collections.abc import Iterable, Mapping, Sequence

import numpy as np
import pandas as pd

DEFINITIONS = ("original", "vector")
Point = tuple[float, float]  # (u, v), px
CENTER: Point = (16.0, 16.0)  # image centre
KEYS = (
    "reach_error",
    "reach_time",
    "reach_stability",
    "perception_error",
    "perception_stability",
    "perception_error_other",
    "perception_stability_other",
    "opm",
    "angle_std_other",
)

# -----------------------------------------------------------------------------
# per-row quantities


REACH_PX = 1.5
"""A target counts as reached within this radial distance of the image centre, px (the author's threshold)."""


def phases(log: pd.DataFrame) -> list[tuple[int, int, int]]:
    """Attention phases of a log as (start row, end row exclusive, attended object): runs of equal values of
    its `attended` column."""
    att = log["attended"].to_numpy()
    cuts = [0, *(np.flatnonzero(np.diff(att) != 0) + 1).tolist(), len(att)]
    return [(s, e, int(att[s])) for s, e in zip(cuts[:-1], cuts[1:])]


def steps_to_reach(
    log: pd.DataFrame, k: int, start: int = 0, end: int | None = None, center: Point = CENTER
) -> int | None:
    """Rows after row `start` until object k's true projection is first within REACH_PX of the image
    centre (`center`, px: the thesis camera's by default), looking up to row `end` (exclusive); None if it
    never is."""
    hit = np.flatnonzero(radial(log, k, "true", center)[start:end] <= REACH_PX)
    return int(hit[0]) if hit.size else None


def _columns(k: int, which: str) -> list[str]:
    if which not in ("true", "est"):
        raise ValueError(f"which must be 'true' or 'est', got {which!r}")
    return [f"{which}_u_{k}", f"{which}_v_{k}"]


def position(log: pd.DataFrame, k: int, which: str = "true") -> np.ndarray:
    """(T, 2) float array of the true or believed (u, v) position of object k, px."""
    return log[_columns(k, which)].to_numpy(dtype=np.float64)


def radial(log: pd.DataFrame, k: int, which: str = "true", center: Point = CENTER) -> np.ndarray:
    """(T,) distance of object k's true or believed position from the image centre, px."""
    return np.linalg.norm(position(log, k, which) - np.asarray(center, dtype=np.float64), axis=1)


def perception_distance(log: pd.DataFrame, k: int, definition: str = "original", center: Point = CENTER) -> np.ndarray:
    """(T,) per-step perception error of object k, px: |r - rho| ("original") or ||true - est|| ("vector")."""
    _check_definition(definition)
    if definition == "original":
        return np.abs(radial(log, k, "true", center) - radial(log, k, "est", center))
    return np.linalg.norm(position(log, k, "true") - position(log, k, "est"), axis=1)


def angle(log: pd.DataFrame, k: int, center: Point = CENTER) -> np.ndarray:
    """(T,) angle between (true - c) and (est - c) of object k, radians in [0, pi]; NaN where either is 0.

    Computed as the author did: arccos of the normalised dot product (clipped to [-1, 1] against rounding).
    """
    c = np.asarray(center, dtype=np.float64)
    a, b = position(log, k, "true") - c, position(log, k, "est") - c
    norms = np.linalg.norm(a, axis=1) * np.linalg.norm(b, axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        cos = np.sum(a * b, axis=1) / norms
    cos[norms == 0] = np.nan
    return np.arccos(np.clip(cos, -1.0, 1.0))


def time_out_of_view(log: pd.DataFrame, k: int, radius_px: float = 16.0, center: Point = CENTER) -> int | None:
    """First row where object k's true radial distance is >= radius_px (left the view), else None."""
    return _first(radial(log, k, "true", center) >= radius_px)


# -----------------------------------------------------------------------------
# scalar metrics


def _first(mask: np.ndarray) -> int | None:
    """Index of the first True in mask, None if there is none."""
    hits = np.flatnonzero(mask)
    return int(hits[0]) if hits.size else None


def _std_from(x: np.ndarray, t0: int | None) -> float | None:
    """Population std of x[t0:], None if t0 is None."""
    return None if t0 is None else float(np.std(x[t0:]))


def _opm(e: np.ndarray) -> float:
    """Object permanence metric: mean over all steps of 1/e, 1/px; inf if any e is 0."""
    with np.errstate(divide="ignore"):
        return float(np.mean(1.0 / e))


def _angle_std(log: pd.DataFrame, k: int, center) -> float | None:
    """Population std over steps of angle(); steps where the angle is undefined are skipped."""
    a = angle(log, k, center)
    a = a[~np.isnan(a)]
    return float(np.std(a)) if a.size else None


def _target_metrics(log, k, definition, center, reach_radius_px, perception_radius_px) -> dict:
    r = radial(log, k, "true", center)
    e = perception_distance(log, k, definition, center)
    reach_time = _first(r <= reach_radius_px)
    return {
        "reach_error": float(r[-1]),
        "reach_time": reach_time,
        "reach_stability": _std_from(r, reach_time),
        "perception_error": float(e[-1]),
        "perception_stability": _std_from(e, _first(e <= perception_radius_px)),
    }


def _other_metrics(log, k, definition, center, perception_radius_px) -> dict:
    e = perception_distance(log, k, definition, center)
    return {
        "perception_error_other": float(e[-1]),
        "perception_stability_other": _std_from(e, _first(e <= perception_radius_px)),
        "opm": _opm(e),
        "angle_std_other": _angle_std(log, k, center),
    }


def _check_definition(definition: str) -> None:
    if definition not in DEFINITIONS:
        raise ValueError(f"unknown definition {definition!r}; valid: {', '.join(DEFINITIONS)}")


def _check_log(log: pd.DataFrame, target: int, other: int | None, others: Sequence[int] = ()) -> None:
    if len(log) == 0:
        raise ValueError("log is empty (0 rows)")
    if other is not None and other == target:
        raise ValueError(f"target and other must differ, both are {target}")
    if target in others:
        raise ValueError(f"others = {list(others)} contains the target {target}: every other object must differ")
    objects = [target, *others] if other is None else [target, other, *others]
    needed = [c for k in objects for which in ("true", "est") for c in _columns(k, which)]
    missing = [c for c in needed if c not in log.columns]
    if missing:
        raise ValueError(f"log lacks column(s) {', '.join(missing)}")


def summarize(
    log: pd.DataFrame,
    target: int = 0,
    other: int | None = 1,
    definition: str = "original",
    center: Point = CENTER,
    reach_radius_px: float = REACH_PX,
    perception_radius_px: float = 1.0,
    others: Sequence[int] = (),
) -> dict:
    """Thesis metrics of one log, over all of its rows (dropping rows is the loader's job).

    Target fields: reach_error (r(T-1), px), reach_time (first row with r <= reach_radius_px),
    reach_stability (population std of r from reach_time on, px), perception_error (e(T-1), px),
    perception_stability (population std of e from the first row with e <= perception_radius_px on, px).
    Other-object fields: perception_error_other, perception_stability_other (as for the target), opm (mean of
    1/e, 1/px; inf if any e is 0) and angle_std_other (std of the angle between the true and the believed
    direction from the centre, rad).
    r is the true distance from the centre; e is |r - rho| ("original") or ||true - est|| ("vector").
    others: more non-target objects (K > 2), each scored like `other` under its own names, the four
    other-object fields with the suffix _<k> (`other_keys`): perception_error_other_2, opm_2, ...
    Undefined values (never reached, other is None, ...) are None; the rest are python int / float.
    """
    _check_definition(definition)
    others = [int(k) for k in others]
    _check_log(log, target, other, others)
    out = _target_metrics(log, target, definition, center, reach_radius_px, perception_radius_px)
    if other is None:
        out.update(dict.fromkeys(KEYS[5:]))
    else:
        out.update(_other_metrics(log, other, definition, center, perception_radius_px))
    for k in others:
        fields = _other_metrics(log, k, definition, center, perception_radius_px)
        out.update({f"{key}_{k}": value for key, value in fields.items()})
    return out


def other_keys(k: int) -> tuple[str, ...]:
    """The names of object k's other-object fields in summarize(..., others=[k]): KEYS[5:] with suffix _k."""
    return tuple(f"{key}_{k}" for key in KEYS[5:])


def author_summary(log: pd.DataFrame) -> list:
    """The 12 fields of the author's data/<name>.txt for a two-ball log, in the .txt order.

    red/blue reach error, red/blue reach time, red/blue reach stability, red/blue perception error, red/blue
    perception stability, blue angle std, OPM (of blue); "original" definition, red taken as the target.
    """
    red = summarize(log, target=0, other=1, definition="original")
    blue = summarize(log, target=1, other=0, definition="original")
    fields = ("reach_error", "reach_time", "reach_stability", "perception_error", "perception_stability")
    pairs = [value for f in fields for value in (red[f], blue[f])]
    return pairs + [red["angle_std_other"], red["opm"]]


# -----------------------------------------------------------------------------
# many logs


def summarize_many(
    logs: Iterable[pd.DataFrame] | Mapping[str, pd.DataFrame],
    attrs: Sequence[str] = ("name", "seed"),
    **kwargs,
) -> pd.DataFrame:
    """One row of summarize(log, **kwargs) per log.

    With a mapping, its keys go into a "label" column. The scalar log.attrs entries named in attrs (where
    present) are copied into columns of the same name. Undefined metrics become NaN.
    """
    items = logs.items() if isinstance(logs, Mapping) else ((None, log) for log in logs)
    rows = []
    for label, log in items:
        row = {} if label is None else {"label": label}
        row.update({a: log.attrs[a] for a in attrs if a in log.attrs and np.isscalar(log.attrs[a])})
        row.update(summarize(log, **kwargs))
        rows.append(row)
    df = pd.DataFrame(rows, columns=None if rows else list(KEYS))
    numeric = list(KEYS) + [c for c in df.columns if c not in KEYS and c.rsplit("_", 1)[0] in KEYS[5:]]
    df[numeric] = df[numeric].astype(np.float64)  # None -> NaN, also in all-None columns
    return df


def mean_sd_table(
    df: pd.DataFrame, by: str | Sequence[str] | None, metrics: Sequence[str] = KEYS, ddof: int = 1
) -> pd.DataFrame:
    """Mean and sd (ddof=1, over the rows of each group, e.g. seeds) of each metric, NaN ignored.

    Returns one row per group of `by` (one row in all when by is None), with the `by` columns followed by
    <metric>_mean and <metric>_sd for each metric in order.
    """
    values = df[list(metrics)].astype(np.float64)
    if by is None:
        groups = values.groupby(np.zeros(len(df), dtype=int))
    else:
        by = [by] if isinstance(by, str) else list(by)
        groups = values.groupby([df[b] for b in by], sort=True)
    mean, sd = groups.mean(), groups.std(ddof=ddof)
    columns = {f"{m}_{s}": part[m] for m in metrics for s, part in (("mean", mean), ("sd", sd))}
    table = pd.DataFrame(columns)
    return table.reset_index(drop=True) if by is None else table.reset_index()
