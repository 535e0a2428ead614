"""Profiles: one notebook, three sizes (README.md, "Profiles: one notebook, three sizes")."""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
"""Repository root (figures/, data/, build/ live here)."""


@dataclass(frozen=True)
class Profile:
    """How big a notebook run is."""

    name: str
    """smoke, default or full."""
    figures: Path
    """Where figures and tables go (smoke writes to build/ so tests never overwrite figures/)."""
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

    def length(self, n: int) -> int:
        """A trial length under this profile, steps."""
        return max(20, int(round(n * self.length_scale)))


PROFILES = {
    "smoke": Profile("smoke", ROOT / "build" / "figures", 1, 2, 1, 0.25, 4, 400, "tiny"),
    "default": Profile("default", ROOT / "figures", 5, 10, 5, 1.0, 1, 5000, "shipped"),
    "full": Profile("full", ROOT / "figures", 5, 10, 5, 1.0, 1, 5000, "full"),
}


def get(name: str | None = None) -> Profile:
    """The named profile (default: $AIFPAPER_PROFILE or "default"); creates its figures folder."""
    name = name or os.environ.get("AIFPAPER_PROFILE", "default")
    if name not in PROFILES:
        raise ValueError(f"profile = {name!r} is not one of {sorted(PROFILES)}")
    p = PROFILES[name]
    p.figures.mkdir(parents=True, exist_ok=True)
    return p
