"""`aifpaper bench`: the JSON has every documented key (no timing assertions); the FLOP counter is exact; the
FMA loop's peak is a property of the loop (positive, finite, its CPU time proportional to its rounds)."""

import json
import math
import time

import pytest
import torch
from torch import nn

from aifpaper import agent as A
from aifpaper import bench
from aifpaper import render as R
from aifpaper import worlds as WS
from aifpaper.vae import fused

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
    assert set(res["trial_steps_per_s"]) == set(res["page_faults_per_step"]) == {"1", "8"}  # the tiny sizes
    assert all(v > 0 for v in res["trial_steps_per_s"].values())
    assert all(v >= 0 for v in res["page_faults_per_step"].values())
    assert res["trial_length"] == bench.SIZES["tiny"].trial_length
    assert res["sweep"]["cells"] == 2 and res["sweep"]["steps"] == 3 and res["sweep"]["agent_steps_per_s"] > 0
    assert res["sweep"]["diverged"] == 0
    assert res["sweep"]["cpu_seconds"] > 0 and res["sweep"]["agent_steps_per_cpu_s"] > 0
    assert set(res["trial_steps_per_cpu_s"]) == {"1", "8"} and all(v > 0 for v in res["trial_steps_per_cpu_s"].values())
    for path, prof in res["profile"].items():
        assert set(prof["fractions"]) == set(bench.PROFILE_PARTS), path
        assert all(f >= 0 for f in prof["fractions"].values()), path
        assert 0.9 < sum(prof["fractions"].values()) <= 1.0 + 1e-9, path  # the parts cover the whole call
    assert res["profile"]["autograd"]["fused"] is False
    assert res["profile"]["autograd"]["fractions"]["decoder_forward"] > 0  # autograd runs the forward apart
    if res["profile"]["fused"]["fused"]:
        assert res["profile"]["fused"]["fractions"]["decoder_forward"] == 0  # one pass: no separate forward
    assert set(res["growth"]["length"]) == {"2", "4"} and set(res["growth"]["objects"]) == {"1", "2"}
    for K, r in res["growth"]["objects"].items():
        assert r["K"] == int(K) and r["rows"] > 0 and r["agent_steps_per_s"] > 0
    flops = res["decoder_flop_per_agent_step"]
    peak = res["peak"]
    assert peak["source"] == ("fma_loop" if fused.available() else "matmul") and peak["clock"] == "process_time"
    assert (peak["why"] is None) == fused.available()
    assert res["peak_gflops"] == peak["gflops"] and math.isfinite(peak["gflops"]) and peak["gflops"] > 0
    assert res["ceiling_agent_steps_per_s"] == pytest.approx(res["peak_gflops"] * 1e9 / flops)
    assert res["ceiling_matmul_agent_steps_per_s"] == pytest.approx(res["matmul_peak_gflops"] * 1e9 / flops)
    _check_fractions(res)
    par = res["parallel_sweep"]
    assert (par["cells"], par["steps"], par["workers"]) == bench.SIZES["tiny"].parallel
    assert par["same_rows"] is True and par["pool_start_s"] > 0 and par["speedup"] > 0
    assert par["one_process"]["cpu_seconds"] > 0 and par["pool"]["parent_cpu_seconds"] >= 0
    assert par["cpu_ratio"] is None or par["cpu_ratio"] == pytest.approx(
        par["pool"]["cpu_seconds"] / par["one_process"]["cpu_seconds"]
    )
    assert res["vjp"]["path"] in ("fused", "autograd") and res["vjp_autograd"]["path"] == "autograd"
    assert set(res["render_fps_batched"]) == {"1", "8"} and all(v > 0 for v in res["render_fps_batched"].values())
    for key in ("render_fps", "render_fps_pybullet", "collect_fps", "vjp_fraction_of_peak", "matmul_peak_gflops"):
        assert res[key] > 0, key
    assert res["threads"] == 1
    m = res["machine"]
    assert m["cpu_count"] >= 1 and m["torch"] == torch.__version__ and m["cpu_model"]
    assert set(m["isa"]) == {"avx2", "fma", "avx512f"} and all(isinstance(v, bool) for v in m["isa"].values())
    assert m["isa"] == {f: f in fused.cpu_flags() for f in bench.ISA_FLAGS} and m["kernel_isa"] == peak["isa"]
    assert m["compiled"] == {"render": R.compiled_unavailable() is None, "agent": A.compiled_unavailable() is None,
                             "worlds": WS.compiled_unavailable() is None}  # fmt: skip
    for key in ("load_average_start", "load_average_end"):
        assert m[key] is None or (len(m[key]) == 3 and all(x >= 0 for x in m[key])), key
    assert "reproduce_default_s" not in res


def _check_fractions(res):
    """Every rate's fraction of the ceiling is the rate over its model's ceiling (rate / ceiling for the compact
    model's rates)."""
    f, ceiling = res["fraction_of_ceiling"], res["ceiling_agent_steps_per_s"]
    for key in ("agent_steps_per_s", "trial_steps_per_s", "trial_steps_per_cpu_s"):
        assert set(f[key]) == set(res[key]), key
        for k, r in res[key].items():
            assert f[key][k] == pytest.approx(r / ceiling), (key, k)
    assert f["agent_steps_per_s_b1"]["compact"] == pytest.approx(res["agent_steps_per_s_b1"]["compact"] / ceiling)
    resnet = res["agent_steps_per_s_b1"]["resnet"] * res["resnet_flop_per_agent_step"] / (res["peak_gflops"] * 1e9)
    assert f["agent_steps_per_s_b1"]["resnet"] == pytest.approx(resnet)
    sw, g = res["sweep"], res["growth"]
    assert f["sweep"] == pytest.approx({"wall": sw["agent_steps_per_s"] / ceiling,
                                        "cpu": sw["agent_steps_per_cpu_s"] / ceiling})  # fmt: skip
    assert f["growth_length"] == pytest.approx({L: r / ceiling for L, r in g["length"].items()})
    assert f["growth_length_cpu"] == pytest.approx({L: r / ceiling for L, r in g["length_cpu"].items()})
    k2 = g["objects"]["2"]  # the compact model's shape: its own ceiling is the ceiling
    assert k2["flop_per_agent_step"] == res["decoder_flop_per_agent_step"]
    assert f["growth_objects"]["2"]["cpu"] == pytest.approx(k2["agent_steps_per_cpu_s"] / ceiling)
    par = res["parallel_sweep"]
    assert f["parallel_sweep"]["one_process"] == pytest.approx(par["one_process"]["agent_steps_per_s"] / ceiling)
    assert f["parallel_sweep"]["pool"] == pytest.approx(par["pool"]["agent_steps_per_s"] / (par["workers"] * ceiling))


@pytest.mark.skipif(not fused.available(), reason="the fused kernel's library is not available here")
def test_fma_peak_is_positive_finite_and_its_cpu_time_grows_with_the_rounds():
    n = 1 << 21
    flops, result = fused.fma_loop(n)
    per_round = flops // n
    assert flops == n * per_round and per_round >= 2 * 12 * 4  # 12 chains of at least 4 lanes, 2 FLOPs a lane
    assert math.isfinite(result) and result > 0  # every chain converges to 1, nothing cancels
    assert fused.fma_loop(0)[0] == 0
    gflops = bench.fma_peak_gflops(n, 3)
    assert math.isfinite(gflops) and gflops > 0

    def cpu(rounds):  # the least of three timings: the loop's own cost, not another job's
        times = []
        for _ in range(3):
            c0 = time.process_time()
            fused.fma_loop(rounds)
            times.append(time.process_time() - c0)
        return min(times)

    small, large = cpu(n), cpu(8 * n)
    assert 2 < large / small < 32  # 8x the rounds: 8x the CPU time, loosely


def test_cpu_model_reads_cpuinfo_and_falls_back_to_platform():
    assert bench.cpu_model("processor\t: 0\nmodel name\t: Some CPU 9000\nflags\t: fma\n") == "Some CPU 9000"
    assert bench.cpu_model("processor\t: 0\n") == (bench.platform.processor() or bench.platform.machine())


def test_flop_counter_counts_multiply_adds_from_the_layer_shapes():
    net = nn.Sequential(
        nn.Linear(3, 4),  # 2 * 3 * 4 = 24 per sample
        nn.Unflatten(1, (1, 2, 2)),
        nn.Conv2d(1, 2, 3, padding=1),  # 2 * (2 * 2 * 2 outputs) * (1 * 3 * 3) = 144
        nn.ConvTranspose2d(2, 1, 4, stride=2, padding=1),  # 2 * (2 * 2 * 2 inputs) * (1 * 4 * 4) = 256
    )
    assert bench.decoder_flops(net, torch.zeros(5, 3)) == 5 * (24 + 144 + 256)


def test_the_device_bench_on_the_cpu_writes_rates_as_fractions_of_its_own_ceiling(tmp_path, capsys):
    path = tmp_path / "device.json"
    res = bench.device_run("cpu", batches=(2, 3), length=4, repeats=1, matmul_n=64, json_path=str(path))
    assert json.loads(path.read_text()) == json.loads(json.dumps(res))
    assert res["peak_gflops"] > 0 and set(res["trials"]) == {"2", "3"}
    vae = bench.V.load_vae()
    assert res["decoder_flop_per_agent_step"] == 2 * bench.decoder_flops(vae.decoder, torch.zeros(1, vae.latent_dim))
    flops = res["decoder_flop_per_agent_step"]
    assert res["ceiling_agent_steps_per_s"] == pytest.approx(res["peak_gflops"] * 1e9 / flops)
    for B, r in res["trials"].items():
        assert r["agent_steps_per_s"] == pytest.approx(int(B) * 4 / r["seconds"])
        assert r["fraction_of_ceiling"] == pytest.approx(r["agent_steps_per_s"] / res["ceiling_agent_steps_per_s"])
    assert "B =     3" in capsys.readouterr().out


def test_the_device_bench_refuses_a_missing_device_before_any_work(monkeypatch, capsys):
    from aifpaper import cli

    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    monkeypatch.setattr(bench, "matmul_peak_gflops", lambda *a, **k: pytest.fail("timed a missing device"))
    assert cli.main(["bench", "--device", "cuda"]) == 2
    assert "no CUDA device here" in capsys.readouterr().err
