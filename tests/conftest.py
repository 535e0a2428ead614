"""Shared fixtures: an untrained compact VAE (fast, deterministic) and focus sets for runner tests."""

import pytest
import torch

from aifpaper import vae as V
from aifpaper.vae import fused


@pytest.fixture(scope="session", autouse=True)
def _fused_kernel_built():
    """Build the decoder kernel once, in the real build folder, before any test points AIFPAPER_BUILD at a
    temporary one (it would compile there again)."""
    fused.available()


@pytest.fixture(scope="session")
def tiny_vae():
    torch.manual_seed(0)
    return V.VAE(V.VAEConfig()).eval()


@pytest.fixture(scope="session")
def tiny_focus(tiny_vae):
    g = torch.Generator().manual_seed(1)
    return [0.1 * torch.randn(40, tiny_vae.latent_dim, generator=g) for _ in range(2)]
