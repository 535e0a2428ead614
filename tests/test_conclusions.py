"""The notebooks' conclusions (aifpaper.analysis.conclusions) say what their tables say.

Unit tests: every function on small hand-built tables, where the text must carry the numbers, follow the
verdict column, and flip a conditional sentence when the data flips. One notebook test: notebook 06 executed
in profile smoke, whose rendered conclusions must quote the numbers of the tables that run wrote.
"""

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from aifpaper import analysis
from aifpaper.analysis import conclusions as C
from aifpaper.analysis import factors as F
from aifpaper.analysis import modes as M

ROOT = Path(__file__).resolve().parent.parent


def _cap(s: str) -> str:
    return s[:1].upper() + s[1:]


# --- formatting ----------------------------------------------------------------------------------------------


def test_formatting():
    assert C.num(0.490658) == "0.491" and C.num(23.7277) == "23.7" and C.num(121.2) == "121"
    assert C.num(1212.65) == "1,213" and C.num(np.nan) == "n/a" and C.num(None) == "n/a"
    assert (
        C.pm(90.4, 9.9398) == "90.4 ± 9.9" and C.pm(0.529, 0.0336) == "0.529 ± 0.034" and C.pm(78.0, np.nan) == "78.0"
    )
    assert C.span([52.4, 95.2, 56.8], 0) == "52-95" and C.span([84.0, 84.0], 0) == "84" and C.span([]) == "n/a"
    assert (
        C.pct(0.703) == "70 %" and C.pct(0.0379) == "3.8 %" and C.value(1e-4) == "1e-4" and C.value(2.5e-3) == "2.5e-3"
    )
    assert C.value(0.05) == "0.05" and C.printed(0.09) == "0.09"


def test_verdict_words():
    assert C.under({"thesis": "reproduced", "ideal": "reproduced"}) == "reproduced under both conditions"
    assert C.under({"thesis": "not reproduced", "ideal": "not reproduced"}) == "not reproduced under either condition"
    mixed = C.under({"thesis": "reproduced", "ideal": "direction only"})
    assert mixed == "reproduced under `thesis`, direction only under `ideal`"
    five = {c: "reproduced" for c in F.CONDITIONS}
    assert C.under(five) == "reproduced under every condition"


# --- notebook 01 -----------------------------------------------------------------------------------------------


def _trajectory(steps: int, half_period: int = 173) -> dict:
    """Balls sliding back and forth along y, turning every half_period steps (first turn at step 66)."""
    s = np.arange(1, steps + 1)
    phase = (s - 66) % (2 * half_period)
    y = np.where(phase < half_period, 1.5 - 3.0 * phase / half_period, -1.5 + 3.0 * (phase - half_period) / half_period)
    pos = np.zeros((steps, 2, 3))
    pos[:, 0, 1], pos[:, 1, 1] = y, -y
    return {"t": s * 0.0867, "positions": pos, "names": ("red", "blue")}


def test_simulation():
    summary = {
        "frames": 400,
        "out_of_view": [0.2, 0.1],
        "any_out_of_view": 0.234,
        "all_out_of_view": 0.0,
        "overlapping": 0.107,
    }
    text = C.simulation(summary, _trajectory(600))
    assert "every ≈ 173 steps" in text and "as in the original logs" in text and "0.0867 s" in text
    assert "sample of 400 frames, 23 % have a ball out of view and 11 %" in text
    short = C.simulation(summary, _trajectory(150))
    assert "reverse once, at step 66" in short and "every ≈ 173 steps" not in short


# --- notebook 02 -----------------------------------------------------------------------------------------------


def _image(red=None, blue=None, size: int = 32) -> np.ndarray:
    """A decoded frame (3, H, W): gray, with a red and a blue disc (radius 2 px) at the given (u, v) px."""
    img = np.full((3, size, size), 0.8)
    vv, uu = np.mgrid[0:size, 0:size] + 0.5
    for pos, rgb in ((red, (1.0, 0.0, 0.0)), (blue, (0.0, 0.0, 1.0))):
        if pos is not None:
            disc = np.hypot(uu - pos[0], vv - pos[1]) < 2
            img[:, disc] = np.array(rgb)[:, None]
    return img


def _traversal(cross_talk: float = 0.0) -> np.ndarray:
    """Traversal images (6 latents, 3 values): latent i moves coordinate i (red u, red v, blue u, blue v) by
    12 px; `cross_talk` moves blue u along with red u; the free latents move nothing."""
    rows = []
    for i in range(6):
        row = []
        for d in (-6, 0, 6):
            c = np.array([12.0, 12.0, 20.0, 20.0])
            if i < 4:
                c[i] += d
            if i == 0:
                c[2] += cross_talk * d
            row.append(_image(c[:2], c[2:]))
        rows.append(row)
    return np.array(rows)


def _vae_inputs(means=(0.331, 0.355), p95s=(1.09, 1.17), red_drawn=False):
    err = {"per_ball": [{"mean": m, "p95": p, "n": 1700} for m, p in zip(means, p95s)]}
    card = {
        "description": "a test model",
        "epochs_run": 6,
        "dataset": {"train": {"n_frames": 47000}},
        "prior_var_coord": 0.001,
        "prior_var_free": 1.0,
        "wall_time_s": 835.0,
        "params": {"decoder": 1380},
    }
    prior = pd.DataFrame(
        {"thesis_var_1.0": [[0.68, 9.48], [1.61, 16.27], 15.89], "ours_var_0.001": [[0.38, 0.50], [1.15, 1.29], 0.51]},
        index=["mean_px", "p95_px", "posterior_std_px"],
    )
    pixels = np.array([[[16.0, 16.1], [15.6, 16.3]], [[16.0, 15.4], [16.0, 16.0]]])
    images = np.array([_image((16.0, 16.0) if red_drawn else None, (16.0, 16.5)), _image(None, (16.0, 16.0))])
    return err, card, prior, {"pixels": pixels, "images": images}


def test_vae():
    err, card, prior, mi = _vae_inputs()
    text = C.vae(err, card, prior, mi, _traversal())
    assert "beats the thesis's bar and meets ours" in text and "0.331 px (red) and 0.355 px (blue)" in text
    assert "1.09 / 1.17 px" in text and "15.9 px" in text and "6 epochs, 47,000 frames" in text
    assert "not reliably tied" in text and "14 minutes" in text and "1,380" in text
    assert "Each coordinate latent moves its own ball along its own axis" in text
    assert '"behind" red' in text and "single blob, drawn blue" in text
    err, card, prior, mi = _vae_inputs(means=(0.4, 1.4), p95s=(1.2, 2.6), red_drawn=True)
    text = C.vae(err, card, prior, mi, _traversal(cross_talk=1.0))
    assert "does not beat the thesis's bar" in text and "Not every coordinate latent" in text
    assert "single blob" not in text and "draws red" in text


def test_traversal_shifts():
    shifts = C.traversal_shifts(_traversal())
    assert shifts.shape == (6, 4)
    assert np.allclose(np.diag(shifts.to_numpy()[:4]), 12.0)
    assert shifts.to_numpy()[4:].max() == 0.0


# --- notebook 03 -----------------------------------------------------------------------------------------------

FOCUS = [
    "focus_static_visible_red",
    "focus_static_visible_blue",
    "focus_static_invisible_red",
    "focus_moving",
    "focus_static_invisible_blue",
]


def _focus_tables(final_px: float = 0.5, spread: float = 10.0, unseen: float = 17.0):
    """versus_original and focus_checks tables of two seeds per condition and trial (thesis reaches in 90 steps
    +- spread, ideal in exactly 84)."""
    metrics, checks = [], []
    for c in ("thesis", "ideal"):
        for t in FOCUS:
            steps = [90 - spread, 90 + spread] if c == "thesis" else [84, 84]
            for seed, s in enumerate(steps):
                row = {"condition": c, "trial": t, "seed": seed, "reach_steps": s, "final_px": final_px}
                if "invisible" in t:
                    row |= {"other_leaves_at": 32, "unseen_max_err_px": unseen, "unseen_ok": unseen <= 5}
                if t == "focus_moving":
                    row["mean_px_after_reach"] = 1.4 if c == "thesis" else 4.5
                checks.append(row)
            for m, mean, sd, orig in (
                ("reach_time", np.mean(steps), np.std(steps, ddof=1), 65.0),
                ("reach_error", final_px, 0.1, 1.5),
                ("perception_error_other", 23.7, 0.2, 16.7),
                ("opm", 18.9 if c == "ideal" else 2.5, 1.0, 0.44),
            ):
                metrics.append(
                    {"condition": c, "trial": t, "metric": m, "ours_mean": mean, "ours_sd": sd, "original": orig}
                )
    return pd.DataFrame(metrics), pd.DataFrame(checks)


def _log(est, true, n: int = 3) -> pd.DataFrame:
    """A log whose object 1 ends believed at `est` and truly at `true` (px)."""
    return pd.DataFrame(
        {"est_u_1": [est[0]] * n, "est_v_1": [est[1]] * n, "true_u_1": [true[0]] * n, "true_v_1": [true[1]] * n}
    )


def test_focus():
    tables, checks = _focus_tables()
    runs_by = {
        "thesis": {"focus_static_invisible_red": [_log((16.0, 13.9), (42.0, 16.0))]},
        "ideal": {"focus_static_invisible_red": [_log((33.9, 16.0), (42.0, 16.0))]},
    }
    text = C.focus(tables, checks, runs_by)
    assert text.startswith("*This run: 2 seeds per trial and condition.*")
    assert "**Reaching a static ball: reproduced under both conditions.**" in text
    assert "**Seeds vary under `thesis`.**" in text and "90.0 ± 14.1 steps (red)" in text
    assert "every seed takes exactly 84 steps" in text
    assert "ends near the image centre" in text and "(16.0, 13.9) px" in text and "behind red" in text
    assert "Under `ideal` the belief ends at the image edge (u = 33.9 px" in text
    assert "Neither condition meets our own bar" in text
    assert "pursuit reproduced under `thesis`, not reproduced under `ideal`" in text
    tables, checks = _focus_tables(final_px=3.0, spread=0.0, unseen=4.0)
    runs_by = {c: {"focus_static_invisible_red": [_log((24.0, 16.0), (42.0, 16.0))]} for c in ("thesis", "ideal")}
    text = C.focus(tables, checks, runs_by)
    assert "**Reaching a static ball: not reproduced under either condition.**" in text
    assert "**Seeds do not vary under `thesis`.**" in text
    assert "between the centre and the edge" in text and "behind red" not in text
    assert "within our bar under `thesis` and `ideal`" in text


def test_replay_focus_draws_into_an_image():
    import matplotlib.pyplot as plt

    class Image:
        value = b""

    image, before = Image(), plt.get_fignums()
    C.replay_focus(0.5, 0.1, 6e-3, 0.06, "mean", "ideal", length=20, image=image)
    assert image.value.startswith(b"\x89PNG") and plt.get_fignums() == before  # drawn, and no figure left open


# --- notebook 04 -----------------------------------------------------------------------------------------------


def _shift_checks(reached_third: bool, turned_third: bool = True) -> pd.DataFrame:
    rows = []
    for c in ("thesis", "ideal"):
        for seed in range(2):
            for phase, att, after in ((0, 0, 68), (1, 1, None), (2, 0, 93 if reached_third or c == "ideal" else None)):
                turned = turned_third or phase != 2 or c == "ideal"
                rows.append(
                    {
                        "condition": c,
                        "trial": "shift_static_visible",
                        "seed": seed,
                        "phase": phase,
                        "attended": att,
                        "r_end_px": 0.5 if after else 3.4,
                        "reached_after": after,
                        "turned": turned,
                    }
                )
    return pd.DataFrame(rows)


def test_shifts():
    original = pd.DataFrame(
        {
            "trial": "shift_static_visible",
            "phase": [0, 1, 2],
            "attended": [0, 1, 0],
            "r_end_px": [0.7, 6.2, 0.6],
            "reached_after": [72, None, 94],
            "turned": True,
        }
    )
    text = C.shifts(_shift_checks(reached_third=True), original)
    assert "Static, both in view (Fig. 5.7): reproduced under both conditions." in text
    assert (
        "In the first phase red is reached after 68 steps under `thesis` and 68 under `ideal` (original: after 72"
        in text
    )
    assert "blue is not reached under `thesis` (it ends 3.40 px from the centre)" in text
    assert "in every phase of every trial under `thesis`" in text
    text = C.shifts(_shift_checks(reached_third=False, turned_third=False), original)
    assert "partly reproduced under `thesis`, reproduced under `ideal`" in text
    assert "in all but one phase under `thesis`" in text and "the third phase of the both-in-view trial" in text


def test_original_shift_checks():
    orig = C.original_shift_checks(["shift_static_visible", "shift_moving"])
    first = orig[(orig.trial == "shift_static_visible") & (orig.phase == 0)].iloc[0]
    assert first.attended == 0 and first.reached_after == 72  # the original log's first reach of red
    assert sorted(orig[orig.trial == "shift_moving"].phase) == [0, 1]


# --- notebook 05 -----------------------------------------------------------------------------------------------


def _t51(forget: float = 24.1, opm_closest: float = 0.53) -> pd.DataFrame:
    """Table 5.1 of one condition: ten seeds per cell; mean mode forgets the unseen ball (`forget` px)."""
    thesis = {
        "reach_error": (2.52, 1.84, 24.67, 10.63),
        "reach_time": (45, 107, 64, 100),
        "reach_stability": (0.82, 0.55, 6.78, 2.84),
        "perception_error_other": (5.17, 22.37, 4.73, 0.09),
        "opm": (0.38, 0.12, 0.29, 0.69),
    }
    ours = {
        "reach_error": (0.77, 1.60, 0.74, 1.30),
        "reach_time": (47, 91, 59, 98),
        "reach_stability": (0.31, 0.24, 0.17, 0.22),
        "perception_error_other": (8.4, forget, 0.41, 8.43),
        "opm": (0.82, 0.47, 4.7, opm_closest),
    }
    rows = []
    for i, (mode, vis) in enumerate(analysis.TABLE_5_1_RUNS):
        for metric in analysis.TABLE_5_1:
            mean = ours.get(metric, (0.1,) * 4)[i]
            rows.append(
                {
                    "run": f"{mode}, {vis}",
                    "mode": mode,
                    "scenario": vis,
                    "metric": metric,
                    "ours_mean": mean,
                    "ours_sd": 0.01,
                    "n": 10,
                    "defined": "10/10",
                    "thesis": thesis.get(metric, (np.nan,) * 4)[i],
                    "original_log": np.nan,
                    "ours_vector_mean": mean,
                    "ours_vector_sd": 0.01,
                    "n_vector": 10,
                    "original_vector": 1.0,
                }
            )
    return pd.DataFrame(rows)


def test_modes():
    t51s = {"thesis": _t51(), "ideal": _t51(forget=8.47, opm_closest=0.3)}
    t51 = analysis.by_condition(t51s)
    claims = analysis.by_condition({c: analysis.claims_modes(t) for c, t in t51s.items()})
    runs_by = {"thesis": {"modes_invisible_mean": [_log((15.9, 14.0), (42.0, 16.7))]}}
    text = C.modes(t51, claims, runs_by)
    assert text.startswith("*This run: 10 seeds per cell and condition.*")
    forget = claims[(claims.condition == "thesis") & claims.claim.str.startswith("mean mode forgets")].iloc[0]
    # thesis's effect 22.37 - 0.09 = 22.28 px; ours 24.1 - 8.43 (ratio 0.70) and 8.47 - 8.43 (ratio 0.002)
    assert '"Mean mode forgets the unseen ball, closest keeps it": reproduced under `thesis`, sign only under' in text
    assert f"at {C.pct(forget.effect_ratio)} of the thesis's effect" in text and "24.1 px in mean mode" in text
    assert "(thesis 22.37 vs 0.09 px)" in text and "near the image centre, at (15.9, 14.0) px" in text
    # OPM 0.69 - 0.12 in the thesis; ours 0.53 - 0.47: beyond the spread (sd 0.01) at a tenth of the size
    assert '"Closest has the higher object permanence": sign only under `thesis`, not reproduced under `ideal`' in text
    assert "the opposite order" in text and "visible < invisible holds in both modes" in text
    t51s["thesis"] = _t51(forget=8.0)
    claims = analysis.by_condition({c: analysis.claims_modes(t) for c, t in t51s.items()})
    text = C.modes(analysis.by_condition(t51s), claims, runs_by)
    assert '"Mean mode forgets the unseen ball, closest keeps it": not reproduced under `thesis`' in text


# --- notebook 06 -----------------------------------------------------------------------------------------------


def _ratio_sweep(opm_thesis) -> pd.DataFrame:
    rows = []
    for c, opms in (("thesis", opm_thesis), ("ideal", (4.0, 4.0, 3.6, 3.4, 1.3))):
        for m, opm, other in zip(analysis.RATIOS, opms, (10.4, 13.7, 22.2, 22.5, 23.7)):
            for seed in range(3):
                rows.append(
                    {
                        "condition": c,
                        "m": m,
                        "seed": seed,
                        "opm": opm + 0.01 * seed,
                        "reach_error": 0.6,
                        "perception_error": 0.3 + 0.01 * seed,
                        "perception_error_other": other,
                    }
                )
    return pd.DataFrame(rows)


def test_ratios():
    df = _ratio_sweep((0.54, 0.70, 0.77, 0.95, 1.67))
    claims = analysis.by_condition({c: analysis.claims_ratios(d) for c, d in df.groupby("condition")})
    text = C.ratios(df, claims)
    combined = claims[claims.metric == "all of the above"].set_index("condition").verdict
    assert text.startswith("*This run: 3 seeds per ratio and condition.*")
    assert f"**{_cap(C.under({c: combined[c] for c in ('thesis', 'ideal')}))}.**" in text
    assert "OPM rises steadily with the mean ratio, 0.550, 0.710, 0.780, 0.960, 1.68" in text
    assert "rises from 10.4 to 23.7 px" in text and "monotone trend in m" in text
    df = _ratio_sweep((0.54, 0.90, 0.77, 0.95, 1.67))
    claims = analysis.by_condition({c: analysis.claims_ratios(d) for c, d in df.groupby("condition")})
    text = C.ratios(df, claims)
    assert "OPM changes with the mean ratio" in text and "rises steadily" not in text


# --- notebook 07 -----------------------------------------------------------------------------------------------


def _precision_sweep(alpha1_px: float) -> pd.DataFrame:
    """Every swept value (stride 1) over three seeds: reach fine (0.6 px, 84 steps) except at alpha = 1
    (`alpha1_px` under thesis), the low pi_vis (thesis) and the high pi_vis (ideal)."""
    rows = []
    for c in ("thesis", "ideal"):
        for cell in analysis.sweep_cells():
            ((var, v),) = cell.items()
            err = 0.6
            if var == "alpha" and v == 1.0 and c == "thesis":
                err = alpha1_px
            if var == "pi_vis" and ((v <= 1e-3 and c == "thesis") or (v >= 5e-2 and c == "ideal")):
                err = 25.0
            for seed in range(3):
                rows.append(
                    {
                        "condition": c,
                        var: v,
                        "seed": seed,
                        "trial": "precision_baseline",
                        "status": "ok",
                        "reach_error": err + 0.01 * seed,
                        "reach_time": 84.0,
                        "opm": 0.2 + 0.05 * seed,
                        "perception_error_other": 20.0,
                        "perception_error": 0.4,
                    }
                )
    return pd.DataFrame(rows)


def _precision_tables(df: pd.DataFrame):
    per = {c: d for c, d in df.groupby("condition")}
    claims = analysis.by_condition({c: analysis.claims_precisions(d) for c, d in per.items()})
    return claims, analysis.by_condition({c: analysis.outliers(d) for c, d in per.items()})


def test_precisions():
    df = _precision_sweep(alpha1_px=26.2)
    claims, out = _precision_tables(df)
    text = C.precisions(df, claims, out, {"ideal": 1212.65, "fitted": 67.35})
    assert '"α near 1 makes reach fail": reproduced under `thesis`, not reproduced under `ideal`' in text
    assert "Under `thesis` every seed fails: the median final reach error is 26.2 px" in text
    assert "and so do 5e-4 and 1e-3" in text
    assert "Under `ideal` every seed at π_vis = 0.05 and 0.1 fails" in text and "about 12 and 24" in text
    assert "the fitted blob decoder's gain stays at 0.67 and 1.3" in text
    assert "single-run accidents under both conditions" in text
    df = _precision_sweep(alpha1_px=0.9)
    claims, out = _precision_tables(df)
    text = C.precisions(df, claims, out)
    assert '"α near 1 makes reach fail": not reproduced under either condition' in text
    assert "Under `thesis` no seed fails" in text and "converges to the focus-set mean" not in text


# --- notebook 08 -----------------------------------------------------------------------------------------------


def _as_ideal(values):
    """Per-condition values for F.CONDITIONS from ideal, ideal+vae, ideal+focus, ideal+async and thesis: the
    decoder and encoder-error conditions behave as ideal here, thesis-relax as thesis."""
    ideal, vae, focus, asyn, thesis = values
    by = {"ideal": ideal, "ideal+vae": vae, "ideal+decoder": ideal, "ideal+focus": focus, "ideal+async": asyn,
          "ideal+encoder": ideal, "thesis-relax": thesis, "thesis": thesis}  # fmt: skip
    return [by[c] for c in F.CONDITIONS]


def _factor_tables(lag_vae: float):
    conds = list(F.CONDITIONS)
    cal = pd.DataFrame(
        [
            {
                "statistic": "baseline: relaxation rate (1/step)",
                "original": 0.051,
                **{f"{c} mean": v for c, v in zip(conds, _as_ideal((0.67, 0.008, 0.65, 0.67, 0.0065)))},
            },
            {
                "statistic": "focus_moving: period-2 amplitude (px)",
                "original": 0.057,
                **{f"{c} mean": v for c, v in zip(conds, _as_ideal((0.75, 0.011, 0.76, 0.76, 0.012)))},
            },
            {
                "statistic": "focus_moving: lag-1 autocorrelation",
                "original": 0.92,
                **{f"{c} mean": v for c, v in zip(conds, _as_ideal((-0.96, lag_vae, -0.96, -0.96, lag_vae)))},
            },
        ]
    )
    rows = [
        {
            "quantity": "baseline: reach_time",
            "original": 87.5,
            "original_sd": 9.7,
            **{
                f"{c} {s}": v
                for c, m, sd in zip(
                    conds, _as_ideal((84.2, 81.4, 82.0, 94.2, 91.6)), _as_ideal((0.6, 1.0, 0.0, 6.4, 7.2))
                )
                for s, v in (("mean", m), ("sd", sd), ("n", 10))
            },
        }
    ]
    for q, orig, vals in (
        ("alpha = 1: reach_error", 25.83, (2.9, 25.4, 25.4, 3.8, 26.1)),
        ("pi_vis = 0.0001: reach_error", 15.35, (0.5, 24.7, 11.2, 0.5, 25.8)),
        ("closest, visible: reach_error", 24.67, (0.7,) * 5),
        ("closest, invisible: reach_error", 10.63, (0.8,) * 5),
    ):
        rows.append({"quantity": q, "original": orig, **{f"{c} mean": v for c, v in zip(conds, _as_ideal(vals))}})
    per = {}
    for c in conds:
        vae, focus = c in ("ideal+vae", "thesis-relax", "thesis"), c in ("ideal+focus", "thesis-relax", "thesis")
        per[c] = pd.DataFrame(
            {
                "claim": [
                    "closest mode drifts off the target (visible)",
                    analysis.MODE_CLAIMS[1][0] + " (visible)",
                    analysis.MODE_CLAIMS[2][0] + " (invisible)",
                    analysis.MODE_CLAIMS[4][0] + " (invisible)",
                    "alpha near 1 makes reach fail",
                    "a high pi_vis is unstable",
                    "a low pi_vis fails to adapt",
                ],
                "metric": "m",
                "verdict": [
                    "not reproduced" if vae or focus else "reproduced",
                    "not reproduced",
                    "reproduced",
                    "reproduced" if vae else "not reproduced",
                    "reproduced" if vae or focus else "not reproduced",
                    "not reproduced" if vae else "reproduced",
                    "reproduced" if vae or focus else "not reproduced",
                ],
                "effect_ratio": [0.03, -0.02, 0.7 if vae else 0.04, 0.1 if vae else -9.0, 1.0, 1.0, 1.0],
            }
        )
    gains = pd.DataFrame(
        {"preset": ["focus_moving", "precision_baseline"], "gain": [0.15, 0.081], "gain_ideal": [2.6, 1.46]}
    )
    return cal, pd.DataFrame(rows), F.merge(per), gains


def test_factors():
    calibration = {"model_rate": 0.049, "target_rate": 0.051}
    lams = {"ideal": 1212.65, "calibrated": 67.35}
    text = C.factors(*_factor_tables(lag_vae=0.96), lams, calibration)
    assert "**The moving ball's sawtooth goes away with the calibrated VAE alone.**" in text
    assert "(lag-1 autocorrelation -0.96, amplitude 0.75 px)" in text and "about 2.6" in text
    assert "**The seed spread is asynchronous sensing's alone.**" in text and "84.2 ± 0.6 steps over 10 seeds" in text
    assert "**The unseen ball is forgotten (Table 5.1) because of the calibrated VAE.**" in text
    assert "fail again with either the calibrated VAE or the original-statistics focus sets" in text
    assert "**Lost: closest mode's drift and π_vis's instability.**" in text and "about 12" in text
    assert "**Not brought back by any factor**: mean mode's more stable reach" in text
    assert "equals the original's baseline rate by construction (0.049 against 0.051)" in text
    assert "does not match: the closed-loop relaxation slope" in text
    text = C.factors(*_factor_tables(lag_vae=-0.9), lams, calibration)
    assert "No single factor removes the moving ball's sawtooth" in text and "unlike the original" in text


# --- a notebook, executed -----------------------------------------------------------------------------------


@pytest.mark.slow
def test_notebook_06_conclusions_quote_its_own_tables(tmp_path, monkeypatch):
    """Notebook 06 in profile smoke: its rendered conclusions carry the numbers of the tables it wrote."""
    import papermill as pm

    monkeypatch.setenv("AIFPAPER_PROFILE", "smoke")  # the kernel inherits both
    monkeypatch.setenv("AIFPAPER_BUILD", str(tmp_path / "build"))
    out = tmp_path / "06.ipynb"
    pm.execute_notebook(
        str(ROOT / "notebooks" / "06_mode_ratios.ipynb"),
        str(out),
        kernel_name="python3",
        progress_bar=False,
        cwd=str(ROOT / "notebooks"),
        log_output=False,
    )
    nb = json.loads(out.read_text())
    texts = [
        "".join(o["data"]["text/markdown"])
        for c in nb["cells"]
        if c["cell_type"] == "code"
        for o in c["outputs"]
        if "text/markdown" in o.get("data", {})
    ]
    assert len(texts) == 1
    text = texts[0]
    figures = tmp_path / "build" / "figures"
    df, claims = pd.read_csv(figures / "figB_1_mode_ratios.csv"), pd.read_csv(figures / "claims_B_1.csv")
    assert text.startswith(f"*This run: {df.groupby(['condition', 'm']).seed.nunique().max()} seed")
    opm = df[df.condition == "thesis"].groupby("m").opm.mean()
    assert ", ".join(C.num(x) for x in opm) in text
    other = df[df.condition == "thesis"].groupby("m").perception_error_other.mean()
    assert all(C.num(other.iloc[i]) in text for i in (0, -1))
    combined = claims[claims.metric == "all of the above"].set_index("condition").verdict
    assert f"**{_cap(C.under({c: combined[c] for c in ('thesis', 'ideal')}))}.**" in text
    assert not [o for c in nb["cells"] for o in c.get("outputs", []) if o.get("name") == "stderr"]


def test_which_term_holds_the_belief():
    T = 8
    log = pd.DataFrame({"true_u_0": np.full(T, 18.0), "true_v_0": np.full(T, 16.0), "est_u_0": np.full(T, 16.0),
                        "est_v_0": np.full(T, 16.0), "du_int_0": np.full(T, -0.02), "dv_int_0": np.zeros(T),
                        "du_vis_0": np.full(T, 0.03), "dv_vis_0": np.zeros(T)})  # fmt: skip
    text = M._holds({"thesis": {"modes_visible_closest": [log]}}, "thesis")
    assert "the intention -0.020 px, vision 0.030 px, with the belief 2.0 px from the truth. So vision holds" in text
    assert M._holds({"thesis": {"modes_visible_closest": [log.drop(columns="du_int_0")]}}, "thesis") == ""
    pulled = log.assign(du_int_0=0.04, du_vis_0=-0.01)
    assert "So the intention holds it on the truth." in M._holds({"t": {"modes_visible_closest": [pulled]}}, "t")


# --- the templates (notebooks/templates) -------------------------------------------------------------------------

TEMPLATES = {"03_focus": "focus", "04_shifts": "shifts", "05_modes": "modes", "06_ratios": "ratios",
             "07_precisions": "precisions", "08_factors": "factors", "08_rules": "rules",
             "08_statistics": "statistics"}  # fmt: skip
"""The templates of notebooks 03-08's conclusions and the function of conclusions that fills each."""


def _template_values(monkeypatch) -> dict[str, dict]:
    """The values each function of TEMPLATES passes to its template, on small hand-built tables."""
    seen = {}
    render = C.prose.render

    def spy(name, values, where=None):
        seen[name] = dict(values)
        return render(name, values, where)

    monkeypatch.setattr(C.prose, "render", spy)
    tables, checks = _focus_tables()
    C.focus(tables, checks, {"thesis": {"focus_static_invisible_red": [_log((16.0, 13.9), (42.0, 16.0))]}})
    original = pd.DataFrame({"trial": "shift_static_visible", "phase": [0, 1, 2], "attended": [0, 1, 0],
                             "r_end_px": [0.7, 6.2, 0.6], "reached_after": [72, None, 94], "turned": True})  # fmt: skip
    C.shifts(_shift_checks(reached_third=False), original)
    t51s = {"thesis": _t51(), "ideal": _t51(forget=8.47, opm_closest=0.3)}
    claims = analysis.by_condition({c: analysis.claims_modes(t) for c, t in t51s.items()})
    C.modes(analysis.by_condition(t51s), claims, {})
    df = _ratio_sweep((0.54, 0.70, 0.77, 0.95, 1.67))
    C.ratios(df, analysis.by_condition({c: analysis.claims_ratios(d) for c, d in df.groupby("condition")}))
    df = _precision_sweep(alpha1_px=26.2)
    C.precisions(df, *_precision_tables(df), {"ideal": 1212.65, "fitted": 67.35})
    lams, calibration = {"ideal": 1212.65, "calibrated": 67.35}, {"model_rate": 0.049, "target_rate": 0.051}
    C.factors(*_factor_tables(lag_vae=0.96), lams, calibration)
    C.rules(pd.DataFrame({"condition": ["thesis", "thesis"], "rule": ["attended", "mean"], "reached": ["2/2", "0/2"],
                          "reach_time_median": [20.0, np.nan], "final_radius_px": [0.0, 14.0],
                          "final_believed_radius_px": [0.0, 14.0], "other_drift_px": [0.0, 1.0],
                          "other_path_px": [0.0, 2.0]}))  # fmt: skip
    stats = pd.DataFrame({"statistic": ["relaxation_rate", "first_error_median_px", "period2_onset_pi"],
                          "fit": [0.05, 3.6, 0.02], "check": [0.04, 3.1, 0.02], "ideal": [0.69, 0.4, np.nan],
                          "ideal ratio": [13.7, 0.11, np.nan], "thesis": [0.06, 3.0, 0.02],
                          "thesis ratio": [1.2, 0.83, 1.0]})  # fmt: skip
    grid = [{"contrast": 0.5, "width_px": 2.0, "relax_target": 1.0, "relax_other": 3.0, "period2": 3.0,
             "saccade_lag": 3.0, "unattended": 3.0, "loss": 2.6},
            {"contrast": 1.0, "width_px": 4.0, "relax_target": 2.0, "relax_other": 2.0, "period2": 2.0,
             "saccade_lag": 2.0, "unattended": 2.0, "loss": 2.0}]  # fmt: skip
    C.statistics(stats, F.fit_tradeoff(grid))
    return seen


def test_each_template_takes_exactly_the_values_its_function_computes(monkeypatch):
    """Every name a template reads is one its function passes, and every value passed is read."""
    from aifpaper.analysis import prose

    seen = _template_values(monkeypatch)
    assert set(seen) == set(TEMPLATES)
    for name, values in seen.items():
        assert prose.reads(name) == set(values), name
        assert f"conclusions.{TEMPLATES[name]}" in prose.source(name).split("#}")[0], name  # its header: its function


def test_a_template_without_its_values_is_an_error():
    import jinja2

    from aifpaper.analysis import prose

    for name in TEMPLATES:
        with pytest.raises(jinja2.exceptions.UndefinedError):
            prose.render(name, {})
