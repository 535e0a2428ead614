"""Chapter 4: the VAE's layers, training history and latent traversals, and the VAE of each profile."""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence

import pandas as pd

from ..plumbing import paths
from ..plumbing.profiles import Profile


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
