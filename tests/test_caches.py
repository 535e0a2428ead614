"""Caches that cannot go stale: keys hold the package's source hash, entries carry their own checksum, and a
damaged or mismatched entry (sweep cell or dataset collection) is removed and recomputed with a warning."""

import dataclasses
import json
import shutil

import numpy as np
import pandas as pd
import pytest

from aifpaper import dataset, sweep
from aifpaper.plumbing import cache
from aifpaper.trial import presets, run_trials

BASE = dataclasses.replace(presets["precision_baseline"], length=30, condition="ideal")


def counting(monkeypatch) -> list[int]:
    """Replace sweep.run_batch by one that records how many trials each call runs."""
    calls, real = [], sweep.run_batch
    monkeypatch.setattr(sweep, "run_batch", lambda s, v, f, d, p: calls.append(len(s)) or real(s, v, f, d, p))
    return calls


def one_cell(vae, focus, folder, seed: int = 0) -> pd.DataFrame:
    return sweep.run_sweep(BASE, {"alpha": [0.3]}, [seed], vae=vae, focus=focus, cache_dir=folder, progress=False)


# -- the source hash in every key ------------------------------------------------------------------------------
def test_an_edited_source_file_changes_the_sweep_key(tmp_path):
    copy = tmp_path / "aifpaper"
    shutil.copytree(cache.PACKAGE, copy, ignore=shutil.ignore_patterns("__pycache__"))
    before = cache.source_hash(copy)
    assert before == cache.source_hash(cache.PACKAGE)  # relative paths: a copy elsewhere hashes the same
    f = copy / "metrics.py"
    f.write_text(f.read_text().replace("\n", "\n# an edited line\n", 1))
    after = cache.source_hash(copy)
    assert after != before
    spec = sweep.apply(BASE, {"alpha": 0.3}, 0)
    assert sweep._key(spec, "m", source=before) != sweep._key(spec, "m", source=after)
    assert sweep._key(spec, "m") == sweep._key(spec, "m", source=cache.source_hash())


def test_a_source_change_misses_the_sweep_and_dataset_caches(tiny_vae, tiny_focus, tmp_path, monkeypatch):
    one_cell(tiny_vae, tiny_focus, tmp_path)
    key = dataset.DatasetConfig(n_frames=10).key()
    calls = counting(monkeypatch)
    monkeypatch.setattr(cache, "_own_source_hash", lambda: "0123456789abcdef")  # as if a file had changed
    one_cell(tiny_vae, tiny_focus, tmp_path)
    assert calls == [1] and len(list(tmp_path.glob("*.json"))) == 2
    assert dataset.DatasetConfig(n_frames=10).key() != key


def test_other_focus_sets_miss_the_sweep_cache(tiny_vae, tiny_focus, tmp_path, monkeypatch):
    a = one_cell(tiny_vae, tiny_focus, tmp_path)
    calls = counting(monkeypatch)
    assert one_cell(tiny_vae, tiny_focus, tmp_path).equals(a) and calls == []  # the same sets hit
    shifted = [f + 0.05 for f in tiny_focus]
    one_cell(tiny_vae, shifted, tmp_path)
    assert calls == [1] and len(list(tmp_path.glob("*.json"))) == 2


def test_a_timing_cell_reaches_the_trial(tiny_vae, tiny_focus, tmp_path):
    spec = sweep.apply(BASE, {"sensor_period_steps": 1, "stale_prop_p": 0.4, "alpha": 0.2}, 5)
    assert (spec.timing.sensor_period_steps, spec.timing.stale_prop_p, spec.params.alpha) == (1, 0.4, 0.2)
    assert spec.timing == dataclasses.replace(BASE.timing, sensor_period_steps=1, stale_prop_p=0.4)
    df = sweep.run_sweep(BASE, {"sensor_period_steps": [1, 2]}, [5], vae=tiny_vae, focus=tiny_focus,
                         cache_dir=tmp_path, progress=False)  # fmt: skip
    timed = [dataclasses.replace(BASE, timing=dataclasses.replace(BASE.timing, sensor_period_steps=n), seed=5)
             for n in (1, 2)]  # fmt: skip
    logs = run_trials(timed, tiny_vae, tiny_focus, progress=False)  # one batch, as in the sweep
    for i, log in enumerate(logs):
        assert df.loc[i, "perception_error"] == sweep.summarize_log(log)["perception_error"]
    assert df.loc[0, "perception_error"] != df.loc[1, "perception_error"]  # the two timings differ


# -- checksummed sweep entries ---------------------------------------------------------------------------------
def _change_a_digit(text: str) -> str:
    entry = json.loads(text)
    entry["data"]["reach_error"] = entry["data"]["reach_error"] + 1e-3  # a plausible number, one digit off
    return json.dumps(entry, sort_keys=True)


DAMAGES = {
    "edited digit": lambda f: f.write_text(_change_a_digit(f.read_text())),
    "empty object": lambda f: f.write_text("{}"),
    "NaN": lambda f: f.write_text("NaN"),
    "invalid UTF-8": lambda f: f.write_bytes(b'{"key": "\xff\xfe"}'),
    "truncated": lambda f: f.write_bytes(f.read_bytes()[:40]),
    "bare row (old format)": lambda f: f.write_text(json.dumps(json.loads(f.read_text())["data"])),
    "missing metric key": lambda f: cache.write_json(
        f, f.stem, {k: v for k, v in json.loads(f.read_text())["data"].items() if k != "opm"}
    ),
}


@pytest.mark.parametrize("damage", list(DAMAGES))
def test_damaged_sweep_entry_is_recomputed_with_a_warning(damage, tiny_vae, tiny_focus, tmp_path, monkeypatch):
    good = one_cell(tiny_vae, tiny_focus, tmp_path)
    (f,) = tmp_path.glob("*.json")
    DAMAGES[damage](f)
    calls = counting(monkeypatch)
    with pytest.warns(UserWarning, match=f"{f.name}.*recomputing"):
        again = one_cell(tiny_vae, tiny_focus, tmp_path)
    assert calls == [1]
    pd.testing.assert_frame_equal(again, good)
    assert cache.read_json(f, f.stem, sweep.REQUIRED) is not None  # rewritten, valid again


def test_an_entry_under_another_cells_name_is_refused(tiny_vae, tiny_focus, tmp_path, monkeypatch):
    one_cell(tiny_vae, tiny_focus, tmp_path, seed=0)
    (a,) = tmp_path.glob("*.json")
    moved = tmp_path / "elsewhere"
    moved.mkdir()
    one_cell(tiny_vae, tiny_focus, moved, seed=1)
    (b,) = moved.glob("*.json")
    shutil.copy(a, moved / b.name)  # seed 0's row where seed 1's belongs
    calls = counting(monkeypatch)
    with pytest.warns(UserWarning, match="another key"):
        one_cell(tiny_vae, tiny_focus, moved, seed=1)
    assert calls == [1]


# -- the dataset cache -----------------------------------------------------------------------------------------
def test_dataset_cache_checks_the_stored_config(tmp_path):
    a, b = dataset.DatasetConfig(n_frames=6, seed=1), dataset.DatasetConfig(n_frames=6, seed=2)
    frames = dataset.collect(a, cache=False, progress=False)
    dataset.save_frames(frames, tmp_path / "f.npz", a)
    assert np.array_equal(dataset.load_frames(tmp_path / "f.npz", a).images, frames.images)
    with pytest.raises(ValueError, match=r"f\.npz is written for another config.*aifpaper collect"):
        dataset.load_frames(tmp_path / "f.npz", b)


def test_dataset_cache_of_another_config_is_rendered_again(tmp_path, monkeypatch):
    monkeypatch.setenv("AIFPAPER_BUILD", str(tmp_path))
    a, b = dataset.DatasetConfig(n_frames=6, seed=1), dataset.DatasetConfig(n_frames=6, seed=2)
    first = dataset.collect(a, progress=False)
    src = tmp_path / "datasets" / f"frames-{a.key()}.npz"
    shutil.copy(src, tmp_path / "datasets" / f"frames-{b.key()}.npz")  # a's frames under b's name
    with pytest.warns(UserWarning, match=f"frames-{b.key()}.npz"):
        got = dataset.collect(b, progress=False)
    assert np.array_equal(got.images, dataset.collect(b, cache=False, progress=False).images)
    assert not np.array_equal(got.images, first.images)


def test_edited_dataset_cache_is_rendered_again(tmp_path, monkeypatch):
    monkeypatch.setenv("AIFPAPER_BUILD", str(tmp_path))
    cfg = dataset.DatasetConfig(n_frames=6, seed=1)
    good = dataset.collect(cfg, progress=False)
    path = tmp_path / "datasets" / f"frames-{cfg.key()}.npz"
    with np.load(path) as z:
        arrays = {k: z[k].copy() for k in z.files}
    arrays["proj"][0, 0, 0] += 1.0  # one label off, the file itself well-formed
    np.savez_compressed(path, **arrays)
    with pytest.warns(UserWarning, match=r"SHA-256 of 'proj'"):
        again = dataset.collect(cfg, progress=False)
    assert np.array_equal(again.proj, good.proj)
    monkeypatch.setattr(dataset, "Worlds", None)  # the rewritten file is trusted again: no rendering
    assert np.array_equal(dataset.collect(cfg, progress=False).proj, good.proj)


def test_collect_checks_space_and_writability_before_rendering(tmp_path, monkeypatch):
    monkeypatch.setattr(dataset, "Worlds", None)  # rendering would fail with a TypeError, not a ValueError
    monkeypatch.setenv("AIFPAPER_BUILD", str(tmp_path))
    Usage = type(shutil.disk_usage(tmp_path))
    monkeypatch.setattr(dataset.shutil, "disk_usage", lambda p: Usage(10**9, 10**9 - 1000, 1000))
    cfg = dataset.DatasetConfig(n_frames=100)
    need = dataset.frame_bytes(100, 2)
    assert need == 100 * (3 * 32 * 32 + 2 * 21 + 8)
    with pytest.raises(ValueError, match=rf"{tmp_path / 'datasets'} has 0\.0 MB free.*needs about 0\.3 MB"):
        dataset.collect(cfg, progress=False)
    (tmp_path / "file").write_text("x")
    monkeypatch.setenv("AIFPAPER_BUILD", str(tmp_path / "file"))
    with pytest.raises(ValueError, match=rf"folder {tmp_path / 'file' / 'datasets'} is not writable"):
        dataset.collect(cfg, progress=False)


def test_interrupted_or_failing_collect_leaves_no_file(tmp_path, monkeypatch):
    monkeypatch.setenv("AIFPAPER_BUILD", str(tmp_path))
    cfg = dataset.DatasetConfig(n_frames=4, seed=3)

    def dies(*a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr(np, "savez_compressed", dies)
    with pytest.raises(KeyboardInterrupt):
        dataset.collect(cfg, progress=False)
    assert list((tmp_path / "datasets").iterdir()) == []
    monkeypatch.undo()
    monkeypatch.setenv("AIFPAPER_BUILD", str(tmp_path))
    monkeypatch.setattr(dataset.Worlds, "render", lambda self: 1 / 0)
    with pytest.raises(ZeroDivisionError):
        dataset.collect(cfg, progress=False)
    assert list((tmp_path / "datasets").iterdir()) == []
