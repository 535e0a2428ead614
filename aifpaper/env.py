"""The thesis world as a Gymnasium environment (aifpaper/Camera-v0), and the active inference agent as a policy.

`CameraEnv` is the world of one trial: a preset (or any TrialSpec) gives the scene, the episode length, the
needs signal, the camera, the timing and its condition's sensing (stale proprioception). It steps a Worlds of
one (aifpaper.worlds) exactly as `run_trials` steps its batch (aifpaper/trial.py): an observation is what the
sensors last refreshed (image, proprioception) and this step's needs; an action is a command offset relative
to the sensed orientation, sent to the camera controller; then the world advances one agent step. So any agent
that maps observations to actions can stand where the thesis agent stands, and `AIFPolicy`, the thesis agent
as such a policy, gives the same log as `run_trials` for the same preset and seed, to the last bit.

Spaces (K balls, H x W image, channel-last throughout):

    observation  Dict(image: uint8 (H, W, 3), proprioception: float32 (2,) deg [pitch, yaw],
                      needs: float32 (K,) in [0, 1])
    action       float32 (2,) in [-1, 1]: the command is sensed orientation + offset, offset = bound x action
                 (deg, float32; bound = action_bound(params), 0.817 deg at the defaults: the agent's own
                 largest offset dt (a + noise), |a| <= a_max, noise within 6 sd)
    reward       minus the distance (px) of the attended ball (argmax of the needs) from the image centre,
                 at the sensor refresh of the new observation (the `true_u_<k>` columns of a log)
    episode      truncated after `length` actions; terminated earlier only with hold_steps=N (below)

Layout: the observed image, render() and info["frame"] are all (H, W, 3), rows top to bottom, channels R, G, B
(Gymnasium's rgb_array convention; torch code transposes, as AIFPolicy does). image_size=S observes and
renders an S x S image instead, upsampled from the camera's by nearest neighbour (pixel repetition: 64 gives
each pixel as a 2 x 2 block), for stable-baselines3's NatureCNN (CnnPolicy / MultiInputPolicy need 36 x 36 or
more): `gymnasium.make("aifpaper/Camera-v0", image_size=64)`; info["frame"] stays the camera's own.

Action scaling: step computes bound x action in float64 and rounds it to float32, so the float64 action
`to_action(d, bound)` of any float32 offset d gives exactly d back: the thesis agent and the baselines of
aifpaper.policies return such float64 actions (a float64 array in [-1, 1] is a valid action; the space's
dtype is float32, as stable-baselines3 recommends). `CameraEnv.offset(action)` is the offset (deg) an
action commands.

Termination: hold_steps=None (the default) runs the thesis trial, never terminated, so a log matches
run_trials. hold_steps=N terminates the episode at the first step whose observation completes N consecutive
observations (the reset's included) with the attended ball within metrics.REACH_PX (1.5 px, the author's
reach threshold) of the image centre (info["distance_px"]); for trials whose needs shift, that may be
before a shift. Registered with max_episode_steps=MAX_EPISODE_STEPS, the longest preset's length, so
gymnasium.make's TimeLimit never cuts a preset's trial; for a longer `length`, pass max_episode_steps too.

info: "frame" (the float32 image the world rendered, [0, 1], (H, W, 3)), "projections" (K, 2) px and
"visible" (K,) at the last refresh, "prop_stale" (that refresh kept the previous proprioception), "step"
(1-based number of the step this observation is for), "t" (s), "seed" (the episode's), "attended",
"distance_px", "held" (consecutive observations with the attended ball within REACH_PX).

uint8 and back: the world renders flat colours, and every colour of aifpaper.colors and the default
background (0.8 = 204 / 255) is a multiple of 1/255, so image / 255 in float32 gives the rendered frame
bit for bit. A scene with other colours loses up to 1/510 per channel in the observation;
`AIFPolicy(image="info")` reads the exact frame from info instead.

Seeds: reset(seed=s) runs the trial with seed s (ball motion, stale proprioception, and the agent's noise
in AIFPolicy). reset() without a seed continues: the first episode of an environment uses the preset's own
seed, later ones draw their seeds from the environment's generator, so a sequence of resets is
deterministic too.

Processes: reset, step and render run torch at one thread and then give the caller back its thread count,
so the environment in a worker forked after the parent ran torch (gymnasium.make_vec(...,
vectorization_mode="async"), AsyncVectorEnv's default "fork" on Linux) does not deadlock in OpenMP, and the
caller's own torch keeps its threads. make_vector(..., asynchronous=True) starts its workers with "spawn".
Importing this module registers the id and adds this module to multiprocessing's forkserver preload, so the
workers of stable-baselines3's SubprocVecEnv (forkserver by default on Linux) know "aifpaper/Camera-v0"
without importing aifpaper. Gymnasium 1.x loads no plugins: a process that imports neither aifpaper nor
stable-baselines3's forkserver workers of one that did (a "spawn" worker, say) names the id with its
module, "aifpaper.env:aifpaper/Camera-v0", which gymnasium.make imports first.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import multiprocessing

import gymnasium as gym
import numpy as np
import pandas as pd
import torch
from gymnasium import spaces
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode
from gymnasium.vector.utils import batch_space

from . import condition as conditions
from . import intentions
from .agent import Agent, AgentParams
from .logs import frame, from_agent, step_rows
from .metrics import REACH_PX
from .plumbing.checks import integer
from .trial import SEED_END, TrialSpec, one_torch_thread, presets
from .vae.model import numerics_of
from .worlds import Worlds

ENV_ID = "aifpaper/Camera-v0"
"""The registered id: gymnasium.make("aifpaper/Camera-v0", preset=...) once aifpaper.env is imported (and in
the forkserver workers of a process that imported it; module docstring, Processes)."""
MAX_EPISODE_STEPS = max(spec.length for spec in presets.values())
"""The registered max_episode_steps: the longest preset's length (600 steps), so that gymnasium.make's TimeLimit
never ends a preset's trial before the environment itself does."""
NOISE_SD = 6.0
"""Action noise standard deviations inside the action bound: the agent's offset exceeds it with probability
2e-9 per axis and step, and only while |a| sits at a_max."""


DEFAULT_PARAMS = AgentParams()


def action_bound(params: AgentParams = DEFAULT_PARAMS) -> float:
    """Largest |offset| per axis, degrees, the offset of action +-1: dt (a_max + 6 sqrt(noise_var)) (0.817 deg at
    the AgentParams defaults), the agent's own command offset dt (a + n) with |a| <= a_max and the noise n
    within 6 sd."""
    return float(np.float32(params.dt * (params.a_max + NOISE_SD * math.sqrt(params.noise_var))))


def to_offset(action, bound: float) -> np.ndarray:
    """The float32 offset (deg) that an action in [-1, 1] commands: bound x action in float64, rounded once."""
    return (np.asarray(action, dtype=np.float64) * float(bound)).astype(np.float32)


def to_action(offset, bound: float) -> np.ndarray:
    """The float64 action whose offset (to_offset) is exactly the float32 `offset` (deg, |offset| <= bound):
    offset / bound in float64 is within 2 float64 ulps of the exact quotient, and so bound x it rounds back
    to offset in float32."""
    return np.asarray(offset, dtype=np.float32).astype(np.float64) / float(bound)


def _trial(preset: str | TrialSpec, overrides: dict) -> TrialSpec:
    if isinstance(preset, str):
        spec = presets[preset]
    elif isinstance(preset, TrialSpec):
        spec = preset
    else:
        raise TypeError(f"preset must be a preset name or a TrialSpec, got {type(preset).__name__}")
    valid = [f.name for f in dataclasses.fields(TrialSpec)]
    unknown = sorted(set(overrides) - set(valid))
    if unknown:
        raise ValueError(f"CameraEnv: {', '.join(unknown)} is not a TrialSpec field; valid: {', '.join(valid)}")
    return dataclasses.replace(spec, **overrides) if overrides else spec


def _positive(name: str, value) -> int | None:
    """None, or `value` checked as an integer >= 1 (plumbing.checks.integer) and made a plain int."""
    if value is None:
        return None
    integer("CameraEnv", name, value, lo=1)
    return int(value)


class CameraEnv(gym.Env):
    """One trial's world as a Gymnasium environment (module docstring). CameraEnv("three_focus_green"),
    CameraEnv(spec), or a preset with TrialSpec fields replaced: CameraEnv("focus_moving", length=100).

    hold_steps: None (the thesis trial, never terminated) or N: terminate once the attended ball has been
    within metrics.REACH_PX of the centre for N consecutive observations. image_size: None (the camera's
    H x W) or S: observe and render S x S, upsampled by nearest neighbour (64 for stable-baselines3's CNNs)."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 12}

    def __init__(self, preset: str | TrialSpec = "focus_static_visible_red", render_mode: str | None = None,
                 hold_steps: int | None = None, image_size: int | None = None, **overrides):  # fmt: skip
        self.trial = _trial(preset, overrides)
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"CameraEnv.render_mode = {render_mode!r} is not one of [None, 'rgb_array']")
        self.render_mode = render_mode
        self.hold_steps = _positive("hold_steps", hold_steps)
        self.image_size = _positive("image_size", image_size)
        self.K = len(self.trial.scene.balls)
        cam, lim = self.trial.cam, self.trial.timing.limit_deg
        size = (cam.height, cam.width) if self.image_size is None else (self.image_size, self.image_size)
        self._rows, self._cols = ((np.arange(n) * m) // n for n, m in zip(size, (cam.height, cam.width)))
        self.bound = action_bound(self.trial.params)
        """Largest |offset| per axis, degrees: the offset of action +-1 (action_bound of the trial's
        AgentParams)."""
        self.observation_space = spaces.Dict(
            {
                "image": spaces.Box(0, 255, (*size, 3), np.uint8),
                "proprioception": spaces.Box(-lim, lim, (2,), np.float32),
                "needs": spaces.Box(0.0, 1.0, (self.K,), np.float32),
            }
        )
        self.action_space = spaces.Box(-1.0, 1.0, (2,), np.float32)
        self.episode: TrialSpec | None = None
        """The trial of the current episode: the preset with the episode's seed, its sensing resolved."""
        self._world: Worlds | None = None  # a batch of one
        self._step = 0
        self._held = 0

    # -- the Gymnasium API ----------------------------------------------------------------------------------
    @one_torch_thread  # module docstring, Processes
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        if options:
            raise ValueError(f"CameraEnv.reset: options = {options!r} are not supported; valid: None or {{}}")
        if seed is None and self.episode is None and self._np_random is None:
            seed = self.trial.seed  # the first episode is the preset's own trial
        super().reset(seed=seed)
        if seed is None:
            seed = int(self.np_random.integers(SEED_END))
        self.episode = conditions.resolve(dataclasses.replace(self.trial, seed=seed))
        if self._world is not None:
            self._world.close()
        e = self.episode
        self._world = Worlds([e.scene], e.cam, e.timing, seeds=[e.seed])
        self._step, self._held = 1, 0
        return self._observe()

    @one_torch_thread
    def step(self, action):
        if self._world is None:
            raise RuntimeError("CameraEnv.step called before reset()")
        if self._step > self.episode.length:
            raise RuntimeError(f"CameraEnv: the episode ended after {self.episode.length} steps; call reset()")
        offset = self.offset(action)
        _, prop = self._world.sense()
        cmd = prop[0].numpy() + offset  # float32, as the agent's own s_p + dt (a + n)
        self._world.command(torch.from_numpy(cmd.astype(np.float64))[None])
        self._world.step()
        self._step += 1
        obs, info = self._observe()
        terminated = self.hold_steps is not None and self._held >= self.hold_steps
        return obs, -info["distance_px"], terminated, self._step > self.episode.length, info

    @one_torch_thread
    def render(self):
        """The world now, uint8 in the observation's layout and size: (H, W, 3), or (S, S, 3) with image_size."""
        if self.render_mode == "rgb_array" and self._world is not None:
            return self._image(self._world.render()[0].numpy())
        return None

    def close(self):
        if self._world is not None:
            self._world.close()
            self._world = None

    def offset(self, action) -> np.ndarray:
        """The float32 offset (pitch, yaw) in degrees that `action` commands (to_offset: bound x action). Raises
        ValueError for anything but two finite numbers in [-1, 1]."""
        a = np.asarray(action)
        ok = a.shape == (2,) and (np.issubdtype(a.dtype, np.floating) or np.issubdtype(a.dtype, np.integer))
        if not ok or not np.all(np.isfinite(a)) or np.any(np.abs(a.astype(np.float64)) > 1):
            raise ValueError(
                f"CameraEnv.action = {np.asarray(action).tolist()!r} is outside the valid range: two finite "
                f"numbers (pitch, yaw) in [-1, 1], offsets of at most {self.bound:.6g} deg each"
            )
        return to_offset(a, self.bound)

    # -- inside -------------------------------------------------------------------------------------------
    def _image(self, frame: np.ndarray) -> np.ndarray:
        """The world's float (3, H, W) frame as the observed uint8 image: channel-last, upsampled if asked."""
        return _to_uint8(frame).transpose(1, 2, 0)[self._rows[:, None], self._cols[None, :]]

    def _observe(self) -> tuple[dict, dict]:
        obs, info = self._observe_row(self._world, 0, self.episode, self._step, self._held)
        self._held = info["held"]
        return obs, info

    def _observe_row(self, w: Worlds, b: int, e: TrialSpec, step: int, held: int) -> tuple[dict, dict]:
        """The observation and info of world b of w, the episode e at its step `step`, `held` observations
        within REACH_PX before this one."""
        image, prop = (x[b].numpy() for x in w.sense())
        truth = w.sensed_projections()[b].numpy()
        needs = np.asarray(e.needs(step, truth), dtype=np.float32)
        att = int(np.argmax(needs))
        c = np.array([e.cam.width / 2, e.cam.height / 2])
        distance = float(np.linalg.norm(truth[att] - c))
        held = held + 1 if distance <= REACH_PX else 0
        obs = {"image": self._image(image), "proprioception": prop.copy(), "needs": needs.copy()}
        info = {
            "frame": image.transpose(1, 2, 0).copy(), "projections": truth.copy(),
            "visible": w.visible_sensed()[b].numpy().copy(), "prop_stale": bool(w.prop_stale[b]), "step": step,
            "t": step * e.timing.sim_dt_per_step, "seed": e.seed, "attended": att, "distance_px": distance,
            "held": held,
        }  # fmt: skip
        return obs, info


def _to_uint8(image: np.ndarray) -> np.ndarray:
    return np.round(image * 255).astype(np.uint8)


class CameraVectorEnv(gym.vector.VectorEnv):
    """n CameraEnvs of one trial as one native vector environment: a Worlds of n stepped in one batch.

    It behaves exactly as gymnasium.vector.SyncVectorEnv over n CameraEnv(preset, **overrides) (tests/test_env.py
    compares them bit for bit): the same spaces, observations, rewards, flags and infos (with their "_key"
    masks), next-step autoreset (the step after a sub-environment's episode ends resets it, reward 0), and
    the same seeds: reset(seed=s) seeds the sub-environments s, s + 1, ..., s + n - 1, a list seeds each, and
    None continues each sub-environment's own sequence (CameraEnv's reset). The worlds of the other
    sub-environments go on stepping while one restarts (Worlds.restart)."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 12, "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(self, preset: str | TrialSpec = "focus_static_visible_red", n: int = 4,
                 render_mode: str | None = None, hold_steps: int | None = None, image_size: int | None = None,
                 **overrides):  # fmt: skip
        self.env = CameraEnv(preset, render_mode, hold_steps, image_size, **overrides)  # spaces and helpers only
        self.num_envs = _positive("n", n)
        self.trial, self.render_mode = self.env.trial, render_mode
        self.single_observation_space, self.single_action_space = self.env.observation_space, self.env.action_space
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.episodes: list[TrialSpec | None] = [None] * self.num_envs
        """Each sub-environment's current trial (CameraEnv.episode)."""
        self._rngs: list[np.random.Generator | None] = [None] * self.num_envs  # CameraEnv's np_random, each
        self._world: Worlds | None = None
        self._steps = np.zeros(self.num_envs, dtype=np.int64)
        self._held = np.zeros(self.num_envs, dtype=np.int64)
        self._autoreset = np.zeros(self.num_envs, dtype=bool)

    def _episode(self, i: int, seed: int | None) -> TrialSpec:
        """Sub-environment i's next trial: CameraEnv.reset's seed rule (the first episode is the preset's)."""
        if seed is None and self.episodes[i] is None and self._rngs[i] is None:
            seed = self.trial.seed
        if seed is not None:
            self._rngs[i], _ = seeding.np_random(seed)
        else:
            seed = int(self._rngs[i].integers(SEED_END))
        self.episodes[i] = conditions.resolve(dataclasses.replace(self.trial, seed=seed))
        return self.episodes[i]

    @one_torch_thread
    def reset(self, *, seed: int | list[int | None] | None = None, options: dict | None = None):
        if options:
            raise ValueError(f"CameraVectorEnv.reset: options = {options!r} are not supported; valid: None or {{}}")
        n = self.num_envs
        seeds = [None] * n if seed is None else [seed + i for i in range(n)] if isinstance(seed, int) else list(seed)
        if len(seeds) != n:
            raise ValueError(f"CameraVectorEnv.reset: {len(seeds)} seeds for {n} sub-environments")
        eps = [self._episode(i, s) for i, s in enumerate(seeds)]
        if self._world is not None:
            self._world.close()
        self._world = Worlds([e.scene for e in eps], eps[0].cam, [e.timing for e in eps], seeds=[e.seed for e in eps])
        self._steps[:], self._held[:], self._autoreset[:] = 1, 0, False
        obs, infos = [], {}
        for i in range(n):
            o, info = self._observe(i)
            obs.append(o)
            infos = self._add_info(infos, info, i)
        return self._stack(obs), infos

    @one_torch_thread
    def step(self, actions):
        if self._world is None:
            raise RuntimeError("CameraVectorEnv.step called before reset()")
        n, w = self.num_envs, self._world
        actions = np.asarray(actions)
        if actions.shape[:1] != (n,):
            raise ValueError(f"CameraVectorEnv.step: actions of shape {actions.shape}: expected ({n}, 2)")
        again = np.flatnonzero(self._autoreset)
        live = ~self._autoreset
        _, prop = w.sense()
        cmd = prop.numpy().copy()
        for i in np.flatnonzero(live):
            cmd[i] = cmd[i] + self.env.offset(actions[i])  # float32, as CameraEnv.step
        w.command(torch.from_numpy(cmd.astype(np.float64)), torch.from_numpy(live))
        w.step(torch.from_numpy(live))
        if len(again):
            eps = [self._episode(int(i), None) for i in again]
            w.restart(again, [e.scene for e in eps], [e.timing for e in eps], [e.seed for e in eps])
            self._steps[again], self._held[again] = 0, 0  # 1 below
        self._steps += 1
        obs, infos = [], {}
        rewards, terminated, truncated = np.zeros(n), np.zeros(n, dtype=bool), np.zeros(n, dtype=bool)
        for i in range(n):
            o, info = self._observe(i)
            obs.append(o)
            infos = self._add_info(infos, info, i)
            if live[i]:
                rewards[i] = -info["distance_px"]
                terminated[i] = self.env.hold_steps is not None and self._held[i] >= self.env.hold_steps
                truncated[i] = self._steps[i] > self.episodes[i].length
        self._autoreset = terminated | truncated
        return self._stack(obs), rewards, terminated, truncated, infos

    def _observe(self, i: int) -> tuple[dict, dict]:
        o, info = self.env._observe_row(self._world, i, self.episodes[i], int(self._steps[i]), int(self._held[i]))
        self._held[i] = info["held"]
        return o, info

    def _stack(self, obs: list[dict]) -> dict:
        return {k: np.stack([o[k] for o in obs]) for k in self.single_observation_space}

    @one_torch_thread
    def render(self) -> tuple[np.ndarray, ...] | None:
        """Each sub-environment's world now, as CameraEnv.render (a tuple, as SyncVectorEnv's)."""
        if self.render_mode == "rgb_array" and self._world is not None:
            return tuple(self.env._image(x.numpy()) for x in self._world.render())
        return None

    def get_attr(self, name: str) -> tuple:
        """The attribute of every sub-environment: "episode" per sub-environment, any other CameraEnv
        attribute (trial, bound, K, hold_steps, ...) shared by all."""
        if name == "episode":
            return tuple(self.episodes)
        return (getattr(self.env, name),) * self.num_envs

    def close_extras(self, **kwargs) -> None:
        if self._world is not None:
            self._world.close()
            self._world = None


def make_vector(preset: str | TrialSpec = "focus_static_visible_red", n: int = 4, asynchronous: bool = False,
                **overrides):  # fmt: skip
    """n CameraEnvs of one trial stepped together: a CameraVectorEnv (one Worlds of n in this process), or with
    asynchronous=True a gymnasium AsyncVectorEnv of n worker processes started with "spawn" (none inherits the
    parent's torch or pybullet); reset(seed=s) seeds them s, s + 1, ..., s + n - 1. AIFPolicy drives all n
    with one batched agent. overrides: TrialSpec fields, and CameraEnv's hold_steps and image_size."""
    if asynchronous:
        fns = [functools.partial(CameraEnv, preset, **overrides) for _ in range(n)]
        return gym.vector.AsyncVectorEnv(fns, context="spawn")
    return CameraVectorEnv(preset, n, **overrides)


def _register() -> None:
    """The id in gymnasium's registry, and this module in the forkserver's preload (module docstring)."""
    if ENV_ID not in gym.registry:
        gym.register(id=ENV_ID, entry_point="aifpaper.env:CameraEnv", max_episode_steps=MAX_EPISODE_STEPS)
    try:
        from multiprocessing import forkserver
    except ImportError:  # a platform without one
        return
    preload = getattr(getattr(forkserver, "_forkserver", None), "_preload_modules", None)
    if isinstance(preload, list) and __name__ not in preload:  # a running forkserver keeps what it loaded
        multiprocessing.set_forkserver_preload([*preload, __name__])


_register()


# -- the thesis agent as a policy ---------------------------------------------------------------------------
class AIFPolicy:
    """The active inference agent (aifpaper.agent.Agent, thesis Algorithm 1) as a policy of CameraEnv.

        env = CameraEnv("focus_static_visible_red"); policy = AIFPolicy(env)
        obs, info = env.reset(seed=0)
        while True:
            obs, reward, terminated, truncated, info = env.step(policy(obs, info))
            if terminated or truncated:
                break
        policy.log()  # == run_trials([replace(spec, seed=0)])[0], attrs included

    It reads the observation (and from info the step number, the seed and, for the log only, the true
    projections, visibility and stale flags); an observation of step 1 starts a new episode. With a vector
    environment (make_vector) it steps one agent per sub-environment in one batch, all starting together.
    The action is the agent's own command offset: the float32 `d` with sensed + d equal to the agent's
    command, as the float64 action to_action(d, bound) that the environment scales back to d exactly, so it
    commands exactly what run_trials would. It needs the camera's own image (no image_size).
    """

    def __init__(self, trial: str | TrialSpec | gym.Env | gym.vector.VectorEnv = "focus_static_visible_red",
                 vae=None, focus=None, image: str = "obs"):  # fmt: skip
        """trial: a preset name, a TrialSpec, or the environment itself (its trial). vae/focus: None for the
        trial's condition's model and focus sets (as run_trials), or a VAE (and focus sets, default the
        shipped ones). image: "obs" (the uint8 observation / 255) or "info" (info["frame"], exact for any
        colour)."""
        if isinstance(trial, gym.vector.VectorEnv):
            trial = trial.get_attr("trial")[0]
        elif isinstance(trial, gym.Env):
            trial = trial.unwrapped.trial
        self.trial = _trial(trial, {})
        if image not in ("obs", "info"):
            raise ValueError(f"AIFPolicy.image = {image!r} is not one of ['obs', 'info']")
        self.image = image
        if vae is None:
            vae, focus = conditions.load(self.trial.condition)
        elif focus is None:
            from .vae import load_focus

            focus = load_focus()
        self.K = len(self.trial.scene.balls)
        if int(vae.config.n_objects) != self.K:
            raise ValueError(
                f"AIFPolicy: the scene has K = {self.K} balls but the VAE models {vae.config.n_objects} objects "
                f"(vae.config.n_objects); valid: a VAE of exactly K = {self.K} objects"
            )
        self.vae, self.focus = vae, focus
        self.bound = action_bound(self.trial.params)
        self.agent: Agent | None = None
        self._next = 1  # the step the next observation must be for
        self._rows: list[np.ndarray] = []
        self._modes: list[np.ndarray] = []

    @one_torch_thread  # as run_trials: the reduction order must not depend on the machine's cores
    def __call__(self, obs: dict, info: dict) -> np.ndarray:
        """The action for `obs`: float64 (2,) in [-1, 1], or (B, 2) for a vector environment's batch."""
        s_n, s_p, image, batched = self._inputs(obs, info)
        steps = np.atleast_1d(np.asarray(info["step"]))
        if np.all(steps == 1):
            self._start(np.atleast_1d(np.asarray(info["seed"])).tolist())
            first = np.asarray(info["projections"], dtype=np.float64).reshape(len(self._specs), self.K, 2)
            offsets = conditions.batch_offsets(self._specs, first)
            self.agent.reset(s_n, s_p, image, None if offsets is None else torch.from_numpy(offsets))
        elif self.agent is None or np.any(steps != self._next):
            raise ValueError(
                f"AIFPolicy: got observations of step {steps.tolist()}, expected {self._next} (or 1 for all, a new "
                "episode): the agents step in lockstep, so every sub-environment must start its episode together"
            )
        cmd = self.agent.step(s_n, s_p, image).numpy()
        if bool(self.agent.diverged.any()):
            self.agent.raise_if_diverged()
        self._record(steps[0], s_n, s_p, cmd, info)
        self._next = int(steps[0]) + 1
        action = to_action(np.clip(_offset(cmd, s_p.numpy()), -self.bound, self.bound), self.bound)
        return action if batched else action[0]

    def logs(self) -> list[pd.DataFrame]:
        """One log per agent of the current episode, with run_trials' columns, dtypes and attrs."""
        if self.agent is None:
            raise RuntimeError("AIFPolicy.logs: no episode yet (call the policy on an observation of step 1)")
        data, mode = np.stack(self._rows, 1), np.stack(self._modes, 1)
        decoder = self.agent.vae.decoder
        return [frame(data[b], mode[b], spec, numerics=numerics_of(decoder, spec.scene.renderer))
                for b, spec in enumerate(self._specs)]  # fmt: skip

    def log(self) -> pd.DataFrame:
        """The log of a single environment's episode (logs()[0])."""
        return self.logs()[0]

    # -- inside -------------------------------------------------------------------------------------------
    def _inputs(self, obs, info):
        if not isinstance(obs, dict) or not isinstance(info, dict):
            raise ValueError("AIFPolicy(obs, info): both must be the dicts that CameraEnv.reset / step return")
        image = np.asarray(obs.get("image"))
        batched = image.ndim == 4
        lead = image.shape[:1] if batched else ()
        cam = self.trial.cam
        want = {"image": (np.uint8, (cam.height, cam.width, 3)), "proprioception": (np.float32, (2,)),
                "needs": (np.float32, (self.K,))}  # fmt: skip
        for key, (dtype, shape) in want.items():
            a = np.asarray(obs.get(key))
            if a.dtype != dtype or a.shape != lead + shape:
                raise ValueError(
                    f"AIFPolicy: obs[{key!r}] has dtype {a.dtype} and shape {a.shape}: expected "
                    f"{np.dtype(dtype)} of shape {lead + shape} (CameraEnv's observation)"
                )
        if self.image == "info":
            frame = np.asarray(info["frame"])
            if frame.dtype != np.float32 or frame.shape != image.shape:
                raise ValueError(f"AIFPolicy: info['frame'] has dtype {frame.dtype} and shape {frame.shape}: "
                                 f"expected float32 of shape {image.shape}")  # fmt: skip
            img = torch.from_numpy(np.array(frame))
        else:
            img = torch.from_numpy(np.array(image)).to(torch.float32) / 255  # exact: module docstring
        img = img.movedim(-1, -3).contiguous()  # the agent's (3, H, W)
        prop, needs = (np.array(obs[k]) for k in ("proprioception", "needs"))
        if not batched:
            img, prop, needs = img[None], prop[None], needs[None]
        return torch.from_numpy(needs), torch.from_numpy(prop), img, batched

    def _start(self, seeds: list[int]) -> None:
        self._specs = [conditions.resolve(dataclasses.replace(self.trial, seed=int(s))) for s in seeds]
        t = self.trial
        n = len(seeds)
        self.agent = Agent(self.vae, self.focus, [t.params] * n, [t.modes] * n, [t.attention] * n,
                           [int(s) for s in seeds], cam=t.cam)  # fmt: skip
        self._rows, self._modes = [], []
        self._names = np.array(intentions.names(), dtype=object)

    def _record(self, step, s_n, s_p, cmd, info) -> None:
        a, K = self.agent, self.K
        B = a.n_agents
        dt = np.array([s.timing.sim_dt_per_step for s in self._specs])
        now = {
            "step": np.full((B, 1), step), "t": (int(step) * dt)[:, None], "needs": s_n.numpy(),
            "true": np.asarray(info["projections"]).reshape(B, -1),
            "visible": np.asarray(info["visible"]).reshape(B, K),
            "prop_stale": np.asarray(info["prop_stale"], dtype=float).reshape(B, 1), "sensed": s_p.numpy(),
            "cmd": cmd, **{g: x.numpy() for g, x in from_agent(a, self._specs[0].cam).items()},
        }  # fmt: skip
        self._rows.append(step_rows(now, K))
        self._modes.append(self._names[a.mode.numpy()])


def _offset(cmd: np.ndarray, sensed: np.ndarray) -> np.ndarray:
    """The float32 d nearest cmd - sensed with float32(sensed + d) == cmd: the agent's own offset dt (a + n)
    is one such d, so the search over a few ulps always ends."""
    d = (cmd - sensed).astype(np.float32)
    for _ in range(16):
        miss = (sensed + d) != cmd
        if not miss.any():
            break
        d = np.where(miss, np.nextafter(d, np.where(sensed + d < cmd, np.inf, -np.inf)).astype(np.float32), d)
    return d


__all__ = [
    "AIFPolicy",
    "CameraEnv",
    "CameraVectorEnv",
    "ENV_ID",
    "MAX_EPISODE_STEPS",
    "action_bound",
    "make_vector",
    "to_action",
    "to_offset",
]
