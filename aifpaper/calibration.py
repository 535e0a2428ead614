"""Statistics of the original's logs that the project calibrates its model to (mechanistic statistics only).

They describe how the original agent moved, not how well it did (that is aifpaper.metrics):

* relaxation_rate: the fraction of the visual error the belief takes up per agent step;
* period2: the size of a row-to-row alternation of the belief around the truth;
* camera_motion, stall_fraction, session_stall_fractions: the camera rotation per sensor refresh, inferred
  from the true projections of the balls of a static scene, and how often a refresh shows no rotation during
  the saccade to the target (a stale proprioceptive reading; the original refreshes its sensors every 2nd row);
* focus_stats: the author's focus (centred-latent) sets;
* relaxation_profile, period2_onset, first_encoding, saccade_lag, unattended_path: the perception statistics
  that statistics_vector gathers into one flat dict of named numbers over a group of logs.

original_statistics() gathers the first four for the original data (data/reference/README.md), original_vector()
the statistics vector of its fit set (FIT_SET, the logs a fit may use) and of its check set (CHECK_SET). Logs are
DataFrames in the package's log format (aifpaper.reference.load); positions are in px of the 32 x 32 image, rows
are agent steps, object k = 0 is red and 1 blue. Reads logs only; imports no model code.
"""

import math
from collections.abc import Mapping

import numpy as np
import pandas as pd

from . import camera, metrics, reference
from .camera import DEFAULT, CameraConfig
from .plumbing.cache import jsonable

MOVING_DEG = 0.4  # a refresh rotating less than this during a saccade is a stall, deg
SWEEPS = ("alpha", "beta", "k", "pi")  # the ex8-precisions sweep folders
BASELINES = (
    "ex8-precisions/alpha/alpha0.5",
    "ex8-precisions/beta/beta0.1",
    "ex8-precisions/k/k0.06",
    "ex8-precisions/pi/pi0.006",
)  # four independent runs of the baseline configuration
FIRST_ROW = {"ex6-mean_vs_closest/change_50": 93}  # rows before are an aborted run (data/reference/README.md)
MOVING_LOG = "ex4-focus_on_moving/red"
ERROR_BINS = (0.0, 1.0, 2.0, 3.0, 5.0, 8.0, 12.0, 20.0)
"""Edges of the belief-error bins of relaxation_profile, px: [0, 1), [1, 2), ..., [12, 20)."""
PERIOD2_PX = 0.2
"""A period-2 amplitude (period2) above this is an alternation (period2_onset), px."""
BORDER_PX = 8.0
"""A true position further than this from the image centre (16, 16) is a border one (first_encoding), px."""
SACCADE_PX = DEFAULT.f * math.tan(math.radians(MOVING_DEG))
"""Smallest step of a true projection that saccade_lag counts, px: what a camera turn of MOVING_DEG moves the
image centre by, f tan(0.4 deg) = 0.133 px for the thesis camera (more off the centre)."""
GRIDS = {
    "alpha": [round(0.1 * i, 1) for i in range(11)],
    "beta": [0.01, 0.05, 0.07, 0.1, 0.15, 0.2, 0.5, 0.7, 1.0, 2.0, 5.0],
    "k": [0.02, 0.04, 0.06, 0.08, 0.1, 0.12, 0.14, 0.16, 0.2, 0.3, 0.5],
    "pi_vis": [1e-4, 5e-4, 1e-3, 2.5e-3, 5e-3, 6e-3, 7.5e-3, 1e-2, 2e-2, 5e-2, 1e-1],
}
"""The Appendix B.2 sweep grids, the values of the ex8-precisions logs' file names: parameter -> values."""
PI_SWEEP = "ex8-precisions/pi/pi"  # prefix of the pi_vis sweep logs; the name ends with the value of pi_vis
FIT_SET = ("ex8-", "ex4-")
"""Name prefixes of the original logs a fit may use: the precision sweeps and the moving ball."""
CHECK_SET = ("ex1-", "ex2-", "ex3-", "ex5-", "ex6-")
"""Name prefixes of the original logs used only to check a fit, never to make one."""

# -----------------------------------------------------------------------------
# helpers


def _inside(log: pd.DataFrame, k: int, cam: CameraConfig = DEFAULT) -> np.ndarray:
    """(T,) True where object k's true projection lies inside the image [0, W) x [0, H)."""
    return camera.inside(metrics.position(log, k, "true"), cam)


def _objects(log: pd.DataFrame) -> list[int]:
    """Object indices k with true_u_<k> columns in the log."""
    return sorted(int(c.rsplit("_", 1)[1]) for c in log.columns if c.startswith("true_u_"))


def load(name: str) -> pd.DataFrame:
    """An original log (reference.load) without its defective rows: change_50 starts at CSV row 93.

    Rows are renumbered from 0; attrs["first_row"] is the CSV row of row 0.
    """
    start = FIRST_ROW.get(name, 0)
    log = reference.load(name).iloc[start:].reset_index(drop=True)
    log.attrs["first_row"] = start
    return log


def target(name: str) -> int:
    """The object the agent attended first in an original log: blue (1) in the ex1 blue-* logs, else red (0)."""
    return 1 if name.startswith("ex1-focus_on_static/ex1_blue") else 0


# -----------------------------------------------------------------------------
# belief dynamics


def relaxation_rate(log: pd.DataFrame, k: int = 0, cam: CameraConfig = DEFAULT) -> float:
    """Per-step visual relaxation rate of the belief about object k (1 / step).

    OLS slope (with intercept) of the belief change est[t+1] - est[t] on the error true[t] - est[t], u and v
    pooled (px / px), over the rows t at which object k's true projection is inside the image [0, 32) x [0, 32)
    at t and at t + 1. A log in which est += r (true - est) at every row gives exactly r. NaN if fewer than 3
    samples or no spread in the error.
    """
    true, est = metrics.position(log, k, "true"), metrics.position(log, k, "est")
    inside = _inside(log, k, cam)
    ok = inside[:-1] & inside[1:]
    x, y = (true - est)[:-1][ok].ravel(), np.diff(est, axis=0)[ok].ravel()
    if x.size < 3 or np.ptp(x) == 0:
        return float("nan")
    x, y = x - x.mean(), y - y.mean()
    return float(np.sum(x * y) / np.sum(x * x))


def period2(log: pd.DataFrame, k: int = 0, cam: CameraConfig = DEFAULT) -> dict:
    """Row-to-row (period 2) alternation of the belief error of object k.

    d_t = est_t - true_t (u and v, px), on the rows at which k's true projection is inside the image.
    amplitude (px): mean over the rows t with t - 1, t, t + 1 all inside, and over u and v, of
    |d_t - (d_{t-1} + d_{t+1}) / 2| / 2; a pure alternation A (-1)^t gives A, a straight line 0.
    lag1: lag-1 autocorrelation of d (sum over consecutive inside rows of (d_t - m)(d_{t+1} - m) divided by the
    sum over inside rows of (d_t - m)^2, m their mean), of u and of v, averaged; -1 for a pure alternation, near
    1 for a slowly varying error. NaN where undefined.
    """
    d = metrics.position(log, k, "est") - metrics.position(log, k, "true")
    ok = _inside(log, k, cam)
    mid = ok[:-2] & ok[1:-1] & ok[2:]
    second = d[1:-1] - (d[:-2] + d[2:]) / 2
    amplitude = float(np.mean(np.abs(second[mid])) / 2) if mid.any() else float("nan")
    pairs = ok[:-1] & ok[1:]
    lags = []
    for c in range(2):
        x = d[:, c] - d[ok, c].mean() if ok.any() else d[:, c]
        den = np.sum(x[ok] ** 2)
        lags.append(np.sum((x[:-1] * x[1:])[pairs]) / den if den > 0 and pairs.any() else np.nan)
    return {"amplitude": amplitude, "lag1": float(np.mean(lags))}


# -----------------------------------------------------------------------------
# camera motion in static scenes


def refresh_rows(log: pd.DataFrame) -> np.ndarray:
    """Rows t >= 1 at which any true projection differs from row t - 1 (sensor refreshes; every 2nd row in the
    original). A refresh at which nothing moved at all is invisible here."""
    cols = [f"true_{c}_{k}" for k in _objects(log) for c in "uv"]
    true = log[cols].to_numpy(dtype=np.float64)
    return np.flatnonzero(np.any(np.diff(true, axis=0) != 0, axis=1)) + 1


def camera_motion(log: pd.DataFrame, cam: CameraConfig = DEFAULT) -> pd.DataFrame:
    """Camera rotation per sensor refresh of a static scene, inferred from the balls' true projections.

    For every refresh row t (refresh_rows) and every ball visible (inside the image) and unclipped at t and at
    t - 1 (which holds the previous refresh), the ball's angle from the optical axis (camera.pixels_to_angles:
    the pitch and yaw, deg, that would centre it) changes by minus the camera's rotation; d_pitch and d_yaw are
    minus that change, averaged over the balls (deg, positive = camera tilts down / turns left), rotation_deg
    their magnitude hypot(d_pitch, d_yaw). Exact when the camera rotates about one axis with the balls on the
    matching plane through the camera (pitch 0 and balls at camera height for yaw); otherwise second order in
    the angles. Columns: row, d_pitch, d_yaw, rotation_deg, n_balls (NaN angles where n_balls is 0).
    """
    rows = refresh_rows(log)
    lo, hi = cam.clip_px
    d, ok = [], []
    for k in _objects(log):
        uv = metrics.position(log, k, "true")
        pitch, yaw = camera.pixels_to_angles(uv[:, 0], uv[:, 1], cam)
        good = _inside(log, k, cam) & np.all((uv > lo) & (uv < hi), axis=1)
        d.append(-np.stack([pitch[rows] - pitch[rows - 1], yaw[rows] - yaw[rows - 1]], axis=1))
        ok.append(good[rows] & good[rows - 1])
    d, ok = np.stack(d, axis=1), np.stack(ok, axis=1)  # (R, K, 2), (R, K)
    n = ok.sum(axis=1)
    with np.errstate(invalid="ignore"):
        mean = np.where(ok[..., None], d, 0.0).sum(axis=1) / n[:, None]
    return pd.DataFrame(
        {"row": rows, "d_pitch": mean[:, 0], "d_yaw": mean[:, 1], "rotation_deg": np.hypot(*mean.T), "n_balls": n}
    )


def stall_fraction(log: pd.DataFrame, k: int = 0, moving_deg: float = MOVING_DEG, cam: CameraConfig = DEFAULT) -> dict:
    """Fraction of the sensor refreshes of the saccade to object k at which the camera did not rotate.

    The saccade runs from the first refresh whose rotation (camera_motion) is >= moving_deg (deg) to the reach
    row, the first row at which k's true projection is within 1.5 px of the image centre (radial distance), both
    included; refreshes with no ball to measure are skipped. A refresh rotating < moving_deg is a stall (in the
    original a saccade refresh rotates about 0.8 deg, the clipped command; a stall is a stale proprioceptive
    reading). Returns n_refreshes, n_stalls, fraction, start (row), reach (row or None); fraction is NaN and the
    counts 0 if the camera never rotates by moving_deg or k is never reached after that.
    """
    motion = camera_motion(log, cam)
    motion = motion[motion["n_balls"] > 0]
    reach = metrics.steps_to_reach(log, k, center=cam.c)
    moving = motion["rotation_deg"].to_numpy() >= moving_deg
    start = int(motion["row"].to_numpy()[moving][0]) if moving.any() else None
    out = {"n_refreshes": 0, "n_stalls": 0, "fraction": float("nan"), "start": start, "reach": reach}
    if start is None or reach is None or reach < start:
        return out
    window = motion[(motion["row"] >= start) & (motion["row"] <= reach)]
    n, stalls = len(window), int((window["rotation_deg"] < moving_deg).sum())
    return out | {"n_refreshes": n, "n_stalls": stalls, "fraction": stalls / n}


def sessions() -> dict[str, list[str]]:
    """The recording sessions of static-scene original logs: session name -> log names.

    ex8-<var>: the 11 logs of one precision sweep; ex1: the four focus logs; ex6: the invis_* and change_* logs
    (all in the invisible layout); ex2 and ex3: the attention-shift logs.
    """
    names = reference.names()
    out = {f"ex8-{v}": [n for n in names if n.startswith(f"ex8-precisions/{v}/")] for v in SWEEPS}
    out["ex1"] = [n for n in names if n.startswith("ex1-")]
    ex6 = ("ex6-mean_vs_closest/invis_", "ex6-mean_vs_closest/change_")
    out["ex6"] = [n for n in names if n.startswith(ex6)]
    out["ex2"] = [n for n in names if n.startswith("ex2-")]
    out["ex3"] = [n for n in names if n.startswith("ex3-")]
    return out


def log_stall_fractions(moving_deg: float = MOVING_DEG) -> pd.DataFrame:
    """stall_fraction of every log of sessions(), target = target(name), change_50 from CSV row 93 on.

    Columns: session, name, k, n_refreshes, n_stalls, fraction, start, reach (rows, NaN if never).
    """
    rows = []
    for session, names in sessions().items():
        for name in names:
            k = target(name)
            s = stall_fraction(load(name), k, moving_deg)
            rows.append({"session": session, "name": name, "k": k} | s)
    df = pd.DataFrame(rows)
    df[["start", "reach"]] = df[["start", "reach"]].astype(np.float64)
    return df


def session_stall_fractions(moving_deg: float = MOVING_DEG) -> pd.DataFrame:
    """Stall fraction per recording session (sessions()), all its logs pooled.

    Columns: session, n_logs, n_refreshes (saccade refreshes, summed), n_stalls (summed), fraction (n_stalls /
    n_refreshes), reach_time_mean (mean reach row of the logs that reach), n_unreached (logs excluded because
    the target is never reached), and per log in log order: names, reach_times (rows, None if never), fractions.
    """
    return _pool(log_stall_fractions(moving_deg))


def _pool(per_log: pd.DataFrame) -> pd.DataFrame:
    """session_stall_fractions from a log_stall_fractions table."""
    rows = []
    for session, g in per_log.groupby("session", sort=False):
        n, stalls = int(g["n_refreshes"].sum()), int(g["n_stalls"].sum())
        reach = g["reach"].to_numpy()
        rows.append(
            {
                "session": session,
                "n_logs": len(g),
                "n_refreshes": n,
                "n_stalls": stalls,
                "fraction": stalls / n if n else float("nan"),
                "reach_time_mean": float(np.nanmean(reach)) if np.isfinite(reach).any() else float("nan"),
                "n_unreached": int(np.isnan(g["fraction"]).sum()),
                "names": [name.rsplit("/", 1)[1] for name in g["name"]],
                "reach_times": [None if np.isnan(r) else int(r) for r in reach],
                "fractions": [float(f) for f in g["fraction"]],
            }
        )
    return pd.DataFrame(rows)


# -----------------------------------------------------------------------------
# focus sets


def focus_stats(sets: list[np.ndarray], cam: CameraConfig = DEFAULT) -> pd.DataFrame:
    """Summary of focus sets; sets[k] is an (N, 6) array in latent units with object k centred.

    Latent order red u, v, blue u, v, free 1, free 2; positions in px = 16 (z + 1). One row per set: k, rows,
    target_u_mean, target_v_mean (px), target radius from the image centre (16, 16) at the 10/50/90/99 %
    percentiles r10, r50, r90, r99 (px, linear interpolation), the other object's other_u_min, other_u_max,
    other_v_min, other_v_max (px), and free1_mean, free1_sd, free2_mean, free2_sd (latent units, sd with ddof 0).
    """
    rows = []
    for k, z in enumerate(sets):
        z = np.asarray(z, dtype=np.float64)
        px = camera.latent_to_pixels(z[:, :4], cam)
        me, other = px[:, 2 * k : 2 * k + 2], px[:, 2 * (1 - k) : 2 * (1 - k) + 2]
        r = np.linalg.norm(me - np.asarray(cam.c), axis=1)
        r10, r50, r90, r99 = np.percentile(r, [10, 50, 90, 99])
        rows.append(
            {
                "k": k,
                "rows": len(z),
                "target_u_mean": me[:, 0].mean(),
                "target_v_mean": me[:, 1].mean(),
                "r10": r10,
                "r50": r50,
                "r90": r90,
                "r99": r99,
                "other_u_min": other[:, 0].min(),
                "other_u_max": other[:, 0].max(),
                "other_v_min": other[:, 1].min(),
                "other_v_max": other[:, 1].max(),
                "free1_mean": z[:, 4].mean(),
                "free1_sd": z[:, 4].std(),
                "free2_mean": z[:, 5].mean(),
                "free2_sd": z[:, 5].std(),
            }
        )
    return pd.DataFrame(rows)


# -----------------------------------------------------------------------------
# everything for the original data


def original_statistics() -> dict:
    """All calibration statistics of the original data, as a JSON-friendly dict (NaN -> None).

    relaxation_rate: log name -> relaxation_rate for target(name) (1 / step); baseline: the rates of the four
    ex8 baseline runs (BASELINES) with their mean and sd (ddof 1); period2: period2 of ex4-focus_on_moving/red
    (red); stall_sessions and stall_logs: session_stall_fractions and log_stall_fractions as lists of records;
    focus: focus_stats of reference.original_focus(). change_50 is used from CSV row 93 on throughout.
    """
    rates = {name: relaxation_rate(load(name), target(name)) for name in reference.names()}
    base = np.array([rates[n] for n in BASELINES])
    per_log = log_stall_fractions()
    return jsonable(
        {
            "relaxation_rate": rates,
            "baseline": {"rates": {n: rates[n] for n in BASELINES}, "mean": base.mean(), "sd": base.std(ddof=1)},
            "period2": {MOVING_LOG: period2(load(MOVING_LOG), 0)},
            "stall_sessions": _pool(per_log).to_dict("records"),
            "stall_logs": per_log.to_dict("records"),
            "focus": focus_stats(reference.original_focus()).to_dict("records"),
        }
    )


# -----------------------------------------------------------------------------
# perception statistics


def _roles(name: str, log: pd.DataFrame) -> tuple[int, list[int]]:
    """The target of a log (attrs["target"], else target(name)) and its other objects (attrs["other"], else
    all the log's other objects)."""
    k = int(log.attrs["target"]) if "target" in log.attrs else target(name)
    others = [int(log.attrs["other"])] if "other" in log.attrs else [o for o in _objects(log) if o != k]
    return k, others


def _mean(values) -> float:
    """Mean of the finite values, NaN if there are none."""
    x = np.asarray(list(values), dtype=np.float64)
    x = x[np.isfinite(x)]
    return float(x.mean()) if x.size else float("nan")


def _relaxation_sums(log: pd.DataFrame, k: int, bins, cam: CameraConfig) -> tuple[np.ndarray, ...]:
    """Per error bin of relaxation_profile: rows n, sum of the motions m_t (px) and sum of the errors |e_t| (px)."""
    true, est = metrics.position(log, k, "true"), metrics.position(log, k, "est")
    inside = _inside(log, k, cam)
    e = (true - est)[:-1]
    dist = np.linalg.norm(e, axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        m = np.sum(np.diff(est, axis=0) * e, axis=1) / dist
    edges = np.asarray(bins, dtype=np.float64)
    nb = len(edges) - 1
    which = np.searchsorted(edges, dist, side="right") - 1  # edges[i] <= dist < edges[i + 1]
    ok = inside[:-1] & inside[1:] & (dist > 0) & (which >= 0) & (which < nb)
    n = np.bincount(which[ok], minlength=nb)
    return n, np.bincount(which[ok], m[ok], minlength=nb), np.bincount(which[ok], dist[ok], minlength=nb)


def _gains(bins, n: np.ndarray, motion: np.ndarray, error: np.ndarray) -> pd.DataFrame:
    """The lo, hi, n, gain table of relaxation_profile from the per-bin sums."""
    with np.errstate(invalid="ignore", divide="ignore"):
        gain = np.where(n > 0, motion / error, np.nan)
    edges = np.asarray(bins, dtype=np.float64)
    return pd.DataFrame({"lo": edges[:-1], "hi": edges[1:], "n": n.astype(np.int64), "gain": gain})


def relaxation_profile(log: pd.DataFrame, k: int, bins=ERROR_BINS, cam: CameraConfig = DEFAULT) -> pd.DataFrame:
    """Belief motion of object k toward the truth per step, by size of the belief error.

    Over the rows t at which k's true projection is inside the image at t and at t + 1: the error e_t = true_t -
    est_t (px), its size |e_t| (px; rows with |e_t| = 0 are left out) and the motion toward the truth m_t =
    (est_{t+1} - est_t) . e_t / |e_t| (px per step, positive toward the truth). One row per bin [lo, hi) of
    |e_t| (bins: the edges, px, ERROR_BINS by default): lo, hi (px), n (rows) and gain = sum(m_t) / sum(|e_t|)
    (the fraction of the error taken up per step, 1 / step; NaN where n is 0). A log in which est += r (true -
    est) at every row gives r in every bin with rows.
    """
    return _gains(bins, *_relaxation_sums(log, k, bins, cam))


def relaxation_profiles(logs: Mapping[str, pd.DataFrame], bins=ERROR_BINS, cam: CameraConfig = DEFAULT) -> pd.DataFrame:
    """relaxation_profile pooled over logs (name -> log), for the target, the other objects and both together.

    The target of a log is attrs["target"] if set, else target(name); the other objects are attrs["other"] if
    set, else all the log's other objects. Pooled gain = sum of m_t over sum of |e_t| over the bin's rows of all
    logs (1 / step). Columns: role ("target", "other", "all": target and other pooled), lo, hi (px), n (rows), gain.
    """
    nb = len(bins) - 1
    sums = {role: np.zeros((3, nb)) for role in ("target", "other")}
    for name, log in logs.items():
        k, others = _roles(name, log)
        sums["target"] += np.array(_relaxation_sums(log, k, bins, cam))
        for o in others:
            sums["other"] += np.array(_relaxation_sums(log, o, bins, cam))
    sums["all"] = sums["target"] + sums["other"]
    parts = [_gains(bins, *s).assign(role=role) for role, s in sums.items()]
    return pd.concat(parts, ignore_index=True)[["role", "lo", "hi", "n", "gain"]]


def period2_onset(
    logs_by_pi: Mapping[float, pd.DataFrame], k: int = 0, threshold_px: float = PERIOD2_PX, cam: CameraConfig = DEFAULT
) -> dict:
    """The period-2 alternation of object k's belief over a sweep of the visual precision pi_vis.

    logs_by_pi: pi_vis -> log. Returns pi_vis (sorted), amplitude (period2(log, k)["amplitude"] of each, px) and
    onset: the smallest pi_vis whose amplitude exceeds threshold_px (px; PERIOD2_PX by default), NaN if none.
    """
    pis = sorted(float(p) for p in logs_by_pi)
    amplitude = [period2(logs_by_pi[p], k, cam)["amplitude"] for p in pis]
    above = [p for p, a in zip(pis, amplitude) if a > threshold_px]
    return {"pi_vis": pis, "amplitude": amplitude, "onset": above[0] if above else float("nan")}


def ex8_pi_sweep() -> dict[float, pd.DataFrame]:
    """The original's pi_vis sweep: pi_vis -> log (load) of the 11 ex8-precisions/pi/pi<value> logs."""
    return {float(n.removeprefix(PI_SWEEP)): load(n) for n in reference.names() if n.startswith(PI_SWEEP)}


def first_encoding(log: pd.DataFrame, k: int, cam: CameraConfig = DEFAULT) -> dict | None:
    """The first belief error of object k: at row 0, if k's true projection is inside the image there, else None.

    u, v: the true position (px); du, dv: est - true (px, signed); error: its size (px); radius: distance of the
    true position from the image centre (px); border: radius > BORDER_PX.
    """
    if len(log) == 0 or not _inside(log, k, cam)[0]:
        return None
    true = metrics.position(log, k, "true")[0]
    du, dv = metrics.position(log, k, "est")[0] - true
    radius = float(np.hypot(*(true - np.asarray(cam.c))))
    return {
        "u": float(true[0]),
        "v": float(true[1]),
        "du": float(du),
        "dv": float(dv),
        "error": float(np.hypot(du, dv)),
        "radius": radius,
        "border": radius > BORDER_PX,
    }


def first_encodings(logs: Mapping[str, pd.DataFrame], cam: CameraConfig = DEFAULT) -> pd.DataFrame:
    """first_encoding of every object in view at row 0 of every log (name -> log).

    Columns: name, k, u, v, du, dv, error, radius (px), border (bool); one row per log and object in view.
    """
    rows = []
    for name, log in logs.items():
        for k in _objects(log):
            first = first_encoding(log, k, cam)
            if first is not None:
                rows.append({"name": name, "k": k} | first)
    return pd.DataFrame(rows, columns=["name", "k", "u", "v", "du", "dv", "error", "radius", "border"])


def encoder_error_model(table: pd.DataFrame) -> dict:
    """Bias and spread of first belief errors (a first_encodings table), for the centre rows, the border rows and
    all rows.

    {"centre" | "border" | "all": {n, bias_u, bias_v (mean du, dv), sd_u, sd_v (their sd, ddof 1; NaN below 2
    rows), median, p90 (of error, linear interpolation)}}, px; NaN where a group has no rows.
    """
    border = table["border"].to_numpy(dtype=bool)
    out = {}
    for group, rows in (("centre", table[~border]), ("border", table[border]), ("all", table)):
        du, dv, err = (rows[c].to_numpy(dtype=np.float64) for c in ("du", "dv", "error"))
        n = len(rows)
        nan = float("nan")
        out[group] = {
            "n": n,
            "bias_u": float(du.mean()) if n else nan,
            "bias_v": float(dv.mean()) if n else nan,
            "sd_u": float(du.std(ddof=1)) if n > 1 else nan,
            "sd_v": float(dv.std(ddof=1)) if n > 1 else nan,
            "median": float(np.median(err)) if n else nan,
            "p90": float(np.percentile(err, 90)) if n else nan,
        }
    return out


def saccade_lag(log: pd.DataFrame, k: int, min_deg: float = MOVING_DEG, cam: CameraConfig = DEFAULT) -> float:
    """Mean belief error of object k along the motion of its true projection while that moves (px).

    Over the rows t at which k's true projection is inside the image at t - 1 and at t and moved by at least
    f tan(min_deg) px (what a camera turn of min_deg deg moves the image centre by; SACCADE_PX for MOVING_DEG):
    d_t = (true_t - true_{t-1}) / |true_t - true_{t-1}| and lag_t = (est_t - true_t) . d_t. Negative: the belief
    trails behind the truth's motion; positive: it leads. The truth only changes at sensor refreshes (every 2nd
    row in the original), so the rows counted are refresh rows and t - 1 holds the previous refresh. NaN if no
    row moves.
    """
    true, est = metrics.position(log, k, "true"), metrics.position(log, k, "est")
    inside = _inside(log, k, cam)
    step = np.diff(true, axis=0)
    size = np.linalg.norm(step, axis=1)
    ok = inside[:-1] & inside[1:] & (size >= cam.f * math.tan(math.radians(min_deg)))
    if not ok.any():
        return float("nan")
    d = step[ok] / size[ok, None]
    return float(np.mean(np.sum((est[1:][ok] - true[1:][ok]) * d, axis=1)))


def unattended_path(log: pd.DataFrame, k: int, cam: CameraConfig = DEFAULT) -> dict:
    """How the belief about object k (meant for the unattended one) wanders.

    path_px: sum over the rows of |est_{t+1} - est_t| (px); drift_px: |est_last - est_first| (px);
    visible_error_px: mean |est - true| over the rows at which k's true projection is inside the image (px, NaN
    if none).
    """
    true, est = metrics.position(log, k, "true"), metrics.position(log, k, "est")
    inside = _inside(log, k, cam)
    err = np.linalg.norm(est - true, axis=1)[inside]
    return {
        "path_px": float(np.sum(np.linalg.norm(np.diff(est, axis=0), axis=1))),
        "drift_px": float(np.linalg.norm(est[-1] - est[0])) if len(est) else float("nan"),
        "visible_error_px": float(err.mean()) if err.size else float("nan"),
    }


# -----------------------------------------------------------------------------
# the statistics vector


def split(names) -> tuple[list[str], list[str]]:
    """(fit names, check names) of log names: those starting with a FIT_SET or a CHECK_SET prefix, in order.

    Raises ValueError for a name of neither set.
    """
    fit = [n for n in names if n.startswith(FIT_SET)]
    check = [n for n in names if n.startswith(CHECK_SET)]
    stray = [n for n in names if not n.startswith(FIT_SET + CHECK_SET)]
    if stray:
        raise ValueError(f"logs of neither FIT_SET nor CHECK_SET: {', '.join(stray)}")
    return fit, check


def _bin_key(lo: float, hi: float) -> str:
    return f"{lo:g}-{hi:g}"


def statistics_vector(
    logs: Mapping[str, pd.DataFrame],
    pi_sweep: Mapping[float, pd.DataFrame] | None = None,
    cam: CameraConfig = DEFAULT,
) -> dict[str, float]:
    """The perception statistics of a group of logs (name -> log) as one flat dict of named numbers.

    The target and the other object of a log as in relaxation_profiles. Keys, in this order:
    relaxation_rate: mean over logs of relaxation_rate of the target (1 / step);
    relax_target_<lo>-<hi>, relax_other_<lo>-<hi> for the ERROR_BINS (0-1, 1-2, 2-3, 3-5, 5-8, 8-12, 12-20):
    pooled gain of relaxation_profiles (1 / step);
    first_error_median_px, first_error_p90_px, first_bias_u_px, first_bias_v_px, first_sd_u_px, first_sd_v_px:
    median and p90 of the first belief error, its mean du and dv and their sd, over every object in view at row 0
    of every log (encoder_error_model "all", px);
    saccade_lag_px: mean over logs of the target's saccade_lag (px, negative = trailing);
    other_path_px, other_drift_px, other_visible_error_px: means over logs and other objects of unattended_path
    (px);
    with pi_sweep (pi_vis -> log) also period2_onset_pi (period2_onset of red, pi_vis) and
    period2_amplitude_at_<pi_vis> (px, pi_vis written with format g, e.g. period2_amplitude_at_0.02).
    Means skip NaN (NaN if all are). Reads only the logs given.
    """
    out = {"relaxation_rate": _mean(relaxation_rate(log, _roles(name, log)[0], cam) for name, log in logs.items())}
    prof = relaxation_profiles(logs, cam=cam)
    for role in ("target", "other"):
        for row in prof[prof["role"] == role].itertuples():
            out[f"relax_{role}_{_bin_key(row.lo, row.hi)}"] = float(row.gain)
    first = encoder_error_model(first_encodings(logs, cam))["all"]
    for key, field in (("error_median", "median"), ("error_p90", "p90"), ("bias_u", "bias_u"), ("bias_v", "bias_v")):
        out[f"first_{key}_px"] = first[field]
    out["first_sd_u_px"], out["first_sd_v_px"] = first["sd_u"], first["sd_v"]
    out["saccade_lag_px"] = _mean(saccade_lag(log, _roles(name, log)[0], cam=cam) for name, log in logs.items())
    paths = [unattended_path(log, o, cam) for name, log in logs.items() for o in _roles(name, log)[1]]
    for key in ("path_px", "drift_px", "visible_error_px"):
        out[f"other_{key}"] = _mean(p[key] for p in paths)
    if pi_sweep is not None:
        p2 = period2_onset(pi_sweep, 0, cam=cam)
        out["period2_onset_pi"] = p2["onset"]
        for pi, amplitude in zip(p2["pi_vis"], p2["amplitude"]):
            out[f"period2_amplitude_at_{pi:g}"] = amplitude
    return out


def _unit(statistic: str) -> str:
    """The unit of a statistics_vector key."""
    if statistic.startswith("relax"):
        return "1/step"
    return "1" if statistic == "period2_onset_pi" else "px"


def fit_vector() -> dict[str, float]:
    """statistics_vector of the original's fit set (FIT_SET logs, with ex8_pi_sweep()): reads no other log."""
    fit, _ = split(reference.names())
    return statistics_vector({n: load(n) for n in fit}, ex8_pi_sweep())


def original_vector() -> pd.DataFrame:
    """statistics_vector of the original's fit set (with ex8_pi_sweep()) and of its check set (no pi sweep).

    One row per statistic (statistics_vector order): statistic, fit (FIT_SET logs), check (CHECK_SET logs; NaN
    for the period-2 entries), unit. Logs are read with load (change_50 from CSV row 93 on).
    """
    _, check = split(reference.names())
    vfit = fit_vector()
    vcheck = statistics_vector({n: load(n) for n in check})
    rows = [{"statistic": s, "fit": v, "check": vcheck.get(s, float("nan")), "unit": _unit(s)} for s, v in vfit.items()]
    return pd.DataFrame(rows)


# -- the fit's loss -------------------------------------------------------------------------------------------
LOSS_GROUPS = {
    "relax_target": ("relaxation_rate", "relax_target_"),
    "relax_other": ("relax_other_",),
    "period2": ("period2_",),
    "saccade_lag": ("saccade_lag_px",),
    "unattended": ("other_",),
}
"""The mechanisms a perception model is fitted on, each with the statistics_vector keys (or key prefixes)
that measure it. The first-encoding statistics are not here: the encoder error model takes them from the fit
set directly (condition.encoder_error_at)."""

RATIO_CLIP = 10.0
"""A statistic's term is log(ratio)^2 with the ratio ours / original clipped to [1 / RATIO_CLIP, RATIO_CLIP]:
a ratio of the wrong sign, zero or NaN costs as much as one 10 times off, and no single statistic can weigh
more than that."""


def _group(statistic: str) -> str | None:
    for group, keys in LOSS_GROUPS.items():
        if any(statistic == k or (k.endswith("_") and statistic.startswith(k)) for k in keys):
            return group
    return None


def fit_loss(ours: Mapping[str, float], original: Mapping[str, float]) -> dict[str, float]:
    """How far a statistics vector `ours` is from the original's `original` (both statistics_vector dicts).

    Per statistic of a LOSS_GROUPS group with a finite, non-zero original value: log(clip(ours / original,
    1 / RATIO_CLIP, RATIO_CLIP))^2 (a NaN of ours counts as 1 / RATIO_CLIP; a period-2 onset NaN, no alternation
    in the sweep, counts as an onset at pi_vis = 1). The loss of a group is the mean of its terms, the total
    ("loss") the mean of the groups' losses, so that each mechanism weighs the same whatever its number of
    statistics. Returns {group: loss, ..., "loss": total}.
    """
    terms: dict[str, list[float]] = {}
    for s, o in original.items():
        group = _group(s)
        if group is None or not np.isfinite(o) or o == 0:
            continue
        v = ours.get(s, float("nan"))
        if s == "period2_onset_pi" and not np.isfinite(v):
            v = 1.0
        r = v / o if np.isfinite(v) else 1.0 / RATIO_CLIP
        terms.setdefault(group, []).append(float(np.log(np.clip(r, 1.0 / RATIO_CLIP, RATIO_CLIP)) ** 2))
    out = {g: float(np.mean(t)) for g, t in terms.items()}
    out["loss"] = float(np.mean(list(out.values()))) if out else float("nan")
    return out
