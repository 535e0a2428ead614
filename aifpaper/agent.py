"""The active inference agent of thesis chapter 3 (Algorithm 1), batched over B agents stepped together.

Belief `mu` (B, n_orders = 2, D): row 0 is mu, row 1 is mu' (mu'' = 0 is never stored, thesis footnote to
Eq. 3.7). Layout of the D = K + 2 + L entries of each row:

    needs K | pitch, yaw (global, degrees) | visual latent L = 2K coordinates + free latents

Object i owns the coordinate latents 2i, 2i + 1 = (u, v) in units px / (W/2) - 1 (camera.py); i = 0 is the
red ball, 1 the blue one. K comes from the VAE (`vae.config.n_objects`); nothing assumes two balls.

`Agent.step` is steps 1-9 and 11 of docs/model.md, The agent step, in that order, for all B agents at once: one
batched decoder forward and vector-Jacobian product (`vae.decoder_vjp`, in chunks of rows) serve the whole
batch, per-agent parameters, modes and attention are (B,) tensors, and every batch row is independent of the
others, bit for bit: an agent's belief, action and command are the ones it has alone, in any batch and at any
position. The loop is chaotic enough to turn a last-bit difference into pixels within a few hundred steps, so
nothing may reduce in a batch-dependent order:

- decoder_vjp runs chunks whose size gives each row its bits alone (vae.model.alone_chunk probes a VAE's
  decoder; any other model's runs in chunks of vae.model.ROW_CHUNK rows, right for 1x1 convolutions but not
  for a Linear layer, which reduces one row otherwise than several: wrap such a decoder to run row by row);
- reset encodes one image at a time (the encoder's convolutions pick their algorithm by batch size), and
  each distinct image once: trials of one scene start from one image, whatever their seeds;
- atan2 and atan see tensors padded to a multiple of 64 elements (`_lanewise`): CPU kernels compute the
  tail of a tensor in scalar code, whose atan2 differs from the SIMD one in the last bit;
- the focus-set distances and the sum over objects in mu' are explicit sums in a fixed order;
- the action noise of agent b comes from its own generator, seeded by its own seed.

On the CPU under eager checks, steps 2-11 after the decoder run in C (agent.c, built on first use as every C
library of the package is, aifpaper.plumbing.native) for the built-in intention modes and action rules: the
torch code's float32 operations on the same values in the same order, and its atan2 (the 4-lane Sleef code
ATen's AVX2 kernels call), so every output is the torch code's bit for bit (tests/test_agent.py) in a fraction
of the time at small B. A step under a registered mode, an agent with a registered action rule, a device, the
sync-free loop's deferred checks, a machine without a compiler or AVX2, and `compiled=False` run the torch code.
"""

from __future__ import annotations

import ctypes
import math
from collections.abc import Sequence
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Literal, get_args

import torch
from torch import Tensor

from . import actions, intentions, numerics
from .camera import CameraConfig, atan_deg, latent_to_pixels
from .plumbing import native
from .plumbing.checks import integer, number
from .vae import VAE, decoder_vjp, fused
from .vae.model import ROW_CHUNK


class DivergenceError(FloatingPointError):
    """A NaN or inf appeared in an agent's belief, action or visual prediction (decision 12)."""


def _encode_each(vae, image: Tensor) -> Tensor:
    """The encoder means (B, L) of images (B, 3, H, W), each encoded alone (its bits do not depend on the
    batch), and each distinct image once: equal bytes give equal means, so a batch of trials that start from
    one scene costs one encoder call. On a device other than the CPU every image is encoded (comparing them
    would wait for the device)."""
    n = len(image)
    if image.device.type != "cpu":
        return torch.cat([vae.encode(image[b : b + 1])[0] for b in range(n)])
    first: dict[bytes, int] = {}
    which = [first.setdefault(image[b].contiguous().numpy().tobytes(), b) for b in range(n)]
    means = {b: vae.encode(image[b : b + 1])[0] for b in sorted(set(which))}
    return torch.cat([means[b] for b in which])


@dataclass(frozen=True)
class AgentParams:
    """Precisions, gains and integration constants of one agent (thesis §3.2.2, Appendix A; A/config.py)."""

    alpha: float = 0.5
    """Proprioception vs vision balance (Eq. 3.10): pi_prop -> alpha pi_prop, pi_vis -> (1 - alpha) pi_vis.
    Unitless, [0, 1]; alpha = 1 shuts vision off, alpha = 0 proprioception (decision 14)."""
    beta: float = 0.1
    """Intention precision of the visual entries of B (Eq. 3.11); its needs and prop entries are 1.
    Unitless, > 0."""
    pi_vis: float = 6e-3
    """Visual sensory precision, 1 / (pixel value)^2 with images in [0, 1]; >= 0."""
    pi_prop: float = 0.5
    """Proprioceptive sensory precision, 1 / deg^2; >= 0."""
    pi_need: float = 0.5
    """Needs sensory precision, unitless; >= 0."""
    k: float = 0.06
    """Gain of the intention errors in the dynamics, f = k (h - mu) (Eq. 3.6), 1 / unit time; > 0."""
    dt: float = 0.4
    """Euler step for belief, action and the command offset, units of time per agent step; > 0."""
    a_max: float = 2.0
    """Clip of the action a, per component, degrees per unit time; > 0 (largest command offset dt * a_max)."""
    noise_var: float = 5e-5
    """Variance of the Gaussian noise added to a before the command, deg^2 (per unit time^2); >= 0."""
    n_orders: int = 2
    """Temporal orders stored: mu and mu' (mu'' = 0). Only 2 is supported, as in the original code."""
    vjp_scale: float = 1.0
    """Factor on every step's decoder VJP J_D(z)^T (s_v - D(z)), unitless, > 0. 1 is the model; 1 + 1e-7 (one
    float32 ulp above 1) is the last-bit perturbation of the fragility check (aifpaper.analysis.fragility)."""
    action_rule: str = "attended"
    """Whose visual prediction error turns the camera (aifpaper.actions.RULES): "attended" (the thesis),
    "largest_error" (bottom-up attention), "smallest_error" or "mean" (the original code's commented-out
    choices)."""
    intentions: bool = True
    """False: no intentions, f = 0 instead of k (h - mu) (Eq. 3.6), so mu' only relaxes to 0."""
    prop_action: bool = True
    """False: no proprioceptive action term, a_dot = dt [pitch_v, yaw_v] without - dt eps_p (Eq. 3.1)."""

    def __post_init__(self):
        o = "AgentParams"
        number(o, "alpha", self.alpha, 0.0, 1.0)
        number(o, "beta", self.beta, 0.0, lo_open=True)
        number(o, "pi_vis", self.pi_vis, 0.0)
        number(o, "pi_prop", self.pi_prop, 0.0)
        number(o, "pi_need", self.pi_need, 0.0)
        number(o, "k", self.k, 0.0, lo_open=True)
        number(o, "dt", self.dt, 0.0, lo_open=True)
        number(o, "a_max", self.a_max, 0.0, lo_open=True)
        number(o, "noise_var", self.noise_var, 0.0)
        number(o, "vjp_scale", self.vjp_scale, 0.0, lo_open=True)
        actions.index(self.action_rule)  # raises, naming the registered rules
        for name in ("intentions", "prop_action"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"{o}.{name} = {getattr(self, name)!r} is not a bool (True or False)")
        if self.n_orders != 2 or isinstance(self.n_orders, bool):
            raise ValueError(f"AgentParams.n_orders = {self.n_orders!r} is not supported: only 2 (mu, mu')")


@dataclass(frozen=True)
class BatchedParams:
    """The AgentParams of B agents, one (B,) tensor per field (same names and units as AgentParams)."""

    alpha: Tensor
    beta: Tensor
    pi_vis: Tensor
    pi_prop: Tensor
    pi_need: Tensor
    k: Tensor
    dt: Tensor
    a_max: Tensor
    vjp_scale: Tensor
    intentions: Tensor
    """1.0 with intentions, 0.0 without."""
    prop_action: Tensor
    """1.0 with the proprioceptive action term, 0.0 without."""
    action_rule: Tensor
    """(B,) long: index into actions.RULES."""
    noise_std: Tensor
    """sqrt(noise_var), degrees per unit time."""

    @classmethod
    def of(cls, params: Sequence[AgentParams], device: torch.device) -> BatchedParams:
        def col(name: str) -> Tensor:
            return torch.tensor([float(getattr(p, name)) for p in params], dtype=torch.float32, device=device)

        names = [f.name for f in fields(cls) if f.name not in ("noise_std", "action_rule")]
        rule = torch.tensor([actions.index(p.action_rule) for p in params], dtype=torch.long, device=device)
        return cls(**{n: col(n) for n in names}, action_rule=rule, noise_std=col("noise_var").sqrt())


ModeKind = Literal["fixed", "ratio", "toggle"]
MODE_KINDS: tuple[ModeKind, ...] = get_args(ModeKind)
"""The kinds of ModeSchedule; a batch carries each agent's kind as its index here."""
FIXED, RATIO = MODE_KINDS.index("fixed"), MODE_KINDS.index("ratio")
AttentionKind = Literal["needs", "timer"]
ATTENTION_KINDS: tuple[AttentionKind, ...] = get_args(AttentionKind)
"""The kinds of Attention."""


def _mode_index(kind: Tensor, fixed: Tensor, base: Tensor, alt: Tensor, n: Tensor, block: Tensor, step: Tensor):
    """The intention-mode index (into intentions.MODES) of the 1-based step(s); kind: index into MODE_KINDS;
    all arguments broadcast."""
    ratio = (step > 1) & ((step - 1) % n == 0)  # switched after steps with step % n == 0
    toggle = ((step - 1) // block) % 2 == 1  # toggled after steps with step % block == 0
    return torch.where(kind == FIXED, fixed, torch.where(torch.where(kind == RATIO, ratio, toggle), alt, base))


@dataclass(frozen=True)
class ModeSchedule:
    """Which visual intention mode (aifpaper.intentions: "closest", Eq. 3.15, "mean", Eq. 3.14, or any
    registered one) each step uses (decision 4).

    Steps are 1-based. As in the original `switch_mode`, the mode of step s is set after step s - 1, starting
    from pair[0] (kinds "ratio" and "toggle"). Default: toggle(5), the committed code (Appendix A "50%").
    """

    kind: ModeKind = "toggle"
    """"fixed" (always `mode`), "ratio" (pair[1] at steps n + 1, 2n + 1, ..., pair[0] otherwise; thesis
    ratio m = 1/n) or "toggle" (pair[0] for `block` steps, then pair[1] for `block` steps, and so on)."""
    mode: str = "closest"
    """The mode of kind "fixed": a registered intention mode."""
    n: int = 5
    """Kind "ratio": pair[1] after every step divisible by n, pair[0] otherwise; steps, integer >= 1."""
    block: int = 5
    """Kind "toggle": the mode toggles after every step divisible by block; steps, integer >= 1."""
    pair: tuple[str, str] = ("closest", "mean")
    """Kinds "ratio" and "toggle": (the mode they start with, the mode they switch to); registered modes."""

    def __post_init__(self):
        if self.kind not in MODE_KINDS:
            raise ValueError(f"ModeSchedule.kind = {self.kind!r} is not one of {sorted(MODE_KINDS)}")
        object.__setattr__(self, "pair", tuple(self.pair))
        if len(self.pair) != 2:
            raise ValueError(f"ModeSchedule.pair = {self.pair!r}: expected two mode names")
        for name, value in (("mode", self.mode), ("pair[0]", self.pair[0]), ("pair[1]", self.pair[1])):
            if value not in intentions.MODES:
                raise ValueError(
                    f"ModeSchedule.{name} = {value!r} is not one of the intention modes {intentions.names()}"
                )
        integer("ModeSchedule", "n", self.n, 1)
        integer("ModeSchedule", "block", self.block, 1)

    @classmethod
    def fixed(cls, mode: str) -> ModeSchedule:
        return cls(kind="fixed", mode=mode)

    @classmethod
    def ratio(cls, n: int) -> ModeSchedule:
        return cls(kind="ratio", n=n)

    @classmethod
    def toggle(cls, block: int) -> ModeSchedule:
        return cls(kind="toggle", block=block)

    @property
    def label(self) -> str:
        """A short name: "fixed-<mode>", "ratio-<n>" or "toggle-<block>" (with "-<pair[0]>/<pair[1]>" after it
        when the pair is not closest/mean); run_sweep's `modes` column."""
        tail = {"fixed": self.mode, "ratio": self.n, "toggle": self.block}[self.kind]
        pair = "" if self.kind == "fixed" or self.pair == ("closest", "mean") else f"-{self.pair[0]}/{self.pair[1]}"
        return f"{self.kind}-{tail}{pair}"

    def _indices(self) -> tuple[Tensor, ...]:
        return tuple(
            torch.tensor(v)
            for v in (MODE_KINDS.index(self.kind), intentions.index(self.mode), *map(intentions.index, self.pair))
        )

    def index(self, steps) -> Tensor:
        """Long tensor: the intention-mode index (into intentions.MODES) of the 1-based step(s)."""
        s = torch.as_tensor(steps, dtype=torch.long)
        if bool((s < 1).any()):
            raise ValueError(f"steps are 1-based, got {steps!r}")
        kind, fixed, base, alt = self._indices()
        return _mode_index(kind, fixed, base, alt, torch.tensor(self.n), torch.tensor(self.block), s)

    def mode_at(self, step: int) -> str:
        """The name of the intention mode used in the 1-based `step`."""
        return intentions.names()[int(self.index(step))]


@dataclass(frozen=True)
class Attention:
    """How the attended object j, the one-hot Gamma of Eq. 3.11, is chosen (decisions 5 and 22)."""

    kind: AttentionKind = "needs"
    """"needs": j = argmax of the needs belief mu[0:K] at each step (ties: the lowest index); "timer": the
    internal timer of the attention-shift trials (the needs are ignored)."""
    first: int = 0
    """Kind "timer": the object attended from step 1; integer >= 0 (and < K)."""
    period: int = 100
    """Kind "timer": steps between shifts; j advances by one (mod K) at steps period, 2 period, ... (the
    original's `step % timer == 0` inside `attention()`, so step `period` already attends the next object)."""

    def __post_init__(self):
        if self.kind not in ATTENTION_KINDS:
            raise ValueError(f"Attention.kind = {self.kind!r} is not one of {list(ATTENTION_KINDS)}")
        integer("Attention", "first", self.first, 0)
        integer("Attention", "period", self.period, 1)

    @classmethod
    def needs(cls) -> Attention:
        return cls(kind="needs")

    @classmethod
    def timer(cls, period: int, first: int = 0) -> Attention:
        return cls(kind="timer", first=first, period=period)

    def timer_index(self, step: int, n_objects: int) -> int:
        """The object a "timer" attention attends in the 1-based `step`."""
        if self.kind != "timer":
            raise ValueError("Attention.timer_index needs kind 'timer'; kind 'needs' follows the belief")
        return (self.first + step // self.period) % n_objects


_LANES = 64
"""Padding multiple of `_lanewise`, elements. PyTorch's CPU elementwise loops run 2 SIMD vectors per iteration
(32 floats with AVX-512) and finish the remainder in scalar code; 64 is a multiple of that for any width."""


def _lanewise(fn, *xs: Tensor):
    """fn(*xs) for an elementwise fn (a tensor or a tuple of tensors, shaped as xs[0]), every element through
    the same (vector) code path whatever the batch size: the flattened inputs are zero-padded to a multiple of
    _LANES elements."""
    n = xs[0].numel()
    zeros = xs[0].new_zeros(-n % _LANES)
    out = fn(*(torch.cat([x.reshape(-1), zeros]) for x in xs))
    if isinstance(out, Tensor):
        return out[:n].view(xs[0].shape)
    return tuple(o[:n].view(xs[0].shape) for o in out)


def _atan_deg(x: Tensor, f: float) -> Tensor:
    """camera.atan_deg(x, f), lanewise (every element through the vector code path)."""
    return _lanewise(lambda y: atan_deg(y, f), x)


# --- agent.c: the step after the decoder, compiled -------------------------------------------------------------
SOURCE = Path(__file__).with_name("agent.c")
"""The compiled step's source, shipped in the package."""
FLAGS = ("-O2", "-std=gnu11", "-fPIC", "-shared", "-ffp-contract=off", "-mavx2")
"""Its gcc flags: no fused multiply-add and no -ffast-math (the torch code's roundings); AVX2 for the 4-lane
Sleef atan2 it calls, where the CPU lists avx2."""
BUILT_IN_MODES, BUILT_IN_RULES = ("closest", "mean"), ("attended", "largest_error", "smallest_error", "mean")
"""The intention modes and action rules agent.c computes, by their registry index (the registries' first
entries, which registering never replaces: tests/test_agent.py)."""


def _declare(lib: ctypes.CDLL) -> None:
    if not {"avx2"} <= fused.cpu_flags():
        raise RuntimeError("agent.c needs a CPU with avx2")
    i32, i64, f64, ptr = ctypes.c_int, ctypes.c_int64, ctypes.c_double, ctypes.c_void_p
    lib.aif_agent_atan2.argtypes, lib.aif_agent_atan2.restype = [ptr], None
    lib.aif_agent_atan2(native.torch_symbol("Sleef_atan2d4_u10"))  # the 4-lane atan2 of ATen's AVX2 kernels
    lib.aif_agent_step.argtypes = [i64, i32, i32, i64, i64, f64, i64, *[ptr] * 35]
    lib.aif_agent_step.restype = i32
    lib.aif_closest_rows.argtypes, lib.aif_closest_rows.restype = [i64, i32, i32, i64, ptr, ptr, ptr], None


LIBRARY = native.Library(SOURCE, FLAGS, "the compiled agent step's library", numerics.warn_once, _declare)
"""agent.c's library, built and checked on first use."""


def compiled_unavailable() -> str | None:
    """Why agent.c cannot run here (no compiler, no avx2, a failed build), or None where it can. Never raises."""
    return LIBRARY.why()


def _per_agent(name: str, value, cls, n: int) -> list:
    items = [value] * n if isinstance(value, cls) else list(value)
    if len(items) != n:
        raise ValueError(f"{name}: got {len(items)} entries for {n} agents (len(seeds)); give 1 or {n}")
    for x in items:
        if not isinstance(x, cls):
            raise ValueError(f"{name}: expected {cls.__name__}, got {type(x).__name__}")
    return items


class Agent:
    """B active inference agents (thesis Algorithm 1) sharing one VAE, focus sets and camera.

    After `reset` and each `step`, read: `mu` (B, 2, D) belief, `a` (B, 2) action (deg / unit time),
    `command` (B, 2) commanded orientation (deg), `pred` (B, 3, H, W) visual prediction P_v, `h` (B, K, D)
    intentions, `attended` (B,) long object index j, `mode` (B,) long index into intentions.MODES of the
    mode this step used (`mode_names()` gives the names), `focus_row` (B, K) long the focus-set row each
    object's intention took (-1 under a mode that takes none), `du_intention` and `du_vision` (B, 2K) what moved
    each object's believed (u, v) this step, dt mu' and dt eps_v (latent units; their sum is the step's
    change of those latents), `diverged` (B,) bool, `step_no` (the 1-based number
    of the next step). The per-agent parameters are `p` (BatchedParams: one (B,) tensor per AgentParams
    field) and the focus sets `focus` (intentions.FocusSets).
    """

    noise_chunk: int = 256
    """Steps of action noise drawn at once from each agent's own generator."""

    def __init__(
        self,
        vae,
        focus: Sequence[Tensor],
        params: AgentParams | Sequence[AgentParams] = AgentParams(),
        modes: ModeSchedule | Sequence[ModeSchedule] = ModeSchedule(),
        attention: Attention | Sequence[Attention] = Attention(),
        seeds: Sequence[int] = (0,),
        cam: CameraConfig | None = None,
        device: torch.device | str | None = None,
        checks: Literal["eager", "deferred"] | None = None,
        decoder: Literal["auto", "fused", "autograd"] | None = None,
        compiled: bool | None = None,
    ):
        self.vae, self.cam = vae, cam if cam is not None else CameraConfig()
        self.decoder = numerics.decoder_choice(decoder)  # the decoder path (vae.decoder_vjp), None: the default
        self._vjp_chunk = None if isinstance(vae, VAE) else ROW_CHUNK  # None: probed (module docstring)
        self.seeds = [int(s) for s in seeds]
        n = self.n_agents = len(self.seeds)
        if n < 1:
            raise ValueError("seeds: need at least one agent (one seed per agent)")
        K, L = self.K, self.L = int(vae.config.n_objects), int(vae.latent_dim)
        if K < 1 or L < 2 * K:
            raise ValueError(f"the VAE has {K} objects and latent size {L}: need K >= 1 and L >= 2K")
        self.D = K + 2 + L
        if device is None:
            p = next(iter(vae.decoder.parameters()), None)
            device = p.device if p is not None else "cpu"
        self.device = dev = torch.device(device)
        checks = ("eager" if dev.type == "cpu" else "deferred") if checks is None else checks
        if checks not in ("eager", "deferred"):
            raise ValueError(f"Agent: checks = {checks!r}; valid: 'eager', 'deferred' or None")
        self.checks = checks

        if len(focus) != K:
            raise ValueError(f"focus: got {len(focus)} focus sets for K = {K} objects (one (N_k, L) each)")
        sets = []
        for i, c in enumerate(focus):
            c = torch.as_tensor(c, dtype=torch.float32, device=dev)
            if c.ndim != 2 or c.shape[0] < 1 or c.shape[1] != L:
                raise ValueError(f"focus[{i}] has shape {tuple(c.shape)}: expected (N_{i} >= 1, L = {L})")
            if not bool(torch.isfinite(c).all()):
                raise ValueError(f"focus[{i}] contains NaN or inf")
            sets.append(c)
        self.focus = intentions.FocusSets.of(sets)

        self.params = _per_agent("params", params, AgentParams, n)
        self.modes = _per_agent("modes", modes, ModeSchedule, n)
        self.attention = _per_agent("attention", attention, Attention, n)
        for b, att in enumerate(self.attention):
            if att.kind == "timer" and att.first >= K:
                raise ValueError(
                    f"attention[{b}].first = {att.first} is outside the valid range [0, {K - 1}] (K = {K})"
                )

        def col(values, dtype=torch.long) -> Tensor:
            return torch.tensor(values, dtype=dtype, device=dev)

        self.p = BatchedParams.of(self.params, dev)
        self._perturbed = any(q.vjp_scale != 1.0 for q in self.params)  # x * 1.0 is exact, but costs a pass
        self._rules = tuple(sorted({actions.index(q.action_rule) for q in self.params}))
        self._k_f = (self.p.k * self.p.intentions)[:, None, None]  # the dynamics' gain, 0 without intentions (Eq. 3.6)
        self._no_prop = not all(q.prop_action for q in self.params)
        # the mode schedules run on the host (integers, exact anywhere), so each step's modes are known there
        host = [torch.tensor(v) for v in zip(*(m._indices() for m in self.modes))]  # kind, fixed, base, alt
        self._modes = (*host, torch.tensor([m.n for m in self.modes]), torch.tensor([m.block for m in self.modes]))
        self._timer = col([a.kind == "timer" for a in self.attention], torch.bool)
        self._timer_first = col([a.first for a in self.attention])
        self._timer_period = col([a.period for a in self.attention])
        B_j = torch.cat([torch.ones(n, K + 2, device=dev), self.p.beta[:, None].expand(n, L)], 1)  # Eq. 3.11
        self._B_j = B_j[:, None]  # (B, 1, D)
        # the per-agent factors of every step, (B, 1) or (B, D): the products step computes, computed once
        p = self.p
        self._dt = p.dt[:, None]
        self._a_lim = -p.a_max[:, None], p.a_max[:, None]
        self._pi = torch.cat([p.pi_need[:, None].expand(n, K), (p.alpha * p.pi_prop)[:, None].expand(n, 2),
                              ((1 - p.alpha) * p.pi_vis)[:, None].expand(n, L)], 1)  # fmt: skip
        timer = [a.kind == "timer" for a in self.attention]
        self._all_timer, self._no_timer = all(timer), not any(timer)
        self._objects = torch.arange(K, device=dev)
        self._c = torch.tensor([self.cam.c[1], self.cam.c[0]], device=dev)  # (cv, cu)
        self._signs = torch.tensor([1.0, -1.0], device=dev)  # x * -1 is -x, exactly
        self._half = torch.tensor([self.cam.width / 2, -self.cam.width / 2], device=dev)  # (half, -half), step 8
        self.mu = None
        self._bad_input = None
        why = self._why_not_compiled() if compiled is not False else "compiled=False"
        if compiled and why is not None:
            raise RuntimeError(f"Agent: compiled=True, but agent.c cannot step these agents ({why})")
        self.compiled = why is None
        """Whether agent.c computes the step after the decoder (the `compiled` argument: None, where it can)."""
        if self.compiled:  # agent.c's per-agent constants (kept alive as attributes), in its argument order
            prop = p.prop_action if self._no_prop else None
            consts = (self.focus.latent_major, self.focus.mean, self._timer, self._B_j, self._k_f, self._pi,
                      self._c, self._half, p.action_rule, prop, self._dt, p.a_max)  # fmt: skip
            self._consts = [None if t is None else t.data_ptr() for t in consts]

    def _why_not_compiled(self) -> str | None:
        """Why agent.c cannot step these agents, or None where it can (then it does, unless compiled=False)."""
        if self.device.type != "cpu" or self.checks != "eager":
            return "it steps agents on the CPU under eager checks only"
        if self.K > 8 or self.D > 64:
            return f"it steps up to 8 objects and 64 belief entries, not K = {self.K}, D = {self.D}"
        if max(self._rules) >= len(BUILT_IN_RULES):
            return f"it computes the action rules {', '.join(BUILT_IN_RULES)} only"
        return LIBRARY.why()

    # --- per-agent schedules, vectorised ------------------------------------------------------------------
    def _modes_for(self, step) -> Tensor:
        """Mode indices (host tensor) of every agent at the 1-based step(s)."""
        return _mode_index(*self._modes, torch.as_tensor(step))

    def _timer_for(self, step: int) -> Tensor:
        return (self._timer_first + step // self._timer_period) % self.K

    def _schedules(self, step: int) -> tuple[Tensor, Tensor]:
        """(mode index, timer object) of every agent at the 1-based `step`, computed noise_chunk steps at once."""
        if not self._sched_start <= step < self._sched_start + self.noise_chunk:
            s = torch.arange(step, step + self.noise_chunk)[:, None]  # (chunk, 1)
            modes = self._modes_for(s)  # (chunk, B), on the host
            self._used = [tuple(sorted(set(row))) for row in modes.tolist()]  # the modes of each step
            self._sched = (modes.to(self.device), self._timer_for(s.to(self.device)))
            self._sched_start = step
        i = step - self._sched_start
        self._next_used = self._used[i]
        return self._sched[0][i], self._sched[1][i]

    def _noise(self) -> Tensor:
        if self._noise_at == self.noise_chunk:
            # a loop over agents once per chunk, so agent b's noise depends only on its own seed
            # float64 draws, rounded: ATen samples float32 normals with build-specific SIMD code, float64 in
            # scalar code alike in every build
            z = torch.stack([torch.randn(self.noise_chunk, 2, generator=g, dtype=torch.float64) for g in self._gens])
            z = z.float()
            self._noise_buf, self._noise_at = self.p.noise_std[:, None, None] * z.to(self.device), 0
        noise = self._noise_buf[:, self._noise_at]
        self._noise_at += 1
        return noise

    # --- inputs ---------------------------------------------------------------------------------------------
    def _inputs(self, s_n, s_p, image) -> tuple[Tensor, Tensor]:
        """(s (B, K + 2) the needs and proprioception side by side, the image (B, 3, H, W)), checked."""
        n, K, cam = self.n_agents, self.K, self.cam
        s_n = torch.as_tensor(s_n, dtype=torch.float32, device=self.device)
        s_p = torch.as_tensor(s_p, dtype=torch.float32, device=self.device)
        image = torch.as_tensor(image)
        if s_n.shape != (n, K):
            raise ValueError(f"needs s_n has shape {tuple(s_n.shape)}: expected (B, K) = ({n}, {K})")
        if s_p.shape != (n, 2):
            raise ValueError(f"proprioception s_p has shape {tuple(s_p.shape)}: expected (B, 2) = ({n}, 2)")
        s = torch.cat([s_n, s_p], 1)
        if self.checks == "deferred":  # no host sync: the flag is read by check_inputs
            bad = ~torch.isfinite(s).all()
            self._bad_input = bad if self._bad_input is None else self._bad_input | bad
        elif not bool(torch.isfinite(s).all()):  # one check for both on the good path
            if not bool(torch.isfinite(s_n).all()):
                raise ValueError(f"needs s_n contains NaN or inf: {s_n.tolist()}")
            raise ValueError(f"proprioception s_p contains NaN or inf: {s_p.tolist()}")
        if not image.is_floating_point():
            raise ValueError(f"image has dtype {image.dtype}: expected a floating dtype, values in [0, 1]")
        if image.shape != (n, 3, cam.height, cam.width):
            raise ValueError(
                f"image has shape {tuple(image.shape)}: expected (B, 3, H, W) = ({n}, 3, {cam.height}, {cam.width})"
            )
        return s, image.to(self.device, torch.float32)

    # --- the agent --------------------------------------------------------------------------------------
    def reset(self, s_n: Tensor, s_p: Tensor, image: Tensor, offset_px: Tensor | None = None) -> None:
        """Initialise the belief from the first sensations (`init_belief`): needs (B, K), prop (B, 2) deg,
        image (B, 3, H, W) in [0, 1]. mu = [s_n, s_p, encoder mean], mu' = 0, a = 0, step 1. offset_px: (B, K, 2)
        px added to each object's encoded (u, v) (an encoder error model, aifpaper.condition.first_offsets)."""
        s, image = self._inputs(s_n, s_p, image)
        n = self.n_agents
        with torch.no_grad(), numerics.exact():  # one image at a time: z does not depend on the batch
            z = _encode_each(self.vae, image).to(self.device, torch.float32)
        if z.shape != (n, self.L):
            raise ValueError(f"vae.encode gave a mean of shape {tuple(z.shape)}: expected ({n}, {self.L})")
        if offset_px is not None:
            off = torch.as_tensor(offset_px, dtype=torch.float32, device=self.device)
            if off.shape != (n, self.K, 2) or not bool(torch.isfinite(off).all()):
                raise ValueError(f"offset_px: expected finite (B, K, 2) = ({n}, {self.K}, 2), got {tuple(off.shape)}")
            half = self.cam.width / 2  # px -> latent units
            c, o = z[:, : 2 * self.K], off.reshape(n, -1)
            z = torch.cat([torch.where(o != 0, c + o / half, c), z[:, 2 * self.K :]], 1)  # a zero leaves z's bits
        self.mu = torch.stack([torch.cat([s, z], 1), torch.zeros(n, self.D, device=self.device)], 1)
        self.a = torch.zeros(n, 2, device=self.device)
        self.step_no = 1
        self._gens = [torch.Generator().manual_seed(s) for s in self.seeds]
        self._noise_at = self.noise_chunk
        self._sched_start = -self.noise_chunk
        self._next_mode, self._next_timer = self._schedules(1)
        self.pred = self.h = self.attended = self.mode = self.command = None
        self.diverged = ~torch.isfinite(self.mu).flatten(1).all(1)
        self._div_step = torch.zeros(n, dtype=torch.long, device=self.device)
        self._div_what = torch.ones(n, dtype=torch.long, device=self.device)  # 0 prediction, 1 mu, 2 a

    @torch.no_grad()
    def step(self, s_n: Tensor, s_p: Tensor, image: Tensor) -> Tensor:
        """One inference step (docs/model.md, The agent step) for all agents; returns the command (B, 2), degrees.

        s_n (B, K) needs, s_p (B, 2) sensed [pitch, yaw] in degrees, image (B, 3, H, W) floats in [0, 1].
        """
        if self.mu is None:
            raise RuntimeError("Agent.step called before Agent.reset")
        s, s_v = self._inputs(s_n, s_p, image)
        n, K, cam = self.n_agents, self.K, self.cam
        mu, mu1 = self.mu[:, 0], self.mu[:, 1]
        z = mu[:, K + 2 :]
        mode, used, p, dt = self._next_mode, self._next_used, self.p, self._dt

        # 1. predictions (Alg. 1 line 3): identity for needs and prop, the decoder for vision
        p_n, p_p = mu[:, :K], mu[:, K : K + 2]
        P_v, JTe_v = decoder_vjp(self.vae.decoder, z, s_v, self._vjp_chunk, self.decoder)  # D(z), J_D^T (s_v - D)
        if self.compiled and used[-1] < len(BUILT_IN_MODES):  # steps 2-11 below, by agent.c
            return self._compiled_step(s, P_v, JTe_v, mode)
        if self._perturbed:
            JTe_v = JTe_v * p.vjp_scale[:, None]

        # 2. intentions h (Alg. 1 line 4), (B, K, D)
        px = latent_to_pixels(z[:, : 2 * K].reshape(n, K, 2).flip(-1), cam)  # extract_pixels: (v, u) of each object
        angles = _atan_deg((px - self._c) * self._signs, cam.f)  # pixels_to_angles: atan2((v - cv, -(u - cu)), f)
        h_n = p_n[:, None].expand(n, K, K)  # Eq. 3.12
        h_p = p_p[:, None] + angles  # Eq. 3.13
        h_v, rows = intentions.visual_rows(z, self.focus, mode, used)  # (B, K, L), Eq. 3.14 (mean) / 3.15 (closest)
        h = torch.cat([h_n, h_p, h_v], -1)

        # 3. attention (Alg. 1 line 5): one-hot Gamma on j, row j of B = [1]*K, [1, 1], [beta]*L
        if self._all_timer or self._no_timer:
            j = self._next_timer if self._all_timer else p_n.argmax(1)
        else:
            j = torch.where(self._timer, self._next_timer, p_n.argmax(1))
        gamma = (j[:, None] == self._objects)[..., None] * self._B_j  # Eq. 3.11

        # 4. sensory errors (Alg. 1 line 8); e_v = s_v - P_v lives inside decoder_vjp
        e_s = s - mu[:, : K + 2]  # Eq. 3.8: e_n, e_p

        # 5. dynamics errors (Alg. 1 lines 6-7)
        e_i = h - mu[:, None]  # Eq. 3.5
        E_f = mu1[:, None] - self._k_f * e_i  # Eq. 3.8 with f = k e_i (Eq. 3.6)

        # 6. likelihood terms, precisions [1, alpha, 1 - alpha] * [pi_need, pi_prop, pi_vis] (Alg. 1 line 9)
        eps_s = self._pi * torch.cat([e_s, JTe_v], 1)  # Eq. 3.10: G^T (pi * E_s) = eps_n, eps_p, eps_v
        eps_p, eps_v = eps_s[:, K : K + 2], eps_s[:, K + 2 :]

        # 7. belief derivatives, no backward term (Alg. 1 lines 10-12)
        mu_dot = mu1 + eps_s  # Eq. 3.9
        gE = gamma * E_f  # (B, K, D)
        gE_sum = gE[:, 0]
        for i in range(1, K):  # the sum over objects in a fixed order
            gE_sum = gE_sum + gE[:, i]
        mu1_dot = -gE_sum  # Eq. 3.9: mu'' - E_f gamma^T with mu'' = 0

        # 8. action derivative (Alg. 1 line 13): the attended object's latent gradient (or the action rule's)
        g = actions.visual(eps_v[:, : 2 * K].reshape(n, K, 2), j, p.action_rule, self._rules)  # latent units
        # (pitch, yaw) = atan(half g_v / f), atan(-half g_u / f), half = W / 2 (latent -> px); f > 0
        angles_v = _atan_deg(g.flip(-1) * self._half, cam.f)
        e_a = p.prop_action[:, None] * eps_p if self._no_prop else eps_p  # the proprioceptive action term
        a_dot = dt * angles_v - dt * e_a  # Eq. 3.1 with the inverse models 3.3-3.4

        # what moves each object's believed (u, v), latent units: dt mu' (the intention) + dt eps_v (vision)
        du_intention, du_vision = dt * mu1[:, K + 2 : 3 * K + 2], dt * eps_v[:, : 2 * K]

        # 9. Euler integration, derivatives from the old values (Alg. 1 lines 14-15)
        mu = self.mu + dt[..., None] * torch.stack([mu_dot, mu1_dot], 1)
        a = torch.clamp(self.a + dt * a_dot, *self._a_lim)
        command = s[:, K:] + dt * (a + self._noise())  # decision 11: the agent's own a stays noise-free

        self.mu, self.a, self.command = mu, a, command
        self.pred, self.h, self.attended, self.mode, self.focus_row = P_v, h, j, mode, rows
        self.du_intention, self.du_vision = du_intention, du_vision
        self._flag_divergence()

        # 11. mode switch and attention timer for the next step
        self._next_mode, self._next_timer = self._schedules(self.step_no + 1)
        self.step_no += 1
        return command

    def _compiled_step(self, s: Tensor, P_v: Tensor, JTe_v: Tensor, mode: Tensor) -> Tensor:
        """Steps 2-11 of `step` by agent.c: the same outputs bit for bit (tests/test_agent.py)."""
        n, K, D, new, long = self.n_agents, self.K, self.D, torch.empty, torch.long
        mu, a, command, h = new(n, 2, D), new(n, 2), new(n, 2), new(n, K, D)
        j, rows, du_i, du_v = new(n, dtype=long), new(n, K, dtype=long), new(n, 2 * K), new(n, 2 * K)
        diverged, div_step, div_what = new(n, dtype=torch.bool), new(n, dtype=long), new(n, dtype=long)
        noise = self._noise().contiguous()
        P_v, JTe_v = P_v.contiguous(), JTe_v.contiguous()
        focus, fmean, timer, bj, kf, pi, cvu, half, rule, prop, dt, amax = self._consts
        scale = self.p.vjp_scale if self._perturbed else None
        tensors = (self.mu, s, JTe_v, scale, P_v, focus, fmean, mode, timer, self._next_timer, bj, kf, pi, cvu,
                   half, rule, prop, dt, amax, self.a, noise, self.diverged, self._div_step, self._div_what,
                   mu, a, command, h, j, rows, du_i, du_v, diverged, div_step, div_what)  # fmt: skip
        ptrs = [t.data_ptr() if isinstance(t, Tensor) else t for t in tensors]
        N, npred = self.focus.padded.shape[1], P_v[0].numel()
        if LIBRARY.get().aif_agent_step(n, K, self.L, N, npred, self.cam.f, self.step_no, *ptrs):
            raise RuntimeError(f"agent.c refused K = {K}, L = {self.L}, N = {N}")
        self.mu, self.a, self.command = mu, a, command
        self.pred, self.h, self.attended, self.mode, self.focus_row = P_v, h, j, mode, rows
        self.du_intention, self.du_vision = du_i, du_v
        self.diverged, self._div_step, self._div_what = diverged, div_step, div_what
        self._next_mode, self._next_timer = self._schedules(self.step_no + 1)
        self.step_no += 1
        return command

    def check_inputs(self) -> None:
        """Under checks="deferred": raise the ValueError an eager check would have raised, if any needs or
        proprioception given since the last call was NaN or inf (one host sync; the flag is then cleared)."""
        bad, self._bad_input = self._bad_input, None
        if bad is not None and bool(bad):
            raise ValueError("needs s_n or proprioception s_p contained NaN or inf (checks='deferred': found at "
                             f"the check after step {self.step_no - 1})")  # fmt: skip

    def mode_names(self) -> list[str]:
        """The name of the intention mode each agent used in the last step."""
        names = intentions.names()
        return [names[i] for i in self.mode.tolist()]

    def believed_pixels(self) -> Tensor:
        """The believed (u, v) of every object in pixels, (B, K, 2): extract_pixels of the visual belief."""
        K = self.K
        return latent_to_pixels(self.mu[:, 0, K + 2 : 3 * K + 2].reshape(self.n_agents, K, 2), self.cam)

    # --- divergence (decision 12) -----------------------------------------------------------------------
    _QUANTITIES = ("prediction", "mu", "a")

    def _flag_divergence(self) -> None:
        if self.checks == "eager":  # a host sync per step already: skip the per-agent work when all is finite
            # a finite sum has finite terms (an overflow merely takes the long way)
            if math.isfinite(self.pred.sum().item() + self.mu.sum().item() + self.a.sum().item()):
                return
        # 0 * x is 0 for finite x and NaN for NaN or inf, and a sum of zeros cannot overflow: one cheap pass
        bad = ~torch.isfinite(
            torch.stack([(0 * self.pred).flatten(1).sum(1), (0 * self.mu).flatten(1).sum(1), (0 * self.a).sum(1)], 1)
        )
        new = bad.any(1) & ~self.diverged
        self._div_step = torch.where(new, self.step_no, self._div_step)
        self._div_what = torch.where(new, bad.to(torch.uint8).argmax(1), self._div_what)  # first in data flow
        self.diverged = self.diverged | new

    def divergence_report(self) -> list[dict]:
        """One dict per diverged agent: agent index, the first step with a non-finite value (0 = at reset)
        and the quantity ("prediction", "mu" or "a", the first of them in the data flow of that step)."""
        rows = torch.nonzero(self.diverged).flatten().tolist()
        steps, what = self._div_step.tolist(), self._div_what.tolist()
        return [{"agent": b, "step": steps[b], "quantity": self._QUANTITIES[what[b]]} for b in rows]

    def raise_if_diverged(self) -> None:
        """Raise DivergenceError naming the step, quantity and parameters of every diverged agent."""
        report = self.divergence_report()
        if report:
            lines = [
                f"agent {r['agent']} diverged at step {r['step']}: non-finite {r['quantity']} "
                f"(seed {self.seeds[r['agent']]}, {self.params[r['agent']]})"
                for r in report
            ]
            raise DivergenceError("\n".join(lines))
