"""Limits before work: run_trials refuses a batch its memory cannot hold before any model loads or world starts,
and the CLI checks sizes and output files first, reporting every failure as one line and exit status 2."""

import dataclasses
import os
import stat
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from aifpaper import cli, trial
from aifpaper.logs import numeric_columns
from aifpaper.trial import presets

ROOT = Path(__file__).resolve().parent.parent
SPEC = presets["focus_moving"]  # 2 balls: 34 numeric log columns
LIMIT = r"over the limit of \d+\.\d GiB"


def _never(what: str):
    def fail(*a, **k):
        pytest.fail(f"{what} ran although the trials could not fit")

    return fail


@pytest.fixture
def no_work(monkeypatch):
    """Any model load or world start fails the test."""
    monkeypatch.setattr(trial.conditions, "load", _never("conditions.load"))
    monkeypatch.setattr(trial, "Worlds", _never("Worlds"))
    monkeypatch.setattr(trial, "run_batch", _never("the runner"))


# -- the estimate and the limit --------------------------------------------------------------------------------
def test_400000_trials_are_refused_at_once(no_work):
    # once: a torch allocator RuntimeError after 76 s
    t0 = time.perf_counter()
    with pytest.raises(MemoryError, match=rf"^run_trials: 400000 trial\(s\) of up to 400 steps need about [\d.]+ GiB "
                                          rf"of memory \(logs [\d.]+ GiB\), {LIMIT} "):  # fmt: skip
        trial.run_trials([SPEC] * 400_000)
    assert time.perf_counter() - t0 < 10


def test_a_trial_too_long_is_refused(no_work):
    # once: numpy's _ArrayMemoryError for a 35.8 GiB array, after the model had loaded
    with pytest.raises(MemoryError) as err:
        trial.run_trials([dataclasses.replace(SPEC, length=200_000_000)])
    need = 200_000_000 * (2 * 8 * 34 + 8 + 64) / 2**30
    assert f"need about {need:.1f} GiB" in str(err.value) and "\n" not in str(err.value)


def test_the_estimate_counts_rows_columns_and_pixels():
    n = len(numeric_columns(2))
    assert n == 34
    total, logs = trial.memory_estimate([SPEC] * 3)
    assert logs == 3 * 400 * ((8 * n + 8) + (8 * n + 64))
    base, per_ball = trial.WORK_BYTES_PER_PIXEL
    assert total - logs == 3 * 32 * 32 * (base + per_ball * 2)
    assert trial.memory_estimate([SPEC] * 3, device="meta") == (logs, logs)  # off the CPU only the logs count
    # batches: one per condition, each as long as its longest trial
    mixed = [SPEC, dataclasses.replace(SPEC, length=10, condition="ideal")]
    assert trial.memory_estimate(mixed)[1] == (400 + 10) * ((8 * n + 8) + (8 * n + 64))
    assert trial.memory_estimate(mixed, vae=object())[1] == 2 * 400 * ((8 * n + 8) + (8 * n + 64))


def test_the_estimate_covers_what_the_logs_take(tiny_vae, tiny_focus):
    specs = [dataclasses.replace(SPEC, length=40, seed=s) for s in range(2)]
    logs = trial.run_trials(specs, tiny_vae, tiny_focus, progress=False)
    runner = 2 * 40 * (8 * 34 + 8)  # the float64 rows and the mode names of run_batch
    frames = sum(int(log.memory_usage(deep=True).sum()) for log in logs)
    assert trial.memory_estimate(specs, tiny_vae)[1] >= runner + frames


def test_at_the_limit_runs_and_one_byte_below_is_refused(tiny_vae, tiny_focus, monkeypatch):
    specs = [dataclasses.replace(SPEC, length=3)]
    need, _ = trial.memory_estimate(specs, tiny_vae)
    monkeypatch.setattr(trial, "memory_limit", lambda: need)
    assert len(trial.run_trials(specs, tiny_vae, tiny_focus, progress=False)[0]) == 3
    monkeypatch.setattr(trial, "memory_limit", lambda: need - 1)
    with pytest.raises(MemoryError, match=LIMIT):
        trial.run_trials(specs, tiny_vae, tiny_focus, progress=False)


@pytest.mark.parametrize(
    "meminfo, expect",
    [("MemTotal: 8000000 kB\nMemAvailable: 1024 kB\n", 2**20),
     ("MemAvailable: 999999999999 kB\n", trial.MEMORY_CAP)],
)  # fmt: skip
def test_the_limit_is_the_smaller_of_the_cap_and_the_available_memory(meminfo, expect, tmp_path, monkeypatch):
    (tmp_path / "meminfo").write_text(meminfo)
    monkeypatch.setattr(trial, "MEMINFO", str(tmp_path / "meminfo"))
    assert trial.memory_limit() == expect


def test_the_limit_falls_back_to_sysconf_then_to_the_cap(tmp_path, monkeypatch):
    monkeypatch.setattr(trial, "MEMINFO", str(tmp_path / "missing"))
    pages = {"SC_AVPHYS_PAGES": 1000, "SC_PAGE_SIZE": 4096}
    monkeypatch.setattr(os, "sysconf", lambda name: pages[name])
    assert trial.memory_limit() == 4096 * 1000
    (tmp_path / "missing").write_text("MemTotal: 8000000 kB\n")  # no MemAvailable line: sysconf too
    assert trial.memory_limit() == 4096 * 1000
    pages["SC_AVPHYS_PAGES"] = -1  # unknown: the cap
    assert trial.memory_limit() == trial.MEMORY_CAP

    def missing(name):
        raise ValueError(f"unrecognized configuration name {name}")

    monkeypatch.setattr(os, "sysconf", missing)
    assert trial.memory_limit() == trial.MEMORY_CAP
    assert 0 < trial.MEMORY_CAP == 64 * 2**30


# -- the CLI: one line, exit status 2 ----------------------------------------------------------------------------
def one_line(capsys) -> str:
    err = capsys.readouterr().err
    assert err.startswith("aifpaper: error: ") and err.count("\n") == 1 and "Traceback" not in err, err
    return err


def test_cli_too_long_is_one_line_before_the_model_loads(capsys, monkeypatch):
    monkeypatch.setattr(cli, "_model", _never("the model load"))
    assert cli.main(["trial", "focus_moving", "--length", "200000000"]) == 2
    assert "need about 114.7 GiB" in one_line(capsys)


def test_cli_too_long_as_a_command():
    # the report: exit status 1 and a 23-line traceback
    exe = Path(sys.executable).with_name("aifpaper")
    if not exe.exists():
        pytest.skip("no aifpaper console script beside this python")
    run = subprocess.run([str(exe), "trial", "focus_moving", "--length", "200000000"], capture_output=True,
                         text=True, timeout=120, cwd=ROOT)  # fmt: skip
    assert run.returncode == 2 and run.stdout == ""
    assert run.stderr.count("\n") == 1 and run.stderr.startswith("aifpaper: error: run_trials: 1 trial(s) of up to")


@pytest.mark.parametrize(
    "error, message",
    [(MemoryError("Unable to allocate 35.8 GiB for an array with shape (1, 200000000, 34) and data type float64"),
      "Unable to allocate 35.8 GiB for an array with shape (1, 200000000, 34) and data type float64"),
     (MemoryError(), "out of memory"),
     (RuntimeError("[enforce fail at alloc_cpu.cpp:117] data. DefaultCPUAllocator: can't allocate memory: you tried "
                   "to allocate 38400000000 bytes.\nError code 12 (Cannot allocate memory)"),
      "[enforce fail at alloc_cpu.cpp:117] data. DefaultCPUAllocator: can't allocate memory: you tried to allocate "
      "38400000000 bytes. Error code 12 (Cannot allocate memory)"),
     (OSError(28, "No space left on device", "build/x.csv"), "build/x.csv: No space left on device")],
)  # fmt: skip
def test_cli_memory_and_os_errors_are_one_line(error, message, capsys, monkeypatch):
    def fail(*a, **k):
        raise error

    monkeypatch.setattr(trial, "run_trials", fail)
    assert cli.main(["trial", "focus_moving", "--length", "2"]) == 2
    assert one_line(capsys) == f"aifpaper: error: {message}\n"


def test_cli_other_runtime_errors_still_raise(monkeypatch):
    def fail(*a, **k):
        raise RuntimeError("a bug")

    monkeypatch.setattr(trial, "run_trials", fail)
    with pytest.raises(RuntimeError, match="a bug"):
        cli.main(["trial", "focus_moving", "--length", "2"])


def test_cli_a_failed_write_names_the_file(tmp_path, capsys, monkeypatch):
    from aifpaper.plumbing import atomic

    def full(path, writer):
        raise OSError(28, "No space left on device")  # as a write() on a full disk: no file name

    monkeypatch.setattr(atomic, "write", full)
    out = tmp_path / "log.csv"
    assert cli.main(["trial", "focus_moving", "--length", "2", "--out", str(out)]) == 2
    assert one_line(capsys) == f"aifpaper: error: {out}: No space left on device\n"


# -- output files: checked before the work -------------------------------------------------------------------
FULL = "cannot be written: No space left on device (valid: a file in an existing folder that accepts new files)"


@pytest.mark.skipif(not Path("/dev/full").exists(), reason="no /dev/full")
@pytest.mark.parametrize("argv", [["bench", "--json", "/dev/full"], ["bench", "--quick", "--json", "/dev/full"],
                                  ["trial", "focus_moving", "--out", "/dev/full"]])  # fmt: skip
def test_dev_full_fails_in_under_a_second(argv, capsys, monkeypatch):
    # once: `bench --json /dev/full` ran the whole benchmark, then failed writing
    from aifpaper import bench

    monkeypatch.setattr(bench, "run", _never("the benchmark"))
    monkeypatch.setattr(trial, "run_trials", _never("the trial"))
    t0 = time.perf_counter()
    assert cli.main(argv) == 2
    assert time.perf_counter() - t0 < 1.0
    flag = " ".join(a for a in argv if a.startswith("--") and a != "--quick")
    assert one_line(capsys) == f"aifpaper: error: {argv[0]} {flag} = '/dev/full' {FULL}\n"


def test_dev_null_and_a_waiting_pipe_are_accepted(tmp_path):
    assert cli._check_writable("bench --json", os.devnull) == Path(os.devnull)
    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)
    t0 = time.perf_counter()
    assert cli._check_writable("trial --out", str(fifo)) == fifo  # no reader: not opened, so it never blocks
    assert time.perf_counter() - t0 < 1.0 and stat.S_ISFIFO(os.stat(fifo).st_mode)


def _denied(monkeypatch, denied: Path):
    """os.access says no to `denied` (tests run as root, for whom os.access says yes to every write)."""
    real = os.access
    monkeypatch.setattr(os, "access", lambda p, mode, **kw: Path(p) != denied and real(p, mode, **kw))


def test_a_read_only_file_is_refused(tmp_path, capsys, monkeypatch):
    out = tmp_path / "log.csv"
    out.write_text("keep\n")
    out.chmod(0o444)
    _denied(monkeypatch, out)
    monkeypatch.setattr(trial, "run_trials", _never("the trial"))
    assert cli.main(["trial", "focus_moving", "--out", str(out)]) == 2
    assert one_line(capsys) == (f"aifpaper: error: trial --out = '{out}' cannot be written: the file exists and is "
                                "read-only (valid: a file in an existing folder that accepts new files)\n")  # fmt: skip
    assert out.read_text() == "keep\n"


def test_a_folder_without_write_permission_is_refused(tmp_path, capsys, monkeypatch):
    folder = tmp_path / "ro"
    folder.mkdir()
    _denied(monkeypatch, folder)
    from aifpaper import bench

    monkeypatch.setattr(bench, "run", _never("the benchmark"))
    assert cli.main(["bench", "--json", str(folder / "b.json")]) == 2
    assert f"the folder {folder} refuses new files (permission denied;" in one_line(capsys)


def test_a_writable_file_is_replaced(tmp_path, capsys):
    out = tmp_path / "log.csv"
    out.write_text("old\n")
    assert cli.main(["trial", "focus_moving", "--length", "2", "--out", str(out)]) == 0
    assert len(pd.read_csv(out)) == 2 and np.isfinite(pd.read_csv(out)["est_u_0"]).all()
    capsys.readouterr()
