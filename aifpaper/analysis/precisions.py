"""Chapter 5.4 and Appendix B.2: the one-at-a-time sweeps of alpha, beta, pi_vis and k; the values notebook 07
words (precisions_values)."""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence

import numpy as np
import pandas as pd

from .. import calibration, reference
from ..metrics import CENTER
from .claims import SeedStats, at, comparison
from .prose import all_conditions, finite, span, under, value
from .runs import AUTHOR, THESIS_METRICS
from .tables import conditions_of, fragile, number_at, numbers, rows_where, verdict_at

SWEEP_METRICS = THESIS_METRICS
"""The metrics of Appendix B, Fig. B.1-B.7 (one panel each): those of Table 5.1."""


APPENDIX_B2 = {"B_2": "reach_error", "B_3": "reach_stability", "B_4": "reach_time", "B_5": "perception_error",
               "B_6": "perception_error_other", "B_7": "opm"}  # fmt: skip
"""Thesis figure (Fig. B.2-B.7) -> the metric it shows for all four swept parameters (Appendix B.2 captions)."""


SWEEP_PARAMS = ("alpha", "beta", "pi_vis", "k")
"""The swept parameters in the order of the panels (a)-(d) of Fig. B.2-B.7."""


GRIDS = calibration.GRIDS
"""The Appendix B.2 sweep grids (the values of the original logs' file names; calibration.GRIDS)."""


def sweep_cells(stride: int = 1) -> list[dict]:
    """The Appendix B.2 one-at-a-time sweeps as run_sweep cells (every `stride`-th grid value)."""
    return [{var: v} for var, values in GRIDS.items() for v in values[::stride]]


def sweep_reference(var: str) -> pd.DataFrame:
    """The original single runs of one Appendix B.2 sweep: column `var` and our metric names."""
    r = reference.precision_sweeps()
    r = r[r.variable == ("pi" if var == "pi_vis" else var)]
    wide = r.pivot_table(index="setting", columns="metric", values="value", aggfunc="first").rename(columns=AUTHOR)
    return wide.rename_axis(var).reset_index()


def sweep_references() -> dict[str, pd.DataFrame]:
    """sweep_reference of every swept parameter, in SWEEP_PARAMS order."""
    return {var: sweep_reference(var) for var in SWEEP_PARAMS}


def baseline_band() -> dict[str, tuple[float, float]]:
    """The original's baseline repeatability (four identical runs): metric -> (mean, sd)."""
    stats = reference.reference_metrics()["baseline_replicates"]["stats"]
    return {AUTHOR[k]: (v["mean"], v["sd"]) for k, v in stats.items() if k in AUTHOR}


FAIL_PX = 5.0
"""A run fails when its final reach error exceeds this, px, or it diverged (ours and the original single runs)."""


def failed(df: pd.DataFrame) -> pd.Series:
    """Per run: diverged (status not "ok") or final reach error above FAIL_PX (or undefined)."""
    status = df["status"] if "status" in df else pd.Series("ok", index=df.index)
    return (status != "ok") | ~(pd.to_numeric(df["reach_error"], errors="coerce") <= FAIL_PX)


def _fail_stats(df: pd.DataFrame, var: str, keys: Sequence[float]) -> tuple[SeedStats, float]:
    """Our failure rate at the values `keys` of `var` (SeedStats of the 0/1 failure indicator over seeds) and
    the original single runs' failure rate at them."""
    ours = df[np.any([at(df[var], k) for k in keys], axis=0)] if var in df else df.iloc[:0]
    ref = sweep_reference(var)
    orig = ref[np.any([at(ref[var], k) for k in keys], axis=0)]
    return SeedStats.of(failed(ours)), float(failed(orig).mean()) if len(orig) else np.nan


FAILURE_CLAIMS = (
    ("alpha near 1 makes reach fail", "alpha", (1.0,), (0.5,)),
    ("a high pi_vis is unstable", "pi_vis", (5e-2, 1e-1), (6e-3,)),
    ("a low pi_vis fails to adapt", "pi_vis", (1e-4,), (6e-3,)),
)
"""§5.4's failure claims: (claim, parameter, values where runs fail, baseline values where they do not)."""


def rel_spread(values) -> float:
    """Relative spread (max - min) / |median| of values (NaN left out), 1; NaN for fewer than two or median 0."""
    s = pd.to_numeric(pd.Series(list(values), dtype=object), errors="coerce").astype(float).dropna()
    return float((s.max() - s.min()) / abs(s.median())) if len(s) > 1 and s.median() else np.nan


def _grid_spreads(d: pd.DataFrame) -> tuple[float, float]:
    """(accuracy, permanence) relative spreads over one sweep: reach error; max of OPM and other-ball error."""
    perm = np.fmax(rel_spread(d["opm"]), rel_spread(d["perception_error_other"]))
    return rel_spread(d["reach_error"]), float(perm)


def claims_precisions(df: pd.DataFrame) -> pd.DataFrame:
    """Appendix B.2 / §5.4 (df: one row per (swept value, seed), the swept parameter's column set, the
    others NaN): alpha near 1 and pi_vis extremes make reach fail; beta and k matter more for permanence.

    Failure claims compare the failure rate (0/1 per seed, see failed()) at the failing values against the
    baseline value; the thesis's effect is the same difference for its single runs (1 or 0 each).
    Permanence claims compare, per seed, the relative spread over the grid (rel_spread) of permanence (the
    larger of OPM's and the other ball's perception error's) against that of the reach error, leaving out
    grid values where half the seeds or more fail (the original: values where its run failed).
    """
    rows = []
    for claim, var, bad, base in FAILURE_CLAIMS:
        (a, ta), (b, tb) = _fail_stats(df, var, bad), _fail_stats(df, var, base)
        values = " or ".join(f"{v:g}" for v in bad)
        rows.append(comparison(claim, "failure rate", "fraction of seeds", (f"{var} = {values}", a),
                               (f"{var} = {base[0]:g}", b), ta - tb))  # fmt: skip
    for var in ("beta", "k"):
        d, spreads = (df[df[var].notna()] if var in df else df.iloc[:0]), []
        if len(d):
            ok = d.assign(fail=failed(d)).groupby(var)["fail"].mean() < 0.5
            d = d[d[var].isin(ok[ok].index)]
            spreads = [_grid_spreads(g) for _, g in d.groupby("seed")]
        ref = sweep_reference(var)
        t_acc, t_perm = _grid_spreads(ref[~failed(ref)])
        rows.append(comparison(f"{var} matters little for accuracy, more for object permanence",
                               "relative spread over the grid", "1",
                               ("permanence (OPM or other-ball error)", SeedStats.of(s[1] for s in spreads)),
                               ("reach error", SeedStats.of(s[0] for s in spreads)), t_perm - t_acc))  # fmt: skip
    return pd.DataFrame(rows)


def outliers(df: pd.DataFrame, fail_px: float = FAIL_PX) -> pd.DataFrame:
    """The sweep values where the original's single run failed or reached late, against our seeds there."""
    cases = [("alpha", 0.8), ("pi_vis", 2.5e-3), ("beta", 2.0), ("beta", 0.07), ("pi_vis", 2e-2), ("k", 0.02)]
    rows = []
    for var, v in cases:
        if var not in df:
            continue
        d = df[np.isclose(pd.to_numeric(df[var], errors="coerce"), v)]
        if d.empty:
            continue
        re = pd.to_numeric(d["reach_error"], errors="coerce")
        rt = pd.to_numeric(d["reach_time"], errors="coerce")
        ref = sweep_reference(var)
        r = ref[np.isclose(ref[var], v)]
        rows.append(
            {
                "parameter": var,
                "value": v,
                "original_reach_error": r.reach_error.iloc[0],
                "original_reach_time": r.reach_time.iloc[0],
                "ours_reach_error_median": re.median(),
                "ours_reach_time_median": rt.median(),
                "ours_failed": f"{int((re > fail_px).sum())}/{len(d)}",
            }
        )
    return pd.DataFrame(rows)


# --- notebook 07 -------------------------------------------------------------------------------------------

CLIPPED_PX = float(np.hypot(42.0 - CENTER[0], 42.0 - CENTER[1]))
"""Radial distance of a ball whose two coordinates are clipped at 42 px (camera.clip_px), px."""

_SYMBOLS = {"alpha": "α", "beta": "β", "pi_vis": "π_vis", "k": "k"}
_MODEL = {"thesis": "fitted", "thesis-relax": "calibrated", "ideal": "ideal"}
"""Condition -> its VAE, the key of stability.model_lambdas."""
_DECODER = {"fitted": "fitted blob decoder", "calibrated": "calibrated decoder"}
"""The weaker models of _MODEL, by the name the prose gives their decoder."""


def _at_value(df: pd.DataFrame, c: str, var: str, v: float) -> dict | None:
    """Our seeds at one swept value: n, how many failed, median reach error and reach time; None if not run."""
    d = rows_where(df, condition=c)
    d = d[at(d[var], v)] if var in d else d.iloc[:0]
    if d.empty:
        return None
    return {
        "n": len(d),
        "failed": int(failed(d).sum()),
        "reach_error": float(numbers(d["reach_error"]).median()),
        "reach_time": float(numbers(d["reach_time"]).median()),
    }


def _fails(s: dict | None) -> bool:
    return s is not None and s["failed"] > s["n"] / 2


def _original(var: str, v: float) -> pd.Series | None:
    ref = sweep_reference(var)
    r = ref[at(ref[var], v)]
    return None if r.empty else r.assign(failed=failed(r)).iloc[0]


def _values(df: pd.DataFrame, var: str) -> list[float]:
    return sorted(numbers(df[var]).dropna().unique()) if var in df else []


def baseline_gain(lams: Mapping | None, c: str, pi_vis: float) -> float:
    """The per-step visual gain of the baseline trial at `pi_vis` under condition c's VAE (NaN without lams)."""
    if not lams or _MODEL.get(c) not in lams:
        return np.nan
    from ..stability import visual_gain
    from ..trial import presets

    p = presets["precision_baseline"].params
    return visual_gain(dataclasses.replace(p, pi_vis=pi_vis), lams[_MODEL[c]])


def _high_pi_values(df: pd.DataFrame, conds: list[str], high: list[float], lams: Mapping | None) -> dict:
    """Per condition: do the runs at the high pi_vis values fail, with the per-step visual gains there."""
    origs = [o for v in high if (o := _original("pi_vis", v)) is not None]
    rows = []
    for c in conds:
        cells = [s for v in high if (s := _at_value(df, c, "pi_vis", v))]
        gains = [baseline_gain(lams, c, v) for v in high]
        base = _at_value(df, c, "pi_vis", 6e-3)
        rows.append({
            "c": c, "k": sum(s["failed"] for s in cells), "n": sum(s["n"] for s in cells), "gains": gains,
            "diverges": all(finite(g) and g > 2 for g in gains), "decoder": _DECODER.get(_MODEL.get(c)),
            "below": all(finite(g) and g < 2 for g in gains), "times": [s["reach_time"] for s in cells],
            "base": base["reach_time"] if base else None,
        })  # fmt: skip
    return {
        "at": [value(v) for v in high], "rows": rows, "as_original": bool(origs) and all(o["failed"] for o in origs),
        "original": span(o["reach_error"] for o in origs),
    }  # fmt: skip


def _k_values(df: pd.DataFrame, conds: list[str], first: str, ref: pd.DataFrame) -> dict:
    """Where k makes reach fail under `first` (against the original's failed k), and the reach at the least k."""
    ks = _values(df, "k")
    bad = [v for v in ks if _fails(_at_value(df, first, "k", v))]
    orig_bad = [value(v) for v in ref.loc[failed(ref), "k"]]
    out: dict = {"bad": [value(v) for v in bad], "orig_bad": orig_bad, "slow": None}
    if bad:
        meds = [_at_value(df, first, "k", v)["reach_error"] for v in bad]
        out |= {
            "tail": bad == ks[ks.index(bad[0]) :] and len(bad) > 1, "meds": span(meds),
            "clipped": all(abs(m - CLIPPED_PX) < 0.05 for m in meds),
            "stronger": bool({value(v) for v in bad if v > 0.06} - set(orig_bad)),
        }  # fmt: skip
    if ks:
        slow = {c: _at_value(df, c, "k", ks[0]) for c in conds}
        base = {c: _at_value(df, c, "k", 0.06) for c in conds}
        o = _original("k", ks[0])
        if any(slow[c] and finite(slow[c]["reach_time"]) for c in conds):
            out["slow"] = {
                "k": value(ks[0]), "orig": o["reach_time"] if o is not None else None,
                "times": [{"c": c, "t": slow[c]["reach_time"] if slow[c] else None} for c in conds],
                "bases": [base[c]["reach_time"] if base[c] else None for c in conds],
            }  # fmt: skip
    return out


def _outlier_values(outliers: pd.DataFrame, conds: list[str]) -> dict | None:
    """The original's outliers: where its one run failed, how often ours fail there; where it reached late, our
    median reach times. None without outliers."""
    if not len(outliers):
        return None
    orig_failed = numbers(outliers["original_reach_error"]) > FAIL_PX
    bad, late = outliers[orig_failed], outliers[~orig_failed]
    counts = bad["ours_failed"].astype(str).str.split("/", expand=True).astype(int) if len(bad) else None
    k = {c: int(counts[0][bad.condition == c].sum()) if counts is not None else 0 for c in conds}
    n = {c: int(counts[1][bad.condition == c].sum()) if counts is not None else 0 for c in conds}
    quiet = [c for c in conds if not k[c]]
    per = []
    for p, v in dict.fromkeys(zip(late.parameter, late.value)):
        r = late[(late.parameter == p) & at(late.value, v)]
        per.append({
            "sym": _SYMBOLS.get(p, p), "v": value(v), "orig": r.original_reach_time.iloc[0],
            "times": [number_at(r, "ours_reach_time_median", condition=c) for c in conds],
        })  # fmt: skip
    return {
        "bad": bool(len(bad)), "accidents": len(quiet) == len(conds), "quiet": all_conditions(quiet, len(conds)),
        "recur": [c for c in conds if k[c]], "fails": [{"c": c, "k": k[c], "n": n[c]} for c in conds],
        "none_fail": not any(k.values()), "any_condition": all_conditions(conds, len(conds), negated=True),
        "cases": [{"sym": _SYMBOLS.get(p, p), "v": value(v)} for p, v in dict.fromkeys(zip(bad.parameter, bad.value))],
        "orig_span": span(bad["original_reach_error"]), "ours_span": span(bad["ours_reach_error_median"]),
        "late": per, "conds": conds,
    }  # fmt: skip


def precisions_values(
    df: pd.DataFrame, claims: pd.DataFrame, outliers: pd.DataFrame, lams: Mapping | None = None
) -> dict:
    """Notebook 07 (§5.4, Appendix B.2): the failure and permanence claims and the original's outliers, as the
    values notebooks/templates/07_precisions.md.j2 words (conclusions.precisions renders it).

    df: the sweeps, one row per (condition, swept value, seed); claims: analysis.claims_precisions per
    condition; outliers: analysis.outliers per condition; lams: stability.model_lambdas (per-step visual gains
    at the high pi_vis values), optional.
    """
    conds = conditions_of(claims)
    first = "thesis" if "thesis" in conds else conds[0]
    rest = [c for c in conds if c != first]

    def verdicts(claim: str) -> str:
        return under({c: verdict_at(claims, "verdict", condition=c, claim=claim) for c in conds})

    def error(o: pd.Series | None) -> float | None:
        return o["reach_error"] if o is not None else None

    s1, s9, o9 = _at_value(df, first, "alpha", 1.0), _at_value(df, first, "alpha", 0.9), _original("alpha", 0.9)
    alpha = {
        "under": verdicts("alpha near 1 makes reach fail"), "first": s1, "fails": _fails(s1),
        "orig": error(_original("alpha", 1.0)), "s9": s9, "s9_fails": _fails(s9),
        "o9_reached": _fails(s9) and o9 is not None and not o9["failed"], "o9": error(o9),
        "rest": [{"c": c, "s": _at_value(df, c, "alpha", 1.0), "base": _at_value(df, c, "alpha", 0.5)} for c in rest],
    }  # fmt: skip

    low = {"under": verdicts("a low pi_vis fails to adapt"), "first": _at_value(df, first, "pi_vis", 1e-4)}
    if low["first"]:
        also = [v for v in _values(df, "pi_vis") if 1e-4 < v < 6e-3 and _fails(_at_value(df, first, "pi_vis", v))]
        low |= {
            "orig": error(_original("pi_vis", 1e-4)),
            "also": [{"v": value(v), "err": _at_value(df, first, "pi_vis", v)["reach_error"]} for v in also],
            "reached": [o["reach_error"] for v in also
                        if (o := _original("pi_vis", v)) is not None and not o["failed"]],
        }  # fmt: skip
    low["rest"] = [{"c": c, "s": _at_value(df, c, "pi_vis", 1e-4)} for c in rest]

    high = [v for v in (5e-2, 1e-1) if any(at(_values(df, "pi_vis"), v))]
    grids = []
    for var in ("beta", "k"):
        claim = f"{var} matters little for accuracy, more for object permanence"
        ref = sweep_reference(var)
        ok = ref[~failed(ref)]
        grids.append({
            "sym": _SYMBOLS[var], "under": verdicts(claim),
            "said": [{"c": c, "larger": number_at(claims, "larger_mean", condition=c, claim=claim),
                      "smaller": number_at(claims, "smaller_mean", condition=c, claim=claim)} for c in conds],
            "t_perm": float(np.fmax(rel_spread(ok["opm"]), rel_spread(ok["perception_error_other"]))),
            "t_acc": rel_spread(ok["reach_error"]), "k": _k_values(df, conds, first, ref) if var == "k" else None,
        })  # fmt: skip

    values = {
        "seeds": span(
            df.groupby(["condition", "trial", *[v for v in _SYMBOLS if v in df]], dropna=False).seed.nunique(), 0
        ),
        "first": first, "alpha": alpha, "low": low, "high_under": verdicts("a high pi_vis is unstable"),
        "high": _high_pi_values(df, conds, high, lams) if high else None, "grids": grids,
        "outliers": _outlier_values(outliers, conds), "fragile": fragile(claims),
    }  # fmt: skip
    return values
