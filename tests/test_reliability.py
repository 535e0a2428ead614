"""Reliability and reproducibility (safe artefacts, determinism), one section per point. Validated inputs:
test_validation.py; notebook hygiene: test_notebooks.py; checkpoint checks: test_vae.py."""

import dataclasses
import json
import re

import numpy as np
import pandas as pd
import pytest

from aifpaper import dataset, sweep
from aifpaper.agent import AgentParams, DivergenceError
from aifpaper.cli import stderr_outputs
from aifpaper.plumbing import journal
from aifpaper.trial import presets, run_trials

BASE = dataclasses.replace(presets["precision_baseline"], length=40)


# -- determinism ----------------------------------------------------------------------------------------------
def test_trial_twice_bit_identical(tiny_vae, tiny_focus):
    specs = [dataclasses.replace(presets["shift_moving"], length=50, seed=s) for s in (0, 1)]
    a = run_trials(specs, tiny_vae, tiny_focus, progress=False)
    b = run_trials(specs, tiny_vae, tiny_focus, progress=False)
    for x, y in zip(a, b):
        pd.testing.assert_frame_equal(x, y, check_exact=True)


def test_sweep_twice_bit_identical(tiny_vae, tiny_focus):
    def run():
        return sweep.run_sweep(BASE, {"k": [0.04, 0.08]}, [0, 1], vae=tiny_vae, focus=tiny_focus, cache=False,
                               progress=False)  # fmt: skip

    pd.testing.assert_frame_equal(run(), run(), check_exact=True)


def test_collection_deterministic_by_seed():
    cfg = dataset.DatasetConfig(n_frames=30, seed=3)
    a, b = (dataset.collect(cfg, cache=False, progress=False) for _ in range(2))
    c = dataset.collect(dataclasses.replace(cfg, seed=4), cache=False, progress=False)
    assert np.array_equal(a.images, b.images) and np.array_equal(a.proj, b.proj)
    assert not np.array_equal(a.images, c.images)


def test_collection_cache_is_hit(tmp_path, monkeypatch):
    monkeypatch.setenv("AIFPAPER_BUILD", str(tmp_path))
    cfg = dataset.DatasetConfig(n_frames=20, seed=9)
    first = dataset.collect(cfg, progress=False)
    monkeypatch.setattr(dataset, "Worlds", None)  # a second call must not render
    second = dataset.collect(cfg, progress=False)
    assert np.array_equal(first.images, second.images)


# -- divergence and failure -----------------------------------------------------------------------------------
def test_divergence_names_step_quantity_and_params(tiny_vae, tiny_focus):
    bad = dataclasses.replace(BASE, params=AgentParams(pi_vis=1e30, alpha=0.0))
    with pytest.raises(DivergenceError) as err:
        run_trials([bad], tiny_vae, tiny_focus, progress=False)
    # the whole message: which agent, the step (seen once it diverges), the quantity, its seed and parameters
    pattern = (
        rf"agent 0 diverged at step [1-9][0-9]*: non-finite (prediction|mu|a) \(seed 0, {re.escape(repr(bad.params))}\)"
    )
    assert re.fullmatch(pattern, str(err.value)), str(err.value)
    assert "pi_vis=1e+30" in repr(bad.params)


def test_diverged_cell_is_journaled(tiny_vae, tiny_focus, tmp_path, monkeypatch):
    monkeypatch.setenv("AIFPAPER_JOURNAL", str(tmp_path / "j.jsonl"))
    df = sweep.run_sweep(BASE, [{"pi_vis": 1e30, "alpha": 0.0}, {"alpha": 0.5}], [0], vae=tiny_vae, focus=tiny_focus,
                         cache=False, progress=False)  # fmt: skip
    assert df["status"].tolist() == ["diverged", "ok"]
    events = journal.read(str(tmp_path / "j.jsonl"))
    assert len(events) == 1 and events[0]["kind"] == "diverged" and "step" in events[0]["error"]


# -- safe artefacts -------------------------------------------------------------------------------------------
def test_interrupted_dataset_write_leaves_nothing(tmp_path, monkeypatch):
    frames = dataset.collect(dataset.DatasetConfig(n_frames=5, seed=1), cache=False, progress=False)
    target = tmp_path / "frames.npz"

    def dies(*a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr(np, "savez_compressed", dies)
    with pytest.raises(KeyboardInterrupt):
        dataset.save_frames(frames, target)
    assert list(tmp_path.iterdir()) == []  # no target, no temporary file


def test_corrupted_dataset_cache_names_file_and_fix(tmp_path):
    bad = tmp_path / "frames-x.npz"
    bad.write_bytes(b"PK\x03\x04 truncated")
    with pytest.raises(ValueError) as err:
        dataset.load_frames(bad)
    assert str(bad) in str(err.value) and "aifpaper collect" in str(err.value)


def test_sweep_cache_keyed_by_model(tiny_vae, tiny_focus, tmp_path):
    sweep.run_sweep(BASE, {"k": [0.05]}, [0], vae=tiny_vae, focus=tiny_focus, cache_dir=tmp_path, progress=False)
    other = type(tiny_vae)(tiny_vae.config)  # same architecture, other weights
    sweep.run_sweep(BASE, {"k": [0.05]}, [0], vae=other.eval(), focus=tiny_focus, cache_dir=tmp_path, progress=False)
    assert len(list(tmp_path.glob("*.json"))) == 2
    for f in tmp_path.glob("*.json"):
        json.loads(f.read_text())


# -- notebook hygiene: the stderr check of executed notebooks ------------------------------------------------
def test_stderr_outputs_found(tmp_path):
    nb = {"cells": [{"cell_type": "code", "outputs": [{"output_type": "stream", "name": "stderr", "text": ["w"]},
                                                      {"output_type": "stream", "name": "stdout", "text": ["ok"]}]},
                    {"cell_type": "markdown", "source": "x"}]}  # fmt: skip
    (tmp_path / "a.ipynb").write_text(json.dumps(nb))
    assert stderr_outputs(tmp_path / "a.ipynb") == ["w"]


def test_atomic_write_keeps_suffix_and_permissions_and_cleans_up(tmp_path):
    import os

    from aifpaper.plumbing import atomic

    seen = []
    atomic.write(tmp_path / "a.npz", lambda tmp: (seen.append(tmp), open(tmp, "w").write("x")))
    assert seen[0].endswith(".npz") and (tmp_path / "a.npz").read_text() == "x"
    umask = os.umask(0)
    os.umask(umask)
    assert (tmp_path / "a.npz").stat().st_mode & 0o777 == 0o666 & ~umask  # not mkstemp's 0600

    def dies(tmp):
        open(tmp, "w").write("half")
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        atomic.write(tmp_path / "a.npz", dies)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.npz"] and (tmp_path / "a.npz").read_text() == "x"


# -- threads: run_trials works on one torch thread and gives the caller back its own ------------------------
def test_run_trials_restores_the_callers_thread_count(tiny_vae, tiny_focus):
    import torch

    before = torch.get_num_threads()
    try:
        torch.set_num_threads(2)
        run_trials([dataclasses.replace(BASE, length=3)], tiny_vae, tiny_focus, progress=False)
        assert torch.get_num_threads() == 2
        with pytest.raises(DivergenceError):  # also when the trial fails
            run_trials([dataclasses.replace(BASE, params=AgentParams(pi_vis=1e30, alpha=0.0))], tiny_vae, tiny_focus,
                       progress=False)  # fmt: skip
        assert torch.get_num_threads() == 2
    finally:
        torch.set_num_threads(before)


# -- reproduce: the summary only at the end, executed notebooks under their name only when complete ----------
def _fake_notebooks(tmp_path, monkeypatch, fail=(), interrupt=()):
    import papermill as pm

    from aifpaper import cli

    (tmp_path / "notebooks").mkdir()
    for name in ("01_a", "02_b", "03_c"):
        (tmp_path / "notebooks" / f"{name}.ipynb").write_text("{}")
    from aifpaper.plumbing import paths

    monkeypatch.setattr(paths, "repo", lambda: tmp_path)  # notebooks/ and build/ of a fake checkout
    monkeypatch.delenv("AIFPAPER_BUILD", raising=False)
    monkeypatch.setenv("AIFPAPER_PROFILE", "smoke")  # restored afterwards (reproduce sets both)
    monkeypatch.setenv("AIFPAPER_JOURNAL", "")
    seen = []

    def execute(src, dst, **kw):
        seen.append(dst)
        stem = src.rsplit("/", 1)[-1][:4]
        with open(dst, "w") as f:  # papermill writes its output as it goes
            json.dump({"cells": [{"cell_type": "code", "outputs": []}]}, f)
        if stem in fail:
            raise pm.PapermillExecutionError(0, 1, "x", "ZeroDivisionError", "division by zero", [])
        if stem in interrupt:
            raise KeyboardInterrupt

    monkeypatch.setattr(pm, "execute_notebook", execute)
    return cli, seen


def test_reproduce_summary_has_per_notebook_status(tmp_path, monkeypatch):
    cli, seen = _fake_notebooks(tmp_path, monkeypatch, fail=("02_b",))
    assert cli.main(["reproduce", "--profile", "smoke"]) == 1
    summary = json.loads((tmp_path / "build" / "reproduce-smoke.json").read_text())
    assert summary["status"] == "failed" and summary["failed"] == ["02_b"] and "total" in summary
    assert {k: v["status"] for k, v in summary["notebooks"].items()} == {"01_a": "ok", "02_b": "failed", "03_c": "ok"}
    assert summary["notebooks"]["02_b"]["error"] == "ZeroDivisionError: division by zero"
    assert all("/.partial-" in d for d in seen)  # executed under a temporary name, renamed when done
    out = tmp_path / "build" / "notebooks" / "smoke"
    assert sorted(p.name for p in out.iterdir()) == ["01_a.ipynb", "02_b.ipynb", "03_c.ipynb"]


def test_killed_reproduce_claims_nothing(tmp_path, monkeypatch):
    # a killed run once left a half-executed notebook under its final name and the previous run's summary
    cli, _ = _fake_notebooks(tmp_path, monkeypatch, interrupt=("02_b",))
    (tmp_path / "build").mkdir()
    (tmp_path / "build" / "reproduce-smoke.json").write_text('{"total": 1.0}')  # an earlier, complete run
    assert cli.main(["reproduce", "--profile", "smoke"]) == 130
    assert not (tmp_path / "build" / "reproduce-smoke.json").exists()
    out = tmp_path / "build" / "notebooks" / "smoke"
    names = sorted(p.name for p in out.iterdir())
    # no 02 under any name; 03 may have run to its end on the other thread before 02 was interrupted
    assert names in (["01_a.ipynb"], ["01_a.ipynb", "03_c.ipynb"])
