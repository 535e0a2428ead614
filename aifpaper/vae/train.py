"""The thesis loss (docs/model.md, The VAE), the learning-rate schedule, training, and the coordinate-accuracy
evaluation.

The "projections as prior" semi-supervision is the KL term alone: the prior of each image is
N(y, diag(prior_var)) with y the normalised true (clipped) projections and 0 for the free latents.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np
import torch

from .. import camera as C
from ..plumbing.progress import bar as progress_bar
from .config import VAEConfig
from .files import save_checkpoint
from .model import VAE, encode_means, frame_images

LOG_2PI = math.log(2.0 * math.pi)


def loss(
    vae: VAE, x: torch.Tensor, prior_mean: torch.Tensor, eps: torch.Tensor | None = None
) -> dict[str, torch.Tensor]:
    """Thesis loss (docs/model.md, The VAE; log-variance, decision 7), per image pixel-value: dict(total, recon, kl).

    x: (N, 3, H, W) in [0, 1]; prior_mean: (N, L) latent units; eps: optional (N, L) sampling noise.
    recon = mean_batch sum_CHW 0.5 (log 2 pi + (x - D(z))^2) / CHW (unit-variance Gaussian);
    kl = mean_batch sum_L KL(N(mu, exp(logvar)) || N(prior_mean, prior_var)) / CHW;
    total = recon + kl_weight * kl.
    """
    cfg = vae.config
    chw = x[0].numel()
    recon_x, mu, logvar = vae(x, eps)
    recon = (0.5 * (LOG_2PI + (x - recon_x) ** 2)).flatten(1).sum(1).mean() / chw
    pv = cfg.prior_var().to(mu)
    kl_per = 0.5 * (torch.log(pv) - logvar + (torch.exp(logvar) + (mu - prior_mean) ** 2) / pv - 1.0)
    kl = kl_per.sum(1).mean() / chw
    return {"total": recon + cfg.kl_weight * kl, "recon": recon, "kl": kl}


def prior_means(proj: np.ndarray, cfg: VAEConfig) -> np.ndarray:
    """Prior means (N, L) float32 of frames with true projections proj (N, K, 2) px: the coordinates in latent
    units, then 0 for the free latents."""
    z = C.pixels_to_latent(np.asarray(proj, dtype=np.float32)).reshape(len(proj), -1)
    return np.concatenate([z, np.zeros((len(proj), cfg.n_free), np.float32)], axis=1)


# --------------------------------------------------------------------------------------------------------
# Evaluation


def coordinate_errors(vae: VAE, frames, batch_size: int = 1000) -> dict:
    """Pixel distances between the decoded coordinate latents and the true clipped projections.

    For each ball k: |latent_to_pixels(mu_k) - proj_k| (px) over the frames where ball k is visible.
    Returns {"per_ball": [{"mean", "p95", "max", "n"} per ball], "mean", "p95" (over all visible balls),
    "worst_mean", "worst_p95" (the worst ball's), "dist": [np.ndarray per ball]}.
    """
    K = vae.config.n_objects
    mu = encode_means(vae, frames, batch_size)[:, : 2 * K].reshape(-1, K, 2).numpy()
    d = np.linalg.norm(C.latent_to_pixels(mu) - frames.proj, axis=-1)
    dist = [d[frames.visible[:, k], k] for k in range(K)]

    def stats(a: np.ndarray) -> dict:
        if len(a) == 0:
            return {"mean": None, "p95": None, "max": None, "n": 0}
        return {
            "mean": float(a.mean()),
            "p95": float(np.percentile(a, 95)),
            "max": float(a.max()),
            "n": len(a),
        }

    per = [stats(a) for a in dist]
    allv = stats(np.concatenate(dist))
    return {
        "per_ball": per,
        "mean": allv["mean"],
        "p95": allv["p95"],
        "worst_mean": max(p["mean"] for p in per if p["n"]),
        "worst_p95": max(p["p95"] for p in per if p["n"]),
        "dist": dist,
    }


@torch.no_grad()
def reconstruct(vae: VAE, images: torch.Tensor) -> np.ndarray:
    """uint8 (N, 3, H, W) decodings of the encoder means of float images (N, 3, H, W) in [0, 1]."""
    was = vae.training
    vae.eval()
    out = vae.decode(vae.encode(images)[0]).clamp(0, 1).mul(255).round().to(torch.uint8).numpy()
    vae.train(was)
    return out


# --------------------------------------------------------------------------------------------------------
# Training


def lr_factor(cfg: VAEConfig, total_steps: int) -> Callable[[int], float]:
    """Multiplier of cfg.lr at optimizer step s: linear warm-up 0.01 -> 1, then constant or cosine."""

    def f(s: int) -> float:
        if s < cfg.warmup_steps:
            return 0.01 + 0.99 * s / cfg.warmup_steps
        if cfg.lr_schedule == "constant":
            return 1.0
        t = min(1.0, (s - cfg.warmup_steps) / max(1, total_steps - cfg.warmup_steps))
        lo = cfg.lr_min / cfg.lr
        return lo + (1.0 - lo) * 0.5 * (1.0 + math.cos(math.pi * t))

    return f


def train(
    cfg: VAEConfig,
    frames_train,
    frames_val=None,
    progress: bool = True,
    history_epochs: Sequence[int] = (1, 2, 5, 10, 20, 50, 100, 250),
    out_dir: str | Path | None = None,
    max_minutes: float | None = None,
    n_recon: int = 8,
) -> tuple[VAE, dict]:
    """Train a VAE on a FrameSet; returns (vae in eval mode, history).

    frames_val: held-out FrameSet; if None, a val_fraction split of frames_train by cfg.seed (thesis 90/10).
    history_epochs: epochs (1-based) after which the reconstructions of n_recon fixed validation frames are
    stored (uint8); the last epoch is always stored. out_dir: if given, a checkpoint (same format as
    save_vae's .pt) is written there atomically after every epoch. max_minutes: stop after the first epoch
    that ends past this wall time (the lr schedule still assumes cfg.epochs).
    history: {"epochs": [{"epoch", "train_loss", "train_recon", "train_kl", "val_loss", "val_recon",
    "val_kl", "val_err_mean" [per ball, px], "val_err_p95" [per ball, px], "lr", "seconds"}], "recon":
    {epoch: uint8 (n_recon, 3, H, W)}, "recon_truth": uint8 (n_recon, 3, H, W), "wall_s", "stopped_early"}.
    """
    torch.manual_seed(cfg.seed)
    gen = torch.Generator().manual_seed(cfg.seed)
    if frames_val is None:
        perm = torch.randperm(len(frames_train), generator=gen).numpy()
        n_val = int(round(cfg.val_fraction * len(frames_train)))
        if n_val < 1:
            raise ValueError(
                f"train: val_fraction = {cfg.val_fraction} of {len(frames_train)} frames leaves no validation "
                "frames; pass frames_val or a larger val_fraction"
            )
        frames_val, frames_train = (
            frames_train.subset(np.sort(perm[:n_val])),
            frames_train.subset(np.sort(perm[n_val:])),
        )
    images = torch.from_numpy(frames_train.images)
    prior = torch.from_numpy(prior_means(frames_train.proj, cfg))
    val_images, val_prior = frame_images(frames_val), torch.from_numpy(prior_means(frames_val.proj, cfg))
    val_eps = torch.randn(len(frames_val), cfg.latent_dim, generator=gen)
    recon_idx = np.linspace(0, len(frames_val) - 1, min(n_recon, len(frames_val))).astype(int)

    vae = VAE(cfg)
    opt = torch.optim.AdamW(vae.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    steps_per_epoch = math.ceil(len(images) / cfg.batch_size)
    sched = torch.optim.lr_scheduler.LambdaLR(opt, lr_factor(cfg, cfg.epochs * steps_per_epoch))
    history: dict = {
        "epochs": [],
        "recon": {},
        "recon_truth": frames_val.images[recon_idx].copy(),
        "recon_val_index": recon_idx.tolist(),
        "stopped_early": False,
    }
    t0 = time.perf_counter()
    bar = progress_bar(range(1, cfg.epochs + 1), progress, desc=f"train vae ({cfg.encoder} / {cfg.decoder})")
    for epoch in bar:
        te = time.perf_counter()
        vae.train()
        sums = {"total": 0.0, "recon": 0.0, "kl": 0.0}
        order = torch.randperm(len(images), generator=gen)
        for i in range(0, len(images), cfg.batch_size):
            idx = order[i : i + cfg.batch_size]
            x = images[idx].float() / 255.0
            eps = torch.randn(len(idx), cfg.latent_dim, generator=gen)
            parts = loss(vae, x, prior[idx], eps)
            opt.zero_grad(set_to_none=True)
            parts["total"].backward()
            opt.step()
            sched.step()
            for k in sums:
                sums[k] += parts[k].item() * len(idx)
        vae.eval()
        with torch.no_grad():
            vparts = {k: 0.0 for k in sums}
            for i in range(0, len(val_images), 1000):
                sl = slice(i, i + 1000)
                p = loss(vae, val_images[sl], val_prior[sl], val_eps[sl])
                for k in vparts:
                    vparts[k] += p[k].item() * len(val_images[sl])
        err = coordinate_errors(vae, frames_val)
        row = {
            "epoch": epoch,
            **{f"train_{k if k != 'total' else 'loss'}": v / len(images) for k, v in sums.items()},
            **{f"val_{k if k != 'total' else 'loss'}": v / len(val_images) for k, v in vparts.items()},
            "val_err_mean": [p["mean"] for p in err["per_ball"]],
            "val_err_p95": [p["p95"] for p in err["per_ball"]],
            "lr": opt.param_groups[0]["lr"],
            "seconds": time.perf_counter() - te,
        }
        history["epochs"].append(row)
        out_of_time = max_minutes is not None and time.perf_counter() - t0 > 60 * max_minutes
        if epoch in history_epochs or epoch == cfg.epochs or out_of_time:
            history["recon"][epoch] = reconstruct(vae, val_images[recon_idx])
        bar.set_postfix(loss=f"{row['val_loss']:.4f}", err=f"{err['worst_mean']:.2f}/{err['worst_p95']:.2f}px")
        if out_dir is not None:
            save_checkpoint(vae, Path(out_dir) / "checkpoint.pt")
        if out_of_time:
            history["stopped_early"] = True
            break
    history["wall_s"] = time.perf_counter() - t0
    vae.eval()
    return vae, history
