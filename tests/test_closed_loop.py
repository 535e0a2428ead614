"""The closed loop with the shipped VAEs: the §5.1 focus behaviour under both conditions.

Unit tests elsewhere use an untrained VAE; this one runs the shipped models end to end (world -> agent ->
camera) and checks notebook 03's bars: the target is reached (within REACH_PX of the image centre) by
MAX_REACH_STEPS and is still within REACH_PX at the last step.
"""

import dataclasses

import pytest

import aifpaper as ap
from aifpaper.analysis.focus import MAX_REACH_STEPS, REACH_PX, focus_checks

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
@pytest.mark.parametrize("seed", SEEDS)
def test_the_target_is_reached_and_held(checks, condition, name, seed):
    row = checks[(condition, name, seed)]
    assert row["reach_steps"] is not None and row["reach_steps"] <= MAX_REACH_STEPS, row.to_dict()
    assert row["final_px"] <= REACH_PX, row.to_dict()


def test_the_invisible_scene_loses_the_other_ball_from_view(checks):
    # the invisible layout's point: the blue ball leaves the view while the camera turns to red
    for condition in ("thesis", "ideal"):
        for seed in SEEDS:
            assert checks[(condition, "focus_static_invisible_red", seed)]["other_leaves_at"] >= 1
