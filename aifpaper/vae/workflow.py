"""One training workflow: collect -> train -> held-out errors -> card -> focus sets -> bundle (train_and_save)."""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from . import files
from .train import coordinate_errors, train


def mean_intentions(vae, focus) -> dict:
    """The mean-mode visual intention of each object decoded as an image, and where it puts every object.

    Returns {"images": (K, 3, H, W), "pixels": (K, K, 2)}: pixels[i, k] is object k's position (px) in the
    intention "object i is centred".
    """
    import torch

    from ..camera import latent_to_pixels

    K = len(focus)
    means = torch.stack([torch.as_tensor(f, dtype=torch.float32).mean(0) for f in focus])
    with torch.no_grad():
        images = vae.decode(means).clamp(0, 1).numpy()
    return {"images": images, "pixels": latent_to_pixels(means[:, : 2 * K].reshape(K, K, 2)).numpy()}


HELD_OUT = {"n_frames": 2000, "seed": 12345}
"""The freshly rendered held-out frames every VAE is evaluated on (never used in training)."""


CARRIED_CARD_FIELDS = ("description", "experiments", "experiments_protocol", "prior_variance_comparison")
"""Card fields a retraining of the shipped recipe keeps from the shipped card: they say why the recipe was
chosen (the experiments behind it), not what one training run measured."""


def colour_centroid(image: np.ndarray, channel: int, margin: float = 0.3) -> tuple[float, float, int]:
    """(u, v, n) of the pixels of an image (3, H, W) in [0, 1] whose `channel` exceeds both others by more
    than `margin`: their mean position (px, pixel i covering [i, i + 1)) and count; (NaN, NaN, 0) when there
    are none."""
    others = np.delete(image, channel, axis=0).max(0)
    rows, cols = np.nonzero(image[channel] - others > margin)
    return (float(cols.mean()) + 0.5, float(rows.mean()) + 0.5, len(rows)) if len(rows) else (np.nan, np.nan, 0)


def _card_centroid(image: np.ndarray, channel: int) -> list | None:
    """colour_centroid as the card records it: [u, v, n] to 0.1 px, None when the ball is not drawn."""
    u, v, n = colour_centroid(image, channel)
    return [round(u, 1), round(v, 1), int(n)] if n else None


def _decoder_vjp_ms(vae, repeats: int = 100) -> float:
    """Median wall time of one decoder forward + VJP (vae.decoder_vjp) at batch 1 on one torch thread, ms."""
    import time

    import torch

    from .model import decoder_vjp

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        z, image = torch.zeros(1, vae.latent_dim), torch.zeros(1, 3, vae.config.image_size, vae.config.image_size)
        decoder_vjp(vae.decoder, z, image)  # warm-up
        secs = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            decoder_vjp(vae.decoder, z, image)
            secs.append(time.perf_counter() - t0)
    finally:
        torch.set_num_threads(threads)
    return 1000 * float(np.median(secs))


def training_card(model, history: Mapping, frames, data_cfg, description: str, carry: Mapping | None = None):
    """The model card of one training run of `model` on `frames` (collected by DatasetConfig `data_cfg`), and
    its focus sets: (card, focus sets, radii px) for vae.save_vae(..., focus=..., focus_card={"radius_px"}).

    The card has the fields of the shipped one: dataset (train, split, held-out configs), epochs planned and
    run, stopped_early, wall_time_s (s), machine, torch, validation (coordinate errors on the HELD_OUT frames,
    px, and whether they meet the bar mean <= 1 px, p95 <= 2 px per ball), final_split_val (the last epoch's
    row of the history), decoder_vjp_ms_batch1_1thread (ms), mean_intention (per focus set: column means, the
    pixel position of every object in latent units -> px, and the decoded balls' colour centroids [u, v, n]);
    `carry` adds fields kept from another card (CARRIED_CARD_FIELDS for a retraining of the shipped recipe).
    """
    import platform

    import torch

    from ..dataset import DatasetConfig, collect

    cfg = model.config
    held_cfg = DatasetConfig(**HELD_OUT, balls=data_cfg.balls, radii=data_cfg.radii)  # the model's own balls
    per = coordinate_errors(model, collect(held_cfg, progress=False))["per_ball"]
    sets, radii = files.build_focus_sets(model, frames)
    mi = mean_intentions(model, sets)
    colours = {"red": 0, "green": 1, "blue": 2}
    balls = [b for b in data_cfg.balls if b in colours]
    vf = cfg.val_fraction
    card = {
        "description": description,
        "dataset": {
            "train": dataclasses.asdict(data_cfg) | {"n_frames": len(frames)},
            "train_split": f"{100 * (1 - vf):g}% / {100 * vf:g}% by seed {cfg.seed}",
            "held_out": dataclasses.asdict(held_cfg),
        },
        "epochs_planned": cfg.epochs,
        "epochs_run": len(history["epochs"]),
        "stopped_early": bool(history.get("stopped_early", False)),
        "wall_time_s": history["wall_s"],
        "machine": f"{platform.machine()}, torch.set_num_threads({torch.get_num_threads()}), CPU",
        "torch": torch.__version__,
        "validation": {
            "frames": f"held-out DatasetConfig(n_frames={held_cfg.n_frames}, seed={held_cfg.seed}), visible balls only",
            "per_ball": per,
            "units": "pixels, |latent_to_pixels(encoder mean) - true clipped projection|",
            "bar": "mean <= 1.0 px and p95 <= 2.0 px per ball",
            "meets_bar": all(p["n"] > 0 and p["mean"] <= 1.0 and p["p95"] <= 2.0 for p in per),
        },
        "final_split_val": history["epochs"][-1],
        "decoder_vjp_ms_batch1_1thread": _decoder_vjp_ms(model),
        "mean_intention": {
            f"focus_{k}": {
                "column_mean": torch.as_tensor(s).mean(0).tolist(),
                "latent_px": mi["pixels"][k].tolist(),
                **{f"decoded_{b}_centroid_u_v_npx": _card_centroid(mi["images"][k], colours[b]) for b in balls},
            }
            for k, s in enumerate(sets)
        },
    }
    return card | dict(carry or {}), sets, radii


def state_folder(out: str | Path) -> Path:
    """Where train_and_save keeps the resumable training state of the bundle `out` between invocations:
    build/train/<bundle name>-<the first 12 hex digits of the SHA-256 of its absolute path>/ (paths.build, so
    $AIFPAPER_BUILD moves it), holding train_state.pt and checkpoint.pt (vae.train's out_dir). It lies outside
    the bundle, which save_vae writes into a temporary folder and renames at the end, and outside data/."""
    import hashlib

    from ..plumbing import paths
    from .files import bundle

    d = bundle(out).resolve()
    return paths.build("train", f"{d.name}-{hashlib.sha256(str(d).encode()).hexdigest()[:12]}")


def train_and_save(cfg, data_cfg, out: str | Path, description: str, carry: Mapping | None = None,
                   progress: bool = True, history_epochs=(), resume: bool = False,
                   max_minutes: float | None = None, stop_after_epoch: int | None = None):  # fmt: skip
    """Train the VAE config `cfg` on the frames of DatasetConfig `data_cfg` and write the whole bundle `out`
    (weights, training_card, history, focus sets) at once: (model, history, card as written).

    The target is checked before any frame is rendered (vae.files.check_target: never data/ or another
    model's folder), so a bad `out` fails in seconds, not after hours of training. history_epochs: epochs
    whose reconstructions the history keeps (notebook 02's figure). carry: card fields kept from another card.

    The training state is written after every epoch into state_folder(out) (build/train/<name>-<hash>/).
    resume: continue from it when it is there (same config and frames, else ValueError naming what differs;
    start from scratch when there is none); without resume an earlier state is replaced. max_minutes: stop
    after the first epoch that ends past this many minutes of this invocation's training; the bundle is then
    written with the epochs run (card: stopped_early) and the state is kept, so a later resume continues to
    cfg.epochs. stop_after_epoch: train no epoch past this one (vae.train); with resume from a state at or
    past it, the bundle of that state is written without training. A run that completes cfg.epochs deletes its
    state folder once the bundle is written.
    """
    from .. import dataset  # a module attribute: tests replace dataset.collect
    from .train import CHECKPOINT, STATE

    out = files.bundle(out)
    files.check_target(out)
    state = state_folder(out)
    frames = dataset.collect(data_cfg, progress=progress)
    model, history = train(cfg, frames, progress=progress, history_epochs=history_epochs, out_dir=state,
                             max_minutes=max_minutes, resume=resume, stop_after_epoch=stop_after_epoch)  # fmt: skip
    card, sets, radii = training_card(model, history, frames, data_cfg, description, carry)
    written = files.save_vae(model, out, card, history=history, focus=sets, focus_card={"radius_px": radii})
    if not history.get("stopped_early", False):
        for name in (STATE, CHECKPOINT):
            (state / name).unlink(missing_ok=True)
        if state.is_dir() and not any(state.iterdir()):
            state.rmdir()
    return model, history, written
