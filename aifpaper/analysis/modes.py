"""Chapter 5.3 and Appendix B.1: the intention modes (Table 5.1) and the mean-mode ratio m; the values notebook
05 words (modes_values)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
import pandas as pd

from .. import reference
from ..agent import ModeSchedule
from ..trial import INVISIBLE, VISIBLE
from .claims import KEY_RTOL, SeedStats, at, comparison, summary_row
from .precisions import FAIL_PX
from .prose import num, printed, span, under, where_in_image, xy
from .runs import AUTHOR, THESIS_METRICS, UNITS, metrics_frame
from .tables import conditions_of, fragile, last_belief, number_at, plain_verdict, verdict_at

TABLE_5_1 = THESIS_METRICS
"""The rows of thesis Table 5.1, in order."""


TABLE_5_1_LABELS = {"reach_error": "Reach error", "reach_time": "Reach time", "reach_stability": "Reach stability",
                    "perception_error": "Perception error (red)", "perception_error_other": "Perception error (blue)",
                    "perception_stability": "Perception stability (red)",
                    "perception_stability_other": "Perception stability (blue)", "opm": "OPM"}  # fmt: skip
"""Our metric -> its row label in thesis Table 5.1 (red is the target, blue the other ball)."""


TABLE_5_1_RUNS = (("mean", "visible"), ("mean", "invisible"), ("closest", "visible"), ("closest", "invisible"))
"""The (mode, scenario) columns of thesis Table 5.1, in the thesis's order."""


TABLE_5_1_SCENES = {"visible": VISIBLE, "invisible": INVISIBLE}
"""Scenario of Table 5.1 -> its scene (both balls in view / blue leaves the view); runs are told apart by it."""


def table_5_1_run(spec: Mapping) -> tuple[str, str]:
    """(mode, scenario) of a Table 5.1 trial, read from its spec (log.attrs["spec"] or TrialSpec.to_dict()).

    mode: the fixed intention mode ("mean" / "closest"); scenario: the TABLE_5_1_SCENES entry whose ball
    positions the spec's scene has. Raises ValueError for any other trial.
    """
    modes = spec["modes"]
    if modes["kind"] != "fixed":
        raise ValueError(f"Table 5.1 compares exclusive modes, but the trial's modes are {modes!r}")
    pos = np.array([b["position"] for b in spec["scene"]["balls"]], dtype=float)
    for scenario, scene in TABLE_5_1_SCENES.items():
        ref = np.array([b.position for b in scene.balls], dtype=float)
        if pos.shape == ref.shape and np.allclose(pos, ref):
            return modes["mode"], scenario
    raise ValueError(f"ball positions {pos.tolist()} are none of the Table 5.1 scenes {list(TABLE_5_1_SCENES)}")


BAND_SDS = 2.0
"""Half-width of a Table 5.1 cell's band around the original's value, in combined sds (band())."""


def band(original: float, original_sd: float, ours_sd: float) -> tuple[float, float]:
    """The band of a Table 5.1 cell: original ± BAND_SDS sqrt(ours_sd^2 + original_sd^2). The original ran
    each cell once, so its noise is the sd of its four baseline repeats (original_sd); NaN without ours_sd."""
    half = BAND_SDS * float(np.hypot(ours_sd, original_sd))
    return original - half, original + half


def table_5_1(runs: Mapping[str, Sequence[pd.DataFrame]]) -> pd.DataFrame:
    """Thesis Table 5.1 reproduced: per exclusive-mode run and metric, ours over seeds (mean, sd with
    ddof = 1, n = seeds with the metric defined) under the author's and the vector definitions, beside the
    thesis value and the original log's values. Each run's mode and scenario come from its logs' spec.
    original_sd: the sd of the original's four baseline repeats for the metric; band_lo, band_hi: band()
    around the thesis value (the original log's where it printed none); in_band: ours_mean inside it."""
    ref = reference.table_5_1()
    repeats = reference.reference_metrics()["baseline_replicates"]["stats"]
    rows = []
    for logs in runs.values():
        mode, vis = table_5_1_run(logs[0].attrs["spec"])
        df = metrics_frame(logs)
        r = ref[(ref["mode"] == mode) & (ref["scenario"] == vis)]
        for key in TABLE_5_1:
            author = [a for a, o in AUTHOR.items() if o == key][0]
            rr = r[r.metric == author]
            o, v = pd.to_numeric(df[key], errors="coerce"), pd.to_numeric(df[f"{key}_vector"], errors="coerce")
            so, sv = SeedStats.of(o), SeedStats.of(v)
            rows.append({"run": f"{mode}, {vis}", "mode": mode, "scenario": vis, "metric": key, "unit": UNITS[key],
                         "ours_mean": so.mean, "ours_sd": so.sd, "n": so.n, "defined": f"{so.n}/{len(o)}",
                         "thesis": rr.thesis.iloc[0] if len(rr) else np.nan,
                         "original_log": rr.value.iloc[0] if len(rr) else np.nan, "ours_vector_mean": sv.mean,
                         "ours_vector_sd": sv.sd, "n_vector": sv.n,
                         "original_vector": rr.vector_L2.iloc[0] if len(rr) else np.nan})  # fmt: skip
            row = rows[-1]
            original = row["thesis"] if pd.notna(row["thesis"]) else row["original_log"]
            osd = repeats.get(author, {}).get("sd", np.nan)
            lo, hi = band(float(original), float(osd), so.sd)
            row |= {"original_sd": osd, "band_lo": lo, "band_hi": hi, "in_band": bool(lo <= so.mean <= hi)}
    return pd.DataFrame(rows)


def in_band_counts(t51: pd.DataFrame) -> dict[str, tuple[int, int]]:
    """Per condition (a "condition" column; else one "") the Table 5.1 cells inside their band and all cells."""
    groups = t51.groupby("condition", sort=False) if "condition" in t51 else [("", t51)]
    return {c: (int(g["in_band"].astype(bool).sum()), len(g)) for c, g in groups}


def _mean_sd_thesis(mean: float, sd: float, thesis: float) -> str:
    """One cell of the thesis layout: "ours mean ± sd (thesis value)"; n/a where a number is missing."""
    ours = "n/a" if not np.isfinite(mean) else f"{mean:.3g}" if not np.isfinite(sd) else f"{mean:.3g} ± {sd:.2g}"
    return f"{ours} ({thesis:g})" if np.isfinite(thesis) else f"{ours} (n/a)"


def table_5_1_thesis_layout(t51: pd.DataFrame) -> pd.DataFrame:
    """Table 5.1 (the output of table_5_1) laid out as printed in the thesis: one row per metric (thesis order
    and labels), one column per run (mean visible, mean invisible, closest visible, closest invisible), each
    cell "ours mean ± sd (thesis value)" under the author's metric definitions; runs we did not run are n/a."""
    rows = []
    for key in TABLE_5_1:
        row = {"metric": f"{TABLE_5_1_LABELS[key]} ({UNITS[key]})"}
        for mode, vis in TABLE_5_1_RUNS:
            r = t51[(t51["run"] == f"{mode}, {vis}") & (t51["metric"] == key)]
            thesis = float(r["thesis"].iloc[0]) if len(r) and pd.notna(r["thesis"].iloc[0]) else np.nan
            mean, sd = (float(r["ours_mean"].iloc[0]), float(r["ours_sd"].iloc[0])) if len(r) else (np.nan, np.nan)
            row[f"{mode}, {vis}"] = _mean_sd_thesis(mean, sd, thesis)
        rows.append(row)
    return pd.DataFrame(rows)


def belief_terms(log: pd.DataFrame, k: int, last: float = 0.5) -> dict:
    """What holds the belief about object k over the last `last` fraction of a trial: per step, the share of
    the step's belief change (the log's du/dv_int_<k>, du/dv_vis_<k> columns, px) along the direction from the
    belief to the truth, e = true - est, of the intention (dt mu') and of vision (dt eps_v); positive moves the
    belief toward the truth. Returns means over those steps: "error_px" |e|, "intention_px" and "vision_px"
    (px per step toward the truth), "intention_abs_px" and "vision_abs_px" (|the term|, px per step)."""
    t0 = int(len(log) * (1 - last))
    d = log.iloc[t0:]
    e = d[[f"true_u_{k}", f"true_v_{k}"]].to_numpy(float) - d[[f"est_u_{k}", f"est_v_{k}"]].to_numpy(float)
    # the change of step t moved the belief from where step t - 1 left it, so it is weighed against that error
    e_prev = np.vstack([e[:1], e[:-1]])
    norm = np.linalg.norm(e_prev, axis=1)
    unit = np.divide(e_prev, norm[:, None], out=np.zeros_like(e_prev), where=norm[:, None] > 0)
    terms = {w: d[[f"du_{w}_{k}", f"dv_{w}_{k}"]].to_numpy(float) for w in ("int", "vis")}
    return {"error_px": float(np.linalg.norm(e, axis=1).mean()),
            "intention_px": float((terms["int"] * unit).sum(1).mean()),
            "vision_px": float((terms["vis"] * unit).sum(1).mean()),
            "intention_abs_px": float(np.linalg.norm(terms["int"], axis=1).mean()),
            "vision_abs_px": float(np.linalg.norm(terms["vis"], axis=1).mean())}  # fmt: skip


def belief_terms_table(runs_by: Mapping[str, Mapping[str, Sequence[pd.DataFrame]]], k: int = 0) -> pd.DataFrame:
    """belief_terms of object k (default the target, red) for every condition and trial of run_conditions'
    output, mean over seeds: one row per (condition, trial)."""
    rows = []
    for c, runs in runs_by.items():
        for name, logs in runs.items():
            per = pd.DataFrame([belief_terms(lg, k) for lg in logs])
            rows.append({"condition": c, "trial": name, **per.mean().to_dict()})
    return pd.DataFrame(rows)


MODE_CLAIMS = (
    ("closest mode drifts off the target", "reach_error", "closest", "mean", ("visible", "invisible"), False),
    ("mean mode keeps a more stable reach", "reach_stability", "closest", "mean", ("visible", "invisible"), False),
    ("mean mode forgets the unseen ball, closest keeps it", "perception_error_other", "mean", "closest",
     ("invisible",), False),
    ("mean mode forgets the unseen ball, closest keeps it (vector definition)", "perception_error_other", "mean",
     "closest", ("invisible",), True),
    ("closest mode has the higher object permanence", "opm", "closest", "mean", ("invisible",), False),
)  # fmt: skip
"""§5.3's claims on Table 5.1: (claim, metric, mode with the larger value, mode with the smaller, scenarios,
vector definition)."""
DRIFT, STABLE, FORGETS, FORGETS_VECTOR, OPM = (c[0] for c in MODE_CLAIMS)
"""The texts of MODE_CLAIMS, by name (verdict tables name the claims so, with " (<scenario>)" after them)."""


def _t51_stats(t51: pd.DataFrame, run: str, metric: str, vector: bool) -> tuple[SeedStats, float]:
    """Our SeedStats of one Table 5.1 cell and the thesis's value (the printed one, else the original log's;
    for the vector definition the original log's)."""
    r = t51[(t51["run"] == run) & (t51["metric"] == metric)]
    if r.empty:
        return SeedStats(np.nan, np.nan, 0), np.nan
    r = r.iloc[0]
    p, n = ("ours_vector_", "n_vector") if vector else ("ours_", "n")
    thesis = r["original_vector"] if vector else r["thesis"] if pd.notna(r["thesis"]) else r["original_log"]
    return SeedStats(float(r[p + "mean"]), float(r[p + "sd"]), int(r[n])), float(thesis)


def claims_modes(t51: pd.DataFrame) -> pd.DataFrame:
    """§5.3 on Table 5.1 (the output of table_5_1: per run mean, sd and n over seeds): mean mode reaches stably
    but forgets the unseen ball; closest keeps it but drifts. One comparison row per claim and scenario."""
    rows = []
    for claim, metric, hi, lo, scenarios, vector in MODE_CLAIMS:
        for vis in scenarios:
            a, ta = _t51_stats(t51, f"{hi}, {vis}", metric, vector)
            b, tb = _t51_stats(t51, f"{lo}, {vis}", metric, vector)
            rows.append(comparison(f"{claim} ({vis})", metric + ("_vector" if vector else ""), UNITS[metric],
                                   (f"{hi}, {vis}", a), (f"{lo}, {vis}", b), ta - tb))  # fmt: skip
    return pd.DataFrame(rows)


RATIOS = {0.1: 10, 0.1429: 7, 0.2: 5, 0.25: 4, 0.5: 2}
"""Appendix B.1: mean-mode ratio m -> 'mean every N-th step' (ModeSchedule.ratio(N))."""


BEST_RATIO = 0.2
"""Appendix B.1's choice of the mean-mode ratio m (the mean intention every fifth step)."""


RATIO_CLAIMS = (("opm", "higher"), ("perception_error", "lower"))
"""What makes m = BEST_RATIO the best compromise: (metric, better when)."""


def mode_ratio_cells() -> list[dict]:
    """The Appendix B.1 sweep as run_sweep cells."""
    return [{"modes": ModeSchedule.ratio(n)} for n in RATIOS.values()]


def ratio_of(labels) -> np.ndarray:
    """The mean-mode ratio m of each sweep label of a mode_ratio_cells() schedule (run_sweep's `modes`
    column), NaN for any other label."""
    m = {ModeSchedule.ratio(n).label: m for m, n in RATIOS.items()}
    return np.array([m.get(label, np.nan) for label in labels], dtype=float)


def mode_ratio_reference() -> pd.DataFrame:
    """The original single runs of Appendix B.1, one row per m, our metric names as columns."""
    r = reference.mode_ratios()
    r = r[r.run != "change_50_clean"]
    wide = r.pivot_table(index="m", columns="metric", values="value", aggfunc="first").rename(columns=AUTHOR)
    return wide.reset_index()


def _at_stats(df: pd.DataFrame, col: str, key: float, metric: str) -> SeedStats:
    d = df[at(df[col], key)] if col in df else df.iloc[:0]
    return SeedStats.of(d[metric] if metric in d else [])


def _ref_at(ref: pd.DataFrame, col: str, key: float, metric: str) -> float:
    r = ref[at(ref[col], key)]
    return float(r[metric].iloc[0]) if len(r) and metric in r else np.nan


def claims_ratios(df: pd.DataFrame) -> pd.DataFrame:
    """Appendix B.1: is m = 0.2 the best compromise? One row per metric of RATIO_CLAIMS and other ratio m of
    RATIOS (m = 0.2 against it, over seeds; df: one row per (m, seed)), then one row combining them."""
    ref = mode_ratio_reference()
    best = f"m = {BEST_RATIO:g}"
    rows = []
    for metric, better in RATIO_CLAIMS:
        for m in RATIOS:
            if np.isclose(m, BEST_RATIO, rtol=KEY_RTOL):
                continue
            s_best, s_m = _at_stats(df, "m", BEST_RATIO, metric), _at_stats(df, "m", m, metric)
            t = _ref_at(ref, "m", BEST_RATIO, metric) - _ref_at(ref, "m", m, metric)
            pair = ((best, s_best), (f"m = {m:g}", s_m))
            hi, lo = pair if better == "higher" else pair[::-1]
            rows.append(comparison(f"{best} has a {better} {metric.replace('_', ' ')} than m = {m:g}", metric,
                                   UNITS[metric], hi, lo, t if better == "higher" else -t))  # fmt: skip
    return pd.DataFrame([*rows, summary_row("20 % mean is the best compromise", rows)])


# --- notebook 05 -------------------------------------------------------------------------------------------


def _holds(runs_by: Mapping, condition: str, trial: str = "modes_visible_closest") -> str:
    """Which term holds the believed red on the truth in `trial` (analysis.belief_terms over the second half,
    mean over seeds), as a sentence; "" without the logs or their du/dv columns."""
    logs = runs_by.get(condition, {}).get(trial) or []
    if not logs or "du_int_0" not in logs[0]:
        return ""
    t = pd.DataFrame([belief_terms(lg, 0) for lg in logs]).mean()
    who = "vision" if t.vision_px > 0 > t.intention_px else "the intention" if t.intention_px > 0 else "neither term"
    return (
        f" What holds the belief in `{trial}` under `{condition}` (second half, per step, toward the truth): the "
        f"intention {num(t.intention_px, sig=2)} px, vision {num(t.vision_px, sig=2)} px, with the belief "
        f"{num(t.error_px, sig=2)} px from the truth. So {who} holds it on the truth"
        + (
            ": the closest focus-set row pulls the belief toward a centred red, and our decoder's gradient pulls "
            "it back at this distance, where the original's vision had stopped correcting a belief more than "
            "a few px off."
            if who == "vision"
            else "."
        )
    )


def modes_values(t51: pd.DataFrame, claims: pd.DataFrame, runs_by: Mapping) -> dict:
    """Notebook 05 (§5.3): the claims on Table 5.1. t51: analysis.table_5_1 per condition; claims:
    analysis.claims_modes per condition; runs_by: the logs (where the belief about the unseen ball ends).
    The values notebooks/templates/05_modes.md.j2 words (conclusions.modes renders it)."""
    conds = conditions_of(claims)
    first, *rest = conds

    def verdict(name: str, c: str) -> str:
        return verdict_at(claims, "verdict", condition=c, claim=name)

    def claim(name: str, c: str, col: str) -> float:
        return number_at(claims, col, condition=c, claim=name)

    def cell(c: str, run: str, metric: str, col: str = "ours_mean") -> float:
        return number_at(t51, col, condition=c, run=run, metric=metric)

    def pair(name: str, c: str) -> dict:
        return {"c": c, "larger": claim(name, c, "larger_mean"), "smaller": claim(name, c, "smaller_mean")}

    def split(names: list[str]) -> dict:
        v = {c: " / ".join(dict.fromkeys(verdict(n, c) for n in names)) for c in conds}
        return {"under": under(v), "split": any(" / " in x for x in v.values()),
                "reproduced": [c for c in conds if v[c] == "reproduced"]}  # fmt: skip

    name, vec = f"{FORGETS} (invisible)", f"{FORGETS_VECTOR} (invisible)"
    v = {c: verdict(name, c) for c in conds}
    last = last_belief(runs_by, first, "modes_invisible_mean", 1)
    ends = {}
    for c in rest:
        e = [last_belief(runs_by, c, f"modes_invisible_{m}", 1) for m in ("mean", "closest")]
        where = {where_in_image(*x[:2]) for x in e if x is not None}
        ends[c] = where.pop() if len(where) == 1 and None not in e else None
    thesis = cell(first, "closest, invisible", "perception_error_other", "thesis")
    forget = {
        "under": under(v), "ratios": [{"c": c, "ratio": claim(name, c, "effect_ratio")} for c in conds],
        "thesis": [printed(cell(first, f"{m}, invisible", "perception_error_other", "thesis"))
                   for m in ("mean", "closest")],
        "same": all(verdict(vec, c) == v[c] for c in conds), "vector": pair(vec, first),
        "last": {"where": where_in_image(*last[:2]), "xy": xy(*last[:2]), "true_xy": xy(*last[2:])} if last else None,
        "pairs": [pair(name, c) | {"ends": ends.get(c)} for c in conds],
        "loses": claim(name, first, "smaller_mean") > thesis, "thesis_closest": printed(thesis),
    }  # fmt: skip

    name = f"{OPM} (invisible)"
    v = {c: verdict(name, c) for c in conds}
    opm = {
        "under": under(v), "ratio": claim(name, first, "effect_ratio"),
        "thesis": [printed(cell(first, f"{m}, invisible", "opm", "thesis")) for m in ("closest", "mean")],
        "pairs": [pair(name, c) | {"opposite": plain_verdict(v[c]) == "not reproduced"} for c in conds],
    }  # fmt: skip

    names = [f"{DRIFT} ({s})" for s in ("visible", "invisible")]
    errs = {
        c: [cell(c, f"{m}, {s}", "reach_error") for m in ("closest", "mean") for s in ("visible", "invisible")]
        for c in conds
    }
    worst = max(max(x[:2]) for x in errs.values())
    drift = split(names) | {
        "ratios": {c: [claim(n, c, "effect_ratio") for n in names] for c in conds}, "errs": errs[first],
        "thesis": [printed(cell(first, f"closest, {s}", "reach_error", "thesis")) for s in ("visible", "invisible")],
        "worst": worst, "small": worst < FAIL_PX, "holds": _holds(runs_by, first) if worst < FAIL_PX else "",
    }  # fmt: skip

    stab = [cell(first, f"{m}, {s}", "reach_stability") for s in ("visible", "invisible") for m in ("mean", "closest")]
    stable = split([f"{STABLE} ({s})" for s in ("visible", "invisible")]) | {
        "stab": stab, "opposite": stab[0] > stab[1] and stab[2] > stab[3],
    }  # fmt: skip

    runs = [f"{m}, {s}" for m in ("mean", "closest") for s in ("visible", "invisible")]
    times = {
        "ours": span([cell(first, r, "reach_time") for r in runs], 0),
        "thesis": span([cell(first, r, "reach_time", "thesis") for r in runs], 0),
        "order": all(
            cell(first, f"{m}, visible", "reach_time") < cell(first, f"{m}, invisible", "reach_time")
            for m in ("mean", "closest")
        ),
    }
    values = {
        "seeds": span(t51["defined"].astype(str).str.split("/").str[1].astype(int), 0), "first": first,
        "forget": forget, "opm": opm, "drift": drift, "stable": stable, "times": times,
        "band": [{"c": c, "k": k, "n": n} for c, (k, n) in in_band_counts(t51).items()] if "in_band" in t51 else None,
        "band_sds": f"{BAND_SDS:g}", "fragile": fragile(claims),
    }  # fmt: skip
    return values
