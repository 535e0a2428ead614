"""The device path of run_trials and run_sweep, exercised on the CPU.

On an accelerator the runner keeps worlds, renderer and agent on the device: the worlds skip none of their
masked operations (no host sync per step), project with torch instead of numpy, and the decoder runs by
autograd (the fused kernel is CPU code). `Worlds(host_shortcuts=False)` and AIFPAPER_FUSED=0 run exactly those
operations here, so the code a GPU runs is tested on every machine.
"""

import dataclasses
import functools

import numpy as np
import pandas as pd
import pytest
import torch

from aifpaper import sweep, trial
from aifpaper.logs import columns
from aifpaper.trial import presets, run_trials, with_seeds
from aifpaper.worlds import Worlds

STEPS = 40
TRUTH = [c for c in columns(2) if c.startswith("true_")]


def _specs():
    moving = dataclasses.replace(presets["shift_moving"], length=STEPS)  # thesis: stale proprioception too
    static = dataclasses.replace(presets["focus_static_invisible_red"], length=STEPS - 5)
    return [*with_seeds(moving, [0, 3]), static]


def test_device_cpu_is_the_default_run():
    a = run_trials(_specs(), progress=False)
    b = run_trials(_specs(), progress=False, device=torch.device("cpu"))
    for x, y in zip(a, b):
        pd.testing.assert_frame_equal(x, y, check_exact=True)


def test_the_accelerator_operations_give_the_cpu_logs(monkeypatch):
    """Without the host shortcuts every log column is bit-identical but the true projections, which torch's
    trig and sums compute within rounding of numpy's (the agent never sees them)."""
    monkeypatch.setenv("AIFPAPER_FUSED", "0")  # both runs: the decoder as on a GPU
    ref = run_trials(_specs(), progress=False)
    monkeypatch.setattr(trial, "Worlds", functools.partial(Worlds, host_shortcuts=False))
    dev = run_trials(_specs(), progress=False, device="cpu")
    for a, b in zip(ref, dev):
        assert len(a) == len(b) and a.attrs["status"] == b.attrs["status"] == "ok"
        rest = [c for c in a.columns if c not in TRUTH]
        pd.testing.assert_frame_equal(a[rest], b[rest], check_exact=True)
        np.testing.assert_allclose(b[TRUTH].to_numpy(), a[TRUTH].to_numpy(), rtol=0, atol=1e-9)


def test_fused_and_autograd_runs_agree_closely(monkeypatch):
    """The fused kernel (CPU) and autograd (any device) differ in the last bits of each VJP; over a short
    trial the agent's beliefs stay within a thousandth of a pixel of each other."""
    ref = run_trials(_specs()[:1], progress=False)[0]
    monkeypatch.setenv("AIFPAPER_FUSED", "0")
    other = run_trials(_specs()[:1], progress=False)[0]
    est = [c for c in ref.columns if c.startswith("est_")]
    assert np.abs(ref[est].to_numpy() - other[est].to_numpy()).max() < 1e-3


def test_worlds_state_lives_on_the_device_and_the_host_path_matches():
    specs = _specs()
    scenes, timings = [s.scene for s in specs], [trial.conditions.resolve(s).timing for s in specs]
    with Worlds(scenes, timings=timings, seeds=[1, 2, 3], renderer="torch") as host, \
         Worlds(scenes, timings=timings, seeds=[1, 2, 3], renderer="torch", host_shortcuts=False) as dev:  # fmt: skip
        g = torch.Generator().manual_seed(0)
        for _ in range(30):
            cmd = 20 * torch.randn(3, 2, generator=g, dtype=torch.float64)
            for w in (host, dev):
                w.command(cmd)
                w.step()
            assert torch.equal(host.orientation(), dev.orientation())
            assert torch.equal(host.sense()[0], dev.sense()[0]) and torch.equal(host.sense()[1], dev.sense()[1])
            assert torch.equal(host.prop_stale, dev.prop_stale)
            torch.testing.assert_close(dev.sensed_projections(), host.sensed_projections(), rtol=0, atol=1e-9)
    assert dev.pos.device.type == dev.pitch.device.type == "cpu"


def test_run_sweep_takes_the_device(tmp_path):
    base = dataclasses.replace(presets["focus_moving"], length=10)
    a = sweep.run_sweep(base, {"alpha": [0.2, 0.6]}, seeds=[0], cache=False, progress=False)
    b = sweep.run_sweep(base, {"alpha": [0.2, 0.6]}, seeds=[0], cache=False, progress=False, device="cpu")
    pd.testing.assert_frame_equal(a, b, check_exact=True)


def test_a_missing_device_is_a_clear_error():
    with pytest.raises(ValueError, match="device = 'cuda:99' cannot be used here .*; valid here: cpu"):
        run_trials(_specs()[:1], progress=False, device="cuda:99")
    with pytest.raises(ValueError, match="device = 'abacus' cannot be used here"):
        sweep.run_sweep(presets["focus_moving"], {"alpha": [0.5]}, seeds=[0], cache=False, progress=False,
                        device="abacus")  # fmt: skip


def test_point_of_view_frames_through_the_device_path(monkeypatch):
    """pov_steps on the device path (notebook 05 passes it): the same frames as the default run, as host
    numpy copies that later steps do not overwrite."""
    spec = _specs()[0]
    ref = run_trials([spec], progress=False, pov_steps=[1, 7, STEPS])[0]
    monkeypatch.setattr(trial, "Worlds", functools.partial(Worlds, host_shortcuts=False))
    dev = run_trials([spec], progress=False, pov_steps=[1, 7, STEPS], device="cpu")[0]
    assert sorted(dev.attrs["pov"]) == [1, 7, STEPS]
    for step, frame in dev.attrs["pov"].items():
        for key in ("image", "prediction", "believed", "intended"):
            got, want = frame[key], ref.attrs["pov"][step][key]
            assert isinstance(got, np.ndarray) and got.flags.owndata and np.array_equal(got, want), (step, key)
        assert (
            frame["attended"] == ref.attrs["pov"][step]["attended"] and frame["mode"] == ref.attrs["pov"][step]["mode"]
        )
    assert not np.array_equal(dev.attrs["pov"][1]["prediction"], dev.attrs["pov"][STEPS]["prediction"])
