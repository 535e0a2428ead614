"""Needs signals: what the agent wants to look at (thesis §3.3, docs/model.md, Needs).

Each generator is called once per agent step with the 1-based step number and returns a float32 (K,) array
of needs in [0, 1]. The thesis trials used constant needs (attention shifts came from an internal timer,
decision 5); the switching schedule and the sinusoid-with-reward publisher are offered as well.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .plumbing.checks import index, integer, number, reals


@dataclass(frozen=True)
class ConstantNeeds:
    """The same needs at every step (all thesis trials: [1, 0], or [0, 1] for the blue targets)."""

    values: tuple[float, ...] = (1.0, 0.0)
    """Need per object, unitless in [0, 1]."""

    def __post_init__(self):
        object.__setattr__(self, "values", reals("ConstantNeeds", "values", self.values, lo=0.0, hi=1.0))

    @property
    def k(self) -> int:
        return len(self.values)

    def __call__(self, step: int, proj: np.ndarray | None = None) -> np.ndarray:
        return np.asarray(self.values, dtype=np.float32)


@dataclass(frozen=True)
class SwitchingNeeds:
    """Attend object j for `period` steps, then the next one: need 1 for it, 0 for the others."""

    k: int = 2
    """Number of objects K."""
    period: int = 100
    """Steps per phase (thesis static shifts: 100; moving: 300)."""
    first: int = 0
    """Object attended in the first phase."""

    def __post_init__(self):
        integer("SwitchingNeeds", "k", self.k, 1)
        integer("SwitchingNeeds", "period", self.period, 1)
        index("SwitchingNeeds", "first", self.first, self.k)

    def attended(self, step: int) -> int:
        """Object of the phase containing 1-based `step` (phases [1, P], [P+1, 2P], ...)."""
        return (self.first + (step - 1) // self.period) % self.k

    def __call__(self, step: int, proj: np.ndarray | None = None) -> np.ndarray:
        out = np.zeros(self.k, dtype=np.float32)
        out[self.attended(step)] = 1.0
        return out


@dataclass(frozen=True)
class SinusoidNeeds:
    """S/needs_publisher.py: per object n_i = p0 sin(0.001 p1 t + p2) + p0 + noise - exp(-d_i / e).

    p0..p2 ~ |N(0, 1)| per object (seeded); d_i is the true distance of object i from the image centre in
    px (100 = "far" until a projection is given); the result is clipped to [0, 1] and passed through a
    softmax over the objects, so it always lies in [0, 1] and sums to 1.
    """

    k: int = 2
    """Number of objects K."""
    seed: int = 0
    """Seed of the random parameters and of the noise."""
    reward_scale_px: float = 1.0
    """e in exp(-d / e), pixels."""
    noise_var: float = 5e-5
    """Variance of the additive Gaussian noise."""
    center: tuple[float, float] = (16.0, 16.0)
    """Image centre (u, v), px."""

    def __post_init__(self):
        integer("SinusoidNeeds", "k", self.k, 1)
        integer("SinusoidNeeds", "seed", self.seed, 0)
        number("SinusoidNeeds", "reward_scale_px", self.reward_scale_px, 0.0, lo_open=True, unit=" px")
        number("SinusoidNeeds", "noise_var", self.noise_var, 0.0)
        rng = np.random.default_rng(self.seed)
        object.__setattr__(self, "_p", np.abs(rng.standard_normal((self.k, 3))))

    def __call__(self, step: int, proj: np.ndarray | None = None) -> np.ndarray:
        p = self._p
        n = p[:, 0] * np.sin(0.001 * p[:, 1] * step + p[:, 2]) + p[:, 0]
        noise = np.random.default_rng((self.seed, step)).standard_normal(self.k) * math.sqrt(self.noise_var)
        d = np.full(self.k, 100.0) if proj is None else np.linalg.norm(np.asarray(proj) - self.center, axis=-1)
        n = np.clip(n + noise - np.exp(-d / self.reward_scale_px), 0.0, 1.0)
        e = np.exp(n - n.max())
        return (e / e.sum()).astype(np.float32)
