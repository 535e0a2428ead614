"""The thesis world in pybullet (thesis §4.1, docs/model.md, World; decisions 8-10).

A camera at (0, 0, 1) on a pan/tilt mount looks at K balls (default: red and blue) in front of a flat gray
background. The balls move kinematically (static, the thesis triangle wave, or random bouncing inside the
invisible walls); the camera follows orientation commands through the original's controller. Each World owns
its own pybullet DIRECT connection, so several worlds live in one process without interfering.
"""

from __future__ import annotations

import contextlib
import ctypes
import math
import os
from dataclasses import dataclass

import numpy as np

from . import camera as C
from . import colors, seeds
from .plumbing.checks import choice, integer, is_real, number, reals
from .reference import SIM_DT_PER_STEP

_COLORS = colors.RGB  # one table with the plots (aifpaper.colors)
MOTIONS = ("static", "triangle", "random")
RENDERERS = ("torch", "pybullet")


@contextlib.contextmanager
def _quiet_stdout():
    """Silence C-level stdout/stderr (pybullet prints a banner and warnings straight to the descriptors)."""
    libc = ctypes.CDLL(None)
    saved = [os.dup(1), os.dup(2)]
    null = os.open(os.devnull, os.O_WRONLY)
    try:
        libc.fflush(None)
        os.dup2(null, 1)
        os.dup2(null, 2)
        yield
    finally:
        libc.fflush(None)
        os.dup2(saved[0], 1)
        os.dup2(saved[1], 2)
        for fd in (*saved, null):
            os.close(fd)


with _quiet_stdout():
    import pybullet as pb


def _finite(name: str, values) -> tuple[float, ...]:
    """values as floats; a ValueError naming `name` unless every one is a finite real number (no str, bool)."""
    if not all(is_real(v) for v in values) or not all(math.isfinite(float(v)) for v in values):
        raise ValueError(f"{name} = {values!r} must be finite numbers")
    return tuple(float(v) for v in values)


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
    """"static", "triangle" (y bounces between -bounce_y and +bounce_y at speed |velocity[0]|) or "random"."""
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
        choice(f"Ball({self.name})", "motion", self.motion, MOTIONS)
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


@dataclass
class _Controller:
    """C/turn_cam.py: moves toward the last command at a fixed speed along a fixed direction, then snaps."""

    timing: Timing
    pitch: float = 0.0
    yaw: float = 0.0
    target: tuple[float, float] = (0.0, 0.0)
    direction: tuple[float, float] = (0.0, 0.0)
    moving: bool = False

    def command(self, pitch: float, yaw: float):
        lim = self.timing.limit_deg
        pitch, yaw = min(max(pitch, -lim), lim), min(max(yaw, -lim), lim)
        self.target = (pitch, yaw)
        dp, dy = pitch - self.pitch, yaw - self.yaw
        n = math.hypot(dp, dy)
        self.direction = (dp / n, dy / n) if n > 0 else (0.0, 0.0)
        self.moving = True

    def tick(self):
        if not self.moving:
            return
        dp, dy = self.target[0] - self.pitch, self.target[1] - self.yaw
        if math.hypot(dp, dy) > self.timing.snap_deg:
            step = math.degrees(self.timing.controller_speed * self.timing.controller_dt)
            self.pitch += step * self.direction[0]
            self.yaw += step * self.direction[1]
        else:
            self.pitch, self.yaw = self.target
            self.moving = False


class World:
    """One simulated world: render(), projections(), the orientation controller and the ball motion.

    Step protocol (what trial.py does every agent step): ``s = world.sense()`` (image + proprioception as
    last refreshed), the agent computes a command, ``world.command(pitch, yaw)``, ``world.step()``.
    """

    def __init__(
        self,
        scene: SceneConfig,
        cam: C.CameraConfig = C.DEFAULT,
        timing: Timing = Timing(),
        seed: int = 0,
        orientation: tuple[float, float] = (0.0, 0.0),
    ):
        if not isinstance(scene, SceneConfig):
            raise TypeError(f"scene must be a SceneConfig, got {type(scene).__name__}")
        self.scene, self.cam, self.timing, self.seed = scene, cam, timing, seed
        with _quiet_stdout():
            self._cid = pb.connect(pb.DIRECT)
        self._bodies = []
        for b in scene.balls:
            vs = pb.createVisualShape(
                pb.GEOM_SPHERE, radius=b.radius, rgbaColor=[*b.color, 1.0], physicsClientId=self._cid
            )
            self._bodies.append(pb.createMultiBody(0, -1, vs, basePosition=b.position, physicsClientId=self._cid))
        # the balls' colours as a channel-first lookup table indexed by pybullet's segmentation value + 1
        self._lut = np.full((3, max(self._bodies) + 2), scene.background, dtype=np.float32)
        for body, b in zip(self._bodies, scene.balls):
            self._lut[:, body + 1] = b.color
        n, fa = 0.01, 100.0
        t = 1.0 / math.tan(cam.fov_rad / 2.0)
        # column-major OpenGL projection; the off-axis terms move TinyRenderer's samples onto pixel centres
        self._glproj = [t, 0, 0, 0, 0, t * cam.width / cam.height, 0, 0, 1.0 / cam.width, 1.0 / cam.height,
                      -(fa + n) / (fa - n), -1, 0, 0, -2 * fa * n / (fa - n), 0]  # fmt: skip
        self.reset(seed, orientation)

    # -- state ------------------------------------------------------------------------------------------
    def reset(self, seed: int | None = None, orientation: tuple[float, float] = (0.0, 0.0)):
        """Put balls and camera back to their initial state; `seed` drives the random motions."""
        if seed is not None:
            self.seed = seed
        self.rng = np.random.default_rng(self.seed)
        self._stall_rng = seeds.stream(self.seed, "stalls")  # its own stream: motion draws unchanged
        self.prop_stale = False
        pitch, yaw = _finite("orientation", orientation)
        self.ctrl = _Controller(self.timing, pitch=pitch, yaw=yaw, target=(pitch, yaw))
        self.pos = np.array([b.position for b in self.scene.balls], dtype=np.float64)
        self.vel = np.zeros((len(self.scene.balls), 2))
        for i, b in enumerate(self.scene.balls):
            if b.motion == "random":
                ang = self.rng.uniform(0, 2 * math.pi)
                self.vel[i] = math.hypot(*b.velocity) * np.array([math.cos(ang), math.sin(ang)])
            elif b.motion == "triangle":
                self.vel[i] = (b.velocity[0], 0.0)
        self.t, self.steps = 0.0, 0
        self._ctrl_clock = 0.0
        self._sync_bodies()
        self._refresh_sensors()

    def set_positions(self, positions: np.ndarray):
        """Teleport the balls to (K, 3) world positions (used by dataset collection); checks the walls."""
        positions = np.asarray(positions, dtype=np.float64)
        if positions.shape != self.pos.shape or not np.all(np.isfinite(positions)):
            raise ValueError(f"positions must be finite of shape {self.pos.shape}, got {positions.shape}")
        self.pos = positions.copy()
        self._sync_bodies()

    def set_orientation(self, pitch: float, yaw: float):
        """Place the camera directly at (pitch, yaw) degrees (no controller), clamped to the limits."""
        pitch, yaw = _finite("orientation", (pitch, yaw))
        lim = self.timing.limit_deg
        p, y = min(max(pitch, -lim), lim), min(max(yaw, -lim), lim)
        self.ctrl = _Controller(self.timing, pitch=p, yaw=y, target=(p, y))

    def _sync_bodies(self):
        for body, p in zip(self._bodies, self.pos):
            pb.resetBasePositionAndOrientation(body, p.tolist(), [0, 0, 0, 1], physicsClientId=self._cid)

    def orientation(self) -> tuple[float, float]:
        """True camera (pitch, yaw) in degrees."""
        return self.ctrl.pitch, self.ctrl.yaw

    def command(self, pitch: float, yaw: float):
        """Set the controller's target orientation (pitch, yaw) in degrees; NaN/inf is an error."""
        if not (math.isfinite(pitch) and math.isfinite(yaw)):
            raise ValueError(f"orientation command (pitch, yaw) = ({pitch!r}, {yaw!r}) degrees must be finite")
        self.ctrl.command(float(pitch), float(yaw))

    # -- time -------------------------------------------------------------------------------------------
    def step(self):
        """Advance one agent step: sim_dt_per_step seconds of ball motion and controller ticks."""
        dt = self.timing.sim_dt_per_step
        self._move_balls(dt)
        self._ctrl_clock += dt
        while self._ctrl_clock >= self.timing.controller_dt - 1e-12:
            self.ctrl.tick()
            self._ctrl_clock -= self.timing.controller_dt
        self.t += dt
        self.steps += 1
        self._sync_bodies()
        if self.steps % self.timing.sensor_period_steps == 0:
            self._refresh_sensors()

    def _move_balls(self, dt: float):
        (wy0, wy1), (wz0, wz1) = self.scene.walls_y, self.scene.walls_z
        for i, b in enumerate(self.scene.balls):
            if b.motion == "static":
                continue
            y, z = self.pos[i, 1] + self.vel[i, 0] * dt, self.pos[i, 2] + self.vel[i, 1] * dt
            if b.motion == "triangle":
                lo, hi = -b.bounce_y, b.bounce_y
            else:
                lo, hi = wy0 + b.radius, wy1 - b.radius
                zlo, zhi = wz0 + b.radius, wz1 - b.radius
                if z > zhi or z < zlo:
                    z = 2 * (zhi if z > zhi else zlo) - z
                    self.vel[i, 1] = -self.vel[i, 1]
            if y > hi or y < lo:
                y = 2 * (hi if y > hi else lo) - y
                self.vel[i, 0] = -self.vel[i, 0]
            self.pos[i, 1], self.pos[i, 2] = y, z

    # -- sensing ----------------------------------------------------------------------------------------
    def render(self) -> np.ndarray:
        """The camera image of the current state: float32 (3, H, W) in [0, 1], flat colours (decision 9), drawn
        by the scene's renderer."""
        if self.scene.renderer == "torch":
            from .render import render_world

            return render_world(self)
        return self._render(*self.orientation())

    def _render(self, pitch: float, yaw: float) -> np.ndarray:
        R = C.rotation(pitch, yaw)
        eye = np.asarray(self.cam.position, dtype=np.float64)
        view = pb.computeViewMatrix(eye.tolist(), (eye + R[:, 0]).tolist(), R[:, 2].tolist())
        _, _, _, _, seg = pb.getCameraImage(
            self.cam.width,
            self.cam.height,
            view,
            self._glproj,
            renderer=pb.ER_TINY_RENDERER,
            shadow=0,
            lightAmbientCoeff=1.0,
            lightDiffuseCoeff=0.0,
            lightSpecularCoeff=0.0,
            physicsClientId=self._cid,
        )
        seg = np.asarray(seg).reshape(self.cam.height, self.cam.width)  # body id, -1 for the background
        return np.take(self._lut, seg + 1, axis=1)  # (3, H, W) float32, C-contiguous

    def projections(self) -> np.ndarray:
        """True pixel coordinates (K, 2) of the ball centres, (u right, v down), clipped (decision 2)."""
        return C.project(self.pos, *self.orientation(), self.cam)

    def visible(self) -> np.ndarray:
        """(K,) bool: ball centre in front of the camera and inside the image."""
        return C.visible(self.pos, *self.orientation(), self.cam)

    def proprioception(self) -> np.ndarray:
        """Proprioceptive sensor: true (pitch, yaw) in degrees, float32 (2,)."""
        return np.array(self.orientation(), dtype=np.float32)

    def _refresh_sensors(self):
        self._image = self.render()
        p = self.timing.stale_prop_p or 0.0
        self.prop_stale = self.steps > 0 and p > 0 and bool(self._stall_rng.random() < p)
        if not self.prop_stale:
            self._prop = self.proprioception()
        uv, in_front = C.project_unclipped(self.pos, *self.orientation(), self.cam)  # once for both (as
        self._uv = C.clip(uv, self.cam)  # projections() and visible(), from one projection)
        self._vis = in_front & C.inside(uv, self.cam)

    def sense(self) -> tuple[np.ndarray, np.ndarray]:
        """(image (3, H, W) float32, proprioception (2,) degrees) as last refreshed (every sensor period)."""
        return self._image, self._prop

    def sensed_projections(self) -> np.ndarray:
        """True projections (K, 2) px at the last sensor refresh: what the original logged beside each row."""
        return self._uv

    def visible_sensed(self) -> np.ndarray:
        """(K,) visibility flags at the last sensor refresh."""
        return self._vis

    def close(self):
        if getattr(self, "_cid", None) is not None:
            with contextlib.suppress(Exception):
                pb.disconnect(physicsClientId=self._cid)
            self._cid = None

    def __del__(self):
        self.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def controller_response(pitch: float, yaw: float, ticks: int = 40, timing: Timing = Timing()) -> dict:
    """Step response of the camera controller from (0, 0) to a (pitch, yaw) command in degrees.

    Returns arrays t (s, one entry per controller tick), pitch and yaw (degrees), and the command.
    """
    ctrl = _Controller(timing)
    ctrl.command(pitch, yaw)
    out = {"t": [0.0], "pitch": [0.0], "yaw": [0.0]}
    for i in range(1, ticks + 1):
        ctrl.tick()
        out["t"].append(i * timing.controller_dt)
        out["pitch"].append(ctrl.pitch)
        out["yaw"].append(ctrl.yaw)
    return {k: np.asarray(v) for k, v in out.items()} | {"command": (ctrl.target[0], ctrl.target[1])}


def trajectory(scene: SceneConfig, steps: int, timing: Timing = Timing(), seed: int = 0) -> dict:
    """Ball positions over `steps` agent steps: t (steps,) in s and positions (steps, K, 3) world units."""
    with World(scene, timing=timing, seed=seed) as w:
        t, pos = [], []
        for _ in range(steps):
            w.step()
            t.append(w.t)
            pos.append(w.pos.copy())
    return {"t": np.asarray(t), "positions": np.asarray(pos), "names": scene.names}
