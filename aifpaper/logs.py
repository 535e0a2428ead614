"""The trial log: its columns, the rows of one step, and the DataFrame of one trial.

A log (`run_trials`, `AIFPolicy.logs`) is a pandas DataFrame with one row per agent step; this docstring is the
reference for its format. K is the number of balls, k = 0 ... K - 1 an object's index; pixels (px) are (u, v)
with u the column (right) and v the row (down), origin at the image's top-left corner (aifpaper.camera).

Columns, in order (`columns(K)`), each with its dtype and unit:

    step                    int64    the 1-based agent step
    t                       float64  s of simulated time: step x timing.sim_dt_per_step
    need_<k>                float64  the needs sensor's signal for object k, in [0, 1]
    est_u_<k>, est_v_<k>    float64  px, the agent's believed position of object k after the step's update
    true_u_<k>, true_v_<k>  float64  px, the true projection of ball k at the last sensor refresh, clipped to
                                     the camera's clip_px
    visible_<k>             bool     ball k was in front of the camera and inside the image at that refresh
    prop_stale              bool     that refresh kept the previous proprioception
    pitch, yaw              float64  deg, the sensed camera orientation (the proprioception the agent got)
    mu_pitch, mu_yaw        float64  deg, the agent's belief about the orientation after the step
    a_pitch, a_yaw          float64  deg per unit time, the agent's action (noise-free)
    cmd_pitch, cmd_yaw      float64  deg, the commanded orientation: sensed + dt (a + noise)
    attended                int64    the attended object j
    focus_row_<k>           int64    the row of focus set k that object k's intention took, -1 in a mode that
                                     takes none
    du_int_<k>, dv_int_<k>  float64  px, what the intention moved object k's believed (u, v) in the step
                                     (dt mu'); with du_vis_<k>, dv_vis_<k> it sums to the step's change of
                                     est_u_<k>, est_v_<k>
    du_vis_<k>, dv_vis_<k>  float64  px, what vision moved it (dt eps_v)
    mode                    object   the name of the intention mode the step used (aifpaper.intentions.names())

The columns of one object come in object order (need_0, need_1, ...), and the (u, v) pairs object by object
(est_u_0, est_v_0, est_u_1, ...). A diverged trial's log ends at the last step before the divergence.

attrs:

    spec          dict   every field of the trial's spec, its sensing resolved (TrialSpec.to_dict)
    params        dict   the agent's parameters (dataclasses.asdict of AgentParams)
    seed          int    the trial's seed
    version       str    aifpaper.__version__ of the code that made the log
    name          str    the trial's name (the preset's)
    status        str    "ok" or "diverged"
    error         str    what diverged, at which step, with which parameters; None where status is "ok"
    pov           dict   1-based step -> point-of-view frame at run_trials' pov_steps ({} without): "image"
                         (3, H, W) the sensed image and "prediction" (3, H, W) the visual prediction, both in
                         [0, 1]; "believed" (K, 2) px; "intended" (K, K, 2) px, intention i's position of
                         object k; "attended" (int) and "mode" (str)
    target, other int    the objects the metrics score (other None for one ball)
    reference     str    the name of the original log the trial reproduces (aifpaper.reference), or None
    condition     str    what the agent perceives (aifpaper.condition)
    stale_prop_p  float  the probability that a sensor refresh keeps the previous proprioception (the
                         spec's timing, resolved by its condition: aifpaper.condition.resolve)
    numerics      dict   the numerics that computed the log (aifpaper.numerics.record)

`aifpaper.reference.load` returns the original logs in the same columns (the original logged only needs,
believed and true positions).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Protocol

import numpy as np
import pandas as pd
import torch

from . import __version__, camera  # beside a module: tests/test_layers.py takes a lone __version__ for the package
from .agent import Agent, AgentParams
from .world import SceneConfig, Timing


class Spec(Protocol):
    """What `frame` reads of a trial's spec (an aifpaper.trial.TrialSpec)."""

    name: str
    scene: SceneConfig
    params: AgentParams
    seed: int
    timing: Timing
    target: int
    other: int | None
    reference: str | None
    condition: str

    def to_dict(self) -> dict: ...


def layout(K: int) -> dict[str, list[str]]:
    """The log's columns in order, grouped by the quantity that fills them each step (the keys of step_rows'
    `now`)."""
    per = lambda fmt: [fmt.format(k=k) for k in range(K)]  # noqa: E731
    return {
        "step": ["step"], "t": ["t"], "needs": per("need_{k}"),
        "est": [c for k in range(K) for c in (f"est_u_{k}", f"est_v_{k}")],
        "true": [c for k in range(K) for c in (f"true_u_{k}", f"true_v_{k}")],
        "visible": per("visible_{k}"), "prop_stale": ["prop_stale"], "sensed": ["pitch", "yaw"],
        "mu_p": ["mu_pitch", "mu_yaw"], "a": ["a_pitch", "a_yaw"], "cmd": ["cmd_pitch", "cmd_yaw"],
        "attended": ["attended"], "focus_row": per("focus_row_{k}"),
        "du_int": [c for k in range(K) for c in (f"du_int_{k}", f"dv_int_{k}")],
        "du_vis": [c for k in range(K) for c in (f"du_vis_{k}", f"dv_vis_{k}")], "mode": ["mode"],
    }  # fmt: skip


def columns(K: int) -> list[str]:
    """The log's columns, in order."""
    return [c for cols in layout(K).values() for c in cols]


def numeric_columns(K: int) -> list[str]:
    """The log's columns but the mode names, in order: the columns of the rows `step_rows` builds."""
    return [c for g, cols in layout(K).items() if g != "mode" for c in cols]


def from_agent(agent: Agent, cam: camera.CameraConfig) -> dict[str, torch.Tensor]:
    """The column groups that the agent fills after a step (tensors on its device): est, du_int and du_vis in
    px, mu_p in deg, a in deg per unit time, attended and focus_row as indices."""
    K, B, half = agent.K, agent.n_agents, cam.width / 2  # half: latent units -> px
    return {"est": agent.believed_pixels().reshape(B, -1), "mu_p": agent.mu[:, 0, K : K + 2], "a": agent.a,
            "attended": agent.attended[:, None], "focus_row": agent.focus_row,
            "du_int": agent.du_intention * half, "du_vis": agent.du_vision * half}  # fmt: skip


def step_rows(now: Mapping[str, np.ndarray | torch.Tensor], K: int) -> np.ndarray:
    """One step's log rows (B, len(numeric_columns(K))) float64 from each column group's values (B, n_group),
    in the units of the module docstring: numpy arrays, or tensors of one device, joined there and copied to
    the host at once."""
    if isinstance(now["step"], torch.Tensor):
        return step_tensor(now, K).cpu().numpy()
    return np.concatenate(_parts(now, K), axis=1)


def step_tensor(now: Mapping[str, torch.Tensor], K: int) -> torch.Tensor:
    """step_rows of tensors of one device, left there: (B, len(numeric_columns(K))) float64 (the sync-free
    trial loop buffers these and copies them to the host every few steps)."""
    return torch.cat([p.to(torch.float64) for p in _parts(now, K)], dim=1)


def _parts(now: Mapping, K: int) -> list:
    """The column groups of `now` in the log's order, each as (B, n_group)."""
    B = len(now["step"])
    return [now[g].reshape(B, len(cols)) for g, cols in layout(K).items() if g != "mode"]


def frame(data: np.ndarray, mode: np.ndarray, spec: Spec, status: str = "ok", error: str | None = None,
          pov: dict | None = None, numerics: dict | None = None) -> pd.DataFrame:  # fmt: skip
    """A trial's log: its rows `data` (T, len(numeric_columns(K))) and mode names (T,), the columns' dtypes, and
    the attrs (module docstring) that carry the spec (every field, so a log says how it was made) and the
    numerics that computed it (aifpaper.numerics.record)."""
    K = len(spec.scene.balls)
    df = pd.DataFrame(data, columns=numeric_columns(K))
    for c in ["step", "attended", *(f"focus_row_{k}" for k in range(K))]:
        df[c] = df[c].astype(int)
    for k in range(K):
        df[f"visible_{k}"] = df[f"visible_{k}"].astype(bool)
    df["prop_stale"] = df["prop_stale"].astype(bool)
    df["mode"] = mode
    df.attrs.update(
        spec=spec.to_dict(), params=dataclasses.asdict(spec.params), seed=spec.seed, version=__version__,
        name=spec.name, status=status, error=error, pov={} if pov is None else pov, target=spec.target,
        other=spec.other, reference=spec.reference, condition=spec.condition, stale_prop_p=spec.timing.stale_prop_p,
        numerics=dict(numerics or {}),
    )  # fmt: skip
    return df


__all__ = ["Spec", "columns", "frame", "from_agent", "layout", "numeric_columns", "step_rows"]
