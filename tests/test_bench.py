"""`aifpaper bench`: the JSON has every documented key (no timing assertions), and the fast paths it times
compute the same values as the plain code."""

import json

import pytest
import torch
from torch import nn

from aifpaper import bench
from aifpaper import vae as V
from aifpaper.agent import Agent, _FastDecoder

BATCH_KEYS = {"1", "8", "64", "256"}


def test_tiny_bench_writes_every_key(tmp_path):
    path = tmp_path / "bench.json"
    bench.run(quick=True, json_path=str(path), _tiny=True)
    res = json.loads(path.read_text())
    for key in ("agent_steps_per_s_b1", "agent_b1_vs_20hz", "train_images_per_s"):
        assert set(res[key]) == {"compact", "resnet"}, key
        assert all(v > 0 for v in res[key].values()), key
    for key in ("agent_steps_per_s", "batched_speedup"):
        assert set(res[key]) == BATCH_KEYS, key
        assert all(v > 0 for v in res[key].values()), key
    assert res["trial_steps_per_s"] and all(v > 0 for v in res["trial_steps_per_s"].values())
    for key in ("render_fps", "collect_fps", "vjp_fraction_of_peak", "matmul_peak_gflops"):
        assert res[key] > 0, key
    assert res["threads"] == 1
    assert res["machine"]["cpu_count"] >= 1 and res["machine"]["torch"] == torch.__version__
    assert "reproduce_default_s" not in res


def test_flop_counter_counts_multiply_adds_from_the_layer_shapes():
    net = nn.Sequential(
        nn.Linear(3, 4),  # 2 * 3 * 4 = 24 per sample
        nn.Unflatten(1, (1, 2, 2)),
        nn.Conv2d(1, 2, 3, padding=1),  # 2 * (2 * 2 * 2 outputs) * (1 * 3 * 3) = 144
        nn.ConvTranspose2d(2, 1, 4, stride=2, padding=1),  # 2 * (2 * 2 * 2 inputs) * (1 * 4 * 4) = 256
    )
    assert bench.decoder_flops(net, torch.zeros(5, 3)) == 5 * (24 + 144 + 256)


@pytest.mark.parametrize("batch", [1, 7])
def test_fast_decoder_vjp_equals_the_autograd_one(batch):
    torch.manual_seed(0)
    vae = V.VAE(V.VAEConfig(dec_width=4)).eval()
    fast = _FastDecoder(vae.decoder)
    assert fast.supports
    g = torch.Generator().manual_seed(1)
    z, image = torch.randn(batch, vae.latent_dim, generator=g), torch.rand(batch, 3, 32, 32, generator=g)
    pred, grad = fast.vjp(z, image)
    pred_ref, grad_ref = V.decoder_vjp(vae.decoder, z, image)
    torch.testing.assert_close(pred, pred_ref, rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(grad, grad_ref, rtol=1e-4, atol=1e-4)
    with torch.no_grad():  # new weights are picked up (the phase weights are derived per parameter version)
        vae.decoder[-1].weight.mul_(-2.0)
    torch.testing.assert_close(fast.vjp(z, image)[1], V.decoder_vjp(vae.decoder, z, image)[1], rtol=1e-4, atol=1e-4)


def test_other_decoders_take_the_autograd_vjp():
    vae = V.VAE(V.VAEConfig(arch="resnet")).eval()
    assert not _FastDecoder(vae.decoder).supports
    agent = Agent(vae, [torch.zeros(3, vae.latent_dim)] * 2, seeds=[0])
    z, image = torch.zeros(1, vae.latent_dim), torch.rand(1, 3, 32, 32)
    torch.testing.assert_close(agent.decoder_vjp(z, image)[1], V.decoder_vjp(vae.decoder, z, image)[1])
