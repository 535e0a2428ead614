"""Validation of config fields: a ValueError naming the field, the value and the valid range."""

from __future__ import annotations

import math

import numpy as np


def is_real(value) -> bool:
    """True for a real number: int, float or a numpy real scalar, not a bool (nor a str, a complex, ...)."""
    real = isinstance(value, int | float | np.number) and not isinstance(value, np.complexfloating)
    return real and not isinstance(value, bool | np.bool_)


def number(owner: str, name: str, value, lo=-math.inf, hi=math.inf, lo_open=False, hi_open=False, unit="") -> None:
    """`owner.name` must be a finite real number in [lo, hi] (open ends as asked); `unit` is appended to the
    message. Strings ("0.2") and bools are rejected, not converted."""
    lb, rb = "(" if lo_open or lo == -math.inf else "[", ")" if hi_open or hi == math.inf else "]"
    valid = f"{lb}{lo}, {hi}{rb}{unit}"
    if not is_real(value):
        raise ValueError(f"{owner}.{name} = {value!r} is a {type(value).__name__}, not a number; valid range {valid}")
    v = float(value)
    ok = math.isfinite(v) and (v > lo if lo_open else v >= lo) and (v < hi if hi_open else v <= hi)
    if not ok:
        raise ValueError(f"{owner}.{name} = {value!r} is outside the valid range {valid}")


def integer(owner: str, name: str, value, lo: int | None = None, unit: str = "") -> None:
    """`owner.name` must be an integer (not a bool), at least `lo` when given; `unit` ends the message."""
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or (lo is not None and value < lo):
        valid = "an integer" + (f" >= {lo}" if lo is not None else "") + unit
        raise ValueError(f"{owner}.{name} = {value!r} is outside the valid range: {valid}")


def index(owner: str, name: str, value, n: int) -> None:
    """`owner.name` must be an integer index into n objects, [0, n - 1] (not a bool)."""
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or not 0 <= value < n:
        raise ValueError(f"{owner}.{name} = {value!r} is outside the valid range: an integer in [0, {n - 1}]")


def reals(owner: str, name: str, values, n: int | None = None, lo=-math.inf, hi=math.inf) -> tuple[float, ...]:
    """`owner.name` must be a non-empty sequence of finite real numbers in [lo, hi] (exactly n of them when
    given); returns them as floats. Strings and bools are rejected, not converted."""
    count = f"{n} " if n is not None else "one or more "
    valid = f"{count}finite numbers in [{lo}, {hi}]"
    try:
        vals = tuple(values)
    except TypeError:
        vals = None
    ok = vals is not None and len(vals) > 0 and (n is None or len(vals) == n)
    if ok:
        ok = all(is_real(v) and math.isfinite(float(v)) and lo <= float(v) <= hi for v in vals)
    if not ok:
        raise ValueError(f"{owner}.{name} = {values!r} is outside the valid range: {valid}")
    return tuple(float(v) for v in vals)


def choice(owner: str, name: str, value, valid) -> None:
    """`owner.name` must be one of `valid`."""
    if value not in valid:
        raise ValueError(f"{owner}.{name} = {value!r} is not one of {list(valid)}")


def flag(value) -> bool:
    """A boolean as a table holds it: a bool, or "True" / "1" read back from a CSV; anything else is False."""
    return str(value).lower() in ("true", "1")
