"""Validation of config fields: a ValueError naming the field, the value and the valid range (issue 7)."""

from __future__ import annotations

import math

import numpy as np


def number(owner: str, name: str, value, lo=-math.inf, hi=math.inf, lo_open=False, hi_open=False, unit="") -> None:
    """`owner.name` must be a finite number in [lo, hi] (open ends as asked); `unit` is appended to the message."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        v = math.nan
    ok = not isinstance(value, bool) and math.isfinite(v)
    ok = ok and (v > lo if lo_open else v >= lo) and (v < hi if hi_open else v <= hi)
    if not ok:
        lb, rb = "(" if lo_open or lo == -math.inf else "[", ")" if hi_open or hi == math.inf else "]"
        raise ValueError(f"{owner}.{name} = {value!r} is outside the valid range {lb}{lo}, {hi}{rb}{unit}")


def integer(owner: str, name: str, value, lo: int | None = None) -> None:
    """`owner.name` must be an integer (not a bool), at least `lo` when given."""
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or (lo is not None and value < lo):
        valid = "an integer" + (f" >= {lo}" if lo is not None else "")
        raise ValueError(f"{owner}.{name} = {value!r} is outside the valid range: {valid}")
