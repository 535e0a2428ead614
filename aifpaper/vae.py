"""The semi-supervised VAE of thesis §4.2 (placeholder: being written)."""

from __future__ import annotations

import torch
from torch import nn


def decoder_vjp(decoder: nn.Module, z: torch.Tensor, image: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Prediction and the visual prediction-error gradient for a batch (thesis Eq. 3.7, `vae.get_grad`).

    z: (B, L) latents; image: (B, C, H, W) sensed images in [0, 1].
    Returns (P_v, g): P_v = decoder(z) (B, C, H, W) and g = J_D(z)^T (image - P_v) (B, L), a
    vector-Jacobian product (no Jacobian is formed), summed over all C*H*W outputs.
    """
    with torch.enable_grad():
        zl = z.detach().requires_grad_(True)
        pred = decoder(zl)
        e_v = (image - pred).detach()
        (g,) = torch.autograd.grad(pred, zl, grad_outputs=e_v)
    return pred.detach(), g
