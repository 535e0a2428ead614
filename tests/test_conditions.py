"""Conditions (thesis / ideal / single factors): registry, sensing, models, the calibrated VAE's bounds, and
the thesis condition's behaviour (seed spread, smooth pursuit)."""

import dataclasses

import numpy as np
import pytest
import torch

import aifpaper as ap
from aifpaper import calibration, condition, reference, stability
from aifpaper import vae as V
from aifpaper.world import SceneConfig, Timing, World


def test_registry_lists_every_condition_with_a_description():
    thesis_k2 = {"thesis", "ideal", "ideal+vae", "ideal+focus", "ideal+async"}
    assert thesis_k2 | {"ideal3", "ideal3+async", "thesis3"} == set(ap.conditions)  # three for three balls
    text = repr(ap.conditions)
    assert all(name in text and c.description in text for name, c in ap.conditions.items())
    t, i = ap.conditions["thesis"], ap.conditions["ideal"]
    assert (t.vae, t.focus, t.stale_prop) == ("calibrated", "original", True)
    assert (i.vae, i.focus, i.stale_prop) == ("ideal", "own", False)


def test_spec_condition_is_validated_and_defaults_to_thesis():
    assert ap.presets["focus_moving"].condition == "thesis"
    with pytest.raises(ValueError, match=r"TrialSpec.condition = 'thesys' is not one of thesis, ideal"):
        dataclasses.replace(ap.presets["focus_moving"], condition="thesys")
    with pytest.raises(KeyError, match="valid conditions: thesis, ideal"):
        condition.get("nope")


def test_load_vae_by_condition():
    ideal = ap.load_vae(condition="ideal")
    assert V.read_card(condition.VAES["ideal"])["sha256"] == V.read_card()["sha256"]
    cal = ap.load_vae(condition="thesis")
    for (ka, a), (kb, b) in zip(ideal.encoder.state_dict().items(), cal.encoder.state_dict().items()):
        assert ka == kb and torch.equal(a, b)  # the calibrated model keeps the ideal encoder
    assert any(not torch.equal(a, b) for a, b in zip(ideal.decoder.parameters(), cal.decoder.parameters()))
    with pytest.raises(ValueError, match="not both"):
        ap.load_vae("data/ideal", condition="ideal")


def test_stale_probability_per_condition():
    spec = ap.presets["precision_baseline"]
    fr = condition.stall_fractions()
    assert len(fr) == 4 and all(0 < f < 1 for f in fr)
    ps = [condition.stale_p(dataclasses.replace(spec, seed=s)) for s in range(40)]
    assert set(ps) <= set(fr) and len(set(ps)) >= 3  # the seed draws p among the sessions' fractions
    assert ps == [condition.stale_p(dataclasses.replace(spec, seed=s)) for s in range(40)]
    assert condition.stale_p(dataclasses.replace(spec, condition="ideal")) == 0.0
    explicit = dataclasses.replace(spec, timing=Timing(stale_prop_p=0.3))
    assert condition.stale_p(explicit) == 0.3


def test_stall_fractions_are_the_sweep_sessions_of_the_original():
    df = calibration.session_stall_fractions()
    expect = [f for s, f in zip(df.session, df.fraction) if s.startswith("ex8-")]
    assert condition.stall_fractions() == tuple(expect)


def test_world_keeps_a_stale_reading_and_the_motion_stream():
    scene = SceneConfig.static(red=(4, 1, 1), blue=(4, -1, 1))
    moving = SceneConfig(tuple(dataclasses.replace(b, motion="random", velocity=(0.3, 0.2)) for b in scene.balls))
    out = {}
    for p in (0.0, 0.5):
        with World(moving, timing=Timing(stale_prop_p=p, sensor_period_steps=1), seed=4) as w:
            stale, pos = [], []
            for i in range(60):
                w.command(0.0, 0.5 * (i + 1))  # keep the camera turning: every fresh reading differs
                before = w.sense()[1].copy()
                w.step()
                stale.append(w.prop_stale)
                if w.prop_stale:
                    assert np.array_equal(w.sense()[1], before)
                else:
                    np.testing.assert_allclose(w.sense()[1], w.orientation(), atol=1e-5)
                pos.append(w.pos.copy())
            out[p] = (np.mean(stale), np.array(pos))
    assert out[0.0][0] == 0.0 and 0.3 < out[0.5][0] < 0.7
    np.testing.assert_array_equal(out[0.0][1], out[0.5][1])  # stalls draw from their own stream


def test_thesis_focus_sets_are_the_original_coordinates_with_our_free_latents():
    _, own = condition.load("ideal")
    _, thesis = condition.load("thesis")
    for k, orig in enumerate(reference.original_focus()):
        np.testing.assert_array_equal(thesis[k][:, :4].numpy(), orig[:, :4].astype(np.float32))
        np.testing.assert_allclose(thesis[k][:, 4:].numpy(), np.broadcast_to(own[k][:, 4:].mean(0), (len(orig), 2)),
                                   rtol=1e-6)  # fmt: skip
    shipped = V.load_focus(condition.VAES["calibrated"])
    for a, b in zip(shipped, thesis):
        np.testing.assert_allclose(a.numpy(), b.numpy(), rtol=1e-6, atol=1e-7)


def test_calibrated_rate_in_the_original_baseline_range_and_every_preset_stable():
    vae, focus = condition.load("thesis")
    g = V.calibrated.coordinate_gain(vae, focus)
    base = ap.presets["precision_baseline"].params
    rates = [calibration.relaxation_rate(reference.load(n), 0) for n in calibration.BASELINES]
    assert min(rates) <= stability.visual_gain(base, g["relax"]) <= max(rates)
    gains = stability.preset_gains(g["lambda_max"])
    assert (gains["gain"] < 1).all(), gains
    ideal = V.calibrated.coordinate_gain(*condition.load("ideal"))
    assert stability.visual_gain(base, ideal["lambda_max"]) > 1  # why the ideal model oscillates


def test_thesis3_is_the_thesis_recipe_for_three_balls():
    c = condition.get("thesis3")
    assert (c.vae, c.focus, c.stale_prop) == ("three-calibrated", "own", True)  # no original K = 3 focus sets
    three, own = condition.load("ideal3")
    cal, focus = condition.load("thesis3")
    for (ka, a), (kb, b) in zip(three.encoder.state_dict().items(), cal.encoder.state_dict().items()):
        assert ka == kb and torch.equal(a, b)  # data/three's encoder, unchanged
    assert any(not torch.equal(a, b) for a, b in zip(three.decoder.parameters(), cal.decoder.parameters()))
    assert all(torch.equal(a, b) for a, b in zip(own, focus))  # so its focus sets carry over
    card = V.read_card(condition.VAES["three-calibrated"])
    two = V.read_card(condition.VAES["calibrated"])
    assert {k: v for k, v in card["recipe"].items() if k != "sigma_px"} == {
        k: v for k, v in two["recipe"].items() if k != "sigma_px"}  # fmt: skip
    # calibrated as the two-ball model: its per-step relaxation rate within the original's baseline runs
    rates = two["calibration"]["original_baseline_rates"].values()
    assert min(rates) <= card["calibration"]["model_rate"] <= max(rates)
    assert card["calibration"]["target_rate"] == two["calibration"]["target_rate"]
    assert card["dataset"]["train"]["balls"] == ["red", "blue", "green"]


def test_calibrated_three_ball_card_matches_its_decoder_and_every_k3_preset_is_stable():
    card = V.read_card(condition.VAES["three-calibrated"])["calibration"]
    g = V.calibrated.coordinate_gain(*condition.load("thesis3"))
    base = ap.presets["precision_baseline"].params
    assert card["model_rate"] == pytest.approx(stability.visual_gain(base, g["relax"]), rel=1e-4)
    assert card["lambda_max_jtj"] == pytest.approx(g["lambda_max"], rel=1e-4)
    gains = stability.preset_gains(g["lambda_max"], [n for n in ap.presets if n.startswith("three_")])
    assert len(gains) == 4 and (gains["gain"] < 1).all(), gains
    assert card["max_preset_gain"] == pytest.approx(gains["gain"].max(), rel=1e-4)


def test_visual_gain_closed_form():
    p = ap.AgentParams(alpha=0.25, pi_vis=0.01, dt=0.4)
    assert stability.visual_gain(p, 100.0) == pytest.approx(0.4 * 0.75 * 0.01 * 100)


def test_thesis_condition_seeds_spread_reach_time():
    specs = ap.with_seeds(ap.presets["precision_baseline"], range(10))
    logs = ap.run_trials(specs, progress=False)
    rt = [ap.metrics.summarize(lg, 0, 1)["reach_time"] for lg in logs]
    assert None not in rt and np.std(rt, ddof=1) >= 3, rt
    assert all(lg.attrs["condition"] == "thesis" for lg in logs)
    assert {lg.attrs["stale_prop_p"] for lg in logs} <= set(condition.stall_fractions())


def test_thesis_condition_pursues_the_moving_ball_smoothly():
    (log,) = ap.run_trials([ap.presets["focus_moving"]], progress=False)
    assert calibration.period2(log, 0)["lag1"] > 0


def test_run_trials_groups_mixed_conditions_in_order():
    base = dataclasses.replace(ap.presets["focus_static_visible_red"], length=20)
    specs = [dataclasses.replace(base, condition=c, seed=s) for s, c in enumerate(["ideal", "thesis", "ideal"])]
    logs = ap.run_trials(specs, progress=False)
    assert [lg.attrs["condition"] for lg in logs] == ["ideal", "thesis", "ideal"]
    assert [lg.attrs["seed"] for lg in logs] == [0, 1, 2]
    (alone,) = ap.run_trials([specs[2]], progress=False)
    # batched reductions may differ in the last bits (README, Reproducibility)
    np.testing.assert_allclose(alone["est_u_0"].to_numpy(), logs[2]["est_u_0"].to_numpy(), atol=1e-3)


def test_cli_lists_presets_and_conditions_and_its_version(capsys):
    from aifpaper import cli

    assert cli.main(["list"]) == 0
    out = capsys.readouterr().out
    assert all(name in out for name in ap.presets) and all(c.description in out for c in ap.conditions.values())
    line = next(ln for ln in out.splitlines() if ln.split()[:1] == ["shift_static_visible"])
    assert line.split(None, 1)[1] == ("300 steps; 2 static balls, target red; modes fixed-closest; attention timer "
                                      "every 100 steps; original log ex2-attn_change_static/red_first")  # fmt: skip
    assert "None" not in out
    with pytest.raises(SystemExit) as e:
        cli.main(["--version"])
    assert e.value.code == 0 and capsys.readouterr().out.strip() == f"aifpaper {ap.__version__}"
