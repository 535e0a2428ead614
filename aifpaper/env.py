"""The thesis world as a Gymnasium environment (aifpaper/Camera-v0), and the active inference agent as a policy.

`CameraEnv` is the world of one trial: a preset (or any TrialSpec) gives the scene, the episode length, the
needs signal, the camera, the timing and its condition's sensing (stale proprioception). It steps the World
exactly as `run_trials` does (aifpaper/trial.py): an observation is what the sensors last refreshed (image,
proprioception) and this step's needs; an action is a command offset relative to the sensed orientation,
sent to the camera controller; then the world advances one agent step. So any agent that maps observations
to actions can stand where the thesis agent stands, and `AIFPolicy`, the thesis agent as such a policy,
gives the same log as `run_trials` for the same preset and seed, to the last bit.

Spaces (K balls, H x W image):

    observation  Dict(image: uint8 (3, H, W), proprioception: float32 (2,) deg [pitch, yaw],
                      needs: float32 (K,) in [0, 1])
    action       float32 (2,) deg: the command is sensed orientation + action, |action| <= action_bound
                 per axis (the agent's own offset dt (a + noise), |a| <= a_max, noise within 6 sd)
    reward       minus the distance (px) of the attended ball (argmax of the needs) from the image centre,
                 at the sensor refresh of the new observation (the `true_u_<k>` columns of a log)
    episode      `length` actions, then truncated (never terminated)

info: "frame" (the float32 image the world rendered, [0, 1]), "projections" (K, 2) px and "visible" (K,)
at the last refresh, "prop_stale" (that refresh kept the previous proprioception), "step" (1-based number of
the step this observation is for), "t" (s), "seed" (the episode's), "attended", "distance_px".

uint8 and back: the world renders flat colours, and every colour of aifpaper.colors and the default
background (0.8 = 204 / 255) is a multiple of 1/255, so image / 255 in float32 gives the rendered frame
bit for bit. A scene with other colours loses up to 1/510 per channel in the observation;
`AIFPolicy(image="info")` reads the exact frame from info instead.

Seeds: reset(seed=s) runs the trial with seed s (ball motion, stale proprioception, and the agent's noise
in AIFPolicy). reset() without a seed continues: the first episode of an environment uses the preset's own
seed, later ones draw their seeds from the environment's generator, so a sequence of resets is
deterministic too.
"""

from __future__ import annotations

import dataclasses
import functools
import math

import gymnasium as gym
import numpy as np
import pandas as pd
import torch
from gymnasium import spaces

from . import condition as conditions
from . import intentions
from .agent import Agent, AgentParams
from .trial import SEED_END, TrialSpec, _log, _of_agent, _one_torch_thread, _row, presets
from .vae.model import numerics_of
from .world import World

ENV_ID = "aifpaper/Camera-v0"
"""The registered id: gymnasium.make("aifpaper/Camera-v0", preset=...) once aifpaper.env is imported."""
NOISE_SD = 6.0
"""Action noise standard deviations inside the action bound: the agent's offset exceeds it with probability
2e-9 per axis and step, and only while |a| sits at a_max."""


DEFAULT_PARAMS = AgentParams()


def action_bound(params: AgentParams = DEFAULT_PARAMS) -> float:
    """Largest |action| per axis, degrees: dt (a_max + 6 sqrt(noise_var)) (0.817 deg at the AgentParams
    defaults), the agent's own command offset dt (a + n) with |a| <= a_max and the noise n within 6 sd."""
    return float(np.float32(params.dt * (params.a_max + NOISE_SD * math.sqrt(params.noise_var))))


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


class CameraEnv(gym.Env):
    """One trial's world as a Gymnasium environment (module docstring). CameraEnv("three_focus_green"),
    CameraEnv(spec), or a preset with TrialSpec fields replaced: CameraEnv("focus_moving", length=100)."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 12}

    def __init__(self, preset: str | TrialSpec = "focus_static_visible_red", render_mode: str | None = None,
                 **overrides):  # fmt: skip
        self.trial = _trial(preset, overrides)
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"CameraEnv.render_mode = {render_mode!r} is not one of [None, 'rgb_array']")
        self.render_mode = render_mode
        self.K = len(self.trial.scene.balls)
        cam, lim = self.trial.cam, self.trial.timing.limit_deg
        self.bound = action_bound(self.trial.params)
        """Largest |action| per axis, degrees (action_bound of the trial's AgentParams)."""
        self.observation_space = spaces.Dict(
            {
                "image": spaces.Box(0, 255, (3, cam.height, cam.width), np.uint8),
                "proprioception": spaces.Box(-lim, lim, (2,), np.float32),
                "needs": spaces.Box(0.0, 1.0, (self.K,), np.float32),
            }
        )
        self.action_space = spaces.Box(-self.bound, self.bound, (2,), np.float32)
        self.episode: TrialSpec | None = None
        """The trial of the current episode: the preset with the episode's seed, its sensing resolved."""
        self._world: World | None = None
        self._step = 0

    # -- the Gymnasium API ----------------------------------------------------------------------------------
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
        self._world = World(e.scene, e.cam, e.timing, seed=e.seed)
        self._step = 1
        return self._observe()

    def step(self, action):
        if self._world is None:
            raise RuntimeError("CameraEnv.step called before reset()")
        if self._step > self.episode.length:
            raise RuntimeError(f"CameraEnv: the episode ended after {self.episode.length} steps; call reset()")
        offset = self._check_action(action)
        _, prop = self._world.sense()
        cmd = prop + offset  # float32, as the agent's own s_p + dt (a + n)
        self._world.command(float(cmd[0]), float(cmd[1]))
        self._world.step()
        self._step += 1
        obs, info = self._observe()
        return obs, -info["distance_px"], False, self._step > self.episode.length, info

    def render(self):
        if self.render_mode == "rgb_array" and self._world is not None:
            return _to_uint8(self._world.render()).transpose(1, 2, 0)  # (H, W, 3)
        return None

    def close(self):
        if self._world is not None:
            self._world.close()
            self._world = None

    # -- inside -------------------------------------------------------------------------------------------
    def _check_action(self, action) -> np.ndarray:
        a = np.asarray(action)
        ok = a.shape == (2,) and (np.issubdtype(a.dtype, np.floating) or np.issubdtype(a.dtype, np.integer))
        a = a.astype(np.float32) if ok else a
        if not ok or not np.all(np.isfinite(a)) or np.any(np.abs(a) > self.bound):
            raise ValueError(
                f"CameraEnv.action = {np.asarray(action).tolist()!r} is outside the valid range: two finite "
                f"offsets (pitch, yaw) with |offset| <= {self.bound:.6g} deg each"
            )
        return a

    def _observe(self) -> tuple[dict, dict]:
        w, e = self._world, self.episode
        image, prop = w.sense()
        truth = w.sensed_projections()
        needs = np.asarray(e.needs(self._step, truth), dtype=np.float32)
        att = int(np.argmax(needs))
        c = np.array([e.cam.width / 2, e.cam.height / 2])
        obs = {"image": _to_uint8(image), "proprioception": prop.copy(), "needs": needs.copy()}
        info = {
            "frame": image.copy(), "projections": truth.copy(), "visible": w.visible_sensed().copy(),
            "prop_stale": bool(w.prop_stale), "step": self._step, "t": self._step * e.timing.sim_dt_per_step,
            "seed": e.seed, "attended": att, "distance_px": float(np.linalg.norm(truth[att] - c)),
        }  # fmt: skip
        return obs, info


def _to_uint8(image: np.ndarray) -> np.ndarray:
    return np.round(image * 255).astype(np.uint8)


def make_vector(preset: str | TrialSpec = "focus_static_visible_red", n: int = 4, **overrides):
    """n CameraEnvs of one trial stepped together (gymnasium.vector.SyncVectorEnv); reset(seed=s) seeds them
    s, s + 1, ..., s + n - 1. AIFPolicy drives all n with one batched agent."""
    return gym.vector.SyncVectorEnv([functools.partial(CameraEnv, preset, **overrides) for _ in range(n)])


if ENV_ID not in gym.registry:
    gym.register(id=ENV_ID, entry_point="aifpaper.env:CameraEnv")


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
    command, so the environment commands exactly what run_trials would.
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

    @_one_torch_thread  # as run_trials: the reduction order must not depend on the machine's cores
    def __call__(self, obs: dict, info: dict) -> np.ndarray:
        """The action for `obs`: float32 (2,), or (B, 2) for a vector environment's batch."""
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
        offset = np.clip(_offset(cmd, s_p.numpy()), -self.bound, self.bound)
        return offset if batched else offset[0]

    def logs(self) -> list[pd.DataFrame]:
        """One log per agent of the current episode, with run_trials' columns, dtypes and attrs."""
        if self.agent is None:
            raise RuntimeError("AIFPolicy.logs: no episode yet (call the policy on an observation of step 1)")
        data, mode = np.stack(self._rows, 1), np.stack(self._modes, 1)
        decoder = self.agent.vae.decoder
        return [_log(data[b], mode[b], spec, numerics=numerics_of(decoder, spec.scene.renderer))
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
        want = {"image": (np.uint8, (3, cam.height, cam.width)), "proprioception": (np.float32, (2,)),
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
            "cmd": cmd, **{g: x.numpy() for g, x in _of_agent(a, self._specs[0].cam).items()},
        }  # fmt: skip
        self._rows.append(_row(now, K))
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


__all__ = ["AIFPolicy", "CameraEnv", "ENV_ID", "action_bound", "make_vector"]
