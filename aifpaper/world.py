"""What the thesis world is made of (thesis §4.1, docs/model.md, World; decisions 8-10): balls, scene, timing.

A camera at (0, 0, 1) on a pan/tilt mount looks at K balls (default: red and blue) in front of a flat gray
background. The balls move kinematically (static, the thesis triangle wave, or random bouncing inside the
invisible walls); the camera follows orientation commands through the original's controller. This module
holds the configuration (Ball, SceneConfig, Timing); aifpaper.worlds steps the worlds (one or a batch) and
aifpaper.renderer draws them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from . import colors
from . import motion as motions
from . import renderer as renderers
from .plumbing.checks import choice, integer, number, reals
from .reference import SIM_DT_PER_STEP

_COLORS = colors.RGB  # one table with the plots (aifpaper.colors)
RENDERERS = renderers.RENDERERS


@dataclass(frozen=True)
class Ball:
    """One ball of the scene."""

    name: str
    """Object name; index order in the scene is the latent/need order (0 = red, 1 = blue in the thesis)."""
    position: tuple[float, float, float]
    """Initial centre (x, y, z), world units."""
    color: tuple[float, float, float] | None = None
    """Flat RGB colour in [0, 1]; None takes the colour named by `name` (aifpaper.colors: red, blue, green,
    yellow, magenta, cyan)."""
    radius: float = 0.5
    """Radius, world units (thesis: 0.5)."""
    motion: str = "static"
    """A name in aifpaper.motion.MOTIONS: "static", "triangle" (y bounces between -bounce_y and +bounce_y at
    speed |velocity[0]|) or "random"."""
    velocity: tuple[float, float] = (0.0, 0.0)
    """(vy, vz) in world units per simulated second. For "random" only its norm (the speed) is used."""
    bounce_y: float = 1.5
    """Turning point of the triangle wave, world units (thesis: 1.5)."""

    def __post_init__(self):
        object.__setattr__(self, "position", reals(f"Ball({self.name})", "position", self.position, 3))
        object.__setattr__(self, "velocity", reals(f"Ball({self.name})", "velocity", self.velocity, 2))
        if self.color is None:
            if self.name not in _COLORS:
                raise ValueError(f"Ball({self.name}).color is needed: the name is not one of {sorted(_COLORS)}")
            object.__setattr__(self, "color", _COLORS[self.name])
        object.__setattr__(self, "color", reals(f"Ball({self.name})", "color", self.color, 3, 0.0, 1.0))
        number(f"Ball({self.name})", "radius", self.radius, 0.0, lo_open=True, unit=" world units")
        choice(f"Ball({self.name})", "motion", self.motion, tuple(motions.MOTIONS))
        number(f"Ball({self.name})", "bounce_y", self.bounce_y, 0.0, lo_open=True, unit=" world units")


@dataclass(frozen=True)
class SceneConfig:
    """The objects, the walls and the background of the world."""

    balls: tuple[Ball, ...]
    """The K balls, in object-index order."""
    walls_y: tuple[float, float] = (-4.75, 4.75)
    """Inner faces of the invisible side walls, world y (thesis world: boxes at y = +-5, 0.5 thick).

    The balls move kinematically, so the walls are planes the motion model bounces off; they are not
    pybullet bodies (TinyRenderer would draw a collision-only body)."""
    walls_z: tuple[float, float] = (-3.75, 5.75)
    """Inner faces of the invisible floor and ceiling, world z."""
    background: float = 0.8
    """Background gray level in [0, 1] (Gazebo scene background 0.8)."""
    renderer: str = "torch"
    """What draws the camera image in trials and sweeps: "torch" (aifpaper.render: rays cast in torch against
    the same tessellated spheres TinyRenderer draws, batched over worlds; over 1,000 random scenes its frames
    equal pybullet's on at least 99.99 % of pixels, tests/test_render.py) or "pybullet" (TinyRenderer, one
    world at a time: the reference, and what dataset collection always uses)."""

    def __post_init__(self):
        object.__setattr__(self, "balls", tuple(self.balls))
        choice("SceneConfig", "renderer", self.renderer, RENDERERS)
        if not self.balls:
            raise ValueError("SceneConfig.balls is empty: at least one ball is needed")
        names = [b.name for b in self.balls]
        if len(set(names)) != len(names):
            raise ValueError(f"SceneConfig.balls: two balls share a name: {names}")
        rgbs = [b.color for b in self.balls]
        if len(set(rgbs)) != len(rgbs):
            raise ValueError(
                f"SceneConfig.balls: two balls share a colour: {dict(zip(names, rgbs))}; valid: a colour per ball"
            )
        if not 0.0 <= self.background <= 1.0:
            raise ValueError(f"SceneConfig.background = {self.background!r} is outside the valid range [0, 1]")
        for axis, (lo, hi) in (("walls_y", self.walls_y), ("walls_z", self.walls_z)):
            if not lo < hi:
                raise ValueError(f"SceneConfig.{axis} = {(lo, hi)!r} must have lo < hi")
        for b in self.balls:
            lo_y, hi_y = self.walls_y[0] + b.radius, self.walls_y[1] - b.radius
            lo_z, hi_z = self.walls_z[0] + b.radius, self.walls_z[1] - b.radius
            y, z = b.position[1], b.position[2]
            if not lo_y <= y <= hi_y:
                raise ValueError(f"Ball {b.name!r}: position y = {y} is outside the walls, valid [{lo_y}, {hi_y}]")
            if not lo_z <= z <= hi_z:
                raise ValueError(f"Ball {b.name!r}: position z = {z} is outside the walls, valid [{lo_z}, {hi_z}]")

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(b.name for b in self.balls)

    @classmethod
    def static(cls, **positions: tuple[float, float, float]) -> SceneConfig:
        """Static balls by name, e.g. SceneConfig.static(red=(4, 2.5, 1), blue=(4, -2.5, 1))."""
        return cls(tuple(Ball(name, tuple(pos)) for name, pos in positions.items()))

    @classmethod
    def triangle(
        cls,
        red_y: float = 0.124,
        blue_y: float = -0.124,
        red_vy: float = -0.2,
        speed: float = 0.2,
        bounce_y: float = 1.5,
        red_z: float = 1.5,
        blue_z: float = 0.5,
        x: float = 4.0,
    ) -> SceneConfig:
        """The moving trials (docs/model.md, World): red and blue in antiphase along y at speed 0.2 u/s.

        Defaults are the ex4 start (trial_setups in reference_metrics.json); red_vy's sign sets the direction.
        """
        vr = math.copysign(speed, red_vy)
        return cls(
            (
                Ball("red", (x, red_y, red_z), motion="triangle", velocity=(vr, 0.0), bounce_y=bounce_y),
                Ball("blue", (x, blue_y, blue_z), motion="triangle", velocity=(-vr, 0.0), bounce_y=bounce_y),
            )
        )

    @classmethod
    def random(cls, speed: float = 0.5, **positions) -> SceneConfig:
        """Balls with random directions at `speed` u/s, bouncing inside the walls (thesis dataset world)."""
        balls = tuple(Ball(n, tuple(p), motion="random", velocity=(speed, 0.0)) for n, p in positions.items())
        return cls(balls)


@dataclass(frozen=True)
class Timing:
    """How agent steps map to simulated time and the camera controller (decisions 3 and 10; docs/model.md, Timing)."""

    sim_dt_per_step: float = SIM_DT_PER_STEP
    """Simulated seconds per agent step (observed in the logs; thesis-nominal 0.05)."""
    sensor_period_steps: int = 2
    """Image and proprioception refresh every this many agent steps (logs: 2; idealised: 1)."""
    controller_dt: float = 0.05
    """Camera controller tick, simulated seconds (20 Hz)."""
    controller_speed: float = 0.5
    """Camera turn rate toward the command, rad/s."""
    snap_deg: float = 1.0
    """Within this angular distance (degrees) the controller snaps exactly onto the command."""
    limit_deg: float = 90.0
    """Pitch and yaw are clamped to +-limit_deg degrees."""
    stale_prop_p: float | None = None
    """Probability that a sensor refresh leaves the proprioceptive reading at its previous value (the
    original's unsynchronised ROS topics: a stale orientation makes the next commands restart from where the
    camera was, so it moves less). None: as the trial's condition says (aifpaper.condition); 0: synchronous.
    Valid [0, 1)."""

    def __post_init__(self):
        for name in ("sim_dt_per_step", "controller_dt", "controller_speed", "snap_deg", "limit_deg"):
            number("Timing", name, getattr(self, name), 0.0, lo_open=True)
        integer("Timing", "sensor_period_steps", self.sensor_period_steps, 1)
        if self.stale_prop_p is not None:
            number("Timing", "stale_prop_p", self.stale_prop_p, 0.0, 1.0, hi_open=True)
