"""The analysis tables as the notebooks' conclusions read them: rows matching keys, one cell as a number or
as text, a verdict with its fragility tag, the conditions of a run, the last belief of a log.

What the values functions of the analysis modules (focus, modes, ratios, precisions, factors, rules) share,
and the bullet on fragile verdicts (fragile) that their templates and notebook 09's end with; the wording of
single values is analysis.prose's.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
import pandas as pd

from .claims import at
from .fragility import FRAGILE, LAST_BIT, is_fragile, twins
from .prose import in_words, joined


def rows_where(df: pd.DataFrame, **where) -> pd.DataFrame:
    """The rows of df whose columns equal the given values (float columns: within claims.at's tolerance)."""
    mask = np.ones(len(df), dtype=bool)
    for col, v in where.items():
        if col not in df:
            return df.iloc[:0]
        mask &= at(df[col], v) if isinstance(v, float) else (df[col] == v).to_numpy()
    return df[mask]


def number_at(df: pd.DataFrame, col: str, **where) -> float:
    """df[col] in the first row matching `where`, as a float (NaN where there is none)."""
    r = rows_where(df, **where)
    return float(pd.to_numeric(r[col], errors="coerce").iloc[0]) if len(r) and col in r else np.nan


def text_at(df: pd.DataFrame, col: str, **where) -> str:
    """df[col] in the first row matching `where`, as text ("" where there is none)."""
    r = rows_where(df, **where)
    return "" if r.empty or col not in r or pd.isna(r[col].iloc[0]) else str(r[col].iloc[0])


FRAGILE_TAG = f" ({FRAGILE})"
"""Appended to a verdict that differs on the perturbed replicate (analysis.fragility)."""


def _flag(df: pd.DataFrame, col: str, **where) -> bool:
    """Whether the flag column `col` is set in the first row matching `where` (False where there is none)."""
    return is_fragile(text_at(df, col, **where))


def verdict_at(df: pd.DataFrame, col: str = "verdict", **where) -> str:
    """text_at(df, col, **where) with FRAGILE_TAG where that verdict is fragile (its flag: the `fragile` column
    for a claims table's `verdict`, "<col> fragile" for a condition's column of factors.verdicts). So a fragile
    verdict never equals a plain one, and no sentence counts it as one."""
    v = text_at(df, col, **where)
    return v + FRAGILE_TAG if v and _flag(df, twins(col)[1], **where) else v


def plain_verdict(v: str) -> str:
    """A verdict without FRAGILE_TAG."""
    return v.removesuffix(FRAGILE_TAG)


def fragile(claims: pd.DataFrame, cols: Sequence[str] = ("verdict",)) -> str:
    """The verdicts of a table marked by analysis.mark_fragile that differ on the perturbed replicate, as a
    Markdown bullet ("" where the table was not checked). cols: its verdict columns ("verdict" of a claims
    table, whose rows name their condition; the condition columns of factors.verdicts)."""
    if "fragile" not in claims:
        return ""
    found, n = [], 0
    for r in claims.to_dict("records"):
        for col in cols:
            if pd.isna(r.get(col)) or r.get(col) == "":
                continue
            n += 1
            if col != "verdict":
                where = f" under `{col}`"
            elif "condition" in r:
                where = f" under `{r['condition']}`"
            else:  # notebook 09's rows: K objects, a layout
                where = "".join(f", {k} = {r[k]}" if k == "K" else f", {r[k]}" for k in ("K", "layout") if k in r)
                where = f" ({where[2:]})" if where else ""
            twin, flag = twins(col)
            if is_fragile(r.get(flag)):
                found.append(f'"{r["claim"]}"{where} ({r[col]}; {r[twin]} on the replicate)')
    text = (
        f"* **Fragile verdicts: {in_words(len(found))} of {in_words(n)}.** Every verdict was decided again on a "
        f"replicate with the same trials and seeds and every step's VJP × (1 + {LAST_BIT - 1:.0e}) (the last bit "
        "of float32)".replace("e-0", "e-")
    )
    if not found:
        return text + ": none changed."
    return text + f". These changed, are marked {FRAGILE}, and count toward no verdict: {joined(found)}."


def conditions_of(df: pd.DataFrame) -> list[str]:
    """The conditions of a table, `thesis` (the figures' condition) first, the others in their order."""
    conds = list(dict.fromkeys(df["condition"]))
    return sorted(conds, key=lambda c: c != "thesis")


def numbers(s: pd.Series) -> pd.Series:
    """A column as numbers (NaN where an entry is not one)."""
    return pd.to_numeric(s, errors="coerce")


def last_belief(runs_by: Mapping, condition: str, name: str, k: int) -> tuple[float, float, float, float] | None:
    """(believed u, v, true u, v) of object k at the last step of seed 0's log of `name`, px."""
    logs = runs_by.get(condition, {}).get(name) or []
    if not logs:
        return None
    row = logs[0].iloc[-1]
    return tuple(float(row[f"{w}_{c}_{k}"]) for w in ("est", "true") for c in "uv")
