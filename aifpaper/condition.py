"""Conditions: what the agent perceives, as a named bundle of generative model, focus sets and sensing.

The agent code is the same in every condition; a condition says which shipped VAE predicts the image, which
focus sets the visual intentions are drawn from, and whether the sensors are synchronous.

- ``ideal``: the sharp shipped VAE (the bundle data/ideal/), its own focus sets, synchronous sensing.
- ``thesis``: the fitted perception model (docs/calibration.md): the ideal model's encoder with the
  original's first-encoding error (a bias field and spread from the original's fit-set logs), a blob decoder
  whose contrast (centre gain) and width (capture range) were fitted on a grid to the statistics vector of the
  original's fit-set logs (aifpaper.fit; the bundle data/fitted/), focus sets with the original's statistics,
  and stale proprioception at the rate measured in the original's recording sessions.
- ``thesis-relax``: the earlier thesis condition, kept for comparison: the calibrated VAE (its decoder
  retrained so that the per-step visual relaxation rate at the baseline matches the original's), the same
  focus sets and sensing, no encoder error.

Four single-factor conditions (``ideal+vae``, ``ideal+decoder``, ``ideal+focus``, ``ideal+async``) turn on one
ingredient each, and ``ideal+encoder`` the first-encoding error, for the factor analysis of notebook 08. Only
mechanistic statistics of the original logs (relaxation rates and profiles, period-2 onset, first encodings,
saccade lag, the unattended ball's path, focus-set statistics, stall fractions) choose any of these settings,
never a claim's outcome.

Three more perceive scenes of three balls with the K = 3 model (data/three/, aifpaper.objects): ``ideal3`` as
``ideal``; ``ideal3+async`` with the stale proprioception of ``thesis``, unchanged for K = 3; and ``thesis3``,
the ingredients of ``thesis-relax`` for three balls (the fitted perception model has no K = 3 counterpart yet:
the original's fit-set logs hold two balls): the calibrated K = 3 model
(data/three-calibrated/: data/three/'s decoder retrained under the coordinate noise whose per-step relaxation
rate matches the original's baseline runs, as for the calibrated model; objects.build_calibrated3) and stale
proprioception. Its focus sets are the K = 3 model's own, since the original's exist for two balls only.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
import torch

from . import camera as C
from . import reference, seeds
from .plumbing import paths

VAES = {
    "ideal": paths.data("ideal"),
    "calibrated": paths.data("calibrated"),
    "three": paths.data("three"),
    "three-calibrated": paths.data("three-calibrated"),
    "fitted": paths.data("fitted"),
}
"""The shipped models the conditions perceive with, by name (three: the K = 3 model; three-calibrated: its
calibrated counterpart, objects.build_calibrated3; data/four/ is no condition's): each a bundle folder
(model.pt, card.json with every member's SHA-256, focus_<k>.csv, ...; aifpaper.vae.files), checked as a whole
on every load."""


@dataclass(frozen=True)
class Condition:
    """One way of perceiving the thesis world."""

    name: str
    """Key in `conditions` (TrialSpec.condition)."""
    description: str
    """One line for listings."""
    vae: str = "ideal"
    """Shipped model: "ideal" (sharp heatmap decoder), "calibrated" (decoder retrained under coordinate
    noise so that its per-step visual relaxation rate matches the original's), "fitted" (the ideal encoder and
    the blob decoder fitted to the original's fit-set statistics, aifpaper.fit), "three" (the ideal recipe
    for three balls) or "three-calibrated" (the K = 3 model's decoder retrained under the calibrated model's
    noise)."""
    focus: str = "own"
    """Focus sets: "own" (encoder means of centred frames, shipped beside the model) or "original" (the
    original focus sets' coordinate columns, free latents by the rule of `original_focus`)."""
    stale_prop: bool = False
    """Asynchronous sensing: a refresh keeps the previous proprioceptive reading with probability p, p drawn
    per trial (by its seed) from the stall fractions of the original's precision-sweep sessions."""
    encoder_error: bool = False
    """The original's first-encoding error: each ball in view at the first step gets an offset (px) drawn per
    trial (by its seed) from the bias field and spread of the first encodings in the original's fit-set logs
    (first_offsets)."""

    def __post_init__(self):
        if self.vae not in VAES:
            raise ValueError(f"Condition.vae = {self.vae!r} is not one of {sorted(VAES)}")
        if self.focus not in ("own", "original"):
            raise ValueError(f"Condition.focus = {self.focus!r} is not one of ['original', 'own']")


class _Conditions(dict):
    def __repr__(self) -> str:
        return "\n".join(f"{c.name:12s} {c.description}" for c in self.values())


conditions: Mapping[str, Condition] = _Conditions(
    (c.name, c)
    for c in (
        Condition("thesis", "fitted perception: blob decoder, original-statistics focus sets, stale proprioception, "
                  "the original's first-encoding error (the default)", vae="fitted", focus="original",
                  stale_prop=True, encoder_error=True),
        Condition("ideal", "sharp shipped VAE, its own focus sets, synchronous sensors"),
        Condition("ideal+vae", "ideal, but with the calibrated VAE (and its own focus sets)", vae="calibrated"),
        Condition("ideal+decoder", "ideal, but with the fitted blob decoder (and its own focus sets)", vae="fitted"),
        Condition("ideal+focus", "ideal, but with original-statistics focus sets", focus="original"),
        Condition("ideal+async", "ideal, but with stale proprioception", stale_prop=True),
        Condition("ideal+encoder", "ideal, but with the original's first-encoding error", encoder_error=True),
        Condition("thesis-relax", "the earlier thesis condition: calibrated VAE, original-statistics focus sets, "
                  "stale proprioception", vae="calibrated", focus="original", stale_prop=True),
        Condition("ideal3", "three balls: the K = 3 model (data/three/), its own focus sets, synchronous sensors",
                  vae="three"),
        Condition("ideal3+async", "ideal3, but with stale proprioception (as in thesis, unchanged for K = 3)",
                  vae="three", stale_prop=True),
        Condition("thesis3", "three balls as thesis: calibrated K = 3 VAE, its own focus sets (the original's "
                  "hold two balls), stale proprioception", vae="three-calibrated", stale_prop=True),
    )
)  # fmt: skip
"""Every condition by name; its repr lists them with a one-line description each."""


def get(name: str) -> Condition:
    """The condition `name`; a KeyError listing the valid names otherwise."""
    if name not in conditions:
        raise KeyError(f"unknown condition {name!r}; valid conditions: {', '.join(conditions)}")
    return conditions[name]


# -- models and focus sets ------------------------------------------------------------------------------------
@functools.cache
def shipped(name: str):
    """(vae, its own focus sets) of the shipped model VAES[name] ("ideal", "fitted", ...), loaded once per
    process and shared by every caller: change neither (`vae` gives a condition's VAE as a fresh copy)."""
    from .vae import load_focus, load_vae

    return load_vae(VAES[name]), load_focus(VAES[name])


def original_focus(own: list[torch.Tensor], n_coord: int) -> list[torch.Tensor]:
    """Focus sets with the original's statistics for a model of the thesis's latent layout.

    The coordinate columns (ball positions in latent units, which mean the same in every model of this
    layout) are the original focus sets' own; our free latents are not the original's (only the lost
    original decoder could read those), so each row gets the mean free latents of the model's own focus
    set of the same object: the encoder's free latents when that object is centred.
    """
    out = []
    for k, orig in enumerate(reference.original_focus()):
        o = torch.from_numpy(np.asarray(orig, dtype=np.float32))
        free = own[k][:, n_coord:].mean(0, keepdim=True).expand(len(o), -1)
        out.append(torch.cat([o[:, :n_coord], free], dim=1).contiguous())
    return out


@dataclass(frozen=True)
class Model:
    """A VAE with the focus sets that belong to it: what an agent perceives and intends with."""

    vae: object
    """The VAE (aifpaper.vae.VAE)."""
    focus: tuple
    """One (N_k, L) tensor of latent rows per object: its encoder's means of frames with object k centred."""
    name: str
    """Where it came from: a condition name or a bundle folder."""

    @classmethod
    def of(cls, what) -> Model:
        """A condition's model (`what` a condition name: its VAE and focus sets, loaded once per process) or a
        bundle's (`what` a folder or a path: its model.pt and its own focus sets); a Model is returned as is."""
        if isinstance(what, Model):
            return what
        if isinstance(what, str) and what in conditions:
            v, f = load(what)
            return cls(v, tuple(f), what)
        from .vae import load_focus, load_vae

        return cls(load_vae(what), tuple(load_focus(what)), str(what))


def vae(name: str):
    """A fresh copy of the condition `name`'s VAE, loaded from its bundle ("thesis" -> data/fitted/, "ideal" ->
    data/ideal/, ...; every member hash-checked), in eval mode: one the caller may change."""
    from .vae import load_vae

    return load_vae(VAES[get(name).vae])


@functools.cache
def load(name: str):
    """(vae, focus sets) of the condition `name`, loaded once per process (every member of the bundle
    hash-checked against its card)."""
    c = get(name)
    vae, own = shipped(c.vae)
    if c.focus == "own":
        return vae, own
    return vae, original_focus(own, vae.config.n_coord)


# -- what the original's logs give, computed once per process ---------------------------------------------------
_HANDED: dict = {}
"""stall_fractions' ("stall") and first_encoding_samples' ("first") values handed over by a parent process
(`adopt`: a pool worker's start), so that the worker does not parse the original's logs again."""


def derived() -> dict:
    """The values of stall_fractions and first_encoding_samples that this process has computed so far, for a
    pool's workers to `adopt` (computes nothing)."""
    have = {"stall": stall_fractions, "first": first_encoding_samples}
    return {key: fn() for key, fn in have.items() if fn.cache_info().currsize}


def adopt(values: dict) -> None:
    """Take another process's `derived()` values as this process's (the same data give the same values; about
    0.4 s of CPU saved per worker)."""
    _HANDED.update(values)


# -- asynchronous sensing -------------------------------------------------------------------------------------
@functools.cache
def stall_fractions() -> tuple[float, ...]:
    """Refresh-stall fractions of the original's four precision-sweep sessions (one per sweep folder, its
    logs pooled; aifpaper.calibration.session_stall_fractions on data/reference).

    Only these sessions calibrate the sensing: their trials all start with the same long saccade. In the
    other sessions the saccade is short (balls in view), refreshes without motion cannot be told from the log
    (gaps of 4-7 rows), or two runs share a file, so their fractions measure something else.
    """
    if "stall" in _HANDED:
        return _HANDED["stall"]
    from .calibration import session_stall_fractions

    df = session_stall_fractions()
    return tuple(float(f) for s, f in zip(df["session"], df["fraction"]) if s.startswith("ex8-"))


def stale_p(spec) -> float:
    """The stale-proprioception probability of one trial (TrialSpec), per refresh.

    An explicit spec.timing.stale_prop_p wins. Otherwise 0 for synchronous conditions; for asynchronous ones
    p is drawn (uniformly, by the spec's seed) from `stall_fractions()`, so that seeds sample the session to
    session variability of the original.
    """
    if spec.timing.stale_prop_p is not None:
        return float(spec.timing.stale_prop_p)
    if not get(spec.condition).stale_prop:
        return 0.0
    cands = stall_fractions()
    rng = seeds.stream(spec.seed, "stale_p")
    return float(cands[int(rng.integers(len(cands)))])


# -- the encoder error ----------------------------------------------------------------------------------------
FIELD_PX = 2.0
"""Width (sd) of the Gaussian kernel over true positions of the first-encoding bias field, px."""


@functools.cache
def first_encoding_samples() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The original's first encodings in its fit-set logs only (aifpaper.calibration.FIT_SET): for every ball
    in view at row 0 of every log, its index k (N,), true position (N, 2) px and error est - true (N, 2) px."""
    if "first" in _HANDED:
        return _HANDED["first"]
    from . import calibration

    fit, _ = calibration.split(reference.names())
    t = calibration.first_encodings({n: calibration.load(n) for n in fit})
    return t["k"].to_numpy(), t[["u", "v"]].to_numpy(np.float64), t[["du", "dv"]].to_numpy(np.float64)


def encoder_error_at(k: int, truth_px) -> tuple[np.ndarray, np.ndarray]:
    """(bias (2,), sd (2,)) px of the first encoding of ball k at the true position truth_px: the bias field,
    the mean of the fit set's first errors of ball k weighted by a Gaussian kernel (FIELD_PX) of the distance
    of their true positions, and the weighted sd around it. Where no sample of ball k lies within 3 FIELD_PX,
    the pooled mean and sd of all its samples (of every ball when it has none)."""
    where, errors = _samples_of(k)
    w = np.exp(-0.5 * np.sum((where - np.asarray(truth_px, dtype=np.float64)) ** 2, 1) / FIELD_PX**2)
    if w.sum() < _FAR:  # nothing within 3 FIELD_PX
        w = np.ones_like(w)
    w = w / w.sum()
    bias = w @ errors
    return bias, np.sqrt(w @ (errors - bias) ** 2)


_FAR = np.exp(-4.5)  # the kernel's weight at 3 FIELD_PX
_OF_BALL: dict[int, tuple] = {}  # k -> (the samples they came from, ball k's true positions, ball k's errors)


def _samples_of(k: int) -> tuple[np.ndarray, np.ndarray]:
    """The true positions and errors of ball k's first encodings (every ball's where k has none), selected
    once per set of samples (a batch asks for them once per ball and trial)."""
    samples = first_encoding_samples()
    mine = _OF_BALL.get(k)
    if mine is None or mine[0] is not samples:
        ks, where, errors = samples
        pick = ks == k if (ks == k).any() else np.ones(len(ks), dtype=bool)
        mine = _OF_BALL[k] = (samples, where[pick], errors[pick])
    return mine[1], mine[2]


def first_offsets(spec, truth_px: np.ndarray) -> np.ndarray:
    """The first-encoding offsets (K, 2) px of one trial (TrialSpec) whose balls are at truth_px (K, 2) px at
    the first step: zeros unless its condition has encoder_error; else, for each ball inside the image, a
    draw from N(bias, sd^2) per axis of encoder_error_at, seeded by the spec's seed (a stream of its own: the
    action noise and the ball motion are unchanged)."""
    truth = np.asarray(truth_px, dtype=np.float64)
    out = np.zeros_like(truth)
    if not get(spec.condition).encoder_error:
        return out
    rng = seeds.stream(spec.seed, "first_offsets")
    for k, (u, v) in enumerate(truth):
        draw = rng.standard_normal(2)  # drawn for every ball, so one ball's view does not shift another's draw
        if C.inside(np.array([u, v]), spec.cam):
            bias, sd = encoder_error_at(k, (u, v))
            out[k] = bias + sd * draw
    return out


def batch_offsets(specs, truth_px) -> np.ndarray | None:
    """first_offsets of each spec of a batch, (B, K, 2) px, from the first true positions truth_px (B, K, 2);
    None when no spec's condition has encoder_error (the agent then encodes as it is)."""
    if not any(get(s.condition).encoder_error for s in specs):
        return None
    truth = np.asarray(truth_px, dtype=np.float64)
    return np.stack([first_offsets(s, truth[b]) for b, s in enumerate(specs)])


def resolve(spec):
    """The spec with its condition's sensing made concrete (timing.stale_prop_p a number)."""
    return dataclasses.replace(spec, timing=dataclasses.replace(spec.timing, stale_prop_p=stale_p(spec)))
