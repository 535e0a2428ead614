"""The worlds the package steps: B worlds as tensors, advanced by one batched set of tensor operations.

`Worlds` holds what B thesis worlds (docs/model.md, World) hold, ball positions and velocities, the camera
controller, the clocks and the sensors, as torch tensors with one row per world, and steps all of them at
once: a batch of trials costs one step, not B. The protocol: ``image, prop = worlds.sense()``, the agent
computes the commands, ``worlds.command(cmd, live)``, ``worlds.step(live)``; worlds outside `live` keep
their state.

Every quantity (positions, orientations, t, sensed image, proprioception, projections, visibility,
prop_stale) is bit-identical to B scalar worlds (tests/_world.py) stepped the same way
(tests/test_worlds.py), and a world's numbers do not depend on its batch, its row or the CPU: the arithmetic is
IEEE operations in float64 in a fixed order (each correctly rounded, whatever the SIMD width), and the two
library functions the physics needs are chosen for it:

* the controller's norm is sqrt(a^2 + b^2) (`_norm`, torch's square root: the same in every ATen build and at
  every batch position), not torch.hypot, whose last bit depends on whether a value falls in a whole SIMD
  block (Sleef) or the rest (libm);
* the projection's trig on the CPU is numpy's on the angles (libm's, as camera.trig for numbers), because
  torch's (Sleef) differs from it in the last bit; the rest is camera.optical, written term by term. On
  another device torch's trig keeps it there, within 1e-12 px of the CPU's (tests/test_worlds.py).

On the CPU the ball motion, the controller and the clocks (`_moved`, `_aimed`, `_clocked`) are written once as
functions of the array module, run in numpy on the tensors' memory (`Worlds._physics`), and, where gcc builds
it, in C (worlds.c: the same float64 operations in the same order and torch's square root, MKL's vdSqrt, so
the same bits; `Worlds.compiled`). On a device they run in torch.

The image comes from a renderer (aifpaper.renderer): "torch" (the default, aifpaper.render.render),
"pybullet" (TinyRenderer, one world at a time: the reference) or any callable with the Renderer signature
``fn(pos (n, K, 3), pitch (n,), yaw (n,), radius (K,), color (K, 3), background, cam, out)`` returning
(n, 3, H, W) float32. Worlds whose balls (radius, colour) or background differ are drawn in one call per
group of equal scenes.

B = 1 is the single world: the Gymnasium environment (aifpaper.env), dataset collection (aifpaper.dataset),
`trajectory` and `controller_response` all step a Worlds. tests/_world.py keeps the scalar World, the
plain-Python statement of the same physics, as the oracle this module is tested against.
"""

from __future__ import annotations

import ctypes
import math
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np
import torch

from . import camera as C
from . import motion as motions
from . import numerics, seeds
from . import renderer as renderers
from .plumbing import native
from .world import SceneConfig, Timing

Mask = torch.Tensor | np.ndarray | Sequence[bool] | None
"""Which worlds a command or a step is for: (B,) bool; None: every world."""

CHUNK = 64
"""Stale-proprioception draws taken ahead per world and refill: one host visit per CHUNK steps."""
_TIMING = Timing()


# -- the controller's norm and the projection ------------------------------------------------------------------
def _norm(a, b):
    """|(a, b)| = sqrt(a^2 + b^2) in IEEE products and a sum, and torch's square root (camera.root, the one
    tests/_world.py takes too): on the CPU the same bits in every ATen build, on every CPU and at every batch
    position (torch.hypot is not: Sleef on whole SIMD blocks, libm on the rest). Tensors or numpy arrays (the
    host's physics, `Worlds._physics`). The angles are degrees, far from overflow."""
    return C.root(a * a + b * b)


# -- the physics, on tensors or on numpy arrays (Worlds._physics) ----------------------------------------------
def _aimed(xp, c, lo, hi, pitch, yaw, m, target, direction, moving):
    """World.command for the worlds in m: the clamped target and the unit direction toward it (0 when there)."""
    aim = xp.minimum(xp.maximum(c, lo), hi)  # (pitch, yaw)
    d = aim - xp.stack([pitch, yaw], 1)
    n = _norm(d[:, 0], d[:, 1])[:, None]
    return xp.where(m[:, None], aim, target), xp.where(m[:, None], xp.where(n > 0, d / n, 0.0), direction), moving | m


def _moved(xp, m, pos, vel, dt, lo, hi, moves):
    """World._move_balls for the worlds in m: y and z advance, then bounce off the turning points."""
    new = pos[..., 1:] + vel * dt[:, None, None]  # (B, K, 2): y, z
    over, under = new > hi, new < lo
    go = (m[:, None] & moves)[..., None]
    flip = (over | under) & go
    new = xp.where(flip, 2 * xp.where(over, hi, lo) - new, new)
    return xp.concatenate([pos[..., :1], xp.where(go, new, pos[..., 1:])], -1), xp.where(flip, -vel, vel)


def _ticked(xp, due, moving, target, direction, pitch, yaw, turn, snap_deg):
    """_Controller.tick for the worlds in due: a fixed-speed move toward the target, or the snap onto it."""
    act = due & moving
    tp, ty = target[:, 0], target[:, 1]
    far = _norm(tp - pitch, ty - yaw) > snap_deg
    go, snap = act & far, act & ~far
    pitch = xp.where(go, pitch + turn * direction[:, 0], xp.where(snap, tp, pitch))
    yaw = xp.where(go, yaw + turn * direction[:, 1], xp.where(snap, ty, yaw))
    return pitch, yaw, moving & ~snap


def _clocked(xp, m, clock, t, steps, dt, due_at, cdt, period, *controller, ticks):
    """World.step's clocks for the worlds in m: the controller ticks due (`controller`: _ticked's arguments
    after due) and the sensor refresh; (clock, t, steps, pitch, yaw, moving, refresh mask). On the host
    (numpy) the loop stops at the first tick nobody is due for."""
    clock = xp.where(m, clock + dt, clock)
    moving, target, direction, pitch, yaw, turn, snap_deg = controller
    for _ in range(ticks):
        due = m & (clock >= due_at)
        if xp is np and not due.any():
            break
        pitch, yaw, moving = _ticked(xp, due, moving, target, direction, pitch, yaw, turn, snap_deg)
        clock = xp.where(due, clock - cdt, clock)
    steps = steps + m
    return clock, xp.where(m, t + dt, t), steps, pitch, yaw, moving, m & (steps % period == 0)


# -- worlds.c: _aimed, _moved and _clocked in C on the CPU host ------------------------------------------------
SOURCE = Path(__file__).with_name("worlds.c")
"""The compiled physics' source, shipped in the package."""
FLAGS = ("-O2", "-std=gnu11", "-fPIC", "-shared", "-ffp-contract=off")
"""Its gcc flags: no fused multiply-add and no -ffast-math (the numpy code's roundings)."""


def _declare(lib: ctypes.CDLL) -> None:
    i32, i64, ptr = ctypes.c_int, ctypes.c_int64, ctypes.c_void_p
    lib.aif_worlds_sqrt.argtypes, lib.aif_worlds_sqrt.restype = [ptr], None
    lib.aif_worlds_sqrt(native.torch_symbol("vdSqrt"))  # torch's float64 root on the CPU (camera.root)
    lib.aif_aimed.argtypes = [i64, *[ptr] * 12]  # B, then arrays
    lib.aif_moved.argtypes = [i64, i32, *[ptr] * 9]  # B, K
    lib.aif_clocked.argtypes = [i64, i32, *[ptr] * 22]  # B, ticks
    for fn in (lib.aif_aimed, lib.aif_moved, lib.aif_clocked):
        fn.restype = i32


LIBRARY = native.Library(SOURCE, FLAGS, "the compiled physics' library", numerics.warn_once, _declare)
"""worlds.c's library, built and checked on first use."""


def compiled_unavailable() -> str | None:
    """Why worlds.c cannot run here (no compiler, a failed build), or None where it can. Never raises."""
    return LIBRARY.why()


def _c_aimed(lib, *args):
    B, f64 = len(args[3]), torch.float64
    out = torch.empty(B, 2, dtype=f64), torch.empty(B, 2, dtype=f64), torch.empty(B, dtype=torch.bool)
    ins = [a.contiguous() for a in args]  # held until the call returns
    return lib.aif_aimed(B, *[t.data_ptr() for t in (*ins, *out)]), out


def _c_moved(lib, *args):
    out = torch.empty_like(args[1]), torch.empty_like(args[2])
    ins = [a.contiguous() for a in args]
    return lib.aif_moved(*args[1].shape[:2], *[t.data_ptr() for t in (*ins, *out)]), out


def _c_clocked(lib, *args, ticks):
    m, clock, t, steps, *_, moving, target, direction, pitch, yaw, turn, snap = args
    out = tuple(torch.empty_like(x) for x in (clock, t, steps, pitch, yaw, moving, m))
    ins = [a.contiguous() for a in args]
    return lib.aif_clocked(len(clock), int(ticks), *[t.data_ptr() for t in (*ins, *out)]), out


COMPILED = {_aimed: _c_aimed, _moved: _c_moved, _clocked: _c_clocked}
"""The physics functions worlds.c computes, and how to call it for each."""


def _project(pos: torch.Tensor, pitch: torch.Tensor, yaw: torch.Tensor, cam: C.CameraConfig, host: bool = True):
    """camera.project_unclipped for B worlds: pos (B, K, 3), pitch and yaw (B,) degrees -> (uv (B, K, 2) px,
    in_front (B, K)). On the CPU (host) the trig is numpy's on the angles' memory, libm's as camera.trig gives
    for numbers, so the result is World's bit for bit; elsewhere torch's trig keeps it on the device (within an
    ulp of libm's). The rest is camera.optical and camera.image_plane, in numpy on the host (IEEE float64
    operations and camera.root: torch's bits), in torch ops elsewhere."""
    if host and pos.device.type == "cpu":
        terms = C.trig(pitch.numpy(), yaw.numpy())
        with np.errstate(all="ignore"):
            X, Y, Z = C.optical(pos.numpy() - np.asarray(cam.position), *(t[:, None] for t in terms))
            uv, front = C.image_plane(X, Y, Z, cam)
        return torch.from_numpy(uv), torch.from_numpy(front)
    d = pos - torch.tensor(cam.position, dtype=pos.dtype, device=pos.device)
    return C.image_plane(*C.optical(d, *(t[:, None] for t in C.trig(pitch, yaw))), cam)


class Worlds:
    """B worlds as tensors, stepped together; bit-identical to B scalar worlds (tests/_world.py).

    scenes: one SceneConfig per world, all with the same number K of balls (balls, motions, walls and
    background may differ); cam: the camera of every world (a CameraConfig, or one per world, all equal);
    timings: a Timing, or one per world; seeds: one per world (World's seed: random ball directions, stale
    proprioception), default 0; renderer: "pybullet", "torch" or a Renderer (aifpaper.renderer), default None:
    the scenes' own SceneConfig.renderer (which must agree); device: where
    the state tensors live. host_shortcuts: None (on the CPU) uses the CPU's shortcuts, libm's trig in the projection
    (bit-identical to World) and skipping controller ticks and refreshes that nobody is due for; False runs on
    the CPU exactly the operations another device runs (no host sync per step), for testing that path.

    State (tensors on `device`, one row per world; replaced, never written in place, by command and step):
    pos (B, K, 3) and vel (B, K, 2) world units and units/s, pitch, yaw (B,) degrees, target and direction
    (B, 2) of the controller, moving (B,) bool, clock and t (B,) simulated seconds, steps (B,) int64,
    prop_stale (B,) bool and refreshed (B,) bool (the sensors were refreshed by the last step; all True
    after construction) - float64 but for the flags and steps.
    """

    def __init__(
        self,
        scenes: Sequence[SceneConfig],
        cam: C.CameraConfig | Sequence[C.CameraConfig] = C.DEFAULT,
        timings: Timing | Sequence[Timing] = _TIMING,
        seeds: Sequence[int] | None = None,
        renderer: Callable | str | None = None,
        device: torch.device | str = "cpu",
        host_shortcuts: bool | None = None,
    ):
        scenes = list(scenes)
        B = len(scenes)
        if not B:
            raise ValueError("Worlds: no scenes given")
        for s in scenes:
            if not isinstance(s, SceneConfig):
                raise TypeError(f"Worlds: scenes must be SceneConfig objects, got {type(s).__name__}")
        K = len(scenes[0].balls)
        if any(len(s.balls) != K for s in scenes):
            raise ValueError(
                f"Worlds: every scene needs the same number of balls K, got {[len(s.balls) for s in scenes]}"
            )
        cams = [cam] if isinstance(cam, C.CameraConfig) else list(cam)
        if not cams or not all(isinstance(c, C.CameraConfig) for c in cams) or any(c != cams[0] for c in cams):
            raise ValueError("Worlds: one camera for every world is needed (a CameraConfig, or equal ones)")
        if len(cams) not in (1, B):
            raise ValueError(f"Worlds: {len(cams)} cameras for {B} scenes")
        timings = [timings] * B if isinstance(timings, Timing) else list(timings)
        seeds = [0] * B if seeds is None else list(seeds)
        for name, values in (("timings", timings), ("seeds", seeds)):
            if len(values) != B:
                raise ValueError(f"Worlds: {len(values)} {name} for {B} scenes; valid: one per scene")
        if not all(isinstance(t, Timing) for t in timings):
            raise TypeError("Worlds: timings must be Timing objects")
        if not all(isinstance(s, int | np.integer) and not isinstance(s, bool) for s in seeds):
            raise ValueError(f"Worlds: seeds = {seeds!r} must be integers")
        if renderer is None:
            own = sorted({s.renderer for s in scenes})
            if len(own) != 1:
                raise ValueError(f"Worlds: the scenes name different renderers {own}; give renderer= for all")
            renderer = own[0]
        if not (callable(renderer) or renderer in renderers.RENDERERS):
            raise ValueError(f"Worlds: renderer = {renderer!r}; valid: 'pybullet', 'torch' or a callable")
        self.scenes, self.cam, self.timings, self.seeds = scenes, cams[0], timings, [int(s) for s in seeds]
        self.B, self.K, self.device = B, K, torch.device(device)
        self._cpu = self.device.type == "cpu" and host_shortcuts is not False
        self.compiled = self._cpu and compiled_unavailable() is None
        """Whether worlds.c computes the host's physics (on the CPU with the host shortcuts, where it builds)."""
        f64 = dict(dtype=torch.float64, device=self.device)

        def per(fn: Callable[[Timing], float]) -> torch.Tensor:
            return torch.tensor([fn(t) for t in timings], **f64)

        self._dt = per(lambda t: t.sim_dt_per_step)
        self._cdt = per(lambda t: t.controller_dt)
        self._due = per(lambda t: t.controller_dt - 1e-12)  # World.step's loop threshold
        self._turn = per(lambda t: math.degrees(t.controller_speed * t.controller_dt))  # degrees per tick
        self._snap = per(lambda t: t.snap_deg)
        self._lim = per(lambda t: t.limit_deg)
        self._lim_lo, self._lim_hi = -self._lim[:, None], self._lim[:, None]  # (B, 1): restart copies them
        self._p = per(lambda t: t.stale_prop_p or 0.0)
        self._period = torch.tensor([t.sensor_period_steps for t in timings], device=self.device)
        self._ticks = max(int(t.sim_dt_per_step // t.controller_dt) + 2 for t in timings)  # bound on ticks per step
        self._init_motion()
        self._init_stalls()
        self.pitch, self.yaw = torch.zeros(B, **f64), torch.zeros(B, **f64)
        self.target, self.direction = torch.zeros(B, 2, **f64), torch.zeros(B, 2, **f64)
        self.moving = torch.zeros(B, dtype=torch.bool, device=self.device)
        self.clock, self.t = torch.zeros(B, **f64), torch.zeros(B, **f64)
        self.steps = torch.zeros(B, dtype=torch.int64, device=self.device)
        self.prop_stale = torch.zeros(B, dtype=torch.bool, device=self.device)
        self._owned = not callable(renderer)  # a renderer made here is closed here
        self._fn, self._closed = renderers.get(renderer), False
        self._per_world = bool(getattr(self._fn, "per_world", False))
        self._init_groups()
        H, W = self.cam.height, self.cam.width
        self._image = torch.zeros(B, 3, H, W, dtype=torch.float32, device=self.device)
        self._scratch = torch.zeros_like(self._image)
        self._prop = torch.zeros(B, 2, dtype=torch.float32, device=self.device)
        self._uv = torch.zeros(B, K, 2, **f64)
        self._vis = torch.zeros(B, K, dtype=torch.bool, device=self.device)
        self._all = torch.ones(B, dtype=torch.bool, device=self.device)
        self._refresh(self._all)

    def _init_motion(self):
        """Initial positions, velocities and turning points: each ball's motion (aifpaper.motion) in ball
        order, drawing from the world's generator (the scalar world's reset draws alike)."""
        B, K = self.B, self.K
        pos, vel = np.zeros((B, K, 3)), np.zeros((B, K, 2))
        lo = np.full((B, K, 2), -np.inf)  # (y, z) lower and upper turning points; +-inf: no bounce
        hi = np.full((B, K, 2), np.inf)
        moves = np.zeros((B, K), dtype=bool)
        for w, (scene, seed) in enumerate(zip(self.scenes, self.seeds)):
            rng = np.random.default_rng(seed)
            pos[w] = np.array([b.position for b in scene.balls], dtype=np.float64)
            for i, b in enumerate(scene.balls):
                if b.motion not in motions.MOTIONS:
                    raise ValueError(f"Worlds: ball {b.name!r} has motion {b.motion!r}, which Worlds cannot step; "
                                     f"valid: {', '.join(motions.MOTIONS)}")  # fmt: skip
                start = motions.MOTIONS[b.motion](b, scene, rng)
                vel[w, i], lo[w, i], hi[w, i], moves[w, i] = start.velocity, start.lo, start.hi, start.moves
        tensors = (torch.from_numpy(a).to(self.device) for a in (pos, vel, lo, hi, moves))
        self.pos, self.vel, self._lo, self._hi, self._moves = tensors

    def _init_stalls(self):
        """The stale-proprioception streams (World._stall_rng), CHUNK draws ahead per world that uses one."""
        self._stalls = [seeds.stream(seed, "stalls") for seed in self.seeds]
        self._stalling = [w for w, t in enumerate(self.timings) if (t.stale_prop_p or 0.0) > 0]
        draws = np.zeros((self.B, CHUNK))
        for w in self._stalling:
            draws[w] = self._stalls[w].random(CHUNK)
        self._draws = torch.from_numpy(draws).to(self.device)
        self._drawn = torch.zeros(self.B, dtype=torch.int64, device=self.device)  # draws used per world
        self._base = torch.zeros_like(self._drawn)  # index of self._draws[:, 0] in each stream
        self._calls = 0  # steps since the last refill: each uses at most one draw per world

    def _refill(self):
        """Drop the used draws, draw as many new ones (one host visit per CHUNK steps)."""
        used = (self._drawn - self._base).cpu().numpy()
        draws = self._draws.cpu().numpy().copy()
        for w in self._stalling:
            u = int(used[w])
            draws[w] = np.concatenate([draws[w, u:], self._stalls[w].random(u)])
        self._draws = torch.from_numpy(draws).to(self.device)
        self._base = self._drawn.clone()
        self._calls = 0

    def _init_groups(self):
        """Worlds with equal balls and background, drawn in one renderer call each."""
        groups: dict[tuple, list[int]] = {}
        for w, s in enumerate(self.scenes):
            key = tuple(b.radius for b in s.balls), tuple(b.color for b in s.balls), s.background
            groups.setdefault(key, []).append(w)
        self._groups = []
        for (radius, color, background), idx in groups.items():
            self._groups.append(
                (
                    None if len(idx) == self.B else torch.tensor(idx, device=self.device),
                    torch.tensor(radius, dtype=torch.float64, device=self.device),
                    torch.tensor(color, dtype=torch.float32, device=self.device),
                    float(background),
                )
            )

    # -- state ------------------------------------------------------------------------------------------------
    def __len__(self) -> int:
        return self.B

    def restart(self, rows: Sequence[int], scenes: Sequence[SceneConfig], timings: Sequence[Timing],
                seeds: Sequence[int]) -> None:  # fmt: skip
        """Replace the worlds at `rows` by new ones (scenes, timings and seeds, one per row, K balls each), as
        a Worlds built from them: the state of every other world, and the renderer, stay as they are. (The
        vector environment's per-episode reset.)"""
        rows = [int(r) for r in rows]
        if len(set(rows)) != len(rows) or not all(0 <= r < self.B for r in rows):
            raise ValueError(f"Worlds.restart: rows = {rows} must be distinct indices in [0, {self.B})")
        new = Worlds(scenes, self.cam, list(timings), list(seeds), self._fn, self.device,
                     None if self._cpu else False)  # fmt: skip
        if new.K != self.K or new.B != len(rows):
            raise ValueError(f"Worlds.restart: {new.B} worlds of K = {new.K} for {len(rows)} rows of K = {self.K}")
        idx = torch.tensor(rows, device=self.device)
        for name, value in vars(new).items():
            mine = getattr(self, name)
            if isinstance(value, torch.Tensor) and value.dim() and len(value) == new.B and len(mine) == self.B:
                mine = mine.clone()
                mine[idx] = value
                setattr(self, name, mine)
        for r, scene, timing, seed, stream in zip(rows, new.scenes, new.timings, new.seeds, new._stalls):
            self.scenes[r], self.timings[r], self.seeds[r], self._stalls[r] = scene, timing, seed, stream
        self._stalling = [w for w, t in enumerate(self.timings) if (t.stale_prop_p or 0.0) > 0]
        self._ticks = max(self._ticks, new._ticks)
        self._init_groups()

    def _mask(self, live: Mask) -> torch.Tensor:
        """live (B,) bool (tensor, array or sequence) on the device; None: every world."""
        if live is None:
            return self._all
        m = torch.as_tensor(live, device=self.device)
        if m.dtype != torch.bool or tuple(m.shape) != (self.B,):
            raise ValueError(f"live must be a bool mask of shape ({self.B},), got {m.dtype} {tuple(m.shape)}")
        return m

    def orientation(self) -> torch.Tensor:
        """True camera (pitch, yaw) per world, (B, 2) float64 degrees."""
        return torch.stack([self.pitch, self.yaw], dim=1)

    def command(self, cmd: torch.Tensor | np.ndarray | Sequence, live: Mask = None):
        """Set the controllers' targets: cmd (B, 2) (pitch, yaw) degrees, for the worlds in `live` (B,) bool
        (None: all); World.command's arithmetic. Non-finite commands of live worlds are a ValueError (checked
        on the CPU only: elsewhere it would wait for the device)."""
        m = self._mask(live)
        c = torch.as_tensor(cmd).to(dtype=torch.float64, device=self.device)
        if tuple(c.shape) != (self.B, 2):
            raise ValueError(f"cmd must have shape ({self.B}, 2) (pitch, yaw degrees), got {tuple(c.shape)}")
        if self._cpu and not bool(torch.isfinite(c).all()) and not bool(torch.isfinite(c[m]).all()):
            bad = torch.nonzero(m & ~torch.isfinite(c).all(dim=1)).flatten().tolist()
            raise ValueError(f"orientation commands of worlds {bad} must be finite (degrees): {c[bad].tolist()}")
        self.target, self.direction, self.moving = self._physics(
            _aimed, c, self._lim_lo, self._lim_hi, self.pitch, self.yaw, m, self.target, self.direction, self.moving
        )

    # -- time -------------------------------------------------------------------------------------------------
    def step(self, live: Mask = None, due: bool = True):
        """Advance the worlds in `live` (B,) bool (None: all) by one agent step, as World.step: ball motion,
        the controller ticks due in sim_dt_per_step seconds, t and steps, a sensor refresh every period.

        due: False where the caller knows that no world in `live` is due for a sensor refresh in this step (the
        trial loop: every live world has been live at every step so far, so its step count is the loop's); the
        refresh's render and projection are then skipped without asking the device. A wrong False leaves a due
        world's sensors unrefreshed."""
        if self._closed:
            raise RuntimeError("Worlds.step after close()")
        m = self._mask(live)
        self._calls += 1
        self._move(m)
        clocks = (m, self.clock, self.t, self.steps, self._dt, self._due, self._cdt, self._period)
        controller = (self.moving, self.target, self.direction, self.pitch, self.yaw, self._turn, self._snap)
        out = self._physics(_clocked, *clocks, *controller, ticks=self._ticks)
        self.clock, self.t, self.steps, self.pitch, self.yaw, self.moving, refresh = out
        if due:
            self._refresh(refresh)
        else:
            self.refreshed = refresh  # all False, as the caller knows
        if self._calls == CHUNK:  # at the end of a step, where the trial loop flushes its log (trial.FLUSH)
            self._refill()

    def _physics(self, fn, *arrays: torch.Tensor, **options):
        """fn(xp, *arrays, **options), a tuple of arrays: on the CPU with the host shortcuts in numpy on the
        tensors' memory (float64 IEEE operations, torch's bits, in a fraction of torch's time per call on a few
        numbers; _norm keeps torch's root), or where built by worlds.c (COMPILED: the same bits), returned as
        tensors; else in torch."""
        if not self._cpu:
            return fn(torch, *arrays, **options)
        if self.compiled and fn in COMPILED:
            rc, out = COMPILED[fn](LIBRARY.get(), *arrays, **options)
            if rc:
                raise RuntimeError(f"worlds.c refused {fn.__name__}")
            return out
        with np.errstate(all="ignore"):  # NaN and inf as torch gives them, unwarned
            out = fn(np, *(a.numpy() for a in arrays), **options)
        return tuple(torch.from_numpy(o) for o in out)

    def _move(self, m: torch.Tensor):
        """World._move_balls for the worlds in m (_moved)."""
        self.pos, self.vel = self._physics(_moved, m, self.pos, self.vel, self._dt, self._lo, self._hi, self._moves)

    def _tick(self, due: torch.Tensor):
        """_Controller.tick for the worlds in due (_ticked)."""
        args = (due, self.moving, self.target, self.direction, self.pitch, self.yaw, self._turn, self._snap)
        self.pitch, self.yaw, self.moving = self._physics(_ticked, *args)

    # -- sensing ----------------------------------------------------------------------------------------------
    def _refresh(self, r: torch.Tensor):
        """World._refresh_sensors for the worlds in r: image, proprioception (maybe stale), projections."""
        self.refreshed = r
        if self._cpu and not bool(r.any()):
            return  # nothing to refresh (a free test on the CPU; elsewhere every step does the work)
        draw = r & (self.steps > 0) & (self._p > 0)
        value = self._draws.gather(1, (self._drawn - self._base)[:, None])[:, 0]
        stale = draw & (value < self._p)
        self._drawn = self._drawn + draw
        self._image = self._render(r)
        self._prop = torch.where((r & ~stale)[:, None], self.orientation().to(torch.float32), self._prop)
        self.prop_stale = torch.where(r, stale, self.prop_stale)
        uv, front = _project(self.pos, self.pitch, self.yaw, self.cam, self._cpu)
        self._uv = torch.where(r[:, None, None], C.clip(uv, self.cam), self._uv)
        self._vis = torch.where(r[:, None], front & C.inside(uv, self.cam), self._vis)

    def _render(self, r: torch.Tensor) -> torch.Tensor:
        """Images (B, 3, H, W) float32: new ones for the worlds in r, the last ones for the others."""
        if self._cpu and bool(r.all()):  # every world refreshes (the common case): nothing of the old to keep
            image = torch.empty_like(self._image)
            self._draw(image)
            return image
        self._draw(self._scratch, r if self._per_world and self._cpu else None)
        return torch.where(r[:, None, None, None], self._scratch, self._image)

    def _draw(self, out: torch.Tensor, only: torch.Tensor | None = None) -> None:
        """The images of the state now into out (B, 3, H, W), a renderer call per group of equal scenes; `only`
        (B,) bool: draw just those worlds (a renderer that draws world by world, on the CPU)."""
        for idx, radius, color, background in self._groups:
            if only is not None:
                keep = only if idx is None else only[idx]
                idx = torch.nonzero(keep).flatten() if idx is None else idx[keep]
                if not len(idx):
                    continue
            if idx is None:
                self._fn(self.pos, self.pitch, self.yaw, radius, color, background, self.cam, out)
            else:
                out[idx] = self._fn(self.pos[idx], self.pitch[idx], self.yaw[idx], radius, color, background, self.cam,
                                    None)  # fmt: skip

    def render(self) -> torch.Tensor:
        """The camera images of the state now, (B, 3, H, W) float32 in [0, 1] (not the sensed ones: those
        change only at a sensor refresh, `sense`)."""
        image = torch.empty_like(self._image)
        self._draw(image)
        return image

    def place(self, pos: torch.Tensor | np.ndarray | None = None, orientation: torch.Tensor | np.ndarray | None = None):
        """Teleport: balls to pos (B, K, 3) world units and the camera to orientation (B, 2) (pitch, yaw)
        degrees, clamped to the limits, with the controller at rest there. Sensors are not refreshed (render,
        projections and visible read the new state). Used by dataset collection; the walls are not checked."""
        f64 = dict(dtype=torch.float64, device=self.device)
        if pos is not None:
            p = torch.as_tensor(pos).to(**f64)
            if tuple(p.shape) != (self.B, self.K, 3) or not bool(torch.isfinite(p).all()):
                raise ValueError(f"Worlds.place: pos must be finite of shape ({self.B}, {self.K}, 3), got "
                                 f"{tuple(p.shape)}")  # fmt: skip
            self.pos = p.clone()
        if orientation is not None:
            o = torch.as_tensor(orientation).to(**f64)
            if tuple(o.shape) != (self.B, 2) or not bool(torch.isfinite(o).all()):
                raise ValueError(f"Worlds.place: orientation must be finite (pitch, yaw) degrees of shape "
                                 f"({self.B}, 2), got {tuple(o.shape)}")  # fmt: skip
            o = torch.minimum(torch.maximum(o, self._lim_lo), self._lim_hi)
            self.pitch, self.yaw = o[:, 0].clone(), o[:, 1].clone()
            self.target, self.direction = o.clone(), torch.zeros_like(o)
            self.moving = torch.zeros_like(self.moving)

    def sense(self) -> tuple[torch.Tensor, torch.Tensor]:
        """(image (B, 3, H, W) float32, proprioception (B, 2) float32 degrees) as last refreshed; `refreshed`
        (B,) bool says which worlds refreshed them in the last step. A refresh replaces the tensors, it never
        writes into the ones returned before."""
        return self._image, self._prop

    def sensed_projections(self) -> torch.Tensor:
        """True projections (B, K, 2) px, clipped, at each world's last sensor refresh."""
        return self._uv

    def visible_sensed(self) -> torch.Tensor:
        """(B, K) bool visibility flags at each world's last sensor refresh."""
        return self._vis

    def projections(self) -> torch.Tensor:
        """True pixel coordinates (B, K, 2) of the ball centres now, clipped (World.projections)."""
        return C.clip(_project(self.pos, self.pitch, self.yaw, self.cam, self._cpu)[0], self.cam)

    def visible(self) -> torch.Tensor:
        """(B, K) bool: ball centre in front of the camera and inside the image now (World.visible)."""
        uv, front = _project(self.pos, self.pitch, self.yaw, self.cam, self._cpu)
        return front & C.inside(uv, self.cam)

    def close(self):
        """Close the renderer this Worlds made (a pybullet renderer's connections); a given one is the caller's."""
        if self._owned and hasattr(self._fn, "close"):
            self._fn.close()
        self._closed = True

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def _blank(pos, pitch, yaw, radius, color, background, cam, out):
    """A Renderer that draws nothing (for the functions below, which read no image)."""
    return torch.zeros(len(pos), 3, cam.height, cam.width) if out is None else out


def controller_response(pitch: float, yaw: float, ticks: int = 40, timing: Timing = _TIMING) -> dict:
    """Step response of the camera controller from (0, 0) to a (pitch, yaw) command in degrees.

    Returns arrays t (s, one entry per controller tick), pitch and yaw (degrees), and the command (clamped)."""
    from .world import Ball

    w = Worlds([SceneConfig((Ball("red", (4.0, 0.0, 1.0)),))], timings=timing, renderer=_blank)
    w.command(torch.tensor([[float(pitch), float(yaw)]], dtype=torch.float64))
    out = {"t": [0.0], "pitch": [0.0], "yaw": [0.0]}
    for i in range(1, ticks + 1):
        w._tick(w._all)
        out["t"].append(i * timing.controller_dt)
        out["pitch"].append(float(w.pitch[0]))
        out["yaw"].append(float(w.yaw[0]))
    target = w.target[0].tolist()
    return {k: np.asarray(v) for k, v in out.items()} | {"command": (target[0], target[1])}


def trajectory(scene: SceneConfig, steps: int, timing: Timing = _TIMING, seed: int = 0) -> dict:
    """Ball positions over `steps` agent steps: t (steps,) in s and positions (steps, K, 3) world units."""
    with Worlds([scene], timings=timing, seeds=[seed], renderer=_blank) as w:
        t, pos = [], []
        for _ in range(steps):
            w.step()
            t.append(float(w.t[0]))
            pos.append(w.pos[0].numpy().copy())
    return {"t": np.asarray(t), "positions": np.asarray(pos), "names": scene.names}
