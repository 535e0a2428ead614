"""`aifpaper bench`: the JSON has every documented key (no timing assertions); the FLOP counter is exact."""

import json

import torch
from torch import nn

from aifpaper.plumbing import bench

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
