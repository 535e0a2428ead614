"""The thesis-calibrated VAE: the shipped encoder with a decoder retrained under coordinate noise.

The thesis's VAE (prior variance 1) left its coordinate posterior wide, so its decoder learnt the expected
image over a spread of ball positions: a blurred ball, whose image changes little when a coordinate latent
moves. Its coordinate gain J^T J, and with it the speed at which vision pulls the agent's belief, was small
(the original logs relax the belief by about 5 % of the error per step). Here that mechanism is reproduced
with one knob: the decoder is retrained on encoder means whose coordinate latents carry Gaussian noise of
sigma_px pixels, and sigma_px is chosen so that the per-step relaxation rate of the belief in the baseline
trial matches the original's baseline logs (calibrate_sigma). The encoder, and so the coordinate readout and
the focus sets' meaning, stays that of the ideal model.
"""

from __future__ import annotations

import copy
import time
from dataclasses import asdict, dataclass

import torch

from ..plumbing.progress import bar as progress_bar
from .model import VAE, encode_means


@dataclass(frozen=True)
class NoiseRecipe:
    """Decoder retraining under coordinate-latent noise (the encoder is kept)."""

    sigma_px: float
    """Std of the Gaussian noise added to each coordinate latent during training, px (1 px = 1/16 latent)."""
    epochs: int = 2
    """Passes over the frames."""
    batch_size: int = 256
    """Frames per optimizer step."""
    lr: float = 3e-3
    """AdamW learning rate (constant; the decoder starts from the ideal model's weights)."""
    n_frames: int = 20_000
    """Training frames: the first n_frames of the shipped training set (DatasetConfig(), seed 0)."""
    seed: int = 0
    """Seed of the shuffling and of the noise."""

    def __post_init__(self):
        from ..plumbing.checks import integer, number

        number("NoiseRecipe", "sigma_px", self.sigma_px, 0.0, unit=" px")
        number("NoiseRecipe", "lr", self.lr, 0.0, 1.0, lo_open=True)
        for name in ("epochs", "batch_size", "n_frames"):
            integer("NoiseRecipe", name, getattr(self, name), 1)
        integer("NoiseRecipe", "seed", self.seed)


def retrain_decoder(
    base: VAE, frames, recipe: NoiseRecipe, z: torch.Tensor | None = None, progress: bool = True
) -> tuple[VAE, dict]:
    """A copy of `base` whose decoder is retrained to predict the frames from noisy encoder means.

    z: the encoder means of `frames` (computed when None). Loss: mean squared error over pixels and channels
    (the unit-variance Gaussian likelihood up to constants). Returns (vae in eval mode, history with the loss
    per epoch and the wall time).
    """
    torch.manual_seed(recipe.seed)
    gen = torch.Generator().manual_seed(recipe.seed)
    if z is None:
        z = encode_means(base, frames)
    z = z.detach()
    images = torch.from_numpy(frames.images)
    vae = copy.deepcopy(base)
    dec, nc = vae.decoder, vae.config.n_coord
    for p in vae.encoder.parameters():
        p.requires_grad_(False)
    opt = torch.optim.AdamW(dec.parameters(), lr=recipe.lr)
    hist = {"recipe": asdict(recipe), "epochs": []}
    t0 = time.perf_counter()
    dec.train()
    for epoch in progress_bar(range(1, recipe.epochs + 1), progress, desc=f"decoder, sigma {recipe.sigma_px} px"):
        order, total = torch.randperm(len(z), generator=gen), 0.0
        for i in range(0, len(z), recipe.batch_size):
            idx = order[i : i + recipe.batch_size]
            zz = z[idx].clone()
            zz[:, :nc] += recipe.sigma_px / 16 * torch.randn(len(idx), nc, generator=gen)
            loss = ((dec(zz) - images[idx].float() / 255) ** 2).mean()
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            total += loss.item() * len(idx)
        hist["epochs"].append({"epoch": epoch, "train_mse": total / len(z)})
    hist["wall_s"] = time.perf_counter() - t0
    for p in vae.encoder.parameters():
        p.requires_grad_(True)
    return vae.eval(), hist


def coordinate_gain(vae: VAE, focus, n: int = 32) -> dict:
    """The decoder's coordinate gain where the agent's belief sits (the focus-set rows, n per object).

    Returns lambda_max: max over the rows of the largest eigenvalue of J^T J (per latent unit^2, the
    stability bound) and relax: mean over rows and objects of the attended object's diagonal J^T J entries
    for u and v (the linear rate at which vision removes a coordinate error, per unit of dt (1 - alpha)
    pi_vis).
    """
    lam, relax = [], []
    f = torch.func.jacfwd(lambda q: vae.decode(q[None])[0].flatten())  # 3072 x L, L forward passes
    for k, fs in enumerate(focus):
        rows = fs[torch.linspace(0, len(fs) - 1, min(n, len(fs))).long()].float()
        with torch.no_grad():
            J = torch.cat([torch.vmap(f)(rows[i : i + 16]) for i in range(0, len(rows), 16)])  # (n, 3072, L)
        M = J.transpose(1, 2) @ J
        lam += torch.linalg.eigvalsh(M)[:, -1].tolist()
        relax += ((M[:, 2 * k, 2 * k] + M[:, 2 * k + 1, 2 * k + 1]) / 2).tolist()
    return {"lambda_max": max(lam), "relax": sum(relax) / len(relax)}


def calibrate_sigma(
    base: VAE,
    frames,
    focus,
    target_rate: float,
    gain_per_jtj: float,
    grid_px: tuple[float, ...] = (4.0, 6.0, 8.0, 12.0),
    recipe: NoiseRecipe = NoiseRecipe(sigma_px=0.0),
    progress: bool = True,
) -> dict:
    """Choose sigma_px so that the model's per-step visual relaxation rate equals `target_rate`.

    The rate of a model is gain_per_jtj * relax (coordinate_gain), with gain_per_jtj = dt (1 - alpha)
    pi_vis of the baseline trial. Each grid value trains one decoder; log(rate) is interpolated linearly in
    sigma between the two grid values around the target. Returns {"grid": [{sigma_px, rate, lambda_max}],
    "sigma_px": the choice, "target_rate"}.
    """
    z = encode_means(base, frames)
    grid = []
    for s in grid_px:
        vae, _ = retrain_decoder(base, frames, NoiseRecipe(**(asdict(recipe) | {"sigma_px": s})), z, progress)
        g = coordinate_gain(vae, focus)
        grid.append({"sigma_px": s, "rate": gain_per_jtj * g["relax"], "lambda_max": g["lambda_max"]})
    import numpy as np

    s = np.array([g["sigma_px"] for g in grid])
    r = np.log([g["rate"] for g in grid])
    order = np.argsort(r)
    sigma = float(np.interp(np.log(target_rate), r[order], s[order]))
    return {"grid": grid, "sigma_px": sigma, "target_rate": target_rate}
