"""Conditions (thesis / ideal / single factors): registry, sensing, models, the calibrated VAE's bounds, and
the thesis condition's behaviour (seed spread, smooth pursuit)."""

import dataclasses
import math

import numpy as np
import pandas as pd
import pytest
import torch
from _world import World

import aifpaper as ap
from aifpaper import calibration, condition, reference, stability
from aifpaper import vae as V
from aifpaper.world import SceneConfig, Timing


def test_registry_lists_every_condition_with_a_description():
    thesis_k2 = {"thesis", "ideal", "ideal+vae", "ideal+decoder", "ideal+focus", "ideal+async", "ideal+encoder",
                 "thesis-relax"}  # fmt: skip
    assert thesis_k2 | {"ideal3", "ideal3+async", "thesis3"} == set(ap.conditions)  # three for three balls
    text = repr(ap.conditions)
    assert all(name in text and c.description in text for name, c in ap.conditions.items())
    t, i = ap.conditions["thesis"], ap.conditions["ideal"]
    r = ap.conditions["thesis-relax"]
    assert (t.vae, t.focus, t.stale_prop, t.encoder_error) == ("fitted", "original", True, True)
    assert (r.vae, r.focus, r.stale_prop, r.encoder_error) == ("calibrated", "original", True, False)
    assert (i.vae, i.focus, i.stale_prop) == ("ideal", "own", False)
    assert not i.encoder_error and ap.conditions["ideal+encoder"].encoder_error
    assert ap.conditions["ideal+decoder"].vae == "fitted" and ap.conditions["ideal+decoder"].focus == "own"


def test_spec_condition_is_validated_and_defaults_to_thesis():
    assert ap.presets["focus_moving"].condition == "thesis"
    with pytest.raises(ValueError, match=r"TrialSpec.condition = 'thesys' is not one of thesis, ideal"):
        dataclasses.replace(ap.presets["focus_moving"], condition="thesys")
    with pytest.raises(KeyError, match="valid conditions: thesis, ideal"):
        condition.get("nope")


def test_a_conditions_vae_is_its_bundles_own_fresh_copy():
    ideal = condition.vae("ideal")
    assert V.read_card(condition.VAES["ideal"])["sha256"] == V.read_card()["sha256"]
    cal = condition.vae("thesis")
    for (ka, a), (kb, b) in zip(ideal.encoder.state_dict().items(), cal.encoder.state_dict().items()):
        assert ka == kb and torch.equal(a, b)  # the calibrated model keeps the ideal encoder
    assert any(not torch.equal(a, b) for a, b in zip(ideal.decoder.parameters(), cal.decoder.parameters()))
    assert ideal is not condition.vae("ideal") and ideal is not condition.load("ideal")[0]
    with pytest.raises(KeyError, match="valid conditions"):
        condition.vae("nope")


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


def _count_stalls(csv) -> tuple[int, int] | None:
    """(saccade refreshes, stalls) of an original CSV, counted row by row from its raw columns (6-9: the true
    red and blue u, v): a refresh is a row whose true projections changed; its camera turn is the magnitude of
    the change of (pitch, yaw) = (atan((v - 16) / f), atan((16 - u) / f)), averaged over the balls inside the
    image at both rows; the saccade runs from the first turn of 0.4 deg or more to the row at which red first
    lies within 1.5 px of the centre; a saccade turn under 0.4 deg is a stall. None if red is never reached."""
    f = 16 / math.tan(1.3963 / 2)
    rows = np.loadtxt(csv, delimiter=",")[:, 6:10]
    n = stalls = 0
    saccade = False
    for t in range(1, len(rows)):
        if math.hypot(rows[t - 1, 0] - 16, rows[t - 1, 1] - 16) <= 1.5:
            return n, stalls  # row t - 1 was the reach row, the last one counted
        if (rows[t] == rows[t - 1]).all():
            continue
        turns = [(math.degrees(math.atan((b[1] - 16) / f) - math.atan((a[1] - 16) / f)),
                  math.degrees(math.atan((16 - b[0]) / f) - math.atan((16 - a[0]) / f)))
                 for a, b in zip(rows[t - 1].reshape(2, 2), rows[t].reshape(2, 2))
                 if all(0 <= x < 32 for x in (*a, *b))]  # fmt: skip
        if not turns:
            continue
        turn = math.hypot(sum(p for p, _ in turns) / len(turns), sum(y for _, y in turns) / len(turns))
        saccade = saccade or turn >= 0.4
        if saccade:
            n, stalls = n + 1, stalls + (turn < 0.4)
    return None


def test_stall_fractions_are_the_stalls_counted_in_the_sweep_logs():
    expect = []
    for sweep in ("alpha", "beta", "k", "pi"):  # one session per sweep folder, its logs pooled
        counts = [
            _count_stalls(csv) for csv in sorted(reference.root().joinpath("ex8-precisions", sweep).glob("*.csv"))
        ]
        counts = [c for c in counts if c is not None]
        assert len(counts) == (11 if sweep == "beta" else 10)  # alpha1.0, k0.5 and pi0.1 never reach red
        expect.append(sum(s for _, s in counts) / sum(n for n, _ in counts))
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


@pytest.mark.parametrize("name", ["thesis", "thesis-relax"])
def test_thesis_focus_sets_are_the_original_coordinates_with_our_free_latents(name):
    _, own = condition.load("ideal")
    _, thesis = condition.load(name)
    for k, orig in enumerate(reference.original_focus()):
        np.testing.assert_array_equal(thesis[k][:, :4].numpy(), orig[:, :4].astype(np.float32))
        np.testing.assert_allclose(thesis[k][:, 4:].numpy(), np.broadcast_to(own[k][:, 4:].mean(0), (len(orig), 2)),
                                   rtol=1e-6)  # fmt: skip
    shipped = V.load_focus(condition.VAES["calibrated"])
    for a, b in zip(shipped, thesis):
        np.testing.assert_allclose(a.numpy(), b.numpy(), rtol=1e-6, atol=1e-7)


def test_calibrated_rate_in_the_original_baseline_range_and_every_preset_stable():
    vae, focus = condition.load("thesis-relax")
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
    pd.testing.assert_frame_equal(alone, logs[2], check_exact=True)  # a batch row is the trial alone, bit for bit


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


def test_encoder_error_field_is_the_fit_sets_first_errors():
    """At a fit-set ball's own starting position the bias field is that ball's mean first error there (the
    ex8 runs all start from the precision baseline's scene), with the spread of those runs."""
    from aifpaper import calibration, metrics, reference

    fit, check = calibration.split(reference.names())
    ex8 = [calibration.load(n) for n in fit if n.startswith("ex8-")]
    for k in (0, 1):
        where = metrics.position(ex8[0], k, "true")[0]
        errors = np.array([metrics.position(lg, k, "est")[0] - metrics.position(lg, k, "true")[0] for lg in ex8
                           if np.allclose(metrics.position(lg, k, "true")[0], where)])  # fmt: skip
        bias, sd = ap.condition.encoder_error_at(k, where)
        np.testing.assert_allclose(bias, errors.mean(0), atol=0.05)  # ex4's ball far away weighs ~nothing
        np.testing.assert_allclose(sd, errors.std(0), atol=0.05)
    # far from every sample: the pooled mean of the ball's samples
    ks, _, errs = ap.condition.first_encoding_samples()
    np.testing.assert_allclose(ap.condition.encoder_error_at(1, (60.0, -40.0))[0], errs[ks == 1].mean(0))
    assert len(ks) == sum(1 for n in fit for k in (0, 1) if calibration.first_encoding(calibration.load(n), k))


def test_first_offsets_only_under_the_encoder_condition_and_seeded():
    truth = np.array([[4.0, 16.0], [40.0, 16.0]])  # blue out of view: no offset
    spec = dataclasses.replace(ap.presets["precision_baseline"], condition="ideal+encoder", seed=3)
    a, b = ap.condition.first_offsets(spec, truth), ap.condition.first_offsets(spec, truth)
    assert np.array_equal(a, b) and np.all(a[1] == 0) and np.any(a[0] != 0)
    other = ap.condition.first_offsets(dataclasses.replace(spec, seed=4), truth)
    assert not np.array_equal(a, other)
    assert not ap.condition.first_offsets(dataclasses.replace(spec, condition="ideal"), truth).any()
    bias, sd = ap.condition.encoder_error_at(0, truth[0])
    draws = np.array([ap.condition.first_offsets(dataclasses.replace(spec, seed=s), truth)[0] for s in range(400)])
    np.testing.assert_allclose(draws.mean(0), bias, atol=4 * sd.max() / 20 + 1e-3)


def test_the_encoder_condition_starts_the_belief_off_by_its_offsets(monkeypatch, tiny_vae, tiny_focus):
    # the agent: the offsets (px) move each object's encoded (u, v) by offset / 16 latent units, nothing else
    img = torch.rand(2, 3, 32, 32, generator=torch.Generator().manual_seed(0))
    s_n, s_p = torch.tensor([[1.0, 0.0]] * 2), torch.zeros(2, 2)
    off = torch.tensor([[[1.6, -3.2], [0.0, 0.0]], [[0.0, 0.0], [8.0, 0.8]]])
    plain, moved = (ap.Agent(tiny_vae, tiny_focus, seeds=[0, 1]) for _ in range(2))
    plain.reset(s_n, s_p, img)
    moved.reset(s_n, s_p, img, off)
    shift = (moved.mu - plain.mu)[:, 0]
    torch.testing.assert_close(shift[:, 4:8], off.reshape(2, 4) / 16, rtol=0, atol=1e-6)
    assert torch.equal(shift[:, :4], torch.zeros(2, 4)) and torch.equal(shift[:, 8:], torch.zeros(2, 2))
    with pytest.raises(ValueError, match="offset_px"):
        plain.reset(s_n, s_p, img, off[:1])
    # the runner: it hands the agent first_offsets of each trial's first true positions
    seen = []
    real = ap.Agent.reset

    def spy(self, s_n, s_p, image, offset_px=None):
        seen.append(None if offset_px is None else offset_px.clone())
        return real(self, s_n, s_p, image, offset_px)

    monkeypatch.setattr(ap.Agent, "reset", spy)
    spec = dataclasses.replace(ap.presets["precision_baseline"], length=2, seed=2)
    ideal, enc = ap.run_trials([dataclasses.replace(spec, condition=c) for c in ("ideal", "ideal+encoder")],
                               progress=False)  # fmt: skip
    assert seen[0] is None or not seen[0].any()  # the ideal batch alone gets none (it runs as its own batch)
    truth = enc[["true_u_0", "true_v_0", "true_u_1", "true_v_1"]].iloc[0].to_numpy().reshape(2, 2)
    expected = ap.condition.first_offsets(dataclasses.replace(spec, condition="ideal+encoder"), truth)
    np.testing.assert_allclose(seen[-1][-1].numpy(), expected, rtol=0, atol=1e-12)
