"""Chapter 4: the VAE's layers, training history and latent traversals, the VAE of each profile, and notebook
02's comparison of the VAE of a run with the thesis's (vae_values)."""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence

import numpy as np
import pandas as pd

from ..plumbing import paths
from ..plumbing.profiles import Profile
from ..vae.workflow import colour_centroid
from .prose import NEAR_CENTRE_PX, finite, num, span, xy


def layer_table(model, input_shape: tuple[int, ...]) -> pd.DataFrame:
    """Top-level layers of a network with their output shapes and parameter counts (one forward pass)."""
    import torch

    rows, hooks = [], []
    for name, mod in model.named_children():
        hooks.append(mod.register_forward_hook(
            lambda m, i, o, name=name: rows.append({"layer": name, "type": type(m).__name__,
                                                    "output": tuple(o.shape[1:]),
                                                    "params": sum(p.numel() for p in m.parameters())})))  # fmt: skip
    with torch.no_grad():
        model(torch.zeros(1, *input_shape))
    for h in hooks:
        h.remove()
    return pd.DataFrame(rows)


def history_frame(history: Mapping) -> pd.DataFrame:
    """A training history (vae.train / data/ideal/history.json) as one row per epoch, per-ball columns."""
    rows = []
    for r in history["epochs"]:
        row = {k: v for k, v in r.items() if not isinstance(v, list)}
        for key in ("val_err_mean", "val_err_p95"):
            for k, v in enumerate(r.get(key, [])):
                row[f"{key}_{k}"] = v
        rows.append(row)
    return pd.DataFrame(rows)


def traversal_images(vae, z0, values: Sequence[float]):
    """Decodings (L, n, 3, H, W) of z0 with one latent at a time set to each of `values`."""
    import torch

    z0 = torch.as_tensor(z0, dtype=torch.float32).reshape(1, -1)
    L = z0.shape[1]
    z = z0.repeat(L * len(values), 1).reshape(L, len(values), L)
    for i in range(L):
        z[i, :, i] = torch.as_tensor(values, dtype=torch.float32)
    with torch.no_grad():
        out = vae.decode(z.reshape(-1, L)).clamp(0, 1)
    return out.reshape(L, len(values), *out.shape[1:]).numpy()


def vae_for_profile(profile: Profile, progress: bool = False, bundle=None):
    """The VAE of a profile's notebook 02 run: (vae, history, card).

    bundle: the shipped bundle (default data/ideal/). tiny: trains the shipped recipe for 2 epochs on a few
    hundred frames into the bundle build/smoke_vae/ (never data/); shipped: loads the bundle as it is (every
    member hash-checked); full: retrains the shipped recipe (its card's config) on the full 47,000 frames and
    writes a complete new bundle (weights, card with the shipped card's fields, history, focus sets), which
    replaces the shipped one only once it is complete (vae.train_and_save).
    """
    from .. import vae as V
    from ..dataset import DatasetConfig

    shipped = V.bundle(bundle)
    if profile.train == "shipped":
        return V.load_vae(shipped), V.read_history(shipped), V.verify(shipped)
    card = V.read_card(shipped)
    cfg = V.VAEConfig(**card["config"])
    if profile.train == "tiny":
        cfg = dataclasses.replace(cfg, epochs=2, batch_size=64, warmup_steps=10)
        data_cfg, out, carry = DatasetConfig(n_frames=profile.sample_frames, seed=2), paths.build("smoke_vae"), None
        description = f"smoke: the shipped recipe for {cfg.epochs} epochs on {data_cfg.n_frames} frames"
    else:
        data_cfg, out = DatasetConfig(), shipped
        carry = {k: card[k] for k in V.CARRIED_CARD_FIELDS if k in card}
        description = carry.get("description", "the shipped recipe retrained")
    return V.train_and_save(cfg, data_cfg, out, description, carry, progress, history_epochs=(1, 2, cfg.epochs))


BALL_CHANNELS = {"red": 0, "blue": 2}
"""The colour channel that picks out each ball in a decoded image."""


def traversal_shifts(images: np.ndarray) -> pd.DataFrame:
    """How far each latent's traversal (chapter4.traversal_images: (L, n, 3, H, W)) moves each ball's decoded
    colour centroid: one row per latent, columns red_u, red_v, blue_u, blue_v (max - min over the values, px;
    NaN where the ball is never drawn)."""
    out = []
    for row in images:
        c = [[colour_centroid(img, ch)[i] for ch in BALL_CHANNELS.values() for i in (0, 1)] for img in row]
        c = pd.DataFrame(c, columns=[f"{b}_{a}" for b in BALL_CHANNELS for a in "uv"])
        out.append(c.max() - c.min())
    return pd.DataFrame(out)


def _traversal_values(shifts: pd.DataFrame) -> dict:
    coords = shifts.columns[:4]
    own = np.array([shifts.iloc[i, i] for i in range(len(coords))])
    cross = np.array([shifts.iloc[i, [j for j in range(len(coords)) if j != i]].max() for i in range(len(coords))])
    free = shifts.iloc[len(coords) :].to_numpy()
    free_max = float(np.nanmax(free)) if free.size and np.isfinite(free).any() else np.nan
    return {
        "separate": bool(np.isfinite(own).all() and (own > 3 * np.nan_to_num(cross, nan=np.inf)).all()),
        "own": span(own), "cross": float(np.nanmax(cross)), "free_max": free_max if finite(free_max) else None,
    }  # fmt: skip


def _prior_values(err: Mapping, card: Mapping, prior: pd.DataFrame) -> dict:
    (thesis, tvar), (ours, ovar) = ((c, float(c.rsplit("_", 1)[-1])) for c in (prior.columns[0], prior.columns[-1]))
    tm, tp = prior.loc["mean_px", thesis], prior.loc["p95_px", thesis]
    frames = card.get("dataset", {}).get("train", {}).get("n_frames")
    return {
        "tvar": f"{tvar:g}", "ovar": f"{ovar:g}", "t_std": prior.loc["posterior_std_px", thesis],
        "o_std": prior.loc["posterior_std_px", ours], "untied": max(tm) > 1.0, "tm": list(tm), "tp": list(tp),
        "o_mean": span(prior.loc["mean_px", ours]), "o_p95": span(prior.loc["p95_px", ours]),
        "frames": int(frames) if finite(frames) else None, "var_coord": f"{card.get('prior_var_coord', np.nan):g}",
        "epochs_run": card.get("epochs_run"),
        "means": span([p["mean"] for p in err["per_ball"]]), "p95s": span([p["p95"] for p in err["per_ball"]]),
        "free": card.get("prior_var_free", np.nan), "free_g": f"{card.get('prior_var_free', np.nan):g}",
    }  # fmt: skip


def _intention_values(intentions: Mapping) -> dict:
    px = np.asarray(intentions["pixels"], dtype=float)
    red, blue = (colour_centroid(intentions["images"][0], ch)[2] for ch in BALL_CHANNELS.values())
    return {"red_at": xy(*px[0, 0]), "blue_at": xy(*px[0, 1]), "red": red, "blue": blue,
            "behind": bool(np.hypot(*(px[0, 1] - px[0, 0])) < NEAR_CENTRE_PX)}  # fmt: skip


def vae_values(err: Mapping, card: Mapping, prior: pd.DataFrame, intentions: Mapping, traversal: np.ndarray) -> dict:
    """Notebook 02: the VAE of this run against the thesis, as the values notebooks/templates/02_vae.md.j2
    words (conclusions.vae renders it).

    err: vae.coordinate_errors on the held-out frames; card: the model's card; prior: the shipped card's
    prior-variance comparison (rows mean_px, p95_px, posterior_std_px; columns thesis_var_<v>, ours_var_<v>);
    intentions: vae.mean_intentions; traversal: the traversal images (chapter4.traversal_images).
    """
    from ..vae import HELD_OUT

    means, p95s = [p["mean"] for p in err["per_ball"]], [p["p95"] for p in err["per_ball"]]
    seconds = float(card.get("wall_time_s", np.nan))
    values = {
        "description": card.get("description", "n/a"), "held_out": HELD_OUT["n_frames"], "means": means,
        "p95s": p95s, "thesis_bar": all(finite(p) and p < 2.0 for p in p95s),
        "our_bar": all(finite(m) and m <= 1.0 for m in means) and all(finite(p) and p <= 2.0 for p in p95s),
        "took": f"{num(seconds / 60, sig=2)} minutes" if seconds >= 60 else f"{num(seconds, 0)} s",
        "decoder_params": card.get("params", {}).get("decoder", 0),
        "prior": _prior_values(err, card, prior), "trav": _traversal_values(traversal_shifts(traversal)),
        "mi": _intention_values(intentions),
    }  # fmt: skip
    return values
