import numpy as np
import pytest

from aifpaper.needs import ConstantNeeds, SinusoidNeeds, SwitchingNeeds


def test_constant():
    assert ConstantNeeds((1, 0))(7).tolist() == [1.0, 0.0]
    with pytest.raises(ValueError, match="values"):
        ConstantNeeds((1.5, 0))


def test_switching_phases():
    n = SwitchingNeeds(k=2, period=100)
    assert [n.attended(s) for s in (1, 100, 101, 200, 201)] == [0, 0, 1, 1, 0]
    assert n(150).tolist() == [0.0, 1.0]


def test_sinusoid_in_unit_interval_and_seeded():
    a = np.stack([SinusoidNeeds(seed=1)(s) for s in range(1, 500)])
    b = np.stack([SinusoidNeeds(seed=1)(s) for s in range(1, 500)])
    assert np.array_equal(a, b)
    assert a.min() >= 0 and a.max() <= 1
    np.testing.assert_allclose(a.sum(1), 1.0, rtol=1e-6)
    # the reward lowers the need of a centred object
    near = SinusoidNeeds(seed=1)(10, proj=np.array([[16.0, 16.0], [40.0, 40.0]]))
    far = SinusoidNeeds(seed=1)(10)
    assert near[0] < far[0]


def test_run_trials_logs_what_the_needs_sensor_gives():
    """The runner's per-step needs: SwitchingNeeds by step alone, SinusoidNeeds from the true projections
    sensed at that step (the log's true_u/true_v columns), both in one batch."""
    import dataclasses

    from aifpaper.trial import presets, run_trials

    base = dataclasses.replace(presets["focus_static_invisible_red"], length=30)
    switching, sinusoid = SwitchingNeeds(period=7), SinusoidNeeds(seed=3)
    logs = run_trials([dataclasses.replace(base, needs=switching), dataclasses.replace(base, needs=sinusoid)],
                      progress=False)  # fmt: skip
    for log, needs in zip(logs, (switching, sinusoid)):
        for _, row in log.iterrows():
            proj = np.array([[row["true_u_0"], row["true_v_0"]], [row["true_u_1"], row["true_v_1"]]])
            expected = needs(int(row["step"]), proj)
            assert np.array_equal(row[["need_0", "need_1"]].to_numpy(dtype=np.float32), expected)
