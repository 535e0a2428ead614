"""K objects end to end (aifpaper.objects): one colour table for world and plots, a dataset that covers every
ball, metrics of several other objects, the K = 3 presets and conditions, and K = 4 from frames to a trial."""

import dataclasses
import hashlib

import matplotlib.colors
import numpy as np
import pandas as pd
import pytest
import torch
from _world import World

import aifpaper as ap
from aifpaper import colors, condition, dataset, metrics, objects, plots
from aifpaper import vae as V
from aifpaper.env import AIFPolicy, CameraEnv
from aifpaper.world import _COLORS, Ball, SceneConfig


def test_one_colour_table_for_world_and_plots():
    assert plots.OBJECT_COLORS == plots.OBJECT_NAMES == colors.NAMES
    assert _COLORS == colors.RGB and len(colors.NAMES) == len(set(colors.OBJECTS))
    for name, rgb in colors.OBJECTS:
        assert matplotlib.colors.to_rgb(name) == pytest.approx(rgb, abs=1e-12)  # the plot draws what the world renders
        assert plots.color(name) == name
    assert plots.OBJECT_COLORS[:2] == ("red", "blue")  # the thesis's two balls keep their colours


def test_every_colour_survives_the_uint8_round_trip():
    balls = tuple(Ball(n, (4, y, 1)) for n, y in zip(colors.NAMES, np.linspace(-2.5, 2.5, len(colors.NAMES))))
    with World(SceneConfig(balls)) as w:
        image = w.render()
    seen = {tuple(image[:, v, u].tolist()) for v in range(32) for u in range(32)}
    assert seen == {tuple(np.float32(rgb).tolist()) for rgb in (*colors.RGB.values(), (0.8,) * 3)}
    back = np.round(image * 255).astype(np.uint8).astype(np.float32) / 255
    np.testing.assert_array_equal(back, image)


def test_collect_covers_every_ball():
    frames = dataset.collect(objects.dataset_config(3, n_frames=3000), cache=False, progress=False)
    s = dataset.summary(frames)
    assert all(0.10 < f < 0.20 for f in s["out_of_view"])  # 1 - p_in_view, less the draws the walls reject
    assert all(f > 0.1 for f in s["overlapping_per_ball"])
    d = np.linalg.norm(frames.proj[:, :, None] - frames.proj[:, None], axis=-1)
    vis = frames.visible[:, :, None] & frames.visible[:, None]
    near = (vis & (d < 2.0)).mean(0)  # the overlap draws put a ball within 5 px of an earlier one
    assert near[2, 0] > 0.01 and near[2, 1] > 0.01 and near[1, 0] > 0.01  # ball 2 drawn onto 0 and onto 1


def test_collect_keeps_each_ball_inside_the_walls_by_its_own_radius():
    cfg = dataset.DatasetConfig(n_frames=1500, balls=("red", "blue"), radii=(0.5, 2.0), yaw_range_deg=(-60, 60))
    frames = dataset.collect(cfg, cache=False, progress=False)
    scene = SceneConfig((Ball("red", (4, 0, 1)),))  # the default walls
    (wy0, wy1), (wz0, wz1) = scene.walls_y, scene.walls_z
    for k, r in enumerate(cfg.radii):
        y, z = frames.positions[:, k, 1], frames.positions[:, k, 2]
        assert y.min() >= wy0 + r - 1e-6 and y.max() <= wy1 - r + 1e-6
        assert z.min() >= wz0 + r - 1e-6 and z.max() <= wz1 - r + 1e-6
    assert np.abs(frames.positions[:, 0, 1]).max() > wy1 - 2.0  # the small ball goes where the large one cannot
    with pytest.raises(ValueError, match=r"^DatasetConfig.radii = \(0.5,\) is outside the valid range: 2 finite"):
        dataset.DatasetConfig(radii=(0.5,))


def test_two_ball_collection_draws_what_it_always_drew():
    # the first 64 frames of the shipped model's training set, as rendered before K > 2 was covered
    frames = dataset.collect(dataset.DatasetConfig(n_frames=64), cache=False, progress=False)
    h = hashlib.sha256(frames.images.tobytes() + frames.positions.tobytes()).hexdigest()[:16]
    assert h == TWO_BALL_FRAMES_SHA


TWO_BALL_FRAMES_SHA = "c3ff7fdf27c1d05a"  # computed with the collection code before this change


def _log(K: int, T: int = 20, seed: int = 0) -> pd.DataFrame:
    rng = np.random.default_rng(seed)
    cols = {}
    for k in range(K):
        for which in ("true", "est"):
            for axis in "uv":
                cols[f"{which}_{axis}_{k}"] = 16 + 8 * rng.standard_normal(T)
    return pd.DataFrame(cols)


def test_metrics_score_every_other_object():
    log = _log(4)
    out = metrics.summarize(log, target=2, other=0, others=[0, 1, 3], definition="vector")
    base = metrics.summarize(log, target=2, other=0, definition="vector")
    assert {k: out[k] for k in metrics.KEYS} == base  # the thesis fields are unchanged
    for k in (0, 1, 3):
        alone = metrics.summarize(log, target=2, other=k, definition="vector")
        assert [out[key] for key in metrics.other_keys(k)] == [alone[key] for key in metrics.KEYS[5:]]
    assert metrics.other_keys(3) == ("perception_error_other_3", "perception_stability_other_3", "opm_3",
                                     "angle_std_other_3")  # fmt: skip
    assert list(metrics.summarize(log)) == list(metrics.KEYS)  # without others: the K = 2 fields only
    df = metrics.summarize_many([log, _log(4, seed=1)], others=[1, 3], target=2, other=0)
    assert df["opm_3"].dtype == np.float64 and len(df) == 2
    with pytest.raises(ValueError, match=r"^others = \[1, 2\] contains the target 2: every other object must differ$"):
        metrics.summarize(log, target=2, other=0, others=[1, 2])
    with pytest.raises(ValueError, match=r"^log lacks column\(s\) true_u_5, true_v_5, est_u_5, est_v_5$"):
        metrics.summarize(log, target=2, other=0, others=[5])


def test_three_ball_presets_and_conditions():
    names = ("red", "blue", "green")
    for k, n in enumerate(names):
        spec = ap.presets[f"three_focus_{n}"]
        assert spec.scene.names == names and spec.target == k and spec.condition == "ideal3"
        assert spec.needs(1).tolist() == [float(i == k) for i in range(3)]
        assert spec.others == tuple(i for i in range(3) if i != k)
    cycle = ap.presets["three_cycle"]
    phases = [cycle.attention.timer_index(s, 3) for s in (1, 149, 150, 299, 300, 449)]
    assert phases == [0, 0, 1, 1, 2, 2] and cycle.length == 449  # the last row still attends green
    assert (condition.get("ideal3").vae, condition.get("ideal3").stale_prop) == ("three", False)
    assert (condition.get("ideal3+async").vae, condition.get("ideal3+async").stale_prop) == ("three", True)
    assert (condition.get("thesis3").vae, condition.get("thesis3").stale_prop) == ("three-calibrated", True)
    # the thesis condition's stale proprioception carries over to K = 3 unchanged
    ps = {condition.stale_p(dataclasses.replace(cycle, condition="ideal3+async", seed=s)) for s in range(20)}
    assert ps <= set(condition.stall_fractions()) and len(ps) > 1
    assert condition.stale_p(cycle) == 0.0


@pytest.mark.parametrize("K", [3, 4])
def test_the_shipped_k_ball_models(K):
    card = V.read_card(objects.BUNDLES[K])
    assert card["config"] == {**card["config"], **dataclasses.asdict(objects.recipe(K))}
    assert card["latent_dim"] == 2 * K + 2 and card["dataset"]["train"]["n_frames"] == objects.N_FRAMES
    assert card["dataset"]["train"]["balls"] == card["dataset"]["held_out"]["balls"] == list(objects.ball_names(K))
    assert card["validation"]["meets_bar"] and len(card["validation"]["per_ball"]) == K
    assert len(ap.load_focus(objects.BUNDLES[K])) == K


def test_the_three_ball_presets_run_with_their_conditions_model():
    spec = dataclasses.replace(ap.presets["three_focus_green"], length=12)
    (log,) = ap.run_trials([spec], progress=False)  # the condition brings the K = 3 model
    assert [c for c in log.columns if c.startswith("est_u")] == ["est_u_0", "est_u_1", "est_u_2"]


def test_focus_and_cycle_text_report_each_condition_and_its_shortfall():
    trials = pd.DataFrame({"condition": ["ideal3"] * 5 + ["thesis3"] * 5, "ball": "red", "seed": list(range(5)) * 2,
                           "reach_step": [60.0] * 5 + [60.0, 70.0, 300.0, np.nan, np.nan],
                           "perception_error_px": 0.1, "others_error_px": [0.2] * 5 + [1.0] * 5})  # fmt: skip
    text = objects.focus_text(objects.focus_checks(trials), trials)
    assert "`ideal3`: reached" in text and "meets the bar for every ball" in text
    assert "`thesis3`: reached" in text and "red in 2 of 5 seeds" in text and "falls short for red" in text
    assert "unattended balls 1.00 px" in text
    phase = {"phase": 0, "attended": "red", "start_step": 1, "turned": True, "err_blue_px": 0.2}
    rows = [
        phase | {"condition": "ideal3", "reached_after": 60.0},
        phase | {"condition": "thesis3", "reached_after": None},
    ]
    cycle = pd.DataFrame(rows).astype({"reached_after": float})
    text = objects.cycle_text(cycle)
    assert "Under `ideal3` the cycle turns toward every ball" in text
    assert "Under `thesis3` the cycle does **not**" in text


@pytest.fixture(scope="module")
def four_balls():
    """A K = 4 model trained for one epoch on 200 frames, and its focus sets."""
    frames = dataset.collect(objects.dataset_config(4, n_frames=200), cache=False, progress=False)
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        vae, history = V.train(objects.recipe(4, epochs=1), frames, progress=False, history_epochs=())
    finally:
        torch.set_num_threads(threads)
    sets, _ = V.build_focus_sets(vae, frames)
    return vae, sets, history


def test_four_balls_end_to_end(four_balls):
    vae, focus, history = four_balls
    assert vae.latent_dim == 10 and len(focus) == 4 and len(history["epochs"][0]["val_err_mean"]) == 4
    scene = SceneConfig.static(red=(4, 1, 2), blue=(4, -1, 2), green=(4, 1, 0), yellow=(4, -1, 0))
    spec = ap.TrialSpec("four_focus_yellow", scene, length=25, needs=ap.needs.ConstantNeeds((0, 0, 0, 1)),
                        target=3, other=0, condition="ideal")  # fmt: skip
    (log,) = ap.run_trials([spec], vae=vae, focus=focus, progress=False)
    assert len(log) == 25 and {f"true_u_{k}" for k in range(4)} <= set(log.columns)
    out = metrics.summarize(log, target=3, other=0, others=spec.others)
    assert all(key in out for k in (0, 1, 2) for key in metrics.other_keys(k))
    env = CameraEnv(spec)
    policy = AIFPolicy(env, vae=vae, focus=focus)
    obs, info = env.reset(seed=0)
    assert obs["needs"].shape == (4,)
    for _ in range(spec.length):
        obs, _, _, truncated, info = env.step(policy(obs, info))
    assert truncated
    pd.testing.assert_frame_equal(policy.log(), log, check_exact=True)


# --- notebook 09's templates (notebooks/templates/09_*.md.j2) ---------------------------------------------------

TEXTS = ("model_text", "calibrated_text", "focus_text", "cycle_text", "modes_text", "growing_text")
"""Notebook 09's text functions; each fills the template 09_<name less _text>."""


def _text_values(monkeypatch) -> dict[str, tuple[str, dict]]:
    """{function: (template, the values it passes)} of every TEXTS function, on small hand-built tables."""
    from aifpaper.analysis import prose

    seen = {}
    render = prose.render

    def spy(name, values, where=None):
        seen[name] = dict(values)
        return render(name, values, where)

    monkeypatch.setattr(objects.prose, "render", spy)
    names = objects.ball_names(3)
    card, cal = V.read_card(objects.BUNDLES[3]), V.read_card(objects.CALIBRATED3)
    errors = pd.DataFrame({"K": 3, "ball": names, "frames": [1750, 1720, 1690], "mean_px": [0.3, 0.4, 1.2],
                           "p95_px": [1.1, 1.2, 2.5], "max_px": 3.0})  # fmt: skip
    coverage = pd.DataFrame({"ball": names, "frames": 5000, "out_of_view": 0.13, "overlapping": [0.17, 0.17, 0.16]})
    trials = pd.DataFrame({"condition": ["ideal3"] * 5 + ["thesis3"] * 5, "ball": "red", "seed": list(range(5)) * 2,
                           "reach_step": [60.0] * 5 + [60.0, 70.0, 300.0, np.nan, np.nan],
                           "perception_error_px": 0.1, "others_error_px": [0.2] * 5 + [1.0] * 5})  # fmt: skip
    cycle = pd.DataFrame({"condition": ["ideal3", "thesis3"], "phase": 0, "attended": "red", "start_step": 1,
                          "turned": [True, False], "reached_after": [60.0, np.nan], "err_red_px": 0.1,
                          "err_blue_px": [0.2, 3.0], "err_green_px": 0.3})  # fmt: skip
    claims = pd.DataFrame([{"K": K, "layout": layout, "claim": text, "metric": metric, "mean_mean": 0.2,
                            "closest_mean": 0.5, "verdict": "reproduced", "verdict_perturbed": "not reproduced",
                            "fragile": K == 3 and metric == "others_opm"}
                           for K in (2, 3) for layout in ("visible", "invisible")
                           for text, metric, _, _ in objects.MODE_CLAIMS])  # fmt: skip
    growing = pd.DataFrame({"K": [2, 3, 4], "coord_error_mean_px": [0.34, 0.38, 0.43],
                            "coord_error_worst_p95_px": [1.2, 1.3, 2.4], "trials": [10, 15, 20],
                            "reached_share": [1.0, 1.0, 0.75], "median_reach_step": [65.0, 61.0, 64.0],
                            "median_reach_error_px": [0.28, 0.29, 0.2], "others_error_px": [0.15, 0.15, 0.14],
                            "others_opm": [9.2, 8.4, 9.6], "agent_steps_per_s": [900.0, 700.0, 500.0]})  # fmt: skip
    calls = {
        "model_text": (errors, coverage, card), "calibrated_text": (cal, card),
        "focus_text": (objects.focus_checks(trials), trials), "cycle_text": (cycle,),
        "modes_text": (claims, pd.DataFrame(), np.arange(18.0).reshape(3, 3, 2)), "growing_text": (growing,),
    }  # fmt: skip
    out = {}
    for fn, args in calls.items():
        seen.clear()
        assert getattr(objects, fn)(*args)
        ((name, values),) = seen.items()
        out[fn] = name, values
    return out


def test_each_notebook_09_template_reads_exactly_the_values_its_function_passes(monkeypatch):
    from aifpaper.analysis import prose

    seen = _text_values(monkeypatch)
    assert set(seen) == set(TEXTS)
    for fn, (name, values) in seen.items():
        assert name == f"09_{fn.removesuffix('_text')}", fn
        assert prose.reads(name) == set(values), name
        header = prose.source(name).split("#}")[0]
        assert header.startswith("{#- Notebook 09") and f"objects.{fn}" in header, name  # notebook and function


def test_a_notebook_09_template_without_its_values_is_an_error():
    import jinja2

    from aifpaper.analysis import prose

    for fn in TEXTS:
        with pytest.raises(jinja2.exceptions.UndefinedError):
            prose.render(f"09_{fn.removesuffix('_text')}", {})
