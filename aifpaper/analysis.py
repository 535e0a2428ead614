"""Chapter-level analysis the notebooks call: run a preset over seeds, tabulate metrics against the original
log, and check the thesis's behavioural claims with numbers (so no logic lives in a notebook)."""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np
import pandas as pd

from . import metrics, reference
from .profiles import Profile
from .sweep import METRICS, summarize_log
from .trial import TrialSpec, presets, run_trials

REACH_PX = 1.5
"""A target counts as reached within this distance of the image centre, px (the author's threshold)."""


def specs_for(name: str, profile: Profile, n_seeds: int | None = None, **changes) -> list[TrialSpec]:
    """The preset `name` shortened for the profile, one spec per seed (seeds 0 .. n-1)."""
    spec = presets[name]
    n = profile.seeds if n_seeds is None else n_seeds
    length = changes.pop("length", profile.length(spec.length))
    return [dataclasses.replace(spec, seed=s, length=length, **changes) for s in range(n)]


def run_presets(names: Sequence[str], profile: Profile, vae, focus, n_seeds=None, pov_steps=(), **changes):
    """Run several presets x seeds in one batch; returns {name: [log per seed]}."""
    specs = [s for n in names for s in specs_for(n, profile, n_seeds, **changes)]
    logs = run_trials(specs, vae, focus, pov_steps=pov_steps, progress=False)
    out: dict[str, list[pd.DataFrame]] = {n: [] for n in names}
    for s, log in zip(specs, logs):
        out[s.name].append(log)
    return out


def metrics_frame(logs: Sequence[pd.DataFrame]) -> pd.DataFrame:
    """One row per log (seed): every metric under both definitions."""
    rows = []
    for log in logs:
        spec = presets[log.attrs["name"]] if log.attrs["name"] in presets else None
        target, other = log.attrs["target"], log.attrs["other"]
        spec = dataclasses.replace(spec, target=target, other=other) if spec else None
        rows.append({"trial": log.attrs["name"], "seed": log.attrs["seed"], **summarize_log(log, spec)})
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


def shift_checks(logs: Sequence[pd.DataFrame]) -> pd.DataFrame:
    """The §5.2 checks per seed and attention phase: does the camera turn toward the newly attended ball?

    turned: the attended ball's true radial distance at the end of the phase is below its value at the
    start (or it is reached within the phase); reached_after: steps into the phase until it is within
    REACH_PX (None if never).
    """
    rows = []
    for log in logs:
        for i, (start, end, j) in enumerate(phases(log)):
            r = metrics.radial(log, j, "true")
            reached = steps_to_reach(log, j, start, end)
            rows.append({"seed": log.attrs["seed"], "phase": i, "attended": j, "start_step": start + 1,
                         "r_start_px": float(r[start]), "r_end_px": float(r[end - 1]), "reached_after": reached,
                         "turned": bool(r[end - 1] < r[start] or reached is not None)})  # fmt: skip
    return pd.DataFrame(rows)


def table(df: pd.DataFrame, by: str, keys: Sequence[str]) -> pd.DataFrame:
    """mean and sd over seeds of `keys` per value of `by`."""
    num = df[[by, *keys]].copy()
    for k in keys:
        num[k] = pd.to_numeric(num[k], errors="coerce")
    g = num.groupby(by, sort=False)
    out = g.mean().add_suffix("_mean").join(g.std(ddof=1).add_suffix("_sd"))
    return out[[f"{k}_{s}" for k in keys for s in ("mean", "sd")]].reset_index()
