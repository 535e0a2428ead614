"""Chapter 5.1-5.2: focus on one ball and attention shifts, checked per seed."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pandas as pd

from .. import metrics
from ..metrics import phases, steps_to_reach

# Notebook 03's bars, each on the median over seeds (the thesis states no numbers; these are ours)
MAX_REACH_STEPS = 200
"""The target is reached (within REACH_PX of the image centre) within this many steps."""

FINAL_PX = 2.5
"""The target's distance from the centre at the last step is at most this, px."""

UNSEEN_PX = 5.0
"""The belief about the ball that left the view stays within this radial distance of its truth, px, for
UNSEEN_WINDOW steps."""

UNSEEN_WINDOW = 50
"""Steps after the other ball leaves the view over which UNSEEN_PX is checked."""

PURSUIT_PX = 4.0
"""A moving target's mean distance from the centre after its first reach is at most this, px."""


def focus_checks(logs: Sequence[pd.DataFrame], unseen_window: int = UNSEEN_WINDOW) -> pd.DataFrame:
    """The §5.1 behaviour checks per seed: reach time, final error, and the unseen ball's belief.

    unseen_ok: the belief about the other ball stays within UNSEEN_PX (radial difference) of the truth for
    `unseen_window` steps after it leaves the view (None when it never leaves).
    """
    rows = []
    for log in logs:
        t, o = log.attrs["target"], log.attrs["other"]
        r_t = metrics.radial(log, t, "true")
        row = {"seed": log.attrs["seed"], "reach_steps": steps_to_reach(log, t), "final_px": float(r_t[-1])}
        first = metrics.time_out_of_view(log, o) if o is not None else None
        if first is not None:
            gap = np.abs(metrics.radial(log, o, "true") - metrics.radial(log, o, "est"))[first : first + unseen_window]
            row |= {
                "other_leaves_at": first,
                "unseen_max_err_px": float(gap.max()),
                "unseen_ok": bool(gap.max() <= UNSEEN_PX),
            }
        moving = logs[0].attrs["spec"]["scene"]["balls"][t]["motion"] != "static"
        if moving and row["reach_steps"] is not None:
            row["mean_px_after_reach"] = float(r_t[row["reach_steps"] :].mean())
        rows.append(row)
    return pd.DataFrame(rows)


def shift_checks(logs: Sequence[pd.DataFrame], min_steps: int = 10) -> pd.DataFrame:
    """The §5.2 checks per seed and attention phase: does the camera turn toward the newly attended ball?

    turned: the attended ball's true radial distance at the end of the phase is below its value at the
    start (or it is reached within the phase); reached_after: steps into the phase until it is within
    REACH_PX (None if never). Phases shorter than `min_steps` are left out: the timer flips on the last step of
    a 300- or 600-step trial (step 300 is a multiple of the 100-step period), and one step says nothing.
    """
    rows = []
    for log in logs:
        for i, (start, end, j) in enumerate(p for p in phases(log) if p[1] - p[0] >= min_steps):
            r = metrics.radial(log, j, "true")
            reached = steps_to_reach(log, j, start, end)
            rows.append({"seed": log.attrs["seed"], "phase": i, "attended": j, "start_step": start + 1,
                         "r_start_px": float(r[start]), "r_end_px": float(r[end - 1]), "reached_after": reached,
                         "turned": bool(r[end - 1] < r[start] or reached is not None)})  # fmt: skip
    return pd.DataFrame(rows)
