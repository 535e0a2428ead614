"""How the balls move: one registry of ball motions (docs/model.md, World; decision 27).

Every motion is a straight line in the (y, z) plane at a constant velocity that reverses, per axis, at a pair
of turning points: the ball reflects off them (aifpaper.worlds steps it). A motion is a function

    start(ball, scene, rng) -> Start

called once per ball when a world is built, in ball order, with the world's generator (numpy, seeded by
the world's seed): it returns the ball's initial velocity and its turning points. A new motion is one more
function here and one more entry in MOTIONS (docs/extending.md).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

Ball = SceneConfig = Any  # aifpaper.world's (which imports this module: no import back)

INF = math.inf


@dataclass(frozen=True)
class Start:
    """What a motion gives one ball at the start of a world."""

    velocity: tuple[float, float]
    """(vy, vz), world units per simulated second."""
    lo: tuple[float, float] = (-INF, -INF)
    """Lower turning points (y, z), world units: a ball below one reflects off it; -inf: none."""
    hi: tuple[float, float] = (INF, INF)
    """Upper turning points (y, z), world units; +inf: none."""
    moves: bool = True
    """False: the ball never moves (its position is not even advanced)."""


def static(ball: Ball, scene: SceneConfig, rng: np.random.Generator) -> Start:
    """The ball stays where it is."""
    return Start((0.0, 0.0), moves=False)


def triangle(ball: Ball, scene: SceneConfig, rng: np.random.Generator) -> Start:
    """Along y at vy = velocity[0], turning at +-bounce_y: the thesis's moving trials (a triangle wave)."""
    return Start((ball.velocity[0], 0.0), lo=(-ball.bounce_y, -INF), hi=(ball.bounce_y, INF))


def random(ball: Ball, scene: SceneConfig, rng: np.random.Generator) -> Start:
    """A random direction (one uniform draw of the angle) at speed |velocity|, bouncing off the walls (which
    keep the whole ball inside): the thesis's dataset world."""
    ang = rng.uniform(0, 2 * math.pi)
    vy, vz = math.hypot(*ball.velocity) * np.array([math.cos(ang), math.sin(ang)])
    (wy0, wy1), (wz0, wz1) = scene.walls_y, scene.walls_z
    r = ball.radius
    return Start((float(vy), float(vz)), lo=(wy0 + r, wz0 + r), hi=(wy1 - r, wz1 - r))


MOTIONS: dict[str, Callable[[Ball, SceneConfig, np.random.Generator], Start]] = {
    "static": static,
    "triangle": triangle,
    "random": random,
}
"""The motions by name (Ball.motion)."""
