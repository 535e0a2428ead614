"""The log builders (aifpaper.logs): a batch's logs from one array, bit for bit the per-trial construction."""

import dataclasses

import numpy as np
import pandas as pd
import pytest
import torch

from aifpaper import __version__, logs
from aifpaper.agent import AgentParams
from aifpaper.trial import presets, with_seeds

K = 2
COLS = logs.numeric_columns(K)


def _reference(data: np.ndarray, mode: np.ndarray, spec, status="ok", error=None, pov=None, numerics=None):
    """A log as the runner built it one trial at a time: a float frame, then each column's dtype, then attrs."""
    df = pd.DataFrame(data, columns=COLS)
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
        numerics=dict(numerics or {}), device="cpu",
    )  # fmt: skip
    return df


def _batch(T: int, B: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Random rows (T, B, columns) with integer and flag columns as the runner writes them, and mode names."""
    rng = np.random.default_rng(seed)
    data = rng.normal(0, 20, (T, B, len(COLS)))
    data[:, :, :2] = logs.clock_columns(T, rng.uniform(0.01, 0.1, B))
    for c in ["attended", *(f"focus_row_{k}" for k in range(K))]:
        data[:, :, COLS.index(c)] = rng.integers(-1, K, (T, B))
    for c in [*(f"visible_{k}" for k in range(K)), "prop_stale"]:
        data[:, :, COLS.index(c)] = rng.integers(0, 2, (T, B))
    return data, np.array(["closest", "mean"], dtype=object)[rng.integers(0, 2, (T, B))]


def _same(a: pd.DataFrame, b: pd.DataFrame) -> None:
    pd.testing.assert_frame_equal(a, b, check_exact=True)
    assert list(a.columns) == list(b.columns) and a.columns.dtype == b.columns.dtype
    assert list(a.dtypes) == list(b.dtypes) and type(a.index) is type(b.index)
    assert list(a.attrs) == list(b.attrs) and a.attrs == b.attrs


def _specs():
    base = presets["shift_moving"]
    other = dataclasses.replace(presets["focus_moving"], params=AgentParams(alpha=1))  # int alpha: its own attrs
    return [*with_seeds(base, [0, 3, 7]), dataclasses.replace(base, params=AgentParams(alpha=1.0)), other]


@pytest.mark.parametrize("fallback", [False, True])
def test_frames_equal_the_per_trial_logs(monkeypatch, fallback):
    if fallback:  # pandas < 3: no create_dataframe_from_blocks
        monkeypatch.setattr(logs, "_create", None)
    specs = _specs()
    T, B = 30, len(specs)
    data, mode = _batch(T, B, seed=1)
    rows = [30, 0, 17, 1, 29]  # 0: a trial that diverged in its first step
    status = ["ok", "diverged", "diverged", "ok", "diverged"]
    errors = [None, "non-finite x at step 1", "non-finite y at step 18", None, "z"]
    povs = [None, {}, {3: {"attended": 1}}, None, None]
    num = {"numerics": "pinned", "mkl": "COMPATIBLE"}
    got = logs.frames(data, mode, rows, specs, status, errors, povs, num)
    for b, log in enumerate(got):
        n = rows[b]
        _same(log, _reference(data[:n, b], mode[:n, b], specs[b], status[b], errors[b], povs[b], num))
    assert got[3].attrs["params"]["alpha"] == 1.0 and type(got[4].attrs["params"]["alpha"]) is int
    assert got[2].attrs["pov"] is povs[2]  # the recorder's frames, as before


def test_frame_is_frames_of_one():
    spec = presets["focus_moving"]
    data, mode = _batch(12, 1, seed=2)
    _same(logs.frame(data[:, 0], mode[:, 0], spec), _reference(data[:, 0], mode[:, 0], spec))
    _same(logs.frame(data[:0, 0], mode[:0, 0], spec), _reference(data[:0, 0], mode[:0, 0], spec))


def test_logs_of_a_batch_share_nothing():
    specs = with_seeds(presets["shift_moving"], [0, 1])
    data, mode = _batch(10, 2, seed=3)
    a, b = logs.frames(data, mode, [10, 10], specs)
    before = b.copy(deep=True)
    a.loc[0, "est_u_0"] = 1e9
    a.loc[0, "step"] = -5
    a.attrs["spec"]["scene"]["balls"][0]["radius"] = 7.0
    a.attrs["params"]["alpha"] = -1.0
    _same(b, before)
    assert b.attrs["spec"] == specs[1].to_dict() and b.attrs["params"]["alpha"] == specs[1].params.alpha
    assert data[0, 0, COLS.index("est_u_0")] != 1e9  # the batch array stays as it was
    for log in (a, b):  # the mode names: each log's own array, not a view of the batch's (pandas' CoW hides one)
        names = log["mode"].array
        assert getattr(names, "_ndarray", np.empty(0)).base is None


def test_write_step_write_host_and_clock_columns_are_step_rows():
    B, g = 5, torch.Generator().manual_seed(0)
    now = {"needs": torch.rand(B, K, generator=g), "est": torch.rand(B, 2 * K, generator=g, dtype=torch.float64),
           "true": torch.rand(B, K, 2, generator=g, dtype=torch.float64),
           "visible": torch.rand(B, K, generator=g) > 0.5,
           "prop_stale": (torch.rand(B, generator=g) > 0.5)[:, None], "sensed": torch.rand(B, 2, generator=g),
           "mu_p": torch.rand(B, 2, generator=g, dtype=torch.float64), "a": torch.rand(B, 2, generator=g),
           "cmd": torch.rand(B, 2, generator=g), "attended": torch.randint(0, K, (B, 1), generator=g),
           "focus_row": torch.randint(-1, 3, (B, K), generator=g),
           "du_int": torch.rand(B, 2 * K, generator=g, dtype=torch.float64),
           "du_vis": torch.rand(B, 2 * K, generator=g, dtype=torch.float64)}  # fmt: skip
    dt = torch.tensor([0.0867, 0.05, 0.1, 1 / 3, 0.07], dtype=torch.float64)
    step = 37
    full = logs.step_rows({"step": np.full((B, 1), float(step)), "t": (step * dt).numpy()[:, None],
                           **{k: v.numpy() for k, v in now.items()}}, K)  # fmt: skip
    out = torch.full((3, B, len(COLS)), np.nan, dtype=torch.float64)
    logs.write_step(now, K, out[1, :, 2:])  # a strided view, as the runner's host array
    assert torch.isnan(out[[0, 2]]).all() and torch.isnan(out[1, :, :2]).all()
    assert np.array_equal(out[1, :, 2:].numpy(), full[:, 2:])
    host = np.full((3, B, len(COLS)), np.nan)
    logs.write_host(now, K, host[1, :, 2:])  # the CPU loop's numpy writes, into the log array itself
    assert np.isnan(host[[0, 2]]).all() and np.isnan(host[1, :, :2]).all()
    assert np.array_equal(host[1, :, 2:], full[:, 2:])
    clock = logs.clock_columns(40, dt.numpy())
    assert clock.shape == (40, B, 2) and np.array_equal(clock[step - 1], full[:, :2])
