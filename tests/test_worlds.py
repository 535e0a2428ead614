"""Worlds (B worlds as tensors) against B independent World objects: bit for bit, every step."""

import dataclasses
import math

import numpy as np
import pytest
import torch
from _world import World

from aifpaper import camera as C
from aifpaper import seeds as S
from aifpaper import trial
from aifpaper import worlds as WS
from aifpaper.world import Ball, SceneConfig, Timing
from aifpaper.worlds import Worlds

STEPS = 300
LENGTHS = [300, 260, 300, 120, 300, 200]  # the live mask stops worlds 1, 3 and 5 early


@pytest.fixture(autouse=True)
def one_thread():
    """One torch thread, as run_trials steps (two threads make the small renders of these tests 30x slower)."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


def _setup():
    """Six K = 2 worlds: triangle, static and random motion; sensor period 1 and 2; stale_prop_p 0 and 0.3."""
    fast = SceneConfig(
        (
            Ball("red", (3.0, 0.5, 1.5), radius=0.4, motion="random", velocity=(2.0, 0.5)),
            Ball("yellow", (5.0, -1.0, 0.5)),
        ),
        walls_y=(-2.0, 2.0),
        walls_z=(-1.0, 3.0),
        background=0.6,
    )
    scenes = [
        trial.MOVING_EX4,
        trial.MOVING_EX5,
        trial.INVISIBLE,
        SceneConfig.static(red=(4, 1, 2), green=(4, 0, 0)),  # THREE without blue
        SceneConfig.random(red=(4, 1, 1), blue=(4, -1, 1)),
        fast,
    ]
    timings = [
        Timing(sensor_period_steps=2, stale_prop_p=0.3),
        Timing(sensor_period_steps=1, stale_prop_p=0.0),
        Timing(sensor_period_steps=2, stale_prop_p=0.3),
        Timing(sim_dt_per_step=0.05, sensor_period_steps=1, stale_prop_p=0.3),
        Timing(sensor_period_steps=2),
        Timing(sensor_period_steps=1, stale_prop_p=0.3, controller_speed=1.0, snap_deg=0.5, limit_deg=45.0),
    ]
    return scenes, timings, [11, 2, 3, 2**40 + 7, 5, 6]


def _commands(rng: np.random.Generator, orient: np.ndarray, prev: np.ndarray) -> np.ndarray:
    """(B, 2) commands: held, within the snap distance, exactly the orientation, past the limit, or anywhere."""
    B = len(orient)
    kind = rng.choice(5, size=B, p=[0.3, 0.2, 0.05, 0.1, 0.35])
    cmd = rng.uniform(-40, 40, size=(B, 2))
    cmd = np.where((kind == 0)[:, None], prev, cmd)
    cmd = np.where((kind == 1)[:, None], orient + rng.uniform(-0.3, 0.3, size=(B, 2)), cmd)
    cmd = np.where((kind == 2)[:, None], orient, cmd)
    cmd = np.where((kind == 3)[:, None], rng.choice([-1, 1], size=(B, 2)) * rng.uniform(40, 300, (B, 2)), cmd)
    return cmd.astype(np.float32) if rng.random() < 0.5 else cmd  # the agent's commands are float32


def _state(w: World) -> dict:
    image, prop = w.sense()
    return {
        "pos": w.pos, "vel": w.vel, "orientation": np.array(w.orientation()), "t": w.t, "steps": w.steps,
        "target": np.array(w.ctrl.target), "direction": np.array(w.ctrl.direction), "moving": w.ctrl.moving,
        "image": image, "prop": prop, "uv": w.sensed_projections(), "vis": w.visible_sensed(),
        "stale": w.prop_stale, "proj": w.projections(), "visible": w.visible(),
    }  # fmt: skip


def _batched(ws: Worlds) -> dict:
    image, prop = ws.sense()
    return {
        "pos": ws.pos, "vel": ws.vel, "orientation": ws.orientation(), "t": ws.t, "steps": ws.steps,
        "target": ws.target, "direction": ws.direction, "moving": ws.moving, "image": image, "prop": prop,
        "uv": ws.sensed_projections(), "vis": ws.visible_sensed(), "stale": ws.prop_stale,
        "proj": ws.projections(), "visible": ws.visible(),
    }  # fmt: skip


def _compare(ws: Worlds, refs: list[World], step: int):
    got = {k: v.numpy() for k, v in _batched(ws).items()}
    for b, ref in enumerate(refs):
        for k, v in _state(ref).items():
            g = got[k][b]
            assert g.dtype == np.asarray(v).dtype or k in ("t", "steps", "moving", "stale"), (k, g.dtype)
            assert np.array_equal(g, v), f"step {step}, world {b}: {k} differs: {g} != {v}"


def _run(renderer: str, compiled: bool = True):
    scenes, timings, seeds = _setup()
    scenes = [dataclasses.replace(s, renderer=renderer) for s in scenes]
    refs = [World(s, C.DEFAULT, t, seed) for s, t, seed in zip(scenes, timings, seeds)]
    rng = np.random.default_rng(0)
    seen = {"stale": 0, "limit": 0, "snap": 0, "bounce": 0, "refresh_mixed": 0}
    with Worlds(scenes, C.DEFAULT, timings, seeds, renderer=renderer) as ws:
        assert ws.compiled == (WS.LIBRARY.why() is None)  # on the CPU, wherever it builds
        ws.compiled = ws.compiled and compiled
        _compare(ws, refs, 0)
        cmd = np.zeros((len(refs), 2))
        for step in range(1, STEPS + 1):
            cmd = _commands(rng, ws.orientation().numpy(), cmd)
            if 140 <= step < 200:  # held far past the limits: the cameras reach them and stay
                cmd = np.array([[300.0, -300.0]] * len(refs))
            live = np.array([step <= n for n in LENGTHS])
            vel, moving = ws.vel, ws.moving | torch.from_numpy(live)
            for b in np.flatnonzero(live):
                refs[b].command(float(cmd[b, 0]), float(cmd[b, 1]))
                refs[b].step()
            ws.command(torch.from_numpy(cmd) if step % 2 else cmd, live=torch.from_numpy(live) if step % 3 else live)
            ws.step(live)
            _compare(ws, refs, step)
            seen["stale"] += int(ws.prop_stale.sum())
            seen["limit"] += int((ws.orientation().abs() == ws._lim[:, None]).sum())
            seen["snap"] += int((moving & ~ws.moving).sum())
            seen["bounce"] += int((torch.sign(ws.vel) != torch.sign(vel)).sum())
            seen["refresh_mixed"] += int(0 < int(ws.refreshed.sum()) < len(refs))
    for w in refs:
        w.close()
    assert all(v > 0 for v in seen.values()), seen  # the branches were exercised


def test_bit_identical_to_worlds_pybullet():
    _run("pybullet")


def test_bit_identical_to_worlds_torch_renderer():
    _run("torch")


def test_bit_identical_to_worlds_by_the_numpy_physics():
    """The host's physics in numpy (where worlds.c is not built) are World's too."""
    _run("torch", compiled=False)


def test_norm_is_the_same_at_every_batch_position():
    """The controller's norm: the squares and their sum as Python computes them (IEEE operations), one torch
    square root, the same bits in batches of every size and so at every SIMD position, and within an ulp of
    the exact norm (math.hypot)."""
    rng = np.random.default_rng(1)
    n = 30_000
    a = rng.uniform(-60, 60, n) * 10.0 ** rng.integers(-6, 1, n)  # turns of up to 60 deg, down to micro-degrees
    b = rng.uniform(-60, 60, n) * 10.0 ** rng.integers(-6, 1, n)
    a[:100], b[50:150] = 0.0, 0.0
    squares = torch.tensor([x * x + y * y for x, y in zip(a.tolist(), b.tolist())], dtype=torch.float64)
    ref = torch.sqrt(squares).numpy()
    assert np.array_equal(WS._norm(torch.from_numpy(a), torch.from_numpy(b)).numpy(), ref)
    for size in (1, 3, 5, 7, 17):
        got = torch.cat([WS._norm(torch.from_numpy(a[i : i + size]), torch.from_numpy(b[i : i + size]))
                         for i in range(0, 3000, size)])  # fmt: skip
        assert np.array_equal(got.numpy(), ref[: len(got)])
    exact = np.array([math.hypot(x, y) for x, y in zip(a.tolist(), b.tolist())])
    assert np.all(np.abs(ref - exact) <= np.spacing(exact))


def test_rotation_is_rz_ry_in_every_form():
    """camera.rotation: Rz(yaw) Ry(pitch) (the frames of camera.py), the same bits for a number and for an
    array of them, and torch's within 2e-16 of numpy's (Sleef against libm trig)."""
    rng = np.random.default_rng(4)
    ang = rng.uniform(-90, 90, (500, 2))
    batch = C.rotation(ang[:, 0], ang[:, 1])
    for (p, y), R in zip(ang, batch):
        cp, sp = math.cos(math.radians(p)), math.sin(math.radians(p))
        cy, sy = math.cos(math.radians(y)), math.sin(math.radians(y))
        rz, ry = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]]), np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
        assert np.array_equal(C.rotation(p, y), R)
        assert np.allclose(R, rz @ ry, rtol=0, atol=1e-15)
    assert np.allclose(batch @ batch.transpose(0, 2, 1), np.eye(3), rtol=0, atol=1e-15)
    t = C.rotation(*torch.from_numpy(ang).unbind(1))
    assert t.dtype == torch.float64 and np.allclose(t.numpy(), batch, rtol=0, atol=2e-16)


def test_projection_is_worlds_per_world():
    """Worlds' projection on the CPU is camera.project_unclipped of each world bit for bit, and that is the
    pinhole of the optical frame R^T (p - eye) (a matrix product, equal within rounding)."""
    rng = np.random.default_rng(2)
    r = rng.uniform(-math.pi / 2, math.pi / 2, 20_000)
    assert np.array_equal(np.cos(r), [math.cos(x) for x in r]) and np.array_equal(np.sin(r), [math.sin(x) for x in r])
    pos = rng.uniform([2, -5, -4], [6, 5, 6], (64, 2, 3))
    ang = rng.uniform(-90, 90, (64, 2))
    uv, front = WS._project(*(torch.from_numpy(x) for x in (pos, ang[:, 0], ang[:, 1])), C.DEFAULT)
    cam = C.DEFAULT
    for b in range(64):
        ref_uv, ref_front = C.project_unclipped(pos[b], ang[b, 0], ang[b, 1])
        assert np.array_equal(uv[b].numpy(), ref_uv) and np.array_equal(front[b].numpy(), ref_front)
        body = (pos[b] - np.asarray(cam.position)) @ C.rotation(ang[b, 0], ang[b, 1])  # (K, 3): forward, left, up
        X, Y, Z = -body[:, 1], -body[:, 2], body[:, 0]
        pin = np.stack([cam.f * X / Z + cam.c[0], cam.f * Y / Z + cam.c[1]], axis=-1)
        ok = Z > 1e-9
        assert np.array_equal(ref_front, ok) and np.allclose(ref_uv[ok], pin[ok], rtol=0, atol=1e-9)


def test_torch_projection_is_close():
    """Off the CPU the projection stays on the device: torch's trig, within rounding of World's."""
    rng = np.random.default_rng(3)
    pos = rng.uniform([-3, -5, -4], [6, 5, 6], (256, 3, 3))
    ang = rng.uniform(-90, 90, (256, 2))
    args = [torch.from_numpy(x) for x in (pos, ang[:, 0], ang[:, 1])]
    uv, front = WS._project(*args, C.DEFAULT)
    tuv, tfront = WS._project(*args, C.DEFAULT, host=False)
    assert torch.equal(tfront, front)
    assert torch.allclose(C.clip(tuv, C.DEFAULT), C.clip(uv, C.DEFAULT), rtol=0, atol=1e-12)
    assert not torch.equal(tuv, uv)  # torch's trig is not libm's: the host path is not a no-op


def test_stalls_are_the_stalls_stream_drawn_once_per_refresh():
    """Worlds draws its stalls CHUNK at a time; they must be one draw per refresh (steps > 0) of the world's
    "stalls" stream, np.random.default_rng([seed, salt]) drawn one at a time, whatever the period and the
    live mask, and a world with p = 0 draws none."""
    periods, ps, seeds = [1, 2, 3, 1], [0.3, 0.5, 0.7, 0.0], [7, 0, 2**40 + 7, 5]
    timings = [Timing(sensor_period_steps=n, stale_prop_p=p) for n, p in zip(periods, ps)]
    streams = [np.random.default_rng([s, S.STREAMS["stalls"]]) for s in seeds]
    steps, stale, seen = [0] * 4, [False] * 4, [0] * 4
    with Worlds([trial.INVISIBLE] * 4, timings=timings, seeds=seeds, renderer=lambda *a: a[-1]) as ws:
        for i in range(3 * WS.CHUNK + 5):  # past three refills, with unused draws left at each
            live = [i % 5 != 4, True, i % 7 != 0, True]
            ws.step(live)
            for w in range(4):
                steps[w] += live[w]
                if live[w] and steps[w] % periods[w] == 0 and ps[w] > 0:
                    stale[w] = bool(streams[w].random() < ps[w])
                    seen[w] += stale[w]
            assert ws.prop_stale.tolist() == stale, f"step {i}"
    assert all(n > 3 for n in seen[:3]), seen


def test_callable_renderer_groups_scenes():
    """A callable draws each group of equal balls and background in one call, with render's arguments."""
    calls = []

    def fake(pos, pitch, yaw, radius, color, background, cam, out):
        calls.append((tuple(pos.shape), tuple(radius.shape), tuple(color.shape), background))
        img = torch.full((len(pos), 3, cam.height, cam.width), background, dtype=torch.float32)
        return img if out is None else out.copy_(img)

    red = SceneConfig.static(red=(4, 1, 1), blue=(4, -1, 1))
    gray = dataclasses.replace(red, background=0.3)
    with Worlds([red, gray, red], timings=[Timing(sensor_period_steps=1), Timing(), Timing()], renderer=fake) as ws:
        assert sorted(calls) == [((1, 2, 3), (2,), (2, 3), 0.3), ((2, 2, 3), (2,), (2, 3), 0.8)]
        ws.step()  # only world 0 refreshes (period 1); the others keep their images
        image = ws.sense()[0]
        assert ws.refreshed.tolist() == [True, False, False] and len(calls) == 4
        assert [float(image[b].unique()) for b in range(3)] == [float(np.float32(g)) for g in (0.8, 0.3, 0.8)]
    with Worlds([red, red], renderer=fake) as ws:
        assert calls[-1] == ((2, 2, 3), (2,), (2, 3), 0.8)


def test_dead_worlds_keep_their_state():
    with Worlds([trial.MOVING_EX4] * 2, renderer=lambda *a: a[-1]) as ws:
        ws.command([[10.0, 20.0], [10.0, 20.0]])
        for _ in range(5):
            ws.step([True, False])
        assert ws.steps.tolist() == [5, 0] and ws.t[1] == 0 and ws.pitch[1] == 0
        assert torch.equal(ws.pos[1], torch.tensor([b.position for b in trial.MOVING_EX4.balls], dtype=torch.float64))


def test_validation():
    two, one = trial.INVISIBLE, SceneConfig.static(red=(4, 0, 1))
    with pytest.raises(ValueError, match="same number of balls"):
        Worlds([two, one])
    with pytest.raises(ValueError, match="one camera"):
        Worlds([two, two], cam=[C.DEFAULT, C.CameraConfig(width=16)])
    with pytest.raises(ValueError, match="1 timings for 2 scenes"):
        Worlds([two, two], timings=[Timing()])
    with pytest.raises(ValueError, match="3 seeds for 2 scenes"):
        Worlds([two, two], seeds=[0, 1, 2])
    with pytest.raises(ValueError, match="no scenes"):
        Worlds([])
    with pytest.raises(TypeError, match="SceneConfig"):
        Worlds([two, "scene"])
    with pytest.raises(ValueError, match="renderer"):
        Worlds([two], renderer="opengl")
    with pytest.raises(ValueError, match="integers"):
        Worlds([two], seeds=[True])
    with Worlds([two, two], renderer=lambda *a: a[-1]) as ws:
        with pytest.raises(ValueError, match="shape"):
            ws.command(np.zeros((3, 2)))
        with pytest.raises(ValueError, match="finite"):
            ws.command([[0.0, math.nan], [0.0, 0.0]])
        ws.command([[0.0, math.nan], [1.0, 2.0]], live=[False, True])  # a dead world's command is not read
        with pytest.raises(ValueError, match="bool mask"):
            ws.step(live=[1, 0])


def test_the_scenes_renderer_is_the_default_of_worlds_as_of_world():
    scene = SceneConfig.static(red=(4.0, 0.3, 1.1))
    for name in ("torch", "pybullet"):
        s = dataclasses.replace(scene, renderer=name)
        with World(s) as w, Worlds([s, s]) as ws:
            assert np.array_equal(ws.sense()[0][0].numpy(), w.render()), name
    with pytest.raises(ValueError, match="different renderers"):
        Worlds([scene, dataclasses.replace(scene, renderer="pybullet")])


def test_a_motion_worlds_cannot_step_is_an_error():
    ball = Ball("red", (4.0, 0.0, 1.0))
    object.__setattr__(ball, "motion", "spiral")  # past Ball's own check, which reads the same registry
    with pytest.raises(ValueError, match="motion 'spiral', which Worlds cannot step"):
        Worlds([SceneConfig((ball,), renderer="torch")])
