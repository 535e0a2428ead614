"""Bottom-up attention (notebook 08): the original code's visual action rules on the baseline scene.

The thesis turns the camera by the attended ball's visual prediction error; the original code also carries
the ball with the largest error (bottom-up), the smallest, and the mean over balls (aifpaper.actions). The
presets action_<rule> run each on the precision baseline's scene and parameters. Per rule and condition over
seeds: how many reach the target, the target's final believed radius, and how the belief about the other
(unseen) ball moves: its drift (first to last belief) and its path length. rules_values: what notebook 08's
bottom-up section says of that table.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
import pandas as pd

from .. import metrics
from ..actions import names as rule_names
from ..plumbing.profiles import Profile
from .prose import span
from .runs import CONDITIONS, run_conditions, summarize_log
from .tables import conditions_of

RULES = ("attended", "largest_error", "smallest_error", "mean")
"""The rules of the original code, in the order the table shows them."""
PRESETS = tuple(f"action_{r}" for r in RULES)


def run(profile: Profile, conditions: Sequence[str] = CONDITIONS, **kw) -> dict:
    """Every rule preset over the profile's seeds under each condition: {condition: {preset: [logs]}}."""
    missing = [r for r in RULES if r not in rule_names()]
    if missing:
        raise ValueError(f"action rules {missing} are not registered (aifpaper.actions)")
    return run_conditions(list(PRESETS), profile, conditions=conditions, **kw)


def _path(xy: np.ndarray) -> float:
    return float(np.linalg.norm(np.diff(xy, axis=0), axis=1).sum())


def trial_row(log: pd.DataFrame) -> dict:
    """One trial: reach time (steps, NaN without a reach), final true and believed radius of the target, and
    the other ball's belief drift and path length (px)."""
    t, o = log.attrs["target"], log.attrs["other"]
    est_o = metrics.position(log, o, "est")
    return {"seed": log.attrs["seed"], "reach_time": summarize_log(log)["reach_time"],
            "final_radius_px": float(metrics.radial(log, t, "true")[-1]),
            "final_believed_radius_px": float(metrics.radial(log, t, "est")[-1]),
            "other_drift_px": float(np.linalg.norm(est_o[-1] - est_o[0])), "other_path_px": _path(est_o)}  # fmt: skip


def table(runs_by: Mapping[str, Mapping[str, Sequence[pd.DataFrame]]]) -> pd.DataFrame:
    """One row per (condition, rule): seeds that reach ("k/n"), median reach time (steps) and the means over
    seeds of trial_row's distances (px)."""
    rows = []
    for c, runs in runs_by.items():
        for name, logs in runs.items():
            per = pd.DataFrame([trial_row(lg) for lg in logs])
            reach = pd.to_numeric(per["reach_time"], errors="coerce")
            rows.append({"condition": c, "rule": name.removeprefix("action_"),
                         "reached": f"{int(reach.notna().sum())}/{len(per)}", "reach_time_median": reach.median(),
                         **{k: float(per[k].mean()) for k in ("final_radius_px", "final_believed_radius_px",
                                                               "other_drift_px", "other_path_px")}})  # fmt: skip
    return pd.DataFrame(rows)


def reaching(t: pd.DataFrame, condition: str) -> list[str]:
    """The rules under which at least one seed reaches the target."""
    r = t[t.condition == condition]
    return [rule for rule, k in zip(r.rule, r.reached) if int(str(k).split("/")[0]) > 0]


def rules_values(table: pd.DataFrame) -> dict:
    """Notebook 08's bottom-up section: which action rules reach the target, and how each moves the belief
    about the unseen ball. table: analysis.rules.table. The values notebooks/templates/08_rules.md.j2 words
    (conclusions.rules renders it)."""
    per = []
    for c in conditions_of(table):
        t = table[table.condition == c]
        ok = reaching(table, c)
        every = [r.rule for r in t.itertuples() if str(r.reached).split("/")[0] == str(r.reached).split("/")[1]]
        per.append({
            "c": c, "ok": ok, "every": bool(ok) and set(ok) == set(every),
            "far": [{"rule": r.rule, "px": r.final_radius_px} for r in t.itertuples() if r.rule not in ok],
            "times": [{"rule": r.rule, "steps": r.reach_time_median} for r in t.itertuples() if r.rule in ok],
            "drift": span(t.other_drift_px), "path": span(t.other_path_px), "radius": span(t.final_believed_radius_px),
        })  # fmt: skip
    return {"conditions": per}
