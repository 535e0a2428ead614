"""The notebooks' conclusions, written from the tables of the run that shows them.

Each notebook ends with what matches the thesis and what does not. The text is rendered as Markdown from
the DataFrames the notebook computed (metrics, checks, claims), so that a rerun in another profile or with
other parameters never shows prose that contradicts its own figures: every measured number of ours comes
from the tables, every verdict word from a `verdict` column (or from the bar stated beside it), and a
sentence whose truth depends on the numbers is written only when they bear it out. Values of the thesis
and of the original logs that the tables do not carry are written by hand. The functions here compute those
values and comparisons; a Jinja2 template per function (notebooks/templates/, analysis.prose) words them.

One function per notebook: simulation (01), vae (02), focus (03), shifts (04), modes (05), ratios (06),
precisions (07), factors, rules and statistics (08); replay_focus is notebook 03's interactive trial.
"""

from __future__ import annotations

import dataclasses
import io
from collections.abc import Iterable, Mapping, Sequence

import numpy as np
import pandas as pd

from .. import reference
from ..metrics import CENTER, REACH_PX
from ..vae.workflow import colour_centroid
from . import prose
from .claims import at
from .focus import FINAL_PX, MAX_REACH_STEPS, PURSUIT_PX, UNSEEN_PX, UNSEEN_WINDOW, shift_checks
from .fragility import FRAGILE, LAST_BIT, counted, is_fragile, twins
from .modes import BAND_SDS, BEST_RATIO, MODE_CLAIMS, belief_terms, in_band_counts
from .precisions import FAIL_PX, failed, rel_spread, sweep_reference
from .prose import decimals, finite, num, pct  # noqa: F401 (pct: re-exported beside num)

NEAR_CENTRE_PX = 4.0
"""A believed position closer than this to the image centre is "near the centre", px."""
EDGE_PX = 14.0
"""A believed position at least this far from the centre along an axis is "at the image edge", px."""
CLIPPED_PX = float(np.hypot(42.0 - CENTER[0], 42.0 - CENTER[1]))
"""Radial distance of a ball whose two coordinates are clipped at 42 px (camera.clip_px), px."""


# --- formatting --------------------------------------------------------------------------------------------


def pm(mean, sd) -> str:
    """Mean and sd as "mean ± sd", the sd to the mean's decimals; the mean alone where the sd is undefined."""
    d = decimals(mean)
    return num(mean, d) if not finite(sd) else f"{num(mean, d)} ± {num(sd, d)}"


def span(values: Iterable, digits: int | None = None) -> str:
    """The range "lo-hi" of the finite values (one number where both print the same), "n/a" without any."""
    v = [float(x) for x in values if finite(x)]
    if not v:
        return "n/a"
    lo, hi = min(v), max(v)
    d = decimals(max(abs(lo), abs(hi))) if digits is None else digits
    a, b = num(lo, d), num(hi, d)
    return a if a == b else f"{a}-{b}"


def printed(x) -> str:
    """A value of the thesis's own tables as printed there (at most its two decimals, no trailing zeros)."""
    return "n/a" if not finite(x) else f"{float(x):g}"


def value(v: float) -> str:
    """A swept parameter value as the notebooks write it: 0.05, 2.5e-3, 1e-4."""
    if not finite(v) or abs(v) >= 0.01 or v == 0:
        return f"{v:g}"
    mantissa, exponent = f"{v:e}".split("e")
    return f"{mantissa.rstrip('0').rstrip('.')}e{int(exponent)}"


def joined(items: Sequence[str], word: str = "and") -> str:
    """The items joined as prose: "a", "a and b", "a, b and c" (`word` instead of "and")."""
    items = list(items)
    return items[0] if len(items) == 1 else f"{', '.join(items[:-1])} {word} {items[-1]}" if items else ""


_WORDS = ("none", "one", "two", "three", "four", "five", "six", "seven", "eight", "nine", "ten")


def _count(n: int) -> str:
    """n in words up to ten."""
    return _WORDS[n] if n < len(_WORDS) else str(n)


def _cap(s: str) -> str:
    return s[:1].upper() + s[1:]


def under(verdicts: Mapping[str, str]) -> str:
    """Verdicts per condition in words: "reproduced under both conditions", "reproduced under `thesis`,
    not reproduced under `ideal`"."""
    groups: dict[str, list[str]] = {}
    for c, v in verdicts.items():
        groups.setdefault(str(v), []).append(f"`{c}`")
    if len(groups) == 1 and len(verdicts) > 1:
        v = next(iter(groups))
        return f"{v} under {_all(verdicts, len(verdicts), v == 'not reproduced')}"
    return ", ".join(f"{v} under {joined(cs)}" for v, cs in groups.items())


def _all(conds: Sequence[str], n: int, negated: bool = False) -> str:
    """Conditions in words: "both conditions" / "every condition" ("either" / "any" when `negated`) where they
    are all n of the run's, else their names."""
    if len(conds) < n or n < 2:
        return joined([f"`{c}`" for c in conds])
    if negated:
        return "either condition" if n == 2 else "any condition"
    return "both conditions" if n == 2 else "every condition"


def _trend(values: Sequence[float]) -> str:
    """The word "rises" / "falls" when the values do so strictly from each to the next, else ""."""
    d = np.diff(np.asarray(values, dtype=float))
    if len(d) and np.isfinite(d).all():
        return "rises" if (d > 0).all() else "falls" if (d < 0).all() else ""
    return ""


def _where(u: float, v: float) -> str:
    """Where a believed position (px) lies in the image: near the centre, at the edge, or in between."""
    if np.hypot(u - CENTER[0], v - CENTER[1]) < NEAR_CENTRE_PX:
        return "near the image centre"
    if max(abs(u - CENTER[0]), abs(v - CENTER[1])) >= EDGE_PX:
        return "at the image edge"
    return "between the centre and the edge"


def _xy(u: float, v: float) -> str:
    return f"({num(u, 1)}, {num(v, 1)}) px"


# --- table access ------------------------------------------------------------------------------------------


def _rows(df: pd.DataFrame, **where) -> pd.DataFrame:
    """The rows of df whose columns equal the given values (float columns: within claims.at's tolerance)."""
    mask = np.ones(len(df), dtype=bool)
    for col, v in where.items():
        if col not in df:
            return df.iloc[:0]
        mask &= at(df[col], v) if isinstance(v, float) else (df[col] == v).to_numpy()
    return df[mask]


def _get(df: pd.DataFrame, col: str, **where) -> float:
    """df[col] in the first row matching `where`, as a float (NaN where there is none)."""
    r = _rows(df, **where)
    return float(pd.to_numeric(r[col], errors="coerce").iloc[0]) if len(r) and col in r else np.nan


def _word(df: pd.DataFrame, col: str, **where) -> str:
    """df[col] in the first row matching `where`, as text ("" where there is none)."""
    r = _rows(df, **where)
    return "" if r.empty or col not in r or pd.isna(r[col].iloc[0]) else str(r[col].iloc[0])


FRAGILE_TAG = f" ({FRAGILE})"
"""Appended to a verdict that differs on the perturbed replicate (analysis.fragility)."""


def _flag(df: pd.DataFrame, col: str, **where) -> bool:
    return is_fragile(_word(df, col, **where))


def _verdict(df: pd.DataFrame, col: str = "verdict", **where) -> str:
    """_word(df, col, **where) with FRAGILE_TAG where that verdict is fragile (its flag: the `fragile` column
    for a claims table's `verdict`, "<col> fragile" for a condition's column of factors.verdicts). So a fragile
    verdict never equals a plain one, and no sentence counts it as one."""
    v = _word(df, col, **where)
    return v + FRAGILE_TAG if v and _flag(df, twins(col)[1], **where) else v


def _plain(v: str) -> str:
    """A verdict without FRAGILE_TAG."""
    return v.removesuffix(FRAGILE_TAG)


def fragile(claims: pd.DataFrame, cols: Sequence[str] = ("verdict",)) -> str:
    """The verdicts of a table marked by analysis.mark_fragile that differ on the perturbed replicate, as a
    Markdown bullet ("" where the table was not checked). cols: its verdict columns ("verdict" of a claims
    table, whose rows name their condition; the condition columns of factors.verdicts)."""
    if "fragile" not in claims:
        return ""
    found, n = [], 0
    for r in claims.to_dict("records"):
        for col in cols:
            if pd.isna(r.get(col)) or r.get(col) == "":
                continue
            n += 1
            if col != "verdict":
                where = f" under `{col}`"
            elif "condition" in r:
                where = f" under `{r['condition']}`"
            else:  # notebook 09's rows: K objects, a layout
                where = "".join(f", {k} = {r[k]}" if k == "K" else f", {r[k]}" for k in ("K", "layout") if k in r)
                where = f" ({where[2:]})" if where else ""
            twin, flag = twins(col)
            if is_fragile(r.get(flag)):
                found.append(f'"{r["claim"]}"{where} ({r[col]}; {r[twin]} on the replicate)')
    text = (
        f"* **Fragile verdicts: {_count(len(found))} of {_count(n)}.** Every verdict was decided again on a "
        f"replicate with the same trials and seeds and every step's VJP × (1 + {LAST_BIT - 1:.0e}) (the last bit "
        "of float32)".replace("e-0", "e-")
    )
    if not found:
        return text + ": none changed."
    return text + f". These changed, are marked {FRAGILE}, and count toward no verdict: {joined(found)}."


def _conditions(df: pd.DataFrame) -> list[str]:
    """The conditions of a table, `thesis` (the figures' condition) first, the others in their order."""
    conds = list(dict.fromkeys(df["condition"]))
    return sorted(conds, key=lambda c: c != "thesis")


def _numbers(s: pd.Series) -> pd.Series:
    return pd.to_numeric(s, errors="coerce")


def _last(runs_by: Mapping, condition: str, name: str, k: int) -> tuple[float, float, float, float] | None:
    """(believed u, v, true u, v) of object k at the last step of seed 0's log of `name`, px."""
    logs = runs_by.get(condition, {}).get(name) or []
    if not logs:
        return None
    row = logs[0].iloc[-1]
    return tuple(float(row[f"{w}_{c}_{k}"]) for w in ("est", "true") for c in "uv")


# --- notebook 01 -------------------------------------------------------------------------------------------

ORIGINAL_REVERSALS = (66, 241, 411, 573)
"""Rows of the original moving-ball log ex5 where the balls reverse."""


def reversals(trajectory: Mapping) -> np.ndarray:
    """Steps (1-based) at which the first ball of a world.trajectory turns back along y."""
    y = np.asarray(trajectory["positions"], dtype=float)[:, 0, 1]
    d = np.sign(np.diff(y))
    return np.flatnonzero(d[1:] != d[:-1]) + 2


def simulation(summary: Mapping, trajectory: Mapping) -> str:
    """Notebook 01: the world against the original. summary: dataset.summary of the sampled frames;
    trajectory: world.trajectory of the moving balls. Worded by notebooks/templates/01_simulation.md.j2."""
    turns = reversals(trajectory)
    orig_gap = float(np.diff(ORIGINAL_REVERSALS).mean())
    gap = float(np.diff(turns).mean()) if len(turns) > 1 else None
    values = {
        "turns": [int(t) for t in turns], "steps": len(trajectory["t"]), "gap": gap, "orig_gap": orig_gap,
        "alike": gap is not None and abs(gap - orig_gap) <= 0.1 * orig_gap,
        "dt": float(np.diff(trajectory["t"][:2])[0]), "rows": ", ".join(map(str, ORIGINAL_REVERSALS)),
        "frames": summary["frames"], "out_of_view": summary["any_out_of_view"], "overlapping": summary["overlapping"],
    }  # fmt: skip
    return prose.render("01_simulation", values).rstrip("\n")


# --- notebook 02 -------------------------------------------------------------------------------------------


BALL_CHANNELS = {"red": 0, "blue": 2}
"""The colour channel that picks out each ball in a decoded image."""


def traversal_shifts(images: np.ndarray) -> pd.DataFrame:
    """How far each latent's traversal (chapter4.traversal_images: (L, n, 3, H, W)) moves each ball's decoded
    colour centroid: one row per latent, columns red_u, red_v, blue_u, blue_v (max - min over the values, px;
    NaN where the ball is never drawn)."""
    out = []
    for row in images:
        c = [[colour_centroid(img, ch)[i] for ch in BALL_CHANNELS.values() for i in (0, 1)] for img in row]
        c = pd.DataFrame(c, columns=[f"{b}_{a}" for b in BALL_CHANNELS for a in "uv"])
        out.append(c.max() - c.min())
    return pd.DataFrame(out)


def _traversal_values(shifts: pd.DataFrame) -> dict:
    coords = shifts.columns[:4]
    own = np.array([shifts.iloc[i, i] for i in range(len(coords))])
    cross = np.array([shifts.iloc[i, [j for j in range(len(coords)) if j != i]].max() for i in range(len(coords))])
    free = shifts.iloc[len(coords) :].to_numpy()
    free_max = float(np.nanmax(free)) if free.size and np.isfinite(free).any() else np.nan
    return {
        "separate": bool(np.isfinite(own).all() and (own > 3 * np.nan_to_num(cross, nan=np.inf)).all()),
        "own": span(own), "cross": float(np.nanmax(cross)), "free_max": free_max if finite(free_max) else None,
    }  # fmt: skip


def _prior_values(err: Mapping, card: Mapping, prior: pd.DataFrame) -> dict:
    (thesis, tvar), (ours, ovar) = ((c, float(c.rsplit("_", 1)[-1])) for c in (prior.columns[0], prior.columns[-1]))
    tm, tp = prior.loc["mean_px", thesis], prior.loc["p95_px", thesis]
    frames = card.get("dataset", {}).get("train", {}).get("n_frames")
    return {
        "tvar": f"{tvar:g}", "ovar": f"{ovar:g}", "t_std": prior.loc["posterior_std_px", thesis],
        "o_std": prior.loc["posterior_std_px", ours], "untied": max(tm) > 1.0, "tm": list(tm), "tp": list(tp),
        "o_mean": span(prior.loc["mean_px", ours]), "o_p95": span(prior.loc["p95_px", ours]),
        "frames": int(frames) if finite(frames) else None, "var_coord": f"{card.get('prior_var_coord', np.nan):g}",
        "epochs_run": card.get("epochs_run"),
        "means": span([p["mean"] for p in err["per_ball"]]), "p95s": span([p["p95"] for p in err["per_ball"]]),
        "free": card.get("prior_var_free", np.nan), "free_g": f"{card.get('prior_var_free', np.nan):g}",
    }  # fmt: skip


def _intention_values(intentions: Mapping) -> dict:
    px = np.asarray(intentions["pixels"], dtype=float)
    red, blue = (colour_centroid(intentions["images"][0], ch)[2] for ch in BALL_CHANNELS.values())
    return {"red_at": _xy(*px[0, 0]), "blue_at": _xy(*px[0, 1]), "red": red, "blue": blue,
            "behind": bool(np.hypot(*(px[0, 1] - px[0, 0])) < NEAR_CENTRE_PX)}  # fmt: skip


def vae(err: Mapping, card: Mapping, prior: pd.DataFrame, intentions: Mapping, traversal: np.ndarray) -> str:
    """Notebook 02: the VAE of this run against the thesis. Worded by notebooks/templates/02_vae.md.j2.

    err: vae.coordinate_errors on the held-out frames; card: the model's card; prior: the shipped card's
    prior-variance comparison (rows mean_px, p95_px, posterior_std_px; columns thesis_var_<v>, ours_var_<v>);
    intentions: vae.mean_intentions; traversal: the traversal images (chapter4.traversal_images).
    """
    from ..vae import HELD_OUT

    means, p95s = [p["mean"] for p in err["per_ball"]], [p["p95"] for p in err["per_ball"]]
    seconds = float(card.get("wall_time_s", np.nan))
    values = {
        "description": card.get("description", "n/a"), "held_out": HELD_OUT["n_frames"], "means": means,
        "p95s": p95s, "thesis_bar": all(finite(p) and p < 2.0 for p in p95s),
        "our_bar": all(finite(m) and m <= 1.0 for m in means) and all(finite(p) and p <= 2.0 for p in p95s),
        "took": f"{num(seconds / 60, sig=2)} minutes" if seconds >= 60 else f"{num(seconds, 0)} s",
        "decoder_params": card.get("params", {}).get("decoder", 0),
        "prior": _prior_values(err, card, prior), "trav": _traversal_values(traversal_shifts(traversal)),
        "mi": _intention_values(intentions),
    }  # fmt: skip
    return prose.render("02_vae", values).rstrip("\n")


# --- notebook 03 -------------------------------------------------------------------------------------------

_STATIC = (
    "focus_static_visible_red",
    "focus_static_invisible_red",
    "focus_static_visible_blue",
    "focus_static_invisible_blue",
)
_INVISIBLE = ("focus_static_invisible_red", "focus_static_invisible_blue")


def _col(checks: pd.DataFrame, c: str, trial: str, name: str) -> pd.Series:
    """One column of a checks table for one condition and trial, as numbers."""
    return _numbers(_rows(checks, condition=c, trial=trial)[name])


def _ours(tables: pd.DataFrame, c: str, trial: str, metric: str) -> tuple[float, float]:
    """(mean, sd) over seeds of one metric of a versus_original table."""
    where = {"condition": c, "trial": trial, "metric": metric}
    return _get(tables, "ours_mean", **where), _get(tables, "ours_sd", **where)


def _focus_reach(tables: pd.DataFrame, checks: pd.DataFrame, conds: list[str]) -> dict:
    static = [t for t in _STATIC if t in set(checks.trial)]
    verdicts, said = {}, []
    for c in conds:
        rs = [_col(checks, c, t, "reach_steps") for t in static]
        fs = [_col(checks, c, t, "final_px") for t in static]
        ok = all(r.median() <= MAX_REACH_STEPS and f.median() <= FINAL_PX for r, f in zip(rs, fs))
        verdicts[c] = "reproduced" if ok else "not reproduced"
        k, n = sum(int((r <= MAX_REACH_STEPS).sum()) for r in rs), sum(len(r) for r in rs)
        said.append({"c": c, "k": k, "n": n, "steps": span([r.mean() for r in rs], 0),
                     "ends": span([f.mean() for f in fs])})  # fmt: skip
    return {
        "under": under(verdicts), "said": said, "reach_px": REACH_PX, "max_steps": MAX_REACH_STEPS,
        "final_px": FINAL_PX, "orig": [_get(tables, "original", trial=t, metric="reach_time") for t in _STATIC],
        "orig_ends": span(_get(tables, "original", trial=t, metric="reach_error") for t in static),
    }  # fmt: skip


def _focus_spread(tables: pd.DataFrame, checks: pd.DataFrame, conds: list[str]) -> dict:
    invisible = [t for t in _INVISIBLE if t in set(checks.trial)]
    stats = {c: [_ours(tables, c, t, "reach_time") for t in invisible] for c in conds}
    balls = ["red" if "red" in t else "blue" for t in invisible]
    first, *rest = conds
    rows = []
    for c in rest:
        exact = all(finite(s) and s == 0 for _, s in stats[c])
        defined = any(finite(m) for m, _ in stats[c])
        rows.append({"c": c, "exact": [m for m, _ in stats[c]] if exact else None,
                     "pms": [pm(m, s) for m, s in stats[c]] if defined else None})  # fmt: skip
    return {
        "measured": any(finite(s) for _, s in stats[first]),
        "varies": any(finite(s) and s > 0 for _, s in stats[first]),
        "first": [{"pm": pm(m, s) if finite(m) else None, "ball": b} for (m, s), b in zip(stats[first], balls)],
        "rest": rows,
    }


def _focus_unseen(tables: pd.DataFrame, checks: pd.DataFrame, runs_by: Mapping, conds: list[str]) -> dict:
    trial = "focus_static_invisible_red"
    worst = {c: _col(checks, c, trial, "unseen_max_err_px").median() for c in conds}
    ok = [c for c in conds if worst[c] <= UNSEEN_PX]
    first = conds[0]
    err = {c: _ours(tables, c, trial, "perception_error_other")[0] for c in conds}
    ends = []
    for c in conds:
        last = _last(runs_by, c, trial, 1)
        at = {"where": _where(*last[:2]), "xy": _xy(*last[:2]), "u": last[0], "true_u": last[2]} if last else None
        ends.append({"c": c, "err": err[c], "worst": worst[c], "last": at})
    return {
        "ok": ok, "leaves": _col(checks, first, trial, "other_leaves_at").median(), "ends": ends,
        "orig_err": _get(tables, "original", trial=trial, metric="perception_error_other"),
        "unseen_px": f"{UNSEEN_PX:g}", "window": UNSEEN_WINDOW,
    }  # fmt: skip


def _focus_pursuit(tables: pd.DataFrame, checks: pd.DataFrame, lams: Mapping | None, conds: list[str]) -> dict:
    trial = "focus_moving"
    after = {c: _col(checks, c, trial, "mean_px_after_reach").median() for c in conds}
    verdicts = {c: "reproduced" if after[c] <= PURSUIT_PX else "not reproduced" for c in conds}
    first = conds[0]
    rt = {c: _ours(tables, c, trial, "reach_time") for c in conds}
    orig = _get(tables, "original", trial=trial, metric="reach_time")
    gain = None
    if lams and "ideal" in conds and rt["ideal"][0] > rt[first][0]:
        from ..stability import preset_gains

        gain = {m: _get(preset_gains(lams[m], [trial]), "gain", preset=trial) for m in ("ideal", "calibrated")}
    return {
        "under": under(verdicts), "pursuit_px": f"{PURSUIT_PX:g}", "orig": orig, "gain": gain,
        "after": [{"c": c, "px": after[c] if finite(after[c]) else None} for c in conds],
        "later": all(finite(m) and m > orig for m, _ in rt.values()),
        "takes": [{"c": c, "pm": pm(*rt[c]) if finite(rt[c][0]) else None} for c in conds],
    }  # fmt: skip


def _focus_opm(tables: pd.DataFrame, conds: list[str]) -> dict:
    trial = "focus_static_visible_red"
    opm = {c: _ours(tables, c, trial, "opm") for c in conds}
    errors = [_ours(tables, c, trial, "perception_error_other")[0] for c in conds]
    orig = _get(tables, "original", trial=trial, metric="opm")
    return {
        "pms": [{"c": c, "pm": pm(*opm[c])} for c in conds], "orig": orig, "errors": span(errors),
        "unstable": max(errors) < 1.0 and max(m for m, _ in opm.values()) > 2 * orig,
    }  # fmt: skip


def focus(tables: pd.DataFrame, checks: pd.DataFrame, runs_by: Mapping, lams: Mapping | None = None) -> str:
    """Notebook 03 (§5.1): reaching a static ball, the seed spread, the unseen ball, pursuit and OPM. Worded by
    notebooks/templates/03_focus.md.j2.

    tables: analysis.versus_original per condition and trial; checks: analysis.focus_checks per condition and
    trial; runs_by: the logs (where the belief about the unseen ball ends); lams: stability.model_lambdas (the
    per-step visual gains), optional. The verdicts are notebook 03's bars (analysis.focus) on the medians over seeds.
    """
    conds = _conditions(checks)
    trials = set(checks.trial)
    static = bool(trials & set(_STATIC))
    values = {
        "seeds": span(checks.groupby(["condition", "trial"]).seed.nunique(), 0), "first": conds[0],
        "reach": _focus_reach(tables, checks, conds) if static else None,
        "spread": _focus_spread(tables, checks, conds) if static else None,
        "unseen": _focus_unseen(tables, checks, runs_by, conds) if "focus_static_invisible_red" in trials else None,
        "pursuit": _focus_pursuit(tables, checks, lams, conds) if "focus_moving" in trials else None,
        "opm": _focus_opm(tables, conds) if "focus_static_visible_red" in trials else None,
    }  # fmt: skip
    return prose.render("03_focus", values).rstrip("\n")


def replay_focus(
    alpha: float,
    beta: float,
    pi_vis: float,
    k: float,
    mode: str,
    condition: str,
    length: int | None = None,
    name: str = "focus_static_invisible_red",
    image=None,
) -> None:
    """Run one trial of preset `name` with the given precisions (alpha, beta, pi_vis: 1; k: 1/step), one
    fixed intention mode and a condition, `length` steps (default: the preset's), and draw its positions
    (plots.positions) into `image`, an ipywidgets.Image, or inline without one; nothing is saved."""
    import matplotlib.pyplot as plt

    from .. import plots
    from ..agent import ModeSchedule
    from ..trial import presets, run_trials

    spec = presets[name]
    params = dataclasses.replace(spec.params, alpha=alpha, beta=beta, pi_vis=pi_vis, k=k)
    spec = dataclasses.replace(
        spec, params=params, modes=ModeSchedule.fixed(mode), condition=condition, length=length or spec.length
    )
    (log,) = run_trials([spec], progress=False)
    title = f"{name}, {condition}: alpha {alpha:g}, beta {beta:.3g}, pi_vis {pi_vis:.2g}, k {k:g}, {mode} mode"
    fig = plots.positions(log, title=title)
    if image is not None:
        # Into an Image widget rather than interact's Output area: a notebook executed by nbclient (papermill)
        # can hang when an Output widget receives output, because nbclient then writes to the kernel mid-cell.
        png = io.BytesIO()
        fig.savefig(png, format="png", dpi=80, bbox_inches="tight")
        plt.close(fig)
        image.value = png.getvalue()


# --- notebook 04 -------------------------------------------------------------------------------------------

_SHIFTS = ("shift_static_visible", "shift_static_invisible", "shift_static_invisible_toggle", "shift_moving")
"""The attention-shift trials, in the order notebook 04 speaks of them (04_shifts.md.j2 names them)."""


def original_shift_checks(names: Iterable[str]) -> pd.DataFrame:
    """analysis.shift_checks on the original log of each attention-shift preset, with the phases of the
    preset's timer (the original logs keep no attended column that shifts): columns trial, phase, attended,
    r_start_px, r_end_px, reached_after, turned ..."""
    from ..trial import presets

    out = {}
    for name in names:
        spec = presets[name]
        log = reference.load(spec.reference).copy()
        # The original reaches red in the row where the timer turns (row 99 of the alternating run): its rows
        # are counted as the step the timer acts on, one later than ours, so that reach stays in red's phase.
        log["attended"] = [spec.attention.timer_index(s, len(spec.scene.balls)) for s in range(len(log))]
        log.attrs["seed"] = 0
        out[name] = shift_checks([log])
    return pd.concat(out, names=["trial"]).reset_index(0).reset_index(drop=True)


def _phases(checks: pd.DataFrame, **where) -> dict[int, dict]:
    """Per phase: attended ball, seeds, seeds that reached it, median steps into the phase, median end distance."""
    out = {}
    for ph, g in _rows(checks, **where).groupby("phase", sort=True):
        after = _numbers(g["reached_after"])
        out[int(ph)] = {
            "attended": int(g["attended"].iloc[0]),
            "n": len(g),
            "reached": int(after.notna().sum()),
            "after": after.median(),
            "r_end": float(_numbers(g["r_end_px"]).median()),
            "turned": int(g["turned"].astype(bool).sum()),
        }
    return out


def _phase_values(ph: int, ours: Mapping[str, dict], orig: dict | None) -> dict:
    """One attention phase: the attended ball, the conditions that reach it and those that do not, the original."""
    from ..plots import name

    return {
        "ph": ph, "ball": name(next(iter(ours.values()))["attended"]), "orig": orig,
        "hit": [s | {"c": c} for c, s in ours.items() if s["reached"]],
        "miss": [s | {"c": c} for c, s in ours.items() if not s["reached"]],
    }  # fmt: skip


def _shift_verdict(targets: list[int], ours: Mapping[int, dict]) -> str:
    """reproduced: the attended ball is reached, in most seeds, in every phase `targets` where the original
    reached it; partly reproduced: in some of them."""
    if not targets:
        return "undecided"
    hit = [ph for ph in targets if ph in ours and ours[ph]["reached"] > ours[ph]["n"] / 2]
    return "reproduced" if len(hit) == len(targets) else "partly reproduced" if hit else "not reproduced"


def _shift_notes(trial: str, ph: int, ours: Mapping[str, dict], orig: dict | None) -> dict:
    """What the out-of-view trial's blue phase and return to red show, where the numbers show it: "blue" (the
    camera turns toward the unseen blue ball but does not reach it), "red" (`thesis` does not turn back), or
    None; with whether the original reached the ball and whether `thesis` is among the conditions."""
    note = None
    if trial == "shift_static_invisible":
        if ph == 1 and all(s["turned"] == s["n"] and not s["reached"] for s in ours.values()):
            note = "blue"
        elif ph == 2 and "thesis" in ours and ours["thesis"]["turned"] == 0:
            note = "red"
    return {"note": note, "orig_reached": bool(orig and orig["reached"]), "thesis": "thesis" in ours}


def shifts(checks: pd.DataFrame, original: pd.DataFrame | None = None) -> str:
    """Notebook 04 (§5.2): does the camera turn toward, and reach, the newly attended ball, phase by phase,
    against the original log's phases (see _shift_verdict). Worded by notebooks/templates/04_shifts.md.j2.

    checks: analysis.shift_checks per condition and trial; original: original_shift_checks of the same trials
    (computed when None).
    """
    conds = _conditions(checks)
    trials = [t for t in _SHIFTS if t in set(checks.trial)]
    original = original_shift_checks(trials) if original is None else original
    ours = {c: {t: _phases(checks, condition=c, trial=t) for t in trials} for c in conds}
    orig = {t: _phases(original, trial=t) for t in trials}
    turns, misses = [], []
    for c in conds:
        bad = [(t, ph, s) for t in trials for ph, s in ours[c][t].items() if s["turned"] < s["n"]]
        turns.append({"c": c, "bad": len(bad), "words": _count(len(bad))})
        misses += [{"c": c, "trial": t, "ph": ph, "turned": s["turned"], "n": s["n"]} for t, ph, s in bad]
    per = []
    for t in trials:
        targets = [ph for ph, s in orig[t].items() if s["reached"]]
        phases = []
        for ph in sorted(set().union(*(ours[c][t] for c in conds))):
            here = {c: ours[c][t][ph] for c in conds if ph in ours[c][t]}
            phases.append(_phase_values(ph, here, orig[t].get(ph)) | _shift_notes(t, ph, here, orig[t].get(ph)))
        per.append({"trial": t, "under": under({c: _shift_verdict(targets, ours[c][t]) for c in conds}),
                    "phases": phases})  # fmt: skip
    values = {
        "seeds": span(checks.groupby(["condition", "trial"]).seed.nunique(), 0), "turns": turns, "misses": misses,
        "trials": per,
    }  # fmt: skip
    return prose.render("04_shifts", values).rstrip("\n")


# --- notebook 05 -------------------------------------------------------------------------------------------

_DRIFT, _STABLE, _FORGETS, _FORGETS_VECTOR, _OPM = (c[0] for c in MODE_CLAIMS)


def _holds(runs_by: Mapping, condition: str, trial: str = "modes_visible_closest") -> str:
    """Which term holds the believed red on the truth in `trial` (analysis.belief_terms over the second half,
    mean over seeds), as a sentence; "" without the logs or their du/dv columns."""
    logs = runs_by.get(condition, {}).get(trial) or []
    if not logs or "du_int_0" not in logs[0]:
        return ""
    t = pd.DataFrame([belief_terms(lg, 0) for lg in logs]).mean()
    who = "vision" if t.vision_px > 0 > t.intention_px else "the intention" if t.intention_px > 0 else "neither term"
    return (
        f" What holds the belief in `{trial}` under `{condition}` (second half, per step, toward the truth): the "
        f"intention {num(t.intention_px, sig=2)} px, vision {num(t.vision_px, sig=2)} px, with the belief "
        f"{num(t.error_px, sig=2)} px from the truth. So {who} holds it on the truth"
        + (
            ": the closest focus-set row pulls the belief toward a centred red, and our decoder's gradient pulls "
            "it back at this distance, where the original's vision had stopped correcting a belief more than "
            "a few px off."
            if who == "vision"
            else "."
        )
    )


def modes(t51: pd.DataFrame, claims: pd.DataFrame, runs_by: Mapping) -> str:
    """Notebook 05 (§5.3): the claims on Table 5.1. t51: analysis.table_5_1 per condition; claims:
    analysis.claims_modes per condition; runs_by: the logs (where the belief about the unseen ball ends).
    Worded by notebooks/templates/05_modes.md.j2."""
    conds = _conditions(claims)
    first, *rest = conds

    def verdict(name: str, c: str) -> str:
        return _verdict(claims, "verdict", condition=c, claim=name)

    def claim(name: str, c: str, col: str) -> float:
        return _get(claims, col, condition=c, claim=name)

    def cell(c: str, run: str, metric: str, col: str = "ours_mean") -> float:
        return _get(t51, col, condition=c, run=run, metric=metric)

    def pair(name: str, c: str) -> dict:
        return {"c": c, "larger": claim(name, c, "larger_mean"), "smaller": claim(name, c, "smaller_mean")}

    def split(names: list[str]) -> dict:
        v = {c: " / ".join(dict.fromkeys(verdict(n, c) for n in names)) for c in conds}
        return {"under": under(v), "split": any(" / " in x for x in v.values()),
                "reproduced": [c for c in conds if v[c] == "reproduced"]}  # fmt: skip

    name, vec = f"{_FORGETS} (invisible)", f"{_FORGETS_VECTOR} (invisible)"
    v = {c: verdict(name, c) for c in conds}
    last = _last(runs_by, first, "modes_invisible_mean", 1)
    ends = {}
    for c in rest:
        e = [_last(runs_by, c, f"modes_invisible_{m}", 1) for m in ("mean", "closest")]
        where = {_where(*x[:2]) for x in e if x is not None}
        ends[c] = where.pop() if len(where) == 1 and None not in e else None
    thesis = cell(first, "closest, invisible", "perception_error_other", "thesis")
    forget = {
        "under": under(v), "ratios": [{"c": c, "ratio": claim(name, c, "effect_ratio")} for c in conds],
        "thesis": [printed(cell(first, f"{m}, invisible", "perception_error_other", "thesis"))
                   for m in ("mean", "closest")],
        "same": all(verdict(vec, c) == v[c] for c in conds), "vector": pair(vec, first),
        "last": {"where": _where(*last[:2]), "xy": _xy(*last[:2]), "true_xy": _xy(*last[2:])} if last else None,
        "pairs": [pair(name, c) | {"ends": ends.get(c)} for c in conds],
        "loses": claim(name, first, "smaller_mean") > thesis, "thesis_closest": printed(thesis),
    }  # fmt: skip

    name = f"{_OPM} (invisible)"
    v = {c: verdict(name, c) for c in conds}
    opm = {
        "under": under(v), "ratio": claim(name, first, "effect_ratio"),
        "thesis": [printed(cell(first, f"{m}, invisible", "opm", "thesis")) for m in ("closest", "mean")],
        "pairs": [pair(name, c) | {"opposite": _plain(v[c]) == "not reproduced"} for c in conds],
    }  # fmt: skip

    names = [f"{_DRIFT} ({s})" for s in ("visible", "invisible")]
    errs = {
        c: [cell(c, f"{m}, {s}", "reach_error") for m in ("closest", "mean") for s in ("visible", "invisible")]
        for c in conds
    }
    worst = max(max(x[:2]) for x in errs.values())
    drift = split(names) | {
        "ratios": {c: [claim(n, c, "effect_ratio") for n in names] for c in conds}, "errs": errs[first],
        "thesis": [printed(cell(first, f"closest, {s}", "reach_error", "thesis")) for s in ("visible", "invisible")],
        "worst": worst, "small": worst < FAIL_PX, "holds": _holds(runs_by, first) if worst < FAIL_PX else "",
    }  # fmt: skip

    stab = [cell(first, f"{m}, {s}", "reach_stability") for s in ("visible", "invisible") for m in ("mean", "closest")]
    stable = split([f"{_STABLE} ({s})" for s in ("visible", "invisible")]) | {
        "stab": stab, "opposite": stab[0] > stab[1] and stab[2] > stab[3],
    }  # fmt: skip

    runs = [f"{m}, {s}" for m in ("mean", "closest") for s in ("visible", "invisible")]
    times = {
        "ours": span([cell(first, r, "reach_time") for r in runs], 0),
        "thesis": span([cell(first, r, "reach_time", "thesis") for r in runs], 0),
        "order": all(
            cell(first, f"{m}, visible", "reach_time") < cell(first, f"{m}, invisible", "reach_time")
            for m in ("mean", "closest")
        ),
    }
    values = {
        "seeds": span(t51["defined"].astype(str).str.split("/").str[1].astype(int), 0), "first": first,
        "forget": forget, "opm": opm, "drift": drift, "stable": stable, "times": times,
        "band": [{"c": c, "k": k, "n": n} for c, (k, n) in in_band_counts(t51).items()] if "in_band" in t51 else None,
        "band_sds": f"{BAND_SDS:g}", "fragile": fragile(claims),
    }  # fmt: skip
    return prose.render("05_modes", values).rstrip("\n")


# --- notebook 06 -------------------------------------------------------------------------------------------

_METRIC_WORDS = {"opm": "OPM", "perception_error": "perception error"}


_CLAUSES = (
    ("reproduced", "is", "are", "beyond the seed spread in the thesis's direction"),
    ("sign only", "is", "are", "beyond the spread in its direction but not within 0.5-2 times its size"),
    ("direction only", "is", "are", "in its direction but within the spread"),
    ("not reproduced", "goes", "go", "the other way"),
    ("undecided", "is", "are", "undecided (fewer than two seeds)"),
    (FRAGILE, "is", "are", "fragile (another verdict on the perturbed replicate)"),
)
"""Verdict -> how a count of comparisons with it is said (verb for one, for several, what they are)."""
_NAMED = ("reproduced", "not reproduced", FRAGILE)
"""The verdicts whose comparisons are named (when there are at most three)."""


def _comparisons(rows: pd.DataFrame) -> str:
    """How many of the comparisons of m = 0.2 (claims_ratios rows) have each verdict, naming the decided ones."""
    said: dict[str, list[str]] = {}
    for r in rows.itertuples():
        other = r.smaller if r.larger == f"m = {BEST_RATIO:g}" else r.larger
        kind = counted(r.verdict, getattr(r, "fragile", False))
        said.setdefault(kind, []).append(f"{_METRIC_WORDS.get(r.metric, r.metric)} against {other}")
    clauses = []
    for verdict, one, many, words in _CLAUSES:
        found = said.get(verdict, [])
        named = f" ({joined(found)})" if verdict in _NAMED and len(found) <= 3 else ""
        if found:
            clauses.append(f"{_count(len(found))} {one if len(found) == 1 else many} {words}{named}")
    return f" Of the {_count(len(rows))} comparisons of m = {BEST_RATIO:g} with the other ratios, {joined(clauses)}."


def ratios(df: pd.DataFrame, claims: pd.DataFrame) -> str:
    """Notebook 06 (Appendix B.1): is m = 0.2 the best compromise? df: the sweep, one row per (condition, m,
    seed) with the metrics; claims: analysis.claims_ratios per condition. Worded by
    notebooks/templates/06_ratios.md.j2."""
    conds = [c for c in _conditions(claims) if c in set(df.condition)]
    first = "thesis" if "thesis" in conds else conds[0]
    rest = [c for c in conds if c != first]
    cols = ["opm", "perception_error", "perception_error_other", "reach_error"]
    means = df.groupby(["condition", "m"])[cols].mean()
    ms = sorted(df["m"].dropna().unique())

    def series(c: str, metric: str) -> list[float]:
        return [float(means.loc[(c, m), metric]) if (c, m) in means.index else np.nan for m in ms]

    combined = {c: _verdict(claims, "verdict", condition=c, metric="all of the above") for c in conds}
    opm, other, target = (series(first, k) for k in ("opm", "perception_error_other", "perception_error"))
    shown = [num(x) for x in target]
    low = min((s for s in shown if s != "n/a"), key=float, default="n/a")
    others = [x for x, s in zip(target, shown) if s != low]
    rows = _rows(claims, condition=first)
    values = {
        "seeds": span(df.groupby(["condition", "m"]).seed.nunique(), 0), "first": first,
        "head": _cap(under(combined)), "ms": ms, "opm": opm, "trend": _trend(opm), "other": other,
        "other_trend": _trend(other), "other_span": span(other), "low": low,
        "best": [m for m, s in zip(ms, shown) if s == low], "others": span(others) if others else None,
        "comparisons": _comparisons(rows[rows.metric != "all of the above"]),
        "rest": [{"c": c, "opm": series(c, "opm"), "reach": span(series(c, "reach_error"))} for c in rest],
        "no_compromise": all(v == "not reproduced" for v in combined.values()),  # fragile ones: not said
        "fragile": fragile(claims),
    }  # fmt: skip
    for r in values["rest"]:
        r["trend"] = _trend(r["opm"])
    return prose.render("06_ratios", values).rstrip("\n")


# --- notebook 07 -------------------------------------------------------------------------------------------

_SYMBOLS = {"alpha": "α", "beta": "β", "pi_vis": "π_vis", "k": "k"}
_MODEL = {"thesis": "fitted", "thesis-relax": "calibrated", "ideal": "ideal"}
"""Condition -> its VAE, the key of stability.model_lambdas."""
_DECODER = {"fitted": "fitted blob decoder", "calibrated": "calibrated decoder"}
"""The weaker models of _MODEL, by the name the prose gives their decoder."""


def _at_value(df: pd.DataFrame, c: str, var: str, v: float) -> dict | None:
    """Our seeds at one swept value: n, how many failed, median reach error and reach time; None if not run."""
    d = _rows(df, condition=c)
    d = d[at(d[var], v)] if var in d else d.iloc[:0]
    if d.empty:
        return None
    return {
        "n": len(d),
        "failed": int(failed(d).sum()),
        "reach_error": float(_numbers(d["reach_error"]).median()),
        "reach_time": float(_numbers(d["reach_time"]).median()),
    }


def _fails(s: dict | None) -> bool:
    return s is not None and s["failed"] > s["n"] / 2


def _original(var: str, v: float) -> pd.Series | None:
    ref = sweep_reference(var)
    r = ref[at(ref[var], v)]
    return None if r.empty else r.assign(failed=failed(r)).iloc[0]


def _values(df: pd.DataFrame, var: str) -> list[float]:
    return sorted(_numbers(df[var]).dropna().unique()) if var in df else []


def _gain(lams: Mapping | None, c: str, pi_vis: float) -> float:
    """The per-step visual gain of the baseline trial at `pi_vis` under condition c's VAE (NaN without lams)."""
    if not lams or _MODEL.get(c) not in lams:
        return np.nan
    from ..stability import visual_gain
    from ..trial import presets

    p = presets["precision_baseline"].params
    return visual_gain(dataclasses.replace(p, pi_vis=pi_vis), lams[_MODEL[c]])


def _high_pi_values(df: pd.DataFrame, conds: list[str], high: list[float], lams: Mapping | None) -> dict:
    """Per condition: do the runs at the high pi_vis values fail, with the per-step visual gains there."""
    origs = [o for v in high if (o := _original("pi_vis", v)) is not None]
    rows = []
    for c in conds:
        cells = [s for v in high if (s := _at_value(df, c, "pi_vis", v))]
        gains = [_gain(lams, c, v) for v in high]
        base = _at_value(df, c, "pi_vis", 6e-3)
        rows.append({
            "c": c, "k": sum(s["failed"] for s in cells), "n": sum(s["n"] for s in cells), "gains": gains,
            "diverges": all(finite(g) and g > 2 for g in gains), "decoder": _DECODER.get(_MODEL.get(c)),
            "below": all(finite(g) and g < 2 for g in gains), "times": [s["reach_time"] for s in cells],
            "base": base["reach_time"] if base else None,
        })  # fmt: skip
    return {
        "at": [value(v) for v in high], "rows": rows, "as_original": bool(origs) and all(o["failed"] for o in origs),
        "original": span(o["reach_error"] for o in origs),
    }  # fmt: skip


def _k_values(df: pd.DataFrame, conds: list[str], first: str, ref: pd.DataFrame) -> dict:
    """Where k makes reach fail under `first` (against the original's failed k), and the reach at the least k."""
    ks = _values(df, "k")
    bad = [v for v in ks if _fails(_at_value(df, first, "k", v))]
    orig_bad = [value(v) for v in ref.loc[failed(ref), "k"]]
    out: dict = {"bad": [value(v) for v in bad], "orig_bad": orig_bad, "slow": None}
    if bad:
        meds = [_at_value(df, first, "k", v)["reach_error"] for v in bad]
        out |= {
            "tail": bad == ks[ks.index(bad[0]) :] and len(bad) > 1, "meds": span(meds),
            "clipped": all(abs(m - CLIPPED_PX) < 0.05 for m in meds),
            "stronger": bool({value(v) for v in bad if v > 0.06} - set(orig_bad)),
        }  # fmt: skip
    if ks:
        slow = {c: _at_value(df, c, "k", ks[0]) for c in conds}
        base = {c: _at_value(df, c, "k", 0.06) for c in conds}
        o = _original("k", ks[0])
        if any(slow[c] and finite(slow[c]["reach_time"]) for c in conds):
            out["slow"] = {
                "k": value(ks[0]), "orig": o["reach_time"] if o is not None else None,
                "times": [{"c": c, "t": slow[c]["reach_time"] if slow[c] else None} for c in conds],
                "bases": [base[c]["reach_time"] if base[c] else None for c in conds],
            }  # fmt: skip
    return out


def _outlier_values(outliers: pd.DataFrame, conds: list[str]) -> dict | None:
    """The original's outliers: where its one run failed, how often ours fail there; where it reached late, our
    median reach times. None without outliers."""
    if not len(outliers):
        return None
    orig_failed = _numbers(outliers["original_reach_error"]) > FAIL_PX
    bad, late = outliers[orig_failed], outliers[~orig_failed]
    counts = bad["ours_failed"].astype(str).str.split("/", expand=True).astype(int) if len(bad) else None
    k = {c: int(counts[0][bad.condition == c].sum()) if counts is not None else 0 for c in conds}
    n = {c: int(counts[1][bad.condition == c].sum()) if counts is not None else 0 for c in conds}
    quiet = [c for c in conds if not k[c]]
    per = []
    for p, v in dict.fromkeys(zip(late.parameter, late.value)):
        r = late[(late.parameter == p) & at(late.value, v)]
        per.append({
            "sym": _SYMBOLS.get(p, p), "v": value(v), "orig": r.original_reach_time.iloc[0],
            "times": [_get(r, "ours_reach_time_median", condition=c) for c in conds],
        })  # fmt: skip
    return {
        "bad": bool(len(bad)), "accidents": len(quiet) == len(conds), "quiet": _all(quiet, len(conds)),
        "recur": [c for c in conds if k[c]], "fails": [{"c": c, "k": k[c], "n": n[c]} for c in conds],
        "none_fail": not any(k.values()), "any_condition": _all(conds, len(conds), negated=True),
        "cases": [{"sym": _SYMBOLS.get(p, p), "v": value(v)} for p, v in dict.fromkeys(zip(bad.parameter, bad.value))],
        "orig_span": span(bad["original_reach_error"]), "ours_span": span(bad["ours_reach_error_median"]),
        "late": per, "conds": conds,
    }  # fmt: skip


def precisions(df: pd.DataFrame, claims: pd.DataFrame, outliers: pd.DataFrame, lams: Mapping | None = None) -> str:
    """Notebook 07 (§5.4, Appendix B.2): the failure and permanence claims and the original's outliers. Worded by
    notebooks/templates/07_precisions.md.j2.

    df: the sweeps, one row per (condition, swept value, seed); claims: analysis.claims_precisions per
    condition; outliers: analysis.outliers per condition; lams: stability.model_lambdas (per-step visual gains
    at the high pi_vis values), optional.
    """
    conds = _conditions(claims)
    first = "thesis" if "thesis" in conds else conds[0]
    rest = [c for c in conds if c != first]

    def verdicts(claim: str) -> str:
        return under({c: _verdict(claims, "verdict", condition=c, claim=claim) for c in conds})

    def error(o: pd.Series | None) -> float | None:
        return o["reach_error"] if o is not None else None

    s1, s9, o9 = _at_value(df, first, "alpha", 1.0), _at_value(df, first, "alpha", 0.9), _original("alpha", 0.9)
    alpha = {
        "under": verdicts("alpha near 1 makes reach fail"), "first": s1, "fails": _fails(s1),
        "orig": error(_original("alpha", 1.0)), "s9": s9, "s9_fails": _fails(s9),
        "o9_reached": _fails(s9) and o9 is not None and not o9["failed"], "o9": error(o9),
        "rest": [{"c": c, "s": _at_value(df, c, "alpha", 1.0), "base": _at_value(df, c, "alpha", 0.5)} for c in rest],
    }  # fmt: skip

    low = {"under": verdicts("a low pi_vis fails to adapt"), "first": _at_value(df, first, "pi_vis", 1e-4)}
    if low["first"]:
        also = [v for v in _values(df, "pi_vis") if 1e-4 < v < 6e-3 and _fails(_at_value(df, first, "pi_vis", v))]
        low |= {
            "orig": error(_original("pi_vis", 1e-4)),
            "also": [{"v": value(v), "err": _at_value(df, first, "pi_vis", v)["reach_error"]} for v in also],
            "reached": [o["reach_error"] for v in also
                        if (o := _original("pi_vis", v)) is not None and not o["failed"]],
        }  # fmt: skip
    low["rest"] = [{"c": c, "s": _at_value(df, c, "pi_vis", 1e-4)} for c in rest]

    high = [v for v in (5e-2, 1e-1) if any(at(_values(df, "pi_vis"), v))]
    grids = []
    for var in ("beta", "k"):
        claim = f"{var} matters little for accuracy, more for object permanence"
        ref = sweep_reference(var)
        ok = ref[~failed(ref)]
        grids.append({
            "sym": _SYMBOLS[var], "under": verdicts(claim),
            "said": [{"c": c, "larger": _get(claims, "larger_mean", condition=c, claim=claim),
                      "smaller": _get(claims, "smaller_mean", condition=c, claim=claim)} for c in conds],
            "t_perm": float(np.fmax(rel_spread(ok["opm"]), rel_spread(ok["perception_error_other"]))),
            "t_acc": rel_spread(ok["reach_error"]), "k": _k_values(df, conds, first, ref) if var == "k" else None,
        })  # fmt: skip

    values = {
        "seeds": span(
            df.groupby(["condition", "trial", *[v for v in _SYMBOLS if v in df]], dropna=False).seed.nunique(), 0
        ),
        "first": first, "alpha": alpha, "low": low, "high_under": verdicts("a high pi_vis is unstable"),
        "high": _high_pi_values(df, conds, high, lams) if high else None, "grids": grids,
        "outliers": _outlier_values(outliers, conds), "fragile": fragile(claims),
    }  # fmt: skip
    return prose.render("07_precisions", values).rstrip("\n")


# --- notebook 08 -------------------------------------------------------------------------------------------

_CLAIM_LABELS = {
    "closest mode drifts off the target": "closest mode's drift",
    "mean mode keeps a more stable reach": "mean mode's more stable reach",
    "mean mode forgets the unseen ball, closest keeps it": "the forgotten unseen ball",
    "closest mode has the higher object permanence": "closest mode's higher OPM",
    "alpha near 1 makes reach fail": "the failure at α = 1",
    "a high pi_vis is unstable": "π_vis's instability",
    "a low pi_vis fails to adapt": "the failure at a low π_vis",
}
_FORGETS_CLAIM = f"{_FORGETS} (invisible)"


def _label(claim: str) -> str:
    for text, label in _CLAIM_LABELS.items():
        if claim.startswith(text):
            return label
    return claim


def _signed(x: float) -> str:
    return "n/a" if not finite(x) else f"{x:+.2f}"


def factors(
    cal: pd.DataFrame,
    table: pd.DataFrame,
    verdicts: pd.DataFrame,
    gains: pd.DataFrame,
    lams: Mapping | None = None,
    calibration: Mapping | None = None,
) -> str:
    """Notebook 08: which ingredient of the thesis condition brings which claim back. Worded by
    notebooks/templates/08_factors.md.j2.

    cal: factors.calibration_table; table: factors.quantities; verdicts: factors.verdicts; gains:
    stability.preset_gains of the calibrated model with a gain_ideal column; lams: stability.model_lambdas
    (the gains at the high pi_vis values), optional; calibration: the calibrated model card's "calibration"
    record (model_rate, target_rate; read from data/calibrated/ when None).
    """
    from .factors import CONDITIONS, FACTOR

    if calibration is None:
        from ..condition import VAES
        from ..vae import read_card

        calibration = read_card(VAES["calibrated"])["calibration"]

    conds = [c for c in CONDITIONS if c in verdicts]
    singles = [c for c in conds if c not in ("ideal", "thesis", "thesis-relax")]  # one ingredient each

    def q(quantity: str, c: str, stat: str = "mean") -> float:
        return _get(table, f"{c} {stat}", quantity=quantity)

    def stat(statistic: str, c: str) -> float:
        return _get(cal, f"{c} mean" if c != "original" else "original", statistic=statistic)

    def verdict(claim: str, c: str) -> str:
        return _verdict(verdicts, c, claim=claim)

    def ratio(claim: str, c: str) -> float:
        return _get(verdicts, f"{c} ratio", claim=claim)

    counts = [n for c in conds if f"{c} n" in table for n in _numbers(table[f"{c} n"]).dropna().astype(int) if n]

    lag = {c: stat("focus_moving: lag-1 autocorrelation", c) for c in [*conds, "original"]}
    amp = {c: stat("focus_moving: period-2 amplitude (px)", c) for c in [*conds, "original"]}
    g = _get(gains, "gain_ideal", preset="focus_moving")
    vae = "ideal+vae" in conds
    sawtooth = {
        "already": lag["ideal"] > 0, "smooth": [FACTOR[c] for c in singles if lag[c] > 0],
        "alternates": lag["ideal"] < 0, "lag": _signed(lag["ideal"]), "amp": amp["ideal"], "gain": g, "past": g > 1,
        "vae": {
            "smooth": lag["ideal+vae"] > 0, "alike": bool(np.sign(lag["ideal+vae"]) == np.sign(lag["original"])),
            "lag": _signed(lag["ideal+vae"]), "lag_orig": _signed(lag["original"]), "amp": amp["ideal+vae"],
            "amp_orig": amp["original"],
        } if vae else None,
        "unchanged": len([c for c in ("ideal+focus", "ideal+async") if c in conds and abs(lag[c] - lag["ideal"]) < 0.1])
        == 2,
    }  # fmt: skip

    rt = "baseline: reach_time"
    o, osd = _get(table, "original", quantity=rt), _get(table, "original_sd", quantity=rt)
    spread = [c for c in conds if q(rt, c, "sd") >= osd / 2]
    seeds = {
        "ideal_spreads": "ideal" in spread, "names": [FACTOR[c] for c in spread if c in singles],
        "ideal": pm(q(rt, "ideal"), q(rt, "ideal", "sd")), "n": q(rt, "ideal", "n"),
        "singles": [{"name": FACTOR[c], "pm": pm(q(rt, c), q(rt, c, "sd"))} for c in singles],
        "thesis": pm(q(rt, "thesis"), q(rt, "thesis", "sd")), "original": pm(o, osd),
    }  # fmt: skip

    r = {c: ratio(_FORGETS_CLAIM, c) for c in conds}
    carriers = [c for c in singles if finite(r["thesis"]) and r[c] >= 0.5 * r["thesis"] > 0]
    opm = f"{_OPM} (invisible)"
    back = _word(verdicts, "brought back by", claim=opm)
    forget = {
        "carrier": FACTOR[carriers[0]] if len(carriers) == 1 else None, "vae_carrier": carriers == ["ideal+vae"],
        "under": under({c: verdict(_FORGETS_CLAIM, c) for c in conds}), "ideal": r["ideal"],
        "singles": [{"name": FACTOR[c], "ratio": r[c]} for c in singles], "thesis": r["thesis"],
        "opm": {
            "by": [b for b in back.split(", ") if b != FACTOR["thesis"]],
            "shares": [{"c": c, "ratio": ratio(opm, c), "name": FACTOR[c] if c in singles else None}
                       for c in conds if verdict(opm, c) == "reproduced"],
        } if back not in ("", "none", "(reproduced in ideal)") else None,
    }  # fmt: skip

    claims = ("alpha near 1 makes reach fail", "a low pi_vis fails to adapt")
    backs = {cl: [c for c in singles if verdict(cl, c) == "reproduced"] for cl in claims}
    fails = {
        "backs": [[FACTOR[c] for c in backs[cl]] for cl in claims], "any": any(backs.values()),
        "same": backs[claims[0]] == backs[claims[1]], "either": all(len(b) == 2 for b in backs.values()),
        "at": [
            {"label": label, "per": [{"name": FACTOR[c], "err": q(quantity, c)} for c in singles],
             "ideal": q(quantity, "ideal"), "thesis": q(quantity, "thesis"),
             "original": _get(table, "original", quantity=quantity)}
            for quantity, label in (("alpha = 1: reach_error", "α = 1"),
                                    ("pi_vis = 0.0001: reach_error", "π_vis = 1e-4"))
        ],
        "dead_reckons": q("alpha = 1: reach_error", "ideal") <= FAIL_PX,
        "focus": "ideal+focus" in backs[claims[0]], "vae": "ideal+vae" in backs[claims[0]],
    }  # fmt: skip

    lost = verdicts[verdicts["lost by"].fillna("").astype(str) != ""]
    losses = None
    if len(lost):
        drift = lost[lost.claim.str.startswith(_DRIFT)]
        by = list(dict.fromkeys(x for s in drift["lost by"] for x in str(s).split(", ") if x != "all together"))
        errs = [q(f"closest, {s}: reach_error", c) for s in ("visible", "invisible") for c in conds]
        high = bool((lost.claim == "a high pi_vis is unstable").any())
        g_ideal, g_cal = (_gain(lams, "ideal", 5e-2), _gain(lams, "thesis", 1e-1)) if high else (np.nan, np.nan)
        losses = {
            "labels": list(dict.fromkeys(_label(c) for c in lost.claim)),
            "drift": {"share": span(100 * _numbers(drift["ideal ratio"]), 0), "by": by,
                      "focus": FACTOR["ideal+focus"] in by} if len(drift) else None,
            "small": max(errs) < FAIL_PX, "worst": max(errs),
            "original": [_get(table, "original", quantity=f"closest, {s}: reach_error")
                         for s in ("visible", "invisible")],
            "g_ideal": g_ideal if finite(g_ideal) else None,
            "g_cal": g_cal if finite(g_cal) and g_cal < 2 else None,
        }  # fmt: skip

    none = verdicts[verdicts["brought back by"] == "none"]
    never = None
    if len(none):
        never = {
            "labels": list(dict.fromkeys(_label(c) for c in none.claim)),
            "opposite": all(_numbers(none[f"{c} ratio"]).lt(0).all() for c in conds if f"{c} ratio" in none),
        }

    rate = "baseline: relaxation rate (1/step)"
    relax = "thesis-relax" if "thesis-relax" in conds else "thesis"
    o, ours = stat(rate, "original"), stat(rate, relax)
    g, target = calibration.get("model_rate", np.nan), calibration.get("target_rate", np.nan)
    slope = {
        "relax": relax, "matched": finite(ours) and 0.5 <= ours / o <= 2, "exact": abs(g / target - 1) <= 0.1,
        "g": g, "target": target, "ours": ours, "original": o,
        "thesis": stat(rate, "thesis") if relax != "thesis" else None,
    }  # fmt: skip

    values = {
        "seeds": span(counts, 0), "sawtooth": sawtooth, "spread": seeds, "forget": forget, "fails": fails,
        "lost": losses, "never": never, "slope": slope, "fragile": fragile(verdicts, conds),
    }  # fmt: skip
    return prose.render("08_factors", values).rstrip("\n")


def rules(table: pd.DataFrame) -> str:
    """Notebook 08's bottom-up section: which action rules reach the target, and how each moves the belief
    about the unseen ball. table: analysis.rules.table. Worded by notebooks/templates/08_rules.md.j2."""
    from .rules import reaching

    per = []
    for c in _conditions(table):
        t = table[table.condition == c]
        ok = reaching(table, c)
        every = [r.rule for r in t.itertuples() if str(r.reached).split("/")[0] == str(r.reached).split("/")[1]]
        per.append({
            "c": c, "ok": ok, "every": bool(ok) and set(ok) == set(every),
            "far": [{"rule": r.rule, "px": r.final_radius_px} for r in t.itertuples() if r.rule not in ok],
            "times": [{"rule": r.rule, "steps": r.reach_time_median} for r in t.itertuples() if r.rule in ok],
            "drift": span(t.other_drift_px), "path": span(t.other_path_px), "radius": span(t.final_believed_radius_px),
        })  # fmt: skip
    return prose.render("08_rules", {"conditions": per}).rstrip("\n")


STATISTIC_RATIO = (0.67, 1.5)
"""A statistic of ours within this ratio of the original's fit set counts as matching it."""


_GROUP_WORDS = {"relax_target": "the target's relaxation profile", "relax_other": "the other ball's relaxation",
                "period2": "the period-2 alternation", "saccade_lag": "the saccade lag",
                "unattended": "the unattended ball's path"}  # fmt: skip


def _tradeoff(tradeoff: pd.DataFrame) -> str:
    """The fit's trade-off in words (factors.fit_tradeoff): the mechanisms whose own best grid point is not the
    chosen one, each with what it would gain and what the total would lose."""
    other = tradeoff[tradeoff["group_loss"] < tradeoff["group_loss_at_chosen"]]
    if other.empty:
        return "* **The fit's grid has no trade-off: the chosen point is every mechanism's best.**"
    parts = [
        f"{_GROUP_WORDS.get(r.group, r.group)} at contrast {num(r.contrast, sig=2)} and width {num(r.width_px, sig=2)} "
        f"px (its loss {num(r.group_loss, sig=2)} there against {num(r.group_loss_at_chosen, sig=2)}, the total "
        f"{num(r.total_loss, sig=2)} against {num(r.total_loss_at_chosen, sig=2)})"
        for r in other.itertuples()
    ]
    return (
        "* **Why `thesis` cannot match every statistic: the blob decoder's two parameters pull apart.** On the "
        f"fit's grid each of these mechanisms alone would have chosen another point: {joined(parts)}."
    )


def statistics(table: pd.DataFrame, tradeoff: pd.DataFrame | None = None) -> str:
    """Notebook 08's perception statistics in words: per condition, how many of the original's fit-set
    statistics ours match within STATISTIC_RATIO, and the first-encoding error and period-2 onset beside the
    original's; with `tradeoff` (factors.fit_tradeoff of the thesis model's grid) also which mechanisms the
    fit traded against each other. table: factors.statistics_table. Worded by
    notebooks/templates/08_statistics.md.j2 (the trade-off bullet by _tradeoff)."""
    conds = [c.removesuffix(" ratio") for c in table.columns if c.endswith(" ratio")]
    defined = table[np.isfinite(_numbers(table["fit"]))]
    lo, hi = STATISTIC_RATIO

    def stat(name: str, col: str) -> float:
        return _get(table, col, statistic=name)

    def onset(col: str) -> str | None:
        pi = stat("period2_onset_pi", col)
        return value(pi) if finite(pi) else None

    within = []
    for c in conds:
        r = _numbers(defined[f"{c} ratio"])
        within.append({"c": c, "k": int(((r >= lo) & (r <= hi)).sum())})
    values = {
        "defined": _count(len(defined)), "lo": f"{lo:g}", "hi": f"{hi:g}", "within": within,
        "first": {c: stat("first_error_median_px", c) for c in ("fit", "check", *conds)},
        "fit_onset": value(stat("period2_onset_pi", "fit")), "onsets": [{"c": c, "pi": onset(c)} for c in conds],
        "tradeoff": _tradeoff(tradeoff) if tradeoff is not None and len(tradeoff) else None,
    }  # fmt: skip
    return prose.render("08_statistics", values).rstrip("\n")
