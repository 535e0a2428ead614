"""The pybullet world: rendering against project(), colours, controller, motion, determinism."""

import math

import numpy as np
import pytest

from aifpaper import camera as C
from aifpaper.world import Ball, SceneConfig, Timing, World

RED = (1.0, 0.0, 0.0)


@pytest.fixture(scope="module")
def world():
    w = World(SceneConfig.static(red=(4, 2.5, 1), blue=(4, -2.5, 1)))
    yield w
    w.close()


def test_render_shape_and_exact_colours(world):
    img = world.render()
    assert img.shape == (3, 32, 32) and img.dtype == np.float32
    colours = {tuple(c) for c in img.reshape(3, -1).T.tolist()}
    assert colours == {tuple(np.float32([0.8] * 3).tolist()), (1.0, 0.0, 0.0), (0.0, 0.0, 1.0)}


def test_rendered_centroid_matches_projection():
    rng = np.random.default_rng(0)
    scene = SceneConfig((Ball("red", (4, 0, 1)),))
    errs = []
    with World(scene) as w:
        for orient in [(0.0, 0.0), (8.0, -12.0), (-10.0, 20.0), (15.0, 30.0)]:
            n = 0
            while n < 15:
                w.set_orientation(*orient)
                target = rng.uniform(4, 28, size=2)  # keep the whole disc in view
                ray = C.rotation(*orient) @ np.array(
                    [1.0, -(target[0] - 16) / C.DEFAULT.f, -(target[1] - 16) / C.DEFAULT.f]
                )
                pos = np.array([0, 0, 1.0]) + ray * (4.0 / ray[0])
                if abs(pos[1]) > 4 or not -3 < pos[2] < 5:
                    continue
                w.set_positions(pos[None])
                mask = w.render()[0] == 1.0
                rows, cols = np.nonzero(mask)
                centroid = np.array([cols.mean() + 0.5, rows.mean() + 0.5])  # pixel i covers [i, i+1)
                errs.append(np.abs(centroid - w.projections()[0]).max())
                n += 1
    assert len(errs) >= 50
    assert max(errs) < 0.5, f"worst centroid error {max(errs):.3f} px"


def test_ball_behind_or_offscreen_has_no_pixels():
    with World(SceneConfig.static(red=(4, 0, 1), blue=(4, 1, 1))) as w:
        w.set_positions(np.array([[-3.0, 0.2, 1.0], [4.0, 4.2, 1.0]]))
        img = w.render()
        assert not (img[0] == 1.0).any() and not (img[2] == 1.0).any()
        uv = w.projections()
        assert not w.visible().any()
        assert uv[0, 0] == -10  # behind: pushed to the border on its own side (+y is left)
        assert uv[1, 0] < -2.4  # off-screen by more than its apparent radius
        w.set_orientation(0.0, -60.0)
        assert w.projections()[1, 0] == -10  # far off-screen: clipped


def test_controller_reaches_30_degrees_in_expected_ticks():
    timing = Timing()
    step = math.degrees(timing.controller_speed * timing.controller_dt)  # 1.432 deg per tick
    n_move = math.ceil((30.0 - timing.snap_deg) / step)  # ticks until within the snap radius
    with World(SceneConfig.static(red=(4, 0, 1))) as w:
        w.command(30.0, 0.0)
        ticks = 0
        while w.ctrl.moving:
            w.ctrl.tick()
            ticks += 1
        assert ticks == n_move + 1  # ... plus the snapping tick
        assert w.orientation() == (30.0, 0.0)
        w.command(120.0, -200.0)
        assert w.ctrl.target == (90.0, -90.0)


def test_command_rejects_nan():
    with World(SceneConfig.static(red=(4, 0, 1))) as w:
        with pytest.raises(ValueError, match="finite"):
            w.command(float("nan"), 0.0)
        with pytest.raises(ValueError, match="finite"):
            w.command(0.0, float("inf"))


def test_triangle_motion_reverses_at_bounce():
    timing = Timing(sim_dt_per_step=0.1)
    with World(SceneConfig.triangle(red_y=0.0, blue_y=0.0, red_vy=0.2), timing=timing) as w:
        ys = []
        for _ in range(300):
            w.step()
            ys.append(w.pos[:, 1].copy())
        ys = np.array(ys)
        assert ys[:, 0].max() == pytest.approx(1.5, abs=0.02) and ys[:, 0].min() == pytest.approx(-1.5, abs=0.02)
        np.testing.assert_allclose(ys[:, 0], -ys[:, 1], atol=1e-12)  # antiphase
        # first reversal after 1.5 / 0.2 = 7.5 s = 75 steps
        assert int(np.argmax(ys[:150, 0])) in (73, 74, 75)
        np.testing.assert_allclose(w.pos[:, 2], [1.5, 0.5])


def test_random_motion_stays_inside_walls():
    scene = SceneConfig.random(speed=3.0, red=(4, 0, 1), blue=(4, 1, 2))
    with World(scene, timing=Timing(sim_dt_per_step=0.1), seed=3) as w:
        for _ in range(300):
            w.step()
            assert np.all(np.abs(w.pos[:, 1]) <= 4.25 + 1e-9)
            assert np.all((w.pos[:, 2] >= -3.25 - 1e-9) & (w.pos[:, 2] <= 5.25 + 1e-9))


def test_sensor_period():
    with World(SceneConfig.triangle(), timing=Timing(sensor_period_steps=2)) as w:
        img0 = w.sense()[0].copy()
        w.step()
        assert np.array_equal(w.sense()[0], img0)  # not refreshed after one step
        w.step()
        assert np.array_equal(w.sense()[0], w.render())


def test_same_seed_bit_identical():
    def run(seed):
        with World(SceneConfig.random(speed=1.0, red=(4, 0, 1), blue=(4, 1, 1)), seed=seed) as w:
            frames = []
            for _ in range(20):
                w.command(*(np.array(w.orientation()) + 0.5))
                w.step()
                frames.append(w.render())
            return np.stack(frames)

    a, b, c = run(5), run(5), run(6)
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c)


def test_worlds_do_not_interfere():
    w1 = World(SceneConfig.static(red=(4, 1, 1)))
    ref = w1.render().copy()
    w2 = World(SceneConfig.static(red=(4, -1, 1), blue=(4, 0, 0)))
    w2.set_orientation(10, 10)
    w2.render()
    assert np.array_equal(w1.render(), ref)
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
    with World(scene) as w:
        np.testing.assert_allclose(w.sensed_projections()[0], [42, 42])
        assert not w.visible_sensed()[0]
    spec = dataclasses.replace(presets["focus_static_visible_red"], scene=scene, length=6)
    (log,) = run_trials([spec], tiny_vae, tiny_focus, progress=False)
    m = metrics.summarize(log, target=0, other=1)
    assert m["reach_time"] is None and m["reach_error"] > 26
