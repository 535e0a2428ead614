"""The ball-motion registry (aifpaper.motion): each motion's start, and a motion added in one place."""

import math

import numpy as np
import pytest

from aifpaper import motion
from aifpaper.world import Ball, SceneConfig, Timing
from aifpaper.worlds import Worlds


def test_the_three_motions_start_as_documented():
    scene = SceneConfig.static(red=(4.0, 0.0, 1.0))
    rng = np.random.default_rng(7)
    ang = np.random.default_rng(7).uniform(0, 2 * math.pi)
    ball = Ball("red", (4.0, 0.0, 1.0), motion="random", velocity=(3.0, 4.0), radius=0.5)
    s = motion.random(ball, scene, rng)
    assert s.velocity == pytest.approx((5 * math.cos(ang), 5 * math.sin(ang)), abs=1e-15)
    assert s.lo == (-4.25, -3.25) and s.hi == (4.25, 5.25) and s.moves  # walls minus the radius
    t = motion.triangle(Ball("red", (4.0, 0.0, 1.0), velocity=(-0.2, 9.0), bounce_y=1.5), scene, rng)
    assert t.velocity == (-0.2, 0.0) and t.lo == (-1.5, -math.inf) and t.hi == (1.5, math.inf)
    assert not motion.static(ball, scene, rng).moves


def test_a_new_motion_is_one_entry(monkeypatch):
    """The toy motion of docs/extending.md: up and down between z = 0.5 and z = 2 at |velocity[0]|."""

    def bob(ball, scene, rng):
        return motion.Start((0.0, abs(ball.velocity[0])), lo=(-math.inf, 0.5), hi=(math.inf, 2.0))

    monkeypatch.setitem(motion.MOTIONS, "bob", bob)
    scene = SceneConfig((Ball("red", (4.0, 0.0, 1.0), motion="bob", velocity=(0.5, 0.0)),))
    with Worlds([scene], timings=Timing(sim_dt_per_step=0.1)) as w:
        z = []
        for _ in range(100):
            w.step()
            z.append(float(w.pos[0, 0, 2]))
    z = np.array(z)
    assert z.max() == pytest.approx(2.0, abs=0.05) and z.min() == pytest.approx(0.5, abs=0.05)
    assert int(np.argmax(z[:40])) in (19, 20)  # 1.0 up at 0.05 per step, then it turns
    assert np.all(w.pos[0, 0, :2].numpy() == [4.0, 0.0])  # y never moves
    with pytest.raises(ValueError, match="motion"):
        Ball("red", (4.0, 0.0, 1.0), motion="spin")
