"""Runs shared by every chapter: a preset over seeds and conditions, and its metrics beside the original log's."""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence

import numpy as np
import pandas as pd

from .. import metrics, reference
from ..plumbing.profiles import Profile
from ..sweep import METRICS, run_trials_pooled, summarize_log
from ..trial import TrialSpec, presets

THESIS_METRICS = ("reach_error", "reach_time", "reach_stability", "perception_error", "perception_error_other",
                  "perception_stability", "perception_stability_other", "opm")  # fmt: skip
"""The eight metrics of thesis Table 5.1 (its rows, in order) and of the panels of Fig. B.1-B.7."""


def specs_for(
    name: str, profile: Profile, n_seeds: int | None = None, vjp_scale: float = 1.0, **changes
) -> list[TrialSpec]:
    """The preset `name` shortened for the profile, one spec per seed (seeds 0 .. n-1); vjp_scale: the agent's
    AgentParams.vjp_scale (analysis.fragility.LAST_BIT for the perturbed replicate)."""
    spec = presets[name]
    if vjp_scale != 1.0:
        spec = dataclasses.replace(spec, params=dataclasses.replace(spec.params, vjp_scale=vjp_scale))
    n = profile.seeds if n_seeds is None else n_seeds
    length = changes.pop("length", profile.length(spec.length))
    if spec.attention.kind == "timer" and "attention" not in changes:  # shortened trials keep their phases
        period = max(5, round(spec.attention.period * length / spec.length))
        changes["attention"] = dataclasses.replace(spec.attention, period=period)
    return [dataclasses.replace(spec, seed=s, length=length, **changes) for s in range(n)]


def run_presets(
    names: Sequence[str],
    profile: Profile,
    n_seeds=None,
    pov_steps=(),
    condition: str = "thesis",
    workers: int | None = None,
    **changes,
):
    """Run several presets x seeds in one batch under one condition; returns {name: [log per seed]}. `changes`:
    TrialSpec fields, and vjp_scale (specs_for). workers: processes to run on (None: every core,
    sweep.default_workers(); 1: this process), where the trials pay for a pool (sweep.run_trials_pooled); the
    logs are the same."""
    return run_conditions(names, profile, (condition,), n_seeds, pov_steps, workers, **changes)[condition]


CONDITIONS = ("thesis", "ideal")
"""The named conditions of notebooks 03-07 (aifpaper.conditions): figures from the first, tables from both."""


def run_conditions(
    names: Sequence[str],
    profile: Profile,
    conditions: Sequence[str] = CONDITIONS,
    n_seeds=None,
    pov_steps=(),
    workers: int | None = None,
    **changes,
) -> dict:
    """run_presets under each condition, all in one call: {condition: {name: [log per seed]}}. workers: processes
    to run on (None: every core, sweep.default_workers(); 1: this process), where the trials pay for a pool
    (sweep.run_trials_pooled); the logs are the same."""
    specs = [s for c in conditions for n in names for s in specs_for(n, profile, n_seeds, condition=c, **changes)]
    logs = run_trials_pooled(specs, pov_steps=pov_steps, workers=workers)
    out: dict[str, dict[str, list[pd.DataFrame]]] = {c: {n: [] for n in names} for c in conditions}
    for s, log in zip(specs, logs):
        out[s.condition][s.name].append(log)
    return out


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


AUTHOR = {"red_reach_err": "reach_error", "red_reach_time": "reach_time", "red_reach_stab": "reach_stability",
          "red_perc_err": "perception_error", "blue_perc_err": "perception_error_other",
          "red_perc_stab": "perception_stability", "blue_perc_stab": "perception_stability_other",
          "blue_angle_std": "angle_std_other", "opm": "opm"}  # fmt: skip
"""The author's summary fields (red = target, blue = other) -> our summarize() keys."""


UNITS = {"reach_error": "px", "reach_time": "steps", "reach_stability": "px", "perception_error": "px",
         "perception_error_other": "px", "perception_stability": "px", "perception_stability_other": "px",
         "opm": "1/px", "angle_std_other": "rad"}  # fmt: skip
"""Unit of each summarize() metric (and of its `_vector` twin)."""
