"""Checkpoints, model cards and focus sets on disk.

A checkpoint is ``<stem>.pt`` (a plain dict {"config", "state_dict"}, loadable with
torch.load(weights_only=True)), ``<stem>.card.json`` (the model card, holding the .pt's SHA-256),
``<stem>.history.json`` and optionally ``<stem>.recon.npz``; the focus sets ``focus_<k>.csv`` sit beside it.
Configs written in the earlier layout (arch + booleans) are read through config.upgrade_config.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Sequence
from dataclasses import asdict
from pathlib import Path

import numpy as np
import torch

from .. import atomic
from .. import camera as C
from .config import VAEConfig, upgrade_config
from .model import VAE, encode_means

DATA = Path(__file__).resolve().parents[2] / "data"
DEFAULT_PATH = DATA / "vae_compact.pt"
REGENERATE = (
    "regenerate it with `aifpaper train` (or the full profile of notebook 02), which writes the .pt, "
    ".card.json and focus_<k>.csv files together"
)


def paths(path: str | Path | None = None) -> dict[str, Path]:
    """The files of a checkpoint (default: the shipped one): "pt", "card", "history", "recon" paths."""
    path = Path(path or DEFAULT_PATH)
    stem = path.with_suffix("")
    return {
        "pt": path,
        "card": Path(f"{stem}.card.json"),
        "history": Path(f"{stem}.history.json"),
        "recon": Path(f"{stem}.recon.npz"),
    }


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def _write_json(path: Path, obj):
    def w(tmp: str):
        with open(tmp, "w") as f:
            json.dump(obj, f, indent=1)
            f.write("\n")

    atomic.write(path, w)


def _jsonable(obj):
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    return obj


def save_checkpoint(vae: VAE, path: str | Path) -> None:
    """Write the .pt alone, atomically: {"config": the config as a dict, "state_dict": the weights}."""
    blob = {
        "config": asdict(vae.config),
        "state_dict": {k: v.detach().clone() for k, v in vae.state_dict().items()},
    }
    atomic.write(path, lambda tmp: torch.save(blob, tmp))


# --------------------------------------------------------------------------------------------------------
# Checkpoints and model cards


def save_vae(vae: VAE, path: str | Path, card: dict, history: dict | None = None) -> dict:
    """Write `<stem>.pt`, `<stem>.card.json` (card + generated fields) and, with history,
    `<stem>.history.json` and `<stem>.recon.npz`. All writes are atomic. Returns the card as written.

    The generated card fields: arch, config, latent_dim, latent_layout, params, prior variances, encoder
    variance convention, file name, size and SHA-256 of the .pt. Fields of `card` (e.g. dataset, epochs,
    wall_time_s, validation, experiments) are kept and override nothing generated.
    """
    p = paths(path)
    save_checkpoint(vae, p["pt"])
    cfg = vae.config
    K = cfg.n_objects
    full = {
        **_jsonable(card),
        "arch": cfg.arch,
        "config": asdict(cfg),
        "latent_dim": cfg.latent_dim,
        "latent_layout": [f"obj{k}_{a}" for k in range(K) for a in "uv"] + [f"free{j}" for j in range(cfg.n_free)],
        "latent_units": "coordinates z = px / 16 - 1 (camera.pixels_to_latent); free latents unitless",
        "params": vae.n_params(),
        "prior_var_coord": cfg.prior_var_coord,
        "prior_var_free": cfg.prior_var_free,
        "encoder_variance": "log-variance: encode() returns (mu, logvar); sampling std = exp(logvar / 2)",
        "decoder_output": "raw unit-variance Gaussian mean, no output activation",
        "file": p["pt"].name,
        "file_bytes": p["pt"].stat().st_size,
        "sha256": _sha256(p["pt"]),
    }
    _write_json(p["card"], full)
    if history is not None:
        _write_json(p["history"], _jsonable({k: v for k, v in history.items() if k not in ("recon", "recon_truth")}))
        if history.get("recon"):
            arrays = {f"epoch_{e}": a for e, a in history["recon"].items()}
            arrays["truth"] = history["recon_truth"]
            atomic.write(p["recon"], lambda tmp: np.savez_compressed(open(tmp, "wb"), **arrays))
    return full


def read_card(path: str | Path | None = None) -> dict:
    """The model card of a checkpoint (default: the shipped data/vae_compact.pt), its "config" in the current
    VAEConfig fields (a card written in the earlier layout is translated, the file is left as it is)."""
    p = paths(path or DEFAULT_PATH)
    if not p["card"].exists():
        raise FileNotFoundError(f"model card {p['card']} is missing (it belongs to {p['pt']}); {REGENERATE}")
    try:
        card = json.loads(p["card"].read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise ValueError(f"model card {p['card']} is unreadable ({err}); {REGENERATE}") from err
    if isinstance(card.get("config"), dict):
        card["config"] = upgrade_config(card["config"])
    return card


def load_vae(
    path: str | Path | None = None,
    expect_arch: str | None = None,
    expect_latent: int | None = None,
    condition: str | None = None,
) -> VAE:
    """Load a checkpoint written by save_vae (default: the shipped data/vae_compact.pt), in eval mode.

    condition: instead of a path, the shipped model of a condition (aifpaper.condition: "thesis" -> the
    calibrated model, "ideal" -> data/vae_compact.pt); giving both is an error.

    Checks, each failing with an error naming the file, what was expected and the fix: the .pt and its card
    exist (FileNotFoundError); the .pt's SHA-256 equals the card's; the file loads (weights_only) and holds a
    config and a state dict; its arch ("compact" or "resnet", VAEConfig.arch) and latent size match the card
    and expect_arch / expect_latent.
    """
    if condition is not None:
        from .. import condition as conditions

        if path is not None:
            raise ValueError(f"load_vae: give a path or a condition, not both (path={path!r}, condition={condition!r})")
        path = conditions.VAES[conditions.get(condition).vae]
    p = paths(path or DEFAULT_PATH)
    if not p["pt"].exists():
        raise FileNotFoundError(f"VAE checkpoint {p['pt']} is missing; {REGENERATE}")
    card = read_card(p["pt"])
    digest = _sha256(p["pt"])
    if digest != card.get("sha256"):
        raise ValueError(
            f"VAE checkpoint {p['pt']} has SHA-256 {digest[:16]}..., but its card {p['card'].name} expects "
            f"{str(card.get('sha256'))[:16]}... (the file is truncated, corrupt "
            f"or from another training run); {REGENERATE}"
        )
    try:
        blob = torch.load(p["pt"], map_location="cpu", weights_only=True)
        cfg = VAEConfig(**upgrade_config(blob["config"]))
        state = blob["state_dict"]
    except Exception as err:
        raise ValueError(
            f"VAE checkpoint {p['pt']} is unreadable ({type(err).__name__}: {err}); expected a dict with "
            f"'config' and 'state_dict' as written by aifpaper.vae.save_vae; {REGENERATE}"
        ) from err
    checks = [
        ("arch", cfg.arch, card.get("arch"), "its card"),
        ("latent size", cfg.latent_dim, card.get("latent_dim"), "its card"),
    ]
    if expect_arch is not None:
        checks.append(("arch", cfg.arch, expect_arch, "the caller"))
    if expect_latent is not None:
        checks.append(("latent size", cfg.latent_dim, expect_latent, "the caller"))
    for what, got, want, who in checks:
        if got != want:
            raise ValueError(f"VAE checkpoint {p['pt']} has {what} {got!r}, but {who} expects {want!r}; {REGENERATE}")
    vae = VAE(cfg)
    try:
        vae.load_state_dict(state)
    except RuntimeError as err:
        raise ValueError(f"VAE checkpoint {p['pt']} does not fit its config {cfg}: {err}; {REGENERATE}") from err
    return vae.eval()


# --------------------------------------------------------------------------------------------------------
# Focus sets: encoder means of frames with one object near the image centre


def build_focus_sets(vae: VAE, frames, target_count: int = 500) -> tuple[list[torch.Tensor], list[float]]:
    """Encoder means of the frames whose object k is near the image centre, per object k.

    For each k the radius r_k (px) is the target_count-th smallest distance |proj_k - (W/2, H/2)|, so that
    about target_count frames (ties included) qualify. Returns (sets: K float32 tensors (N_k, L), radii_px).
    """
    K = vae.config.n_objects
    centre = np.array(C.DEFAULT.c, dtype=np.float64)
    mu = encode_means(vae, frames)
    sets, radii = [], []
    for k in range(K):
        d = np.linalg.norm(frames.proj[:, k].astype(np.float64) - centre, axis=-1)
        r = float(np.sort(d)[min(target_count, len(d)) - 1])
        sets.append(mu[torch.from_numpy(d <= r)].float().clone())
        radii.append(r)
    return sets, radii


def _focus_paths(vae_path: str | Path | None, K: int) -> list[Path]:
    parent = Path(vae_path or DEFAULT_PATH).parent
    return [parent / f"focus_{k}.csv" for k in range(K)]


def save_focus(sets: Sequence[torch.Tensor], radii: Sequence[float], vae_path: str | Path | None = None) -> None:
    """Write focus_<k>.csv (header-less N x L floats) beside the checkpoint; the card gets r and the counts
    (and, if it was written in the earlier layout, its "config" in the current fields)."""
    p = paths(vae_path or DEFAULT_PATH)
    for path, s in zip(_focus_paths(p["pt"], len(sets)), sets):
        atomic.write(path, lambda tmp, s=s: np.savetxt(tmp, s.numpy(), fmt="%.7g", delimiter=","))
    card = read_card(p["pt"])
    card["focus"] = {
        "files": [f"focus_{k}.csv" for k in range(len(sets))],
        "radius_px": [float(r) for r in radii],
        "counts": [len(s) for s in sets],
        "selection": "encoder means of the training frames whose object k's true projection is within "
        "radius_px of the image centre (16, 16)",
    }
    _write_json(p["card"], card)


def load_focus(vae_path: str | Path | None = None) -> list[torch.Tensor]:
    """The focus sets beside a checkpoint (default: the shipped one): K float32 tensors (N_k, L)."""
    p = paths(vae_path or DEFAULT_PATH)
    card = read_card(p["pt"])
    K, L = card["config"]["n_objects"], card["latent_dim"]
    out = []
    for path in _focus_paths(p["pt"], K):
        if not path.exists():
            raise FileNotFoundError(f"focus set {path} is missing (it belongs to {p['pt']}); {REGENERATE}")
        try:
            a = np.loadtxt(path, delimiter=",", dtype=np.float32, ndmin=2)
        except ValueError as err:
            raise ValueError(f"focus set {path} is unreadable ({err}); {REGENERATE}") from err
        if a.shape[1] != L:
            raise ValueError(
                f"focus set {path} has {a.shape[1]} columns, but {p['pt']} has latent size {L}; {REGENERATE}"
            )
        out.append(torch.from_numpy(a))
    return out
