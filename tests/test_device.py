"""The device path of run_trials and run_sweep, exercised on the CPU.

On an accelerator the runner keeps worlds, renderer and agent on the device: the worlds skip none of their
masked operations (no host sync per step), project with torch instead of numpy, and the decoder runs by
autograd (the fused kernel is CPU code), and the trial loop reads nothing back from the device between its
flushes. `run_trials(host_shortcuts=False)` and AIFPAPER_FUSED=0 run exactly those operations here, so the
code a GPU runs is tested on every machine.
"""

import collections
import dataclasses

import numpy as np
import pandas as pd
import pytest
import torch
from torch.utils._python_dispatch import TorchDispatchMode

from aifpaper import numerics, sweep, trial
from aifpaper import renderer as renderers
from aifpaper.agent import AgentParams, DivergenceError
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
    monkeypatch.setattr(numerics, "DECODER", "autograd")  # both runs: the decoder as on a GPU
    ref = run_trials(_specs(), progress=False)
    dev = run_trials(_specs(), progress=False, device="cpu", host_shortcuts=False)
    for a, b in zip(ref, dev):
        assert len(a) == len(b) and a.attrs["status"] == b.attrs["status"] == "ok"
        rest = [c for c in a.columns if c not in TRUTH]
        pd.testing.assert_frame_equal(a[rest], b[rest], check_exact=True)
        np.testing.assert_allclose(b[TRUTH].to_numpy(), a[TRUTH].to_numpy(), rtol=0, atol=1e-9)


def test_fused_and_autograd_runs_agree_closely(monkeypatch):
    """The fused kernel (CPU) and autograd (any device) differ in the last bits of each VJP; over a short
    trial the agent's beliefs stay within a thousandth of a pixel of each other."""
    ref = run_trials(_specs()[:1], progress=False)[0]
    monkeypatch.setattr(numerics, "DECODER", "autograd")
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
    dev = run_trials([spec], progress=False, pov_steps=[1, 7, STEPS], device="cpu", host_shortcuts=False)[0]
    assert sorted(dev.attrs["pov"]) == [1, 7, STEPS]
    for step, frame in dev.attrs["pov"].items():
        for key in ("image", "prediction", "believed", "intended"):
            got, want = frame[key], ref.attrs["pov"][step][key]
            assert isinstance(got, np.ndarray) and got.flags.owndata and np.array_equal(got, want), (step, key)
        assert (
            frame["attended"] == ref.attrs["pov"][step]["attended"] and frame["mode"] == ref.attrs["pov"][step]["mode"]
        )
    assert not np.array_equal(dev.attrs["pov"][1]["prediction"], dev.attrs["pov"][STEPS]["prediction"])


def test_the_sync_free_loop_marks_and_raises_divergence_as_the_cpu_loop(tiny_vae, tiny_focus):
    bad = dataclasses.replace(presets["precision_baseline"], length=150, params=AgentParams(pi_vis=1e30, alpha=0.0))
    good = dataclasses.replace(presets["precision_baseline"], length=150)
    ref = run_trials([good, bad, good], tiny_vae, tiny_focus, progress=False, on_divergence="mark")
    dev = run_trials([good, bad, good], tiny_vae, tiny_focus, progress=False, on_divergence="mark",
                     host_shortcuts=False)  # fmt: skip
    assert [lg.attrs["status"] for lg in dev] == ["ok", "diverged", "ok"]
    for a, b in zip(ref, dev):
        assert len(a) == len(b) and a.attrs["error"] == b.attrs["error"]
        rest = [c for c in a.columns if c not in TRUTH]
        pd.testing.assert_frame_equal(a[rest], b[rest], check_exact=True)
    with pytest.raises(DivergenceError, match="step"):
        run_trials([bad], tiny_vae, tiny_focus, progress=False, host_shortcuts=False)


class _HostVisits(TorchDispatchMode):
    """Counts, per step of the trial loop, the operations that make a device wait for the host: reading a
    value (aten._local_scalar_dense: item, bool, int), nonzero, and copies to host memory (.cpu, .numpy,
    .tolist, counted by wrapping the methods: on the CPU they dispatch nothing)."""

    SYNCS = ("aten._local_scalar_dense.default", "aten.nonzero.default")

    def __init__(self, monkeypatch):
        super().__init__()
        self.step, self.seen = 0, collections.Counter()
        for name in ("cpu", "numpy", "tolist"):
            monkeypatch.setattr(torch.Tensor, name, self._counted(name, getattr(torch.Tensor, name)))

    def _counted(self, name, method):
        def counted(t, *args, **kwargs):
            self.seen[self.step, name] += 1
            return method(t, *args, **kwargs)

        return counted

    def clock(self, label: str) -> None:
        self.step += label == "sense"  # the first part of every step

    def __torch_dispatch__(self, func, types, args=(), kwargs=None):
        if str(func) in self.SYNCS:
            self.seen[self.step, str(func)] += 1
        return func(*args, **(kwargs or {}))


def _blank(pos, pitch, yaw, radius, color, background, cam, out):
    """A renderer without host visits (the torch renderer's hull test still asks nonzero, once per refresh)."""
    img = torch.full((pos.shape[0], 3, cam.height, cam.width), float(background)) if out is None else out
    return img.fill_(float(background))


def test_the_sync_free_loop_visits_the_host_only_at_its_flushes(monkeypatch):
    monkeypatch.setattr(renderers, "TorchRenderer", lambda: _blank)  # what Worlds makes of "torch"
    spec = dataclasses.replace(presets["shift_moving"], length=2 * trial.FLUSH + 12)  # stale proprioception too
    specs = with_seeds(spec, [0, 1, 2])
    vae, focus = trial.conditions.load(spec.condition)
    visits = _HostVisits(monkeypatch)
    with visits:
        trial.run_batch(specs, vae=vae, focus=focus, progress=False, device="cpu", clock=visits.clock,
                        host_shortcuts=False)  # fmt: skip
    steps = {s for s, _ in visits.seen}
    flushes = {trial.FLUSH, 2 * trial.FLUSH, spec.length}
    assert steps <= {0, 1} | flushes, sorted(steps - ({0, 1} | flushes))  # 0: setup, 1: the reset encodes
    assert flushes <= steps  # the counter sees the flushes' copies
    with _HostVisits(monkeypatch) as cpu:  # the CPU's own loop, for contrast: it visits every step
        trial.run_batch(specs[:1], vae=vae, focus=focus, progress=False, clock=cpu.clock)
    assert set(range(2, spec.length + 1)) <= {s for s, _ in cpu.seen}


def test_the_sync_free_loop_renders_only_at_the_steps_a_sensor_refresh_is_due(monkeypatch):
    """Period 2: from 9 steps to 11 one more refresh is due (step 10), so the renderer runs once more, not twice;
    the logs are the CPU loop's (test_the_accelerator_operations_give_the_cpu_logs)."""
    calls = []

    def counting(pos, pitch, yaw, radius, color, background, cam, out):
        calls.append(1)
        return _blank(pos, pitch, yaw, radius, color, background, cam, out)

    monkeypatch.setattr(renderers, "TorchRenderer", lambda: counting)
    spec = presets["shift_moving"]
    assert spec.timing.sensor_period_steps == 2
    vae, focus = trial.conditions.load(spec.condition)
    counts = {}
    for length in (9, 11):
        calls.clear()
        specs = with_seeds(dataclasses.replace(spec, length=length), [0, 1])
        trial.run_batch(specs, vae=vae, focus=focus, progress=False, device="cpu", host_shortcuts=False)
        counts[length] = len(calls)
    assert counts[11] - counts[9] == 1
