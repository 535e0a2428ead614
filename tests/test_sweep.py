"""Sweeps: grid expansion, the per-cell cache, resuming a killed sweep, equality with run_trials, the split for a
process pool (the same rows, in the same order, bit for bit)."""

import dataclasses
from concurrent.futures import Executor, Future

import pandas as pd
import pytest
import torch

from aifpaper import condition as conditions
from aifpaper import sweep
from aifpaper.agent import ModeSchedule
from aifpaper.trial import presets, run_trials, with_seeds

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

    def flaky(specs, vae, focus, device, decoder):
        calls.append(len(specs))
        if len(calls) == 2:
            raise KeyboardInterrupt
        return real(specs, vae, focus, device, decoder)

    monkeypatch.setattr(sweep, "run_batch", flaky)
    with pytest.raises(KeyboardInterrupt):
        sweep.run_sweep(BASE, grid, seeds, vae=tiny_vae, focus=tiny_focus, batch_size=2, cache_dir=tmp_path,
                        progress=False)  # fmt: skip
    assert len(list(tmp_path.glob("*.json"))) == 2  # the first batch was kept, nothing half-written
    calls.clear()
    monkeypatch.setattr(sweep, "run_batch", lambda s, v, f, d, p: calls.append(len(s)) or real(s, v, f, d, p))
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


class _Recorder(Executor):
    """An executor that runs each task at once in this process and records the trials per task."""

    def __init__(self):
        self.sizes = []

    def submit(self, fn, specs, *args, **kwargs):
        self.sizes.append(len(specs))
        fut = Future()
        fut.set_result(fn(specs, *args, **kwargs))
        return fut


def test_task_count_splits_for_the_workers_where_it_pays(monkeypatch):
    monkeypatch.setattr(sweep, "MIN_TASK_TRIALS", 32)
    assert sweep.task_count(64, 1, 64) == 1  # one process: batch_size alone
    assert sweep.task_count(64, 2, 64) == 2  # two tasks of 32, not four of 16
    assert sweep.task_count(256, 2, 64) == 4 and sweep.task_count(256, 2, 256) == 4  # 2 x workers
    assert sweep.task_count(256, 2, 16) == 16  # batch_size still caps a task
    assert sweep.task_count(20, 2, 64) == 1  # too few trials to split
    assert sweep.task_count(256, 2, 256, steps=256 * 100) == 1  # too little work for a pool of its own
    assert [len(c) for c in sweep._chunks(list(range(10)), 3)] == [2, 3, 2, 3]


def test_split_sweep_gives_the_same_rows_in_the_same_order(tiny_vae, tiny_focus, monkeypatch):
    monkeypatch.setattr(sweep, "MIN_TASK_TRIALS", 2)  # 12 trials make 2 x workers tasks of 3
    grid, seeds = {"alpha": [0.1, 0.3, 0.5, 0.7, 0.9, 0.2]}, [0, 1]
    kw = dict(vae=tiny_vae, focus=tiny_focus, cache=False, progress=False)
    alone = sweep.run_sweep(BASE, grid, seeds, **kw)
    ex = _Recorder()
    split = sweep.run_sweep(BASE, grid, seeds, executor=ex, workers=2, **kw)
    assert ex.sizes == [3, 3, 3, 3]  # the default batch_size (64) would have made one task
    pd.testing.assert_frame_equal(alone, split, check_exact=True)
    assert alone.attrs == split.attrs


def test_pool_workers_compute_the_same_bits(tiny_vae, tiny_focus, monkeypatch):
    """A spawned pool (process_pool): its workers start with torch at one thread and give the rows and logs
    of one process, bit for bit, numerics records included."""
    monkeypatch.setattr(sweep, "MIN_TASK_TRIALS", 2)
    grid, seeds = {"alpha": [0.2, 0.6]}, [0, 1]
    kw = dict(vae=tiny_vae, focus=tiny_focus, cache=False, progress=False)
    specs = with_seeds(dataclasses.replace(presets["focus_moving"], length=25), range(5))
    alone = sweep.run_sweep(BASE, grid, seeds, **kw)
    logs = run_trials(specs, progress=False)
    with sweep.process_pool(2) as ex:
        assert {ex.submit(torch.get_num_threads).result() for _ in range(4)} == {1}
        split = sweep.run_sweep(BASE, grid, seeds, executor=ex, workers=2, **kw)
        pooled = sweep.run_trials_pooled(specs, executor=ex, workers=2)
    pd.testing.assert_frame_equal(alone, split, check_exact=True)
    assert alone.attrs == split.attrs
    assert len(pooled) == len(logs)
    for a, b in zip(logs, pooled):
        pd.testing.assert_frame_equal(a, b, check_exact=True)
        assert a.attrs["numerics"] == b.attrs["numerics"] and a.attrs["seed"] == b.attrs["seed"]


def test_small_runs_start_no_pool(monkeypatch):
    def no_pool(*a, **k):
        raise AssertionError("a pool was started")

    monkeypatch.setattr(sweep, "process_pool", no_pool)
    specs = with_seeds(dataclasses.replace(presets["focus_moving"], length=20), range(2))
    assert len(sweep.run_trials_pooled(specs, workers=2)) == 2  # 40 agent-steps: this process
    with pytest.raises(ValueError, match="workers"):
        sweep.run_trials_pooled(specs, workers=0)
    with pytest.raises(RuntimeError, match="numerics"):
        sweep._init_worker("native" if sweep.numerics.MODE == "pinned" else "pinned")


def test_a_worker_adopts_what_its_parent_derived_from_the_original_logs():
    """_init_worker hands a pool worker the parent's condition.derived() values: the worker then returns them
    rather than parsing the original's logs again; what the parent has not computed is not handed over."""
    fractions = conditions.stall_fractions()
    assert conditions.derived()["stall"] == fractions  # computed here, so handed over
    conditions.stall_fractions.cache_clear()
    try:
        sweep._init_worker(sweep.numerics.MODE, {"stall": (0.25, 0.5)})  # as a worker with another parent
        assert conditions.stall_fractions() == (0.25, 0.5)
    finally:
        conditions._HANDED.clear()
        conditions.stall_fractions.cache_clear()
    assert conditions.stall_fractions() == fractions
