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
    numerics      dict   the numerics that computed the log (aifpaper.numerics.record): decoder path, renderer,
                         the libraries' code paths
    device        str    the device type the trial ran on ("cpu", "cuda", ...)

`aifpaper.reference.load` returns the original logs in the same columns (the original logged only needs,
believed and true positions).
"""

from __future__ import annotations

import dataclasses
import functools
import pickle
from collections.abc import Mapping, Sequence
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


CLOCK = ("step", "t")
"""The column groups that follow from the step alone, the log's first two columns: `clock_columns` fills them
for a whole run at once, `write_step` the others step by step."""


@functools.cache
def _widths(K: int) -> tuple[tuple[str, int], ...]:
    """(group, number of columns) of the numeric column groups, in the log's order."""
    return tuple((g, len(cols)) for g, cols in layout(K).items() if g != "mode")


def step_rows(now: Mapping[str, np.ndarray], K: int) -> np.ndarray:
    """One step's log rows (B, len(numeric_columns(K))) float64 from each column group's values (B, n_group),
    numpy arrays in the units of the module docstring (the environment's policy logs step by step)."""
    return np.concatenate(_parts(now, K, len(now["step"])), axis=1).astype(np.float64, copy=False)


def _parts(now: Mapping, K: int, B: int, skip: tuple[str, ...] = ()) -> list:
    """The column groups of `now` in the log's order but those in `skip`, each as (B, n_group)."""
    return [now[g].reshape(B, n) for g, n in _widths(K) if g not in skip]


def clock_columns(T: int, dt: np.ndarray) -> np.ndarray:
    """The CLOCK columns of T steps of B trials (T, B, 2) float64: the 1-based step, and t = step x dt in s
    (dt (B,) s of simulated time per step; the product rounded once, as torch's step * dt rounds it)."""
    step = np.arange(1, T + 1, dtype=np.float64)[:, None]
    return np.stack(np.broadcast_arrays(step, step * np.asarray(dt, dtype=np.float64)[None, :]), axis=-1)


def write_step(now: Mapping[str, torch.Tensor], K: int, out: torch.Tensor) -> None:
    """Write one step's column groups but CLOCK into `out` (B, len(numeric_columns(K)) - 2), float64 on the
    groups' device (a view into the run's log array): one torch.cat, each group converted exactly (float32,
    int64 and bool values are all float64 numbers); no host sync."""
    torch.cat(_parts(now, K, out.shape[0], CLOCK), dim=1, out=out)


def write_host(now: Mapping[str, torch.Tensor], K: int, out: np.ndarray) -> None:
    """write_step for CPU tensors into a float64 numpy array `out` (the run's log array itself): one numpy
    concatenate, in a third of torch's time at B = 1; the same values."""
    np.concatenate(_parts({g: v.numpy() for g, v in now.items()}, K, out.shape[0], CLOCK), axis=1, out=out)


def frame(data: np.ndarray, mode: np.ndarray, spec: Spec, status: str = "ok", error: str | None = None,
          pov: dict | None = None, numerics: dict | None = None, device: str = "cpu") -> pd.DataFrame:  # fmt: skip
    """A trial's log: its rows `data` (T, len(numeric_columns(K))) and mode names (T,), the columns' dtypes, and
    the attrs (module docstring) that carry the spec (every field, so a log says how it was made) and the
    numerics that computed it (aifpaper.numerics.record). `frames` for one trial."""
    return frames(np.asarray(data)[:, None], np.asarray(mode, dtype=object)[:, None], [len(data)], [spec],
                  [status], [error], [pov], numerics, device)[0]  # fmt: skip


def frames(data: np.ndarray, mode: np.ndarray, rows: Sequence[int], specs: Sequence[Spec],
           status: Sequence[str] | None = None, errors: Sequence[str | None] | None = None,
           povs: Sequence[dict | None] | None = None, numerics: dict | None = None,
           device: str = "cpu") -> list[pd.DataFrame]:  # fmt: skip
    """The logs of B trials run together: `data` (T, B, len(numeric_columns(K))) float64 holds their rows step
    by step and `mode` (T, B) their mode names; trial b's log is its first rows[b] steps, with status[b]
    ("ok" by default), errors[b] and povs[b] in its attrs (module docstring). Each log equals `frame` of its
    own rows, bit for bit; its arrays are its own (no log shares memory with another or with `data`).

    A log costs one copy of its rows per dtype (float64, int64, bool), put together as the DataFrame's blocks
    without pandas' per-column work, and each distinct spec (but its seed) becomes its attrs dicts once."""
    T, B, C = data.shape
    K = len(specs[0].scene.balls)
    cols = numeric_columns(K)
    if len(cols) != C or mode.shape != (T, B) or len(rows) != B or len(specs) != B:
        raise ValueError(f"frames: data {data.shape}, mode {mode.shape}, {len(rows)} rows and {len(specs)} specs "
                         f"for K = {K} ({len(cols)} columns)")  # fmt: skip
    status = ["ok"] * B if status is None else status
    errors = [None] * B if errors is None else errors
    povs = [None] * B if povs is None else povs
    columns = pd.Index([*cols, "mode"])
    attrs = _Attrs()
    names = _string_modes(mode)
    out = []
    for b in range(B):
        n = int(rows[b])
        x = data[:n, b].T  # (C, n): a block's columns are its rows
        blocks = [(x[where].astype(dtype, copy=False), where) for dtype, where in _dtypes(K)]  # one copy each
        own = None if names is None or not n else names[b * T : b * T + n].copy()
        df = _from_blocks(blocks, mode[:n, b], columns, n, own)
        spec = specs[b]
        spec_d, params_d = attrs(spec)
        df.attrs.update(
            spec=spec_d, params=params_d, seed=spec.seed, version=__version__, name=spec.name, status=status[b],
            error=errors[b], pov={} if povs[b] is None else povs[b], target=spec.target, other=spec.other,
            reference=spec.reference, condition=spec.condition, stale_prop_p=spec.timing.stale_prop_p,
            numerics=dict(numerics or {}), device=device,
        )  # fmt: skip
        out.append(df)
    return out


@functools.cache
def _dtypes(K: int) -> tuple[tuple[type, np.ndarray], ...]:
    """(dtype, column indices) of the numeric columns by the dtype of their log column: int64 (step, attended,
    focus rows), bool (visibility, stale proprioception), float64 (the rest)."""
    cols = numeric_columns(K)
    ints = ["step", "attended", *(f"focus_row_{k}" for k in range(K))]
    bools = [*(f"visible_{k}" for k in range(K)), "prop_stale"]
    where = lambda names: np.array([cols.index(c) for c in names])  # noqa: E731
    floats = [c for c in cols if c not in ints and c not in bools]
    return (np.float64, where(floats)), (np.dtype(int).type, where(ints)), (np.bool_, where(bools))


try:
    from pandas.api.internals import create_dataframe_from_blocks as _create
except ImportError:  # pandas < 3
    _create = None


def _string_modes(mode: np.ndarray):
    """All trials' mode names (T, B) as one pandas string array, trial after trial (trial b's at b T ...), where
    pandas (3 or later) infers its str dtype for them, as it does for each trial's names alone when they are
    not empty; else None (each trial's column is then inferred alone)."""
    if _create is None or not mode.size:
        return None
    whole = pd.Series(np.ascontiguousarray(mode.T).ravel(), copy=False)
    return whole.array if isinstance(whole.dtype, pd.StringDtype) else None


def _from_blocks(blocks: list[tuple[np.ndarray, np.ndarray]], mode: np.ndarray, columns: pd.Index, n: int,
                 names=None):  # fmt: skip
    """A log's DataFrame from its numeric blocks ((n_cols, n) values, their column indices) and its mode names
    (n,): the mode column's dtype inferred as a DataFrame column of those names infers it (str in pandas 3).
    names: those names already as the log's own string array (`_string_modes`), or None."""
    if _create is None:
        data = {columns[i]: v[j] for v, where in blocks for j, i in enumerate(where)}
        return pd.DataFrame({c: data[c] for c in columns[:-1]} | {"mode": mode.copy()}, copy=False)
    if names is None:
        inferred = pd.Series(mode, copy=True)
        names = inferred.to_numpy()[None] if isinstance(inferred.dtype, np.dtype) else inferred.array
    return _create([*blocks, (names, np.array([len(columns) - 1]))], pd.RangeIndex(n), columns.copy())


class _Attrs:
    """The attrs dicts of specs (TrialSpec.to_dict and dataclasses.asdict of the params), computed once per
    distinct spec but its seed; each call returns fresh dicts (no log's attrs alias another's)."""

    def __init__(self):
        self._done: dict[bytes, tuple[bytes, bytes]] = {}
        self._last: tuple[Spec, tuple[bytes, bytes]] | None = None

    def __call__(self, spec: Spec) -> tuple[dict, dict]:
        last = self._last
        if last is not None and _same_but_seed(spec, last[0]):  # with_seeds' specs: one spec's field objects
            blobs = last[1]
        else:
            try:  # the key: the spec's state but the seed, exactly (1 and 1.0, 0.0 and -0.0 differ)
                key = pickle.dumps(dataclasses.replace(spec, seed=0), protocol=pickle.HIGHEST_PROTOCOL)
            except (TypeError, AttributeError, pickle.PicklingError):
                return spec.to_dict(), dataclasses.asdict(spec.params)
            if key not in self._done:
                self._done[key] = tuple(pickle.dumps(d, protocol=pickle.HIGHEST_PROTOCOL)
                                        for d in (spec.to_dict(), dataclasses.asdict(spec.params)))  # fmt: skip
            blobs = self._done[key]
            self._last = spec, blobs
        spec_d, params_d = (pickle.loads(blob) for blob in blobs)
        spec_d["seed"] = spec.seed
        return spec_d, params_d


def _same_but_seed(a, b) -> bool:
    """Whether dataclass instances a and b of one type hold the very same objects in every field but the seed
    (so that their states but the seed are equal without comparing them)."""
    return type(a) is type(b) and all(getattr(a, f) is getattr(b, f) for f in _fields_but_seed(type(a)))


@functools.cache
def _fields_but_seed(cls: type) -> tuple[str, ...]:
    return tuple(f.name for f in dataclasses.fields(cls) if f.name != "seed")


__all__ = [
    "CLOCK", "Spec", "clock_columns", "columns", "frame", "frames", "from_agent", "layout", "numeric_columns",
    "step_rows", "write_step", "write_host",
]  # fmt: skip
