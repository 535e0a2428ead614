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


# -----------------------------------------------------------------------------
# perception statistics on hand-built logs


def test_relaxation_profile_gain_is_the_relaxation_factor():
    r, T = 0.1, 60
    true = np.tile([16.0, 16.0], (T, 1))
    true[30] = [50.0, 16.0]  # out of view: rows 29 and 30 are left out
    est = np.empty_like(true)
    est[0] = [2.0, 16.0]  # 14 px off, relaxing by 0.9 per row through every bin down to 0-1
    for t in range(T - 1):
        est[t + 1] = est[t] + r * (true[t] - est[t]) if t not in (29, 30) else est[t]
    p = cal.relaxation_profile(make_log(true, est), 0)
    assert list(p.columns) == ["lo", "hi", "n", "gain"]
    assert list(zip(p["lo"], p["hi"])) == list(zip(cal.ERROR_BINS[:-1], cal.ERROR_BINS[1:]))
    t = np.concatenate([np.arange(29), np.arange(31, T - 1)])  # rows 29 and 30 left out, the belief held there
    dist = 14 * 0.9 ** np.where(t < 29, t, t - 2)  # the error before each step counted
    want_n = [np.sum((dist >= lo) & (dist < hi)) for lo, hi in zip(cal.ERROR_BINS[:-1], cal.ERROR_BINS[1:])]
    assert list(p["n"]) == want_n and min(want_n) > 0
    np.testing.assert_allclose(p["gain"], r, atol=1e-12)


def test_relaxation_profile_closed_form_and_empty_bins():
    # one step: error (3, 4), |e| = 5; the belief moves by (1, 0): 3 / 5 px toward the truth, gain 0.6 / 5
    log = make_log([[10.0, 10.0], [10.0, 10.0]], [[7.0, 6.0], [8.0, 6.0]])
    p = cal.relaxation_profile(log, 0).set_index("lo")
    assert p.loc[5.0, "n"] == 1 and p.loc[5.0, "gain"] == pytest.approx(0.12)
    assert p.drop(index=5.0)["n"].eq(0).all() and p.drop(index=5.0)["gain"].isna().all()
    away = make_log([[10.0, 10.0], [10.0, 10.0]], [[7.0, 6.0], [6.0, 6.0]])  # 3 / 5 px away from the truth
    assert cal.relaxation_profile(away, 0).set_index("lo").loc[5.0, "gain"] == pytest.approx(-0.12)


def test_relaxation_profiles_pool_target_and_other():
    # log a (target 0 from attrs): red e = (3, 4), m = 0.6; blue e = (0, -6), moves 1 px toward the truth
    a = make_log(
        [[10.0, 10.0]] * 2, [[7.0, 6.0], [8.0, 6.0]], true1=[[20.0, 16.0]] * 2, est1=[[20.0, 22.0], [20.0, 21.0]]
    )
    a.attrs["target"] = 0
    # log b, an ex1 blue log (target 1 by name): blue e = (6, 0), m = 3; red without error (left out)
    b = make_log([[10.0, 10.0]] * 2, true1=[[20.0, 16.0]] * 2, est1=[[14.0, 16.0], [17.0, 16.0]])
    p = cal.relaxation_profiles({"a": a, "ex1-focus_on_static/ex1_blue-in": b})
    assert list(p.columns) == ["role", "lo", "hi", "n", "gain"]
    row = p[p["lo"] == 5.0].set_index("role")
    assert row.loc["target", "n"] == 2 and row.loc["target", "gain"] == pytest.approx((0.6 + 3) / (5 + 6))
    assert row.loc["other", "n"] == 1 and row.loc["other", "gain"] == pytest.approx(1 / 6)
    assert row.loc["all", "n"] == 3 and row.loc["all", "gain"] == pytest.approx(4.6 / 17)
    assert p[p["lo"] != 5.0]["n"].eq(0).all()


def alternating(A: float, T: int = 100):
    """A static red ball at (16, 16) and a belief alternating around it with amplitude A px."""
    true = np.tile([16.0, 16.0], (T, 1))
    return make_log(true, true + A * (-1.0) ** np.arange(T)[:, None])


def test_period2_onset():
    sweep = {0.05: alternating(0.5), 0.01: alternating(0.1), 0.02: alternating(0.3), 0.001: alternating(0.0)}
    p = cal.period2_onset(sweep)
    assert p["pi_vis"] == [0.001, 0.01, 0.02, 0.05]
    np.testing.assert_allclose(p["amplitude"], [0.0, 0.1, 0.3, 0.5], atol=1e-12)
    assert p["onset"] == 0.02
    assert cal.period2_onset(sweep, threshold_px=0.4)["onset"] == 0.05
    assert math.isnan(cal.period2_onset(sweep, threshold_px=1.0)["onset"])


def test_ex8_pi_sweep():
    sweep = cal.ex8_pi_sweep()
    names = [n for n in reference.names() if n.startswith("ex8-precisions/pi/")]
    assert len(sweep) == len(names) == 11
    assert {0.0001, 0.006, 0.02, 0.1} <= set(sweep)
    assert sweep[0.02].equals(cal.load("ex8-precisions/pi/pi0.02"))


def test_first_encoding_and_error_model():
    T = 3
    centre = make_log([[19.0, 20.0]] * T, [[20.0, 18.0]] * T, true1=[[28.0, 16.0]] * T, est1=[[31.0, 20.0]] * T)
    e = cal.first_encoding(centre, 0)
    assert e["du"] == 1.0 and e["dv"] == -2.0 and e["error"] == pytest.approx(math.sqrt(5))
    assert e["radius"] == pytest.approx(5.0) and e["border"] is False and (e["u"], e["v"]) == (19.0, 20.0)
    b = cal.first_encoding(centre, 1)
    assert (b["du"], b["dv"], b["error"], b["radius"], b["border"]) == (3.0, 4.0, 5.0, 12.0, True)
    out = make_log([[-3.0, 16.0], [2.0, 16.0], [2.0, 16.0]], true1=[[16.0, 13.0]] * T, est1=[[15.0, 13.0]] * T)
    assert cal.first_encoding(out, 0) is None  # red enters the image only at row 1
    table = cal.first_encodings({"one": centre, "two": out})
    assert list(table.columns) == ["name", "k", "u", "v", "du", "dv", "error", "radius", "border"]
    assert list(zip(table["name"], table["k"])) == [("one", 0), ("one", 1), ("two", 1)]
    m = cal.encoder_error_model(table)
    # centre rows: (1, -2) and (-1, 0); border row: (3, 4)
    assert m["centre"]["n"] == 2 and m["border"]["n"] == 1 and m["all"]["n"] == 3
    assert (m["centre"]["bias_u"], m["centre"]["bias_v"]) == (0.0, -1.0)
    assert m["centre"]["sd_u"] == pytest.approx(math.sqrt(2)) and m["centre"]["sd_v"] == pytest.approx(math.sqrt(2))
    assert m["centre"]["median"] == pytest.approx((math.sqrt(5) + 1) / 2)
    assert m["border"]["bias_u"] == 3.0 and math.isnan(m["border"]["sd_u"]) and m["border"]["p90"] == 5.0
    assert m["all"]["bias_u"] == 1.0 and m["all"]["bias_v"] == pytest.approx(2 / 3)
    assert m["all"]["median"] == pytest.approx(math.sqrt(5))
    assert m["all"]["p90"] == pytest.approx(math.sqrt(5) + 0.8 * (5 - math.sqrt(5)))  # linear interpolation


def held(steps, T: int = 40, start=(6.0, 6.0)) -> np.ndarray:
    """A truth that moves by steps[j] (px, (u, v)) at the refresh rows 1, 3, 5, ... and is held in between."""
    true = np.tile(np.asarray(start), (T, 1))
    for j, t in enumerate(range(1, T, 2)):
        true[t:] += steps[j % len(steps)]
    return true


def test_saccade_lag_sign_and_direction():
    true = held([[0.5, 0.0]])  # moves right by 0.5 px every 2nd row
    assert cal.saccade_lag(make_log(true, true + [-1.5, 0.7]), 0) == pytest.approx(-1.5)  # trails; v is across
    assert cal.saccade_lag(make_log(true, true + [1.5, 0.7]), 0) == pytest.approx(1.5)  # leads
    diag = held([[0.3, 0.4]])  # d = (0.6, 0.8): (1, 2) . d = 2.2
    assert cal.saccade_lag(make_log(diag, diag + [1.0, 2.0]), 0) == pytest.approx(2.2)


def test_saccade_lag_counts_only_moving_rows_in_view():
    true = held([[0.5, 0.0], [0.05, 0.0]])  # every other refresh moves less than SACCADE_PX
    assert cal.SACCADE_PX == pytest.approx(0.1331, abs=1e-4)
    est = true.copy()
    est[1::4, 0] -= 2.0  # the 0.5 px refreshes (rows 1, 5, 9, ...) trail by 2 px
    est[3::4, 0] += 5.0  # the 0.05 px refreshes lead by 5 px: not counted
    assert cal.saccade_lag(make_log(true, est), 0) == pytest.approx(-2.0)
    assert cal.saccade_lag(make_log(true, est), 0, min_deg=0.1) == pytest.approx((-2.0 * 10 + 5.0 * 10) / 20)
    outside = held([[0.5, 0.0]], start=(-1.0, 6.0))  # inside from row 5 (u = 0.5) on; row 5 is counted, row 3 not
    est = outside.copy()
    est[3] += [9.0, 0.0]
    est[5:] -= [1.0, 0.0]
    assert cal.saccade_lag(make_log(outside, est), 0) == pytest.approx(-1.0)
    assert math.isnan(cal.saccade_lag(make_log(np.tile([16.0, 16.0], (10, 1))), 0))


def test_unattended_path():
    est = [[10.0, 10.0], [13.0, 14.0], [13.0, 10.0]]  # steps of 5 and 4 px, net (3, 0)
    true = [[10.0, 10.0], [10.0, 10.0], [40.0, 10.0]]  # out of view at the last row
    p = cal.unattended_path(make_log(np.tile([16.0, 16.0], (3, 1)), true1=true, est1=est), 1)
    assert p == {"path_px": 9.0, "drift_px": 3.0, "visible_error_px": 2.5}
    gone = cal.unattended_path(make_log(np.tile([16.0, 16.0], (3, 1)), true1=[[40.0, 10.0]] * 3, est1=est), 1)
    assert math.isnan(gone["visible_error_px"]) and gone["path_px"] == 9.0


# -----------------------------------------------------------------------------
# the statistics vector


def test_split_original_logs():
    names = reference.names()
    fit, check = cal.split(names)
    assert fit == [n for n in names if n.startswith(("ex8-", "ex4-"))] and len(fit) == 45
    assert check == [n for n in names if not n.startswith(("ex8-", "ex4-"))] and len(check) == 17
    assert all(n.startswith(cal.CHECK_SET) for n in check)
    with pytest.raises(ValueError, match="neither"):
        cal.split(["ex7-new/log"])


KEYS = (
    ["relaxation_rate"]
    + [
        f"relax_{role}_{b}"
        for role in ("target", "other")
        for b in ("0-1", "1-2", "2-3", "3-5", "5-8", "8-12", "12-20")
    ]
    + ["first_error_median_px", "first_error_p90_px", "first_bias_u_px", "first_bias_v_px"]
    + ["first_sd_u_px", "first_sd_v_px", "saccade_lag_px", "other_path_px", "other_drift_px", "other_visible_error_px"]
)


def test_statistics_vector_keys_and_values(monkeypatch):
    true = held([[0.5, 0.0]], T=20)
    a = make_log(true, true + [-1.5, 0.0], true1=[[20.0, 16.0]] * 20, est1=[[20.0, 16.0], [23.0, 20.0]] * 10)
    a.attrs |= {"target": 0, "other": 1}
    b = make_log(true, true + [-0.5, 0.0])
    b.attrs |= {"target": 0, "other": 1}
    monkeypatch.setattr(cal, "load", None)  # it must read only the logs it is given
    monkeypatch.setattr(reference, "load", None)
    v = cal.statistics_vector({"a": a, "b": b})
    assert list(v) == KEYS
    assert v["saccade_lag_px"] == pytest.approx(-1.0)  # mean of -1.5 and -0.5
    # first errors of the four balls in view at row 0: (-1.5, 0), 0, (-0.5, 0), 0
    assert v["first_error_median_px"] == pytest.approx(0.25) and v["first_bias_u_px"] == pytest.approx(-0.5)
    assert v["other_path_px"] == pytest.approx(19 * 5 / 2) and v["other_drift_px"] == pytest.approx(5 / 2)
    assert v["other_visible_error_px"] == pytest.approx(2.5 / 2)
    sweep = {0.02: alternating(0.3), 0.01: alternating(0.1)}
    w = cal.statistics_vector({"a": a}, sweep)
    assert list(w) == KEYS + ["period2_onset_pi", "period2_amplitude_at_0.01", "period2_amplitude_at_0.02"]
    assert w["period2_onset_pi"] == 0.02 and w["period2_amplitude_at_0.02"] == pytest.approx(0.3)


# -----------------------------------------------------------------------------
# the perception of the original agent (loose checks of the project's findings, factor 2 margins)


@pytest.fixture(scope="module")
def originals():
    return {n: cal.load(n) for n in reference.names()}


def test_original_relaxation_profile(originals):
    p = cal.relaxation_profiles(originals, bins=(1, 5, 20)).set_index(["role", "lo"])
    assert 0.015 <= p.loc[("all", 1.0), "gain"] <= 0.14  # about 0.03 - 0.07 of the error per step at 1 - 5 px
    assert -0.01 <= p.loc[("all", 5.0), "gain"] <= 0.02  # about 0.00 - 0.01 at 5 - 20 px
    assert p["n"].min() > 1000


def test_original_first_encodings(originals):
    m = cal.encoder_error_model(cal.first_encodings(originals))["all"]
    assert 3.7 / 2 <= m["median"] <= 3.7 * 2 and 7.4 / 2 <= m["p90"] <= 7.4 * 2
    assert m["n"] > 100


def test_original_saccade_lag(originals):
    lags = np.array([cal.saccade_lag(log, cal.target(n)) for n, log in originals.items()])
    assert np.isfinite(lags).all()
    assert -2.2 * 2 <= lags.mean() <= -2.2 / 2  # the belief trails the truth during saccades
    for n in cal.BASELINES:
        assert -2.2 * 2 <= lags[list(originals).index(n)] <= -2.2 / 2


def test_original_unattended_path(originals):
    for n in cal.BASELINES:
        assert 116 / 2 <= cal.unattended_path(originals[n], 1)["path_px"] <= 185 * 2


def test_original_period2_onset():
    p = cal.period2_onset(cal.ex8_pi_sweep())
    assert p["onset"] <= 0.02
    assert 0.39 / 2 <= p["amplitude"][p["pi_vis"].index(0.02)] <= 0.39 * 2


def test_original_vector():
    v = cal.original_vector()
    assert list(v.columns) == ["statistic", "fit", "check", "unit"]
    stats = list(v["statistic"])
    assert stats[: len(KEYS)] == KEYS and stats[len(KEYS)] == "period2_onset_pi" and len(stats) == len(KEYS) + 12
    p2 = v["statistic"].str.startswith("period2")
    assert v.loc[p2, "check"].isna().all() and v.loc[p2, "fit"].notna().all()
    assert v.loc[~p2, ["fit", "check"]].notna().all().all()
    units = dict(zip(v["statistic"], v["unit"]))
    assert (
        units["relax_target_1-2"] == "1/step" and units["saccade_lag_px"] == "px" and units["period2_onset_pi"] == "1"
    )
