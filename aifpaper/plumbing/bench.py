"""`aifpaper bench`: how fast the agent, the runner, the renderer and the VAE are on this machine.

Every number is the median of repeated timings, and every ratio compares two things measured in this same run
(the machine may be shared, so absolute numbers are noisy; the ratios are the result). Timing uses untrained
VAEs (the cost of a network does not depend on its weights), or data/ideal/model.pt for the compact numbers
when it exists, so the bench runs on a fresh clone. The agent and the runner use one torch thread
(decision 29 in docs/decisions.md); `threads` in the JSON records that.

FLOP counting (`vjp_fraction_of_peak`): a forward hook records the input and output shapes of every Linear,
Conv2d and ConvTranspose2d of the decoder; a multiply-add counts as 2 FLOPs:

    Linear           2 * N * in_features * out_features
    Conv2d           2 * N * C_out * H_out * W_out * (C_in / groups) * kh * kw
    ConvTranspose2d  2 * N * C_in * H_in * W_in * (C_out / groups) * kh * kw

The agent's VJP is one forward pass and one backward pass to the input only (no weight gradients are
formed), and the backward-to-input of each of these layers costs as many FLOPs as its forward pass, so the
forward + VJP counts 2x the forward FLOPs (not the 3x of a training step, which also forms the weight
gradients). Elementwise work (bias, ReLU, upsampling, the error image) is not counted. The peak is a
float32 (n x n) @ (n x n) matmul on one thread, 2 n^3 FLOPs, timed in alternation with the VJP (the
`matmul_peak_gflops` key is a separate, earlier measurement of the same product).
"""

from __future__ import annotations

import dataclasses
import json
import os
import platform
import statistics
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from torch import nn

from .. import vae as V
from . import paths

BATCHES = (1, 8, 64, 256)
ARCHS = ("compact", "resnet")
ORIGINAL_HZ = 20.0  # the original ran ROS2 + Gazebo at a fixed 20 Hz


# -- timing helpers -----------------------------------------------------------------------------------------
def _median_time(fn: Callable[[], object], repeats: int, warmup: int = 1) -> float:
    """Median wall time of fn() over `repeats` calls, after `warmup` untimed calls, seconds."""
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


@dataclass(frozen=True)
class Sizes:
    """Sizes of one bench run."""

    repeats: int
    """Timings per measurement (the median is reported)."""
    matmul_n: int
    """Square matrix size of the matmul peak measurement."""
    agent_steps: int
    """Agent steps per timing of one batch."""
    seq_agents: int
    """Distinct agents of the one-at-a-time baseline."""
    resnet_steps: int
    """Agent steps per timing with the thesis ResNet VAE."""
    trial_lengths: dict[int, int]
    """Steps per trial, per batch size B, of the run_trials timing."""
    trial_repeats: int
    """Timings of each run_trials batch."""
    renders: int
    """World renders timed."""
    collect_frames: int
    """Frames of the dataset collection timing."""
    train: dict[str, tuple[int, int, int, int]]
    """Per architecture: (batch, optimizer steps per timing, warm-up calls, repeats)."""
    vjp_batches: tuple[int, ...]
    """Batches of the decoder VJP timing; the first is reported (the agent's largest batch)."""


SIZES = {
    "tiny": Sizes(repeats=3, matmul_n=512, agent_steps=3, seq_agents=4, resnet_steps=1, trial_lengths={1: 4, 8: 4},
                  trial_repeats=1, renders=20, collect_frames=20,
                  train={"compact": (8, 1, 0, 1), "resnet": (4, 1, 0, 1)}, vjp_batches=(64,)),
    "quick": Sizes(repeats=5, matmul_n=1024, agent_steps=20, seq_agents=16, resnet_steps=3,
                   trial_lengths={1: 100, 8: 50, 64: 20, 256: 10}, trial_repeats=2, renders=200, collect_frames=200,
                   train={"compact": (64, 1, 1, 2), "resnet": (8, 1, 0, 1)}, vjp_batches=(256, 1024)),
    "full": Sizes(repeats=7, matmul_n=2048, agent_steps=60, seq_agents=64, resnet_steps=10,
                  trial_lengths={1: 300, 8: 200, 64: 200, 256: 100}, trial_repeats=3, renders=1000,
                  collect_frames=1000, train={"compact": (64, 3, 1, 5), "resnet": (64, 1, 1, 3)},
                  vjp_batches=(256, 1024)),
}  # fmt: skip
"""The bench's sizes: full, quick (under a minute) and tiny (the test's, a few seconds)."""


# -- models ------------------------------------------------------------------------------------------------
def _vaes() -> dict[str, V.VAE]:
    """One VAE per architecture: the shipped compact model if it exists, else untrained (same cost)."""
    torch.manual_seed(0)
    out = {arch: V.VAE(V.VAEConfig(**V.ARCHS[arch])).eval() for arch in ARCHS}
    if V.DEFAULT_PATH.exists():
        try:
            out["compact"] = V.load_vae()
        except (ValueError, FileNotFoundError) as err:
            print(f"bench: {V.DEFAULT_PATH} not usable ({err}); timing an untrained compact VAE", file=sys.stderr)
    return out


def _focus(vae: V.VAE, n: int = 500) -> list[torch.Tensor]:
    g = torch.Generator().manual_seed(1)
    return [0.3 * torch.randn(n, vae.latent_dim, generator=g) for _ in range(vae.config.n_objects)]


def _inputs(B: int, K: int, seed: int = 0) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    s_n = torch.rand(B, K, generator=g)
    s_p = 10 * torch.randn(B, 2, generator=g)
    image = torch.rand(B, 3, 32, 32, generator=g)
    return s_n, s_p, image


# -- the measurements ---------------------------------------------------------------------------------------
def matmul_peak_gflops(n: int, repeats: int) -> float:
    """Single-thread float32 matmul rate, GFLOP/s (2 n^3 FLOPs per product)."""
    g = torch.Generator().manual_seed(0)
    a, b = torch.randn(n, n, generator=g), torch.randn(n, n, generator=g)
    out = torch.empty(n, n)
    return 2 * n**3 / _median_time(lambda: torch.mm(a, b, out=out), repeats, warmup=2) / 1e9


def agent_rate(vae: V.VAE, focus, B: int, steps: int, repeats: int) -> float:
    """Agent-steps per second of one batched Agent of B agents (B * steps / time of `steps` steps)."""
    from ..agent import Agent

    agent = Agent(vae, focus, seeds=range(B))
    s_n, s_p, image = _inputs(B, vae.config.n_objects)
    agent.reset(s_n, s_p, image)

    def run():
        for _ in range(steps):
            agent.step(s_n, s_p, image)

    return B * steps / _median_time(run, repeats)


def sequential_rate(vae: V.VAE, focus, n_agents: int, steps: int, repeats: int) -> float:
    """Agent-steps per second stepping n_agents single-agent Agents one after the other (the unbatched way)."""
    from ..agent import Agent

    agents, inputs = [], []
    for b in range(n_agents):
        agent = Agent(vae, focus, seeds=[b])
        inp = _inputs(1, vae.config.n_objects, seed=b)
        agent.reset(*inp)
        agents.append(agent)
        inputs.append(inp)
    rounds = max(1, steps // n_agents) if n_agents > 1 else steps

    def run():
        for _ in range(rounds):
            for agent, inp in zip(agents, inputs):
                agent.step(*inp)

    return n_agents * rounds / _median_time(run, repeats)


def trial_rate(vae: V.VAE, focus, B: int, length: int, repeats: int) -> float:
    """Agent-steps per second of the whole run_trials call (worlds, sensing, agent, logging) for B trials."""
    from ..trial import presets, run_trials, with_seeds

    specs = with_seeds(dataclasses.replace(presets["shift_moving"], length=length), range(B))
    return B * length / _median_time(lambda: run_trials(specs, vae, focus, progress=False), repeats)


def render_fps(n: int, repeats: int) -> float:
    """World.render() calls per second (one 32 x 32 TinyRenderer image, flat colours)."""
    from ..trial import INVISIBLE
    from ..world import World

    with World(INVISIBLE) as w:
        orient = [(float(p), float(y)) for p, y in np.random.default_rng(0).uniform(-30, 30, (n, 2))]

        def run():
            for p, y in orient:
                w.set_orientation(p, y)
                w.render()

        return n / _median_time(run, repeats)


def collect_fps(n: int, repeats: int) -> float:
    """Dataset collection rate (dataset.collect without the cache), frames per second."""
    from ..dataset import DatasetConfig, collect

    cfg = DatasetConfig(n_frames=n, seed=0)
    return n / _median_time(lambda: collect(cfg, cache=False, progress=False), repeats, warmup=0)


def train_rate(arch: str, batch: int, steps: int, warmup: int, repeats: int) -> float:
    """Training images per second: AdamW steps of the thesis loss on random frames (all torch threads)."""
    torch.manual_seed(0)
    cfg = V.VAEConfig(**V.ARCHS[arch])
    vae = V.VAE(cfg).train()
    opt = torch.optim.AdamW(vae.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    g = torch.Generator().manual_seed(0)
    x = torch.rand(batch, 3, 32, 32, generator=g)
    prior = torch.randn(batch, cfg.latent_dim, generator=g)

    def run():
        for _ in range(steps):
            opt.zero_grad(set_to_none=True)
            V.loss(vae, x, prior)["total"].backward()
            opt.step()

    return batch * steps / _median_time(run, repeats, warmup=warmup)


def decoder_flops(decoder: nn.Module, z: torch.Tensor) -> int:
    """Forward FLOPs of the decoder's Linear / Conv2d / ConvTranspose2d layers at input z (module docstring)."""
    total = 0

    def hook(m, inputs, out):
        nonlocal total
        x = inputs[0]
        if isinstance(m, nn.Linear):
            total += 2 * x.numel() // m.in_features * m.in_features * m.out_features
        elif isinstance(m, nn.Conv2d):
            kh, kw = m.kernel_size
            total += 2 * out.numel() * (m.in_channels // m.groups) * kh * kw
        elif isinstance(m, nn.ConvTranspose2d):
            kh, kw = m.kernel_size
            total += 2 * x.numel() * (m.out_channels // m.groups) * kh * kw

    kinds = (nn.Linear, nn.Conv2d, nn.ConvTranspose2d)
    handles = [m.register_forward_hook(hook) for m in decoder.modules() if isinstance(m, kinds)]
    try:
        with torch.no_grad():
            decoder(z)
    finally:
        for h in handles:
            h.remove()
    return total


def vjp_rate(vae: V.VAE, batch: int, repeats: int, matmul_n: int) -> dict:
    """The agent's batched decoder forward + VJP at `batch` (seconds, counted GFLOP, GFLOP/s) and its fraction
    of the matmul peak, the two timed in alternation so that a load change on a shared machine hits both."""
    _, _, image = _inputs(batch, vae.config.n_objects)
    z = torch.randn(batch, vae.latent_dim, generator=torch.Generator().manual_seed(0))
    flops = 2 * decoder_flops(vae.decoder, z)
    secs, peaks = [], []
    for _ in range(repeats):
        secs.append(_median_time(lambda: V.decoder_vjp(vae.decoder, z, image), 1))
        peaks.append(matmul_peak_gflops(matmul_n, 1))
    sec, peak = statistics.median(secs), statistics.median(peaks)
    gflops = flops / sec / 1e9
    return {
        "seconds": sec,
        "gflop": flops / 1e9,
        "gflops": gflops,
        "peak_gflops": peak,
        "fraction_of_peak": gflops / peak,
    }


def reproduce_default() -> dict:
    """Run `aifpaper reproduce --profile default` as a subprocess; its per-notebook seconds and total."""
    subprocess.run([sys.executable, "-m", "aifpaper.cli", "reproduce", "--profile", "default"], check=True)
    return json.loads(paths.build("reproduce-default.json").read_text())


# -- the run ------------------------------------------------------------------------------------------------
def _table(res: dict) -> str:
    peak = res["matmul_peak_gflops"]
    rows = [("machine", f"{res['machine']['cpu_count']} CPUs, torch {res['machine']['torch']}, "
                        f"{res['threads']} thread(s) for agent work"),
            ("matmul peak (1 thread)", f"{peak:,.1f} GFLOP/s")]  # fmt: skip
    for arch in ARCHS:
        r = res["agent_steps_per_s_b1"][arch]
        rows.append((f"agent B=1 ({arch})", f"{r:,.0f} steps/s = {res['agent_b1_vs_20hz'][arch]:,.1f}x 20 Hz"))
    for B in BATCHES:
        r, s = res["agent_steps_per_s"][str(B)], res["batched_speedup"][str(B)]
        rows.append((f"agent B={B} (compact)", f"{r:,.0f} agent-steps/s = {s:,.1f}x one at a time"))
    for B, r in res["trial_steps_per_s"].items():
        L = res["trial_length"][B]
        rows.append((f"run_trials B={B}, {L} steps", f"{r:,.0f} agent-steps/s (whole call: worlds, agent, logs)"))
    rows.append(("render", f"{res['render_fps']:,.0f} frames/s"))
    rows.append(("collect", f"{res['collect_fps']:,.0f} frames/s"))
    for arch in ARCHS:
        label = f"train ({arch}, batch {res['train_batch'][arch]}, {res['train_threads']} threads)"
        rows.append((label, f"{res['train_images_per_s'][arch]:,.1f} images/s"))
    for v in res["vjp_by_batch"].values():
        detail = f"{v['gflop']:.3f} GFLOP in {1e3 * v['seconds']:.1f} ms"
        frac, peak = 100 * v["fraction_of_peak"], v["peak_gflops"]
        rows.append(
            (f"decoder fwd+VJP B={v['batch']}", f"{v['gflops']:,.1f} GFLOP/s = {frac:.0f}% of {peak:,.0f} ({detail})")
        )
    if "reproduce_default_s" in res:
        rows.append(("reproduce --profile default", f"{res['reproduce_default_s']['total']:,.0f} s"))
    w = max(len(a) for a, _ in rows)
    return "\n".join(f"{a:<{w}}  {b}" for a, b in rows)


def run(quick: bool = False, json_path: str | None = None, reproduce: bool = False, _tiny: bool = False) -> dict:
    """Run the benchmarks, print a table and (json_path) write the results as JSON; returns them.

    quick: under a minute in all. reproduce: also time `aifpaper reproduce --profile default`.
    _tiny: a few seconds, for the test only (numbers meaningless).
    """
    cfg = SIZES["tiny" if _tiny else "quick" if quick else "full"]
    threads_before = torch.get_num_threads()
    machine = {"cpu_count": os.cpu_count(), "torch": torch.__version__, "python": platform.python_version(),
               "processor": platform.processor() or platform.machine()}  # fmt: skip
    res: dict = {"quick": bool(quick), "machine": machine}
    t_start = time.perf_counter()
    try:
        torch.set_num_threads(1)
        res["threads"] = torch.get_num_threads()
        res["matmul_peak_gflops"] = matmul_peak_gflops(cfg.matmul_n, cfg.repeats)
        vaes = _vaes()
        focus = {arch: _focus(v) for arch, v in vaes.items()}
        c_vae, c_focus = vaes["compact"], focus["compact"]

        b1 = {"compact": agent_rate(c_vae, c_focus, 1, 5 * cfg.agent_steps, cfg.repeats)}
        b1["resnet"] = agent_rate(vaes["resnet"], focus["resnet"], 1, cfg.resnet_steps, max(2, cfg.repeats // 2))
        res["agent_steps_per_s_b1"] = b1
        res["agent_b1_vs_20hz"] = {a: r / ORIGINAL_HZ for a, r in b1.items()}

        rates, speedup = {}, {}
        for B in BATCHES:  # B = 1 is the baseline itself: speedup 1 by definition
            steps = max(cfg.agent_steps // max(1, B // 16), 3)
            rates[str(B)] = b1["compact"] if B == 1 else agent_rate(c_vae, c_focus, B, steps, cfg.repeats)
            if B == 1:
                speedup[str(B)] = 1.0
                continue
            n_seq = min(B, cfg.seq_agents)  # distinct single agents stepped in turn (capped: same per-step cost)
            seq = sequential_rate(c_vae, c_focus, n_seq, max(n_seq, 2 * cfg.agent_steps), cfg.repeats)
            speedup[str(B)] = rates[str(B)] / seq
        res["agent_steps_per_s"], res["batched_speedup"] = rates, speedup

        res["trial_length"] = {str(B): L for B, L in cfg.trial_lengths.items()}
        res["trial_steps_per_s"] = {
            str(B): trial_rate(c_vae, c_focus, B, L, cfg.trial_repeats) for B, L in cfg.trial_lengths.items()
        }
        res["render_fps"] = render_fps(cfg.renders, cfg.repeats)
        res["collect_fps"] = collect_fps(cfg.collect_frames, max(1, cfg.repeats // 2))

        vjps = [vjp_rate(c_vae, B, cfg.repeats, cfg.matmul_n) | {"batch": B} for B in cfg.vjp_batches]
        res["vjp"] = vjps[0] | {"what": "compact decoder, forward + backward to the input (vae.decoder_vjp)"}
        res["vjp_by_batch"] = {str(v["batch"]): v for v in vjps}
        res["vjp_fraction_of_peak"] = vjps[0]["fraction_of_peak"]

        torch.set_num_threads(threads_before)  # training may use every core
        res["train_batch"] = {a: cfg.train[a][0] for a in ARCHS}
        res["train_threads"] = torch.get_num_threads()
        res["train_images_per_s"] = {a: train_rate(a, *cfg.train[a]) for a in ARCHS}
    finally:
        torch.set_num_threads(threads_before)
    res["bench_s"] = time.perf_counter() - t_start
    if reproduce:
        res["reproduce_default_s"] = reproduce_default()
    print(_table(res))
    if json_path:
        Path(json_path).parent.mkdir(parents=True, exist_ok=True)
        Path(json_path).write_text(json.dumps(res, indent=1))
    return res


__all__ = ["run", "decoder_flops", "matmul_peak_gflops"]
