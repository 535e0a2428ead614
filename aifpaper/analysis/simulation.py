"""Notebook 01: the simulated world against the original's, by where the moving balls reverse."""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

ORIGINAL_REVERSALS = (66, 241, 411, 573)
"""Rows of the original moving-ball log ex5 where the balls reverse."""


def reversals(trajectory: Mapping) -> np.ndarray:
    """Steps (1-based) at which the first ball of a world.trajectory turns back along y."""
    y = np.asarray(trajectory["positions"], dtype=float)[:, 0, 1]
    d = np.sign(np.diff(y))
    return np.flatnonzero(d[1:] != d[:-1]) + 2


def simulation_values(summary: Mapping, trajectory: Mapping) -> dict:
    """Notebook 01: the world against the original. summary: dataset.summary of the sampled frames;
    trajectory: world.trajectory of the moving balls. The values notebooks/templates/01_simulation.md.j2 words
    (conclusions.simulation renders it)."""
    turns = reversals(trajectory)
    orig_gap = float(np.diff(ORIGINAL_REVERSALS).mean())
    gap = float(np.diff(turns).mean()) if len(turns) > 1 else None
    values = {
        "turns": [int(t) for t in turns], "steps": len(trajectory["t"]), "gap": gap, "orig_gap": orig_gap,
        "alike": gap is not None and abs(gap - orig_gap) <= 0.1 * orig_gap,
        "dt": float(np.diff(trajectory["t"][:2])[0]), "rows": ", ".join(map(str, ORIGINAL_REVERSALS)),
        "frames": summary["frames"], "out_of_view": summary["any_out_of_view"], "overlapping": summary["overlapping"],
    }  # fmt: skip
    return values
