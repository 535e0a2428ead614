"""Tests for the mutants of aifpaper.calibration that the other tests let through (docs/mutation.md, The fifth
pass: calibration.py).

Expected values are closed forms of hand-built logs, or follow from a docstring; the original logs are read only
where a function reads nothing else (load, original_statistics). Many calls pass a camera other than the
thesis one, so that a call that drops its `cam` argument gives another answer, and many run with warnings as
errors, so that a dropped `np.errstate` or guard shows.
"""

import math
import statistics

import numpy as np
import pandas as pd
import pytest
from _logs import make_log

from aifpaper import calibration as cal
from aifpaper import reference
from aifpaper.camera import DEFAULT, CameraConfig

WIDE = CameraConfig(width=96, clip_px=(-10.0, 106.0))
"""A camera 96 px wide, 32 high (centre (48, 16), f = 57.2 px, clipped 10 px beyond the image). A thesis-camera
scene moved SHIFT px to the right is inside it and outside the thesis camera: a call that drops its camera sees
nothing there."""
SHIFT = np.array([32.0, 0.0])
TELE = CameraConfig(fov_rad=0.5)
"""The thesis image (32 x 32, centre (16, 16)) behind a longer lens: f = 62.7 px instead of 19.1 px, so that a
step of the image turns the camera about a third as much."""
CLIP = CameraConfig(clip_px=(1.0, 30.0))
"""The thesis camera with its projections clipped to [1, 30] px: a ball at u = 1 or 30 is inside and clipped."""
L10 = math.log(10.0) ** 2
"""The largest term of the fit's loss: a ratio 10 times off (RATIO_CLIP)."""


def log_of(*objects) -> pd.DataFrame:
    """A log of objects k = 0, 1, ...: each a (true, est) pair of (T, 2) arrays of (u, v) px."""
    cols = {}
    for k, (true, est) in enumerate(objects):
        true, est = np.asarray(true, dtype=float), np.asarray(est, dtype=float)
        cols |= {f"true_u_{k}": true[:, 0], f"true_v_{k}": true[:, 1], f"est_u_{k}": est[:, 0], f"est_v_{k}": est[:, 1]}
    return pd.DataFrame(cols)


def relaxing(r: float, e0, T: int = 8, at=(16.0, 16.0)) -> tuple[np.ndarray, np.ndarray]:
    """(true, est): a truth fixed at `at` and a belief, e0 px off at row 0, that takes up the fraction r of its
    error at every row."""
    true = np.tile(np.asarray(at, dtype=float), (T, 1))
    est = np.empty_like(true)
    est[0] = true[0] - np.asarray(e0, dtype=float)
    for t in range(T - 1):
        est[t + 1] = est[t] + r * (true[t] - est[t])
    return true, est


def alternating(A: float, T: int = 100, shift=(0.0, 0.0)) -> pd.DataFrame:
    """A red ball fixed at (16, 16) + shift and a belief alternating around it with amplitude A px."""
    true = np.tile(np.array([16.0, 16.0]) + shift, (T, 1))
    return make_log(true, true + A * (-1.0) ** np.arange(T)[:, None])


def held(step, T: int = 20, start=(6.0, 6.0)) -> np.ndarray:
    """A truth that moves by `step` (px) at the refresh rows 1, 3, 5, ... and is held in between."""
    true = np.tile(np.asarray(start, dtype=float), (T, 1))
    for t in range(1, T, 2):
        true[t:] += step
    return true


def scene(red_u, blue_u, v: float = 16.0) -> pd.DataFrame:
    """A static scene seen by a camera that turns about its vertical axis: both balls on the row v (pitch 0 for
    a camera whose centre row is v), at the columns red_u and blue_u (px, one per row or one for all rows)."""
    T = max(np.size(red_u), np.size(blue_u))
    red = np.stack([np.broadcast_to(np.asarray(red_u, dtype=float), (T,)), np.full(T, v)], axis=1)
    blue = np.stack([np.broadcast_to(np.asarray(blue_u, dtype=float), (T,)), np.full(T, v)], axis=1)
    return make_log(red, true1=blue)


def yaw(u: float, cam: CameraConfig = DEFAULT) -> float:
    """The yaw that would centre a ball at column u (camera.pixels_to_angles), deg."""
    return math.degrees(math.atan2(-(u - cam.c[0]), cam.f))


# -----------------------------------------------------------------------------
# load


def test_load_keeps_a_whole_log_and_marks_its_first_row():
    name = cal.BASELINES[0]
    raw, log = reference.load(name), cal.load(name)
    assert log.attrs["first_row"] == 0
    assert list(log.columns) == list(raw.columns) and len(log) == len(raw)
    assert log.equals(raw)
    change, whole = cal.load("ex6-mean_vs_closest/change_50"), reference.load("ex6-mean_vs_closest/change_50")
    assert change.attrs["first_row"] == 93 and len(change) == len(whole) - 93
    assert list(change.columns) == list(whole.columns) and list(change.index) == list(range(len(change)))


# -----------------------------------------------------------------------------
# relaxation_rate


def test_relaxation_rate_defaults_to_red():
    log = make_log(*relaxing(0.5, (6.0, 3.0)), *relaxing(0.25, (-4.0, 6.0), at=(20.0, 16.0)))
    assert cal.relaxation_rate(log) == pytest.approx(0.5, abs=1e-12)
    assert cal.relaxation_rate(log, 1) == pytest.approx(0.25, abs=1e-12)


def test_relaxation_rate_uses_the_camera_given():
    true, est = relaxing(0.5, (6.0, 3.0))
    log = make_log(true + SHIFT, est + SHIFT)
    assert cal.relaxation_rate(log, 0, WIDE) == pytest.approx(0.5, abs=1e-12)
    assert math.isnan(cal.relaxation_rate(log, 0))  # outside the thesis camera


def test_relaxation_rate_needs_three_samples():
    """One step is two samples (u and v): NaN, though the error has a spread."""
    log = make_log(*relaxing(0.5, (6.0, 3.0), T=2))
    assert math.isnan(cal.relaxation_rate(log, 0))


def test_relaxation_rate_with_an_error_spread_of_one():
    # errors (1, 1.5), then (0.5, 0.75): their spread is exactly 1 px
    log = make_log(*relaxing(0.5, (1.0, 1.5), T=3))
    assert cal.relaxation_rate(log, 0) == 0.5


@pytest.mark.filterwarnings("error")
def test_relaxation_rate_of_a_constant_error_is_nan_without_a_warning():
    true = np.tile([16.0, 16.0], (10, 1))
    assert math.isnan(cal.relaxation_rate(make_log(true, true - 1.0), 0))


def test_relaxation_rate_takes_out_a_large_constant_drift():
    """The slope has an intercept: est += r (true - est) + c gives r whatever c. With an error near 10^4 px and
    a drift of 10^6 px per step, centring the belief change wrongly (adding its mean) is off by about 10^-5."""
    rng = np.random.default_rng(0)
    r, c, n = 0.25, 1e6, 20
    true = np.tile([16.0, 16.0], (3 * n, 1))
    true[2::3] = [-50.0, 16.0]  # every third row out of view: the steps are independent pairs of rows
    est = np.zeros_like(true)
    for j in range(n):
        x = 1e4 + rng.uniform(0.0, 1.0, 2)
        est[3 * j] = true[3 * j] - x
        est[3 * j + 1] = est[3 * j] + r * x + c
    assert cal.relaxation_rate(make_log(true, est), 0) == pytest.approx(r, abs=1e-8)


# -----------------------------------------------------------------------------
# period2


def test_period2_defaults_to_red():
    assert cal.period2(alternating(0.5))["amplitude"] == 0.5


def test_period2_uses_the_camera_given():
    p = cal.period2(alternating(0.5, T=10, shift=SHIFT), 0, WIDE)
    assert p["amplitude"] == 0.5 and p["lag1"] == pytest.approx(-0.9)


def test_period2_leaves_out_the_rows_outside():
    """Two runs of four rows in view, of an alternation of 0.5 px, between rows out of view whose belief is junk:
    amplitude 0.5; lag1: six consecutive pairs of -0.25 over eight squares of 0.25."""
    T = 11
    inside = np.array([0, 1, 1, 1, 1, 0, 1, 1, 1, 1, 0], dtype=bool)
    true = np.tile([16.0, 16.0], (T, 1))
    true[~inside] = [-5.0, 16.0]
    d = 0.5 * (-1.0) ** np.arange(T)
    est = true + np.stack([d, -d], axis=1)
    est[~inside] = true[~inside] + [[7.0, -7.0], [3.0, -3.0], [-2.0, 2.0]]  # junk no symmetry cancels
    p = cal.period2(make_log(true, est), 0)
    assert p["amplitude"] == pytest.approx(0.5, abs=1e-12)
    assert p["lag1"] == pytest.approx(-0.75, abs=1e-12)


@pytest.mark.filterwarnings("error")
def test_period2_of_two_rows_has_no_amplitude_and_warns_nothing():
    p = cal.period2(alternating(0.5, T=2), 0)
    assert math.isnan(p["amplitude"]) and p["lag1"] == pytest.approx(-0.5)


@pytest.mark.filterwarnings("error")
def test_period2_of_a_ball_never_in_view_is_nan_without_a_warning():
    true = np.tile([40.0, 16.0], (5, 1))
    p = cal.period2(make_log(true, true + 1.0), 0)
    assert math.isnan(p["amplitude"]) and math.isnan(p["lag1"])


def test_period2_without_consecutive_rows_in_view_has_no_lag():
    inside = np.array([1, 0, 1, 0, 1], dtype=bool)
    true = np.tile([16.0, 16.0], (5, 1))
    true[~inside] = [-5.0, 16.0]
    est = true + 0.5 * (-1.0) ** np.arange(5)[:, None]
    p = cal.period2(make_log(true, est), 0)
    assert math.isnan(p["amplitude"]) and math.isnan(p["lag1"])


@pytest.mark.filterwarnings("error")
def test_period2_of_a_constant_error_has_no_lag_and_warns_nothing():
    true = np.tile([16.0, 16.0], (6, 1))
    p = cal.period2(make_log(true, true + 0.5), 0)
    assert p["amplitude"] == 0.0 and math.isnan(p["lag1"])


def test_period2_lag_of_a_small_alternation():
    """An alternation of 0.01 px: the sum of squares (10^-3 px^2) is small, not zero."""
    assert cal.period2(alternating(0.01, T=10), 0)["lag1"] == pytest.approx(-0.9)


# -----------------------------------------------------------------------------
# refresh_rows and camera_motion


def test_refresh_rows_of_a_log_with_a_missing_value():
    """A log in pandas' nullable dtype with one missing position (blue's u at row 2): red's move at row 4 is a
    refresh, and row 1, at which nothing moved, is not."""
    red = np.tile([10.0, 16.0], (6, 1))
    red[4:] = [12.0, 16.0]
    log = make_log(red).astype("Float64")
    log.loc[2, "true_u_1"] = pd.NA
    rows = list(cal.refresh_rows(log))
    assert 4 in rows and 1 not in rows and rows[-1] == 4


def test_camera_motion_uses_the_camera_given():
    log = scene([40.0, 44.0, 52.0], -5.0)  # red right of the wide camera's centre (48), blue out of view
    m = cal.camera_motion(log, WIDE)
    assert list(m["row"]) == [1, 2] and list(m["n_balls"]) == [1, 1]
    want = [-(yaw(44.0, WIDE) - yaw(40.0, WIDE)), -(yaw(52.0, WIDE) - yaw(44.0, WIDE))]
    np.testing.assert_allclose(m["d_yaw"], want, rtol=1e-12)
    np.testing.assert_allclose(m["d_pitch"], 0.0, atol=1e-12)
    np.testing.assert_allclose(m["rotation_deg"], np.abs(want), rtol=1e-12)


@pytest.mark.filterwarnings("error")
def test_camera_motion_does_not_measure_balls_outside_the_image():
    """Both balls outside the image, though inside the clip (-10, 42): no ball to measure, NaN angles, and no
    warning for the division by no balls."""
    m = cal.camera_motion(scene([34.0, 36.0, 38.0], [-5.0, -4.0, -3.0]))
    assert list(m["row"]) == [1, 2] and list(m["n_balls"]) == [0, 0]
    assert m[["d_pitch", "d_yaw", "rotation_deg"]].isna().all().all()


def test_camera_motion_does_not_measure_clipped_balls():
    """Blue sits on the lower clip (u = 1) and green on the upper one (u = 30), both inside the image: only red,
    which moves, is measured."""
    T = 3
    red = np.array([[10.0, 16.0], [12.0, 16.0], [14.0, 16.0]])
    blue, green = np.tile([1.0, 10.0], (T, 1)), np.tile([30.0, 20.0], (T, 1))
    m = cal.camera_motion(log_of((red, red), (blue, blue), (green, green)), CLIP)
    assert list(m["n_balls"]) == [1, 1]
    want = [-(yaw(12.0) - yaw(10.0)), -(yaw(14.0) - yaw(12.0))]
    np.testing.assert_allclose(m["d_yaw"], want, rtol=1e-12)


def test_camera_motion_measures_a_ball_from_the_refresh_after_it_enters():
    """Red enters the image at row 1: only blue (still) is measured there, both at row 2."""
    m = cal.camera_motion(scene([-3.0, 2.0, 4.0], 20.0))
    assert list(m["n_balls"]) == [1, 2]
    assert m["d_yaw"].iloc[0] == 0.0
    assert m["d_yaw"].iloc[1] == pytest.approx(-(yaw(4.0) - yaw(2.0)) / 2, rel=1e-12)


# -----------------------------------------------------------------------------
# stall_fraction


def test_stall_fraction_defaults_to_red_and_uses_the_camera_given():
    """Red steps toward the centre by 2 px, except two steps of 0.5 px; blue is out of view. Through the long
    lens a 2 px step turns the camera by about 1.8 deg and a 0.5 px step by about 0.46 deg, so at moving_deg
    1.0 the saccade runs from row 1 to row 7 (u = 15, within 1.5 px of the centre) with 2 stalls. (Through the
    thesis lens a 0.5 px step there turns it by more than 1.2 deg.)"""
    log = scene([4.0, 6.0, 8.0, 8.5, 10.5, 12.5, 13.0, 15.0], -5.0)
    s = cal.stall_fraction(log, moving_deg=1.0, cam=TELE)
    assert s == {"n_refreshes": 7, "n_stalls": 2, "fraction": 2 / 7, "start": 1, "reach": 7}


def test_stall_fraction_skips_a_refresh_with_no_ball_to_measure():
    """The camera turns so that blue leaves the image on the right while red enters on the left: at row 3 blue
    has just left and red has just come in, so no ball is in view at both rows 2 and 3. The saccade (from row 1,
    measured on blue) reaches red at row 11 and has 10 refreshes with a ball, none of them a stall."""
    t = np.arange(12)
    log = scene(-6.0 + 2 * t, np.minimum(26.0 + 2 * t, 42.0))
    assert cal.camera_motion(log).set_index("row").loc[3, "n_balls"] == 0
    s = cal.stall_fraction(log, 0)
    assert s == {"n_refreshes": 10, "n_stalls": 0, "fraction": 0.0, "start": 1, "reach": 11}


def test_stall_fraction_starts_at_a_rotation_of_exactly_moving_deg():
    """At row 1 only blue, out of view, moves: red, still, measures a rotation of exactly 0, which is >= 0."""
    log = scene([8.0, 8.0, 12.0, 16.0], [-5.0, -4.0, -4.0, -4.0])
    s = cal.stall_fraction(log, 0, moving_deg=0.0)
    assert (s["start"], s["reach"], s["n_refreshes"], s["n_stalls"]) == (1, 3, 3, 0)


def test_stall_fraction_of_a_saccade_that_reaches_in_one_refresh():
    s = cal.stall_fraction(scene([4.0, 16.0, 16.0], -5.0), 0)
    assert s == {"n_refreshes": 1, "n_stalls": 0, "fraction": 0.0, "start": 1, "reach": 1}


def test_stall_fraction_without_a_saccade_counts_nothing():
    s = cal.stall_fraction(scene(4.0, [-5.0, -4.0, -3.0]), 0)
    assert set(s) == {"n_refreshes", "n_stalls", "fraction", "start", "reach"}
    assert (s["n_refreshes"], s["n_stalls"], s["start"], s["reach"]) == (0, 0, None, None)
    assert math.isnan(s["fraction"])


def test_stall_fraction_reaches_the_centre_of_the_camera_given():
    """A 64 x 64 camera: red moves along the centre row v = 32 to the image centre (32, 32) at row 4 (the reach
    row is measured from cam.c, not from the thesis camera's (16, 16))."""
    big = CameraConfig(width=64, height=64)
    s = cal.stall_fraction(scene([24.0, 26.0, 28.0, 30.0, 32.0], -5.0, v=32.0), 0, cam=big)
    assert (s["start"], s["reach"]) == (1, 4)


# -----------------------------------------------------------------------------
# log_stall_fractions and session_stall_fractions


def test_log_stall_fractions_passes_moving_deg_and_names_its_columns(monkeypatch):
    """Red steps by 2 px toward the centre, once by 0.2 px (row 3: about 0.51 deg, a stall at moving_deg 1 but
    not at 0.4), and reaches it at row 7. The ex1 blue log is the same with blue; the third log never moves."""
    steps = [4.0, 6.0, 8.0, 8.2, 10.2, 12.2, 14.2, 15.0]
    logs = {
        "ex8-precisions/alpha/alpha0.5": scene(steps, -5.0),
        "ex1-focus_on_static/ex1_blue-in": scene(-5.0, steps),
        "ex2-attn_change_static/still": scene(4.0, 20.0),
    }
    monkeypatch.setattr(cal, "sessions", lambda: {"ex8-alpha": list(logs)[:1], "ex1": list(logs)[1:]})
    monkeypatch.setattr(cal, "load", logs.__getitem__)
    df = cal.log_stall_fractions(moving_deg=1.0)
    columns = {"session", "name", "k", "start", "reach", "n_refreshes", "n_stalls", "fraction"}
    assert set(df.columns) == columns and len(df.columns) == len(columns)
    assert list(df["session"]) == ["ex8-alpha", "ex1", "ex1"] and list(df["name"]) == list(logs)
    assert list(df["k"]) == [0, 1, 0]
    assert df["start"].tolist()[:2] == [1.0, 1.0] and df["reach"].tolist()[:2] == [7.0, 7.0]
    assert df["start"].dtype == df["reach"].dtype == np.float64 and df[["start", "reach"]].iloc[2].isna().all()
    assert list(df["n_refreshes"]) == [7, 7, 0] and list(df["n_stalls"]) == [1, 1, 0]


@pytest.mark.filterwarnings("error")
def test_session_stall_fractions_pools_the_logs_of_a_session(monkeypatch):
    """Sessions in the order of the table; a session of unreached logs has NaN fraction and mean reach time,
    without a warning. Names are the last part of the log names (two slashes in the ex8 ones)."""
    nan = float("nan")
    per_log = pd.DataFrame(
        [
            ("ex8-pi", "ex8-precisions/pi/pi0.006", 0, 3.0, 20.0, 9, 3, 1 / 3),
            ("ex8-pi", "ex8-precisions/pi/pi0.02", 0, 5.0, 30.0, 13, 1, 1 / 13),
            ("ex8-pi", "ex8-precisions/pi/pi0.1", 0, 4.0, nan, 0, 0, nan),
            ("ex1", "ex1-focus_on_static/ex1_red-in", 0, nan, nan, 0, 0, nan),
        ],
        columns=["session", "name", "k", "start", "reach", "n_refreshes", "n_stalls", "fraction"],
    )
    monkeypatch.setattr(cal, "log_stall_fractions", lambda moving_deg: per_log)
    df = cal.session_stall_fractions()
    assert list(df.columns) == [
        "session", "n_logs", "n_refreshes", "n_stalls", "fraction", "reach_time_mean", "n_unreached", "names",
        "reach_times", "fractions",
    ]  # fmt: skip
    pi, ex1 = df.iloc[0], df.iloc[1]
    assert list(df["session"]) == ["ex8-pi", "ex1"]
    assert (pi["n_logs"], pi["n_refreshes"], pi["n_stalls"], pi["n_unreached"]) == (3, 22, 4, 1)
    assert pi["fraction"] == pytest.approx(4 / 22) and pi["reach_time_mean"] == 25.0
    assert pi["names"] == ["pi0.006", "pi0.02", "pi0.1"] and pi["reach_times"] == [20, 30, None]
    assert pi["fractions"][:2] == [1 / 3, 1 / 13] and math.isnan(pi["fractions"][2])
    assert (ex1["n_logs"], ex1["n_refreshes"], ex1["n_unreached"], ex1["names"]) == (1, 0, 1, ["ex1_red-in"])
    assert math.isnan(ex1["fraction"]) and math.isnan(ex1["reach_time_mean"]) and ex1["reach_times"] == [None]


# -----------------------------------------------------------------------------
# focus_stats


def test_focus_stats_of_float32_sets_is_computed_in_float64():
    """The author's focus sets are float32; their statistics are those of the values, not of float32 sums."""
    rng = np.random.default_rng(1)
    sets = [rng.uniform(-0.6, 0.6, (50, 6)).astype(np.float32) for _ in range(2)]
    df = cal.focus_stats(sets)
    for k, z32 in enumerate(sets):
        z, row = z32.astype(np.float64), df.iloc[k]
        me = 16.0 * (z[:, 2 * k : 2 * k + 2] + 1.0)
        assert row["target_u_mean"] == pytest.approx(me[:, 0].mean(), rel=1e-13)
        assert row["target_v_mean"] == pytest.approx(me[:, 1].mean(), rel=1e-13)
        assert row["r50"] == pytest.approx(np.median(np.hypot(me[:, 0] - 16, me[:, 1] - 16)), rel=1e-13)
        assert row["free1_mean"] == pytest.approx(z[:, 4].mean(), rel=1e-13)
        assert row["free2_sd"] == pytest.approx(z[:, 5].std(), rel=1e-13)


def test_focus_stats_uses_the_camera_given():
    """A 64 x 64 camera: px = 32 (z + 1), radii from (32, 32)."""
    big = CameraConfig(width=64, height=64)
    z0 = np.array([[0.5, -0.5, 0.25, 0.0, 0.1, 0.2], [0.5, -0.5, 0.25, 0.5, 0.3, 0.2]])
    z1 = np.array([[0.0, 0.25, 0.5, 0.5, 0.0, 0.0], [0.5, 0.25, 0.5, 0.5, 0.0, 0.0]])
    df = cal.focus_stats([z0, z1], big)
    red, blue = df.iloc[0], df.iloc[1]
    assert (red["target_u_mean"], red["target_v_mean"]) == (48.0, 16.0)  # 32 * 1.5, 32 * 0.5
    assert red["r10"] == pytest.approx(math.hypot(16.0, 16.0))
    assert (red["other_u_min"], red["other_v_min"], red["other_v_max"]) == (40.0, 32.0, 48.0)
    assert (blue["target_u_mean"], blue["target_v_mean"]) == (48.0, 48.0)
    assert blue["r50"] == pytest.approx(math.hypot(16.0, 16.0))
    assert (blue["other_u_min"], blue["other_u_max"], blue["other_v_min"]) == (32.0, 48.0, 40.0)


# -----------------------------------------------------------------------------
# original_statistics


@pytest.fixture
def original():
    """Function-scoped: mutmut maps a function to the tests that call it, and counts a fixture's calls only for
    the test that sets it up."""
    return cal.original_statistics()


def test_original_statistics_keys(original):
    assert set(original) == {"relaxation_rate", "baseline", "period2", "stall_sessions", "stall_logs", "focus"}
    assert set(original["baseline"]) == {"rates", "mean", "sd"}
    assert len(original["stall_logs"]) == sum(len(v) for v in cal.sessions().values())
    assert [s["session"] for s in original["stall_sessions"]] == list(cal.sessions())


def test_original_statistics_baseline_mean_and_sample_sd(original):
    rates = [original["baseline"]["rates"][n] for n in cal.BASELINES]
    assert original["baseline"]["mean"] == pytest.approx(statistics.mean(rates), rel=1e-12)
    assert original["baseline"]["sd"] == pytest.approx(statistics.stdev(rates), rel=1e-12)


def test_original_statistics_measure_the_target(original):
    """The ex1 blue logs' rates are blue's (their target); the period-2 entry is red's."""
    blue = [n for n in reference.names() if cal.target(n) == 1]
    assert len(blue) == 2
    for n in blue:
        assert original["relaxation_rate"][n] == pytest.approx(cal.relaxation_rate(cal.load(n), 1), rel=1e-12)
    want = cal.period2(cal.load(cal.MOVING_LOG), 0)
    assert original["period2"][cal.MOVING_LOG] == pytest.approx(want, rel=1e-12)


# -----------------------------------------------------------------------------
# the target and the other objects of a log; _mean


def test_relaxation_profiles_take_the_target_from_attrs():
    """Red: error (3, 4), 0.6 px toward the truth: gain 0.12; blue: error (0, -6), 1 px: gain 1/6. attrs say
    that blue is the target of this log, whose name says red."""
    log = make_log(
        [[10.0, 10.0]] * 2, [[7.0, 6.0], [8.0, 6.0]], true1=[[20.0, 16.0]] * 2, est1=[[20.0, 22.0], [20.0, 21.0]]
    )
    log.attrs["target"] = 1
    row = cal.relaxation_profiles({"ex8-precisions/k/k0.06": log}).set_index(["role", "lo"])
    assert row.loc[("target", 5.0), "gain"] == pytest.approx(1 / 6)
    assert row.loc[("other", 5.0), "gain"] == pytest.approx(0.12)


def test_relaxation_profiles_take_the_other_object_from_attrs():
    """Three objects, attrs["other"] = 2: object 1 (gain 0.12) is neither target nor other."""
    still = np.tile([16.0, 16.0], (2, 1))
    one = ([[10.0, 10.0]] * 2, [[7.0, 6.0], [8.0, 6.0]])
    two = ([[20.0, 16.0]] * 2, [[20.0, 22.0], [20.0, 21.0]])
    log = log_of((still, still), one, two)
    log.attrs["other"] = 2
    row = cal.relaxation_profiles({"three": log}).set_index(["role", "lo"])
    assert row.loc[("other", 5.0), "n"] == 1 and row.loc[("other", 5.0), "gain"] == pytest.approx(1 / 6)


@pytest.mark.filterwarnings("error")
def test_mean_of_the_finite_values():
    assert cal._mean([2.0, float("nan"), None, 4.0]) == 3.0
    assert math.isnan(cal._mean([float("nan"), float("inf")])) and math.isnan(cal._mean([]))


# -----------------------------------------------------------------------------
# relaxation_profile


def test_relaxation_profile_uses_the_camera_given():
    true, est = relaxing(0.5, (6.0, 0.0))  # errors 6, 3, 1.5, then four below 1 px
    p = cal.relaxation_profile(make_log(true + SHIFT, est + SHIFT), 0, cam=WIDE).set_index("lo")
    assert list(p["n"]) == [4, 1, 0, 1, 1, 0, 0]
    np.testing.assert_allclose(p.loc[[0.0, 1.0, 3.0, 5.0], "gain"], 0.5, rtol=1e-12)


def test_relaxation_profile_leaves_out_the_step_from_a_row_outside():
    """Row 2 is just outside the image with a belief 3 px off; the steps 1 -> 2 and 2 -> 3 are left out, and
    only the step 0 -> 1 (error 2 px, 1 px toward the truth) counts."""
    true = np.array([[16.0, 16.0], [16.0, 16.0], [33.0, 16.0], [16.0, 16.0]])
    est = np.array([[14.0, 16.0], [15.0, 16.0], [30.0, 16.0], [16.5, 16.0]])
    p = cal.relaxation_profile(make_log(true, est), 0).set_index("lo")
    assert p.loc[2.0, "n"] == 1 and p.loc[2.0, "gain"] == 0.5
    assert p["n"].sum() == 1


@pytest.mark.filterwarnings("error")
def test_relaxation_profile_of_tiny_and_zero_errors_warns_nothing():
    """An error of 1e-200 px (whose square underflows), one of 1 px and one of 0 px, in the bins [1, 5) and
    [5, 20): one row, 1 px toward the truth, in the first bin, none in the second."""
    true = np.tile([1e-200, 16.0], (4, 1))
    est = np.array([[0.0, 16.0], [1.0, 16.0], [1e-200, 16.0], [1e-200, 16.0]])
    p = cal.relaxation_profile(make_log(true, est), 0, bins=(1.0, 5.0, 20.0))
    assert list(p["n"]) == [1, 0] and p["gain"].iloc[0] == 1.0 and math.isnan(p["gain"].iloc[1])


def test_relaxation_profile_has_float_edges_and_integer_counts():
    p = cal.relaxation_profile(make_log(*relaxing(0.5, (6.0, 0.0))), 0, bins=(0, 5, 20))
    assert p["lo"].dtype == p["hi"].dtype == np.float64 and p["n"].dtype == np.int64
    assert list(p["n"]) == [6, 1]


def test_relaxation_profiles_number_their_rows():
    p = cal.relaxation_profiles({"ex8-precisions/k/k0.06": make_log(*relaxing(0.5, (6.0, 0.0)))})
    assert list(p["role"]) == ["target"] * 7 + ["other"] * 7 + ["all"] * 7
    assert list(p.index) == list(range(21))


# -----------------------------------------------------------------------------
# period2_onset


def test_period2_onset_uses_the_camera_given():
    sweep = {0.01: alternating(0.125, shift=SHIFT), 0.02: alternating(0.375, shift=SHIFT)}
    p = cal.period2_onset(sweep, cam=WIDE)
    assert p["amplitude"] == [0.125, 0.375] and p["onset"] == 0.02


def test_period2_onset_is_above_the_threshold_not_at_it():
    sweep = {0.01: alternating(0.25), 0.02: alternating(0.5)}
    assert cal.period2_onset(sweep, threshold_px=0.25)["onset"] == 0.02
    assert math.isnan(cal.period2_onset(sweep, threshold_px=0.5)["onset"])


# -----------------------------------------------------------------------------
# first encodings


def test_first_encoding_of_a_one_row_log_and_of_an_empty_one():
    e = cal.first_encoding(make_log([[19.0, 20.0]], [[20.0, 18.0]]), 0)
    assert (e["du"], e["dv"], e["radius"]) == (1.0, -2.0, 5.0)
    assert cal.first_encoding(make_log(np.zeros((0, 2))), 0) is None


def test_first_encoding_border_is_beyond_8_px():
    assert cal.first_encoding(make_log([[24.0, 16.0]]), 0)["border"] is False  # radius exactly 8
    assert cal.first_encoding(make_log([[24.5, 16.0]]), 0)["border"] is True


def test_first_encodings_use_the_camera_given():
    """Red at (60, 16), blue at (52, 16): 12 and 4 px from the wide camera's centre, outside the thesis one."""
    log = make_log([[60.0, 16.0]] * 2, [[61.0, 17.0]] * 2, true1=[[52.0, 16.0]] * 2)
    e = cal.first_encoding(log, 0, WIDE)
    assert (e["u"], e["du"], e["dv"], e["radius"], e["border"]) == (60.0, 1.0, 1.0, 12.0, True)
    table = cal.first_encodings({"wide": log}, WIDE)
    assert list(table["k"]) == [0, 1] and list(table["radius"]) == [12.0, 4.0]


@pytest.mark.filterwarnings("error")
def test_encoder_error_model_of_no_rows():
    """A log with nothing in view at row 0: no first encodings, NaN for every group, and no warning."""
    table = cal.first_encodings({"gone": make_log([[40.0, 16.0]] * 2, true1=[[-3.0, 16.0]] * 2)})
    assert list(table.columns) == ["name", "k", "u", "v", "du", "dv", "error", "radius", "border"]
    assert len(table) == 0
    m = cal.encoder_error_model(table)
    for group in ("centre", "border", "all"):
        assert m[group]["n"] == 0
        assert all(math.isnan(m[group][c]) for c in ("bias_u", "bias_v", "sd_u", "sd_v", "median", "p90"))


@pytest.mark.filterwarnings("error")
def test_encoder_error_model_of_one_row_has_no_sd():
    one = make_log([[19.0, 20.0]], [[20.0, 18.0]], true1=[[-3.0, 16.0]])  # blue out of view
    m = cal.encoder_error_model(cal.first_encodings({"one": one}))
    assert m["centre"]["n"] == m["all"]["n"] == 1 and m["border"]["n"] == 0
    assert m["all"]["bias_u"] == 1.0 and m["all"]["median"] == pytest.approx(math.sqrt(5))
    assert math.isnan(m["all"]["sd_u"]) and math.isnan(m["all"]["sd_v"])


def test_encoder_error_model_of_pooled_tables():
    """pandas concatenates an empty first_encodings table (object columns) with a full one into object columns."""
    full = make_log([[19.0, 20.0]] * 3, [[20.0, 18.0]] * 3, true1=[[28.0, 16.0]] * 3, est1=[[31.0, 20.0]] * 3)
    gone = make_log([[40.0, 16.0]] * 2, true1=[[-3.0, 16.0]] * 2)
    table = pd.concat([cal.first_encodings({"gone": gone}), cal.first_encodings({"full": full})], ignore_index=True)
    m = cal.encoder_error_model(table)
    assert (m["centre"]["n"], m["border"]["n"]) == (1, 1)
    assert (m["centre"]["bias_u"], m["border"]["bias_u"], m["all"]["bias_v"]) == (1.0, 3.0, 1.0)


def test_encoder_error_model_of_float32_errors_is_computed_in_float64():
    du = np.array([0.1, 0.2, 0.7], dtype=np.float32)
    table = pd.DataFrame({"du": du, "dv": -du, "error": 2 * du, "border": [False] * 3})
    m = cal.encoder_error_model(table)["all"]
    x = du.astype(np.float64)
    assert m["bias_u"] == pytest.approx(statistics.fmean(x), rel=1e-14)
    assert m["sd_v"] == pytest.approx(statistics.stdev(x), rel=1e-14)
    assert m["p90"] == pytest.approx(2 * x[1] + 0.8 * (2 * x[2] - 2 * x[1]), rel=1e-14)


# -----------------------------------------------------------------------------
# saccade_lag, unattended_path, split


def test_saccade_lag_counts_a_step_of_exactly_the_threshold():
    step = DEFAULT.f * math.tan(math.radians(cal.MOVING_DEG))
    assert np.linalg.norm([step, 0.0]) == step
    true = np.array([[0.0, 16.0], [step, 16.0], [step, 16.0]])
    assert cal.saccade_lag(make_log(true, true - [1.0, 0.0]), 0) == -1.0


def test_saccade_lag_uses_the_camera_given():
    true = held([0.5, 0.0]) + SHIFT  # the wide camera's threshold is 57.2 tan(0.4 deg) = 0.40 px
    assert cal.saccade_lag(make_log(true, true + [-1.5, 0.7]), 0, cam=WIDE) == pytest.approx(-1.5)


@pytest.mark.filterwarnings("error")
def test_unattended_path_of_an_empty_log():
    p = cal.unattended_path(make_log(np.zeros((0, 2))), 1)
    assert p["path_px"] == 0.0 and math.isnan(p["drift_px"]) and math.isnan(p["visible_error_px"])


@pytest.mark.filterwarnings("error")
def test_unattended_path_of_a_ball_never_in_view_warns_nothing():
    est = [[10.0, 10.0], [13.0, 14.0]]
    p = cal.unattended_path(make_log(np.tile([16.0, 16.0], (2, 1)), true1=[[40.0, 10.0]] * 2, est1=est), 1)
    assert p["path_px"] == 5.0 and math.isnan(p["visible_error_px"])


def test_unattended_path_uses_the_camera_given():
    true = np.tile([52.0, 16.0], (3, 1))
    p = cal.unattended_path(make_log(true, true + [0.0, 2.0]), 0, WIDE)
    assert p == {"path_px": 0.0, "drift_px": 0.0, "visible_error_px": 2.0}


def test_split_names_every_stray_log():
    with pytest.raises(ValueError, match="CHECK_SET: ex7-a/one, ex9-b/two$"):
        cal.split(["ex8-precisions/k/k0.06", "ex7-a/one", "ex9-b/two"])


# -----------------------------------------------------------------------------
# statistics_vector


def test_statistics_vector_uses_the_camera_given():
    """One log in the wide camera: red (the target) relaxes by 0.5 from 6 px off in u, blue (the other) by 0.25
    from 6 px off in v, both still; then a pi_vis sweep, and a log whose red truth moves with a trailing belief."""
    red, blue = relaxing(0.5, (6.0, 0.0)), relaxing(0.25, (0.0, 6.0), at=(20.0, 16.0))
    log = make_log(red[0] + SHIFT, red[1] + SHIFT, blue[0] + SHIFT, blue[1] + SHIFT)
    sweep = {0.01: alternating(0.125, shift=SHIFT), 0.02: alternating(0.375, shift=SHIFT)}
    v = cal.statistics_vector({"ex8-precisions/k/k0.06": log}, sweep, cam=WIDE)
    assert v["relaxation_rate"] == pytest.approx(0.5, abs=1e-12)
    for b in ("0-1", "1-2", "3-5", "5-8"):
        assert v[f"relax_target_{b}"] == pytest.approx(0.5, abs=1e-12)
    for b in ("1-2", "2-3", "3-5", "5-8"):
        assert v[f"relax_other_{b}"] == pytest.approx(0.25, abs=1e-12)
    assert math.isnan(v["relax_target_2-3"]) and math.isnan(v["relax_other_0-1"])
    # first errors: red (-6, 0), blue (0, -6)
    assert (v["first_error_median_px"], v["first_error_p90_px"]) == (6.0, 6.0)
    assert (v["first_bias_u_px"], v["first_bias_v_px"]) == (-3.0, -3.0)
    assert v["first_sd_u_px"] == pytest.approx(math.sqrt(18)) and v["first_sd_v_px"] == pytest.approx(math.sqrt(18))
    assert math.isnan(v["saccade_lag_px"])  # red's truth does not move
    errors = 6 * 0.75 ** np.arange(8)  # blue's error at rows 0 to 7
    assert v["other_path_px"] == pytest.approx(6 - errors[-1]) and v["other_drift_px"] == pytest.approx(6 - errors[-1])
    assert v["other_visible_error_px"] == pytest.approx(errors.mean())
    assert v["period2_onset_pi"] == 0.02 and v["period2_amplitude_at_0.01"] == 0.125
    true = held([0.5, 0.0]) + SHIFT
    moving = make_log(true, true + [-1.5, 0.0], true1=[[52.0, 16.0]] * len(true))
    assert cal.statistics_vector({"ex8-precisions/k/k0.06": moving}, cam=WIDE)["saccade_lag_px"] == pytest.approx(-1.5)


# -----------------------------------------------------------------------------
# the fit's loss


def test_group_of_each_kind_of_key():
    assert cal._group("relaxation_rate") == cal._group("relax_target_0-1") == "relax_target"
    assert cal._group("relax_other_12-20") == "relax_other"
    assert cal._group("period2_onset_pi") == cal._group("period2_amplitude_at_0.02") == "period2"
    assert cal._group("saccade_lag_px") == "saccade_lag"
    assert cal._group("other_path_px") == "unattended"
    for stray in ("first_error_median_px", "relaxation_rate_2", "saccade_lag_px_2", "relax_target"):
        assert cal._group(stray) is None, stray  # an exact key is no prefix, a prefix no exact key


@pytest.mark.filterwarnings("error")
def test_fit_loss_with_nothing_to_compare():
    """A statistic of no group, one the original could not measure (NaN) and one it measured as 0 give no term."""
    original = {"first_error_median_px": 2.0, "saccade_lag_px": float("nan"), "other_path_px": 0.0}
    ours = {"first_error_median_px": 1.0, "saccade_lag_px": -1.0, "other_path_px": 3.0}
    out = cal.fit_loss(ours, original)
    assert list(out) == ["loss"] and math.isnan(out["loss"])


@pytest.mark.filterwarnings("error")
def test_fit_loss_by_hand_term_by_term():
    """Each group's loss is the mean of its terms log(clip(ours / original, 1/10, 10))^2."""
    nan, l2 = float("nan"), math.log(2.0) ** 2
    original = {
        "first_error_median_px": 4.0,  # of no group: left out, and the statistics after it are not
        "relaxation_rate": 1.0,
        "relax_target_0-1": 0.5,
        "relax_other_1-2": 2.0,
        "relax_other_2-3": 0.5,
        "saccade_lag_px": -2.0,
        "period2_onset_pi": 0.5,
        "period2_amplitude_at_0.01": 0.1,
        "period2_amplitude_at_0.02": 0.4,
        "other_path_px": 100.0,
        "other_drift_px": 10.0,
    }
    ours = {
        "first_error_median_px": 1.0,
        "relaxation_rate": 2.0,  # 2 times
        "relax_target_0-1": 0.25,  # half
        "relax_other_1-2": nan,  # NaN counts as 1/10
        "relax_other_2-3": -0.5,  # the wrong sign: clipped to 1/10
        "saccade_lag_px": -3.0,  # 1.5 times
        "period2_onset_pi": nan,  # no alternation: an onset at pi_vis = 1, 2 times 0.5
        "period2_amplitude_at_0.01": 5.0,  # 50 times: clipped to 10
        "period2_amplitude_at_0.02": 0.1,  # a quarter
        "other_path_px": 100.0,  # right
    }  # other_drift_px missing: counts as NaN
    out = cal.fit_loss(ours, original)
    assert list(out) == ["relax_target", "relax_other", "saccade_lag", "period2", "unattended", "loss"]
    assert out["relax_target"] == pytest.approx(l2, rel=1e-12)
    assert out["relax_other"] == pytest.approx(L10, rel=1e-12)
    assert out["saccade_lag"] == pytest.approx(math.log(1.5) ** 2, rel=1e-12)
    assert out["period2"] == pytest.approx((l2 + L10 + math.log(4.0) ** 2) / 3, rel=1e-12)
    assert out["unattended"] == pytest.approx(L10 / 2, rel=1e-12)
    want = (l2 + L10 + math.log(1.5) ** 2 + (l2 + L10 + math.log(4.0) ** 2) / 3 + L10 / 2) / 5
    assert out["loss"] == pytest.approx(want, rel=1e-12)


def test_fit_loss_of_a_measured_onset():
    """An onset ours measured is taken as it is: 0.125 against 0.5 is a quarter."""
    out = cal.fit_loss({"period2_onset_pi": 0.125}, {"period2_onset_pi": 0.5})
    assert out == {"period2": pytest.approx(math.log(4.0) ** 2), "loss": pytest.approx(math.log(4.0) ** 2)}
