"""Verdicts that survive the last bit: every claim decided again on a perturbed replicate.

The agent loop is chaotic: a change in the last bit of one step becomes pixels within a few hundred steps, so a
verdict can rest on rounding rather than on the model. The perturbed replicate runs the same trials with the
same seeds and every step's decoder VJP scaled by LAST_BIT (AgentParams.vjp_scale, one float32 ulp above 1). A
claim whose verdict differs between the run and its replicate is *fragile*: it is reported with both verdicts
and left out of every count of verdicts (counted() files it under "fragile").
"""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING

import pandas as pd

from ..plumbing import checks

if TYPE_CHECKING:
    from ..trial import TrialSpec

LAST_BIT = 1 + 1e-7
"""The replicate's AgentParams.vjp_scale: 1 + 1e-7 rounds to 1 + 2^-23 in float32, the last bit of every VJP."""

FRAGILE = "fragile"
"""The count a fragile verdict goes to instead of its own (counted())."""

KEYS = ("condition", "K", "layout", "claim", "metric", "larger", "smaller")
"""The columns that name a claim row (those a claims table has); the run and its replicate must agree on them."""


def twins(col: str) -> tuple[str, str]:
    """The columns mark_fragile gives a verdict column: (the replicate's verdict, the flag). "verdict" (a claims
    table) gets "verdict_perturbed" and "fragile"; a condition's column c (factors.verdicts) "c perturbed" and
    "c fragile"."""
    return ("verdict_perturbed", "fragile") if col == "verdict" else (f"{col} perturbed", f"{col} fragile")


def perturbed(spec: TrialSpec, scale: float = LAST_BIT) -> TrialSpec:
    """The spec of the perturbed replicate: the same trial and seed, every step's VJP times `scale`."""
    return dataclasses.replace(spec, params=dataclasses.replace(spec.params, vjp_scale=scale))


def _names(df: pd.DataFrame) -> pd.DataFrame:
    cols = [k for k in KEYS if k in df]
    return df[cols].astype(object).where(df[cols].notna(), "").astype(str).reset_index(drop=True)


def mark_fragile(
    claims: pd.DataFrame, replicate: pd.DataFrame, verdicts: tuple[str, ...] = ("verdict",)
) -> pd.DataFrame:
    """`claims` with the replicate's verdicts beside its own and a `fragile` column.

    claims / replicate: the same claims table (analysis.claims_modes, claims_ratios, claims_precisions,
    factors.verdicts) of the run and of its perturbed replicate, same rows in the same order. verdicts: the
    verdict columns ("verdict", or one per condition in factors.verdicts); each gets a twin "<col> perturbed",
    and, when there are several, a "<col> fragile" column. `fragile` is True where any of them differs.
    Raises ValueError when the two tables do not name the same claims.
    """
    a, b = _names(claims), _names(replicate)
    if list(a.columns) != list(b.columns) or not a.equals(b):
        raise ValueError("mark_fragile: the run and its replicate do not have the same claim rows")
    out = claims.reset_index(drop=True).copy()
    flags = pd.Series(False, index=out.index)
    for col in verdicts:
        if col not in claims or col not in replicate:
            raise ValueError(f"mark_fragile: no verdict column {col!r} in both tables")
        twin, flag = twins(col)
        out[twin] = replicate[col].to_numpy()
        differs = out[col].astype(str) != out[twin].astype(str)
        if len(verdicts) > 1:
            out[flag] = differs
        flags |= differs
    out["fragile"] = flags
    return out


def counted(verdict: str, fragile: bool) -> str:
    """The count a verdict goes to: FRAGILE for a fragile one, else the verdict itself."""
    return FRAGILE if is_fragile(fragile) else str(verdict)


def shown(verdict: str, fragile: bool, perturbed: str) -> str:
    """A verdict as a reader sees it: with the replicate's beside it where it is fragile."""
    return f"{verdict} ({FRAGILE}: {perturbed} on the replicate)" if is_fragile(fragile) else str(verdict)


def is_fragile(flag) -> bool:
    """A `fragile` flag as a table holds it (a bool, or "True" / "1" read back from a CSV); missing: False."""
    return checks.flag(flag)


def fragile_rows(claims: pd.DataFrame) -> pd.DataFrame:
    """The fragile rows of a marked claims table (none when it was not checked: no `fragile` column)."""
    if "fragile" not in claims:
        return claims.iloc[:0]
    return claims[[is_fragile(f) for f in claims["fragile"]]]
