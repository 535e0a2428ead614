"""The world of one (a Worlds of B = 1, as the environment and dataset collection step it): rendering against
project(), colours, controller, motion, determinism, both renderers."""

import math

import numpy as np
import pytest
import torch

from aifpaper import camera as C
from aifpaper.world import Ball, SceneConfig, Timing
from aifpaper.worlds import Worlds, controller_response

RED = (1.0, 0.0, 0.0)


def _one(scene: SceneConfig, **kw) -> Worlds:
    return Worlds([scene], **kw)


def _place(w: Worlds, pos=None, orient=None):
    w.place(None if pos is None else np.asarray(pos, dtype=np.float64)[None],
            None if orient is None else np.asarray(orient, dtype=np.float64)[None])  # fmt: skip


@pytest.fixture(scope="module", params=["torch", "pybullet"])
def world(request):
    w = _one(SceneConfig.static(red=(4, 2.5, 1), blue=(4, -2.5, 1)), renderer=request.param)
    yield w
    w.close()


def test_render_shape_and_exact_colours(world):
    img = world.render()[0].numpy()
    assert img.shape == (3, 32, 32) and img.dtype == np.float32
    colours = {tuple(c) for c in img.reshape(3, -1).T.tolist()}
    assert colours == {tuple(np.float32([0.8] * 3).tolist()), (1.0, 0.0, 0.0), (0.0, 0.0, 1.0)}


@pytest.mark.parametrize("renderer", ["torch", "pybullet"])
def test_rendered_centroid_matches_projection(renderer):
    rng = np.random.default_rng(0)
    scene = SceneConfig((Ball("red", (4, 0, 1)),))
    errs = []
    with _one(scene, renderer=renderer) as w:
        for orient in [(0.0, 0.0), (8.0, -12.0), (-10.0, 20.0), (15.0, 30.0)]:
            n = 0
            while n < 15:
                target = rng.uniform(4, 28, size=2)  # keep the whole disc in view
                ray = C.rotation(*orient) @ np.array(
                    [1.0, -(target[0] - 16) / C.DEFAULT.f, -(target[1] - 16) / C.DEFAULT.f]
                )
                pos = np.array([0, 0, 1.0]) + ray * (4.0 / ray[0])
                if abs(pos[1]) > 4 or not -3 < pos[2] < 5:
                    continue
                _place(w, pos[None], orient)
                mask = w.render()[0, 0].numpy() == 1.0
                rows, cols = np.nonzero(mask)
                centroid = np.array([cols.mean() + 0.5, rows.mean() + 0.5])  # pixel i covers [i, i+1)
                errs.append(np.abs(centroid - w.projections()[0, 0].numpy()).max())
                n += 1
    assert len(errs) >= 50
    assert max(errs) < 0.5, f"worst centroid error {max(errs):.3f} px"


def test_ball_behind_or_offscreen_has_no_pixels():
    with _one(SceneConfig.static(red=(4, 0, 1), blue=(4, 1, 1))) as w:
        _place(w, [[-3.0, 0.2, 1.0], [4.0, 4.2, 1.0]])
        img = w.render()[0].numpy()
        assert not (img[0] == 1.0).any() and not (img[2] == 1.0).any()
        uv = w.projections()[0].numpy()
        assert not w.visible().any()
        assert uv[0, 0] == -10  # behind: pushed to the border on its own side (+y is left)
        assert uv[1, 0] < -2.4  # off-screen by more than its apparent radius
        _place(w, orient=(0.0, -60.0))
        assert w.projections()[0, 1, 0] == -10  # far off-screen: clipped


def test_controller_reaches_30_degrees_in_expected_ticks():
    timing = Timing()
    step = math.degrees(timing.controller_speed * timing.controller_dt)  # 1.432 deg per tick
    n_move = math.ceil((30.0 - timing.snap_deg) / step)  # ticks until within the snap radius
    r = controller_response(30.0, 0.0, ticks=40)
    reached = np.flatnonzero((r["pitch"] == 30.0) & (r["yaw"] == 0.0))
    assert reached[0] == n_move + 1  # ... plus the snapping tick (entry 0 is the start)
    assert np.all(np.diff(r["pitch"][: n_move + 1]) == pytest.approx(step))
    assert controller_response(120.0, -200.0)["command"] == (90.0, -90.0)


def test_command_rejects_nan():
    with _one(SceneConfig.static(red=(4, 0, 1))) as w:
        with pytest.raises(ValueError, match="finite"):
            w.command(torch.tensor([[float("nan"), 0.0]]))
        with pytest.raises(ValueError, match="finite"):
            w.command(torch.tensor([[0.0, float("inf")]]))


def test_triangle_motion_reverses_at_bounce():
    timing = Timing(sim_dt_per_step=0.1)
    with _one(SceneConfig.triangle(red_y=0.0, blue_y=0.0, red_vy=0.2), timings=timing) as w:
        ys = []
        for _ in range(300):
            w.step()
            ys.append(w.pos[0, :, 1].numpy().copy())
        ys = np.array(ys)
        assert ys[:, 0].max() == pytest.approx(1.5, abs=0.02) and ys[:, 0].min() == pytest.approx(-1.5, abs=0.02)
        np.testing.assert_allclose(ys[:, 0], -ys[:, 1], atol=1e-12)  # antiphase
        # first reversal after 1.5 / 0.2 = 7.5 s = 75 steps
        assert int(np.argmax(ys[:150, 0])) in (73, 74, 75)
        np.testing.assert_allclose(w.pos[0, :, 2].numpy(), [1.5, 0.5])


def test_random_motion_stays_inside_walls():
    scene = SceneConfig.random(speed=3.0, red=(4, 0, 1), blue=(4, 1, 2))
    with _one(scene, timings=Timing(sim_dt_per_step=0.1), seeds=[3]) as w:
        for _ in range(300):
            w.step()
            pos = w.pos[0].numpy()
            assert np.all(np.abs(pos[:, 1]) <= 4.25 + 1e-9)
            assert np.all((pos[:, 2] >= -3.25 - 1e-9) & (pos[:, 2] <= 5.25 + 1e-9))


@pytest.mark.parametrize("renderer", ["torch", "pybullet"])
def test_sensor_period(renderer):
    with _one(SceneConfig.triangle(), timings=Timing(sensor_period_steps=2), renderer=renderer) as w:
        img0 = w.sense()[0].clone()
        w.step()
        assert torch.equal(w.sense()[0], img0)  # not refreshed after one step
        w.step()
        assert torch.equal(w.sense()[0], w.render())


def test_same_seed_bit_identical():
    def run(seed):
        with _one(SceneConfig.random(speed=1.0, red=(4, 0, 1), blue=(4, 1, 1)), seeds=[seed]) as w:
            frames = []
            for _ in range(20):
                w.command(w.orientation() + 0.5)
                w.step()
                frames.append(w.render()[0].numpy())
            return np.stack(frames)

    a, b, c = run(5), run(5), run(6)
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c)


def test_pybullet_worlds_do_not_interfere():
    w1 = _one(SceneConfig.static(red=(4, 1, 1)), renderer="pybullet")
    ref = w1.render().clone()
    w2 = _one(SceneConfig.static(red=(4, -1, 1), blue=(4, 0, 0)), renderer="pybullet")
    _place(w2, orient=(10.0, 10.0))
    w2.render()
    assert torch.equal(w1.render(), ref)
    w1.close()
    w2.close()


@pytest.mark.parametrize(
    "make, match",
    [(lambda: Ball("red", (4, 0, 1), radius=0.0), "radius"),
     (lambda: Ball("red", (4, 0, 1), radius=-1.0), "radius"),
     (lambda: SceneConfig.static(red=(4, 6.0, 1)), "outside the walls"),
     (lambda: SceneConfig.static(red=(4, 0, 9.0)), "outside the walls"),
     (lambda: SceneConfig((Ball("red", (4, 0, 1)), Ball("red", (4, 1, 1), color=(0, 1, 0)))), "name"),
     (lambda: SceneConfig((Ball("a", (4, 0, 1), color=RED), Ball("b", (4, 1, 1), color=RED))), "colour"),
     (lambda: Ball("purple", (4, 0, 1)), "color"),
     (lambda: Timing(sensor_period_steps=0), "sensor_period_steps")],
)  # fmt: skip
def test_bad_scene_input(make, match):
    with pytest.raises(ValueError, match=match):
        make()


def test_ball_behind_the_camera_is_not_reached(tiny_vae, tiny_focus):
    # the red ball straight behind the camera (optical X = Y = 0) once projected to (16, 16): reach time 0
    import dataclasses

    from aifpaper import metrics
    from aifpaper.trial import presets, run_trials

    scene = SceneConfig.static(red=(-4, 0, 1), blue=(4, 1, 1))
    with _one(scene) as w:
        np.testing.assert_allclose(w.sensed_projections()[0, 0].numpy(), [42, 42])
        assert not w.visible_sensed()[0, 0]
    spec = dataclasses.replace(presets["focus_static_visible_red"], scene=scene, length=6)
    (log,) = run_trials([spec], tiny_vae, tiny_focus, progress=False)
    m = metrics.summarize(log, target=0, other=1)
    assert m["reach_time"] is None and m["reach_error"] > 26
