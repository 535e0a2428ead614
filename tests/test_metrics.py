"""Metrics: the oracle against the author's summaries, and closed-form cases on hand-made logs."""

import math

import numpy as np
import pytest
from _logs import make_log

from aifpaper import metrics, reference

C = 16.0  # image centre, px


def on_circle(radius, angles) -> np.ndarray:
    """(T, 2) points at `radius` px from the centre at the given angles (rad)."""
    angles = np.asarray(angles, dtype=float)
    return np.stack([C + radius * np.cos(angles), C + radius * np.sin(angles)], axis=1)


# -----------------------------------------------------------------------------
# the oracle: the author's .txt summaries of all 62 original logs


def assert_fields_equal(got: list, want: list, tol: float = 1e-9) -> None:
    assert len(got) == len(want) == 12
    for i, (g, w) in enumerate(zip(got, want)):
        if w is None:
            assert g is None, f"field {i}: {g} != None"
        elif math.isinf(w):
            assert g == w, f"field {i}: {g} != {w}"
        else:
            assert g is not None and abs(g - w) <= tol, f"field {i}: {g} != {w}"


@pytest.mark.parametrize("name", reference.names())
def test_oracle_author_summary(name):
    assert_fields_equal(metrics.author_summary(reference.load(name)), reference.author_summary(name))


def test_oracle_covers_all_62_logs():
    assert len(reference.names()) == 62


def test_vector_definition_matches_reference_l2_alternatives():
    keys = {"red_perc_err": "perception_error", "blue_perc_err": "perception_error_other", "opm": "opm"}
    table = reference.table_5_1().dropna(subset=["vector_L2"])
    for (name, metric), value in table.set_index(["name", "metric"])["vector_L2"].items():
        m = metrics.summarize(reference.load(name), definition="vector")
        key = keys[metric]
        assert m[key] == pytest.approx(value, abs=5e-5)


def test_change_50_clean_segment():
    # rows 93-492 of change_50.csv are the intended run; the loader already dropped row 492
    log = reference.load("ex6-mean_vs_closest/change_50").iloc[93:]
    want = reference.mode_ratios().query("run == 'change_50_clean'")["value"].tolist()
    got = metrics.author_summary(log)
    assert got[2] == 371
    assert [np.nan if g is None else g for g in got] == pytest.approx(want, abs=5e-5, nan_ok=True)


# -----------------------------------------------------------------------------
# closed-form cases


def test_reach_linear_approach():
    # red moves along u toward the centre, 0.5 px per row: r(t) = 10 - 0.5 t, t = 0..20
    t = np.arange(21)
    log = make_log(np.stack([C + 10 - 0.5 * t, np.full(21, C)], axis=1))
    m = metrics.summarize(log)
    assert m["reach_time"] == 17  # r(17) = 1.5 exactly: the threshold is inclusive
    assert m["reach_error"] == 0.0
    # r[17:] = 1.5, 1, 0.5, 0: mean 0.75, deviations +-0.75 and +-0.25
    assert m["reach_stability"] == pytest.approx(math.sqrt((2 * 0.75**2 + 2 * 0.25**2) / 4))


def test_reach_radius_parameter():
    t = np.arange(21)
    log = make_log(np.stack([C + 10 - 0.5 * t, np.full(21, C)], axis=1))
    assert metrics.summarize(log, reach_radius_px=4.0)["reach_time"] == 12


def test_never_reached_is_none():
    log = make_log(np.tile([C + 5, C], (10, 1)))
    m = metrics.summarize(log)
    assert m["reach_time"] is None and m["reach_stability"] is None
    assert m["reach_error"] == pytest.approx(5.0)


@pytest.mark.parametrize("definition", ["original", "vector"])
def test_constant_radial_offset(definition):
    # the estimate sits 3 px further out along the same ray: both definitions give 3 px
    true = on_circle(4.0, np.linspace(0, 1, 8))
    est = on_circle(7.0, np.linspace(0, 1, 8))
    m = metrics.summarize(make_log(true, est, true, est), definition=definition)
    assert m["perception_error"] == pytest.approx(3.0)
    assert m["perception_error_other"] == pytest.approx(3.0)
    assert m["perception_stability"] is None  # never within 1 px
    assert m["opm"] == pytest.approx(1 / 3)
    assert m["angle_std_other"] == pytest.approx(0.0, abs=1e-7)


def test_perception_stability_from_first_row_within_radius():
    # radial offset 2, 2, 1, 0.5, 1 px: t0 = 2 (1 <= 1), std of [1, 0.5, 1]
    offsets = np.array([2.0, 2.0, 1.0, 0.5, 1.0])
    true = on_circle(5.0, np.zeros(5))
    est = on_circle(5.0 + offsets, np.zeros(5))
    m = metrics.summarize(make_log(true, est))
    assert m["perception_stability"] == pytest.approx(np.sqrt(((1 / 6) ** 2 * 2 + (1 / 3) ** 2) / 3))
    assert m["perception_error"] == pytest.approx(1.0)


def test_same_circle_other_angle_original_vs_vector():
    # estimate on the same circle (radius 5 px), a quarter turn away: radial error 0, chord 5 sqrt(2)
    true, est = np.tile([C + 5, C], (6, 1)), np.tile([C, C + 5], (6, 1))
    log = make_log(true, est, true, est)
    orig, vec = metrics.summarize(log, definition="original"), metrics.summarize(log, definition="vector")
    chord = 5 * math.sqrt(2)
    assert orig["perception_error"] == 0.0 and orig["perception_stability"] == 0.0
    assert vec["perception_error"] == pytest.approx(chord)
    assert vec["perception_stability"] is None
    assert orig["opm"] == math.inf
    assert vec["opm"] == pytest.approx(1 / chord)
    assert orig["angle_std_other"] == vec["angle_std_other"] == pytest.approx(0.0)
    for key in ("reach_error", "reach_time", "reach_stability"):
        assert orig[key] == vec[key]


def test_opm_infinite_when_an_error_is_exactly_zero():
    true = np.tile([C + 3, C], (4, 1))
    est = true.copy()
    est[1:, 0] += 2.0  # row 0 exact, the rest 2 px off
    m = metrics.summarize(make_log(true, est, true, est))
    assert m["opm"] == math.inf
    assert m["perception_error_other"] == pytest.approx(2.0)


def test_angle_std_alternating_quarter_turns():
    # angle 0, pi/2, 0, pi/2: std pi/4; the estimate radius does not matter
    true = on_circle(4.0, np.zeros(4))
    est = on_circle(6.0, [0, np.pi / 2, 0, np.pi / 2])
    assert metrics.angle(make_log(true, est), 0) == pytest.approx([0, np.pi / 2, 0, np.pi / 2], abs=1e-7)
    m = metrics.summarize(make_log(true, est, true, est))
    assert m["angle_std_other"] == pytest.approx(np.pi / 4, abs=1e-7)


def test_angle_is_unsigned_and_skips_undefined_rows():
    true = on_circle(4.0, np.zeros(3))
    est = np.array([[C, C + 3], [C, C - 3], [C, C]])  # +90 deg, -90 deg, at the centre (undefined)
    a = metrics.angle(make_log(true, est), 0)
    assert a[:2] == pytest.approx([np.pi / 2, np.pi / 2])
    assert np.isnan(a[2])
    assert metrics.summarize(make_log(true, est, true, est))["angle_std_other"] == pytest.approx(0.0)


def test_metric_uses_every_row():
    # the metric does not drop the last row (that is the loader's job)
    true = np.tile([C + 5, C], (5, 1))
    true[-1] = [C + 1, C]
    m = metrics.summarize(make_log(true))
    assert m["reach_error"] == pytest.approx(1.0)
    assert m["reach_time"] == 4


def test_other_none_and_types():
    t = np.arange(21)
    m = metrics.summarize(make_log(np.stack([C + 10 - 0.5 * t, np.full(21, C)], axis=1)), other=None)
    assert list(m) == list(metrics.KEYS)
    assert all(m[k] is None for k in metrics.KEYS[5:])
    assert type(m["reach_time"]) is int
    assert all(type(m[k]) is float for k in ("reach_error", "reach_stability", "perception_error"))


def test_target_and_other_swap():
    true0, true1 = on_circle(1.0, np.zeros(5)), on_circle(9.0, np.zeros(5))
    log = make_log(true0, None, true1, on_circle(11.0, np.zeros(5)))
    assert metrics.summarize(log, target=1, other=0)["perception_error"] == pytest.approx(2.0)
    assert metrics.summarize(log, target=0, other=1)["perception_error_other"] == pytest.approx(2.0)
    assert metrics.summarize(log, target=1, other=0)["reach_time"] is None


def test_author_summary_order():
    true0, true1 = on_circle(1.0, np.zeros(3)), on_circle(9.0, np.zeros(3))
    est1 = on_circle(11.0, np.zeros(3))
    fields = metrics.author_summary(make_log(true0, None, true1, est1))
    assert fields[:4] == [pytest.approx(1.0), pytest.approx(9.0), 0, None]
    assert fields[6:8] == [0.0, pytest.approx(2.0)]
    assert fields[11] == pytest.approx(0.5)


def test_radial_and_time_out_of_view():
    # blue moves outward from r = 10 px, 1 px per row: out of view (r >= 16) at row 6
    t = np.arange(10)
    true1 = np.stack([C + 10 + t, np.full(10, C)], axis=1)
    log = make_log(on_circle(0.0, np.zeros(10)), None, true1)
    assert metrics.radial(log, 1) == pytest.approx(10 + t)
    assert metrics.radial(log, 1, "est") == pytest.approx(10 + t)
    assert metrics.time_out_of_view(log, 1) == 6
    assert metrics.time_out_of_view(log, 0) is None


# -----------------------------------------------------------------------------
# validation


@pytest.fixture
def log():
    return make_log(on_circle(3.0, np.zeros(4)))


def test_unknown_definition(log):
    with pytest.raises(ValueError, match="original, vector"):
        metrics.summarize(log, definition="radial")


def test_target_equals_other(log):
    with pytest.raises(ValueError, match="differ"):
        metrics.summarize(log, target=1, other=1)


def test_missing_columns_named(log):
    with pytest.raises(ValueError, match="est_u_1"):
        metrics.summarize(log.drop(columns=["est_u_1"]))
    with pytest.raises(ValueError, match="true_u_2, true_v_2"):
        metrics.summarize(log, target=2, other=None)


def test_empty_log(log):
    with pytest.raises(ValueError, match="empty"):
        metrics.summarize(log.iloc[:0])


# -----------------------------------------------------------------------------
# many logs


def test_summarize_many_and_mean_sd_table():
    logs = []
    for i, (name, offset) in enumerate([("a", 1.0), ("a", 3.0), ("b", 2.0)]):
        true = on_circle(4.0, np.zeros(3))
        log = make_log(true, on_circle(4.0 + offset, np.zeros(3)))
        log.attrs = {"name": name, "seed": i, "spec": object()}
        logs.append(log)
    df = metrics.summarize_many(logs)
    assert list(df.columns) == ["name", "seed", *metrics.KEYS]
    assert df["perception_error"].tolist() == pytest.approx([1.0, 3.0, 2.0])
    assert df["reach_time"].isna().all()  # never reached -> NaN
    table = metrics.mean_sd_table(df, "name", ["perception_error", "reach_time"])
    assert list(table.columns) == ["name", "perception_error_mean", "perception_error_sd", "reach_time_mean",
                                   "reach_time_sd"]  # fmt: skip
    a = table.set_index("name").loc["a"]
    assert a["perception_error_mean"] == pytest.approx(2.0)
    assert a["perception_error_sd"] == pytest.approx(math.sqrt(2.0))  # sample sd of 1 and 3
    assert np.isnan(a["reach_time_mean"])
    overall = metrics.mean_sd_table(df, None, ["perception_error"])
    assert overall["perception_error_mean"].item() == pytest.approx(2.0)


def test_summarize_many_mapping_labels_and_kwargs():
    log = make_log(on_circle(4.0, np.zeros(3)), on_circle(5.0, np.zeros(3)))
    df = metrics.summarize_many({"x": log, "y": log}, other=None, definition="vector")
    assert df["label"].tolist() == ["x", "y"]
    assert df["opm"].isna().all()
