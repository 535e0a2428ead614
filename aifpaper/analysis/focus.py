"""Chapter 5.1-5.2: focus on one ball and attention shifts, checked per seed; the values notebooks 03
(focus_values) and 04 (shifts_values) word, and notebook 03's interactive trial (replay_focus)."""

from __future__ import annotations

import dataclasses
import io
from collections.abc import Iterable, Mapping, Sequence

import numpy as np
import pandas as pd

from .. import metrics, reference
from ..metrics import REACH_PX, phases, steps_to_reach
from .prose import finite, in_words, pm, span, under, where_in_image, xy
from .tables import conditions_of, last_belief, number_at, numbers, rows_where

# Notebook 03's bars, each on the median over seeds (the thesis states no numbers; these are ours)
MAX_REACH_STEPS = 200
"""The target is reached (within REACH_PX of the image centre) within this many steps."""

FINAL_PX = 2.5
"""The target's distance from the centre at the last step is at most this, px."""

UNSEEN_PX = 5.0
"""The belief about the ball that left the view stays within this radial distance of its truth, px, for
UNSEEN_WINDOW steps."""

UNSEEN_WINDOW = 50
"""Steps after the other ball leaves the view over which UNSEEN_PX is checked."""

PURSUIT_PX = 4.0
"""A moving target's mean distance from the centre after its first reach is at most this, px."""


def focus_checks(logs: Sequence[pd.DataFrame], unseen_window: int = UNSEEN_WINDOW) -> pd.DataFrame:
    """The §5.1 behaviour checks per seed: reach time, final error, and the unseen ball's belief.

    unseen_ok: the belief about the other ball stays within UNSEEN_PX (radial difference) of the truth for
    `unseen_window` steps after it leaves the view (None when it never leaves).
    """
    rows = []
    for log in logs:
        t, o = log.attrs["target"], log.attrs["other"]
        r_t = metrics.radial(log, t, "true")
        row = {"seed": log.attrs["seed"], "reach_steps": steps_to_reach(log, t), "final_px": float(r_t[-1])}
        first = metrics.time_out_of_view(log, o) if o is not None else None
        if first is not None:
            gap = np.abs(metrics.radial(log, o, "true") - metrics.radial(log, o, "est"))[first : first + unseen_window]
            row |= {
                "other_leaves_at": first,
                "unseen_max_err_px": float(gap.max()),
                "unseen_ok": bool(gap.max() <= UNSEEN_PX),
            }
        moving = logs[0].attrs["spec"]["scene"]["balls"][t]["motion"] != "static"
        if moving and row["reach_steps"] is not None:
            row["mean_px_after_reach"] = float(r_t[row["reach_steps"] :].mean())
        rows.append(row)
    return pd.DataFrame(rows)


def shift_checks(logs: Sequence[pd.DataFrame], min_steps: int = 10) -> pd.DataFrame:
    """The §5.2 checks per seed and attention phase: does the camera turn toward the newly attended ball?

    turned: the attended ball's true radial distance at the end of the phase is below its value at the
    start (or it is reached within the phase); reached_after: steps into the phase until it is within
    REACH_PX (None if never). Phases shorter than `min_steps` are left out: the timer flips on the last step of
    a 300- or 600-step trial (step 300 is a multiple of the 100-step period), and one step says nothing.
    """
    rows = []
    for log in logs:
        for i, (start, end, j) in enumerate(p for p in phases(log) if p[1] - p[0] >= min_steps):
            r = metrics.radial(log, j, "true")
            reached = steps_to_reach(log, j, start, end)
            rows.append({"seed": log.attrs["seed"], "phase": i, "attended": j, "start_step": start + 1,
                         "r_start_px": float(r[start]), "r_end_px": float(r[end - 1]), "reached_after": reached,
                         "turned": bool(r[end - 1] < r[start] or reached is not None)})  # fmt: skip
    return pd.DataFrame(rows)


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
    return numbers(rows_where(checks, condition=c, trial=trial)[name])


def _ours(tables: pd.DataFrame, c: str, trial: str, metric: str) -> tuple[float, float]:
    """(mean, sd) over seeds of one metric of a versus_original table."""
    where = {"condition": c, "trial": trial, "metric": metric}
    return number_at(tables, "ours_mean", **where), number_at(tables, "ours_sd", **where)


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
        "final_px": FINAL_PX, "orig": [number_at(tables, "original", trial=t, metric="reach_time") for t in _STATIC],
        "orig_ends": span(number_at(tables, "original", trial=t, metric="reach_error") for t in static),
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
        last = last_belief(runs_by, c, trial, 1)
        at = (
            {"where": where_in_image(*last[:2]), "xy": xy(*last[:2]), "u": last[0], "true_u": last[2]} if last else None
        )
        ends.append({"c": c, "err": err[c], "worst": worst[c], "last": at})
    return {
        "ok": ok, "leaves": _col(checks, first, trial, "other_leaves_at").median(), "ends": ends,
        "orig_err": number_at(tables, "original", trial=trial, metric="perception_error_other"),
        "unseen_px": f"{UNSEEN_PX:g}", "window": UNSEEN_WINDOW,
    }  # fmt: skip


def _focus_pursuit(tables: pd.DataFrame, checks: pd.DataFrame, lams: Mapping | None, conds: list[str]) -> dict:
    trial = "focus_moving"
    after = {c: _col(checks, c, trial, "mean_px_after_reach").median() for c in conds}
    verdicts = {c: "reproduced" if after[c] <= PURSUIT_PX else "not reproduced" for c in conds}
    first = conds[0]
    rt = {c: _ours(tables, c, trial, "reach_time") for c in conds}
    orig = number_at(tables, "original", trial=trial, metric="reach_time")
    gain = None
    if lams and "ideal" in conds and rt["ideal"][0] > rt[first][0]:
        from ..stability import preset_gains

        gain = {m: number_at(preset_gains(lams[m], [trial]), "gain", preset=trial) for m in ("ideal", "calibrated")}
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
    orig = number_at(tables, "original", trial=trial, metric="opm")
    return {
        "pms": [{"c": c, "pm": pm(*opm[c])} for c in conds], "orig": orig, "errors": span(errors),
        "unstable": max(errors) < 1.0 and max(m for m, _ in opm.values()) > 2 * orig,
    }  # fmt: skip


def focus_values(tables: pd.DataFrame, checks: pd.DataFrame, runs_by: Mapping, lams: Mapping | None = None) -> dict:
    """Notebook 03 (§5.1): reaching a static ball, the seed spread, the unseen ball, pursuit and OPM, as the
    values notebooks/templates/03_focus.md.j2 words (conclusions.focus renders it).

    tables: analysis.versus_original per condition and trial; checks: analysis.focus_checks per condition and
    trial; runs_by: the logs (where the belief about the unseen ball ends); lams: stability.model_lambdas (the
    per-step visual gains), optional. The verdicts are notebook 03's bars (above) on the medians over seeds.
    """
    conds = conditions_of(checks)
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
    return values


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
    for ph, g in rows_where(checks, **where).groupby("phase", sort=True):
        after = numbers(g["reached_after"])
        out[int(ph)] = {
            "attended": int(g["attended"].iloc[0]),
            "n": len(g),
            "reached": int(after.notna().sum()),
            "after": after.median(),
            "r_end": float(numbers(g["r_end_px"]).median()),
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


def shifts_values(checks: pd.DataFrame, original: pd.DataFrame | None = None) -> dict:
    """Notebook 04 (§5.2): does the camera turn toward, and reach, the newly attended ball, phase by phase,
    against the original log's phases (see _shift_verdict), as the values notebooks/templates/04_shifts.md.j2
    words (conclusions.shifts renders it).

    checks: analysis.shift_checks per condition and trial; original: original_shift_checks of the same trials
    (computed when None).
    """
    conds = conditions_of(checks)
    trials = [t for t in _SHIFTS if t in set(checks.trial)]
    original = original_shift_checks(trials) if original is None else original
    ours = {c: {t: _phases(checks, condition=c, trial=t) for t in trials} for c in conds}
    orig = {t: _phases(original, trial=t) for t in trials}
    turns, misses = [], []
    for c in conds:
        bad = [(t, ph, s) for t in trials for ph, s in ours[c][t].items() if s["turned"] < s["n"]]
        turns.append({"c": c, "bad": len(bad), "words": in_words(len(bad))})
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
    return values
