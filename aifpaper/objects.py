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
from .analysis import prose
from .analysis.fragility import FRAGILE, counted, is_fragile
from .analysis.tables import fragile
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


BUNDLES = {3: paths.data("three"), 4: paths.data("four")}
"""The shipped K-object bundles by K (K = 2 is data/ideal/): train(3, BUNDLES[3]) and train(4, BUNDLES[4])."""
CALIBRATED3 = paths.data("three-calibrated")
"""The calibrated K = 3 bundle (build_calibrated3)."""


GRID3_PX = (2.0, 3.0, 4.0, 6.0)
"""The sigma grid of the K = 3 calibration, px (the K = 2 model needed 5.52 px; three balls relax slower at
the same noise, so the grid reaches lower)."""


def build_calibrated3(out: str | Path | None = None, progress: bool = True) -> dict:
    """The calibrated model's recipe applied to K = 3: data/three/'s encoder, its decoder retrained under
    coordinate noise (data/calibrated/'s recipe: epochs, frames, seed) on the first frames of data/three/'s
    training set; writes the bundle (default CALIBRATED3, data/three/'s focus sets beside it) and returns its
    card.

    The calibration is the two-ball one's: sigma_px is chosen (vae.calibrated.calibrate_sigma, on GRID3_PX)
    so that the per-step visual relaxation rate at the baseline preset equals the original's baseline mean,
    the mechanistic statistic data/calibrated/ was matched to (a per-ball rate, so it applies to any K; the
    original has no three-ball log to give another). The card lists the grid, the K = 2 model's sigma and
    rate beside it, and the per-step gain of every K = 3 preset at the decoder's lambda_max.
    """
    import torch

    from . import vae as V
    from .dataset import collect
    from .stability import preset_gains, visual_gain
    from .trial import presets

    t0 = time.perf_counter()
    out = CALIBRATED3 if out is None else out
    two = V.read_card(paths.data("calibrated"))
    base, focus = V.load_vae(BUNDLES[3]), V.load_focus(BUNDLES[3])
    cfg = dataset_config(3)
    frames = collect(cfg, progress=progress).subset(slice(0, two["recipe"]["n_frames"]))
    baseline = presets["precision_baseline"].params
    target = two["calibration"]["target_rate"]
    cal = V.calibrated.calibrate_sigma(base, frames, focus, target, visual_gain(baseline, 1.0), GRID3_PX,
                                       V.calibrated.NoiseRecipe(**two["recipe"]), progress=progress)  # fmt: skip
    rates = [g["rate"] for g in cal["grid"]]
    if not min(rates) <= target <= max(rates):
        raise ValueError(f"the target rate {target:.4f} is outside the grid's rates {rates}: widen GRID3_PX")
    recipe = V.calibrated.NoiseRecipe(**(two["recipe"] | {"sigma_px": round(cal["sigma_px"], 2)}))
    vae, hist = V.calibrated.retrain_decoder(base, frames, recipe, progress=progress)
    gain = V.calibrated.coordinate_gain(vae, focus)
    stab = preset_gains(gain["lambda_max"], [n for n in presets if n.startswith("three_")])
    card = {
        "description": "the thesis-calibrated recipe for K = 3 balls: the K = 3 model's encoder, its decoder "
        f"retrained under {recipe.sigma_px} px of coordinate-latent noise, chosen as for data/calibrated/ so "
        "that the per-step visual relaxation rate at the baseline matches the original's baseline runs",
        "recipe": dataclasses.asdict(recipe),
        "base_model": "data/three/model.pt (its encoder, unchanged)",
        "dataset": {"train": dataclasses.asdict(cfg) | {"n_frames_used": recipe.n_frames}},
        "calibration": {
            "statistic": "per-step visual relaxation rate at the precision_baseline preset's parameters, "
            "visual_gain(params, relax_jtj) as in fit.build_calibrated",
            "grid": cal["grid"],
            "sigma_px": recipe.sigma_px,
            "target_rate": target,
            "model_rate": visual_gain(baseline, gain["relax"]),
            "sigma_px_k2": two["recipe"]["sigma_px"],
            "model_rate_k2": two["calibration"]["model_rate"],
            "relax_jtj": gain["relax"],
            "lambda_max_jtj": gain["lambda_max"],
            "preset_gains": stab.to_dict("records"),
            "max_preset_gain": float(stab["gain"].max()),
        },
        "history": hist,
        "wall_time_s": time.perf_counter() - t0,
        "machine": f"CPU, {torch.get_num_threads()} torch threads",
    }
    selection = "data/three/'s focus sets, unchanged: encoder means of centred frames, and the encoder is the same"
    focus_card = {"selection": selection, "radius_px": V.read_card(BUNDLES[3])["focus"]["radius_px"]}
    return V.save_vae(vae, out, card, focus=focus, focus_card=focus_card)


# -- notebook 09: the K-object models, focus, the attention cycle, mean vs closest, growing K ----------------
REACH_STEPS = 250
"""Notebook 09's bar: a focus trial reaches its ball (within metrics.REACH_PX of the centre) within this many
steps, in at least SEED_FRACTION of the seeds."""
SEED_FRACTION = 0.8
"""Share of the seeds that must reach (4 of 5)."""
FOCUS = ("three_focus_red", "three_focus_blue", "three_focus_green")
"""The three focus presets, by ball."""
CONDITIONS = ("ideal3", "ideal3+async", "thesis3")
"""The conditions of notebook 09's focus and cycle trials: the K = 3 model, plus stale proprioception, and the
thesis condition's ingredients for K = 3 (the calibrated K = 3 decoder and stale proprioception)."""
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
    """Per ball of a frame set: its frames, and the fractions of them with the ball out of view and overlapping
    another ball."""
    from .dataset import summary

    s = summary(frames)
    K = frames.visible.shape[1]
    return pd.DataFrame({"ball": ball_names(K), "frames": len(frames), "out_of_view": s["out_of_view"],
                         "overlapping": s["overlapping_per_ball"]})  # fmt: skip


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
    """One row per log (its condition and seed) and attention phase of the cycle (phases shorter than
    `min_steps` left out): the attended ball, its distance from the centre at the phase's start, smallest and
    end (px), steps into the phase until it is reached (None: never), whether the camera turned toward it
    (closer at the end, or reached), and each ball's mean perception error over the phase (err_<ball>_px,
    DEFINITION) and its OPM over the phase (opm_<ball>, 1/px)."""
    rows = []
    for log in logs:
        K = len(log.attrs["spec"]["scene"]["balls"])
        for i, (a, b, j) in enumerate(p for p in metrics.phases(log) if p[1] - p[0] >= min_steps):
            r = metrics.radial(log, j, "true")[a:b]
            reached = metrics.steps_to_reach(log, j, a, b)
            row = {"condition": log.attrs["condition"], "seed": log.attrs["seed"], "phase": i,
                   "attended": colors.NAMES[j], "start_step": a + 1, "r_start_px": float(r[0]),
                   "r_min_px": float(r.min()), "r_end_px": float(r[-1]),
                   "reached_after": reached, "turned": bool(r[-1] < r[0] or reached is not None)}  # fmt: skip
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


def run_modes(profile, vjp_scale: float = 1.0) -> pd.DataFrame:
    """Mean vs closest for K = 2 (the thesis presets modes_<layout>_<mode>, ideal) and K = 3 (mode_specs,
    ideal3), the profile's seeds: trial_table's rows with K, layout and mode columns. vjp_scale: the agents'
    AgentParams.vjp_scale (analysis.LAST_BIT for the perturbed replicate of mode_claims' verdicts)."""
    from .analysis import perturbed, run_presets
    from .trial import run_trials

    names = [f"modes_{v}_{m}" for v in ("visible", "invisible") for m in ("mean", "closest")]
    two = run_presets(names, profile, n_seeds=profile.seeds, condition="ideal", vjp_scale=vjp_scale)
    specs = [perturbed(s, vjp_scale) for s in mode_specs(profile, seeds=profile.seeds)]
    three: dict[str, list] = {}
    for spec, log in zip(specs, run_trials(specs, progress=False)):
        three.setdefault(spec.name, []).append(log)
    out = pd.concat([trial_table(two).assign(K=2), trial_table(three).assign(K=3)], ignore_index=True)
    parts = out["trial"].str.split("_")
    return out.assign(layout=parts.str[-2], mode=parts.str[-1])


MODE_CLAIMS = (
    ("mean holds the target without drift: reach error larger under closest", "reach_error_px", "closest", "mean"),
    ("closest keeps the unattended balls: their final perception error larger under mean", "others_error_px",
     "mean", "closest"),
    ("closest keeps the unattended balls: their OPM larger under closest", "others_opm", "closest", "mean"),
)  # fmt: skip
"""Thesis §5.3's findings as claims (text, metric, the mode it says is larger, the other mode)."""


def mode_claims(table: pd.DataFrame) -> pd.DataFrame:
    """Each MODE_CLAIMS row decided (analysis.claims.verdict) per K and layout: the two modes' means over
    seeds and the verdict."""
    from .analysis.claims import SeedStats, verdict

    rows = []
    for (K, layout), g in table.groupby(["K", "layout"], sort=False):
        for text, metric, larger, smaller in MODE_CLAIMS:
            a = SeedStats.of(g.loc[g["mode"] == larger, metric])
            b = SeedStats.of(g.loc[g["mode"] == smaller, metric])
            rows.append({"K": K, "layout": layout, "claim": text, "metric": metric, f"{larger}_mean": a.mean,
                         f"{smaller}_mean": b.mean, "verdict": verdict(a, b)})  # fmt: skip
    cols = ["K", "layout", "claim", "metric", "mean_mean", "closest_mean", "verdict"]
    return pd.DataFrame(rows)[cols]


# -- notebook 09's text, from its tables: computed here, worded by notebooks/templates/09_*.md.j2 -----------
def _words(name: str, values: Mapping) -> str:
    """The template `name` (analysis.prose.render) filled with `values`, less the newline that ends its file."""
    return prose.render(name, values).removesuffix("\n")


def model_text(errors: pd.DataFrame, coverage: pd.DataFrame, card: Mapping) -> str:
    """The K = 3 model in words: its training, held-out errors per ball (errors, K = 3 rows) and coverage.
    Worded by notebooks/templates/09_model.md.j2."""
    e = errors[errors["K"] == 3]
    values = {
        "balls": [{"ball": r.ball, "mean": r.mean_px, "p95": r.p95_px} for r in e.itertuples()],
        "coverage": [{"ball": r.ball, "out_of_view": 100 * r.out_of_view, "overlapping": 100 * r.overlapping}
                     for r in coverage.itertuples()],
        "frames": int(card["dataset"]["train"]["n_frames"]), "latent_dim": card["latent_dim"],
        "epochs_run": card["epochs_run"], "minutes": card["wall_time_s"] / 60, "machine": card["machine"],
        "held_min": int(e["frames"].min()), "held_max": int(e["frames"].max()),
        "within": (e["mean_px"] <= 1).all() and (e["p95_px"] <= 2).all(),
        "coverage_frames": int(coverage["frames"].iloc[0]),
    }  # fmt: skip
    return _words("09_model", values)


def focus_text(checks: pd.DataFrame, table: pd.DataFrame | None = None, reach_steps: int = REACH_STEPS) -> str:
    """The focus check per condition and ball in words (focus_checks' table) and, given trial_table's table,
    each condition's final perception errors. Worded by notebooks/templates/09_focus.md.j2."""
    conds = []
    for cond, g in checks.groupby("condition", sort=False):
        balls = [{"ball": r.ball, "reached": r.reached, "seeds": r.seeds, "median": r.median_reach_step}
                 for r in g.itertuples()]  # fmt: skip
        seeds = int(g["seeds"].max())
        ok = g["ok"].all()
        c = {"c": cond, "balls": balls, "ok": ok, "short": None if ok else list(g.loc[~g["ok"], "ball"]),
             "need": math.ceil(SEED_FRACTION * seeds), "seeds": seeds, "final": None}  # fmt: skip
        if table is not None:
            t = table[table["condition"] == cond]
            c["final"] = {"target": t["perception_error_px"].mean(), "others": t["others_error_px"].mean(),
                          "worst": t["others_error_px"].max()}  # fmt: skip
        conds.append(c)
    values = {"conditions": conds, "reach_px": metrics.REACH_PX, "reach_steps": reach_steps}
    return _words("09_focus", values)


def calibrated_text(card: Mapping, base_card: Mapping) -> str:
    """The calibrated K = 3 model in words (its card, and data/three/'s card as base_card). Worded by
    notebooks/templates/09_calibrated.md.j2."""
    cal, r = card["calibration"], card["recipe"]
    values = {
        "epochs": r["epochs"], "n_frames": r["n_frames"], "sigma_px": r["sigma_px"], "seconds": card["wall_time_s"],
        "mse": card["history"]["epochs"][-1]["train_mse"], "base_minutes": base_card["wall_time_s"] / 60,
        "target": cal["target_rate"], "rate": cal["model_rate"],
        "grid": [{"sigma_px": g["sigma_px"], "rate": g["rate"]} for g in cal["grid"]],
        "sigma_px_k2": cal["sigma_px_k2"], "lambda_max": cal["lambda_max_jtj"], "max_gain": cal["max_preset_gain"],
        "below": cal["max_preset_gain"] < 1,
    }  # fmt: skip
    return _words("09_calibrated", values)


def cycle_text(cycle: pd.DataFrame) -> str:
    """The attention cycle in words, per condition (cycle_table's table). Worded by
    notebooks/templates/09_cycle.md.j2."""
    conds = []
    for cond, c in cycle.groupby("condition", sort=False):
        phases = []
        for (i, ball), g in c.groupby(["phase", "attended"], sort=False):
            others = [col for col in c.columns if col.startswith("err_") and col != f"err_{ball}_px"]
            err = g[others].to_numpy()
            phases.append({"phase": i + 1, "ball": ball, "start": int(g["start_step"].iloc[0]),
                           "turned": int(g["turned"].sum()), "seeds": len(g),
                           "reached": g["reached_after"].notna().sum(), "median": g["reached_after"].median(),
                           "worst": err.max(), "mean": err.mean()})  # fmt: skip
        ok = bool(c["turned"].all()) and bool(c["reached_after"].notna().all())
        conds.append({"c": cond, "ok": ok, "phases": phases})
    return _words("09_cycle", {"conditions": conds})


def modes_text(claims: pd.DataFrame, table: pd.DataFrame, mean_pixels: np.ndarray) -> str:
    """Mean vs closest with two and three balls in words (mode_claims' and run_modes' tables; mean_pixels:
    vae.mean_intentions(...)["pixels"] of the K = 3 model, (K, K, 2) px). Worded by
    notebooks/templates/09_modes.md.j2."""
    groups = []
    for (K, layout), g in claims.groupby(["K", "layout"], sort=False):
        rows = [{"what": r.claim.split(": ")[1], "mean": r.mean_mean, "closest": r.closest_mean, "verdict": r.verdict,
                 "fragile": is_fragile(getattr(r, "fragile", False)), "perturbed": getattr(r, "verdict_perturbed", "")}
                for r in g.itertuples()]  # fmt: skip
        groups.append({"K": K, "layout": layout, "claims": rows})
    sure = claims.assign(verdict=[counted(r["verdict"], r.get("fragile", False)) for r in claims.to_dict("records")])
    two, three = (sure[sure["K"] == K].set_index(["layout", "claim"])["verdict"] for K in (2, 3))
    checked = "fragile" in claims
    values = {
        "groups": groups, "mark": FRAGILE, "same": int(((two == three.reindex(two.index)) & (two != FRAGILE)).sum()),
        "verdicts": len(two), "checked": checked, "fragile": fragile(claims) if checked else "",
        "hidden": [float(np.linalg.norm(mean_pixels[0, k] - mean_pixels[0, 0])) for k in (1, 2)],
    }  # fmt: skip
    return _words("09_modes", values)


_BARS = ("coordinate", "reach", "final")
"""growing_text's bars, by the template's key (09_growing.md.j2 names them; the keys sort as the names do)."""


def growing_text(table: pd.DataFrame, reach_steps: int = REACH_STEPS) -> str:
    """What changes as K grows (growing_table's table), and the first bar that breaks. Worded by
    notebooks/templates/09_growing.md.j2."""
    t = table.set_index("K")
    Ks = list(t.index)
    cols = ["coord_error_mean_px", "coord_error_worst_p95_px", "reached_share", "median_reach_step",
            "median_reach_error_px", "others_error_px", "others_opm", "agent_steps_per_s"]  # fmt: skip
    bars = {
        "coordinate": t["coord_error_worst_p95_px"] <= 2.0,
        "reach": t["reached_share"] >= SEED_FRACTION,
        "final": t["median_reach_error_px"] <= metrics.REACH_PX,
    }
    broken = [(next(K for K in Ks if not ok[K]), bar) for bar, ok in bars.items() if not ok.all()]
    # the timings are left out: one run on a shared machine, in batches of K x seeds trials
    worse = {
        "coord_error_mean_px": t["coord_error_mean_px"],
        "coord_error_worst_p95_px": t["coord_error_worst_p95_px"],
        "median_reach_step": t["median_reach_step"],
        "median_reach_error_px": t["median_reach_error_px"],
        "others_error_px": t["others_error_px"],
        "others_opm": -t["others_opm"],
    }
    change = {col: (v.iloc[-1] - v.iloc[0]) / abs(v.iloc[0]) for col, v in worse.items()}
    col, rel = max(change.items(), key=lambda kv: kv[1])
    values = {
        "Ks": Ks, "rows": {c: [t.loc[K, c] for K in Ks] for c in cols}, "reach_steps": reach_steps,
        "seed_pct": 100 * SEED_FRACTION, "broken": {"K": min(broken)[0], "bar": min(broken)[1]} if broken else None,
        "grows": rel > 0, "worse": col, "worse_pct": 100 * rel,
    }  # fmt: skip
    return _words("09_growing", values)
