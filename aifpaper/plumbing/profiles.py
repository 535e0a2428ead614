"""Profiles: one notebook, three sizes (README.md, "Profiles: one notebook, three sizes")."""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

from . import paths


@dataclass(frozen=True)
class Profile:
    """How big a notebook run is."""

    name: str
    """smoke, default or full."""
    seeds: int
    """Seeds per trial in chapters 5.1-5.2."""
    seeds_table: int
    """Seeds per Table 5.1 cell."""
    seeds_sweep: int
    """Seeds per sweep point (mode ratios, precision sweeps)."""
    length_scale: float
    """Trial lengths are multiplied by this (smoke: shortened trials)."""
    sweep_stride: int
    """Take every n-th value of each sweep grid (smoke: a few points)."""
    sample_frames: int
    """Frames re-collected in notebook 01 to show the dataset."""
    train: str
    """"tiny" (a few hundred frames, 1-2 epochs, into build/), "shipped" (use data/) or "full" (retrain)."""

    @property
    def figures(self) -> Path:
        """Where this run's figures and tables go (paths.figures): figures/ only under `aifpaper reproduce`
        in the default or full profile, build/ otherwise, so tests and runs by hand never rewrite figures/."""
        return paths.figures(self.name)

    def length(self, n: int) -> int:
        """A trial length under this profile, steps."""
        return max(20, int(round(n * self.length_scale)))


_THESIS_SIZE = dict(seeds=5, seeds_table=10, seeds_sweep=5, length_scale=1.0, sweep_stride=1, sample_frames=5000)

PROFILES = {
    "smoke": Profile(
        "smoke",
        seeds=1,
        seeds_table=2,
        seeds_sweep=1,
        length_scale=0.25,
        sweep_stride=4,
        sample_frames=400,
        train="tiny",
    ),
    "default": Profile("default", **_THESIS_SIZE, train="shipped"),
    "full": Profile("full", **_THESIS_SIZE, train="full"),
}


def get(name: str | None = None) -> Profile:
    """The named profile (default: $AIFPAPER_PROFILE or "default"); creates its figures folder."""
    name = name or os.environ.get("AIFPAPER_PROFILE", "default")
    if name not in PROFILES:
        raise ValueError(f"profile = {name!r} is not one of {sorted(PROFILES)}")
    p = PROFILES[name]
    p.figures.mkdir(parents=True, exist_ok=True)
    return p
