"""The notebooks' conclusions, written from the tables of the run that shows them.

Each notebook ends with what matches the thesis and what does not. The text is rendered here, as Markdown,
from the DataFrames the notebook computed (metrics, checks, claims), so that a rerun in another profile or
with other parameters never shows prose that contradicts its own figures: every measured number of ours
comes from the tables, every verdict word from a `verdict` column (or from the bar stated beside it), and a
sentence whose truth depends on the numbers is written only when they bear it out. Values of the thesis
and of the original logs that the tables do not carry are written by hand.

One function per notebook: simulation (01), vae (02), focus (03), shifts (04), modes (05), ratios (06),
precisions (07), factors (08); replay_focus is notebook 03's interactive trial.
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
from .prose import decimals, finite, num, pct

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


def _seeds(k: int, n: int) -> str:
    """k of n seeds in words: "every seed", "no seed", "3 of 5 seeds"."""
    if n == 0 or k == 0:
        return "no seed"
    return ("every seed" if n > 1 else "its one seed") if k == n else f"{k} of {n} seeds"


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


def _seed_line(counts: Iterable[int], what: str = "trial") -> str:
    s = span(counts, 0)
    return f"*This run: {s} seed{'' if s == '1' else 's'} per {what} and condition.*"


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


def _focus_reach(tables: pd.DataFrame, checks: pd.DataFrame, conds: list[str]) -> str:
    static = [t for t in _STATIC if t in set(checks.trial)]
    verdicts, said = {}, {}
    for c in conds:
        rs = [_col(checks, c, t, "reach_steps") for t in static]
        fs = [_col(checks, c, t, "final_px") for t in static]
        ok = all(r.median() <= MAX_REACH_STEPS and f.median() <= FINAL_PX for r, f in zip(rs, fs))
        verdicts[c] = "reproduced" if ok else "not reproduced"
        k, n = sum(int((r <= MAX_REACH_STEPS).sum()) for r in rs), sum(len(r) for r in rs)
        who = "every seed of every static trial reaches" if k == n else f"{k} of {n} static runs reach"
        said[c] = (who, span([r.mean() for r in rs], 0), span([f.mean() for f in fs]))
    orig = [num(_get(tables, "original", trial=t, metric="reach_time"), 0) for t in _STATIC]
    first, *rest = conds
    who, steps, ends = said[first]
    text = (
        f"* **Reaching a static ball: {under(verdicts)}.** Under `{first}` {who} the target (within {REACH_PX} px "
        f"of the centre) in {steps} steps on average (bar: {MAX_REACH_STEPS}; original {orig[0]} and {orig[1]} "
        f"for red in and out of view, {orig[2]} and {orig[3]} for blue); the final distance from the centre is "
        f"{ends} px (bar: {FINAL_PX} px; original "
        f"{span(_get(tables, 'original', trial=t, metric='reach_error') for t in static)} px)."
    )
    for c in rest:
        who, steps, ends = said[c]
        text += f" Under `{c}` {who} it in {steps} steps, and the final distance is {ends} px."
    return text


def _focus_spread(tables: pd.DataFrame, checks: pd.DataFrame, conds: list[str]) -> str:
    invisible = [t for t in _INVISIBLE if t in set(checks.trial)]
    stats = {c: [_ours(tables, c, t, "reach_time") for t in invisible] for c in conds}
    balls = ["red" if "red" in t else "blue" for t in invisible]
    first, *rest = conds
    if not any(finite(s) for _, s in stats[first]):
        return "* **The spread over seeds** is not measured in this run (one seed, or no reach, per trial)."
    varies = any(finite(s) and s > 0 for _, s in stats[first])
    said = joined(
        [
            f"{pm(m, s)} steps ({b})" if finite(m) else f"undefined ({b}: no reach)"
            for (m, s), b in zip(stats[first], balls)
        ]
    )
    text = (
        f"* **Seeds {'vary' if varies else 'do not vary'} under `{first}`.** In the invisible layout the reach "
        f"time is {said} under `{first}`"
    )
    text += ": a stale proprioceptive reading stalls the saccade for a refresh." if varies else "."
    text += " The original's repeated baseline runs took 82-102 steps."
    for c in rest:
        if all(finite(s) and s == 0 for _, s in stats[c]):
            same = joined(list(dict.fromkeys(num(m, 0) for m, _ in stats[c])))
            text += (
                f" Under `{c}` every seed takes exactly {same} steps, because a seed there only draws the action noise."
            )
        elif any(finite(m) for m, _ in stats[c]):
            text += f" Under `{c}` it is {joined([pm(m, s) for m, s in stats[c]])} steps."
    return text


def _focus_unseen(tables: pd.DataFrame, checks: pd.DataFrame, runs_by: Mapping, conds: list[str]) -> str:
    trial = "focus_static_invisible_red"
    worst = {c: _col(checks, c, trial, "unseen_max_err_px").median() for c in conds}
    ok = [c for c in conds if worst[c] <= UNSEEN_PX]
    first, *rest = conds
    leaves = _col(checks, first, trial, "other_leaves_at").median()
    bar = f"within our bar under {joined([f'`{c}`' for c in ok])}" if ok else "not within our bar"
    text = f"* **The unseen ball (Fig. 5.5): {bar}.** When blue leaves the view (step {num(leaves, 0)}; original: 32)"
    last = _last(runs_by, first, trial, 1)
    if last is None:
        text += "."
    else:
        where = _where(*last[:2])
        text += (
            f", the `{first}` belief about it ends {where}: at the last step of seed 0 it sits at {_xy(*last[:2])} "
            f"while the clipped truth is at u = {num(last[2], 1)} px."
        )
        if where == "near the image centre":
            text += (
                " The intentions pull it toward where the author's focus sets put the other ball, and their mean "
                "sits behind red."
            )
    err = {c: _ours(tables, c, trial, "perception_error_other")[0] for c in conds}
    text += (
        f" The perception error of blue is {num(err[first])} px (original "
        f"{num(_get(tables, 'original', trial=trial, metric='perception_error_other'))} px: its belief drifts toward "
        "the centre more slowly, reaching u = 24.7 px by the end)."
    )
    for c in rest:
        last = _last(runs_by, c, trial, 1)
        where = f"ends {_where(*last[:2])} (u = {num(last[0], 1)} px, " if last else "has an "
        text += f" Under `{c}` the belief {where}error {num(err[c])} px)."
    meets = (
        f"{_cap(joined([f'`{c}`' for c in ok]))} {'meets' if len(ok) == 1 else 'meet'}"
        if ok
        else "Neither condition meets"
    )
    text += (
        f" {meets} our own bar (the unseen ball's belief within {UNSEEN_PX:g} px for {UNSEEN_WINDOW} steps; median "
        f"largest error {joined([f'{num(worst[c])} px under `{c}`' for c in conds])}), and "
        f"{'the original does not' if ok else 'neither does the original'} (9.0 px in the same window)."
    )
    return text


def _focus_pursuit(tables: pd.DataFrame, checks: pd.DataFrame, lams: Mapping | None, conds: list[str]) -> str:
    trial = "focus_moving"
    after = {c: _col(checks, c, trial, "mean_px_after_reach").median() for c in conds}
    verdicts = {c: "reproduced" if after[c] <= PURSUIT_PX else "not reproduced" for c in conds}
    stays = [
        f"{num(after[c])} px under `{c}`" if finite(after[c]) else f"undefined under `{c}`, which never reaches it"
        for c in conds
    ]
    first = conds[0]
    text = (
        f"* **The moving ball (Fig. 5.6): pursuit {under(verdicts)}** (bar: {PURSUIT_PX:g} px). After the "
        f"first reach the target's mean distance from the centre is {joined(stays)} (median over seeds; original "
        "1.72 px)."
    )
    rt = {c: _ours(tables, c, trial, "reach_time") for c in conds}
    orig = _get(tables, "original", trial=trial, metric="reach_time")
    later = all(finite(m) and m > orig for m, _ in rt.values())
    takes = joined([f"{pm(*rt[c])} steps under `{c}`" if finite(rt[c][0]) else f"none under `{c}`" for c in conds])
    text += (
        f" The first reach still takes longer than in the original: {takes}, against {num(orig, 0)} in the original."
        if later
        else f" Steps to the first reach: {takes} (original: {num(orig, 0)})."
    )
    if lams and "ideal" in conds and rt["ideal"][0] > rt[first][0]:
        from ..stability import preset_gains

        gain = {m: _get(preset_gains(lams[m], [trial]), "gain", preset=trial) for m in ("ideal", "calibrated")}
        if gain["ideal"] > 1:
            text += (
                f" The `ideal` decoder is too sharp for explicit Euler here: its per-step visual gain is about "
                f"{num(gain['ideal'], sig=2)}, so the belief follows the image with a period-2 sawtooth and leaves "
                "little prediction error to drive the camera."
            )
        if gain["calibrated"] < 1:
            text += (
                f" The calibrated decoder's gain is {num(gain['calibrated'], sig=2)}, and its belief lags the ball "
                "smoothly, as the original's does (notebook 08)."
            )
    return text


def _focus_opm(tables: pd.DataFrame, conds: list[str]) -> str:
    trial = "focus_static_visible_red"
    opm = {c: _ours(tables, c, trial, "opm") for c in conds}
    errors = [_ours(tables, c, trial, "perception_error_other")[0] for c in conds]
    orig = _get(tables, "original", trial=trial, metric="opm")
    text = (
        "* **OPM** (1 / perception error of the other ball, averaged over steps) in the visible layout, where the "
        f"other ball stays in view: {joined([f'{pm(*opm[c])} under `{c}`' for c in conds])} (original {num(orig)}), "
        f"with our perception errors of that ball at {span(errors)} px."
    )
    if max(errors) < 1.0 and max(m for m, _ in opm.values()) > 2 * orig:
        text += (
            " Where the perception error comes close to zero OPM's 1 / error is large and unstable: it is a poor "
            "summary when the belief is nearly exact."
        )
    return text


def focus(tables: pd.DataFrame, checks: pd.DataFrame, runs_by: Mapping, lams: Mapping | None = None) -> str:
    """Notebook 03 (§5.1): reaching a static ball, the seed spread, the unseen ball, pursuit and OPM.

    tables: analysis.versus_original per condition and trial; checks: analysis.focus_checks per condition and
    trial; runs_by: the logs (where the belief about the unseen ball ends); lams: stability.model_lambdas (the
    per-step visual gains), optional. The verdicts are notebook 03's bars (analysis.focus) on the medians over seeds.
    """
    conds = _conditions(checks)
    trials = set(checks.trial)
    lines = [_seed_line(checks.groupby(["condition", "trial"]).seed.nunique())]
    if trials & set(_STATIC):
        lines += [_focus_reach(tables, checks, conds), _focus_spread(tables, checks, conds)]
    if "focus_static_invisible_red" in trials:
        lines.append(_focus_unseen(tables, checks, runs_by, conds))
    if "focus_moving" in trials:
        lines.append(_focus_pursuit(tables, checks, lams, conds))
    if "focus_static_visible_red" in trials:
        lines.append(_focus_opm(tables, conds))
    return "\n".join(lines)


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

_SHIFTS = {
    "shift_static_visible": "Static, both in view (Fig. 5.7)",
    "shift_static_invisible": "Static, out of view (Fig. 5.8, 5.9)",
    "shift_static_invisible_toggle": "Alternating mean/closest, out of view (no thesis figure)",
    "shift_moving": "Moving (Fig. 5.10)",
}
_SHIFT_NAMES = {
    "shift_static_visible": "the both-in-view trial",
    "shift_static_invisible": "the out-of-view trial",
    "shift_static_invisible_toggle": "the alternating trial",
    "shift_moving": "the moving trial",
}
_ORDINAL = ("first", "second", "third", "fourth", "fifth", "sixth")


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


def _phase_text(ph: int, ours: Mapping[str, dict], orig: dict | None) -> str:
    """One sentence on one attention phase: where each condition reaches the attended ball, and the original."""
    from ..plots import name

    into = " steps" if ph == 0 else " steps into the phase"
    hit, miss = [], []
    for c, s in ours.items():
        seeds = "" if s["reached"] == s["n"] else f" ({s['reached']} of {s['n']} seeds)"
        if s["reached"]:
            hit.append(f"{num(s['after'], 0)}{'' if hit else into} under `{c}`{seeds}")
        else:
            miss.append(f"`{c}` ({'' if miss else 'it ends '}{num(s['r_end'])} px{'' if miss else ' from the centre'})")
    ball = name(next(iter(ours.values()))["attended"])
    text = f"In the {_ORDINAL[ph] if ph < len(_ORDINAL) else f'{ph + 1}th'} phase {ball} is "
    if hit:
        text += f"reached {'after ' if ph == 0 else ''}{joined(hit)}" + (
            f", but not under {joined(miss, 'or')}" if miss else ""
        )
    else:
        text += f"not reached under {joined(miss, 'or')}"
    if orig is not None:
        text += (
            f" (original: {'after ' if ph == 0 else ''}{num(orig['after'], 0)}{into})"
            if orig["reached"]
            else f" (original: not reached, {num(orig['r_end'])} px at the end)"
        )
    return text + "."


def _shift_verdict(targets: list[int], ours: Mapping[int, dict]) -> str:
    """reproduced: the attended ball is reached, in most seeds, in every phase `targets` where the original
    reached it; partly reproduced: in some of them."""
    if not targets:
        return "undecided"
    hit = [ph for ph in targets if ph in ours and ours[ph]["reached"] > ours[ph]["n"] / 2]
    return "reproduced" if len(hit) == len(targets) else "partly reproduced" if hit else "not reproduced"


def _shift_notes(trial: str, ph: int, ours: Mapping[str, dict], orig: dict | None) -> str:
    """What the out-of-view trial's blue phase and return to red show, where the numbers show it."""
    if trial != "shift_static_invisible":
        return ""
    if ph == 1 and all(s["turned"] == s["n"] and not s["reached"] for s in ours.values()):
        text = " The camera turns toward the unseen blue ball but does not reach it"
        text += "." if orig and orig["reached"] else ", as in the original, whose ex3 runs never reach blue either."
        if "thesis" in ours:
            text += (
                " Under `thesis` the belief about blue has meanwhile drifted behind red (notebook 03), so the "
                "saccade it drives is short."
            )
        return text
    if ph == 2 and "thesis" in ours and ours["thesis"]["turned"] == 0:
        return (
            " The `thesis` agent does not turn back to red: the belief about red, which left the view during the "
            "blue phase, was pulled toward the focus sets' position of the other ball in the same way."
        )
    return ""


def shifts(checks: pd.DataFrame, original: pd.DataFrame | None = None) -> str:
    """Notebook 04 (§5.2): does the camera turn toward, and reach, the newly attended ball, phase by phase,
    against the original log's phases (see _shift_verdict).

    checks: analysis.shift_checks per condition and trial; original: original_shift_checks of the same trials
    (computed when None).
    """
    conds = _conditions(checks)
    trials = [t for t in _SHIFTS if t in set(checks.trial)]
    original = original_shift_checks(trials) if original is None else original
    ours = {c: {t: _phases(checks, condition=c, trial=t) for t in trials} for c in conds}
    orig = {t: _phases(original, trial=t) for t in trials}
    lines = [_seed_line(checks.groupby(["condition", "trial"]).seed.nunique())]

    parts, misses = [], []
    for c in conds:
        bad = [(t, ph, s) for t in trials for ph, s in ours[c][t].items() if s["turned"] < s["n"]]
        phases = f"phase{'s' if len(bad) > 1 else ''}"
        parts.append(
            f"in all but {_count(len(bad))} {phases} under `{c}`"
            if bad
            else f"in every phase of every trial under `{c}`"
        )
        misses += [
            f"the {_ORDINAL[ph]} phase of {_SHIFT_NAMES[t]} under `{c}` ({_seeds(s['turned'], s['n'])} turned)"
            for t, ph, s in bad
        ]
    text = f"* **The camera turns toward the newly attended ball** {joined(parts)} (the `turned` column)."
    text += f" Not in {joined(misses)}." if misses else ""
    lines.append(text + " The timer's one-step phase at the very last step of a trial is left out.")

    for t in trials:
        targets = [ph for ph, s in orig[t].items() if s["reached"]]
        text = f"* **{_SHIFTS[t]}: {under({c: _shift_verdict(targets, ours[c][t]) for c in conds})}.**"
        for ph in sorted(set().union(*(ours[c][t] for c in conds))):
            here = {c: ours[c][t][ph] for c in conds if ph in ours[c][t]}
            text += f" {_phase_text(ph, here, orig[t].get(ph))}{_shift_notes(t, ph, here, orig[t].get(ph))}"
        lines.append(text)
    return "\n".join(lines)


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
    analysis.claims_modes per condition; runs_by: the logs (where the belief about the unseen ball ends)."""
    conds = _conditions(claims)
    first, *rest = conds

    def verdict(name: str, c: str) -> str:
        return _verdict(claims, "verdict", condition=c, claim=name)

    def claim(name: str, c: str, col: str) -> float:
        return _get(claims, col, condition=c, claim=name)

    def cell(c: str, run: str, metric: str, col: str = "ours_mean") -> float:
        return _get(t51, col, condition=c, run=run, metric=metric)

    lines = [_seed_line(t51["defined"].astype(str).str.split("/").str[1].astype(int), "cell")]
    name = f"{_FORGETS} (invisible)"
    v = {c: verdict(name, c) for c in conds}
    text = (
        f'* **"Mean mode forgets the unseen ball, closest keeps it": {under(v)}, at '
        f"{pct(claim(name, first, 'effect_ratio'))} of the thesis's effect under `{first}`"
        + "".join(f" ({pct(claim(name, c, 'effect_ratio'))} under `{c}`)" for c in rest)
        + ".** "
        f"Under `{first}` the perception error of the unseen blue ball is {num(claim(name, first, 'larger_mean'))} "
        f"px in mean mode and {num(claim(name, first, 'smaller_mean'))} px in closest mode (thesis "
        f"{printed(cell(first, 'mean, invisible', 'perception_error_other', 'thesis'))} vs "
        f"{printed(cell(first, 'closest, invisible', 'perception_error_other', 'thesis'))} px)."
    )
    vec = f"{_FORGETS_VECTOR} (invisible)"
    same = all(verdict(vec, c) == v[c] for c in conds)
    text += (
        f" The verdicts {'are the same' if same else 'differ'} under the vector definition "
        f"({num(claim(vec, first, 'larger_mean'))} vs {num(claim(vec, first, 'smaller_mean'))} px)."
    )
    last = _last(runs_by, first, "modes_invisible_mean", 1)
    if last is not None:
        where = _where(*last[:2])
        text += (
            f" At the last step of the mean-mode run the belief about blue sits {where}, at {_xy(*last[:2])}, "
            f"while the true, clipped blue is at {_xy(*last[2:])}."
        )
        if where == "near the image centre":
            text += (
                " The mean intention drags it behind red, as in the thesis's Fig. 5.15: the author's focus "
                "sets put the other ball there on average, and the calibrated decoder is too weak to push the "
                "belief back."
            )
    for c in rest:
        ends = [_last(runs_by, c, f"modes_invisible_{m}", 1) for m in ("mean", "closest")]
        where = {_where(*e[:2]) for e in ends if e is not None}
        said = f"ends {where.pop()} in both modes" if len(where) == 1 and None not in ends else "ends"
        text += (
            f" Under `{c}` the belief {said} ({num(claim(name, c, 'larger_mean'))} vs "
            f"{num(claim(name, c, 'smaller_mean'))} px)."
        )
    ours, thesis = (
        claim(name, first, "smaller_mean"),
        cell(first, "closest, invisible", "perception_error_other", "thesis"),
    )
    text += (
        f" Closest mode {'does not keep' if ours > thesis else 'keeps'} blue as exactly as the original's "
        f"single run ({num(ours)} px against {printed(thesis)} px)."
    )
    lines.append(text)

    name = f"{_OPM} (invisible)"
    v = {c: verdict(name, c) for c in conds}
    text = (
        f'* **"Closest has the higher object permanence": {under(v)}.** Under `{first}` OPM is '
        f"{num(claim(name, first, 'larger_mean'))} vs {num(claim(name, first, 'smaller_mean'))} (closest vs mean, "
        f"invisible; thesis {printed(cell(first, 'closest, invisible', 'opm', 'thesis'))} vs "
        f"{printed(cell(first, 'mean, invisible', 'opm', 'thesis'))}): our effect is "
        f"{pct(claim(name, first, 'effect_ratio'))} of the thesis's."
    )
    for c in rest:
        order = "the opposite order" if _plain(v[c]) == "not reproduced" else "the same order"
        text += (
            f" Under `{c}` it is {num(claim(name, c, 'larger_mean'))} vs {num(claim(name, c, 'smaller_mean'))}, {order}"
        )
        text += (
            ": OPM averages 1 / error over near-zero errors while blue is still in view."
            if _plain(v[c]) == "not reproduced"
            else "."
        )
    lines.append(text)

    names = [f"{_DRIFT} ({s})" for s in ("visible", "invisible")]
    v = {c: " / ".join(dict.fromkeys(verdict(n, c) for n in names)) for c in conds}
    split = " (visible / invisible)" if any(" / " in x for x in v.values()) else ""
    shares = {c: " / ".join(pct(claim(n, c, "effect_ratio")) for n in names) for c in conds}
    said = [f"`{c}`: {shares[c]}" for c in conds if v[c] == "reproduced"]
    errs = {
        c: [cell(c, f"{m}, {s}", "reach_error") for m in ("closest", "mean") for s in ("visible", "invisible")]
        for c in conds
    }
    e = errs[first]
    effect = f" (effect {joined(said)} of the thesis's)" if said else ""
    text = (
        f'* **"Closest mode drifts off the target": {under(v)}{split}**{effect}. Under `{first}` closest ends '
        f"{num(e[0])} / {num(e[1])} px from the centre against {num(e[2])} / {num(e[3])} px for mean (visible / "
        "invisible). The original's single closest runs drifted "
        f"{printed(cell(first, 'closest, visible', 'reach_error', 'thesis'))} / "
        f"{printed(cell(first, 'closest, invisible', 'reach_error', 'thesis'))} px. In them the believed red sat "
        "near (16.5, 17.5) px while the true red drifted away, so the original decoder's coordinate gradient "
        "must have been entangled as well as weak."
    )
    worst = max(max(x[:2]) for x in errs.values())
    if worst < FAIL_PX:
        text += (
            f" Our calibrated decoder is only weak, and no condition comes near this drift (closest: at most "
            f"{num(worst)} px)."
        )
        text += _holds(runs_by, first)
    lines.append(text)

    names = [f"{_STABLE} ({s})" for s in ("visible", "invisible")]
    v = {c: " / ".join(dict.fromkeys(verdict(n, c) for n in names)) for c in conds}
    split = " (visible / invisible)" if any(" / " in x for x in v.values()) else ""
    stab = [cell(first, f"{m}, {s}", "reach_stability") for s in ("visible", "invisible") for m in ("mean", "closest")]
    opposite = stab[0] > stab[1] and stab[2] > stab[3]
    text = (
        f'* **"Mean mode keeps a more stable reach": {under(v)}{split}.** Reach stability is {num(stab[0])} vs '
        f"{num(stab[1])} px (visible) and {num(stab[2])} vs {num(stab[3])} px (invisible), mean vs closest, under "
        f"`{first}`{': the opposite order' if opposite else ''}. The thesis's effect came from the drifting "
        "closest runs."
    )
    lines.append(text)

    runs = [f"{m}, {s}" for m in ("mean", "closest") for s in ("visible", "invisible")]
    times = [cell(first, r, "reach_time") for r in runs]
    order = all(
        cell(first, f"{m}, visible", "reach_time") < cell(first, f"{m}, invisible", "reach_time")
        for m in ("mean", "closest")
    )
    lines.append(
        f"* **Reach times** are {span(times, 0)} steps under `{first}` against "
        f"{span([cell(first, r, 'reach_time', 'thesis') for r in runs], 0)} in the thesis, and visible < "
        f"invisible {'holds in both modes' if order else 'does not hold in every mode'}."
    )
    if "in_band" in t51:
        counts = in_band_counts(t51)
        said = [f"{k} of {n} under `{c}`" for c, (k, n) in counts.items()]
        lines.append(
            f"* **Table 5.1 cells inside the original's band** (its value ± {BAND_SDS:g} combined sd, with the sd of "
            f"its four baseline repeats as its noise): {joined(said)}."
        )
    lines.append(fragile(claims))
    return "\n".join(filter(None, lines))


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
    seed) with the metrics; claims: analysis.claims_ratios per condition."""
    conds = [c for c in _conditions(claims) if c in set(df.condition)]
    first = "thesis" if "thesis" in conds else conds[0]
    rest = [c for c in conds if c != first]
    cols = ["opm", "perception_error", "perception_error_other", "reach_error"]
    means = df.groupby(["condition", "m"])[cols].mean()
    ms = sorted(df["m"].dropna().unique())

    def series(c: str, metric: str) -> list[float]:
        return [float(means.loc[(c, m), metric]) if (c, m) in means.index else np.nan for m in ms]

    lines = [_seed_line(df.groupby(["condition", "m"]).seed.nunique(), "ratio")]
    combined = {c: _verdict(claims, "verdict", condition=c, metric="all of the above") for c in conds}
    opm, other, target = (series(first, k) for k in ("opm", "perception_error_other", "perception_error"))
    trend = _trend(opm)
    text = (
        f"* **{_cap(under(combined))}.** Under `{first}`, OPM {trend + ' steadily' if trend else 'changes'} "
        f"with the mean ratio, {', '.join(num(x) for x in opm)} for m = {', '.join(f'{m:g}' for m in ms)}"
    )
    text += (
        ": more mean steps pull the unseen ball's belief toward the centre, where OPM's 1 / error is large."
        if trend == "rises"
        else "."
    )
    t = _trend(other)
    text += (
        f" The perception error of the unseen ball {t} from {num(other[0])} to {num(other[-1])} px."
        if t
        else f" The perception error of the unseen ball lies within {span(other)} px, not monotonic in m."
    )
    shown = [num(x) for x in target]
    low = min((s for s in shown if s != "n/a"), key=float, default="n/a")
    best = [f"m = {m:g}" for m, s in zip(ms, shown) if s == low]
    others = [x for x, s in zip(target, shown) if s != low]
    text += (
        f" The target's perception error is lowest at {joined(best)} ({low} px{' both' if len(best) == 2 else ''}"
        f"{f'; {span(others)} px otherwise' if others else ''})."
    )
    rows = _rows(claims, condition=first)
    text += _comparisons(rows[rows.metric != "all of the above"])
    for c in rest:
        o, reach = series(c, "opm"), series(c, "reach_error")
        text += (
            f" Under `{c}`, OPM {_trend(o) or 'goes'} from {num(o[0])} at m = {ms[0]:g} to {num(o[-1])} at "
            f"m = {ms[-1]:g}, and the reach error stays within {span(reach)} px."
        )
    lines.append(text)
    text = (
        "* The thesis chose 20 % from single runs whose differences (e.g. OPM 0.11-0.57) are within the spread "
        "of its own four baseline repeats for several metrics (OPM 0.109-0.143, reach time 82-102). Its m = 0.5 "
        "point is partly an aborted-run artefact: `change_50.csv` holds two runs."
    )
    if all(v == "not reproduced" for v in combined.values()):  # fragile ones: not said
        text += " With seeds, no ratio stands out as a compromise."
        if t == "rises":
            text += (
                " The trade-off the thesis describes (the mean intention keeps the target stable but forgets "
                f"the unseen ball) shows under `{first}` as a monotone trend in m, with no optimum."
            )
    lines.append(text)
    lines.append(fragile(claims))
    return "\n".join(filter(None, lines))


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


def _fail_words(k: int, n: int, where: str = "") -> str:
    """k of n seeds failing, in words ("every seed fails", "2 of 5 seeds at alpha = 1 fail")."""
    where = f" {where}" if where else ""
    if k == 0:
        return f"no seed{where} fails"
    return f"{'every seed' if n > 1 else 'its one seed'}{where} fails" if k == n else f"{k} of {n} seeds{where} fail"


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


def _high_pi_text(df: pd.DataFrame, conds: list[str], high: list[float], lams: Mapping | None) -> str:
    """Per condition: do the runs at the high pi_vis values fail, with the per-step visual gains there."""
    where = f"at π_vis = {joined([value(v) for v in high])}"
    origs = [o for v in high if (o := _original("pi_vis", v)) is not None]
    text = ""
    for c in conds:
        cells = [s for v in high if (s := _at_value(df, c, "pi_vis", v))]
        k, n = sum(s["failed"] for s in cells), sum(s["n"] for s in cells)
        gains = joined([num(_gain(lams, c, v), sig=2) for v in high])
        text += f" Under `{c}` {_fail_words(k, n, where)}"
        if k > n / 2:
            if all(finite(_gain(lams, c, v)) and _gain(lams, c, v) > 2 for v in high):
                text += f" (the per-step visual gain is about {gains}: the belief diverges and the camera swings away)"
            if origs and all(o["failed"] for o in origs):
                text += f", as in the original ({span(o['reach_error'] for o in origs)} px)"
            text += "."
            continue
        if _MODEL.get(c) in _DECODER and all(finite(_gain(lams, c, v)) and _gain(lams, c, v) < 2 for v in high):
            text += (
                f": the {_DECODER[_MODEL[c]]}'s gain stays at {gains} there, below the divergence bound of 2 "
                "(notebook 08)"
            )
        base = _at_value(df, c, "pi_vis", 6e-3)
        text += (
            f". The runs reach red in {joined([num(s['reach_time'], 0) for s in cells])} steps (median; baseline "
            f"{num(base['reach_time'] if base else None, 0)})."
        )
        if _MODEL.get(c) in _DECODER:
            text += " The original's decoder was stronger in some direction, or less smooth, than ours."
    return text


def precisions(df: pd.DataFrame, claims: pd.DataFrame, outliers: pd.DataFrame, lams: Mapping | None = None) -> str:
    """Notebook 07 (§5.4, Appendix B.2): the failure and permanence claims and the original's outliers.

    df: the sweeps, one row per (condition, swept value, seed); claims: analysis.claims_precisions per
    condition; outliers: analysis.outliers per condition; lams: stability.model_lambdas (per-step visual gains
    at the high pi_vis values), optional.
    """
    conds = _conditions(claims)
    first = "thesis" if "thesis" in conds else conds[0]
    rest = [c for c in conds if c != first]

    def verdicts(claim: str) -> dict[str, str]:
        return {c: _verdict(claims, "verdict", condition=c, claim=claim) for c in conds}

    lines = [
        _seed_line(
            df.groupby(["condition", "trial", *[v for v in _SYMBOLS if v in df]], dropna=False).seed.nunique(), "value"
        )
    ]

    s1 = {c: _at_value(df, c, "alpha", 1.0) for c in conds}
    text = (
        f'* **"α near 1 makes reach fail": {under(verdicts("alpha near 1 makes reach fail"))}.** At α = 1 vision '
        "is switched off ((1 − α) π_vis = 0)."
    )
    o = _original("alpha", 1.0)
    if s1[first]:
        text += (
            f" Under `{first}` {_fail_words(s1[first]['failed'], s1[first]['n'])}: the median final reach error "
            f"is {num(s1[first]['reach_error'])} px (original {num(o['reach_error'] if o is not None else None)} "
            "px)."
        )
        if _fails(s1[first]):
            text += (
                " As in the original, the believed red converges to the focus-set mean, 3.4 px off-centre, "
                "while the true red drifts away: with nothing to correct it, the proprioceptive intention turns "
                "the camera by the believed angle, and the belief's own error moves the camera."
            )
        s, o9 = _at_value(df, first, "alpha", 0.9), _original("alpha", 0.9)
        if s:
            text += f" At α = 0.9 our runs {'fail too' if _fails(s) else 'do not fail'} ({num(s['reach_error'])} px)"
            text += (
                f", where the original's single run did not ({num(o9['reach_error'])} px)."
                if _fails(s) and o9 is not None and not o9["failed"]
                else "."
            )
    for c in rest:
        s, base = s1[c], _at_value(df, c, "alpha", 0.5)
        if s and not s["failed"] and c == "ideal":
            text += (
                f" Under `{c}` the first belief is the encoder's accurate one and the agent dead-reckons a "
                f"static target: {num(s['reach_error'])} px, worse than at the baseline "
                f"({num(base['reach_error'] if base else None)} px) but not failed."
            )
        elif s:
            text += f" Under `{c}` {_fail_words(s['failed'], s['n'])} ({num(s['reach_error'])} px)."
    text += " (The thesis text says α = 1 shuts off proprioception; in Eq. 3.10 and the code it shuts off vision.)"
    lines.append(text)

    low = {c: _at_value(df, c, "pi_vis", 1e-4) for c in conds}
    text = f'* **"A low π_vis fails to adapt": {under(verdicts("a low pi_vis fails to adapt"))}.**'
    if low[first]:
        o = _original("pi_vis", 1e-4)
        text += (
            f" At π_vis = 1e-4 {_fail_words(low[first]['failed'], low[first]['n'])} under `{first}` "
            f"({num(low[first]['reach_error'])} px; original {num(o['reach_error'] if o is not None else None)} "
            "px)"
        )
        also = [v for v in _values(df, "pi_vis") if 1e-4 < v < 6e-3 and _fails(_at_value(df, first, "pi_vis", v))]
        if also:
            errs = [num(_at_value(df, first, "pi_vis", v)["reach_error"]) for v in also]
            text += f", and so do {joined([value(v) for v in also])} ({joined(errs)} px)"
            ok = [(v, o) for v in also if (o := _original("pi_vis", v)) is not None and not o["failed"]]
            if ok:
                text += f", where the original's runs reached ({joined([num(o['reach_error']) for _, o in ok])} px)"
        text += "."
        if also:
            text += (
                " The calibrated decoder is weak, so vision needs a larger precision to hold the belief than in "
                "the original."
            )
    for c in rest:
        if low[c]:
            text += (
                f" Under `{c}` {_fail_words(low[c]['failed'], low[c]['n'])} there ({num(low[c]['reach_error'])} px)."
            )
    lines.append(text)

    high = [v for v in (5e-2, 1e-1) if any(at(_values(df, "pi_vis"), v))]
    text = f'* **"A high π_vis is unstable": {under(verdicts("a high pi_vis is unstable"))}.**'
    if high:
        text += _high_pi_text(df, conds, high, lams)
    lines.append(text)

    for var in ("beta", "k"):
        claim = f"{var} matters little for accuracy, more for object permanence"
        sym = _SYMBOLS[var]
        ref = sweep_reference(var)
        ok = ref[~failed(ref)]
        t_acc = rel_spread(ok["reach_error"])
        t_perm = float(np.fmax(rel_spread(ok["opm"]), rel_spread(ok["perception_error_other"])))
        said = [
            f"{num(_get(claims, 'larger_mean', condition=c, claim=claim))} against "
            f"{num(_get(claims, 'smaller_mean', condition=c, claim=claim))} (`{c}`)"
            for c in conds
        ]
        text = (
            f'* **"{sym} matters little for accuracy, more for object permanence": {under(verdicts(claim))}.** '
            f"The relative spread over the {sym} grid of permanence (OPM or the unseen ball's error) against "
            f"that of the reach error is {joined(said)}; the thesis's runs give {num(t_perm)} against {num(t_acc)}."
        )
        if var == "k":
            ks = _values(df, "k")
            bad = [v for v in ks if _fails(_at_value(df, first, "k", v))]
            orig_bad = [value(v) for v in ref.loc[failed(ref), "k"]]
            if bad:
                tail = bad == ks[ks.index(bad[0]) :] and len(bad) > 1
                verb = "makes" if tail or len(bad) == 1 else "make"
                meds = [_at_value(df, first, "k", v)["reach_error"] for v in bad]
                clipped = all(abs(m - CLIPPED_PX) < 0.05 for m in meds)
                text += (
                    f" Under `{first}`, {f'k ≥ {value(bad[0])}' if tail else f'k = {joined([value(v) for v in bad])}'} "
                    f"{verb} reach fail ({'both red coordinates clipped, ' if clipped else 'median '}{span(meds)} "
                    f"px), where in the original {f'only k = {joined(orig_bad)}' if orig_bad else 'no k'} did."
                )
                if {value(v) for v in bad if v > 0.06} - set(orig_bad):
                    text += " A stronger intention gain pulls the weakly held belief, and with it the camera, away."
            if ks:
                slow = {c: _at_value(df, c, "k", ks[0]) for c in conds}
                base = {c: _at_value(df, c, "k", 0.06) for c in conds}
                o = _original("k", ks[0])
                times = [f"{num(slow[c]['reach_time'] if slow[c] else None, 0)} steps under `{c}`" for c in conds]
                bases = [num(base[c]["reach_time"] if base[c] else None, 0) for c in conds]
                if any(slow[c] and finite(slow[c]["reach_time"]) for c in conds):
                    text += (
                        f" At k = {value(ks[0])} the reach takes {joined(times)} (median; at the baseline k = 0.06: "
                        f"{joined(bases)}; original {num(o['reach_time'] if o is not None else None, 0)})."
                    )
        lines.append(text)

    if len(outliers):
        orig_failed = _numbers(outliers["original_reach_error"]) > FAIL_PX
        bad, late = outliers[orig_failed], outliers[~orig_failed]
        counts = bad["ours_failed"].astype(str).str.split("/", expand=True).astype(int) if len(bad) else None
        k = {c: int(counts[0][bad.condition == c].sum()) if counts is not None else 0 for c in conds}
        n = {c: int(counts[1][bad.condition == c].sum()) if counts is not None else 0 for c in conds}
        quiet = [c for c in conds if not k[c]]
        cases = list(dict.fromkeys(zip(bad.parameter, bad.value)))
        names = joined([f"{_SYMBOLS.get(p, p)} = {value(v)}" for p, v in cases])
        if len(bad) and len(quiet) == len(conds):
            head = f"**The original's outliers were single-run accidents under {_all(quiet, len(conds))}.**"
        elif len(bad):
            head = f"**The original's failed runs recur under {joined([f'`{c}`' for c in conds if k[c]])}.**"
        else:
            head = "**The original's outliers.**"
        text = f"* {head}"
        if len(bad):
            fail = (
                f"none of our seeds fails there under {_all(conds, len(conds), negated=True)}"
                if not any(k.values())
                else f"our seeds fail {joined([f'{k[c]} of {n[c]} under `{c}`' for c in conds])}"
            )
            text += (
                f" At {names}, where the one original run failed (reach error {span(bad['original_reach_error'])} "
                f"px), {fail} (median {span(bad['ours_reach_error_median'])} px)."
            )
        if len(late):
            per = []
            for p, v in dict.fromkeys(zip(late.parameter, late.value)):
                r = late[(late.parameter == p) & at(late.value, v)]
                times = " / ".join(
                    num(_get(r, "ours_reach_time_median", condition=c), 0).replace("n/a", "none") for c in conds
                )
                per.append(
                    f"{_SYMBOLS.get(p, p)} = {value(v)} ({num(r.original_reach_time.iloc[0], 0)} steps): {times}"
                )
            text += (
                f" Where the original reached late, ours take (median steps, {' / '.join(f'`{c}`' for c in conds)}) "
                f"{joined(per)}."
            )
        lines.append(text)
    lines.append(fragile(claims))
    return "\n".join(filter(None, lines))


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
    """Notebook 08: which ingredient of the thesis condition brings which claim back.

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
    lines = [_seed_line(counts, "quantity")]

    lag = {c: stat("focus_moving: lag-1 autocorrelation", c) for c in [*conds, "original"]}
    amp = {c: stat("focus_moving: period-2 amplitude (px)", c) for c in [*conds, "original"]}
    smooth = [FACTOR[c] for c in singles if lag[c] > 0]
    if lag["ideal"] > 0:
        head = (
            "**There is no sawtooth to remove: under `ideal` the belief about the moving ball already lags smoothly.**"
        )
    elif smooth:
        head = (
            f"**The moving ball's sawtooth goes away with the {joined(smooth)}{' alone' if len(smooth) == 1 else ''}.**"
        )
    else:
        head = "**No single factor removes the moving ball's sawtooth.**"
    text = (
        f"* {head} Under `ideal` the belief error about the moving ball "
        f"{'alternates every step' if lag['ideal'] < 0 else 'lags smoothly'} (lag-1 autocorrelation "
        f"{_signed(lag['ideal'])}, amplitude {num(amp['ideal'], 2)} px)"
    )
    g = _get(gains, "gain_ideal", preset="focus_moving")
    text += (
        f": a per-step visual gain of about {num(g, sig=2)} is past the edge of explicit Euler's stability."
        if g > 1
        else "."
    )
    if "ideal+vae" in conds:
        alike = np.sign(lag["ideal+vae"]) == np.sign(lag["original"])
        text += (
            f" With the calibrated decoder alone it {'lags smoothly' if lag['ideal+vae'] > 0 else 'alternates'}"
            f"{', as in the original' if alike else ', unlike the original'} ({_signed(lag['ideal+vae'])} "
            f"against {_signed(lag['original'])}; amplitude {num(amp['ideal+vae'], 2)} against "
            f"{num(amp['original'], 2)} px)."
        )
    same = [c for c in ("ideal+focus", "ideal+async") if c in conds and abs(lag[c] - lag["ideal"]) < 0.1]
    if len(same) == 2:
        text += " The focus sets and the sensing change nothing here."
    lines.append(text)

    rt = "baseline: reach_time"
    o, osd = _get(table, "original", quantity=rt), _get(table, "original_sd", quantity=rt)
    spread = [c for c in conds if q(rt, c, "sd") >= osd / 2]
    names = [FACTOR[c] for c in spread if c in singles]
    if "ideal" in spread:
        head = "**The seeds spread as the original's repeats do already under `ideal`.**"
    elif names:
        head = f"**The seed spread is {joined(names)}'s{' alone' if len(names) == 1 else ''}.**"
    else:
        head = "**No condition gives the seeds the original's spread.**"
    with_ = joined([f"with the {FACTOR[c]} {pm(q(rt, c), q(rt, c, 'sd'))}" for c in singles])
    text = (
        f"* {head} Under `ideal` a seed only draws the action noise, and the baseline's reach time is "
        f"{pm(q(rt, 'ideal'), q(rt, 'ideal', 'sd'))} steps over {num(q(rt, 'ideal', 'n'), 0)} seeds. "
        f"{_cap(with_)}, and under `thesis` {pm(q(rt, 'thesis'), q(rt, 'thesis', 'sd'))}, against the "
        f"original's four repeats, {pm(o, osd)}."
    )
    lines.append(text)

    r = {c: ratio(_FORGETS_CLAIM, c) for c in conds}
    carriers = [c for c in singles if finite(r["thesis"]) and r[c] >= 0.5 * r["thesis"] > 0]
    head = (
        f"**The unseen ball is forgotten (Table 5.1) because of the {FACTOR[carriers[0]]}.**"
        if len(carriers) == 1
        else "**How much the unseen ball is forgotten (Table 5.1).**"
    )
    text = (
        f"* {head} The claim is {under({c: verdict(_FORGETS_CLAIM, c) for c in conds})}, at {pct(r['ideal'])} "
        f"of the thesis's effect under `ideal`, {joined([f'{pct(r[c])} with the {FACTOR[c]}' for c in singles])}, "
        f"and {pct(r['thesis'])} under `thesis`."
    )
    if carriers == ["ideal+vae"]:
        text += (
            " A weak decoder cannot push the belief about an unseen ball back to the image edge, so the mean "
            "intention drags it behind red."
        )
    opm = f"{_OPM} (invisible)"
    back = _word(verdicts, "brought back by", claim=opm)
    if back not in ("", "none", "(reproduced in ideal)"):
        effect = " of the thesis's effect"
        shares = [
            f"{pct(ratio(opm, c))}{effect if i == 0 else ''} "
            + (f"with the {FACTOR[c]}" if c in singles else f"under `{c}`")
            for i, c in enumerate(c for c in conds if verdict(opm, c) == "reproduced")
        ]
        by = [b for b in back.split(", ") if b != FACTOR["thesis"]]
        text += f" The higher OPM of closest mode comes back with the {joined(by, 'or')} ({', '.join(shares)})."
    lines.append(text)

    fails = ("alpha near 1 makes reach fail", "a low pi_vis fails to adapt")
    backs = {cl: [c for c in singles if verdict(cl, c) == "reproduced"] for cl in fails}
    words = {cl: joined([f"the {FACTOR[c]}" for c in b], "or") if b else "no single factor" for cl, b in backs.items()}
    either = "either " if all(len(b) == 2 for b in backs.values()) else ""
    if not any(backs.values()):
        head = "**No single factor makes α = 1 and π_vis = 1e-4 fail again.**"
    elif words[fails[0]] == words[fails[1]]:
        head = f"**α = 1 and π_vis = 1e-4 fail again with {either}{words[fails[0]]}.**"
    else:
        head = f"**α = 1 fails again with {words[fails[0]]}, π_vis = 1e-4 with {words[fails[1]]}.**"
    text = f"* {head}"
    for quantity, orig_label in (("alpha = 1: reach_error", "α = 1"), ("pi_vis = 0.0001: reach_error", "π_vis = 1e-4")):
        per = joined([f"{num(q(quantity, c))} px with the {FACTOR[c]}" for c in singles])
        text += (
            f" At {orig_label} the final reach error is {per} ({num(q(quantity, 'ideal'))} under `ideal`, "
            f"{num(q(quantity, 'thesis'))} under `thesis`; original "
            f"{num(_get(table, 'original', quantity=quantity))})."
        )
    if q("alpha = 1: reach_error", "ideal") <= FAIL_PX:
        text += " Under `ideal` the agent dead-reckons the static target from an accurate first belief."
    if "ideal+focus" in backs[fails[0]]:
        text += " With the author's focus sets it converges to their off-centre mean (18.6, 16.4) px."
    if "ideal+vae" in backs[fails[0]]:
        text += " With a weak decoder vision cannot hold the belief against the intention."
    lines.append(text)

    lost = verdicts[verdicts["lost by"].fillna("").astype(str) != ""]
    if len(lost):
        labels = list(dict.fromkeys(_label(c) for c in lost.claim))
        text = f"* **Lost: {joined(labels)}.**"
        drift = lost[lost.claim.str.startswith(_DRIFT)]
        if len(drift):
            by = list(dict.fromkeys(x for s in drift["lost by"] for x in str(s).split(", ") if x != "all together"))
            text += (
                f" The small drift of closest mode under `ideal` ({span(100 * _numbers(drift['ideal ratio']), 0)} % "
                f"of the thesis's effect) disappears with {joined([f'the {b}' for b in by], 'or')}."
            )
            if FACTOR["ideal+focus"] in by:
                text += " It was a by-product of the ideal focus sets' centred, tight rows."
        errs = [q(f"closest, {s}: reach_error", c) for s in ("visible", "invisible") for c in conds]
        if max(errs) < FAIL_PX:
            orig = [_get(table, "original", quantity=f"closest, {s}: reach_error") for s in ("visible", "invisible")]
            text += (
                f" The original's large drift ({num(orig[0])} / {num(orig[1])} px) appears in no condition (ours: "
                f"at most {num(max(errs))} px). Its believed red sat near (16.5, 17.5) px while the true red "
                "drifted away; in ours vision keeps the belief on the true red, and the camera with it "
                "(notebook 05 splits the belief's motion into its intention and vision terms)."
            )
        if (lost.claim == "a high pi_vis is unstable").any():
            g_ideal, g_cal = _gain(lams, "ideal", 5e-2), _gain(lams, "thesis", 1e-1)
            if finite(g_ideal):
                text += (
                    " The high-π_vis failure needs the sharp decoder, whose gain at π_vis = 0.05 is about "
                    f"{num(g_ideal, sig=2)}."
                )
            if finite(g_cal) and g_cal < 2:
                text += (
                    " The thesis decoder stays below the divergence bound there: its gain is "
                    f"{num(g_cal, sig=2)} at π_vis = 0.1."
                )
        lines.append(text)

    none = verdicts[verdicts["brought back by"] == "none"]
    if len(none):
        labels = list(dict.fromkeys(_label(c) for c in none.claim))
        opposite = all(_numbers(none[f"{c} ratio"]).lt(0).all() for c in conds if f"{c} ratio" in none)
        text = (
            f"* **Not brought back by any factor**: {joined(labels)}"
            f"{' (the opposite order in every condition)' if opposite else ''}. "
            "Notebook 06 checks the 20 % mode ratio."
        )
        lines.append(text)

    rate = "baseline: relaxation rate (1/step)"
    relax = "thesis-relax" if "thesis-relax" in conds else "thesis"
    o, ours = stat(rate, "original"), stat(rate, relax)
    g, target = calibration.get("model_rate", np.nan), calibration.get("target_rate", np.nan)
    matched = finite(ours) and 0.5 <= ours / o <= 2
    head = (
        f"**Under `{relax}` the closed-loop relaxation slope matches the original's too.**"
        if matched
        else f"**What the earlier calibration (`{relax}`) does not match: the closed-loop relaxation slope.**"
    )
    by = "equals the original's baseline rate by construction" if abs(g / target - 1) <= 0.1 else "misses its target"
    text = (
        f"* {head} The calibrated decoder's per-step visual relaxation rate {by} ({num(g, sig=2)} against "
        f"{num(target, sig=2)}). Yet the regression of the belief change on the "
        f"belief error gives {num(ours, sig=2)} in our closed loop against the original's {num(o, sig=2)}"
        + (f", and {num(stat(rate, 'thesis'), sig=2)} under `thesis`." if relax != "thesis" else ".")
    )
    if not matched:
        text += (
            " In ours, the first belief is the accurate encoder mean and the intention carries the belief along "
            "with the truth. In the original, the first encoding was 3.6 px off and the belief trailed the truth "
            "by about 2 px through the saccade (docs/calibration.md)."
        )
    lines.append(text)
    lines.append(fragile(verdicts, conds))
    return "\n".join(filter(None, lines))


def rules(table: pd.DataFrame) -> str:
    """Notebook 08's bottom-up section: which action rules reach the target, and how each moves the belief
    about the unseen ball. table: analysis.rules.table."""
    from .rules import reaching

    conds = _conditions(table)
    lines = []
    for c in conds:
        t = table[table.condition == c]
        ok = reaching(table, c)
        every = [r.rule for r in t.itertuples() if str(r.reached).split("/")[0] == str(r.reached).split("/")[1]]
        none = [r for r in t.rule if r not in ok]
        who = joined([f"`{r}`" for r in ok]) if ok else "no rule"
        text = f"* **Under `{c}` {who} reach{'es' if len(ok) <= 1 else ''} the target"
        text += f"{' in every seed' if ok and set(ok) == set(every) else ''}.**"
        if none:
            far = [f"`{r.rule}` {num(r.final_radius_px)} px" for r in t.itertuples() if r.rule in none]
            text += f" The target ends {joined(far)} from the centre (mean over seeds) without a reach."
        times = [f"`{r.rule}` {num(r.reach_time_median, 0)}" for r in t.itertuples() if r.rule in ok]
        if times:
            text += f" Median reach time (steps): {joined(times)}."
        text += (
            f" The belief about the unseen ball drifts {span(t.other_drift_px)} px from its first value and travels "
            f"{span(t.other_path_px)} px in all; the target's final believed radius is "
            f"{span(t.final_believed_radius_px)} px."
        )
        lines.append(text)
    return "\n".join(lines)


STATISTIC_RATIO = (0.67, 1.5)
"""A statistic of ours within this ratio of the original's fit set counts as matching it."""


def _onset(pi: float) -> str:
    return f"from {value(pi)} on" if finite(pi) else "never in the sweep"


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
    fit traded against each other. table: factors.statistics_table."""
    conds = [c.removesuffix(" ratio") for c in table.columns if c.endswith(" ratio")]
    defined = table[np.isfinite(_numbers(table["fit"]))]
    lo, hi = STATISTIC_RATIO
    said = []
    for c in conds:
        r = _numbers(defined[f"{c} ratio"])
        said.append(f"{int(((r >= lo) & (r <= hi)).sum())} under `{c}`")
    lines = [
        f"* **Of the {_count(len(defined))} statistics of the original's fit set, ours lie within {lo:g}-{hi:g} "
        f"times the original's for {joined(said)}.**"
    ]

    def stat(name: str, col: str) -> float:
        return _get(table, col, statistic=name)

    first = joined([f"{num(stat('first_error_median_px', c), 2)} px under `{c}`" for c in conds])
    onset = joined([f"{_onset(stat('period2_onset_pi', c))} under `{c}`" for c in conds])
    lines.append(
        f"* The original's first encoding of a ball in view was {num(stat('first_error_median_px', 'fit'), 2)} px "
        f"off at the median (fit set; {num(stat('first_error_median_px', 'check'), 2)} px in the check set); ours "
        f"is {first}. Its belief alternated every step (period 2, above 0.2 px) from π_vis = "
        f"{value(stat('period2_onset_pi', 'fit'))} on; ours {onset}."
    )
    if tradeoff is not None and len(tradeoff):
        lines.append(_tradeoff(tradeoff))
    return "\n".join(lines)
