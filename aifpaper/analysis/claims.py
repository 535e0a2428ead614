"""The verdict rule: a thesis claim "metric larger under A than under B" decided on our seeds, by direction,
seed spread and size.

A claim says that a metric is larger under one condition than under another ("closest drifts": reach error
closest > mean). verdict() decides it from our seeds; every claim row also gives our effect (the difference
of the means, in the metric's unit) beside the thesis's (from the original single runs) and their ratio."""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np
import pandas as pd

KEY_RTOL = 1e-3
"""Relative tolerance of float keys (m = 0.1429 against 1/7, pi_vis = 1e-4): grid values differ by far more."""


def at(values, key: float) -> np.ndarray:
    """Boolean mask of the entries of `values` equal to the float `key` within KEY_RTOL (NaN never matches)."""
    v = pd.to_numeric(pd.Series(values), errors="coerce").to_numpy(dtype=float)
    return np.isclose(v, key, rtol=KEY_RTOL, atol=0.0)


VERDICTS = ("reproduced", "sign only", "direction only", "not reproduced", "undecided")
"""The possible verdicts, see verdict()."""

EFFECT_RATIO = (0.5, 2.0)
"""The band of our effect over the thesis's (effect_ratio) inside which a claim beyond the spread is
"reproduced"; outside it (or where the thesis's effect is 0 or unknown) it is "sign only"."""


MIN_SEEDS = 2
"""Seeds a condition needs for a verdict: with fewer the seed spread (sd, ddof = 1) is undefined."""


SPREAD_RULE = "|mean_a - mean_b| > sqrt(sd_a^2 + sd_b^2)"
"""When a difference counts as beyond the seed spread (sd over seeds, ddof = 1): see beyond_spread()."""


@dataclasses.dataclass(frozen=True)
class SeedStats:
    """One condition's metric over seeds: mean, sd (ddof = 1; NaN below two seeds), n (seeds defining it)."""

    mean: float
    sd: float
    n: int

    @classmethod
    def of(cls, values) -> SeedStats:
        """From the per-seed values (None / NaN = undefined for that seed, left out; booleans count as 0 / 1)."""
        v = pd.to_numeric(pd.Series(list(values), dtype=object), errors="coerce").astype(float).dropna()
        n = len(v)
        return cls(float(v.mean()) if n else np.nan, float(v.std(ddof=1)) if n > 1 else np.nan, n)


def beyond_spread(a: SeedStats, b: SeedStats) -> bool:
    """SPREAD_RULE: the means differ by more than the combined seed spread, sqrt(sd_a^2 + sd_b^2)."""
    return bool(abs(a.mean - b.mean) > np.hypot(a.sd, b.sd))


def verdict(larger: SeedStats, smaller: SeedStats, thesis_effect: float | None = None) -> str:
    """Verdict on the claim "the metric is larger under `larger` than under `smaller`".

    "undecided": a condition has fewer than MIN_SEEDS seeds with the metric defined; "not reproduced": the
    means are not in the claim's order (equal means included); "direction only": in order but within the
    seed spread; beyond_spread and in order: "reproduced" when our effect (mean_larger - mean_smaller) is
    within EFFECT_RATIO times thesis_effect, else "sign only" (the thesis's sign, not its size; also where
    thesis_effect is 0 or NaN). thesis_effect None: a claim with no size to compare (one beyond the thesis),
    decided on direction and spread alone.
    """
    stats = [larger.mean, larger.sd, smaller.mean, smaller.sd]
    if min(larger.n, smaller.n) < MIN_SEEDS or not np.isfinite(stats).all():
        return "undecided"
    if not larger.mean > smaller.mean:
        return "not reproduced"
    if not beyond_spread(larger, smaller):
        return "direction only"
    if thesis_effect is None:
        return "reproduced"
    t = float(thesis_effect)
    ratio = (larger.mean - smaller.mean) / t if np.isfinite(t) and t != 0 else np.nan
    return "reproduced" if EFFECT_RATIO[0] <= ratio <= EFFECT_RATIO[1] else "sign only"


def combined(verdicts: Sequence[str]) -> str:
    """One verdict for a claim made of several comparisons: "not reproduced" if any is; else "undecided" if any
    is (or there are none); else "direction only" if any is; else "sign only" if any is; else "reproduced"."""
    for v in ("not reproduced", "undecided", "direction only", "sign only"):
        if v in verdicts or (v == "undecided" and not verdicts):
            return v
    return "reproduced"


def comparison(claim: str, metric: str, unit: str, larger: tuple[str, SeedStats], smaller: tuple[str, SeedStats],
               thesis_effect: float | None) -> dict:  # fmt: skip
    """One claim row: "metric under larger[0] > under smaller[0]", our seeds' stats, effects and the verdict.

    ours_effect = mean(larger) - mean(smaller) and thesis_effect (the same difference in the original single
    runs) are in `unit`, positive in the claim's direction; effect_ratio = ours / thesis (NaN if the thesis's
    is 0 or missing); ours_spread = sqrt(sd_larger^2 + sd_smaller^2). The verdict weighs the size too
    (verdict() with thesis_effect): a missing thesis effect gives at best "sign only".
    """
    (la, a), (lb, b) = larger, smaller
    t = np.nan if thesis_effect is None else float(thesis_effect)
    effect = a.mean - b.mean
    return {"claim": claim, "metric": metric, "unit": unit, "larger": la, "smaller": lb,
            "larger_mean": a.mean, "larger_sd": a.sd, "larger_n": a.n, "smaller_mean": b.mean, "smaller_sd": b.sd,
            "smaller_n": b.n, "ours_effect": effect, "ours_spread": float(np.hypot(a.sd, b.sd)), "thesis_effect": t,
            "effect_ratio": effect / t if np.isfinite(t) and t != 0 else np.nan,
            "verdict": verdict(a, b, t)}  # fmt: skip


def summary_row(claim: str, rows: Sequence[dict]) -> dict:
    """A claim row that only combines the verdicts of `rows` (no effect of its own)."""
    return {"claim": claim, "metric": "all of the above", "verdict": combined([r["verdict"] for r in rows])}
