"""How strongly vision moves the belief: the decoder's coordinate gain and the per-step visual gain.

Near a fixed point the visual likelihood term of Eq. 3.8, dt (1 - alpha) pi_vis J^T (s_v - g(mu)), acts on a
belief error delta like -dt (1 - alpha) pi_vis J^T J delta, J = d g / d z the decoder's Jacobian. Explicit
Euler on it is stable only while the per-step gain dt (1 - alpha) pi_vis lambda_max(J^T J) < 1 (at 1 the
error flips sign each step: the period-2 oscillation of a too sharp decoder; at 2 it grows).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch


def jtj_lambda(vae, z: torch.Tensor) -> np.ndarray:
    """Largest eigenvalue of J^T J (per latent unit^2) of the decoder at each latent row of z (N, L)."""
    torch.set_num_threads(1)
    out = []
    for zi in z.float():
        J = torch.autograd.functional.jacobian(lambda q: vae.decode(q[None])[0].flatten(), zi)
        out.append(float(torch.linalg.eigvalsh(J.T @ J)[-1]))
    return np.asarray(out)


def focus_lambda(vae, focus: Sequence[torch.Tensor], n: int = 48) -> float:
    """max lambda_max(J^T J) over n evenly spaced rows of each focus set (where the agent's belief sits)."""
    rows = [f[np.linspace(0, len(f) - 1, min(n, len(f))).astype(int)] for f in focus]
    return float(jtj_lambda(vae, torch.cat(rows)).max())


def visual_gain(params, lam: float) -> float:
    """Per-step visual gain dt (1 - alpha) pi_vis lambda (dimensionless) of AgentParams `params`."""
    return float(params.dt * (1 - params.alpha) * params.pi_vis * lam)


def preset_gains(lam: float, names: Sequence[str] | None = None):
    """One row per preset: alpha, pi_vis, dt and the per-step visual gain for the coordinate gain `lam`."""
    import pandas as pd

    from .trial import presets

    rows = []
    for name in names or list(presets):
        p = presets[name].params
        rows.append({"preset": name, "alpha": p.alpha, "pi_vis": p.pi_vis, "dt": p.dt, "gain": visual_gain(p, lam)})
    return pd.DataFrame(rows)
