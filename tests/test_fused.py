"""The fused heatmap-decoder kernel (vae.fused) against autograd (vae.model._vjp): every shipped bundle, random
weights, batch invariance, the decoders it takes and refuses, and its library cache.

Agreement is relative per row, max |a - b| / max |b| over a row's outputs, within TOL for the prediction and
for g. Two float32 effects are allowed for, each measured (see the fused module docstring): a row whose hidden
pre-activations come within TIE of 0 may see a ReLU fall the other way in one of the two computations (its g
is held to the loose TIED bound), and with small prediction errors g inherits the rounding of the prediction,
so there g is held to TOL against autograd's J^T e for the kernel's own e, and to SMALL end to end.
"""

import copy
import subprocess

import pytest
import torch

from aifpaper import numerics
from aifpaper import vae as V
from aifpaper.plumbing import native
from aifpaper.vae import compact, fused, model

pytestmark = pytest.mark.skipif(not fused.available(), reason=f"fused kernel unavailable: {fused.why_unavailable()}")

BUNDLES = ("ideal", "calibrated", "fitted", "three", "four", "three-calibrated")
TOL = 1e-5
"""Relative agreement of the prediction and of g (rows clear of ReLU ties)."""
TIE = 2e-6
"""A row is tied where a hidden pre-activation (float64) is within this of 0."""
TIED = 2e-2
"""Relative agreement of g in tied rows (one pixel-channel's share of g; measured up to 3e-3)."""
SMALL = 5e-4
"""Relative agreement of g end to end at errors of 0.02 (autograd is up to 3e-5 from float64 there)."""
EDGES = (-3.0, -2.25, -1.28, -1.05, -1.0, -0.97, 0.97, 1.0, 1.1, 1.28, 2.25, 3.0)
"""Ball coordinates (latent units) at, near and outside the image edges, where heatmaps underflow."""


def autograd(decoder, z: torch.Tensor, image: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """model._vjp (autograd, never the kernel) in chunks of model.ROW_CHUNK rows (faster than one piece)."""
    parts = [model._vjp(decoder, z[i : i + model.ROW_CHUNK], image[i : i + model.ROW_CHUNK])
             for i in range(0, len(z), model.ROW_CHUNK)]  # fmt: skip
    return torch.cat([p for p, _ in parts]), torch.cat([g for _, g in parts])


def rel(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Per row: max |a - b| / max |b|."""
    return (a - b).flatten(1).abs().amax(1) / b.flatten(1).abs().amax(1)


def clear(decoder, z: torch.Tensor) -> torch.Tensor:
    """Per row: whether every hidden pre-activation (float64) that could tip is farther than TIE from 0. A unit
    cannot tip when its outgoing weights are all zero or when its pre-activation is >= 0 in any rounding
    (non-negative weights and bias on non-negative inputs only): the hand-set blob decoder's units."""
    d64 = copy.deepcopy(decoder).double()
    low = []
    for i in (0, 2):
        w, b = d64.net[i].weight.detach().flatten(1), d64.net[i].bias.detach()  # (units, inputs), (units,)
        used = d64.net[i + 2].weight.detach().flatten(2).abs().amax((0, 2)) > 0  # (units,)
        # inputs that are >= 0 in any rounding: the K heatmaps (first layer), the ReLU outputs (second)
        nonneg = torch.arange(w.shape[1]) < (decoder.K if i == 0 else w.shape[1])
        safe = (b >= 0) & (w >= 0).all(1) & (w[:, ~nonneg] == 0).all(1)  # pre-activation >= 0 in any order
        skip = ~used | safe

        def hook(m, x, out, skip=skip):
            a = out.abs().masked_fill(skip.view(1, -1, 1, 1), float("inf"))
            low.append(a.flatten(1).amin(1))

        d64.net[i].register_forward_hook(hook)
    with torch.no_grad():
        d64(z.double())
    return torch.minimum(*low) > TIE


def latents(K: int, F: int, n: int, gen: torch.Generator) -> torch.Tensor:
    """n rows of 0.5 randn, then rows with ball 0's u and ball K-1's v at EDGES."""
    z = 0.5 * torch.randn(n + len(EDGES), 2 * K + F, generator=gen)
    z[n:, 0] = torch.tensor(EDGES)
    z[n:, 2 * K - 1] = torch.tensor(EDGES).flip(0)
    return z


def check(decoder, z: torch.Tensor, image: torch.Tensor) -> tuple[float, float]:
    """Fused against autograd on one batch; returns the largest relative errors (pred, g in clear rows)."""
    pred, g = fused.fused_vjp(decoder, z, image)
    p0, g0 = autograd(decoder, z, image)
    ok = clear(decoder, z)
    assert ok.float().mean() > 0.4
    ep, eg = rel(pred, p0).max().item(), rel(g, g0)[ok].max().item()
    assert ep < TOL and eg < TOL
    assert rel(g, g0).max() < TIED
    return ep, eg


def check_small(decoder, z: torch.Tensor, gen: torch.Generator) -> None:
    """Images = autograd's prediction + N(0, 0.02^2), clipped to [0, 1]."""
    p0 = autograd(decoder, z, torch.zeros(len(z), 3, 32, 32))[0]
    image = (p0 + 0.02 * torch.randn(p0.shape, generator=gen)).clamp(0, 1)
    pred, g = fused.fused_vjp(decoder, z, image)
    _, g0 = autograd(decoder, z, image)
    with torch.enable_grad():
        zl = z.clone().requires_grad_(True)
        (same_e,) = torch.autograd.grad(decoder(zl), zl, grad_outputs=image - pred)
    ok = clear(decoder, z)
    assert rel(pred, p0).max() < TOL
    assert rel(g, same_e)[ok].max() < TOL
    assert rel(g, g0)[ok].max() < SMALL
    assert rel(g, g0).max() < TIED


@pytest.fixture(autouse=True, scope="module")
def one_thread():
    """Autograd and the float64 references on one thread: faster here than two threads on a busy machine."""
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


@pytest.fixture(scope="module")
def decoders():
    return {name: V.load_vae(V.DATA / name).decoder for name in BUNDLES}


@pytest.mark.parametrize("name", BUNDLES)
def test_matches_autograd(decoders, name):
    d = decoders[name]
    gen = torch.Generator().manual_seed(1)
    z = latents(d.K, 2, 40, gen)
    check(d, z, torch.rand(len(z), 3, 32, 32, generator=gen))
    check_small(d, z, gen)


@pytest.mark.parametrize("K, F", [(2, 2), (3, 1), (5, 0)])
def test_random_weights(K, F):
    """Untrained weights (and another width s), on the specialised (F = 2) and generic code."""
    torch.manual_seed(K)
    d = compact.HeatmapDecoder(V.VAEConfig(n_objects=K, n_free=F))
    with torch.no_grad():
        d.log_s.fill_(-1.5)
    assert fused.supports(d)
    gen = torch.Generator().manual_seed(2)
    z = latents(K, F, 30, gen)
    check(d, z, torch.rand(len(z), 3, 32, 32, generator=gen))
    check_small(d, z, gen)


@pytest.mark.parametrize("name", BUNDLES)
def test_batch_invariance(decoders, name):
    """Each row of a batch of 37 has the bits it has alone and at another position."""
    d = decoders[name]
    gen = torch.Generator().manual_seed(3)
    z = latents(d.K, 2, 25, gen)
    image = torch.rand(len(z), 3, 32, 32, generator=gen)
    pred, g = fused.fused_vjp(d, z, image)
    moved = torch.roll(torch.arange(len(z)), 11)
    pm, gm = fused.fused_vjp(d, z[moved], image[moved])
    assert torch.equal(pm, pred[moved]) and torch.equal(gm, g[moved])
    for i in range(len(z)):
        p1, g1 = fused.fused_vjp(d, z[i : i + 1], image[i : i + 1])
        assert torch.equal(p1[0], pred[i]) and torch.equal(g1[0], g[i])


def test_inputs(decoders):
    """Views and empty batches; wrong shapes, dtypes and decoders are refused."""
    d = decoders["ideal"]
    gen = torch.Generator().manual_seed(4)
    z = torch.randn(6, 12, generator=gen)[:, ::2]
    image = torch.rand(6, 32, 32, 3, generator=gen).permute(0, 3, 1, 2)
    pred, g = fused.fused_vjp(d, z, image)
    assert pred.is_contiguous() and g.is_contiguous()
    p1, g1 = fused.fused_vjp(d, z.contiguous(), image.contiguous())
    assert torch.equal(pred, p1) and torch.equal(g, g1)
    pred, g = fused.fused_vjp(d, z[:0], image[:0])
    assert pred.shape == (0, 3, 32, 32) and g.shape == (0, 6)
    for zz, im in [(z[:, :5], image), (z, image[:, :2]), (z.double(), image), (z[:3], image)]:
        with pytest.raises(ValueError):
            fused.fused_vjp(d, zz, im)
    with pytest.raises(ValueError):
        fused.fused_vjp(compact.upsample_decoder(V.VAEConfig(dec_width=8)), z, image)


def test_supports():
    assert not fused.supports(compact.upsample_decoder(V.VAEConfig()))
    assert not fused.supports(compact.HeatmapDecoder(V.VAEConfig(dec_width=16)))
    assert not fused.supports(compact.HeatmapDecoder(V.VAEConfig()).double())
    assert not fused.supports(type("Sub", (compact.HeatmapDecoder,), {})(V.VAEConfig()))
    assert fused.supports(compact.HeatmapDecoder(V.VAEConfig()).train())


def test_repacks_after_update(decoders):
    """An in-place update (an optimizer step, load_state_dict) reaches the kernel's packed weights."""
    d = copy.deepcopy(decoders["three"])
    gen = torch.Generator().manual_seed(5)
    z = latents(3, 2, 10, gen)
    image = torch.rand(len(z), 3, 32, 32, generator=gen)
    before = fused.fused_vjp(d, z, image)[1]
    with torch.no_grad():
        d.net[2].weight.mul_(1.5)
        d.log_s.add_(0.1)
    after = fused.fused_vjp(d, z, image)[1]
    assert not torch.equal(before, after)
    check(d, z, image)
    d.load_state_dict(decoders["three"].state_dict())
    assert torch.equal(fused.fused_vjp(d, z, image)[1], before)


def test_isa_flags():
    full = {"avx512f", "avx512vl", "avx512bw", "avx512dq", "avx2", "fma"}
    assert fused.isa_flags(full, native=True) == fused.AVX512
    assert fused.isa_flags(full, native=False) == fused.AVX2  # pinned: one target for every AVX2 + FMA CPU
    assert fused.isa_flags(full) == fused.AVX2  # the tests run pinned
    assert fused.isa_flags({"avx512f", "avx2", "fma"}, native=True) == fused.AVX2
    assert fused.isa_flags({"avx2"}, native=False) == ()  # AVX2 without FMA: the generic build
    assert fused.isa_flags({"neon", "asimd"}) == ()
    assert [fused.isa_name(f) for f in (fused.AVX512, fused.AVX2, ())] == ["avx512", "avx2+fma", "generic"]
    assert "-ffp-contract=fast" in fused.BASE_FLAGS and "-march=native" not in fused.BASE_FLAGS
    assert fused.cpu_flags("processor : 0\nflags : fpu avx2 fma\n") == {"fpu", "avx2", "fma"}


def test_flops_per_row(decoders):
    # per pixel: forward 6*32 + 32*32 + 32*3, backward 3*32 + 32*32 + 4*32 multiply-adds
    assert fused.flops_per_row(decoders["ideal"]) == 2 * 1024 * (192 + 1024 + 96 + 96 + 1024 + 128)


def test_library_cache(tmp_path, monkeypatch):
    """A fresh build lands under $AIFPAPER_BUILD/kernels, alone; a second load compiles nothing."""
    monkeypatch.setenv("AIFPAPER_BUILD", str(tmp_path))
    try:
        fused._reset()
        assert fused.available()
        (lib,) = (tmp_path / "kernels").glob("*.so")
        assert sorted(p.name for p in lib.parent.iterdir()) == sorted([lib.name, native.record_path(lib).name])
        assert lib == fused.library_path()[0]
        stamp = lib.stat().st_mtime_ns
        compiles = []
        run = subprocess.run
        monkeypatch.setattr(subprocess, "run", lambda cmd, **kw: compiles.append(cmd) or run(cmd, **kw))
        fused._reset()
        assert fused.available()
        assert lib.stat().st_mtime_ns == stamp
        assert not [cmd for cmd in compiles if "-shared" in cmd]
    finally:
        monkeypatch.undo()
        fused._reset()


def test_disabled(monkeypatch, decoders):
    monkeypatch.setattr(numerics, "DECODER", "autograd")  # $AIFPAPER_FUSED=0 at import
    fused._reset()
    assert not fused.available() and fused.ENV in fused.why_unavailable()
    with pytest.raises(RuntimeError):
        fused.fused_vjp(decoders["ideal"], torch.zeros(1, 6), torch.zeros(1, 3, 32, 32))
    monkeypatch.undo()
    fused._reset()
    assert fused.available()
