"""`aifpaper bench`: how fast the agent, the runner, the renderer and the VAE are on this machine.

Every number is the median of repeated timings, and every ratio compares two things measured in this same run
(the machine may be shared, so absolute numbers are noisy; the ratios are the result). The JSON's `machine`
entry names the CPU (its model, the avx2 / fma / avx512f flags, the kernel's ISA) and the load average when
the bench started and when it ended. The run_trials and run_sweep rates are measured both in wall time and
in this process's CPU time (time.process_time), and both are stored: another job on a shared core stretches
the first much more than the second. Timing uses untrained VAEs (the cost of a network does not depend on its
weights), or data/ideal/model.pt for the compact numbers when it exists, so the bench runs on a fresh clone.
The agent and the runner use one torch thread (decision 29 in docs/decisions.md); `threads` in the JSON
records that. The pool sweep (`parallel_sweep`) runs a fixed sweep in this process and then on a process pool
(aifpaper.sweep.process_pool), back to back, for the ratio of their wall times.

FLOP counting (`vjp_fraction_of_peak`): a forward hook records the input and output shapes of every Linear,
Conv2d and ConvTranspose2d of the decoder; a multiply-add counts as 2 FLOPs:

    Linear           2 * N * in_features * out_features
    Conv2d           2 * N * C_out * H_out * W_out * (C_in / groups) * kh * kw
    ConvTranspose2d  2 * N * C_in * H_in * W_in * (C_out / groups) * kh * kw

The agent's VJP is one forward pass and one backward pass to the input only (no weight gradients are
formed), and the backward-to-input of each of these layers costs as many FLOPs as its forward pass, so the
forward + VJP counts 2x the forward FLOPs (not the 3x of a training step, which also forms the weight
gradients). Elementwise work (bias, ReLU, upsampling, the error image) is not counted.

The peak (`peak_gflops`, `peak`) is what one core does at the kernel's vector width: the fused kernel's FMA
loop (aif_fma_peak in aifpaper/vae/fused.c, built with the kernel's flags: 12 independent chains of vector fused
multiply-adds, 2 FLOPs per lane), timed on one thread in CPU time. Where the kernel's library is unavailable
it is the float32 (n x n) @ (n x n) matmul on one thread instead (2 n^3 FLOPs, also in CPU time), and `peak`
says so. The VJP is timed in CPU time in alternation with it, so that a load change on a shared machine hits
both. The ceiling is the peak over the decoder FLOPs of one agent-step, and every agent-steps/s rate is also
stored as a fraction of its model's ceiling (`fraction_of_ceiling`: rate x FLOPs per agent-step / peak, so
rate / ceiling for the compact model). `matmul_peak_gflops` (MKL's matmul in wall time, the earlier peak)
and `ceiling_matmul_agent_steps_per_s` are kept for comparison.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import os
import platform
import resource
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

from . import vae as V
from .plumbing import paths
from .vae import fused
from .vae.model import numerics_of
from .world import SceneConfig

BATCHES = (1, 8, 64, 256)
ARCHS = ("compact", "resnet")
ORIGINAL_HZ = 20.0  # the original ran ROS2 + Gazebo at a fixed 20 Hz


# -- timing helpers -----------------------------------------------------------------------------------------
class Clock:
    """Wall seconds (time.perf_counter) and this process's CPU seconds (time.process_time) of a `with` block:
    ``with Clock() as c: ...``, then c.wall and c.cpu. The bench's one timer."""

    wall: float = 0.0
    cpu: float = 0.0

    def __enter__(self) -> Clock:
        self._t0, self._c0 = time.perf_counter(), time.process_time()
        return self

    def __exit__(self, *exc) -> None:
        self.cpu, self.wall = time.process_time() - self._c0, time.perf_counter() - self._t0

    def so_far(self) -> float:
        """Wall seconds since the block began (inside it)."""
        return time.perf_counter() - self._t0


def _median_times(fn: Callable[[], object], repeats: int, warmup: int = 1) -> tuple[float, float]:
    """(median wall time, median CPU time of this process) of fn() over `repeats` calls, after `warmup`
    untimed calls, seconds."""
    for _ in range(warmup):
        fn()
    walls, cpus = [], []
    for _ in range(repeats):
        with Clock() as c:
            fn()
        walls.append(c.wall)
        cpus.append(c.cpu)
    return statistics.median(walls), statistics.median(cpus)


def _median_time(fn: Callable[[], object], repeats: int, warmup: int = 1) -> float:
    """Median wall time of fn() over `repeats` calls, after `warmup` untimed calls, seconds."""
    return _median_times(fn, repeats, warmup)[0]


@dataclass(frozen=True)
class Sizes:
    """Sizes of one bench run."""

    repeats: int
    """Timings per measurement (the median is reported)."""
    matmul_n: int
    """Square matrix size of the matmul measurement (the earlier peak, and the peak where the kernel is
    unavailable)."""
    fma_iterations: int
    """Rounds of the kernel's FMA loop per timing of the peak."""
    agent_steps: int
    """Agent steps per timing of one batch."""
    seq_agents: int
    """Distinct agents of the one-at-a-time baseline."""
    resnet_steps: int
    """Agent steps per timing with the thesis ResNet VAE."""
    trial_length: int
    """Steps of every trial of the run_trials timing: the same length at every batch size."""
    trial_batches: tuple[int, ...]
    """Batch sizes B of the run_trials timing."""
    trial_repeats: int
    """Timings of each run_trials batch."""
    sweep: tuple[int, int]
    """(cells, steps per trial) of the run_sweep timing, one seed per cell."""
    growth_lengths: tuple[int, ...]
    """Trial lengths of the growth-with-length timing (at B = growth_batch)."""
    growth_batch: int
    """Batch size of the growth-with-length and growth-with-K timings."""
    objects: tuple[int, ...]
    """Numbers of balls K of the growth-with-K timing (untrained K-object models of the shipped shape)."""
    renders: int
    """World renders timed."""
    collect_frames: int
    """Frames of the dataset collection timing."""
    train: dict[str, tuple[int, int, int, int]]
    """Per architecture: (batch, optimizer steps per timing, warm-up calls, repeats)."""
    vjp_batches: tuple[int, ...]
    """Batches of the decoder VJP timing; the first is reported (the agent's largest batch)."""
    parallel: tuple[int, int, int]
    """(cells, steps per trial, workers) of the run_sweep timing on a process pool against one process."""


SIZES = {
    "tiny": Sizes(repeats=3, matmul_n=512, fma_iterations=1 << 20, agent_steps=3, seq_agents=4, resnet_steps=1,
                  trial_length=4, trial_batches=(1, 8), trial_repeats=1, sweep=(2, 3), growth_lengths=(2, 4),
                  growth_batch=2, objects=(1, 2), renders=20, collect_frames=20,
                  train={"compact": (8, 1, 0, 1), "resnet": (4, 1, 0, 1)}, vjp_batches=(64,), parallel=(64, 3, 2)),
    "quick": Sizes(repeats=5, matmul_n=1024, fma_iterations=1 << 24, agent_steps=20, seq_agents=16, resnet_steps=3,
                   trial_length=50, trial_batches=BATCHES, trial_repeats=2, sweep=(64, 300),
                   growth_lengths=(25, 50, 100), growth_batch=64, objects=(1, 2, 3, 4), renders=200, collect_frames=200,
                   train={"compact": (64, 1, 1, 2), "resnet": (8, 1, 0, 1)}, vjp_batches=(256, 1024),
                   parallel=(128, 40, 2)),
    "full": Sizes(repeats=7, matmul_n=2048, fma_iterations=1 << 25, agent_steps=60, seq_agents=64, resnet_steps=10,
                  trial_length=150, trial_batches=BATCHES, trial_repeats=3, sweep=(64, 300),
                  growth_lengths=(50, 150, 300), growth_batch=64, objects=(1, 2, 3, 4), renders=1000,
                  collect_frames=1000, train={"compact": (64, 3, 1, 5), "resnet": (64, 1, 1, 3)},
                  vjp_batches=(256, 1024), parallel=(256, 300, 2)),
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


# -- the machine --------------------------------------------------------------------------------------------
ISA_FLAGS = ("avx2", "fma", "avx512f")
"""The CPU flags the JSON's machine entry records: the kernel's AVX2 + FMA build, and AVX-512 (native numerics)."""


def cpu_model(cpuinfo: str | None = None) -> str:
    """The CPU's model name: the first "model name" of /proc/cpuinfo (or the given text), else platform's."""
    if cpuinfo is None:
        try:
            cpuinfo = Path("/proc/cpuinfo").read_text()
        except OSError:
            cpuinfo = ""
    for line in cpuinfo.splitlines():
        key, _, value = line.partition(":")
        if key.strip() == "model name" and value.strip():
            return value.strip()
    return platform.processor() or platform.machine()


def _load_average() -> list[float] | None:
    """os.getloadavg(): runnable processes averaged over 1, 5 and 15 minutes; None where the platform has none."""
    try:
        return [round(x, 2) for x in os.getloadavg()]
    except (AttributeError, OSError):
        return None


def compiled_parts() -> dict[str, bool]:
    """Which of the package's exact C parts run here (render.c, agent.c, worlds.c: each builds and loads)."""
    from . import agent, render, worlds

    return {name: m.compiled_unavailable() is None for name, m in (("render", render), ("agent", agent),
                                                                  ("worlds", worlds))}  # fmt: skip


def machine_entry() -> dict:
    """The JSON's `machine`: CPU count and model, the ISA flags that matter (ISA_FLAGS) and the kernel's ISA,
    which exact C parts run (compiled_parts), torch, Python, the numerics record, and the load average at the
    start (run adds the one at the end)."""
    flags = fused.cpu_flags()
    return {"cpu_count": os.cpu_count(), "cpu_model": cpu_model(), "isa": {f: f in flags for f in ISA_FLAGS},
            "kernel_isa": fused.kernel_record()["kernel_isa"], "compiled": compiled_parts(), "torch": torch.__version__,
            "python": platform.python_version(), "processor": platform.processor() or platform.machine(),
            "numerics": numerics_of(V.load_vae().decoder, SceneConfig.renderer),
            "load_average_start": _load_average()}  # fmt: skip


# -- the measurements ---------------------------------------------------------------------------------------
def matmul_peak_gflops(n: int, repeats: int, cpu: bool = False, device: torch.device | str = "cpu") -> float:
    """The float32 (n x n) @ (n x n) matmul rate, GFLOP/s (2 n^3 FLOPs per product; on the CPU on the torch
    threads set), in wall time (cpu: CPU time), median of `repeats` after two untimed products. On another device
    each product is synchronised, and TF32 is off for the measurement (and restored): it is not float32."""
    device = torch.device(device)
    g = torch.Generator().manual_seed(0)
    a, b = (torch.randn(n, n, generator=g).to(device) for _ in range(2))
    out = torch.empty(n, n, device=device)

    def product():
        torch.mm(a, b, out=out)
        if device.type == "cuda":
            torch.cuda.synchronize(device)

    tf32 = torch.backends.cuda.matmul.allow_tf32
    torch.backends.cuda.matmul.allow_tf32 = False
    try:
        return 2 * n**3 / _median_times(product, repeats, warmup=2)[int(cpu)] / 1e9
    finally:
        torch.backends.cuda.matmul.allow_tf32 = tf32


def fma_peak_gflops(iterations: int, repeats: int) -> float:
    """The kernel's FMA loop (fused.fma_loop: `iterations` rounds) on this thread, GFLOP/s in CPU time (median
    of `repeats` timings after one untimed call). RuntimeError where the kernel is unavailable."""
    flops = fused.fma_loop(iterations)[0]
    return flops / _median_times(lambda: fused.fma_loop(iterations), repeats)[1] / 1e9


def peak(sizes: Sizes, repeats: int | None = None) -> dict:
    """The peak of one core in CPU time (module docstring): {"gflops", "source" ("fma_loop", or "matmul" where
    the kernel is unavailable), "clock", "why" (why the FMA loop was not used, else None), "isa" (the kernel's
    ISA), and the loop's iterations or the matmul's n}."""
    repeats = sizes.repeats if repeats is None else repeats
    isa = fused.kernel_record()["kernel_isa"]
    if fused.available():
        return {"gflops": fma_peak_gflops(sizes.fma_iterations, repeats), "source": "fma_loop",
                "clock": "process_time", "why": None, "isa": isa, "iterations": sizes.fma_iterations}  # fmt: skip
    return {"gflops": matmul_peak_gflops(sizes.matmul_n, repeats, cpu=True), "source": "matmul",
            "clock": "process_time", "why": f"the kernel is unavailable ({fused.why_unavailable()}): MKL's matmul",
            "isa": isa, "matmul_n": sizes.matmul_n}  # fmt: skip


def agent_rate(vae: V.VAE, focus, B: int, steps: int, repeats: int) -> float:
    """Agent-steps per second of one batched Agent of B agents (B * steps / time of `steps` steps)."""
    from .agent import Agent

    agent = Agent(vae, focus, seeds=range(B))
    s_n, s_p, image = _inputs(B, vae.config.n_objects)
    agent.reset(s_n, s_p, image)

    def run():
        for _ in range(steps):
            agent.step(s_n, s_p, image)

    return B * steps / _median_time(run, repeats)


def sequential_rate(vae: V.VAE, focus, n_agents: int, steps: int, repeats: int) -> float:
    """Agent-steps per second stepping n_agents single-agent Agents one after the other (the unbatched way)."""
    from .agent import Agent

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


def _faults() -> int:
    """Minor page faults of this process so far (a page the allocator gave back and touched again)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_minflt


def trial_rate(B: int, length: int, repeats: int, vae: V.VAE | None = None, focus=None,
               device: torch.device | str = "cpu") -> dict:  # fmt: skip
    """The whole run_trials call (worlds, render, agent, logs) for B `shift_moving` trials of `length` steps:
    {"agent_steps_per_s" (wall time), "agent_steps_per_cpu_s" (this process's CPU time), "page_faults_per_step"}
    (minor faults per lockstep step), each the median over the timings. Wall time runs from the call to the
    host logs it returns, so on a device it includes the device's work.

    vae None: the trials' own condition brings its model (the default condition's, as a user runs them).
    device: run_trials' (the CPU: the CPU loop with its host shortcuts; another: the sync-free loop)."""
    from .trial import presets, run_trials, with_seeds

    specs = with_seeds(dataclasses.replace(presets["shift_moving"], length=length), range(B))
    run = functools.partial(run_trials, vae=vae, focus=focus, progress=False, device=device)
    run(specs[:1])  # loads the model, builds the kernels
    walls, cpus, faults = [], [], []
    for _ in range(repeats):
        f0 = _faults()
        with Clock() as c:
            run(specs)
        walls.append(c.wall)
        cpus.append(c.cpu)
        faults.append((_faults() - f0) / length)
    return {"agent_steps_per_s": B * length / statistics.median(walls),
            "agent_steps_per_cpu_s": B * length / statistics.median(cpus),
            "page_faults_per_step": statistics.median(faults)}  # fmt: skip


def _sweep_args(cells: int, steps: int) -> tuple:
    """(base, grid) of the fixed sweep: `cells` values of alpha (0.1-0.9) of `focus_moving`, `steps` steps."""
    from .trial import presets

    base = dataclasses.replace(presets["focus_moving"], length=steps)
    return base, [{"alpha": round(0.1 + 0.8 * i / max(cells - 1, 1), 6)} for i in range(cells)]


def sweep_rate(cells: int, steps: int) -> dict:
    """A fixed run_sweep without its cache, in this process: `cells` values of alpha (0.1-0.9) x one seed of
    `focus_moving` trials of `steps` steps, in its default batches; seconds in wall and CPU time, agent-steps/s
    of each (every row the logs hold)."""
    from .sweep import run_sweep

    base, grid = _sweep_args(cells, steps)
    with Clock() as c:
        df = run_sweep(base, grid, seeds=[0], cache=False, progress=False)
    cpu, sec = c.cpu, c.wall
    return {"cells": cells, "steps": steps, "seconds": sec, "cpu_seconds": cpu,
            "agent_steps_per_s": cells * steps / sec, "agent_steps_per_cpu_s": cells * steps / cpu,
            "diverged": int((df["status"] != "ok").sum())}  # fmt: skip


PAUSE_S = 0.5
"""How long each worker's clock reading sleeps (_worker_clock), seconds."""


def _worker_clock(pause_s: float) -> tuple[int, float]:
    """(pid, CPU seconds so far) of the pool worker that runs it, after sleeping `pause_s` (so that each of a
    pool's workers takes one of as many calls submitted at once)."""
    time.sleep(pause_s)
    return os.getpid(), time.process_time()


def _worker_clocks(pool, workers: int) -> dict[int, float]:
    """Every worker's CPU seconds so far, by pid (fewer entries where one worker took two calls)."""
    return dict(f.result() for f in [pool.submit(_worker_clock, PAUSE_S) for _ in range(workers)])


def parallel_sweep(cells: int, steps: int, workers: int) -> dict:
    """The fixed sweep (sweep_rate's, without its cache) in this process against a pool of `workers`
    (sweep.process_pool; run_sweep splits the cells into tasks for it), back to back.

    "one_process" and "pool": wall and CPU seconds (the pool's: this process's and its workers' during the
    sweep; None where a worker could not be told apart) and agent-steps/s; "pool_start_s": wall seconds to
    start the workers (a fresh interpreter each, importing torch and aifpaper), not in the pool's seconds;
    "speedup": one process's wall time over the pool's (without and with its start), "cpu_ratio": the pool's CPU
    time over one process's; "same_rows": whether the two DataFrames are equal."""
    from .sweep import process_pool, run_sweep

    base, grid = _sweep_args(cells, steps)
    kw = dict(seeds=[0], cache=False, progress=False)
    with Clock() as c:
        one = run_sweep(base, grid, **kw)
    one_cpu, one_s = c.cpu, c.wall
    with Clock() as start, process_pool(workers) as pool:
        before = _worker_clocks(pool, workers)
        start_s = start.so_far() - PAUSE_S
        with Clock() as c:
            two = run_sweep(base, grid, executor=pool, workers=workers, **kw)
        parent_cpu, pool_s = c.cpu, c.wall
        after = _worker_clocks(pool, workers)
    same = len(before) == workers and set(before) == set(after)
    pool_cpu = parent_cpu + sum(after[p] - before[p] for p in before) if same else None
    rows = cells * steps
    return {"cells": cells, "steps": steps, "workers": workers,
            "one_process": {"seconds": one_s, "cpu_seconds": one_cpu, "agent_steps_per_s": rows / one_s,
                            "agent_steps_per_cpu_s": rows / one_cpu},
            "pool": {"seconds": pool_s, "cpu_seconds": pool_cpu, "parent_cpu_seconds": parent_cpu,
                     "agent_steps_per_s": rows / pool_s},
            "pool_start_s": start_s, "speedup": one_s / pool_s, "speedup_with_start": one_s / (pool_s + start_s),
            "cpu_ratio": None if pool_cpu is None else pool_cpu / one_cpu,
            "same_rows": bool(one.equals(two))}  # fmt: skip


def objects_rate(K: int, B: int, length: int) -> dict:
    """run_trials agent-steps/s (wall and CPU time) with K static balls and an untrained K-object model of the
    shipped shape (the cost of a network does not depend on its weights), and that model's decoder FLOPs per
    agent-step; rows counts the logged steps (a diverging untrained agent stops early and is counted as far
    as it ran)."""
    from . import colors
    from .needs import ConstantNeeds
    from .trial import TrialSpec, run_trials, with_seeds

    torch.manual_seed(K)
    vae = V.VAE(V.VAEConfig(**V.ARCHS["compact"], n_objects=K)).eval()
    scene = SceneConfig.static(**{n: (4.0, 1.5 - k, 1.0) for k, n in enumerate(list(colors.RGB)[:K])})
    spec = TrialSpec(f"objects-{K}", scene, length=length, needs=ConstantNeeds(tuple(float(k == 0) for k in range(K))),
                     other=None if K == 1 else 1, condition="ideal")  # fmt: skip
    specs = with_seeds(spec, range(B))
    run_trials(specs[:1], vae, _focus(vae), progress=False, on_divergence="mark")
    with Clock() as c:
        logs = run_trials(specs, vae, _focus(vae), progress=False, on_divergence="mark")
    cpu, sec = c.cpu, c.wall
    rows = sum(len(log) for log in logs)
    return {"K": K, "rows": rows, "agent_steps_per_s": rows / sec, "agent_steps_per_cpu_s": rows / cpu,
            "flop_per_agent_step": _agent_flops(vae)}  # fmt: skip


PROFILE_PARTS = ("setup", "reset", "render", "world", "decoder_forward", "decoder_vjp", "agent_rest", "sense",
                 "logging")  # fmt: skip
"""The parts of a run_trials call in `trial_profile`: building worlds and agent; the agents' first beliefs
(one encoder call per agent, so that its bits do not depend on the batch); drawing the images; the rest of
the world step (balls, controller, sensors); the decoder's forward pass and its vector-Jacobian product (the
fused kernel does both in one pass, counted under "decoder_vjp"); the rest of the agent step; needs and
sensing; the log rows and the DataFrames."""


def trial_profile(B: int, length: int, fused_kernel: bool = True) -> dict:
    """Where one run_trials call of B `shift_moving` trials spends its time: fractions of PROFILE_PARTS.

    The runner reports each part of a step to a clock; the renderer and the decoder calls are timed inside
    the parts that call them and taken out of those. fused_kernel False times the autograd path (forward
    and VJP apart: the decoder's forward hooks mark the forward pass)."""
    from . import agent as agent_mod
    from . import condition as conditions
    from . import trial, worlds
    from .vae import fused

    spec = dataclasses.replace(trial.presets["shift_moving"], length=length)
    specs = trial.with_seeds(spec, range(B))
    vae, focus = conditions.load(spec.condition)
    acc = dict.fromkeys(PROFILE_PARTS, 0.0)
    inner = [0.0]  # nested time since the last clock call
    last = [time.perf_counter()]

    def clock(label: str):
        now = time.perf_counter()
        acc[{"log": "logging", "agent": "agent_rest"}.get(label, label)] += now - last[0] - inner[0]
        last[0], inner[0] = now, 0.0

    def timed(part: str, fn):
        def wrapper(*args, **kwargs):
            t0 = time.perf_counter()
            out = fn(*args, **kwargs)
            dt = time.perf_counter() - t0
            acc[part] += dt
            inner[0] += dt
            return out

        return wrapper

    fwd = [0.0]
    hooks = [vae.decoder.register_forward_pre_hook(lambda m, a: fwd.__setitem__(0, time.perf_counter())),
             vae.decoder.register_forward_hook(lambda m, a, o: acc.__setitem__(
                 "decoder_forward", acc["decoder_forward"] + time.perf_counter() - fwd[0]))]  # fmt: skip
    old_vjp, old_render = agent_mod.decoder_vjp, worlds.Worlds._render
    path = None if fused_kernel else "autograd"
    try:
        trial.run_batch(specs[:1], vae=vae, focus=focus, progress=False, decoder=path)  # warm-up (kernel build)
        agent_mod.decoder_vjp = timed("decoder_vjp", old_vjp)
        worlds.Worlds._render = timed("render", old_render)
        for k in acc:
            acc[k] = 0.0
        last[0], inner[0] = time.perf_counter(), 0.0
        t0 = time.perf_counter()
        trial.run_batch(specs, vae=vae, focus=focus, progress=False, clock=clock, decoder=path)
        total = time.perf_counter() - t0
    finally:
        agent_mod.decoder_vjp, worlds.Worlds._render = old_vjp, old_render
        for h in hooks:
            h.remove()
    acc["decoder_vjp"] -= acc["decoder_forward"]  # the forward ran inside the timed decoder_vjp call
    return {"B": B, "length": length, "fused": bool(fused_kernel and fused.available()), "seconds": total,
            "fractions": {k: acc[k] / total for k in PROFILE_PARTS}}  # fmt: skip


def render_fps(n: int, repeats: int, renderer: str = "torch") -> float:
    """Worlds.render() calls per second on a Worlds of one (one 32 x 32 image of two balls at a time) with
    `renderer`."""
    from .trial import INVISIBLE
    from .worlds import Worlds

    with Worlds([dataclasses.replace(INVISIBLE, renderer=renderer)]) as w:
        orient = torch.from_numpy(np.random.default_rng(0).uniform(-30, 30, (n, 1, 2)))

        def run():
            for o in orient:
                w.place(orientation=o)
                w.render()

        return n / _median_time(run, repeats)


def batched_render_fps(B: int, repeats: int) -> float:
    """Frames per second of aifpaper.render.render drawing B worlds of two balls in one call."""
    from .render import render
    from .trial import INVISIBLE

    g = np.random.default_rng(0)
    pos = torch.as_tensor(np.array([b.position for b in INVISIBLE.balls]))[None].expand(B, -1, -1).contiguous()
    pitch, yaw = (torch.as_tensor(g.uniform(-30, 30, B)) for _ in range(2))
    radius = torch.tensor([b.radius for b in INVISIBLE.balls], dtype=torch.float64)
    color = torch.tensor([b.color for b in INVISIBLE.balls], dtype=torch.float32)
    out = torch.empty(B, 3, 32, 32)
    return B / _median_time(lambda: render(pos, pitch, yaw, radius, color, INVISIBLE.background, out=out), repeats)


def collect_fps(n: int, repeats: int) -> float:
    """Dataset collection rate (dataset.collect without the cache), frames per second."""
    from .dataset import DatasetConfig, collect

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


def _agent_flops(vae: V.VAE) -> int:
    """FLOPs of one agent step's decoder forward + VJP: the fused kernel's own count where it runs, else 2x
    the counted forward FLOPs (module docstring)."""
    if fused.supports(vae.decoder) and fused.available():
        return fused.flops_per_row(vae.decoder)
    return 2 * decoder_flops(vae.decoder, torch.zeros(1, vae.latent_dim))


def vjp_rate(vae: V.VAE, batch: int, repeats: int, sizes: Sizes, autograd: bool = False) -> dict:
    """The agent's batched decoder forward + VJP at `batch` (wall and CPU seconds, counted GFLOP, GFLOP/s in
    CPU time) and its fraction of the peak (`peak`, one timing per repeat), the two timed in alternation so
    that a load change on a shared machine hits both. autograd: time the autograd path (chunked, vae.model)
    instead of the fused kernel."""
    from .vae.model import autograd_vjp, decoder_vjp

    _, _, image = _inputs(batch, vae.config.n_objects)
    z = torch.randn(batch, vae.latent_dim, generator=torch.Generator().manual_seed(0))
    flops = batch * (2 * decoder_flops(vae.decoder, z[:1]) if autograd else _agent_flops(vae))
    vjp = autograd_vjp if autograd else decoder_vjp
    fn = lambda: vjp(vae.decoder, z, image)  # noqa: E731
    secs, cpus, peaks = [], [], []
    for _ in range(repeats):
        wall, cpu = _median_times(fn, 1)
        secs.append(wall)
        cpus.append(cpu)
        peaks.append(peak(sizes, 1)["gflops"])
    sec, cpu, top = statistics.median(secs), statistics.median(cpus), statistics.median(peaks)
    gflops = flops / cpu / 1e9
    return {
        "seconds": sec,
        "cpu_seconds": cpu,
        "gflop": flops / 1e9,
        "gflops": gflops,
        "peak_gflops": top,
        "fraction_of_peak": gflops / top,
        "path": "autograd"
        if autograd
        else "fused"
        if fused.supports(vae.decoder) and fused.available()
        else "autograd",
    }


def reproduce_default() -> dict:
    """Run `aifpaper reproduce --profile default` as a subprocess; its per-notebook seconds and total."""
    subprocess.run([sys.executable, "-m", "aifpaper.cli", "reproduce", "--profile", "default"], check=True)
    return json.loads(paths.build("reproduce-default.json").read_text())


# -- the run ------------------------------------------------------------------------------------------------
def fractions_of_ceiling(res: dict) -> dict:
    """Every agent-steps/s rate of a run's results as a fraction of its model's ceiling (the peak over the
    model's decoder FLOPs per agent-step; for the compact model res["ceiling_agent_steps_per_s"]), keyed like
    the rates. The pool's sweep rate is taken against `workers` cores' ceilings."""
    ceiling = res["ceiling_agent_steps_per_s"]
    top = res["peak_gflops"] * 1e9

    def per(rates: dict) -> dict:
        return {k: r / ceiling for k, r in rates.items()}

    b1 = res["agent_steps_per_s_b1"]
    g, sw, par = res["growth"], res["sweep"], res["parallel_sweep"]
    return {
        "agent_steps_per_s_b1": {"compact": b1["compact"] / ceiling,
                                 "resnet": b1["resnet"] * res["resnet_flop_per_agent_step"] / top},
        "agent_steps_per_s": per(res["agent_steps_per_s"]),
        "trial_steps_per_s": per(res["trial_steps_per_s"]),
        "trial_steps_per_cpu_s": per(res["trial_steps_per_cpu_s"]),
        "sweep": {"wall": sw["agent_steps_per_s"] / ceiling, "cpu": sw["agent_steps_per_cpu_s"] / ceiling},
        "growth_length": per(g["length"]),
        "growth_length_cpu": per(g["length_cpu"]),
        "growth_objects": {K: {"wall": r["agent_steps_per_s"] * r["flop_per_agent_step"] / top,
                               "cpu": r["agent_steps_per_cpu_s"] * r["flop_per_agent_step"] / top}
                           for K, r in g["objects"].items()},
        "parallel_sweep": {"one_process": par["one_process"]["agent_steps_per_s"] / ceiling,
                           "pool": par["pool"]["agent_steps_per_s"] / (par["workers"] * ceiling)},
    }  # fmt: skip


def _pct(x: float) -> str:
    return f"{100 * x:.0f}%"


def _table(res: dict) -> str:
    m, p, f = res["machine"], res["peak"], res["fraction_of_ceiling"]
    isa = ", ".join(k for k, v in m["isa"].items() if v) or "none of " + "/".join(ISA_FLAGS)
    load = f"load average {m['load_average_start']} at the start, {m['load_average_end']} at the end"
    c = ", ".join(k for k, v in m["compiled"].items() if v) or "none"
    rows = [("machine", f"{m['cpu_model']}, {m['cpu_count']} CPUs ({isa}; kernel {m['kernel_isa']}; C: {c}), "
                        f"torch {m['torch']}, {res['threads']} thread(s) for agent work"),
            ("load", load),
            ("peak (1 thread, CPU time)", f"{p['gflops']:,.1f} GFLOP/s from the {p['source']}"
                                          + (f" ({p['why']})" if p["why"] else ""))]  # fmt: skip
    mm = res["matmul_peak_gflops"]
    rows.append(("matmul (MKL, 1 thread, wall time)", f"{mm:,.1f} GFLOP/s = {_pct(mm / p['gflops'])} of the peak"))
    ceiling, L = res["ceiling_agent_steps_per_s"], res["trial_length"]
    flop = res["decoder_flop_per_agent_step"]
    rows.append(("ceiling (decoder FLOPs at the peak)",
                 f"{ceiling:,.0f} agent-steps/s ({flop / 1e6:.2f} MFLOP per agent-step)"))  # fmt: skip
    for arch in ARCHS:
        r, frac = res["agent_steps_per_s_b1"][arch], f["agent_steps_per_s_b1"][arch]
        rows.append((f"agent B=1 ({arch})", f"{r:,.0f} steps/s = {res['agent_b1_vs_20hz'][arch]:,.1f}x 20 Hz, "
                     f"{_pct(frac)} of its ceiling"))  # fmt: skip
    for B in BATCHES:
        r, s = res["agent_steps_per_s"][str(B)], res["batched_speedup"][str(B)]
        frac = _pct(f["agent_steps_per_s"][str(B)])
        rows.append((f"agent B={B} (compact)", f"{r:,.0f} agent-steps/s = {s:,.1f}x one at a time, {frac} of the "
                     "ceiling"))  # fmt: skip
    for B, r in res["trial_steps_per_s"].items():
        cpu, faults = res["trial_steps_per_cpu_s"][B], res["page_faults_per_step"][B]
        rows.append((f"run_trials B={B}, {L} steps", f"{r:,.0f} agent-steps/s wall = {_pct(r / ceiling)}, {cpu:,.0f} "
                     f"CPU = {_pct(cpu / ceiling)} of the ceiling; {faults:,.1f} page faults per step"))  # fmt: skip
    sw = res["sweep"]
    rows.append((f"run_sweep {sw['cells']} cells x {sw['steps']} steps",
                 f"{sw['agent_steps_per_s']:,.0f} agent-steps/s wall ({sw['seconds']:.1f} s) = "
                 f"{_pct(f['sweep']['wall'])}, {sw['agent_steps_per_cpu_s']:,.0f} CPU ({sw['cpu_seconds']:.1f} s) = "
                 f"{_pct(f['sweep']['cpu'])} of the ceiling"))  # fmt: skip
    par = res["parallel_sweep"]
    one, pool = par["one_process"], par["pool"]
    if par["cpu_ratio"] is None:
        cpu = "n/a (the workers' clocks could not be told apart)"
    else:
        cpu = f"{par['cpu_ratio']:.2f}x ({pool['cpu_seconds']:.1f} s vs {one['cpu_seconds']:.1f} s)"
    rows.append((f"run_sweep {par['cells']} cells x {par['steps']} steps, {par['workers']} workers vs 1 process",
                 f"{par['speedup']:.2f}x the speed in wall time ({pool['seconds']:.1f} s vs {one['seconds']:.1f} s; "
                 f"{par['speedup_with_start']:.2f}x with the pool's {par['pool_start_s']:.1f} s start), CPU time {cpu}"
                 + ("" if par["same_rows"] else "; THE ROWS DIFFER")))  # fmt: skip
    for name, prof in res["profile"].items():
        parts = ", ".join(f"{k} {100 * v:.0f}%" for k, v in prof["fractions"].items())
        rows.append((f"profile B={prof['B']} ({name})", parts))
    g = res["growth"]
    rows.append((f"growth with length, B={g['batch']}", ", ".join(
        f"L={n}: {r:,.0f} wall, {g['length_cpu'][n]:,.0f} CPU ({_pct(f['growth_length_cpu'][n])})"
        for n, r in g["length"].items())))  # fmt: skip
    rows.append((f"growth with K, B={g['batch']}", ", ".join(
        f"K={K}: {r['agent_steps_per_s']:,.0f} wall, {r['agent_steps_per_cpu_s']:,.0f} CPU "
        f"({_pct(f['growth_objects'][K]['cpu'])})" for K, r in g["objects"].items())))  # fmt: skip
    rows.append(("render, one world at a time", f"torch {res['render_fps']:,.0f} frames/s, pybullet "
                 f"{res['render_fps_pybullet']:,.0f} frames/s"))  # fmt: skip
    batched = ", ".join(f"B={B}: {r:,.0f}" for B, r in res["render_fps_batched"].items())
    rows.append(("render, B worlds per call (torch)", batched + " frames/s"))
    rows.append(("collect", f"{res['collect_fps']:,.0f} frames/s"))
    for arch in ARCHS:
        label = f"train ({arch}, batch {res['train_batch'][arch]}, {res['train_threads']} threads)"
        rows.append((label, f"{res['train_images_per_s'][arch]:,.1f} images/s"))
    for v in res["vjp_by_batch"].values():
        detail = f"{v['gflop']:.3f} GFLOP in {1e3 * v['cpu_seconds']:.1f} ms CPU"
        frac, top = 100 * v["fraction_of_peak"], v["peak_gflops"]
        rows.append(
            (f"decoder fwd+VJP B={v['batch']}", f"{v['gflops']:,.1f} GFLOP/s = {frac:.0f}% of {top:,.0f} ({detail})")
        )
    if "reproduce_default_s" in res:
        rows.append(("reproduce --profile default", f"{res['reproduce_default_s']['total']:,.0f} s"))
    w = max(len(a) for a, _ in rows)
    return "\n".join(f"{a:<{w}}  {b}" for a, b in rows)


# -- an accelerator ------------------------------------------------------------------------------------------
DEVICE_BATCHES = (256, 1024, 4096)
"""The batch sizes `device_run` times run_trials at."""


def device_run(device: torch.device | str = "cuda", batches: tuple[int, ...] = DEVICE_BATCHES, length: int = 100,
               repeats: int = 2, matmul_n: int = 8192, json_path: str | None = None) -> dict:  # fmt: skip
    """The bench on an accelerator, short (a few minutes on one GPU): the device's exact-FP32 peak
    (`matmul_peak_gflops` on the device), the decoder FLOPs of one agent-step by autograd (2x the counted
    forward FLOPs, module docstring), hence the device's ceiling in agent-steps/s, and run_trials at each of
    `batches` (`trial_rate`, wall time) with its fraction of that ceiling. Prints a table, writes JSON to
    json_path if given, returns it. A device that is not there is a ValueError before any work."""
    device = torch.device(device)
    if device.type == "cuda" and not torch.cuda.is_available():
        raise ValueError("bench --device cuda: no CUDA device here (torch.cuda.is_available() is False)")
    res: dict = {"device": str(device), "machine": machine_entry(), "length": length}
    if device.type == "cuda":
        res["device_name"] = torch.cuda.get_device_name(device)
    t0 = time.perf_counter()
    res["peak_gflops"] = matmul_peak_gflops(matmul_n, repeats + 1, device=device)
    vae = V.load_vae()
    res["decoder_flop_per_agent_step"] = flops = 2 * decoder_flops(vae.decoder, torch.zeros(1, vae.latent_dim))
    res["ceiling_agent_steps_per_s"] = ceiling = res["peak_gflops"] * 1e9 / flops
    res["trials"] = {}
    for B in batches:
        rate = trial_rate(B, length, repeats, device=device)["agent_steps_per_s"]
        res["trials"][str(B)] = {"agent_steps_per_s": rate, "seconds": B * length / rate,
                                 "fraction_of_ceiling": rate / ceiling}  # fmt: skip
    res["bench_s"] = time.perf_counter() - t0
    lines = [f"device {res.get('device_name', res['device'])}: exact-FP32 matmul {res['peak_gflops']:.0f} GFLOP/s, "
             f"{flops / 1e6:.2f} MFLOP per agent-step, ceiling {ceiling:,.0f} agent-steps/s",
             "run_trials (shift_moving, wall time):"]  # fmt: skip
    for B, r in res["trials"].items():
        lines.append(f"  B = {B:>5}: {r['agent_steps_per_s']:>12,.0f} agent-steps/s = {_pct(r['fraction_of_ceiling'])}"
                     " of the ceiling")  # fmt: skip
    print("\n".join(lines))
    if json_path:
        Path(json_path).parent.mkdir(parents=True, exist_ok=True)
        Path(json_path).write_text(json.dumps(res, indent=1))
    return res


def run(quick: bool = False, json_path: str | None = None, reproduce: bool = False, _tiny: bool = False) -> dict:
    """Run the benchmarks, print a table and (json_path) write the results as JSON; returns them.

    quick: under a minute in all. reproduce: also time `aifpaper reproduce --profile default`.
    _tiny: a few seconds, for the test only (numbers meaningless).
    """
    cfg = SIZES["tiny" if _tiny else "quick" if quick else "full"]
    threads_before = torch.get_num_threads()
    machine = machine_entry()
    res: dict = {"quick": bool(quick), "machine": machine}
    t_start = time.perf_counter()
    try:
        torch.set_num_threads(1)
        res["threads"] = torch.get_num_threads()
        res["peak"] = peak(cfg)
        res["peak_gflops"] = res["peak"]["gflops"]
        res["matmul_peak_gflops"] = matmul_peak_gflops(cfg.matmul_n, cfg.repeats)
        vaes = _vaes()
        focus = {arch: _focus(v) for arch, v in vaes.items()}
        c_vae, c_focus = vaes["compact"], focus["compact"]

        b1 = {"compact": agent_rate(c_vae, c_focus, 1, 5 * cfg.agent_steps, cfg.repeats)}
        b1["resnet"] = agent_rate(vaes["resnet"], focus["resnet"], 1, cfg.resnet_steps, max(2, cfg.repeats // 2))
        res["agent_steps_per_s_b1"] = b1
        res["agent_b1_vs_20hz"] = {a: r / ORIGINAL_HZ for a, r in b1.items()}
        res["resnet_flop_per_agent_step"] = _agent_flops(vaes["resnet"])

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

        res["trial_length"] = cfg.trial_length
        trials = {str(B): trial_rate(B, cfg.trial_length, cfg.trial_repeats) for B in cfg.trial_batches}
        res["trial_steps_per_s"] = {B: r["agent_steps_per_s"] for B, r in trials.items()}
        res["trial_steps_per_cpu_s"] = {B: r["agent_steps_per_cpu_s"] for B, r in trials.items()}
        res["page_faults_per_step"] = {B: r["page_faults_per_step"] for B, r in trials.items()}
        res["sweep"] = sweep_rate(*cfg.sweep)
        res["parallel_sweep"] = parallel_sweep(*cfg.parallel)
        B_max = max(cfg.trial_batches)
        res["profile"] = {"fused": trial_profile(B_max, cfg.trial_length, True),
                          "autograd": trial_profile(B_max, cfg.trial_length, False)}  # fmt: skip
        Bg = cfg.growth_batch
        growth = {str(L): trial_rate(Bg, L, 1) for L in cfg.growth_lengths}
        res["growth"] = {
            "batch": Bg,
            "length": {L: r["agent_steps_per_s"] for L, r in growth.items()},
            "length_cpu": {L: r["agent_steps_per_cpu_s"] for L, r in growth.items()},
            "objects": {str(K): objects_rate(K, Bg, cfg.trial_length) for K in cfg.objects},
        }
        flops = _agent_flops(c_vae)
        res["decoder_flop_per_agent_step"] = flops
        res["ceiling_agent_steps_per_s"] = res["peak_gflops"] * 1e9 / flops
        res["ceiling_matmul_agent_steps_per_s"] = res["matmul_peak_gflops"] * 1e9 / flops
        res["fraction_of_ceiling"] = fractions_of_ceiling(res)
        res["render_fps"] = render_fps(cfg.renders, cfg.repeats)
        res["render_fps_pybullet"] = render_fps(cfg.renders, cfg.repeats, "pybullet")
        res["render_fps_batched"] = {str(B): batched_render_fps(B, cfg.repeats) for B in cfg.trial_batches}
        res["collect_fps"] = collect_fps(cfg.collect_frames, max(1, cfg.repeats // 2))

        vjps = [vjp_rate(c_vae, B, cfg.repeats, cfg) | {"batch": B} for B in cfg.vjp_batches]
        res["vjp"] = vjps[0] | {"what": "compact decoder, forward + backward to the input (vae.decoder_vjp)"}
        res["vjp_by_batch"] = {str(v["batch"]): v for v in vjps}
        res["vjp_fraction_of_peak"] = vjps[0]["fraction_of_peak"]
        res["vjp_autograd"] = vjp_rate(c_vae, cfg.vjp_batches[0], cfg.repeats, cfg, autograd=True)

        torch.set_num_threads(threads_before)  # training may use every core
        res["train_batch"] = {a: cfg.train[a][0] for a in ARCHS}
        res["train_threads"] = torch.get_num_threads()
        res["train_images_per_s"] = {a: train_rate(a, *cfg.train[a]) for a in ARCHS}
    finally:
        torch.set_num_threads(threads_before)
    res["bench_s"] = time.perf_counter() - t_start
    machine["load_average_end"] = _load_average()
    if reproduce:
        res["reproduce_default_s"] = reproduce_default()
    print(_table(res))
    if json_path:
        Path(json_path).parent.mkdir(parents=True, exist_ok=True)
        Path(json_path).write_text(json.dumps(res, indent=1))
    return res


__all__ = ["run", "device_run", "cpu_model", "decoder_flops", "fma_peak_gflops", "fractions_of_ceiling",
           "matmul_peak_gflops", "peak"]  # fmt: skip
