"""Beyond the thesis: K balls (K = 3 shipped as data/three/, any K trained the same way) and notebook 09.

The thesis agent never assumes two balls: K comes from the VAE (docs/model.md, Belief layout). What K > 2
needs is a scene, a dataset and a VAE with K objects, and trials whose needs have K entries. This module
holds the recipe of the K-object models (the shipped ideal recipe with n_objects = K, on a dataset of K
balls), and what notebook 09 computes and says about them.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
import pandas as pd

from . import camera, colors, metrics
from .dataset import DatasetConfig
from .plumbing import paths
from .world import SceneConfig

N_FRAMES = 40_000
"""Frames of a K-object training set (thesis: 47,000 for two balls). With the ideal recipe's 6 epochs this
trains in about 10 minutes on one CPU thread."""


def ball_names(K: int) -> tuple[str, ...]:
    """The first K object names of the colour table (red, blue, green, yellow, ...)."""
    if not 1 <= K <= len(colors.NAMES):
        raise ValueError(f"K = {K!r} is outside the valid range [1, {len(colors.NAMES)}] (one colour per ball)")
    return colors.NAMES[:K]


def dataset_config(K: int, n_frames: int = N_FRAMES, seed: int = 0) -> DatasetConfig:
    """The training frames of a K-object model: the thesis dataset's draws with K balls."""
    return DatasetConfig(n_frames=n_frames, seed=seed, balls=ball_names(K))


def recipe(K: int, epochs: int = 6):
    """The VAE config of a K-object model: the shipped ideal recipe (aifpaper.vae.recipes.ideal) with
    n_objects = K, so 2K coordinate latents and the same two free latents."""
    from .vae import recipes

    return dataclasses.replace(recipes.ideal(), n_objects=K, epochs=epochs)


def train(K: int, out: str | Path, n_frames: int = N_FRAMES, epochs: int = 6, progress: bool = True) -> dict:
    """Train the K-object model on one torch thread and write its whole bundle to `out` (weights, card,
    history, focus sets; aifpaper.vae.train_and_save); returns the card. data/three/ is train(3,
    paths.data("three"))."""
    import torch

    from . import vae as V

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        description = (
            f"compact semi-supervised VAE for K = {K} balls ({', '.join(ball_names(K))}): the ideal recipe with "
            f"n_objects = {K}, trained on {n_frames} frames of {K} balls (aifpaper.objects.train)"
        )
        _, _, card = V.train_and_save(recipe(K, epochs), dataset_config(K, n_frames), out, description,
                                      progress=progress)  # fmt: skip
        return card
    finally:
        torch.set_num_threads(threads)


BUNDLES = {3: paths.data("three")}
"""The shipped K-object bundles by K (K = 2 is data/ideal/)."""


# -- notebook 09: the K-object models, focus, the attention cycle, mean vs closest, growing K ----------------
REACH_STEPS = 250
"""Notebook 09's bar: a focus trial reaches its ball (within metrics.REACH_PX of the centre) within this many
steps, in at least SEED_FRACTION of the seeds."""
SEED_FRACTION = 0.8
"""Share of the seeds that must reach (4 of 5)."""
FOCUS = ("three_focus_red", "three_focus_blue", "three_focus_green")
"""The three focus presets, by ball."""
DEFINITION = "vector"
"""Perception errors beyond the thesis follow the thesis text, ||true - believed|| (metrics.DEFINITIONS)."""
INVISIBLE = SceneConfig.static(red=(4, 2.5, 1), blue=(4, -2.5, 1.9), green=(4, -2.5, 0.1))
"""Three balls, the thesis's invisible layout: red at the left edge; blue and green at the right edge, 8.6 px
apart, leave the view as the camera turns to red."""
GROWING = {"red": (4, 1, 2), "blue": (4, -1, 2), "green": (4, 0, 0), "yellow": (4, 1, 0)}
"""Ball positions of the growing-K trials: the first K of them (K = 3: the three_focus scene)."""


def models(Ks=(2, 3, 4)) -> dict:
    """{K: (vae, focus sets)} of the shipped K-object models: K = 2 the ideal model (data/ideal/), else
    BUNDLES[K]."""
    from . import condition as conditions
    from .vae import load_focus, load_vae

    out = {}
    for K in Ks:
        out[K] = conditions.load("ideal") if K == 2 else (load_vae(BUNDLES[K]), load_focus(BUNDLES[K]))
    return out


def heldout(vae, n_frames: int = 2000) -> dict:
    """Coordinate errors of `vae` on freshly rendered held-out frames of its K balls (vae.HELD_OUT's seed):
    {"errors": {ball: (n,) px}, "positions": {ball: (n, 2) px}} over the frames where the ball is visible."""
    from .dataset import collect
    from .vae import HELD_OUT, encode_means

    K = int(vae.config.n_objects)
    frames = collect(DatasetConfig(n_frames=n_frames, seed=HELD_OUT["seed"], balls=ball_names(K)), progress=False)
    px = camera.latent_to_pixels(encode_means(vae, frames)[:, : 2 * K].reshape(-1, K, 2)).numpy()
    out: dict = {"errors": {}, "positions": {}}
    for k, ball in enumerate(ball_names(K)):
        vis = frames.visible[:, k]
        out["errors"][ball] = np.linalg.norm(px[vis, k] - frames.proj[vis, k], axis=1)
        out["positions"][ball] = frames.proj[vis, k]
    return out


def error_table(errors_by_K: Mapping[int, Mapping]) -> pd.DataFrame:
    """One row per K and ball: frames with the ball visible, mean, p95 and max coordinate error (px)."""
    rows = []
    for K, h in errors_by_K.items():
        for ball, e in h["errors"].items():
            rows.append({"K": K, "ball": ball, "frames": len(e), "mean_px": float(np.mean(e)),
                         "p95_px": float(np.percentile(e, 95)), "max_px": float(np.max(e))})  # fmt: skip
    return pd.DataFrame(rows)


def coverage_table(frames) -> pd.DataFrame:
    """Per ball of a frame set: the fractions of frames with it out of view and overlapping another ball."""
    from .dataset import summary

    s = summary(frames)
    K = frames.visible.shape[1]
    return pd.DataFrame(
        {"ball": ball_names(K), "out_of_view": s["out_of_view"], "overlapping": s["overlapping_per_ball"]}
    )


def _trial_row(log: pd.DataFrame) -> dict:
    t = int(log.attrs["target"])
    others = [k for k in range(len(log.attrs["spec"]["scene"]["balls"])) if k != t]
    m = metrics.summarize(log, target=t, other=None, others=others, definition=DEFINITION)
    hit = m["reach_time"]
    return {
        "trial": log.attrs["name"], "condition": log.attrs["condition"], "ball": colors.NAMES[t],
        "seed": log.attrs["seed"],
        "reach_step": None if hit is None else int(log["step"].iloc[hit]), "reach_error_px": m["reach_error"],
        "perception_error_px": m["perception_error"],
        "others_error_px": float(np.mean([m[f"perception_error_other_{k}"] for k in others])),
        "others_opm": float(np.mean([m[f"opm_{k}"] for k in others])),
    }  # fmt: skip


def trial_table(runs: Mapping[str, Sequence[pd.DataFrame]]) -> pd.DataFrame:
    """One row per trial log: its ball and seed, the step of the first reach (None: never), the final reach
    and perception errors (px) and, over the non-target balls, the mean final perception error (px) and the
    mean OPM (1/px); errors by DEFINITION."""
    return pd.DataFrame([_trial_row(log) for logs in runs.values() for log in logs]).astype({"reach_step": float})


def focus_checks(table: pd.DataFrame, reach_steps: int = REACH_STEPS) -> pd.DataFrame:
    """Per condition and ball: seeds, seeds reaching within `reach_steps`, the median and worst reach step,
    and whether at least SEED_FRACTION of the seeds reach (ok)."""
    rows = []
    for (cond, ball), g in table.groupby(["condition", "ball"], sort=False):
        steps = g["reach_step"].to_numpy(dtype=float)
        n, hit = len(g), int(np.sum(steps <= reach_steps))
        rows.append({"condition": cond, "ball": ball, "seeds": n, "reached": hit,
                     "median_reach_step": float(np.nanmedian(steps)) if np.isfinite(steps).any() else np.nan,
                     "worst_reach_step": float(np.max(steps)) if np.isfinite(steps).all() else np.nan,
                     "ok": hit >= math.ceil(SEED_FRACTION * n)})  # fmt: skip
    return pd.DataFrame(rows)


def cycle_table(logs: Sequence[pd.DataFrame], min_steps: int = 10) -> pd.DataFrame:
    """One row per seed and attention phase of the cycle (phases shorter than `min_steps` left out): the
    attended ball, its distance from the centre at the phase's start, smallest and end (px), steps into the
    phase until it is reached (None: never), whether the camera turned toward it (closer at the end, or
    reached), and each ball's mean perception error over the phase (err_<ball>_px, DEFINITION) and its OPM
    over the phase (opm_<ball>, 1/px)."""
    rows = []
    for log in logs:
        K = len(log.attrs["spec"]["scene"]["balls"])
        for i, (a, b, j) in enumerate(p for p in metrics.phases(log) if p[1] - p[0] >= min_steps):
            r = metrics.radial(log, j, "true")[a:b]
            hit = np.flatnonzero(r <= metrics.REACH_PX)
            row = {"seed": log.attrs["seed"], "phase": i, "attended": colors.NAMES[j], "start_step": a + 1,
                   "r_start_px": float(r[0]), "r_min_px": float(r.min()), "r_end_px": float(r[-1]),
                   "reached_after": int(hit[0]) if hit.size else None,
                   "turned": bool(r[-1] < r[0] or hit.size > 0)}  # fmt: skip
            for k in range(K):
                e = metrics.perception_distance(log, k, DEFINITION)[a:b]
                with np.errstate(divide="ignore"):
                    row |= {
                        f"err_{colors.NAMES[k]}_px": float(e.mean()),
                        f"opm_{colors.NAMES[k]}": float(np.mean(1 / e)),
                    }
            rows.append(row)
    return pd.DataFrame(rows).astype({"reached_after": float})


def mode_specs(profile, seeds=None) -> list:
    """Mean vs closest with three balls: three_focus_red in the visible (three_focus) and the invisible
    (INVISIBLE) layout, each intention mode alone, 400 steps (as thesis Table 5.1), the profile's seeds."""
    from .agent import ModeSchedule
    from .trial import THREE, presets

    base = presets["three_focus_red"]
    out = []
    for vis, scene in (("visible", THREE), ("invisible", INVISIBLE)):
        for mode in ("mean", "closest"):
            for s in range(profile.seeds_table if seeds is None else seeds):
                out.append(dataclasses.replace(base, name=f"three_modes_{vis}_{mode}", scene=scene, seed=s,
                                               modes=ModeSchedule.fixed(mode), length=profile.length(400)))  # fmt: skip
    return out


def summary_table(table: pd.DataFrame, by: Sequence[str], cols: Sequence[str]) -> pd.DataFrame:
    """Mean and sd over seeds (ddof 1) of `cols` per group of `by`; <col>_mean, <col>_sd."""
    g = table.groupby(list(by), sort=False)[list(cols)]
    mean, sd = g.mean(), g.std(ddof=1)
    return pd.DataFrame({f"{c}_{s}": part[c] for c in cols for s, part in (("mean", mean), ("sd", sd))}).reset_index()


def growing_specs(K: int, profile, length: int = 305) -> list:
    """Every ball of GROWING's first K as the target in turn (needs one-hot), the profile's seeds, `length`
    steps under the profile (three_focus's), the ideal condition's sensing."""
    from .needs import ConstantNeeds
    from .trial import TrialSpec

    scene = SceneConfig.static(**{n: GROWING[n] for n in ball_names(K)})
    return [TrialSpec(f"growing_{K}_{ball}", scene, length=profile.length(length), target=k,
                      other=(k + 1) % K, needs=ConstantNeeds(tuple(float(i == k) for i in range(K))), seed=s,
                      condition="ideal")
            for k, ball in enumerate(ball_names(K)) for s in range(profile.seeds)]  # fmt: skip


def run_growing(profile, models_by_K: Mapping[int, tuple]) -> tuple[dict, dict]:
    """Run growing_specs for every K with its model, one batch per K: ({K: logs}, {K: agent-steps/s})."""
    from .trial import run_trials

    logs, speed = {}, {}
    for K, (vae, focus) in models_by_K.items():
        specs = growing_specs(K, profile)
        t0 = time.perf_counter()
        logs[K] = run_trials(specs, vae=vae, focus=focus, progress=False)
        speed[K] = sum(s.length for s in specs) / (time.perf_counter() - t0)
    return logs, speed


def growing_table(logs_by_K: Mapping[int, Sequence[pd.DataFrame]], errors: pd.DataFrame, speed: Mapping[int, float],
                  reach_steps: int = REACH_STEPS) -> pd.DataFrame:  # fmt: skip
    """One row per K: the model's held-out coordinate error (mean over balls, and the worst ball's p95, px),
    the share of trials (every ball as target x seeds) reaching within `reach_steps`, the median reach step,
    the median final reach error (px), the mean final perception error and OPM of the non-target balls, and
    the run's agent-steps/s (whole run_trials, one batch per K)."""
    rows = []
    for K, logs in logs_by_K.items():
        t = pd.DataFrame([_trial_row(log) for log in logs])
        steps = t["reach_step"].to_numpy(dtype=float)
        e = errors[errors["K"] == K]
        rows.append({"K": K, "coord_error_mean_px": float(e["mean_px"].mean()),
                     "coord_error_worst_p95_px": float(e["p95_px"].max()),
                     "trials": len(t), "reached_share": float(np.mean(steps <= reach_steps)),
                     "median_reach_step": float(np.nanmedian(steps)) if np.isfinite(steps).any() else np.nan,
                     "median_reach_error_px": float(t["reach_error_px"].median()),
                     "others_error_px": float(t["others_error_px"].mean()), "others_opm": float(t["others_opm"].mean()),
                     "agent_steps_per_s": float(speed[K])})  # fmt: skip
    return pd.DataFrame(rows)
