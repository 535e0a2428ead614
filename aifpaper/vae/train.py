"""The thesis loss (docs/model.md, The VAE), the learning-rate schedule, training, and the coordinate-accuracy
evaluation.

The "projections as prior" semi-supervision is the KL term alone: the prior of each image is
N(y, diag(prior_var)) with y the normalised true (clipped) projections and 0 for the free latents.
"""

from __future__ import annotations

import hashlib
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict
from pathlib import Path

import numpy as np
import torch

from .. import camera as C
from ..plumbing import atomic
from ..plumbing.checks import integer, number
from ..plumbing.progress import bar as progress_bar
from .config import VAEConfig, upgrade_config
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


STATE = "train_state.pt"
"""The file name of the training state train writes into its out_dir after every epoch."""
CHECKPOINT = "checkpoint.pt"
"""The file name of the weights alone train writes into its out_dir after every epoch (save_checkpoint)."""
STATE_FORMAT = 1
"""The layout version of a training state; a state of another version is refused."""
STATE_KEYS = ("format", "epoch", "config", "data_sha256", "n_recon", "model", "optimizer", "scheduler",
              "generator", "torch_rng", "history", "elapsed_s")  # fmt: skip
"""The fields of a training state (save_train_state)."""


def frames_sha256(frames) -> str:
    """SHA-256 (hex) of what training reads of a FrameSet: its images, true projections and visibility, each
    by its dtype, shape and bytes."""
    h = hashlib.sha256()
    for a in (frames.images, frames.proj, frames.visible):
        a = np.ascontiguousarray(a)
        h.update(f"{a.dtype.str} {a.shape};".encode())
        h.update(a.view(np.uint8))
    return h.hexdigest()


def save_train_state(path: str | Path, state: dict) -> Path:
    """Write a training state (a dict of the STATE_KEYS) with torch.save, atomically: into a temporary file
    beside `path`, then renamed onto it (plumbing.atomic), so an interrupted write leaves the previous state
    as it was and no partial file."""
    return atomic.write(path, lambda tmp: torch.save(state, tmp))


def load_train_state(path: str | Path) -> dict:
    """A training state written by save_train_state, loaded with torch.load(weights_only=True) (tensors and
    plain containers only, no arbitrary pickles). ValueError naming the file when it is unreadable (truncated,
    damaged, not a torch file) or not a training state of this STATE_FORMAT."""
    fix = "delete it, or train without resume to start over (the first epoch replaces it)"
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as err:
        lines = [line.strip() for line in str(err).splitlines() if line.strip()] or [""]
        why = next((line for line in lines if line.startswith("WeightsUnpickler error")), lines[0])[:200]
        raise ValueError(
            f"training state {path} is unreadable ({type(err).__name__}: {why}): it is truncated or damaged; {fix}"
        ) from err
    if not isinstance(state, dict) or state.get("format") != STATE_FORMAT:
        got = state.get("format") if isinstance(state, dict) else type(state).__name__
        raise ValueError(f"training state {path} is not a training state of format {STATE_FORMAT} (got {got!r}); {fix}")
    missing = [k for k in STATE_KEYS if k not in state]
    if missing:
        raise ValueError(f"training state {path} lacks the fields {missing}; {fix}")
    return state


def _check_resume(state: dict, path: Path, config: dict, data: dict, n_recon: int) -> None:
    """ValueError naming the first difference between a training state and the run that would resume it: the
    config fields, the training frames, the validation frames, n_recon."""
    fix = "resume needs the run that wrote it; train without resume to start over (the first epoch replaces it)"
    old = upgrade_config(dict(state["config"]))
    diffs = [f"{k}: {old.get(k, '(absent)')!r} there, {config.get(k, '(absent)')!r} now"
             for k in sorted(set(old) | set(config)) if old.get(k, None) != config.get(k, None)]  # fmt: skip
    if diffs:
        raise ValueError(f"training state {path} was written with another VAEConfig ({'; '.join(diffs)}); {fix}")
    for which, what in (("train", "training frames"), ("val", "validation frames, frames_val")):
        there, now = state["data_sha256"].get(which), data[which]
        if there != now:
            there, now = ("none given" if h is None else f"SHA-256 {h[:12]}..." for h in (there, now))
            raise ValueError(f"training state {path} was written for other {what} ({there} there, {now} now); {fix}")
    if state["n_recon"] != n_recon:
        raise ValueError(f"training state {path} was written with n_recon = {state['n_recon']}, not {n_recon}; {fix}")


def train(
    cfg: VAEConfig,
    frames_train,
    frames_val=None,
    progress: bool = True,
    history_epochs: Sequence[int] = (1, 2, 5, 10, 20, 50, 100, 250),
    out_dir: str | Path | None = None,
    max_minutes: float | None = None,
    n_recon: int = 8,
    resume: bool = False,
    stop_after_epoch: int | None = None,
) -> tuple[VAE, dict]:
    """Train a VAE on a FrameSet; returns (vae in eval mode, history).

    frames_val: held-out FrameSet; if None, a val_fraction split of frames_train by cfg.seed (thesis 90/10).
    history_epochs: epochs (1-based) after which the reconstructions of n_recon fixed validation frames are
    stored (uint8); the last epoch run is always stored.

    out_dir: if given, after every epoch two files are written there atomically: CHECKPOINT (checkpoint.pt,
    the weights alone, same format as save_vae's model.pt) and STATE (train_state.pt, everything a resume
    needs: weights, AdamW and lr-scheduler states, the epoch completed, the shuffling/noise Generator and the
    global torch RNG states, the history so far, the elapsed training time (s), the config as a dict and the
    SHA-256 of the training (and given validation) frames, frames_sha256). The split, the validation noise
    and the initialisation are recomputed from cfg.seed on resume (they are deterministic), then overwritten
    by the stored states. A finished run keeps its train_state.pt (resuming it returns the finished model
    without training); vae.train_and_save deletes it once the bundle is written.

    resume: continue from out_dir/train_state.pt when it exists (with the epoch after the one it completed);
    start from scratch when it does not. The state must come from the same config, training frames,
    frames_val and n_recon: ValueError naming the difference otherwise, and ValueError naming the file when
    it is truncated or damaged. Without resume an existing state is ignored and replaced after the first
    epoch. On the same machine, torch version and torch thread count, training E epochs at once or stopping
    after k and resuming to E gives bit-identical weights and the same history losses.

    max_minutes: stop after the first epoch that ends past this many minutes of this invocation's training
    (a resumed run's earlier sessions do not count, so 60 minutes now and 60 after a resume make 120);
    stop_after_epoch: train no epoch past this one (1-based, counted from the start of the run); a run resumed
    at or past it trains no epoch and returns the resumed model (`aifpaper train --resume --stop-after-epoch`:
    the bundle of a state, as it is). Either way the lr schedule still spans cfg.epochs, and a stop before
    cfg.epochs sets history["stopped_early"].

    history: {"epochs": [{"epoch", "train_loss", "train_recon", "train_kl", "val_loss", "val_recon",
    "val_kl", "val_err_mean" [per ball, px], "val_err_p95" [per ball, px], "lr", "seconds"}], "recon":
    {epoch: uint8 (n_recon, 3, H, W)}, "recon_truth": uint8 (n_recon, 3, H, W), "wall_s" (s, every session
    of a resumed run together), "stopped_early"}.
    """
    if resume and out_dir is None:
        raise ValueError("train: resume=True needs out_dir, the folder holding the training state to resume")
    if max_minutes is not None:
        number("train", "max_minutes", max_minutes, 0.0, lo_open=True, unit=" minutes")
    if stop_after_epoch is not None:
        integer("train", "stop_after_epoch", stop_after_epoch, 1)
    state_path = None if out_dir is None else Path(out_dir) / STATE
    config = asdict(cfg)
    data = None
    state = None
    if state_path is not None:
        data = {"train": frames_sha256(frames_train), "val": None if frames_val is None else frames_sha256(frames_val)}
        if resume and state_path.exists():
            state = load_train_state(state_path)
            _check_resume(state, state_path, config, data, n_recon)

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
    done, elapsed = 0, 0.0  # epochs completed and training seconds of the earlier sessions
    if state is not None:
        try:
            vae.load_state_dict(state["model"])
            opt.load_state_dict(state["optimizer"])
            sched.load_state_dict(state["scheduler"])
            gen.set_state(state["generator"])
            torch.set_rng_state(state["torch_rng"])
            history = _history_from_state(state["history"])
            done, elapsed = int(state["epoch"]), float(state["elapsed_s"])
        except (RuntimeError, KeyError, TypeError, ValueError, AttributeError) as err:
            raise ValueError(
                f"training state {state_path} does not fit its own config ({type(err).__name__}: {err}); delete "
                "it, or train without resume to start over"
            ) from err
        history["stopped_early"] = False

    t0 = time.perf_counter()
    last = cfg.epochs if stop_after_epoch is None else min(cfg.epochs, stop_after_epoch)
    bar = progress_bar(range(done + 1, last + 1), progress, desc=f"train vae ({cfg.encoder} / {cfg.decoder})",
                       initial=done, total=cfg.epochs)  # fmt: skip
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
        stop = epoch < cfg.epochs and (out_of_time or (stop_after_epoch is not None and epoch >= stop_after_epoch))
        if epoch in history_epochs or epoch == cfg.epochs or stop:
            history["recon"][epoch] = reconstruct(vae, val_images[recon_idx])
        history["stopped_early"] = stop
        bar.set_postfix(loss=f"{row['val_loss']:.4f}", err=f"{err['worst_mean']:.2f}/{err['worst_p95']:.2f}px")
        if out_dir is not None:
            save_checkpoint(vae, Path(out_dir) / CHECKPOINT)
            save_train_state(state_path, {
                "format": STATE_FORMAT, "epoch": epoch, "config": config, "data_sha256": data, "n_recon": n_recon,
                "model": vae.state_dict(), "optimizer": opt.state_dict(), "scheduler": sched.state_dict(),
                "generator": gen.get_state(), "torch_rng": torch.get_rng_state(),
                "history": _history_to_state(history), "elapsed_s": elapsed + time.perf_counter() - t0,
                "torch": str(torch.__version__), "threads": torch.get_num_threads(),
            })  # fmt: skip
        if stop:
            break
    if done >= last and state is not None:  # resumed at or past the last epoch to train: none ran
        history["stopped_early"] = done < cfg.epochs
        if done not in history["recon"]:
            vae.eval()
            history["recon"][done] = reconstruct(vae, val_images[recon_idx])
    history["wall_s"] = elapsed + time.perf_counter() - t0
    vae.eval()
    return vae, history


def _history_to_state(history: dict) -> dict:
    """The history as a training state holds it: the uint8 arrays as tensors (torch.load(weights_only=True)
    reads tensors, not numpy arrays)."""
    return history | {
        "recon": {e: torch.from_numpy(a.copy()) for e, a in history["recon"].items()},
        "recon_truth": torch.from_numpy(history["recon_truth"].copy()),
    }


def _history_from_state(saved: dict) -> dict:
    """The inverse of _history_to_state."""
    return dict(saved) | {
        "epochs": [dict(r) for r in saved["epochs"]],
        "recon": {int(e): t.numpy() for e, t in saved["recon"].items()},
        "recon_truth": saved["recon_truth"].numpy(),
        "recon_val_index": list(saved["recon_val_index"]),
    }
