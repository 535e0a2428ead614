"""Fitting the thesis condition's perception to the original's fit-set statistics.

The perception model has named, physical parameters: the blob decoder's contrast c and width w
(aifpaper.vae.blob: c sets the centre gain, w the capture range), on top of the ingredients that other
statistics of the original already fix (the first-encoding error field, stale proprioception, the original
focus sets; aifpaper.condition). The fit is a grid over (c, w). Each point runs our counterpart of the
original's fit set (the precision baseline at every value of the four Appendix B.2 grids, as the ex8 sweeps,
and focus_moving, as ex4), measures its statistics vector (calibration.statistics_vector) and scores it
against the original fit set's vector (calibration.fit_loss). The point of least loss is the model.

Only fit-set logs of the original are read (calibration.FIT_SET): the statistics, the encoder error field and
the stall fractions. No claim's outcome enters.

`build_calibrated` builds the earlier thesis condition's model (thesis-relax, data/calibrated/): a decoder
retrained so that its per-step visual relaxation rate at the baseline matches the original's baseline runs.
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np
import pandas as pd

from . import calibration, reference
from .plumbing.progress import bar

CONTRASTS = (0.3, 0.5, 0.7, 1.0, 1.4)
"""Grid of the blob contrast c (1 = the ball's full colour at its centre)."""
WIDTHS_PX = (1.5, 2.0, 3.0, 4.0, 6.0, 8.0, 12.0)
"""Grid of the blob width w, px (the balls' apparent radius is about 2.4 px)."""
SEEDS = (0, 1, 2)
"""Seeds of each grid point's trials; the statistics are pooled over them."""
LENGTH = 400
"""Steps per fit trial (the original's precision-sweep logs have about 400 rows)."""


def fit_set_specs(condition: str, length: int = LENGTH, seed: int = 0) -> list[tuple[str, object]]:
    """Our counterpart of the original's fit set under `condition`: [(name, TrialSpec)], the precision baseline
    with each value of each calibration.GRIDS parameter ("<parameter>=<value>", the ex8 sweeps) and focus_moving (ex4),
    `length` steps, seed `seed`."""
    from .trial import presets

    base = dataclasses.replace(presets["precision_baseline"], length=length, seed=seed, condition=condition)
    jobs = []
    for var, values in calibration.GRIDS.items():
        for v in values:
            jobs.append(
                (f"{var}={v:g}", dataclasses.replace(base, params=dataclasses.replace(base.params, **{var: v})))
            )
    moving = dataclasses.replace(presets["focus_moving"], length=length, seed=seed, condition=condition)
    return jobs + [("focus_moving", moving)]


def statistics(logs: dict) -> dict[str, float]:
    """calibration.statistics_vector of fit-set counterpart logs (name -> log, names of fit_set_specs, seeds
    pooled by giving each name a suffix), its pi_vis sweep the pi_vis logs of the first seed."""
    pis = {float(n.removeprefix("pi_vis=")): lg for n, lg in logs.items() if n.startswith("pi_vis=") and "#" not in n}
    return calibration.statistics_vector(logs, pis)


def run_point(vae, focus, condition: str = "thesis", seeds=SEEDS, length: int = LENGTH) -> dict[str, float]:
    """The statistics vector of the fit-set counterpart trials under `condition`, perceiving with `vae` and
    `focus` (every seed of `seeds`, pooled; a log that diverges ends there and counts as it is)."""
    from .trial import run_trials

    jobs = []
    for i, seed in enumerate(seeds):
        jobs += [(name + (f"#{seed}" if i else ""), spec) for name, spec in fit_set_specs(condition, length, seed)]
    logs = run_trials([spec for _, spec in jobs], vae=vae, focus=focus, progress=False, on_divergence="mark")
    return statistics({name: lg for (name, _), lg in zip(jobs, logs)})


def fit_blob(
    contrasts=CONTRASTS, widths_px=WIDTHS_PX, seeds=SEEDS, length: int = LENGTH, progress: bool = True
) -> dict:
    """Fit the blob decoder's (contrast, width) on the grid: returns {"grid": one row per point (contrast,
    width_px, lambda_max, each group's loss, loss), "best": {"contrast", "width_px"}, "statistics": the best
    point's statistics vector, "original": the original fit set's}. Ties go to the first point in grid order.
    The fit set's reference logs are read through aifpaper.reference (reference.root())."""
    from .condition import original_focus, shipped
    from .vae import blob as B
    from .vae.calibrated import coordinate_gain

    target = calibration.fit_vector()
    base, own = shipped("ideal")
    focus = original_focus(own, base.config.n_coord)
    rows, stats = [], {}
    points = [(c, w) for c in contrasts for w in widths_px]
    for c, w in bar(points, enabled=progress, desc="fit (contrast, width)"):
        t0 = time.perf_counter()
        vae = B.blob_vae(base, own, B.Blob(c, w))
        s = run_point(vae, focus, seeds=seeds, length=length)
        loss = calibration.fit_loss(s, target)
        lam = coordinate_gain(vae, focus)["lambda_max"]
        rows.append({"contrast": c, "width_px": w, "lambda_max": lam, **loss, "seconds": time.perf_counter() - t0})
        stats[(c, w)] = s
    grid = pd.DataFrame(rows)
    i = int(np.argmin(grid["loss"].to_numpy()))
    best = (float(grid["contrast"][i]), float(grid["width_px"][i]))
    return {"grid": grid, "best": {"contrast": best[0], "width_px": best[1]}, "statistics": stats[best],
            "original": target, "fit_logs": calibration.split(reference.names())[0]}  # fmt: skip


def build_fitted(out=None, progress: bool = True, **grid) -> dict:
    """Fit the blob decoder (fit_blob; `grid`: its contrasts, widths_px, seeds, length) and write the bundle
    (default data/fitted/, replaced only once the new bundle is complete): the ideal model's encoder, the
    fitted blob decoder, the ideal model's own focus sets. Returns the card, which holds the whole grid with
    its losses, the chosen parameters and the fitted model's statistics beside the original's."""
    from . import vae as V
    from .condition import VAES, shipped
    from .stability import preset_gains

    t0 = time.perf_counter()
    res = fit_blob(progress=progress, **grid)
    base, own = shipped("ideal")
    blob = V.blob.Blob(**res["best"])
    vae = V.blob.blob_vae(base, own, blob)
    col, bg = V.blob.colours(base, own)
    lam = float(res["grid"]["lambda_max"][res["grid"]["loss"].idxmin()])  # measured on the grid already
    card = {
        "description": "the thesis perception model: the ideal model's encoder and a blob decoder whose contrast "
        f"({blob.contrast}) and width ({blob.width_px} px) were fitted on a grid to the original's fit-set "
        "statistics (aifpaper.fit)",
        "base_model": "data/ideal/model.pt (its encoder, unchanged; the blob colours read off its decoder)",
        "blob": dataclasses.asdict(blob),
        "colours": {"balls": col.tolist(), "background": bg.tolist()},
        "fit": {
            "procedure": "grid over contrast x width; each point runs the fit-set counterpart trials "
            "(fit.fit_set_specs) under the thesis condition's sensing for every seed, measures "
            "calibration.statistics_vector and scores it with calibration.fit_loss against the original fit set",
            "fit_logs": res["fit_logs"],
            "groups": {g: list(k) for g, k in calibration.LOSS_GROUPS.items()},
            "ratio_clip": calibration.RATIO_CLIP,
            "seeds": list(grid.get("seeds", SEEDS)),
            "length": grid.get("length", LENGTH),
            "grid": res["grid"].to_dict("records"),
            "best": res["best"],
            "statistics": res["statistics"],
            "original": res["original"],
        },
        "gain_closed_form": V.blob.gain(blob, col, bg, base.config.image_size),
        "lambda_max_jtj": lam,
        "preset_gains": preset_gains(lam).to_dict("records"),
        "wall_time_s": time.perf_counter() - t0,
    }
    out = VAES["fitted"] if out is None else out
    return V.save_vae(vae, out, card, focus=own, focus_card={"selection": "the ideal model's own focus sets "
                      "(the same encoder: encoder means of centred frames)"})  # fmt: skip


# -- the earlier thesis condition (thesis-relax): the calibrated model ----------------------------------
def build_calibrated(out=None, recipe=None, progress: bool = True) -> dict:
    """Train the calibrated model and write its bundle (default data/calibrated/, replaced only once the new
    bundle is complete): returns its card.

    1. Target: the mean per-step relaxation rate of the original's four baseline runs (calibration).
    2. sigma_px: the decoder noise whose per-step visual gain dt (1 - alpha) pi_vis J^T J at the
       original-statistics focus rows equals that rate (vae.calibrated.calibrate_sigma over a grid).
    3. The final decoder at that sigma; card with the calibration statistics, the stability gain of every
       preset, and the focus sets with the original's statistics in the same bundle.
    """
    from . import vae as V
    from .condition import VAES, original_focus, shipped
    from .dataset import DatasetConfig, collect
    from .stability import preset_gains, visual_gain
    from .trial import presets

    t0 = time.perf_counter()
    out = VAES["calibrated"] if out is None else out
    recipe = recipe or V.calibrated.NoiseRecipe(sigma_px=0.0)
    base, own = shipped("ideal")
    focus = original_focus(own, base.config.n_coord)
    cfg = DatasetConfig()
    frames = collect(cfg, progress=progress).subset(slice(0, recipe.n_frames))
    rates = {n: calibration.relaxation_rate(reference.load(n), 0) for n in calibration.BASELINES}
    target = float(np.mean(list(rates.values())))
    params = presets["precision_baseline"].params
    cal = V.calibrated.calibrate_sigma(base, frames, focus, target, visual_gain(params, 1.0), recipe=recipe,
                                       progress=progress)  # fmt: skip
    final = dataclasses.replace(recipe, sigma_px=round(cal["sigma_px"], 2))
    vae, hist = V.calibrated.retrain_decoder(base, frames, final, progress=progress)
    gain = V.calibrated.coordinate_gain(vae, focus)
    stab = preset_gains(gain["lambda_max"])
    card = {
        "description": "the thesis-calibrated model: the ideal model's encoder, its decoder retrained under "
        f"{final.sigma_px} px of coordinate-latent noise, so that the per-step visual relaxation rate at the "
        "baseline matches the original's baseline runs",
        "recipe": dataclasses.asdict(final),
        "base_model": "data/ideal/model.pt (its encoder, unchanged)",
        "dataset": {"train": dataclasses.asdict(cfg) | {"n_frames_used": recipe.n_frames}},
        "calibration": {
            "statistic": "per-step visual relaxation rate, aifpaper.calibration.relaxation_rate",
            "original_baseline_rates": rates,
            "target_rate": target,
            "grid": cal["grid"],
            "sigma_px": final.sigma_px,
            "model_rate": visual_gain(params, gain["relax"]),
            "relax_jtj": gain["relax"],
            "lambda_max_jtj": gain["lambda_max"],
            "preset_gains": stab.to_dict("records"),
            "max_preset_gain": float(stab["gain"].max()),
            "original_statistics": calibration.original_statistics(),
        },
        "history": hist,
        "wall_time_s": time.perf_counter() - t0,
    }
    selection = (
        "the original focus sets' coordinate columns (data/reference/original-focus); free latents = mean free "
        "latents of the ideal model's own focus set of the same object (conditions.original_focus)"
    )
    return V.save_vae(vae, out, card, focus=focus, focus_card={"selection": selection})
