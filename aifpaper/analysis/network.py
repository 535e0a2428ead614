"""The thesis's own network (notebook 08): how the ResNet VAE, trained by the thesis recipe, perceives.

The thesis network (encoder="resnet", decoder="resnet", 9.43 M parameters; aifpaper train --thesis) is too
large to ship (38 MB of weights) and too slow to train here to the thesis's 250 epochs. What ships instead is
its record, data/thesis-network.json, written by `record` from a bundle of it (aifpaper train --record DIR):

- its training: the recipe, epochs run, wall time, machine, and the held-out coordinate error per ball after
  every epoch (its card and history);
- its perception: the statistics vector (calibration.statistics_vector) of our fit-set counterpart trials
  (fit.fit_set_trials' specs) run with its own encoder and decoder under the `thesis-relax` sensing (stale
  proprioception, no injected encoder error: its first encodings are its own) and the original's focus sets
  built on its encoder, the fit's loss against the original's fit set, and lambda_max(J^T J), its centre gain.

So notebook 08 can answer, from the committed record, whether the thesis's own architecture trained as the
thesis trained it shows the original's gain, reach and encoder error.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path

import numpy as np
import pandas as pd

from .. import calibration
from ..plumbing import atomic, paths
from .factors import with_vector

RECORD = paths.data("thesis-network.json")
"""The committed record of the thesis network (written by `save`)."""
CONDITION = "thesis-relax"
"""Whose sensing the network's statistics are measured under: stale proprioception, no encoder error."""
BUDGET_HOURS = 3.0
"""CPU hours of training this project gives the thesis network (aifpaper train --thesis --max-minutes,
--stop-after-epoch, --resume); a run stops at the last epoch boundary inside them."""
SEEDS = (0,)
"""Seeds of the fit-set counterpart trials (one: the ResNet steps many times slower than the shipped models)."""


def record(
    bundle: str | Path, seeds=SEEDS, length: int | None = None, gain_rows: int = 32, progress: bool = True
) -> dict:
    """The record of a thesis-network bundle (a folder written by aifpaper train --thesis): its training and
    its perception, as described in the module docstring. length: of each trial (default fit.LENGTH);
    gain_rows: focus-set rows per object at which lambda_max(J^T J) is measured (coordinate_gain's n)."""
    import time

    from .. import fit
    from ..condition import original_focus
    from ..vae import load_focus, load_vae, read_card, read_history
    from ..vae.calibrated import coordinate_gain

    t0 = time.perf_counter()
    vae, own = load_vae(bundle), load_focus(bundle)
    if vae.config.encoder != "resnet" or vae.config.decoder != "resnet":
        raise ValueError(
            f"{bundle}: a {vae.config.encoder} encoder and {vae.config.decoder} decoder, not the thesis network "
            "(encoder and decoder 'resnet'; aifpaper train --thesis)"
        )
    focus = original_focus(own, vae.config.n_coord)
    if progress:
        print(f"running the fit-set counterpart trials with {bundle} under {CONDITION} (seeds {list(seeds)})")
    stats = fit.run_point(vae, focus, CONDITION, seeds=seeds, length=length or fit.LENGTH)
    card, history = read_card(bundle), read_history(bundle)
    return {
        "what": "the thesis network (encoder and decoder 'resnet') trained by the thesis recipe on this CPU; its "
        f"perception measured under {CONDITION} sensing with the original's focus sets (aifpaper.analysis.network)",
        "parameters": sum(p.numel() for p in vae.parameters()),
        "decoder_vjp_ms_batch1_1thread": card.get("decoder_vjp_ms_batch1_1thread"),
        "training": {
            k: card.get(k)
            for k in (
                "description",
                "epochs_planned",
                "epochs_run",
                "stopped_early",
                "wall_time_s",
                "machine",
                "torch",
                "config",
                "validation",
            )
        },  # fmt: skip
        "history": [
            {k: e[k] for k in ("epoch", "train_loss", "val_loss", "val_err_mean", "val_err_p95", "seconds")}
            for e in history["epochs"]
        ],  # fmt: skip
        "condition": CONDITION,
        "seeds": list(seeds),
        "lambda_max_jtj": coordinate_gain(vae, focus, n=gain_rows)["lambda_max"],
        "statistics": stats,
        "loss": calibration.fit_loss(stats, calibration.fit_vector()),
        "wall_time_s": time.perf_counter() - t0,
    }


def save(rec: Mapping, path: str | Path = RECORD) -> Path:
    """Write a record (atomically) as indented JSON; returns the path."""
    path = Path(path)
    atomic.write_text(path, json.dumps(rec, indent=1, allow_nan=True) + "\n")
    return path


def load(path: str | Path = RECORD) -> dict:
    """The committed record (a ValueError naming the file and how to write it when it is missing)."""
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"{path} is missing: write it with `aifpaper train --record DIR` from a thesis-network "
                         "bundle (aifpaper train --thesis --out DIR)")  # fmt: skip
    return json.loads(path.read_text())


def training_table(rec: Mapping) -> pd.DataFrame:
    """One row per epoch: train and held-out loss, held-out mean and p95 coordinate error per ball (px), and
    the epoch's wall time (s)."""
    rows = []
    for e in rec["history"]:
        (mr, mb), (pr, pb) = e["val_err_mean"], e["val_err_p95"]
        rows.append({"epoch": e["epoch"], "train_loss": e["train_loss"], "val_loss": e["val_loss"],
                     "red_mean_px": mr, "blue_mean_px": mb, "red_p95_px": pr, "blue_p95_px": pb,
                     "seconds": e["seconds"]})  # fmt: skip
    return pd.DataFrame(rows)


def beside(stats: pd.DataFrame, rec: Mapping, name: str = "thesis network") -> pd.DataFrame:
    """The statistics table of notebook 08 (factors.statistics_table) with the network's vector as one more
    column, and its ratio to the original's fit set (factors.with_vector)."""
    return with_vector(stats, name, rec["statistics"])


NEAR = ("relax_target_1-2", "relax_target_2-3", "relax_target_3-5")
"""The relaxation-profile bins (belief error 1-5 px) where the original's vision still corrected the belief."""
FAR = ("relax_target_5-8", "relax_target_8-12", "relax_target_12-20")
"""The bins (5-20 px) beyond its reach."""


def summary(rec: Mapping, stats: pd.DataFrame, losses: pd.DataFrame, lams: Mapping[str, float]) -> dict:
    """The numbers notebook 08's thesis-network paragraph states (notebooks/templates/08_thesis_network.md.j2):
    training (epochs, hours, held-out errors per ball, px), centre gain beside the fitted and ideal models'
    (lams: stability.model_lambdas()), the mean relaxation rate per step in the NEAR and FAR bins and the first
    encoding's median error (px) beside the original fit set's, and the fit loss beside the other vectors'
    (losses: factors.loss_table of `beside(stats, rec)`)."""
    tr = rec["training"]
    (red, blue) = tr["validation"]["per_ball"]
    v = rec["statistics"]
    orig = dict(zip(stats["statistic"], stats["fit"]))
    loss = dict(zip(losses["vector"], losses["loss"]))
    mean = lambda d, keys: float(np.nanmean([d[k] for k in keys]))  # noqa: E731
    out = {
        "epochs": tr["epochs_run"], "planned": tr["epochs_planned"], "hours": tr["wall_time_s"] / 3600,
        "red_mean": red["mean"], "blue_mean": blue["mean"], "red_p95": red["p95"], "blue_p95": blue["p95"],
        "first_epoch_mean": float(np.mean(rec["history"][0]["val_err_mean"])),
        "budget": BUDGET_HOURS,
        "lam": rec["lambda_max_jtj"], "lam_fitted": lams["fitted"], "lam_ideal": lams["ideal"],
        "lam_ratio": rec["lambda_max_jtj"] / lams["fitted"],
        "near": mean(v, NEAR), "near_original": mean(orig, NEAR),
        "far": mean(v, FAR), "far_original": mean(orig, FAR),
        "first_median": v["first_error_median_px"], "first_median_original": orig["first_error_median_px"],
        "loss": loss["thesis network"], "loss_thesis": loss["thesis"], "loss_ideal": loss["ideal"],
        "loss_check": loss["original check set"], "condition": rec["condition"],
    }  # fmt: skip
    out["within_thesis_bar"] = max(out["red_mean"], out["blue_mean"]) <= 2.0
    out["closer_than_thesis"] = out["loss"] < out["loss_thesis"]
    return out
