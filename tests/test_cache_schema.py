"""Sweep cache entries pass a schema check before they are trusted: a forged entry whose checksum was
recomputed is recomputed like a damaged one when a value is of the wrong type or outside what any trial can
give, and a folder (or other non-file) in an entry's place is handled, never followed out of the cache.

Covers: an intact entry comes back unchanged and is not recomputed; forged values (reach_error = 12345.0,
steps = "sixty", status = "hacked", a numerics field missing, ...) each give one warning naming the file and
the reason, then the cell is recomputed and rewritten; a diverged row passes; the bounds of sweep_row; a
folder in an entry's place is removed with everything in it when it is inside the cache folder, a link to a
folder outside is refused with one line."""

import dataclasses
import json
import math
import os
import re
import warnings

import pandas as pd
import pytest

from aifpaper import camera, metrics, numerics, sweep
from aifpaper.plumbing import cache
from aifpaper.trial import presets

BASE = dataclasses.replace(presets["precision_baseline"], length=30, condition="ideal")
DIVERGES = {"pi_vis": 1e30, "alpha": 0.0}  # test_sweep's diverging cell


def counting(monkeypatch) -> list[int]:
    """Replace sweep.run_batch by one that records how many trials each call runs."""
    calls, real = [], sweep.run_batch
    monkeypatch.setattr(sweep, "run_batch", lambda s, v, f, d, p: calls.append(len(s)) or real(s, v, f, d, p))
    return calls


def one_cell(vae, focus, folder, cell=None) -> pd.DataFrame:
    grid = [cell or {"alpha": 0.3}]
    return sweep.run_sweep(BASE, grid, [0], vae=vae, focus=focus, cache_dir=folder, progress=False)


def forge(f, edit) -> None:
    """Edit the data of the entry `f` and write it back with a recomputed checksum (a deliberate forgery)."""
    data = json.loads(f.read_text())["data"]
    edit(data)
    cache.write_json(f, f.stem, data)


def check_of(steps_max: int = 30):
    return cache.sweep_row(
        sweep.REQUIRED, steps_max, cache.reach_max_px(camera.DEFAULT.clip_px, metrics.CENTER), numerics.FIELDS
    )


@pytest.fixture()
def cached(tiny_vae, tiny_focus, tmp_path):
    """One cell computed and cached: (its frame, its entry's file)."""
    good = one_cell(tiny_vae, tiny_focus, tmp_path)
    (f,) = tmp_path.glob("*.json")
    return good, f


# -- intact entries ----------------------------------------------------------------------------------------------
def test_an_intact_entry_is_returned_unchanged(cached, tiny_vae, tiny_focus, tmp_path, monkeypatch):
    good, f = cached
    stored = json.loads(f.read_text())["data"]
    before = f.read_bytes()
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert cache.read_json(f, f.stem, sweep.REQUIRED, check_of(), root=tmp_path) == stored
        calls = counting(monkeypatch)
        assert one_cell(tiny_vae, tiny_focus, tmp_path).equals(good) and calls == []
    assert f.read_bytes() == before


def test_a_diverged_row_passes_and_a_forged_metric_on_it_does_not(tiny_vae, tiny_focus, tmp_path, monkeypatch):
    good = one_cell(tiny_vae, tiny_focus, tmp_path, DIVERGES)
    (f,) = tmp_path.glob("*.json")
    row = json.loads(f.read_text())["data"]
    assert row["status"] == "diverged" and isinstance(row["error"], str) and row["reach_error"] is None
    calls = counting(monkeypatch)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert one_cell(tiny_vae, tiny_focus, tmp_path, DIVERGES).equals(good) and calls == []
    forge(f, lambda d: d.update(reach_error=1.0))  # plausible on an ok row, not on a diverged one
    with pytest.warns(UserWarning, match=rf"{f.name} is implausible \(reach_error = 1\.0 on a row with no metrics"):
        one_cell(tiny_vae, tiny_focus, tmp_path, DIVERGES)
    assert calls == [1]


# -- forged entries ----------------------------------------------------------------------------------------------
FORGERIES = {
    "reach_error=12345.0": (
        lambda d: d.update(reach_error=12345.0),
        r"reach_error = 12345\.0 is outside \[0, 36\.77\] px",
    ),
    'steps="sixty"': (lambda d: d.update(steps="sixty"), r"steps = 'sixty', not an integer in \[0, 30\]"),
    "status=hacked": (lambda d: d.update(status="hacked"), r"status = 'hacked', not one of 'ok', 'diverged'"),
    "a numerics field missing": (lambda d: d["numerics"].pop("mkl"), r"numerics lacking the fields \['mkl'\]"),
    "numerics missing": (lambda d: d.pop("numerics"), r"missing the fields \['numerics'\]"),
    "numerics not a dict": (lambda d: d.update(numerics="pinned"), r"numerics = 'pinned', not a record"),
    "numerics value not a string": (
        lambda d: d["numerics"].update(torch=2),
        r"numerics with values that are not strings: \['torch'\]",
    ),
    "steps=True": (lambda d: d.update(steps=True), r"steps = True, not an integer"),
    "steps beyond the length": (lambda d: d.update(steps=31), r"steps = 31, not an integer in \[0, 30\]"),
    "negative steps": (lambda d: d.update(steps=-1), r"steps = -1"),
    "a metric as a string": (lambda d: d.update(opm="1.0"), r"opm = '1\.0', not a number"),
    "a metric as a bool": (lambda d: d.update(perception_error=True), r"perception_error = True, not a number"),
    "an infinite distance": (lambda d: d.update(perception_error=math.inf), r"perception_error = inf, not finite"),
    "a NaN distance": (lambda d: d.update(perception_error_vector=math.nan), r"perception_error_vector = nan, not"),
    "a negative distance": (lambda d: d.update(perception_stability=-0.5), r"perception_stability = -0\.5 is nega"),
    "a negative opm": (lambda d: d.update(opm=-1.0), r"opm = -1\.0 is negative"),
    "an angle std above pi": (lambda d: d.update(angle_std_other=4.0), r"angle_std_other = 4\.0 is outside \[0, pi\]"),
    "reach_time past the log": (lambda d: d.update(reach_time=30), r"reach_time = 30, not an integer in \[0, 30\)"),
    "reach_time a float": (lambda d: d.update(reach_time=3.0), r"reach_time = 3\.0, not an integer"),
    "reach_error None": (lambda d: d.update(reach_error=None), r"reach_error = None on a completed trial of 30"),
    "an error on an ok row": (lambda d: d.update(error="boom"), r"error = 'boom' on a row of status 'ok'"),
    "an extra field": (lambda d: d.update(seed=7), r"holding fields no sweep row has: \['seed'\]"),
}


@pytest.mark.parametrize("forgery", list(FORGERIES))
def test_a_forged_rechecksummed_entry_is_recomputed(forgery, cached, tiny_vae, tiny_focus, tmp_path, monkeypatch):
    good, f = cached
    edit, reason = FORGERIES[forgery]
    forge(f, edit)
    calls = counting(monkeypatch)
    with pytest.warns(UserWarning) as record:
        again = one_cell(tiny_vae, tiny_focus, tmp_path)
    messages = [str(w.message) for w in record if "cache entry" in str(w.message)]
    assert len(messages) == 1, messages
    assert re.match(
        rf"cache entry {re.escape(str(f))} is (implausible \()?{reason}.*; removed it, recomputing$", messages[0]
    )
    assert calls == [1]
    pd.testing.assert_frame_equal(again, good)
    assert cache.read_json(f, f.stem, sweep.REQUIRED, check_of()) == json.loads(f.read_text())["data"]  # rewritten


def test_the_bounds_admit_every_value_a_trial_can_give(cached):
    _, f = cached
    row = json.loads(f.read_text())["data"]
    check = check_of()
    reach = cache.reach_max_px(camera.DEFAULT.clip_px, metrics.CENTER)
    assert reach == pytest.approx(math.hypot(26, 26)) and f"{reach:.2f}" == "36.77"
    legit = {
        "opm": math.inf,  # a perception distance of exactly 0
        "reach_error": reach,  # a ball clipped into a corner of the clip square
        "reach_stability": reach / 2,
        "reach_time": 0,
        "reach_time_vector": 29,
        "angle_std_other": math.pi / 2,
        "perception_error": 1e12,  # a belief far out but finite
        "perception_stability": 0,
        "angle_std_other_vector": None,
        "opm_vector": None,  # no other object
    }
    for field, value in legit.items():
        assert check(row | {field: value}) is None, (field, value)
    assert check(row | {"reach_error": reach * (1 + 1e-6)}) is not None
    assert check(row | {"numerics": dict.fromkeys(numerics.FIELDS, "-")}) is None
    wide = cache.reach_max_px((-100.0, 140.0), metrics.CENTER)  # a camera that clips farther out
    assert cache.sweep_row(sweep.REQUIRED, 30, wide, numerics.FIELDS)(row | {"reach_error": 150.0}) is None
    assert check_of(steps_max=29)(row) == "steps = 30, not an integer in [0, 29]"


# -- not a file --------------------------------------------------------------------------------------------------
def test_a_folder_in_an_entrys_place_is_removed_and_recomputed(cached, tiny_vae, tiny_focus, tmp_path, monkeypatch):
    good, f = cached
    f.unlink()
    (f / "inner").mkdir(parents=True)
    (f / "inner" / "x.txt").write_text("x")
    calls = counting(monkeypatch)
    with pytest.warns(UserWarning) as record:
        again = one_cell(tiny_vae, tiny_focus, tmp_path)
    (message,) = [str(w.message) for w in record if "cache entry" in str(w.message)]
    assert message == (
        f"cache entry {f} is a folder, not a file; removed it and everything in it (it is inside the cache folder "
        f"{tmp_path}), recomputing"
    )
    assert calls == [1] and f.is_file()
    pd.testing.assert_frame_equal(again, good)


def test_a_link_to_a_folder_outside_the_cache_is_refused(cached, tiny_vae, tiny_focus, tmp_path):
    _, f = cached
    outside = tmp_path.parent / f"{tmp_path.name}-outside"
    outside.mkdir()
    (outside / "keep.txt").write_text("keep me")
    f.unlink()
    f.symlink_to(outside, target_is_directory=True)
    at, top = re.escape(str(f)), re.escape(str(tmp_path))
    with pytest.raises(ValueError, match=rf"^cache entry {at} is a folder \(a link to .*-outside\) outside the cache "
                                         rf"folder {top}; not removed: move it away and rerun$"):  # fmt: skip
        one_cell(tiny_vae, tiny_focus, tmp_path)
    assert f.is_symlink() and (outside / "keep.txt").read_text() == "keep me"


def test_a_link_to_a_folder_inside_the_cache_loses_only_the_link(cached, tiny_vae, tiny_focus, tmp_path):
    _, f = cached
    inner = tmp_path / "sub"
    inner.mkdir()
    (inner / "keep.txt").write_text("keep me")
    f.unlink()
    f.symlink_to(inner, target_is_directory=True)
    with pytest.warns(UserWarning, match=rf"{f.name} is a link to the folder .*sub; removed the link, recomputing"):
        one_cell(tiny_vae, tiny_focus, tmp_path)
    assert f.is_file() and not f.is_symlink() and (inner / "keep.txt").read_text() == "keep me"


@pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="no FIFOs here")
def test_a_fifo_in_an_entrys_place_is_removed_without_reading_it(cached, tiny_vae, tiny_focus, tmp_path):
    _, f = cached
    f.unlink()
    os.mkfifo(f)
    with pytest.warns(UserWarning, match=rf"{f.name} is not a regular file; removed it, recomputing"):
        one_cell(tiny_vae, tiny_focus, tmp_path)
    assert f.is_file()
