"""The closed loop with the shipped VAEs: the §5.1 focus behaviour under both conditions.

Unit tests elsewhere use an untrained VAE; this one runs the shipped models end to end (world -> agent ->
camera) and checks notebook 03's bars on the median over seeds: the target is reached (within REACH_PX of the
image centre) within MAX_REACH_STEPS steps and ends at most FINAL_PX from the centre.
"""

import dataclasses

import numpy as np
import pytest

import aifpaper as ap
from aifpaper.analysis.focus import FINAL_PX, MAX_REACH_STEPS, focus_checks

PRESETS = ("focus_static_visible_red", "focus_static_invisible_red")
SEEDS = (0, 1)


@pytest.fixture(scope="module")
def checks():
    specs = [dataclasses.replace(ap.presets[n], seed=s, condition=c)
             for c in ("thesis", "ideal") for n in PRESETS for s in SEEDS]  # fmt: skip
    logs = ap.run_trials(specs, progress=False)
    return {(s.condition, s.name, s.seed): focus_checks([log]).iloc[0] for s, log in zip(specs, logs)}


@pytest.mark.parametrize("condition", ["thesis", "ideal"])
@pytest.mark.parametrize("name", PRESETS)
def test_the_target_is_reached_and_held(checks, condition, name):
    rows = [checks[(condition, name, s)] for s in SEEDS]
    assert all(r["reach_steps"] is not None for r in rows), rows  # every seed reaches the target
    assert np.median([r["reach_steps"] for r in rows]) <= MAX_REACH_STEPS, rows
    assert np.median([r["final_px"] for r in rows]) <= FINAL_PX, rows


def test_the_invisible_scene_loses_the_other_ball_from_view(checks):
    # the invisible layout's point: the blue ball leaves the view while the camera turns to red
    for condition in ("thesis", "ideal"):
        for seed in SEEDS:
            assert checks[(condition, "focus_static_invisible_red", seed)]["other_leaves_at"] >= 1
