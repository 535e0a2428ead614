"""Notebook 06 (Appendix B.1): is the mean-mode ratio m = 0.2 the best compromise, in the values its template
words (the sweep and its claims: analysis.modes)."""

from __future__ import annotations

import numpy as np
import pandas as pd

from .fragility import FRAGILE, counted
from .modes import BEST_RATIO
from .prose import capitalised, in_words, joined, num, span, trend, under
from .tables import conditions_of, fragile, rows_where, verdict_at

_METRIC_WORDS = {"opm": "OPM", "perception_error": "perception error"}


_CLAUSES = (
    ("reproduced", "is", "are", "beyond the seed spread in the thesis's direction"),
    ("sign only", "is", "are", "beyond the spread in its direction but not within 0.5-2 times its size"),
    ("direction only", "is", "are", "in its direction but within the spread"),
    ("not reproduced", "goes", "go", "the other way"),
    ("undecided", "is", "are", "undecided (fewer than two seeds)"),
    (FRAGILE, "is", "are", "fragile (another verdict on the perturbed replicate)"),
)
"""Verdict -> how a count of comparisons with it is said (verb for one, for several, what they are)."""
_NAMED = ("reproduced", "not reproduced", FRAGILE)
"""The verdicts whose comparisons are named (when there are at most three)."""


def _comparisons(rows: pd.DataFrame) -> str:
    """How many of the comparisons of m = 0.2 (claims_ratios rows) have each verdict, naming the decided ones."""
    said: dict[str, list[str]] = {}
    for r in rows.itertuples():
        other = r.smaller if r.larger == f"m = {BEST_RATIO:g}" else r.larger
        kind = counted(r.verdict, getattr(r, "fragile", False))
        said.setdefault(kind, []).append(f"{_METRIC_WORDS.get(r.metric, r.metric)} against {other}")
    clauses = []
    for verdict, one, many, words in _CLAUSES:
        found = said.get(verdict, [])
        named = f" ({joined(found)})" if verdict in _NAMED and len(found) <= 3 else ""
        if found:
            clauses.append(f"{in_words(len(found))} {one if len(found) == 1 else many} {words}{named}")
    return f" Of the {in_words(len(rows))} comparisons of m = {BEST_RATIO:g} with the other ratios, {joined(clauses)}."


def ratios_values(df: pd.DataFrame, claims: pd.DataFrame) -> dict:
    """Notebook 06 (Appendix B.1): is m = 0.2 the best compromise? df: the sweep, one row per (condition, m,
    seed) with the metrics; claims: analysis.claims_ratios per condition. The values
    notebooks/templates/06_ratios.md.j2 words (conclusions.ratios renders it)."""
    conds = [c for c in conditions_of(claims) if c in set(df.condition)]
    first = "thesis" if "thesis" in conds else conds[0]
    rest = [c for c in conds if c != first]
    cols = ["opm", "perception_error", "perception_error_other", "reach_error"]
    means = df.groupby(["condition", "m"])[cols].mean()
    ms = sorted(df["m"].dropna().unique())

    def series(c: str, metric: str) -> list[float]:
        return [float(means.loc[(c, m), metric]) if (c, m) in means.index else np.nan for m in ms]

    combined = {c: verdict_at(claims, "verdict", condition=c, metric="all of the above") for c in conds}
    opm, other, target = (series(first, k) for k in ("opm", "perception_error_other", "perception_error"))
    shown = [num(x) for x in target]
    low = min((s for s in shown if s != "n/a"), key=float, default="n/a")
    others = [x for x, s in zip(target, shown) if s != low]
    rows = rows_where(claims, condition=first)
    values = {
        "seeds": span(df.groupby(["condition", "m"]).seed.nunique(), 0), "first": first,
        "head": capitalised(under(combined)), "ms": ms, "opm": opm, "trend": trend(opm), "other": other,
        "other_trend": trend(other), "other_span": span(other), "low": low,
        "best": [m for m, s in zip(ms, shown) if s == low], "others": span(others) if others else None,
        "comparisons": _comparisons(rows[rows.metric != "all of the above"]),
        "rest": [{"c": c, "opm": series(c, "opm"), "reach": span(series(c, "reach_error"))} for c in rest],
        "no_compromise": all(v == "not reproduced" for v in combined.values()),  # fragile ones: not said
        "fragile": fragile(claims),
    }  # fmt: skip
    for r in values["rest"]:
        r["trend"] = trend(r["opm"])
    return values
