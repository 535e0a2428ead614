"""The lockstep trial runner: presets, log format, batching, determinism, divergence, bad input."""

import dataclasses

import numpy as np
import pandas as pd
import pytest

import aifpaper as ap
from aifpaper import reference
from aifpaper.agent import AgentParams, DivergenceError
from aifpaper.trial import presets, run_trials

ARCH_PRESETS = """focus_static_visible_red focus_static_visible_blue focus_static_invisible_red
focus_static_invisible_blue focus_moving shift_static_visible shift_static_invisible
shift_static_invisible_toggle shift_moving modes_visible_mean modes_visible_closest modes_invisible_mean
modes_invisible_closest ratio_10 ratio_14 ratio_20 ratio_25 ratio_50 precision_baseline""".split()


def test_every_preset_of_the_design_exists_and_names_its_original_log():
    thesis = [name for name, p in presets.items() if len(p.scene.balls) == 2 and not name.startswith("action_")]
    assert sorted(thesis) == sorted(ARCH_PRESETS)
    names = set(reference.names())
    for name in thesis:
        assert presets[name].reference in names
    beyond = {name: p for name, p in presets.items() if name not in thesis}  # no original log
    assert sorted(beyond) == ["action_attended", "action_largest_error", "action_mean", "action_smallest_error",
                              "three_cycle", "three_focus_blue", "three_focus_green", "three_focus_red"]  # fmt: skip
    assert all(p.reference is None for p in beyond.values())
    assert all(len(p.scene.balls) == 3 for n, p in beyond.items() if n.startswith("three_"))


def test_preset_layouts_match_the_original_first_rows():
    # the first logged projection of each original log is where our scene puts the balls at step 1
    for name in ["focus_static_visible_red", "focus_static_invisible_red", "shift_static_visible",
                 "modes_visible_mean", "focus_moving", "shift_moving"]:  # fmt: skip
        spec = presets[name]
        ref = reference.load(spec.reference)
        uv = ap.camera.project(np.array([b.position for b in spec.scene.balls]), 0, 0)
        np.testing.assert_allclose(uv[0], ref.loc[0, ["true_u_0", "true_v_0"]], atol=0.05)
        np.testing.assert_allclose(uv[1], ref.loc[0, ["true_u_1", "true_v_1"]], atol=0.05)


def test_unknown_preset_lists_valid_names():
    with pytest.raises(KeyError, match="focus_static_visible_red"):
        presets["focus_statik_visible_red"]


def test_log_columns_and_attrs(tiny_vae, tiny_focus):
    spec = dataclasses.replace(presets["shift_static_visible"], length=30)
    (log,) = run_trials([spec], tiny_vae, tiny_focus, pov_steps=[5], progress=False)
    for c in [
        "step",
        "t",
        "need_0",
        "est_u_0",
        "est_v_0",
        "true_u_0",
        "true_v_0",
        "pitch",
        "yaw",
        "attended",
        "mode",
    ]:
        assert c in log.columns
    assert len(log) == 30 and log["step"].tolist() == list(range(1, 31))
    assert log.attrs["seed"] == spec.seed and log.attrs["version"] == ap.__version__
    assert set(log.attrs["pov"]) == {5}
    assert log.attrs["pov"][5]["image"].shape == (3, 32, 32)
    # the sensor period is 2: logged projections change at most every second row (as in the original)
    changes = np.flatnonzero(np.diff(log["true_u_0"].to_numpy()) != 0) + 1
    assert all(c % 2 == 0 for c in changes)


def test_batch_equals_single_runs(tiny_vae, tiny_focus):
    specs = [
        dataclasses.replace(presets["focus_static_invisible_red"], length=40, seed=1),
        dataclasses.replace(presets["shift_moving"], length=25, seed=2),
        dataclasses.replace(presets["modes_visible_mean"], length=40, params=AgentParams(alpha=0.2), seed=3),
    ]
    together = run_trials(specs, tiny_vae, tiny_focus, progress=False)
    for spec, log in zip(specs, together):
        (alone,) = run_trials([spec], tiny_vae, tiny_focus, progress=False)
        assert len(alone) == spec.length
        pd.testing.assert_frame_equal(alone, log, check_exact=True)  # to the last bit (agent, worlds)


def test_same_seed_identical_logs(tiny_vae, tiny_focus):
    spec = dataclasses.replace(presets["focus_moving"], length=40, seed=7)
    a, b = (run_trials([spec], tiny_vae, tiny_focus, progress=False)[0] for _ in range(2))
    pd.testing.assert_frame_equal(a, b, check_exact=True)
    (c,) = run_trials([dataclasses.replace(spec, seed=8)], tiny_vae, tiny_focus, progress=False)
    assert not a["cmd_yaw"].equals(c["cmd_yaw"])


def test_divergence_raises_or_marks(tiny_vae, tiny_focus):
    bad = dataclasses.replace(presets["precision_baseline"], length=60, params=AgentParams(pi_vis=1e30, alpha=0.0))
    good = dataclasses.replace(presets["precision_baseline"], length=60)
    with pytest.raises(DivergenceError, match="step"):
        run_trials([bad], tiny_vae, tiny_focus, progress=False)
    logs = run_trials([good, bad], tiny_vae, tiny_focus, progress=False, on_divergence="mark")
    assert logs[0].attrs["status"] == "ok" and len(logs[0]) == 60
    assert logs[1].attrs["status"] == "diverged" and len(logs[1]) < 60
    assert "step" in logs[1].attrs["error"]


def test_bad_specs():
    with pytest.raises(ValueError, match="length"):
        dataclasses.replace(presets["focus_moving"], length=0)
    with pytest.raises(ValueError, match="needs"):
        dataclasses.replace(presets["focus_moving"], needs=ap.needs.ConstantNeeds((1.0,)))
    with pytest.raises(ValueError, match="target"):
        dataclasses.replace(presets["focus_moving"], target=5)


def test_model_vae_and_focus_belong_together(tiny_vae, tiny_focus):
    spec = dataclasses.replace(presets["focus_static_visible_red"], length=4)
    with pytest.raises(ValueError, match="focus sets without a vae"):
        run_trials([spec], focus=tiny_focus, progress=False)
    with pytest.raises(ValueError, match="not loaded from a bundle"):
        run_trials([spec], tiny_vae, progress=False)
    with pytest.raises(ValueError, match="not both"):
        run_trials([spec], tiny_vae, tiny_focus, model="ideal", progress=False)
    import aifpaper as ap

    (by_name,) = run_trials([spec], model="ideal", progress=False)  # a condition's model, its focus sets
    (by_bundle,) = run_trials([spec], model=ap.condition.VAES["ideal"], progress=False)
    (by_vae,) = run_trials([spec], ap.load_vae(), progress=False)  # the bundle it came from: its own focus sets
    (own,) = run_trials([spec], ap.load_vae(), ap.load_focus(), progress=False)
    for log in (by_name, by_bundle, by_vae):
        pd.testing.assert_frame_equal(log, own, check_exact=True)
    assert ap.load_vae(ap.condition.VAES["fitted"]).bundle == str(ap.condition.VAES["fitted"])
