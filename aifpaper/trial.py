"""Trials: one spec per thesis run (Appendix A, chapter 5) and the lockstep runner.

`run_trials(specs, vae)` steps the specs' worlds as one batch (aifpaper.worlds.Worlds, a row per spec) and one
batched Agent for all of them, in lockstep, and returns one log (a pandas DataFrame, one row per step) per
spec. A step is: sense (image and proprioception as last refreshed, needs), agent step, command the cameras,
advance the worlds. On another device (`device=`) all of it stays there but each step's log rows. The log's
columns, units and attrs are those of aifpaper.logs, which builds it.
"""

from __future__ import annotations

import copy
import dataclasses
import functools
import os
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace

import numpy as np
import pandas as pd
import torch

from . import camera as C
from . import condition as conditions
from . import intentions, numerics
from .agent import Agent, AgentParams, Attention, DivergenceError, ModeSchedule
from .logs import CLOCK, clock_columns, frames, from_agent, numeric_columns, write_host, write_step
from .needs import ConstantNeeds, SinusoidNeeds, SwitchingNeeds
from .plumbing import allocator
from .plumbing.cache import jsonable
from .plumbing.checks import index, integer
from .plumbing.progress import bar
from .vae.model import numerics_of
from .world import SceneConfig, Timing
from .worlds import Worlds

Needs = ConstantNeeds | SwitchingNeeds | SinusoidNeeds
SEED_END = 2**63  # seeds are non-negative and below this (torch and numpy seed with 64-bit integers)


@dataclass(frozen=True)
class TrialSpec:
    """Everything that defines one trial."""

    name: str
    """Label of the trial (the preset name for presets)."""
    scene: SceneConfig
    """Balls, their motion, walls and background."""
    length: int = 400
    """Number of agent steps (= log rows)."""
    params: AgentParams = AgentParams()
    """Agent precisions, gains and step size (thesis baseline by default)."""
    modes: ModeSchedule = ModeSchedule.toggle(5)
    """Intention-mode schedule (Appendix A "50%" = toggle-5, decision 4)."""
    attention: Attention = Attention()
    """Argmax of the needs belief, or an internal timer (decisions 5 and 22)."""
    needs: Needs = ConstantNeeds((1.0, 0.0))
    """The needs sensor signal."""
    seed: int = 0
    """Seed of the action noise and of random ball motion: an integer in [0, 2^63 - 1] (not a bool; never
    converted from a float or a string)."""
    timing: Timing = Timing()
    """Simulated seconds per step, sensor period, camera controller."""
    cam: C.CameraConfig = C.DEFAULT
    """The camera."""
    target: int = 0
    """Object the trial is about (metrics' target)."""
    other: int | None = 1
    """The other object of the metrics (object permanence), None for one-ball scenes."""
    reference: str | None = None
    """Name of the original log this trial reproduces (aifpaper.reference.names())."""
    condition: str = "thesis"
    """What the agent perceives (aifpaper.condition): "thesis" (the fitted perception model: blob decoder,
    first-encoding error, original-statistics focus sets, stale proprioception), "ideal" (sharp VAE, its own
    focus sets, synchronous sensors), "thesis-relax" (the earlier thesis condition), a single-factor condition
    of notebook 08 or a three-ball condition."""

    def __post_init__(self):
        if self.condition not in conditions.conditions:
            raise ValueError(
                f"TrialSpec.condition = {self.condition!r} is not one of {', '.join(conditions.conditions)}"
            )
        integer("TrialSpec", "length", self.length, 1, unit=" steps")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int | np.integer) or not 0 <= self.seed < SEED_END:
            raise ValueError(f"TrialSpec.seed = {self.seed!r} is outside the valid range: integer in [0, 2^63 - 1]")
        object.__setattr__(self, "seed", int(self.seed))  # numpy integers become plain ints (logs, cache keys)
        K = len(self.scene.balls)
        nk = self.needs.k
        if nk != K:
            raise ValueError(f"TrialSpec.needs has {nk} objects but the scene has K = {K} balls")
        index("TrialSpec", "target", self.target, K)
        if self.other is not None:
            index("TrialSpec", "other", self.other, K)
            if self.other == self.target:
                raise ValueError(f"TrialSpec.other = {self.other!r} is the target: the other object must differ")
        if self.attention.kind == "timer" and self.attention.first >= K:
            raise ValueError(f"TrialSpec.attention.first = {self.attention.first} >= K = {K}")

    @property
    def others(self) -> tuple[int, ...]:
        """Every object but the target, in index order: the non-target objects whose perception and
        permanence the metrics score when K > 2 (metrics.summarize(..., others=spec.others)); `other` stays
        the one object of the thesis metrics."""
        return tuple(k for k in range(len(self.scene.balls)) if k != self.target)

    def to_dict(self) -> dict:
        """A JSON-friendly description (for log attrs and cache keys)."""
        return jsonable(dataclasses.asdict(self)) | {"needs_kind": type(self.needs).__name__}


# -- presets: thesis Appendix A and chapter 5 (docs/model.md, Trials; reference_metrics.json) ------------
IN_VERTICAL = SceneConfig.static(red=(4, 0, 2), blue=(4, 0, 0))
IN_VERTICAL_OFFSET = SceneConfig.static(red=(4, 0.25, 2), blue=(4, -0.25, 0))
INVISIBLE = SceneConfig.static(red=(4, 2.5, 1), blue=(4, -2.5, 1))  # worlds/static_test.world
VISIBLE = SceneConfig.static(red=(4, 1, 1), blue=(4, -1, 1))
SHIFT_VISIBLE = SceneConfig.static(red=(4, 1.5, 1), blue=(4, -1.5, 1))
MOVING_EX4 = SceneConfig.triangle(red_y=0.124, blue_y=-0.124, red_vy=-0.2)
MOVING_EX5 = SceneConfig.triangle(red_y=0.363, blue_y=-0.363, red_vy=0.2)

BLUE = ConstantNeeds((0.0, 1.0))
MOVING_PARAMS = AgentParams(alpha=0.1, beta=0.07)

# beyond the thesis: three balls in view, red and blue 6.7 px up-left and up-right of the centre (14 deg of
# pitch and of yaw), green 4.8 px below it, 9.5 px or more apart; the K = 3 model of data/three/ (aifpaper.objects)
THREE = SceneConfig.static(red=(4, 1, 2), blue=(4, -1, 2), green=(4, 0, 0))
THREE_PERIOD = 150  # steps per phase of the attention cycle: a 10 px saccade and settling, with room to spare


def _presets() -> dict[str, TrialSpec]:
    ex1, ex6, ex2, ex3 = "ex1-focus_on_static/ex1_", "ex6-mean_vs_closest/", "ex2-attn_change_static/", "ex3-"
    closest, mean = ModeSchedule.fixed("closest"), ModeSchedule.fixed("mean")
    P = {}

    def add(name, scene, **kw):
        P[name] = TrialSpec(name=name, scene=scene, **kw)

    add("focus_static_visible_red", IN_VERTICAL, length=305, reference=ex1 + "red-in")
    add("focus_static_visible_blue", IN_VERTICAL_OFFSET, length=305, needs=BLUE, target=1, other=0,
        reference=ex1 + "blue-in")  # fmt: skip
    add("focus_static_invisible_red", INVISIBLE, length=304, reference=ex1 + "red-out")
    add("focus_static_invisible_blue", INVISIBLE, length=304, needs=BLUE, target=1, other=0,
        reference=ex1 + "blue-out")  # fmt: skip
    add("focus_moving", MOVING_EX4, length=400, params=MOVING_PARAMS, modes=closest,
        reference="ex4-focus_on_moving/red")  # fmt: skip
    add("shift_static_visible", SHIFT_VISIBLE, length=300, modes=closest, attention=Attention.timer(100),
        reference=ex2 + "red_first")  # fmt: skip
    add("shift_static_invisible", INVISIBLE, length=300, modes=closest, attention=Attention.timer(100),
        reference=ex3 + "attn_change_static_obj_permanence/only_closest")  # fmt: skip
    add("shift_static_invisible_toggle", INVISIBLE, length=300, attention=Attention.timer(100),
        reference=ex3 + "attn_change_static_obj_permanence/exchanging_mean_closest")  # fmt: skip
    add("shift_moving", MOVING_EX5, length=600, params=AgentParams(alpha=0.25, beta=0.07),
        attention=Attention.timer(300), reference="ex5-attn_change_moving/attn300")  # fmt: skip
    for vis, scene in (("visible", VISIBLE), ("invisible", INVISIBLE)):
        for m, sched in (("mean", mean), ("closest", closest)):
            add(
                f"modes_{vis}_{m}",
                scene,
                length=400,
                modes=sched,
                reference=f"{ex6}{vis.replace('ible', '')}_{m}",
            )
    for label, n in (("10", 10), ("14", 7), ("20", 5), ("25", 4), ("50", 2)):
        add(
            f"ratio_{label}",
            INVISIBLE,
            length=400,
            modes=ModeSchedule.ratio(n),
            reference=f"{ex6}change_{label}",
        )
    add("precision_baseline", INVISIBLE, length=400, reference="ex8-precisions/alpha/alpha0.5")
    for rule in ("attended", "largest_error", "smallest_error", "mean"):  # the original code's action rules
        add(f"action_{rule}", INVISIBLE, length=400, params=AgentParams(action_rule=rule))
    for k, ball in enumerate(THREE.names):  # beyond the thesis (no original log): aifpaper.objects
        add(f"three_focus_{ball}", THREE, length=305, needs=ConstantNeeds(tuple(float(i == k) for i in range(3))),
            target=k, other=(k + 1) % 3, condition="ideal3")  # fmt: skip
    add("three_cycle", THREE, length=3 * THREE_PERIOD - 1, modes=closest, needs=ConstantNeeds((1.0, 0.0, 0.0)),
        attention=Attention.timer(THREE_PERIOD), condition="ideal3")  # fmt: skip
    return P


class _Presets(dict):
    def __missing__(self, key):
        import difflib

        close = difflib.get_close_matches(str(key), self.keys(), n=3)
        hint = f" Did you mean {', '.join(close)}?" if close else ""
        raise KeyError(f"unknown preset {key!r}.{hint} Valid presets: {', '.join(sorted(self))}")


presets: Mapping[str, TrialSpec] = _Presets(_presets())


# -- the runner ----------------------------------------------------------------------------------------------
@dataclass
class _Recorder:
    """A trial's status, error and point-of-view frames, gathered during the run for its log's attrs."""

    spec: TrialSpec
    status: str = "ok"
    error: str | None = None
    pov: dict = field(default_factory=dict)


MEMORY_CAP = 64 * 2**30
"""The most memory one run_trials call may plan to use, bytes (64 GiB), wherever the system has more: the limit
is the smaller of this and the memory available when the call starts (memory_limit)."""
MEMINFO = "/proc/meminfo"
"""Where Linux reports MemAvailable, the memory it can hand out without swapping (memory_limit)."""
WORK_BYTES_PER_PIXEL = (72, 24)
"""Working memory of one trial (its world, renderer and agent) per camera pixel, bytes: a base plus this much per
ball. Measured (peak resident memory of 1,000 against 5,000 trials, thesis camera of 32 x 32 pixels): 107 KB a
trial with K = 2 balls, 127 KB with K = 3, about (64 + 20 K) bytes a pixel; rounded up."""
GIB = 2**30


def memory_limit() -> int:
    """The memory run_trials may plan to use, bytes: the smaller of MEMORY_CAP and the memory available now.

    Available: MemAvailable of MEMINFO on Linux; where that cannot be read, the free physical pages
    (os.sysconf SC_AVPHYS_PAGES x SC_PAGE_SIZE, which leaves out reclaimable caches, so it is smaller); where
    neither can be read (macOS, Windows) or gives no positive number, MEMORY_CAP alone."""
    available = 0
    try:
        with open(MEMINFO, encoding="ascii") as f:
            line = next((x for x in f if x.startswith("MemAvailable:")), "")
        available = int(line.split()[1]) * 1024  # the kernel writes kB (KiB)
    except (OSError, ValueError, IndexError):
        try:
            available = os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
        except (AttributeError, OSError, ValueError):
            pass
    return min(MEMORY_CAP, available) if available > 0 else MEMORY_CAP


def _batch(spec: TrialSpec, vae) -> tuple:
    """The batch a spec runs in (run_trials): one per model and renderer."""
    return spec.condition if vae is None else "", spec.scene.renderer


def memory_estimate(specs: Sequence[TrialSpec], vae=None, device: torch.device | str = "cpu") -> tuple[int, int]:
    """(total, logs): the memory run_trials(specs, vae, device=device) needs at its peak, bytes.

    Per batch (_batch) of B trials, T steps (its longest trial's) and K balls, the logs: B x T x (8 n + 8) for
    the runner's float64 rows of n = len(numeric_columns(K)) columns (34 for K = 2) and their mode names (pointers),
    plus B x T x (8 n + 64) for the DataFrames built from them at the end (the numbers again, a mode name of
    up to 64 bytes a row), all of them held at once; and on the CPU the trials' working memory, B x H x W x
    WORK_BYTES_PER_PIXEL. On another device only the logs come to the host, and only they count here."""
    groups: dict[tuple, list[TrialSpec]] = {}
    for s in specs:
        groups.setdefault(_batch(s, vae), []).append(s)
    total = logs = 0
    for group in groups.values():
        B, T, K = len(group), max(s.length for s in group), max(len(s.scene.balls) for s in group)
        n = len(numeric_columns(K))
        logs += B * T * ((8 * n + 8) + (8 * n + 64))
        if torch.device(device).type == "cpu":
            base, per_ball = WORK_BYTES_PER_PIXEL
            total += sum(s.cam.height * s.cam.width for s in group) * (base + per_ball * K)
    return total + logs, logs


def check_memory(specs: Sequence[TrialSpec], vae=None, device: torch.device | str = "cpu") -> None:
    """MemoryError naming the estimate and the limit where run_trials(specs, vae, device=device) would need
    more than memory_limit() (memory_estimate); run_trials checks it first, the CLI before its model loads."""
    need, logs = memory_estimate(specs, vae, device)
    limit = memory_limit()
    if need > limit:
        T = max(s.length for s in specs)
        what = "MEMORY_CAP" if limit == MEMORY_CAP else "the memory available now, below MEMORY_CAP"
        raise MemoryError(
            f"run_trials: {len(specs)} trial(s) of up to {T} steps need about {need / GIB:.1f} GiB of memory (logs "
            f"{logs / GIB:.1f} GiB), over the limit of {limit / GIB:.1f} GiB ({what}); run fewer or shorter trials"
        )


def run_trials(
    specs: Sequence[TrialSpec],
    vae=None,
    focus: Sequence[torch.Tensor] | None = None,
    pov_steps: Sequence[int] = (),
    progress: bool = True,
    on_divergence: str = "raise",
    device: torch.device | str = "cpu",
    host_shortcuts: bool | None = None,
    model=None,
    decoder: str | None = None,
    renderer: str | None = None,
) -> list[pd.DataFrame]:
    """Run the trials in lockstep with one batched agent per condition; one log per spec, in order.

    What the agents perceive with: by default each spec's condition brings its model and focus sets
    (aifpaper.condition). model: one for every spec instead: a condition name, a bundle folder, or an
    aifpaper.condition.Model (a VAE with its own focus sets). vae and focus: the same as two values; focus
    without vae is an error, and vae without focus takes the focus sets of the bundle it was loaded from
    (aifpaper.vae.load_vae records it), an error for a VAE that was not loaded from one.
    Each spec's condition always sets its sensing (stale proprioception).
    pov_steps: 1-based steps at which to keep point-of-view frames (sensed image, prediction, believed and
    intended pixel positions) in ``log.attrs["pov"]``. on_divergence: "raise" (DivergenceError naming the
    step, the quantity and the parameters) or "mark" (that trial's log stops there, attrs status
    "diverged"; the others go on). device: where the worlds, the renderer and the agent run ("cuda" on a
    GPU); off the CPU (or with host_shortcuts=False, which runs the same operations on the CPU) the loop never
    waits for the device within a step: log rows, modes and live masks are buffered there and copied to the
    host every FLUSH steps, and the finiteness and divergence checks are read then (a DivergenceError may thus
    come up to FLUSH - 1 steps after the step it names).
    The numerics are arguments, recorded in every log's attrs ("numerics", "device"): device (above);
    decoder, the decoder path, "auto" (the fused kernel where it applies), "fused" (or a ValueError saying why
    not) or "autograd" (None: aifpaper.numerics.DECODER, which $AIFPAPER_FUSED set when aifpaper was imported);
    renderer, what draws every trial's images, "torch" or "pybullet" (None: each scene's SceneConfig.renderer;
    given, it replaces the scenes' own, so the logs' specs say it too).
    Before any model loads or world starts, a MemoryError names the estimated need (memory_estimate) and the
    limit (memory_limit) where it is over.
    """
    specs = list(specs)
    if not specs:
        raise ValueError("run_trials: no specs given")
    if on_divergence not in ("raise", "mark"):
        raise ValueError(f"on_divergence = {on_divergence!r}; valid: 'raise', 'mark'")
    for s in specs:
        if not isinstance(s, TrialSpec):
            raise TypeError(f"run_trials expects TrialSpec objects, got {type(s).__name__}")
    specs = [drawn_by(s, renderer) for s in specs]
    decoder = numerics.decoder_choice(decoder)
    vae, focus = _model_of(model, vae, focus)
    device = usable_device(device)
    check_memory(specs, vae, device)
    groups: dict[tuple, list[int]] = {}  # one batch per model and renderer
    for i, s in enumerate(specs):
        groups.setdefault(_batch(s, vae), []).append(i)
    logs: list = [None] * len(specs)
    for (name, _), idx in groups.items():
        gvae, gfocus = conditions.load(name) if vae is None else (vae, focus)
        out = run_batch([specs[i] for i in idx], vae=gvae, focus=gfocus, pov_steps=pov_steps, progress=progress,
                        on_divergence=on_divergence, device=device, host_shortcuts=host_shortcuts,
                        decoder=decoder)  # fmt: skip
        for i, log in zip(idx, out):
            logs[i] = log
    return logs


def _model_of(model, vae, focus) -> tuple:
    """run_trials' (vae, focus) from its model / vae / focus arguments (its docstring's rules)."""
    if model is not None:
        if vae is not None or focus is not None:
            raise ValueError("run_trials: give model= or vae= and focus=, not both")
        m = conditions.Model.of(model)
        return m.vae, list(m.focus)
    if focus is not None and vae is None:
        raise ValueError("run_trials: focus sets without a vae: they belong to one; give vae= too, or model=")
    if vae is not None and focus is None:
        bundle = getattr(vae, "bundle", None)
        if bundle is None:
            raise ValueError("run_trials: a vae without focus sets, and it was not loaded from a bundle: give "
                             "focus= (its own focus sets), or model=")  # fmt: skip
        from .vae import load_focus

        focus = load_focus(bundle)
    return vae, focus


def drawn_by(spec: TrialSpec, renderer: str | None) -> TrialSpec:
    """The spec with its scene drawn by `renderer` ("torch" or "pybullet"); None: the spec as it is."""
    if renderer is None or renderer == spec.scene.renderer:
        return spec
    return dataclasses.replace(spec, scene=dataclasses.replace(spec.scene, renderer=renderer))  # checks the name


def usable_device(device: torch.device | str) -> torch.device:
    """`device` as a torch.device; a ValueError naming what this machine has if torch cannot use it."""
    try:
        dev = torch.device(device)
        torch.empty(1, device=dev)
    except (RuntimeError, AssertionError, TypeError) as err:
        have = ["cpu"] + [f"cuda:{i}" for i in range(torch.cuda.device_count())]
        raise ValueError(f"device = {device!r} cannot be used here ({err}); valid here: {', '.join(have)}") from None
    return dev


def one_torch_thread(fn: Callable) -> Callable:
    """Decorator: run fn with torch at one thread (the agent loop's reduction order never depends on the
    machine's cores), then give the caller back its own thread count, also when fn raises."""

    @functools.wraps(fn)
    def wrapped(*args, **kwargs):
        threads = torch.get_num_threads()
        torch.set_num_threads(1)
        try:
            return fn(*args, **kwargs)
        finally:
            torch.set_num_threads(threads)

    return wrapped


def _on(vae, device: torch.device):
    """The VAE on `device`: itself where it is there already, else a copy (the caller's model stays put)."""
    p = next(iter(vae.parameters()), None)
    if p is None or p.device == device:
        return vae
    return copy.deepcopy(vae).to(device)


def _needs(specs, device) -> Callable[[int, torch.Tensor], torch.Tensor]:
    """s_n(step, truth) (B, K) float32 on the device: constant needs once, the others per step on the host (the
    true projections come to the host only for needs that read them, SinusoidNeeds)."""
    if all(isinstance(s.needs, ConstantNeeds) for s in specs):
        const = torch.from_numpy(np.stack([s.needs(1) for s in specs])).to(device)
        return lambda step, truth: const
    reads = any(isinstance(s.needs, SinusoidNeeds) for s in specs)

    def per_step(step, truth):
        t = truth.cpu().numpy() if reads else [None] * len(specs)
        return torch.from_numpy(np.stack([s.needs(step, t[b]) for b, s in enumerate(specs)])).to(device)

    return per_step


def _noop(label: str) -> None:
    pass


@one_torch_thread
def run_batch(
    specs: Sequence[TrialSpec],
    *,
    vae,
    focus: Sequence[torch.Tensor],
    pov_steps: Sequence[int] = (),
    progress: bool = True,
    on_divergence: str = "raise",
    device: torch.device | str | None = None,
    clock: Callable[[str], None] | None = None,
    host_shortcuts: bool | None = None,
    decoder: str | None = None,
) -> list[pd.DataFrame]:
    """run_trials for one batch: specs of one model, one renderer, one number of balls and one camera, run in
    lockstep with `vae` and its focus sets `focus` (both required: no condition brings them here); one log per
    spec, in order.

    pov_steps, progress, on_divergence ("raise" or "mark", which run_trials checks) and device (None: the CPU)
    as run_trials. clock: a callable clock(label) called after each part of a step with the part's label
    ("setup", "sense", "reset", "agent", "log", "world"; the bench's profile), or None. host_shortcuts: as
    run_trials (None: the CPU's shortcuts on the CPU, the sync-free loop elsewhere). decoder: the decoder path,
    as run_trials."""
    K = len(specs[0].scene.balls)
    cam = specs[0].cam
    for s in specs:
        if len(s.scene.balls) != K or s.cam != cam:
            raise ValueError("run_trials: all specs of one batch need the same number of balls and camera")
    if int(vae.config.n_objects) != K:
        raise ValueError(f"the VAE models {vae.config.n_objects} objects but the scenes have K = {K} balls")
    allocator.settle()
    device = torch.device("cpu" if device is None else device)
    tick = _noop if clock is None else clock
    specs = [conditions.resolve(s) for s in specs]
    decoder = numerics.decoder_choice(decoder)
    num = numerics_of(vae.decoder, specs[0].scene.renderer, device, decoder)
    synced = device.type == "cpu" and host_shortcuts is not False  # else: no host sync within a step
    worlds = Worlds([s.scene for s in specs], cam, [s.timing for s in specs], [s.seed for s in specs],
                    renderer=specs[0].scene.renderer, device=device, host_shortcuts=host_shortcuts)  # fmt: skip
    agent = Agent(_on(vae, device), focus, [s.params for s in specs], [s.modes for s in specs],
                  [s.attention for s in specs], [s.seed for s in specs], cam=cam, device=device,
                  checks="eager" if synced else "deferred", decoder=decoder)  # fmt: skip
    needs = _needs(specs, device)
    T = max(s.length for s in specs)
    B = len(specs)
    # the log: every trial's rows, step by step (all of them, live or not: a log keeps its first rows[b] steps)
    data = np.zeros((T, B, len(numeric_columns(K))))
    data[:, :, : len(CLOCK)] = clock_columns(T, np.array([s.timing.sim_dt_per_step for s in specs]))
    mode = np.zeros((T, B), dtype=np.int64)  # indices into intentions.names()
    rows = np.zeros(B, dtype=np.int64)  # each trial's steps logged so far
    recs = [_Recorder(s) for s in specs]
    alive = np.ones(B, dtype=bool)
    pov_steps = set(int(p) for p in pov_steps)
    lengths = np.array([s.length for s in specs])
    periods = np.array([s.timing.sensor_period_steps for s in specs])  # a live world refreshes at its multiples
    tick("setup")
    buffer = None if synced else _Buffer(B, data.shape[2] - len(CLOCK), lengths, device)
    try:
        for step in bar(range(1, T + 1), progress, desc=f"{B} trial(s)"):
            image, s_p = worlds.sense()
            truth, visible = worlds.sensed_projections(), worlds.visible_sensed()
            s_n = needs(step, truth)
            tick("sense")
            if step == 1:
                offsets = conditions.batch_offsets(specs, truth.reshape(B, K, 2).cpu().numpy())
                agent.reset(s_n, s_p, image, None if offsets is None else torch.from_numpy(offsets))
                tick("reset")
            cmd = agent.step(s_n, s_p, image)
            tick("agent")
            now = {"needs": s_n, "true": truth.reshape(B, -1), "visible": visible,
                   "prop_stale": worlds.prop_stale[:, None], "sensed": s_p, "cmd": cmd,
                   **from_agent(agent, cam)}  # fmt: skip
            if synced:
                alive[_mark_divergence(agent, recs, on_divergence)] = False
                live = alive & (step <= lengths)
                write_host(now, K, data[step - 1, :, len(CLOCK) :])
                mode[step - 1] = agent.mode.cpu().numpy()
                rows[live] = step
                mask = torch.from_numpy(live).to(device)
            else:
                mask = buffer.add(step, now, K, agent)
            if step in pov_steps:  # a host visit of its own, at the steps asked for
                for b in np.flatnonzero(mask.cpu().numpy()):
                    recs[b].pov[step] = _pov(agent, b, image[b].cpu(), K)
            tick("log")
            worlds.command(cmd, mask)
            # off the host path the worlds cannot skip an idle refresh by asking the device: tell them
            worlds.step(mask, synced or bool(((step % periods == 0) & (step <= lengths)).any()))
            if buffer is not None and (step % FLUSH == 0 or step == T):
                buffer.flush(data, mode, rows, recs, agent, on_divergence)
            tick("world")
    finally:
        worlds.close()
    names = np.array(intentions.names(), dtype=object)[mode]
    logs = frames(data, names, rows, [r.spec for r in recs], [r.status for r in recs], [r.error for r in recs],
                  [r.pov for r in recs], num, device.type)  # fmt: skip
    tick("log")
    return logs


FLUSH = 64
"""Steps between host visits of the sync-free loop (run_trials off the CPU): log rows, modes and live masks are
copied to the host, and the input and divergence checks are read. Equal to worlds.CHUNK, so that the worlds'
own host visit (their stale-proprioception draws) falls on the same steps."""


class _Buffer:
    """The sync-free loop's log: FLUSH steps of rows (but the CLOCK columns, which the host fills), modes and
    live masks kept on the device, in the host log's layout (step, trial, column)."""

    def __init__(self, B: int, C: int, lengths: np.ndarray, device: torch.device):
        self.rows = torch.empty(FLUSH, B, C, dtype=torch.float64, device=device)
        self.modes = torch.empty(FLUSH, B, dtype=torch.long, device=device)
        self.live = torch.zeros(FLUSH, B, dtype=torch.bool, device=device)
        self.alive = torch.ones(B, dtype=torch.bool, device=device)
        self.lengths = torch.as_tensor(lengths, device=device)
        self.first = 1  # the step in row 0

    def add(self, step: int, now: Mapping[str, torch.Tensor], K: int, agent: Agent) -> torch.Tensor:
        """Buffer one step's column groups `now`; returns the live mask (B,) on the device: not diverged,
        within its length."""
        self.alive = self.alive & ~agent.diverged  # a diverged trial's log ends before the step it diverged in
        live = self.alive & (step <= self.lengths)
        j = step - self.first
        write_step(now, K, self.rows[j])
        self.modes[j], self.live[j] = agent.mode, live
        return live

    def flush(self, data: np.ndarray, mode: np.ndarray, rows: np.ndarray, recs, agent: Agent,
              on_divergence: str) -> None:  # fmt: skip
        """Copy the buffered steps into the host log (data (T, B, C), mode (T, B), rows (B,): every trial's
        row of each step, live or not), then read the deferred checks."""
        n = agent.step_no - self.first  # steps buffered since the last flush
        at = slice(self.first - 1, self.first - 1 + n)
        data[at, :, len(CLOCK) :] = self.rows[:n].cpu().numpy()
        mode[at] = self.modes[:n].cpu().numpy()
        live = self.live[:n].cpu().numpy()
        last = n - 1 - np.argmax(live[::-1], axis=0)  # each trial's last live step of these
        rows[:] = np.where(live.any(0), self.first + last, rows)
        self.first += n
        agent.check_inputs()
        _mark_divergence(agent, recs, on_divergence)


def _mark_divergence(agent: Agent, recs, on_divergence: str) -> list[int]:
    """Raise (on_divergence "raise") or mark the recorders of agents that diverged and were not marked yet
    (status "diverged", the error naming step, quantity and parameters); returns the newly marked indices."""
    if not bool(agent.diverged.any()):
        return []
    if on_divergence == "raise":
        agent.raise_if_diverged()
    new = []
    for r in agent.divergence_report():
        rec = recs[r["agent"]]
        if rec.status == "ok":
            rec.status, rec.error = "diverged", f"non-finite {r['quantity']} at step {r['step']} ({rec.spec.params})"
            new.append(r["agent"])
    return new


def _pov(agent: Agent, b: int, image: torch.Tensor, K: int) -> dict:
    """Point-of-view snapshot of agent b: sensed image, prediction, believed and intended pixels."""
    h = agent.h[b]  # (K, D)
    intended = C.latent_to_pixels(h[:, K + 2 : 3 * K + 2].reshape(K, K, 2), agent.cam)  # intention i -> obj k

    def host(t: torch.Tensor):  # the agent may run on a device
        return t.detach().cpu().numpy().copy()

    return {
        "image": host(image),
        "prediction": host(agent.pred[b].clamp(0, 1)),
        "believed": host(agent.believed_pixels()[b]),
        "intended": host(intended),
        "attended": int(agent.attended[b]),
        "mode": agent.mode_names()[b],
    }


def with_seeds(spec: TrialSpec, seeds: Sequence[int]) -> list[TrialSpec]:
    """Copies of `spec` with the given seeds, each validated by TrialSpec (1.7, "3" or True are errors, not
    converted)."""
    return [replace(spec, seed=s) for s in seeds]


__all__ = [
    "TrialSpec", "presets", "run_trials", "run_batch", "with_seeds", "DivergenceError", "usable_device",
    "one_torch_thread",
]  # fmt: skip
