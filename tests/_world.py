"""The scalar thesis world: the oracle that aifpaper.worlds.Worlds is tested against, bit for bit.

One World is one world in plain Python and numpy (ball motion, the camera controller, the sensors) with its
own pybullet DIRECT connection for the image. The package steps only `Worlds` (B = 1 is its single case);
this file states the same physics the simple way, so the batched tensor code has something independent to
agree with (tests/test_worlds.py, tests/test_render.py).
"""

from __future__ import annotations

import contextlib
import math
from dataclasses import dataclass

import numpy as np
import torch

from aifpaper import camera as C
from aifpaper import renderer as renderers
from aifpaper import seeds
from aifpaper.plumbing.checks import is_real
from aifpaper.world import SceneConfig, Timing

pb = renderers.pybullet()

_TIMING = Timing()


def _finite(name: str, values) -> tuple[float, ...]:
    """values as floats; a ValueError naming `name` unless every one is a finite real number (no str, bool)."""
    if not all(is_real(v) for v in values) or not all(math.isfinite(float(v)) for v in values):
        raise ValueError(f"{name} = {values!r} must be finite numbers")
    return tuple(float(v) for v in values)


def _norm(dp: float, dy: float) -> float:
    """|(dp, dy)| as the package computes it: IEEE squares and sum, then torch's CPU square root (which is not
    always the correctly rounded math.sqrt, but the same on every CPU and in every ATen build)."""
    return float(torch.sqrt(torch.tensor(dp * dp + dy * dy, dtype=torch.float64)))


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
        n = _norm(dp, dy)
        self.direction = (dp / n, dy / n) if n > 0 else (0.0, 0.0)
        self.moving = True

    def tick(self):
        if not self.moving:
            return
        dp, dy = self.target[0] - self.pitch, self.target[1] - self.yaw
        if _norm(dp, dy) > self.timing.snap_deg:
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
        timing: Timing = _TIMING,
        seed: int = 0,
        orientation: tuple[float, float] = (0.0, 0.0),
    ):
        if not isinstance(scene, SceneConfig):
            raise TypeError(f"scene must be a SceneConfig, got {type(scene).__name__}")
        self.scene, self.cam, self.timing, self.seed = scene, cam, timing, seed
        with renderers.quiet_stdout():  # pybullet prints a banner straight to the descriptors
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
            from aifpaper.render import render_world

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


def controller_response(pitch: float, yaw: float, ticks: int = 40, timing: Timing = _TIMING) -> dict:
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


def trajectory(scene: SceneConfig, steps: int, timing: Timing = _TIMING, seed: int = 0) -> dict:
    """Ball positions over `steps` agent steps: t (steps,) in s and positions (steps, K, 3) world units."""
    with World(scene, timing=timing, seed=seed) as w:
        t, pos = [], []
        for _ in range(steps):
            w.step()
            t.append(w.t)
            pos.append(w.pos.copy())
    return {"t": np.asarray(t), "positions": np.asarray(pos), "names": scene.names}
