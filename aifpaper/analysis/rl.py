"""Notebook 10, "Reinforcement learning": PPO (stable-baselines3) on aifpaper/Camera-v0 against the active
inference agent and a random policy, on the same preset and the same evaluation seeds.

An episode's return is the sum of its rewards, each minus the attended ball's distance (px) from the image
centre after that step: px·steps, never positive, 0 only for a ball held exactly on the centre throughout.
PPO trains with "MultiInputPolicy" (NatureCNN on the image, upsampled to 64 x 64, beside an MLP on the
proprioception and needs) in one process (DummyVecEnv, torch at one thread), and every `eval_every` training
steps its deterministic policy runs `n_eval` episodes from the fixed evaluation seeds `eval_seeds(n_eval)`,
the seeds `baseline_returns` runs the random policy and the active inference agent from.
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Iterable, Sequence

import gymnasium as gym
import matplotlib.pyplot as plt
import pandas as pd
import torch
from matplotlib.figure import Figure

from .. import plots, policies
from ..env import ENV_ID, AIFPolicy

EVAL_SEED0 = 1000
"""Evaluation episode i runs from reset(seed=EVAL_SEED0 + i), for PPO and for the baselines alike."""
IMAGE_SIZE = 64
"""PPO observes a 64 x 64 image (NatureCNN needs 36 x 36 or more)."""
PPO_KWARGS = dict(n_steps=256, batch_size=64, n_epochs=4)
"""PPO's hyperparameters other than stable-baselines3's defaults: a 256-step rollout, 4 epochs of minibatches of 64."""
BASELINES = ("random", "active inference")


def eval_seeds(n_eval: int) -> list[int]:
    """The evaluation episodes' seeds: EVAL_SEED0, EVAL_SEED0 + 1, ... (n_eval of them)."""
    return [EVAL_SEED0 + i for i in range(int(n_eval))]


@contextlib.contextmanager
def _one_thread():
    """torch at one thread inside, the caller's thread count restored after."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(before)


def _env(preset: str, length: int | None, image_size: int | None = IMAGE_SIZE) -> gym.Env:
    kwargs = {} if length is None else {"length": int(length)}
    return gym.make(ENV_ID, preset=preset, image_size=image_size, **kwargs)


def _episode_return(env: gym.Env, act, seed: int) -> float:
    """Return (px·steps, <= 0) of one episode from reset(seed=seed), act(obs) -> action."""
    obs, _ = env.reset(seed=seed)
    total = 0.0
    while True:
        obs, reward, terminated, truncated, _ = env.step(act(obs))
        total += float(reward)
        if terminated or truncated:
            return total


def ppo_curves(preset: str, total_steps: int, seeds: Iterable[int], eval_every: int, n_eval: int = 1,
               length: int | None = None) -> pd.DataFrame:  # fmt: skip
    """PPO learning curves on `preset`, one PPO per seed, trained for `total_steps` environment steps.

    Each PPO("MultiInputPolicy", seed=seed, device="cpu", PPO_KWARGS) trains on one environment (image_size
    64; `length` steps per episode, None for the preset's); before training and after every `eval_every`
    training steps its deterministic policy runs the episodes of eval_seeds(n_eval) on the same preset and
    length. PPO updates after whole rollouts (256 steps), so each evaluation is at the first update boundary
    at or past its point (steps: a multiple of 256), and the last one after training, at total_steps
    rounded up to a multiple of 256.

    Returns long-format rows: seed, steps (training steps so far), eval_seed, episode_return (px·steps, <= 0:
    minus the summed distance of the attended ball from the image centre over the episode). Deterministic:
    the same arguments give the same frame.
    """
    from stable_baselines3 import PPO
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.vec_env import DummyVecEnv

    total_steps, eval_every = int(total_steps), int(eval_every)
    if total_steps < 1 or eval_every < 1:
        raise ValueError(f"ppo_curves: total_steps = {total_steps} and eval_every = {eval_every} must be >= 1")
    rows: list[dict] = []
    with _one_thread():
        for seed in seeds:
            seed = int(seed)
            eval_env = _env(preset, length)

            def evaluate(model, steps: int, seed=seed, eval_env=eval_env) -> None:
                act = lambda obs: model.predict(obs, deterministic=True)[0]  # noqa: E731
                for s in eval_seeds(n_eval):
                    ret = _episode_return(eval_env, act, s)
                    rows.append({"seed": seed, "steps": steps, "eval_seed": s, "episode_return": ret})

            class Evaluate(BaseCallback):
                """Evaluate at the first rollout start (so after an update) at or past each eval point."""

                next_at = eval_every

                def _on_rollout_start(self) -> None:
                    if self.next_at <= self.num_timesteps < total_steps:
                        evaluate(self.model, self.num_timesteps)
                        self.next_at = (self.num_timesteps // eval_every + 1) * eval_every

                def _on_step(self) -> bool:
                    return True

            venv = DummyVecEnv([lambda: _env(preset, length)])
            model = PPO("MultiInputPolicy", venv, seed=seed, device="cpu", verbose=0, **PPO_KWARGS)
            evaluate(model, 0)
            model.learn(total_steps, callback=Evaluate())
            evaluate(model, model.num_timesteps)
            venv.close()
            eval_env.close()
    return pd.DataFrame(rows, columns=["seed", "steps", "eval_seed", "episode_return"])


def baseline_returns(preset: str, seeds: Sequence[int], length: int | None = None) -> pd.DataFrame:
    """Episode returns (px·steps, <= 0) of the random policy (policies.RandomPolicy, seeded with the
    episode's seed) and the active inference agent (AIFPolicy, the thesis agent) on `preset` (`length` steps,
    None for the preset's), one episode per seed in `seeds` (pass eval_seeds(n_eval) to match ppo_curves).
    The environment observes the camera's own image (AIFPolicy needs it); the reward is the same.

    Returns rows: policy ("random", "active inference"), eval_seed, episode_return.
    """
    rows = []
    with _one_thread():
        env = _env(preset, length, image_size=None)
        aif = AIFPolicy(env)
        for label in BASELINES:
            for s in seeds:
                agent = policies.RandomPolicy(env, seed=int(s)) if label == "random" else aif
                ret = float(policies.rollout(env, agent, int(s), label)["reward"].sum())
                rows.append({"policy": label, "eval_seed": int(s), "episode_return": ret})
        env.close()
    return pd.DataFrame(rows, columns=["policy", "eval_seed", "episode_return"])


def _final(curves: pd.DataFrame) -> pd.DataFrame:
    """Each PPO seed's mean return over the evaluation episodes at its last evaluation."""
    last = curves[curves["steps"] == curves["steps"].max()]
    return last.groupby("seed", as_index=False)["episode_return"].mean()


def final_table(curves: pd.DataFrame, baselines: pd.DataFrame) -> pd.DataFrame:
    """Final returns (px·steps): one row per agent ("PPO after N steps", "random", "active inference") with
    the mean and standard deviation over runs (PPO: over seeds, each its mean over the evaluation episodes;
    baselines: over the evaluation episodes) and the number of runs."""
    final = _final(curves)["episode_return"]
    rows = [{"agent": f"PPO after {int(curves['steps'].max())} steps", "mean_return": final.mean(),
             "sd_return": final.std(ddof=1) if len(final) > 1 else math.nan, "n": len(final)}]  # fmt: skip
    for label in BASELINES:
        r = baselines.loc[baselines["policy"] == label, "episode_return"]
        rows.append({"agent": label, "mean_return": r.mean(), "sd_return": r.std(ddof=1) if len(r) > 1 else math.nan,
                     "n": len(r)})  # fmt: skip
    return pd.DataFrame(rows)


def summary_text(curves: pd.DataFrame, baselines: pd.DataFrame) -> str:
    """Where PPO's final mean return (over seeds) sits against the random policy's and the active inference
    agent's mean returns, in one sentence per fact (returns px·steps, higher is better)."""
    steps, final = int(curves["steps"].max()), _final(curves)["episode_return"]
    start = curves[curves["steps"] == curves["steps"].min()].groupby("seed")["episode_return"].mean().mean()
    ppo = final.mean()
    rnd, aif = (baselines.loc[baselines["policy"] == p, "episode_return"].mean() for p in BASELINES)
    lo, hi = sorted((rnd, aif))
    if ppo < lo:
        where = "below both random and the active inference agent"
    elif ppo > hi:
        where = "above both random and the active inference agent"
    else:
        where = "between random and the active inference agent"
    n = len(final)
    spread = f"; seeds from {final.min():.0f} to {final.max():.0f}" if n > 1 else ""
    text = (f"After {steps} training steps, PPO's mean evaluation return over {n} seed{'s' if n != 1 else ''} "
            f"is {ppo:.0f} px·steps (untrained: {start:.0f}{spread}), "
            f"{where}: random {rnd:.0f}, active inference {aif:.0f}.")  # fmt: skip
    if aif != rnd:
        frac = (ppo - rnd) / (aif - rnd)
        text += f" That is {frac:.0%} of the way from random to the active inference agent."
    if ppo < aif:
        text += (" In this budget PPO has not learned to centre the ball as the active inference agent does; "
                 "this says nothing about what it would reach with far more steps.")  # fmt: skip
    return text


def plot_curves(curves: pd.DataFrame, baselines: pd.DataFrame, title: str | None = None, save=None) -> Figure:
    """Evaluation return (px·steps) against PPO's training steps: one thin line per PPO seed (mean over the
    evaluation episodes), their mean thick, and the random policy's and the active inference agent's mean
    returns as horizontal lines; saved to `save` (plots' convention) if given."""
    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    per_seed = curves.groupby(["seed", "steps"], as_index=False)["episode_return"].mean()
    for seed, g in per_seed.groupby("seed"):
        ax.plot(g["steps"], g["episode_return"], color="C0", lw=0.8, alpha=0.5, label=f"PPO seed {seed}")
    mean = per_seed.groupby("steps")["episode_return"].mean()
    ax.plot(mean.index, mean.to_numpy(), color="C0", lw=2.2, label="PPO, mean over seeds")
    for label, c, ls in (("random", "0.4", "--"), ("active inference", "C3", "-")):
        r = baselines.loc[baselines["policy"] == label, "episode_return"].mean()
        ax.axhline(r, color=c, ls=ls, lw=1.2, label=f"{label} (mean {r:.0f})")
    ax.set_xlabel("PPO training steps (environment steps)")
    ax.set_ylabel("evaluation episode return (px·steps)")
    ax.set_title(title or "PPO against the active inference agent")
    ax.legend(fontsize="small", loc="best")
    fig.tight_layout()
    return plots.finish(fig, save)


__all__ = ["EVAL_SEED0", "IMAGE_SIZE", "PPO_KWARGS", "baseline_returns", "eval_seeds", "final_table", "plot_curves",
           "ppo_curves", "summary_text"]  # fmt: skip
