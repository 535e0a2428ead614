"""The Gymnasium environment (aifpaper.env): the API checker, seeds, the thesis agent as a policy giving the
run_trials log bit for bit (alone and in a vector environment), and the messages for bad input."""

import dataclasses
import re
import warnings

import gymnasium as gym
import numpy as np
import pandas as pd
import pytest
from gymnasium.utils.env_checker import check_env

import aifpaper as ap
from aifpaper.env import ENV_ID, AIFPolicy, CameraEnv, action_bound, make_vector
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
    env.reset(seed=0)
    frame = env.render()
    assert frame.shape == (32, 32, 3) and frame.dtype == np.uint8
    env.close()


def test_spaces_follow_the_trial_and_the_agent_bounds():
    env = CameraEnv("three_focus_green")
    assert env.observation_space["image"].shape == (3, 32, 32) and env.observation_space["image"].dtype == np.uint8
    assert env.observation_space["proprioception"].shape == (2,)
    assert env.observation_space["needs"].shape == (3,) and env.observation_space["needs"].dtype == np.float32
    p = ap.AgentParams()
    assert env.action_space.high.tolist() == [action_bound(p)] * 2
    assert action_bound(p) == pytest.approx(p.dt * (p.a_max + 6 * np.sqrt(p.noise_var)), rel=1e-6)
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
        AIFPolicy("three_focus_red", vae=ap.load_vae(condition="ideal"))
    env = CameraEnv("focus_static_visible_red")
    with pytest.raises(RuntimeError, match="before reset"):
        env.step([0.0, 0.0])
    obs, info = env.reset(seed=0)
    with pytest.raises(ValueError, match=_message(
        "CameraEnv.action = [1.0, 0.0] is outside the valid range: two finite offsets (pitch, yaw) with "
        "|offset| <= 0.816971 deg each"
    )):  # fmt: skip
        env.step(np.array([1.0, 0.0], dtype=np.float32))
    with pytest.raises(ValueError, match=r"CameraEnv.action = \[0.1\] is outside the valid range"):
        env.step([0.1])
    policy = AIFPolicy(env)
    with pytest.raises(ValueError, match=_message(
        "AIFPolicy: obs['image'] has dtype float64 and shape (3, 32, 32): expected uint8 of shape (3, 32, 32) "
        "(CameraEnv's observation)"
    )):  # fmt: skip
        policy(obs | {"image": obs["image"] / 255.0}, info)
    with pytest.raises(ValueError, match=_message(
        "AIFPolicy: obs['image'] has dtype uint8 and shape (32, 32, 3): expected uint8 of shape (3, 32, 32) "
        "(CameraEnv's observation)"
    )):  # fmt: skip
        policy(obs | {"image": obs["image"].transpose(1, 2, 0)}, info)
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
