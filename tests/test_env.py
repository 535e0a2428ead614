"""The Gymnasium environment (aifpaper.env): the API checker, seeds, the thesis agent as a policy giving the
run_trials log bit for bit (alone and in a vector environment), Gymnasium's conventions (actions in [-1, 1],
one channel-last image layout, max_episode_steps, termination once the target is held, an upsampled image for
stable-baselines3's CNNs), worker processes (async vectors after the parent ran torch, forkserver workers
resolving the id), and the messages for bad input."""

import dataclasses
import re
import subprocess
import sys
import warnings

import gymnasium as gym
import numpy as np
import pandas as pd
import pytest
from gymnasium.utils.env_checker import check_env

import aifpaper as ap
from aifpaper import metrics, policies
from aifpaper.env import ENV_ID, AIFPolicy, CameraEnv, action_bound, make_vector, to_action, to_offset
from aifpaper.world import Ball, SceneConfig


def _episode(env, policy, seed):
    obs, info = env.reset(seed=seed)
    while True:
        obs, _, terminated, truncated, info = env.step(policy(obs, info))
        if np.all(terminated | truncated):
            return


def _message(text: str) -> str:
    return "^" + re.escape(text) + "$"


def test_check_env_passes_without_warnings():
    env = gym.make(ENV_ID, preset="focus_static_visible_red", render_mode="rgb_array")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env.unwrapped)
    obs, info = env.reset(seed=0)
    frame = env.render()
    assert frame.shape == (32, 32, 3) and frame.dtype == np.uint8
    # one layout: at reset nothing has moved since the sensors' first refresh, so render() is the observation
    np.testing.assert_array_equal(frame, obs["image"])
    np.testing.assert_array_equal(info["frame"].shape, (32, 32, 3))
    env.close()


def test_spaces_follow_the_trial_and_the_agent_bounds():
    env = CameraEnv("three_focus_green")
    assert env.observation_space["image"].shape == (32, 32, 3) and env.observation_space["image"].dtype == np.uint8
    assert env.observation_space["proprioception"].shape == (2,)
    assert env.observation_space["needs"].shape == (3,) and env.observation_space["needs"].dtype == np.float32
    p = ap.AgentParams()
    assert env.action_space.low.tolist() == [-1.0] * 2 and env.action_space.high.tolist() == [1.0] * 2
    assert env.action_space.dtype == np.float32
    assert action_bound(p) == pytest.approx(p.dt * (p.a_max + 6 * np.sqrt(p.noise_var)), rel=1e-6)
    assert env.offset([1, -1]).tolist() == [env.bound, -env.bound] == [action_bound(p), -action_bound(p)]
    assert env.offset(np.float32([0.5, 0.0])).tolist() == [np.float32(action_bound(p) / 2), 0.0]
    obs, info = env.reset(seed=0)
    assert obs["needs"].tolist() == [0.0, 0.0, 1.0] and info["attended"] == 2
    assert info["distance_px"] == pytest.approx(np.linalg.norm(info["projections"][2] - 16))


def test_reset_seed_is_deterministic_and_the_first_episode_is_the_presets_own():
    def run(env, seed):
        env.action_space.seed(7)
        out = [env.reset(seed=seed)[0]]
        for _ in range(12):
            out.append(env.step(env.action_space.sample())[0])
        return out

    scene = SceneConfig.random(speed=0.5, red=(4, 1, 1), blue=(4, -1, 1))  # motion drawn from the seed
    a, b = CameraEnv("focus_static_visible_red", scene=scene), CameraEnv("focus_static_visible_red", scene=scene)
    for x, y in zip(run(a, 3), run(b, 3)):
        assert all(np.array_equal(x[k], y[k]) for k in x)
    other = run(a, 4)
    assert not all(np.array_equal(x["image"], y["image"]) for x, y in zip(run(b, 3), other))
    fresh, seeded = CameraEnv("focus_moving"), CameraEnv("focus_moving")
    assert fresh.reset()[1]["seed"] == 0 == seeded.reset(seed=0)[1]["seed"]
    assert fresh.reset()[1]["seed"] != 0  # later unseeded episodes draw their seeds


def test_uint8_observation_is_the_rendered_frame_exactly():
    env = CameraEnv("focus_static_visible_red")
    obs, info = env.reset(seed=0)
    np.testing.assert_array_equal(obs["image"].astype(np.float32) / 255, info["frame"])


@pytest.mark.parametrize("image", ["obs", "info"])
def test_aif_policy_gives_the_run_trials_log(image):
    spec = ap.presets["focus_static_visible_red"]
    (ref,) = ap.run_trials([spec], progress=False)
    env = CameraEnv("focus_static_visible_red")
    policy = AIFPolicy(env, image=image)
    _episode(env, policy, seed=0)
    log = policy.log()
    pd.testing.assert_frame_equal(log, ref, check_exact=True)
    assert log.attrs == ref.attrs


def test_aif_policy_gives_the_run_trials_log_with_the_encoder_error():
    spec = dataclasses.replace(ap.presets["precision_baseline"], length=40, condition="ideal+encoder")
    (ref,) = ap.run_trials([spec], progress=False)
    env = CameraEnv(spec)
    policy = AIFPolicy(env)
    _episode(env, policy, seed=0)
    pd.testing.assert_frame_equal(policy.log(), ref, check_exact=True)


def test_vector_env_runs_one_world_per_seed_with_one_batched_agent():
    spec = dataclasses.replace(ap.presets["shift_static_visible"], length=60)
    vec = make_vector(spec, 3)
    policy = AIFPolicy(vec)
    _episode(vec, policy, seed=5)
    assert policy.agent.n_agents == 3
    refs = ap.run_trials(ap.with_seeds(spec, [5, 6, 7]), progress=False)
    for log, ref in zip(policy.logs(), refs):
        pd.testing.assert_frame_equal(log, ref, check_exact=True)
    vec.close()


def test_a_new_episode_restarts_the_policy():
    env = CameraEnv("focus_static_visible_red", length=5)
    policy = AIFPolicy(env)
    _episode(env, policy, seed=1)
    _episode(env, policy, seed=2)
    log = policy.log()
    assert len(log) == 5 and log.attrs["seed"] == 2


def test_bad_input_messages():
    with pytest.raises(ValueError, match=_message(
        "SceneConfig.balls: two balls share a colour: {'red': (1.0, 0.0, 0.0), 'blue': (1.0, 0.0, 0.0)}; valid: a "
        "colour per ball"
    )):  # fmt: skip
        CameraEnv(scene=SceneConfig((Ball("red", (4, 1, 1)), Ball("blue", (4, -1, 1), color=(1, 0, 0)))))
    with pytest.raises(ValueError, match=_message(
        "AIFPolicy: the scene has K = 3 balls but the VAE models 2 objects (vae.config.n_objects); valid: a VAE "
        "of exactly K = 3 objects"
    )):  # fmt: skip
        AIFPolicy("three_focus_red", vae=ap.condition.vae("ideal"))
    env = CameraEnv("focus_static_visible_red")
    with pytest.raises(RuntimeError, match="before reset"):
        env.step([0.0, 0.0])
    obs, info = env.reset(seed=0)
    with pytest.raises(ValueError, match=_message(
        "CameraEnv.action = [1.5, 0.0] is outside the valid range: two finite numbers (pitch, yaw) in [-1, 1], "
        "offsets of at most 0.816971 deg each"
    )):  # fmt: skip
        env.step(np.array([1.5, 0.0], dtype=np.float32))
    with pytest.raises(ValueError, match=r"CameraEnv.action = \[nan, 0.0\] is outside the valid range"):
        env.step([np.nan, 0.0])
    with pytest.raises(ValueError, match=r"CameraEnv.action = \[0.1\] is outside the valid range"):
        env.step([0.1])
    policy = AIFPolicy(env)
    with pytest.raises(ValueError, match=_message(
        "AIFPolicy: obs['image'] has dtype float64 and shape (32, 32, 3): expected uint8 of shape (32, 32, 3) "
        "(CameraEnv's observation)"
    )):  # fmt: skip
        policy(obs | {"image": obs["image"] / 255.0}, info)
    with pytest.raises(ValueError, match=_message(
        "AIFPolicy: obs['image'] has dtype uint8 and shape (3, 32, 32): expected uint8 of shape (32, 32, 3) "
        "(CameraEnv's observation)"
    )):  # fmt: skip
        policy(obs | {"image": obs["image"].transpose(2, 0, 1)}, info)
    with pytest.raises(ValueError, match=_message(
        "AIFPolicy: obs['needs'] has dtype float32 and shape (3,): expected float32 of shape (2,) (CameraEnv's "
        "observation)"
    )):  # fmt: skip
        policy(obs | {"needs": np.zeros(3, np.float32)}, info)
    with pytest.raises(ValueError, match=r"^AIFPolicy: got observations of step \[2\], expected"):
        policy(obs, info | {"step": 2})
    with pytest.raises(ValueError, match=_message(
        "CameraEnv: colour is not a TrialSpec field; valid: name, scene, length, params, modes, attention, needs, "
        "seed, timing, cam, target, other, reference, condition"
    )):  # fmt: skip
        CameraEnv(colour="red")
    with pytest.raises(ValueError, match=_message("TrialSpec.needs has 2 objects but the scene has K = 3 balls")):
        CameraEnv(scene=ap.presets["three_cycle"].scene)


def test_actions_round_trip_exactly_through_the_scaling():
    # every float32 offset within the bound, from each binade down to subnormals, comes back bit for bit from
    # its float64 action: what lets the thesis agent command exactly what run_trials does
    bound = action_bound()
    rng = np.random.default_rng(0)
    bits = rng.integers(0, np.float32(bound).view(np.uint32), 200_000, dtype=np.uint32, endpoint=True)
    d = np.concatenate([bits.view(np.float32), [0.0, bound, np.float32(1e-45), np.float32(0.41), np.float32(0.5)]])
    d = np.concatenate([d, -d]).astype(np.float32)
    u = to_action(d, bound)
    assert u.dtype == np.float64 and np.all(np.abs(u) <= 1)
    np.testing.assert_array_equal(to_offset(u, bound).view(np.uint32), d.view(np.uint32))


def test_registered_spec_ends_no_preset_early():
    spec = gym.spec(ENV_ID)
    assert spec.max_episode_steps == max(p.length for p in ap.presets.values()) == 600
    env = gym.make(ENV_ID, preset="shift_moving", length=12)
    env.reset(seed=0)
    ends = [env.step(np.zeros(2, np.float32))[3] for _ in range(12)]
    assert ends == [False] * 11 + [True]  # the trial's own length ends it


def test_hold_steps_terminate_once_the_target_is_held():
    n = 5
    env = CameraEnv("focus_static_visible_red", hold_steps=n)
    policy = policies.ProportionalPolicy(env)
    obs, info = env.reset(seed=0)
    distances, ends = [info["distance_px"]], []
    while True:
        obs, reward, terminated, truncated, info = env.step(policy(obs, info))
        distances.append(info["distance_px"])
        ends.append(terminated)
        if terminated or truncated:
            break
    inside = np.asarray(distances) <= metrics.REACH_PX
    held = np.convolve(inside, np.ones(n, int))[: len(inside)] == n  # the last n observations all inside
    first = int(np.flatnonzero(held)[0])
    assert terminated and not truncated and len(distances) - 1 == first < 305
    assert ends == [False] * (first - 1) + [True] and info["held"] == n and reward == -distances[-1]
    with pytest.raises(
        ValueError, match=_message("CameraEnv.hold_steps = 0 is outside the valid range: an integer >= 1")
    ):
        CameraEnv(hold_steps=0)


def test_image_size_upsamples_by_pixel_repetition():
    plain = CameraEnv("focus_moving", render_mode="rgb_array")
    big = gym.make(ENV_ID, preset="focus_moving", image_size=64, render_mode="rgb_array")
    assert big.observation_space["image"].shape == (64, 64, 3)
    a, _ = plain.reset(seed=2)
    b, info = big.reset(seed=2)
    for _ in range(3):
        np.testing.assert_array_equal(b["image"], a["image"].repeat(2, axis=0).repeat(2, axis=1))
        np.testing.assert_array_equal(big.render(), plain.render().repeat(2, axis=0).repeat(2, axis=1))
        assert info["frame"].shape == (32, 32, 3)
        a, *_ = plain.step([0.5, -1.0])
        b, _, _, _, info = big.step([0.5, -1.0])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(big.unwrapped)


def test_env_use_keeps_the_callers_torch_threads():
    import torch

    before = torch.get_num_threads()
    env = CameraEnv()
    env.reset(seed=0)
    env.step([0.0, 0.0])
    assert torch.get_num_threads() == before


def _python(code: str, timeout: float) -> str:
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=timeout)
    assert run.returncode == 0, run.stderr[-3000:]
    return run.stdout


def test_async_vector_after_the_parent_ran_torch_does_not_deadlock():
    # AsyncVectorEnv forks (the default context on Linux) after the parent's OpenMP pool exists: a worker's
    # first multi-threaded torch op would then wait forever; a deadlock fails here through the timeout
    code = """
import aifpaper, gymnasium as gym, numpy as np, torch
torch.set_num_threads(2)
x = torch.randn(400, 400)
(x @ x).sum().item()
vec = gym.make_vec("aifpaper/Camera-v0", num_envs=2, vectorization_mode="async")
obs, info = vec.reset(seed=0)
for _ in range(3):
    obs, reward, terminated, truncated, info = vec.step(np.zeros((2, 2), np.float32))
vec.close()
spawned = aifpaper.env.make_vector(n=2, asynchronous=True, length=3)
spawned.reset(seed=0)
spawned.step(np.zeros((2, 2), np.float32))
spawned.close()
print(obs["image"].shape, info["step"].tolist(), torch.get_num_threads())
"""
    assert _python(code, timeout=240).split() == ["(2,", "32,", "32,", "3)", "[4,", "4]", "2"]


def test_fresh_processes_resolve_the_id():
    # a forkserver worker of a process that imported aifpaper, and a process that never imports it (the id
    # with its module), as stable-baselines3's SubprocVecEnv and a bare script name it
    code = """
import multiprocessing as mp, sys
import gymnasium as gym
import aifpaper
with mp.get_context("forkserver").Pool(1) as pool:
    print(pool.apply(gym.spec, ("aifpaper/Camera-v0",)).max_episode_steps)
"""
    assert _python(code, timeout=120).split() == ["600"]
    bare = """
import sys
import gymnasium as gym
env = gym.make("aifpaper.env:aifpaper/Camera-v0", preset="three_focus_red")
obs, info = env.reset(seed=0)
print(obs["image"].shape, obs["needs"].tolist(), env.spec.max_episode_steps)
"""
    assert _python(bare, timeout=120).split() == ["(32,", "32,", "3)", "[1.0,", "0.0,", "0.0]", "600"]


def _same(a, b, where="") -> None:
    """a and b equal to the last bit: dicts key by key, arrays by dtype and value (object arrays element-wise)."""
    if isinstance(a, tuple):
        assert isinstance(b, tuple) and len(a) == len(b), where
        for i, (x, y) in enumerate(zip(a, b)):
            _same(x, y, f"{where}[{i}]")
    elif isinstance(a, dict):
        assert isinstance(b, dict) and sorted(a) == sorted(b), where
        for k in a:
            _same(a[k], b[k], f"{where}.{k}")
    elif isinstance(a, np.ndarray) and a.dtype == object:
        assert isinstance(b, np.ndarray) and b.dtype == object and a.shape == b.shape, where
        for x, y in zip(a.ravel(), b.ravel()):
            _same(x, y, where)
    else:
        a, b = np.asarray(a), np.asarray(b)
        assert a.dtype == b.dtype and a.shape == b.shape and np.array_equal(a, b), where


def test_the_native_vector_env_equals_sync_vector_env_of_camera_envs():
    # short episodes that end at different steps (hold_steps) and under stale proprioception (thesis sensing),
    # so that next-step autoresets restart single worlds while the others go on
    kw = dict(length=9, hold_steps=2, condition="thesis")
    preset = "focus_static_visible_red"
    from aifpaper.env import CameraVectorEnv

    native = CameraVectorEnv(preset, 3, **kw)
    sync = gym.vector.SyncVectorEnv([lambda: CameraEnv(preset, **kw) for _ in range(3)])
    assert native.single_observation_space == sync.single_observation_space
    assert native.action_space == sync.action_space
    rng = np.random.default_rng(0)
    for seed in (11, None):
        _same(native.reset(seed=seed), sync.reset(seed=seed), f"reset {seed}")
        restarts = 0
        for t in range(40):
            a = rng.uniform(-1, 1, (3, 2))
            out_n, out_s = native.step(a), sync.step(a)
            for name, x, y in zip(("obs", "reward", "terminated", "truncated", "info"), out_n, out_s):
                _same(x, y, f"step {t} {name}")
            restarts += int((out_n[4]["step"] == 1).sum())
        assert restarts >= 3  # the autoreset path ran
    assert [e.seed for e in native.get_attr("episode")] == [e.seed for e in sync.get_attr("episode")]
    native.close()
    sync.close()
