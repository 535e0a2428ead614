"""Calibration statistics: closed-form cases on synthetic logs, and oracles on the original data."""

import json
import math

import numpy as np
import pytest
from _logs import make_log

from aifpaper import calibration as cal
from aifpaper import camera, metrics, reference

# -----------------------------------------------------------------------------
# belief dynamics


@pytest.mark.parametrize("r", [0.05, 0.3])
def test_relaxation_rate_is_exact_and_skips_rows_outside(r):
    rng = np.random.default_rng(0)
    T = 300
    true = rng.uniform(2, 30, (T, 2))
    true[100:120] = [40.0, 16.0]  # out of view: these rows' belief changes are junk and must be ignored
    inside = np.all((true >= 0) & (true < 32), axis=1)
    est = np.empty_like(true)
    est[0] = [16.0, 16.0]
    for t in range(T - 1):
        ok = inside[t] and inside[t + 1]
        est[t + 1] = est[t] + r * (true[t] - est[t]) if ok else rng.uniform(-50, 50, 2)
    assert cal.relaxation_rate(make_log(true, est), 0) == pytest.approx(r, abs=1e-12)


def test_relaxation_rate_of_other_object_and_degenerate():
    T = 50
    true1 = np.tile([10.0, 20.0], (T, 1))
    est1 = np.empty_like(true1)
    est1[0] = [25.0, 5.0]
    for t in range(T - 1):
        est1[t + 1] = est1[t] + 0.2 * (true1[t] - est1[t])
    log = make_log(np.tile([16.0, 16.0], (T, 1)), true1=true1, est1=est1)
    assert cal.relaxation_rate(log, 1) == pytest.approx(0.2, abs=1e-12)
    assert math.isnan(cal.relaxation_rate(log, 0))  # no error at all: the slope is undefined


def test_period2_pure_alternation():
    T, A = 400, 0.7
    t = np.arange(T)
    true = np.stack([12 + 0.01 * t, 18 - 0.005 * t], axis=1)  # a slow straight drift of the truth
    sign = (-1.0) ** t
    est = true + np.stack([0.3 + A * sign, -0.2 - A * sign], axis=1)  # offset + alternation, opposite phases
    p = cal.period2(make_log(true, est), 0)
    assert p["amplitude"] == pytest.approx(A, abs=1e-12)
    assert p["lag1"] == pytest.approx(-(T - 1) / T, abs=1e-9)


def test_period2_straight_line_and_smooth_lag():
    t = np.arange(400)
    true = np.stack([16 + 8 * np.sin(2 * np.pi * t / 200), 16 + 6 * np.cos(2 * np.pi * t / 150)], axis=1)
    line = make_log(true, true + np.stack([0.01 * t - 2, -0.004 * t + 1], axis=1))
    assert cal.period2(line, 0)["amplitude"] == pytest.approx(0.0, abs=1e-12)
    est = np.empty_like(true)
    est[0] = true[0]
    for i in range(len(t) - 1):  # a lagging first-order follower
        est[i + 1] = est[i] + 0.1 * (true[i] - est[i])
    p = cal.period2(make_log(true, est), 0)
    assert p["lag1"] > 0.9
    assert p["amplitude"] < 0.05


# -----------------------------------------------------------------------------
# camera motion in a synthetic static scene


def saccade(axis: str, stalls: set[int], n_before: int = 3, n_saccade: int = 50):
    """A static scene seen by a camera that turns about one axis: the log, the true per-refresh steps.

    Refreshes at odd rows; n_before slow refreshes (0.1 deg), then 0.8 deg per refresh except 0.05 deg at the
    saccade refresh indices in stalls, then rest. The balls lie on the plane of the rotation through the camera,
    where the angles are exact: red is centred at the end.
    """
    steps = [0.1] * n_before + [0.05 if i in stalls else 0.8 for i in range(n_saccade)]
    if axis == "yaw":
        balls = np.array([[4.0, 2.5, 1.0], [4.0, -2.5, 1.0]])  # the ex8 layout: red 32 deg to the left
    else:
        balls = np.array([[4.0, 0.0, -1.5], [4.0, 0.0, 1.6]])  # red 32 deg below
    angle = np.concatenate([[0.0], np.cumsum(steps)])  # camera angle after refresh j
    T = 2 * len(steps) + 20
    j = np.minimum((np.arange(T) + 1) // 2, len(steps))  # refresh index in force at each row
    uv = []
    for a in angle[j]:
        pitch, yaw = (0.0, a) if axis == "yaw" else (a, 0.0)
        uv.append(camera.project(balls, pitch, yaw))
    uv = np.array(uv)  # (T, 2 balls, 2)
    return make_log(uv[:, 0], true1=uv[:, 1]), np.array(steps)


@pytest.mark.parametrize("axis", ["yaw", "pitch"])
def test_camera_motion_recovers_rotations(axis):
    log, steps = saccade(axis, stalls={5, 12, 20})
    m = cal.camera_motion(log)
    assert list(m["row"]) == [2 * i + 1 for i in range(len(steps))]
    along, across = ("d_yaw", "d_pitch") if axis == "yaw" else ("d_pitch", "d_yaw")
    np.testing.assert_allclose(m[along], steps, atol=1e-3)
    np.testing.assert_allclose(m[across], 0.0, atol=1e-9)
    np.testing.assert_allclose(m["rotation_deg"], steps, atol=1e-3)
    assert set(m["n_balls"]) <= {1, 2} and m["n_balls"].iloc[0] == 2


@pytest.mark.parametrize("axis", ["yaw", "pitch"])
def test_stall_fraction_counts_stale_refreshes(axis):
    log, steps = saccade(axis, stalls={5, 12, 20})
    reach = metrics.steps_to_reach(log, 0)
    r = np.hypot(log["true_u_0"] - 16, log["true_v_0"] - 16)
    assert reach == int(np.flatnonzero(r <= 1.5)[0])
    s = cal.stall_fraction(log, 0)
    start = 2 * 3 + 1  # the first 0.8 deg refresh
    n = (reach - start) // 2 + 1  # refreshes start, start + 2, ..., reach (odd rows)
    assert (s["start"], s["reach"], s["n_refreshes"], s["n_stalls"]) == (start, reach, n, 3)
    assert s["fraction"] == pytest.approx(3 / n)


def test_stall_fraction_without_saccade_is_nan():
    log, _ = saccade("yaw", stalls=set(), n_saccade=0)  # only the 0.1 deg creep, red never centred
    s = cal.stall_fraction(log, 0)
    assert math.isnan(s["fraction"]) and s["n_refreshes"] == 0 and s["start"] is None


# -----------------------------------------------------------------------------
# the original data

FOCUS = {  # the author's focus sets as documented (data/reference/README.md), printed rounding
    0: dict(rows=564, u=18.58, v=16.43, r=(0.95, 3.36, 5.80, 8.11), ou=(-20, 49), ov=(-16, 47)),
    1: dict(rows=529, u=16.22, v=17.49, r=(1.38, 2.10, 4.14, 4.43), ou=(-7, 46), ov=(-16, 46)),
}
FREE = {0: (0.011, 0.011, 0.007, 0.012), 1: (0.004, 0.006, -0.004, 0.006)}  # mean, sd of free 1 and 2


def test_original_focus_files():
    sets = reference.original_focus()
    assert [s.shape for s in sets] == [(564, 6), (529, 6)] and all(s.dtype == np.float32 for s in sets)
    assert not any(n.startswith("original-") for n in reference.names())  # the focus CSVs are not logs


def test_original_figure():
    assert reference.original_figure("ex4-focus_on_moving/graphs/red.png").is_file()
    assert reference.original_figure("ex3-attn_change_static|obj_permanence/sensory_50.png").is_file()
    with pytest.raises(FileNotFoundError, match="close matches: ex4-focus_on_moving/graphs/red.png"):
        reference.original_figure("ex4-focus_on_moving/graph/red.png")


@pytest.mark.parametrize("k", [0, 1])
def test_focus_stats_match_documented(k):
    row = cal.focus_stats(reference.original_focus()).iloc[k]
    want = FOCUS[k]
    assert row["k"] == k and row["rows"] == want["rows"]
    assert (round(row["target_u_mean"], 2), round(row["target_v_mean"], 2)) == (want["u"], want["v"])
    assert tuple(round(row[c], 2) for c in ("r10", "r50", "r90", "r99")) == want["r"]
    assert (round(row["other_u_min"]), round(row["other_u_max"])) == want["ou"]
    assert (round(row["other_v_min"]), round(row["other_v_max"])) == want["ov"]
    free = tuple(round(row[c], 3) for c in ("free1_mean", "free1_sd", "free2_mean", "free2_sd"))
    assert free == FREE[k]


def test_session_stall_fractions():
    df = cal.session_stall_fractions()
    assert list(df["session"]) == ["ex8-alpha", "ex8-beta", "ex8-k", "ex8-pi", "ex1", "ex6", "ex2", "ex3"]
    assert list(df["n_logs"]) == [11, 11, 11, 11, 4, 7, 1, 2]
    ex8 = df[df["session"].str.startswith("ex8-")]
    assert ((ex8["fraction"] > 0) & (ex8["fraction"] < 1)).all()
    assert (df["n_stalls"] <= df["n_refreshes"]).all()
    ex6 = df.set_index("session").loc["ex6"]
    assert ex6["reach_times"][ex6["names"].index("change_50")] == 371  # the clean part, from CSV row 93 on


@pytest.mark.parametrize("name", cal.BASELINES)
def test_saccade_refreshes_rotate_by_the_clipped_command(name):
    log = reference.load(name)
    s = cal.stall_fraction(log, 0)
    m = cal.camera_motion(log)
    rot = m[(m["row"] >= s["start"]) & (m["row"] <= s["reach"])]["rotation_deg"]
    assert 0.7 <= rot[rot >= cal.MOVING_DEG].median() <= 1.1
    assert rot.max() < 1.2


def test_original_statistics_is_json():
    stats = cal.original_statistics()
    json.dumps(stats, allow_nan=False)
    assert set(stats["relaxation_rate"]) == set(reference.names())
    assert set(stats["baseline"]["rates"]) == set(cal.BASELINES)
    assert set(stats["period2"]) == {cal.MOVING_LOG} and len(stats["focus"]) == 2
