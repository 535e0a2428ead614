"""Hand-built logs for the metric and calibration tests."""

import numpy as np
import pandas as pd


def make_log(true0, est0=None, true1=None, est1=None) -> pd.DataFrame:
    """A log from (T, 2) arrays of (u, v) px; no estimate = the truth, no blue ball = one fixed at (20, 16)."""
    true0 = np.asarray(true0, dtype=float)
    est0 = true0 if est0 is None else np.asarray(est0, dtype=float)
    true1 = np.tile([20.0, 16.0], (len(true0), 1)) if true1 is None else np.asarray(true1, dtype=float)
    est1 = true1 if est1 is None else np.asarray(est1, dtype=float)
    cols = {}
    for k, (true, est) in enumerate([(true0, est0), (true1, est1)]):
        cols |= {f"est_u_{k}": est[:, 0], f"est_v_{k}": est[:, 1], f"true_u_{k}": true[:, 0], f"true_v_{k}": true[:, 1]}
    return pd.DataFrame({"step": np.arange(1, len(true0) + 1), **cols})
