"""Sweeps: grid expansion, the per-cell cache, resuming a killed sweep, equality with run_trials."""

import dataclasses

import pandas as pd
import pytest

from aifpaper import sweep
from aifpaper.agent import ModeSchedule
from aifpaper.trial import presets, run_trials

BASE = dataclasses.replace(presets["precision_baseline"], length=30)


def test_expand_grid():
    cells = sweep.expand({"alpha": [0.1, 0.2], "k": [0.05, 0.06, 0.07]})
    assert len(cells) == 6 and cells[0] == {"alpha": 0.1, "k": 0.05} and cells[-1] == {"alpha": 0.2, "k": 0.07}
    assert sweep.expand([{"beta": 1.0}, {"pi_vis": 1e-3}]) == [{"beta": 1.0}, {"pi_vis": 1e-3}]


@pytest.mark.parametrize(
    "grid, match",
    [({"alpah": [0.1]}, "alpha, beta"), ({}, "empty"), ({"alpha": []}, "no values"), ({"alpha": [1.5]}, "alpha"),
     ({"k": [-1.0]}, "k"), ({"sensor_period_steps": [0]}, "sensor_period_steps")],
)  # fmt: skip
def test_bad_grids_fail_before_any_trial(grid, match, tiny_vae, tiny_focus, monkeypatch):
    def boom(*a, **k):
        raise AssertionError("a trial ran")

    monkeypatch.setattr(sweep, "run_batch", boom)
    with pytest.raises(ValueError, match=match):
        sweep.run_sweep(BASE, grid, seeds=[0], vae=tiny_vae, focus=tiny_focus, progress=False)


def test_one_cell_equals_run_trials(tiny_vae, tiny_focus, tmp_path):
    df = sweep.run_sweep(BASE, {"alpha": [0.3]}, seeds=[4], vae=tiny_vae, focus=tiny_focus, cache_dir=tmp_path,
                         progress=False)  # fmt: skip
    spec = dataclasses.replace(BASE, params=dataclasses.replace(BASE.params, alpha=0.3), seed=4)
    (log,) = run_trials([spec], tiny_vae, tiny_focus, progress=False)
    expected = sweep.summarize_log(log)
    assert len(df) == 1
    for k, v in expected.items():
        assert df.loc[0, k] == v or (v is None and pd.isna(df.loc[0, k]))


def test_killed_sweep_resumes_without_recomputing(tiny_vae, tiny_focus, tmp_path, monkeypatch):
    grid, seeds = {"alpha": [0.1, 0.3, 0.5], "modes": [ModeSchedule.toggle(5)]}, [0, 1]
    calls = []
    real = sweep.run_batch

    def flaky(specs, vae, focus, device):
        calls.append(len(specs))
        if len(calls) == 2:
            raise KeyboardInterrupt
        return real(specs, vae, focus, device)

    monkeypatch.setattr(sweep, "run_batch", flaky)
    with pytest.raises(KeyboardInterrupt):
        sweep.run_sweep(BASE, grid, seeds, vae=tiny_vae, focus=tiny_focus, batch_size=2, cache_dir=tmp_path,
                        progress=False)  # fmt: skip
    assert len(list(tmp_path.glob("*.json"))) == 2  # the first batch was kept, nothing half-written
    calls.clear()
    monkeypatch.setattr(sweep, "run_batch", lambda s, v, f, d: calls.append(len(s)) or real(s, v, f, d))
    df = sweep.run_sweep(BASE, grid, seeds, vae=tiny_vae, focus=tiny_focus, batch_size=2, cache_dir=tmp_path,
                         progress=False)  # fmt: skip
    assert sum(calls) == 4  # only the 4 missing trials ran
    assert len(df) == 6 and not df.duplicated(["alpha", "seed"]).any()
    calls.clear()
    again = sweep.run_sweep(BASE, grid, seeds, vae=tiny_vae, focus=tiny_focus, batch_size=2, cache_dir=tmp_path,
                            progress=False)  # fmt: skip
    assert calls == [] and again.equals(df)


def test_diverged_cell_does_not_stop_the_sweep(tiny_vae, tiny_focus, tmp_path):
    df = sweep.run_sweep(BASE, [{"pi_vis": 1e30, "alpha": 0.0}, {"pi_vis": 6e-3}], seeds=[0], vae=tiny_vae,
                         focus=tiny_focus, cache_dir=tmp_path, progress=False)  # fmt: skip
    assert df["status"].tolist() == ["diverged", "ok"]
    assert pd.isna(df.loc[0, "reach_error"]) and not pd.isna(df.loc[1, "reach_error"])


def test_process_pool_matches_in_process(tiny_vae, tiny_focus, tmp_path):
    from concurrent.futures import ProcessPoolExecutor

    grid = {"alpha": [0.2, 0.6]}
    a = sweep.run_sweep(BASE, grid, [0, 1], vae=tiny_vae, focus=tiny_focus, cache=False, progress=False)
    with ProcessPoolExecutor(2) as ex:
        b = sweep.run_sweep(BASE, grid, [0, 1], vae=tiny_vae, focus=tiny_focus, cache=False, executor=ex,
                            batch_size=2, progress=False)  # fmt: skip
    pd.testing.assert_frame_equal(a, b)


@pytest.mark.parametrize("seed", [1.7, "3", True])
def test_sweep_seeds_are_never_coerced(seed):
    with pytest.raises(ValueError, match=rf"TrialSpec.seed = {seed!r} is outside the valid range"):
        sweep.run_sweep(presets["precision_baseline"], {"alpha": [0.5]}, seeds=[seed], cache=False, progress=False)
