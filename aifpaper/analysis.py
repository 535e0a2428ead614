"""Chapter-level analysis the notebooks call: run a preset over seeds, tabulate metrics against the original
log, and check the thesis's behavioural claims with numbers (so no logic lives in a notebook)."""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence

import numpy as np
import pandas as pd

from . import metrics, reference
from .agent import ModeSchedule
from .plumbing import paths
from .plumbing.profiles import Profile
from .sweep import METRICS, summarize_log
from .trial import INVISIBLE, VISIBLE, TrialSpec, presets, run_trials

REACH_PX = metrics.REACH_PX


def specs_for(name: str, profile: Profile, n_seeds: int | None = None, **changes) -> list[TrialSpec]:
    """The preset `name` shortened for the profile, one spec per seed (seeds 0 .. n-1)."""
    spec = presets[name]
    n = profile.seeds if n_seeds is None else n_seeds
    length = changes.pop("length", profile.length(spec.length))
    if spec.attention.kind == "timer" and "attention" not in changes:  # shortened trials keep their phases
        period = max(5, round(spec.attention.period * length / spec.length))
        changes["attention"] = dataclasses.replace(spec.attention, period=period)
    return [dataclasses.replace(spec, seed=s, length=length, **changes) for s in range(n)]


def run_presets(
    names: Sequence[str], profile: Profile, n_seeds=None, pov_steps=(), condition: str = "thesis", **changes
):
    """Run several presets x seeds in one batch under one condition; returns {name: [log per seed]}."""
    specs = [s for n in names for s in specs_for(n, profile, n_seeds, condition=condition, **changes)]
    logs = run_trials(specs, pov_steps=pov_steps, progress=False)
    out: dict[str, list[pd.DataFrame]] = {n: [] for n in names}
    for s, log in zip(specs, logs):
        out[s.name].append(log)
    return out


CONDITIONS = ("thesis", "ideal")
"""The named conditions of notebooks 03-07 (aifpaper.conditions): figures from the first, tables from both."""


def run_conditions(names: Sequence[str], profile: Profile, conditions: Sequence[str] = CONDITIONS, **kw) -> dict:
    """run_presets under each condition: {condition: {name: [log per seed]}}."""
    return {c: run_presets(names, profile, condition=c, **kw) for c in conditions}


def by_condition(tables: Mapping[str, pd.DataFrame]) -> pd.DataFrame:
    """Per-condition tables stacked, with a leading "condition" column."""
    return pd.concat(tables, names=["condition"]).reset_index(0).reset_index(drop=True)


def per_trial(runs_by: Mapping[str, Mapping[str, Sequence[pd.DataFrame]]], table) -> pd.DataFrame:
    """table(logs) -> DataFrame for every condition and trial of run_conditions' output, stacked with leading
    "condition" and "trial" columns."""
    return by_condition(
        {c: pd.concat({n: table(r[n]) for n in r}, names=["trial"]).reset_index(0) for c, r in runs_by.items()}
    )


def condition_cells(cells: Sequence[Mapping], conditions: Sequence[str] = CONDITIONS) -> list[dict]:
    """Sweep cells repeated under each condition (run_sweep varies "condition" like any other field)."""
    return [{"condition": c, **cell} for c in conditions for cell in cells]


def metrics_frame(logs: Sequence[pd.DataFrame]) -> pd.DataFrame:
    """One row per log (seed): every metric under both definitions."""
    rows = []
    for log in logs:
        rows.append({"trial": log.attrs["name"], "seed": log.attrs["seed"], **summarize_log(log)})
    return pd.DataFrame(rows)


def original_metrics(name: str, target: int, other: int | None) -> dict:
    """The original log's metrics under both definitions (last row dropped by the loader)."""
    log = reference.load(name)
    o = metrics.summarize(log, target=target, other=other, definition="original")
    v = metrics.summarize(log, target=target, other=other, definition="vector")
    return o | {f"{k}_vector": x for k, x in v.items()}


def versus_original(logs: Sequence[pd.DataFrame], keys: Sequence[str] = METRICS) -> pd.DataFrame:
    """Ours (mean, sd, median over seeds, and how many seeds had the metric defined) beside the original."""
    df = metrics_frame(logs)
    a = logs[0].attrs
    orig = original_metrics(a["reference"], a["target"], a["other"]) if a.get("reference") else {}
    rows = []
    for k in keys:
        vals = pd.to_numeric(df[k], errors="coerce")
        rows.append({"metric": k, "ours_mean": vals.mean(), "ours_sd": vals.std(ddof=1) if len(vals) > 1 else np.nan,
                     "ours_median": vals.median(), "defined": f"{vals.notna().sum()}/{len(vals)}",
                     "original": orig.get(k)})  # fmt: skip
    return pd.DataFrame(rows)


def steps_to_reach(log: pd.DataFrame, k: int, start: int = 0, end: int | None = None) -> int | None:
    """Steps after row `start` until object k is first within REACH_PX of the centre (None if never)."""
    r = metrics.radial(log, k, "true")[start:end]
    hit = np.flatnonzero(r <= REACH_PX)
    return int(hit[0]) if len(hit) else None


def focus_checks(logs: Sequence[pd.DataFrame], unseen_window: int = 50) -> pd.DataFrame:
    """The §5.1 behaviour checks per seed: reach time, final error, and the unseen ball's belief.

    unseen_ok: the belief about the other ball stays within 5 px (radial difference) of the truth for
    `unseen_window` steps after it leaves the view (None when it never leaves).
    """
    rows = []
    for log in logs:
        t, o = log.attrs["target"], log.attrs["other"]
        r_t = metrics.radial(log, t, "true")
        row = {"seed": log.attrs["seed"], "reach_steps": steps_to_reach(log, t), "final_px": float(r_t[-1])}
        first = metrics.time_out_of_view(log, o) if o is not None else None
        if first is not None:
            gap = np.abs(metrics.radial(log, o, "true") - metrics.radial(log, o, "est"))[first : first + unseen_window]
            row |= {"other_leaves_at": first, "unseen_max_err_px": float(gap.max()), "unseen_ok": bool(gap.max() <= 5)}
        moving = logs[0].attrs["spec"]["scene"]["balls"][t]["motion"] != "static"
        if moving and row["reach_steps"] is not None:
            row["mean_px_after_reach"] = float(r_t[row["reach_steps"] :].mean())
        rows.append(row)
    return pd.DataFrame(rows)


def phases(log: pd.DataFrame) -> list[tuple[int, int, int]]:
    """Attention phases of a log as (start row, end row exclusive, attended object), from `attended`."""
    att = log["attended"].to_numpy()
    cuts = [0, *(np.flatnonzero(np.diff(att) != 0) + 1).tolist(), len(att)]
    return [(s, e, int(att[s])) for s, e in zip(cuts[:-1], cuts[1:])]


def shift_checks(logs: Sequence[pd.DataFrame], min_steps: int = 10) -> pd.DataFrame:
    """The §5.2 checks per seed and attention phase: does the camera turn toward the newly attended ball?

    turned: the attended ball's true radial distance at the end of the phase is below its value at the
    start (or it is reached within the phase); reached_after: steps into the phase until it is within
    REACH_PX (None if never). Phases shorter than `min_steps` are left out: the timer flips on the last step of
    a 300- or 600-step trial (step 300 is a multiple of the 100-step period), and one step says nothing.
    """
    rows = []
    for log in logs:
        for i, (start, end, j) in enumerate(p for p in phases(log) if p[1] - p[0] >= min_steps):
            r = metrics.radial(log, j, "true")
            reached = steps_to_reach(log, j, start, end)
            rows.append({"seed": log.attrs["seed"], "phase": i, "attended": j, "start_step": start + 1,
                         "r_start_px": float(r[start]), "r_end_px": float(r[end - 1]), "reached_after": reached,
                         "turned": bool(r[end - 1] < r[start] or reached is not None)})  # fmt: skip
    return pd.DataFrame(rows)


# -- chapter 5.3-5.4 and Appendix B: the author's field names, Table 5.1, sweeps ---------------------------
AUTHOR = {"red_reach_err": "reach_error", "red_reach_time": "reach_time", "red_reach_stab": "reach_stability",
          "red_perc_err": "perception_error", "blue_perc_err": "perception_error_other",
          "red_perc_stab": "perception_stability", "blue_perc_stab": "perception_stability_other",
          "blue_angle_std": "angle_std_other", "opm": "opm"}  # fmt: skip
"""The author's summary fields (red = target, blue = other) -> our summarize() keys."""

TABLE_5_1 = ("reach_error", "reach_time", "reach_stability", "perception_error", "perception_error_other",
             "perception_stability", "perception_stability_other", "opm")  # fmt: skip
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

UNITS = {"reach_error": "px", "reach_time": "steps", "reach_stability": "px", "perception_error": "px",
         "perception_error_other": "px", "perception_stability": "px", "perception_stability_other": "px",
         "opm": "1/px", "angle_std_other": "rad"}  # fmt: skip
"""Unit of each summarize() metric (and of its `_vector` twin)."""

SWEEP_METRICS = ("reach_error", "reach_time", "reach_stability", "perception_error", "perception_error_other",
                 "perception_stability", "perception_stability_other", "opm")  # fmt: skip
"""The metrics of Appendix B, Fig. B.1 (one panel each)."""

APPENDIX_B2 = {"B_2": "reach_error", "B_3": "reach_stability", "B_4": "reach_time", "B_5": "perception_error",
               "B_6": "perception_error_other", "B_7": "opm"}  # fmt: skip
"""Thesis figure (Fig. B.2-B.7) -> the metric it shows for all four swept parameters (Appendix B.2 captions)."""

SWEEP_PARAMS = ("alpha", "beta", "pi_vis", "k")
"""The swept parameters in the order of the panels (a)-(d) of Fig. B.2-B.7."""

GRIDS = {
    "alpha": [round(0.1 * i, 1) for i in range(11)],
    "beta": [0.01, 0.05, 0.07, 0.1, 0.15, 0.2, 0.5, 0.7, 1.0, 2.0, 5.0],
    "k": [0.02, 0.04, 0.06, 0.08, 0.1, 0.12, 0.14, 0.16, 0.2, 0.3, 0.5],
    "pi_vis": [1e-4, 5e-4, 1e-3, 2.5e-3, 5e-3, 6e-3, 7.5e-3, 1e-2, 2e-2, 5e-2, 1e-1],
}
"""The Appendix B.2 sweep grids (the values of the original logs' file names)."""

RATIOS = {0.1: 10, 0.1429: 7, 0.2: 5, 0.25: 4, 0.5: 2}
"""Appendix B.1: mean-mode ratio m -> 'mean every N-th step' (ModeSchedule.ratio(N))."""

KEY_RTOL = 1e-3
"""Relative tolerance of float keys (m = 0.1429 against 1/7, pi_vis = 1e-4): grid values differ by far more."""


def _ours(metric: str) -> str:
    return AUTHOR.get(metric, metric)


def at(values, key: float) -> np.ndarray:
    """Boolean mask of the entries of `values` equal to the float `key` within KEY_RTOL (NaN never matches)."""
    v = pd.to_numeric(pd.Series(values), errors="coerce").to_numpy(dtype=float)
    return np.isclose(v, key, rtol=KEY_RTOL, atol=0.0)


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


def table_5_1(runs: Mapping[str, Sequence[pd.DataFrame]]) -> pd.DataFrame:
    """Thesis Table 5.1 reproduced: per exclusive-mode run and metric, ours over seeds (mean, sd with
    ddof = 1, n = seeds with the metric defined) under the author's and the vector definitions, beside the
    thesis value and the original log's values. Each run's mode and scenario come from its logs' spec."""
    ref = reference.table_5_1()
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
    return pd.DataFrame(rows)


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


def mode_ratio_cells() -> list[dict]:
    """The Appendix B.1 sweep as run_sweep cells."""
    return [{"modes": ModeSchedule.ratio(n)} for n in RATIOS.values()]


def mode_ratio_reference() -> pd.DataFrame:
    """The original single runs of Appendix B.1, one row per m, our metric names as columns."""
    r = reference.mode_ratios()
    r = r[r.run != "change_50_clean"]
    wide = r.pivot_table(index="m", columns="metric", values="value", aggfunc="first").rename(columns=AUTHOR)
    return wide.reset_index()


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


# -- the thesis's claims, each decided by one rule on our seeds --------------------------------------------
# A claim says that a metric is larger under one condition than under another ("closest drifts": reach error
# closest > mean). verdict() decides it from our seeds; every claim row also gives our effect (the difference
# of the means, in the metric's unit) beside the thesis's (from the original single runs) and their ratio.
VERDICTS = ("reproduced", "direction only", "not reproduced", "undecided")
"""The possible verdicts, see verdict()."""

MIN_SEEDS = 2
"""Seeds a condition needs for a verdict: with fewer the seed spread (sd, ddof = 1) is undefined."""

SPREAD_RULE = "|mean_a - mean_b| > sqrt(sd_a^2 + sd_b^2)"
"""When a difference counts as beyond the seed spread (sd over seeds, ddof = 1): see beyond_spread()."""

FAIL_PX = 5.0
"""A run fails when its final reach error exceeds this, px, or it diverged (ours and the original single runs)."""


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


def verdict(larger: SeedStats, smaller: SeedStats) -> str:
    """Verdict on the claim "the metric is larger under `larger` than under `smaller`".

    "undecided": a condition has fewer than MIN_SEEDS seeds with the metric defined; "not reproduced": the
    means are not in the claim's order (equal means included); "reproduced": in order and beyond_spread;
    "direction only": in order but within the seed spread.
    """
    stats = [larger.mean, larger.sd, smaller.mean, smaller.sd]
    if min(larger.n, smaller.n) < MIN_SEEDS or not np.isfinite(stats).all():
        return "undecided"
    if not larger.mean > smaller.mean:
        return "not reproduced"
    return "reproduced" if beyond_spread(larger, smaller) else "direction only"


def combined(verdicts: Sequence[str]) -> str:
    """One verdict for a claim made of several comparisons: "not reproduced" if any is; else "undecided" if any
    is (or there are none); else "direction only" if any is; else "reproduced"."""
    for v in ("not reproduced", "undecided", "direction only"):
        if v in verdicts or (v == "undecided" and not verdicts):
            return v
    return "reproduced"


def comparison(claim: str, metric: str, unit: str, larger: tuple[str, SeedStats], smaller: tuple[str, SeedStats],
               thesis_effect: float | None) -> dict:  # fmt: skip
    """One claim row: "metric under larger[0] > under smaller[0]", our seeds' stats, effects and the verdict.

    ours_effect = mean(larger) - mean(smaller) and thesis_effect (the same difference in the original single
    runs) are in `unit`, positive in the claim's direction; effect_ratio = ours / thesis (NaN if the thesis's
    is 0 or missing); ours_spread = sqrt(sd_larger^2 + sd_smaller^2).
    """
    (la, a), (lb, b) = larger, smaller
    t = np.nan if thesis_effect is None else float(thesis_effect)
    effect = a.mean - b.mean
    return {"claim": claim, "metric": metric, "unit": unit, "larger": la, "smaller": lb,
            "larger_mean": a.mean, "larger_sd": a.sd, "larger_n": a.n, "smaller_mean": b.mean, "smaller_sd": b.sd,
            "smaller_n": b.n, "ours_effect": effect, "ours_spread": float(np.hypot(a.sd, b.sd)), "thesis_effect": t,
            "effect_ratio": effect / t if np.isfinite(t) and t != 0 else np.nan,
            "verdict": verdict(a, b)}  # fmt: skip


def _summary_row(claim: str, rows: Sequence[dict]) -> dict:
    """A claim row that only combines the verdicts of `rows` (no effect of its own)."""
    return {"claim": claim, "metric": "all of the above", "verdict": combined([r["verdict"] for r in rows])}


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


BEST_RATIO = 0.2
"""Appendix B.1's choice of the mean-mode ratio m (the mean intention every fifth step)."""

RATIO_CLAIMS = (("opm", "higher"), ("perception_error", "lower"))
"""What makes m = BEST_RATIO the best compromise: (metric, better when)."""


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
    return pd.DataFrame([*rows, _summary_row("20 % mean is the best compromise", rows)])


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


# -- chapter 4: the VAE -----------------------------------------------------------------------------------
def layer_table(model, input_shape: tuple[int, ...]) -> pd.DataFrame:
    """Top-level layers of a network with their output shapes and parameter counts (one forward pass)."""
    import torch

    rows, hooks = [], []
    for name, mod in model.named_children():
        hooks.append(mod.register_forward_hook(
            lambda m, i, o, name=name: rows.append({"layer": name, "type": type(m).__name__,
                                                    "output": tuple(o.shape[1:]),
                                                    "params": sum(p.numel() for p in m.parameters())})))  # fmt: skip
    with torch.no_grad():
        model(torch.zeros(1, *input_shape))
    for h in hooks:
        h.remove()
    return pd.DataFrame(rows)


def history_frame(history: Mapping) -> pd.DataFrame:
    """A training history (vae.train / data/ideal/history.json) as one row per epoch, per-ball columns."""
    rows = []
    for r in history["epochs"]:
        row = {k: v for k, v in r.items() if not isinstance(v, list)}
        for key in ("val_err_mean", "val_err_p95"):
            for k, v in enumerate(r.get(key, [])):
                row[f"{key}_{k}"] = v
        rows.append(row)
    return pd.DataFrame(rows)


def traversal_images(vae, z0, values: Sequence[float]):
    """Decodings (L, n, 3, H, W) of z0 with one latent at a time set to each of `values`."""
    import torch

    z0 = torch.as_tensor(z0, dtype=torch.float32).reshape(1, -1)
    L = z0.shape[1]
    z = z0.repeat(L * len(values), 1).reshape(L, len(values), L)
    for i in range(L):
        z[i, :, i] = torch.as_tensor(values, dtype=torch.float32)
    with torch.no_grad():
        out = vae.decode(z.reshape(-1, L)).clamp(0, 1)
    return out.reshape(L, len(values), *out.shape[1:]).numpy()


def mean_intentions(vae, focus) -> dict:
    """The mean-mode visual intention of each object decoded as an image, and where it puts every object.

    Returns {"images": (K, 3, H, W), "pixels": (K, K, 2)}: pixels[i, k] is object k's position (px) in the
    intention "object i is centred".
    """
    import torch

    from .camera import latent_to_pixels

    K = len(focus)
    means = torch.stack([torch.as_tensor(f, dtype=torch.float32).mean(0) for f in focus])
    with torch.no_grad():
        images = vae.decode(means).clamp(0, 1).numpy()
    return {"images": images, "pixels": latent_to_pixels(means[:, : 2 * K].reshape(K, K, 2)).numpy()}


HELD_OUT = {"n_frames": 2000, "seed": 12345}
"""The freshly rendered held-out frames every VAE is evaluated on (never used in training)."""


CARRIED_CARD_FIELDS = ("description", "experiments", "experiments_protocol", "prior_variance_comparison")
"""Card fields a retraining of the shipped recipe keeps from the shipped card: they say why the recipe was
chosen (the experiments behind it), not what one training run measured."""


def _colour_centroid(image: np.ndarray, channel: int, margin: float = 0.3) -> list | None:
    """[u, v, n] of the pixels of an image (3, H, W) in [0, 1] whose `channel` exceeds both others by more
    than `margin`: their mean position (px, pixel i covering [i, i + 1)) and count; None when there are none."""
    others = np.delete(image, channel, axis=0).max(0)
    rows, cols = np.nonzero(image[channel] - others > margin)
    if len(rows) == 0:
        return None
    return [round(float(cols.mean()) + 0.5, 1), round(float(rows.mean()) + 0.5, 1), int(len(rows))]


def _decoder_vjp_ms(vae, repeats: int = 100) -> float:
    """Median wall time of one decoder forward + VJP (vae.decoder_vjp) at batch 1 on one torch thread, ms."""
    import time

    import torch

    from .vae import decoder_vjp

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        z, image = torch.zeros(1, vae.latent_dim), torch.zeros(1, 3, vae.config.image_size, vae.config.image_size)
        decoder_vjp(vae.decoder, z, image)  # warm-up
        secs = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            decoder_vjp(vae.decoder, z, image)
            secs.append(time.perf_counter() - t0)
    finally:
        torch.set_num_threads(threads)
    return 1000 * float(np.median(secs))


def training_card(model, history: Mapping, frames, data_cfg, description: str, carry: Mapping | None = None):
    """The model card of one training run of `model` on `frames` (collected by DatasetConfig `data_cfg`), and
    its focus sets: (card, focus sets, radii px) for vae.save_vae(..., focus=..., focus_card={"radius_px"}).

    The card has the fields of the shipped one: dataset (train, split, held-out configs), epochs planned and
    run, stopped_early, wall_time_s (s), machine, torch, validation (coordinate errors on the HELD_OUT frames,
    px, and whether they meet the bar mean <= 1 px, p95 <= 2 px per ball), final_split_val (the last epoch's
    row of the history), decoder_vjp_ms_batch1_1thread (ms), mean_intention (per focus set: column means, the
    pixel position of every object in latent units -> px, and the decoded balls' colour centroids [u, v, n]);
    `carry` adds fields kept from another card (CARRIED_CARD_FIELDS for a retraining of the shipped recipe).
    """
    import platform

    import torch

    from . import vae as V
    from .dataset import DatasetConfig, collect

    cfg = model.config
    held_cfg = DatasetConfig(**HELD_OUT)
    per = V.coordinate_errors(model, collect(held_cfg, progress=False))["per_ball"]
    sets, radii = V.build_focus_sets(model, frames)
    mi = mean_intentions(model, sets)
    colours = {"red": 0, "green": 1, "blue": 2}
    balls = [b for b in data_cfg.balls if b in colours]
    vf = cfg.val_fraction
    card = {
        "description": description,
        "dataset": {
            "train": dataclasses.asdict(data_cfg) | {"n_frames": len(frames)},
            "train_split": f"{100 * (1 - vf):g}% / {100 * vf:g}% by seed {cfg.seed}",
            "held_out": dataclasses.asdict(held_cfg),
        },
        "epochs_planned": cfg.epochs,
        "epochs_run": len(history["epochs"]),
        "stopped_early": bool(history.get("stopped_early", False)),
        "wall_time_s": history["wall_s"],
        "machine": f"{platform.machine()}, torch.set_num_threads({torch.get_num_threads()}), CPU",
        "torch": torch.__version__,
        "validation": {
            "frames": f"held-out DatasetConfig(n_frames={held_cfg.n_frames}, seed={held_cfg.seed}), visible balls only",
            "per_ball": per,
            "units": "pixels, |latent_to_pixels(encoder mean) - true clipped projection|",
            "bar": "mean <= 1.0 px and p95 <= 2.0 px per ball",
            "meets_bar": all(p["n"] > 0 and p["mean"] <= 1.0 and p["p95"] <= 2.0 for p in per),
        },
        "final_split_val": history["epochs"][-1],
        "decoder_vjp_ms_batch1_1thread": _decoder_vjp_ms(model),
        "mean_intention": {
            f"focus_{k}": {
                "column_mean": torch.as_tensor(s).mean(0).tolist(),
                "latent_px": mi["pixels"][k].tolist(),
                **{f"decoded_{b}_centroid_u_v_npx": _colour_centroid(mi["images"][k], colours[b]) for b in balls},
            }
            for k, s in enumerate(sets)
        },
    }
    return card | dict(carry or {}), sets, radii


def vae_for_profile(profile: Profile, progress: bool = False, bundle=None):
    """The VAE of a profile's notebook 02 run: (vae, history, card).

    bundle: the shipped bundle (default data/ideal/). tiny: trains the shipped recipe for 2 epochs on a few
    hundred frames into the bundle build/smoke_vae/ (never data/); shipped: loads the bundle as it is (every
    member hash-checked); full: retrains the shipped recipe (its card's config) on the full 47,000 frames and
    writes a complete new bundle (weights, card with the shipped card's fields, history, focus sets), which
    replaces the shipped one only once it is complete.
    """
    from . import vae as V
    from .dataset import DatasetConfig, collect

    shipped = V.bundle(bundle)
    if profile.train == "shipped":
        return V.load_vae(shipped), V.read_history(shipped), V.verify(shipped)
    card = V.read_card(shipped)
    cfg = V.VAEConfig(**card["config"])
    if profile.train == "tiny":
        cfg = dataclasses.replace(cfg, epochs=2, batch_size=64, warmup_steps=10)
        data_cfg, out, carry = DatasetConfig(n_frames=profile.sample_frames, seed=2), paths.build("smoke_vae"), None
        description = f"smoke: the shipped recipe for {cfg.epochs} epochs on {data_cfg.n_frames} frames"
    else:
        data_cfg, out = DatasetConfig(), shipped
        carry = {k: card[k] for k in CARRIED_CARD_FIELDS if k in card}
        description = carry.get("description", "the shipped recipe retrained")
    V.files.check_target(out)  # before hours of training, not after
    frames = collect(data_cfg)
    model, history = V.train(cfg, frames, progress=progress, history_epochs=(1, 2, cfg.epochs))
    new_card, sets, radii = training_card(model, history, frames, data_cfg, description, carry)
    written = V.save_vae(model, out, new_card, history=history, focus=sets, focus_card={"radius_px": radii})
    return model, history, written
