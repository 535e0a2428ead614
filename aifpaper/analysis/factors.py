"""Why the numbers differ (notebook 08): every thesis quantity and claim under each condition.

The conditions go from ``ideal`` (sharp VAE, own focus sets, synchronous sensors) to ``thesis`` (all three
calibrated ingredients), through one single-factor condition per ingredient. For each quantity (the Table 5.1
cells, the baseline band, alpha = 1, pi_vis = 1e-4, pursuit of the moving ball) the table puts our mean and
sd over seeds beside the original's value; for each claim it gives the verdict under every condition and
the factors that turn a verdict of ``ideal`` into "reproduced". factors_values and statistics_values compute
what notebook 08's factor analysis and its perception statistics say.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping

import numpy as np
import pandas as pd

from .. import calibration, fit, reference
from ..plumbing.profiles import Profile
from ..sweep import default_workers, run_sweep, run_trials_pooled
from ..trial import presets
from . import claims, fragility, modes, precisions, prose, runs
from .precisions import FAIL_PX, baseline_gain
from .prose import finite, in_words, joined, num, pm, span, under
from .tables import fragile, number_at, numbers, text_at, verdict_at

CONDITIONS = ("ideal", "ideal+vae", "ideal+decoder", "ideal+focus", "ideal+async", "ideal+encoder", "thesis-relax",
              "thesis")  # fmt: skip
"""The factor analysis's conditions, from ideal to thesis (aifpaper.conditions)."""
FACTOR = {"ideal+vae": "calibrated VAE", "ideal+decoder": "fitted blob decoder",
          "ideal+focus": "original-statistics focus sets", "ideal+async": "asynchronous sensing",
          "ideal+encoder": "original first-encoding error", "thesis-relax": "earlier thesis recipe",
          "thesis": "all together"}  # fmt: skip
"""What each condition adds to ideal ("all together": the thesis condition's fitted blob decoder, focus sets,
sensing and first-encoding error; "earlier thesis recipe": the calibrated VAE with the same focus sets and
sensing, without the first-encoding error)."""
T51 = ("modes_visible_mean", "modes_invisible_mean", "modes_visible_closest", "modes_invisible_closest")
CELLS = ({"alpha": 0.5}, {"alpha": 1.0}, {"pi_vis": 1e-4}, {"pi_vis": 6e-3}, {"pi_vis": 5e-2}, {"pi_vis": 1e-1})
"""Baseline-trial cells of the failure claims (alpha = 0.5 and pi_vis = 6e-3 are the baseline itself)."""


def run(profile: Profile, conditions=CONDITIONS, vjp_scale: float = 1.0, workers: int | None = None) -> dict:
    """Run every trial of the factor analysis; returns {"t51": {condition: table_5_1}, "baseline": {condition:
    [logs]}, "sweep": run_sweep DataFrame (a "condition" column), "moving": {condition: [logs]}}. vjp_scale:
    the agents' AgentParams.vjp_scale (analysis.fragility.LAST_BIT for the perturbed replicate). workers:
    processes to run the trials and the sweep on (None: every core, sweep.default_workers(); 1: this process),
    each part on a pool of its own where it pays (sweep.run_trials_pooled, run_sweep); the results are the same."""
    workers = default_workers() if workers is None else workers
    got = runs.run_conditions([*T51, "precision_baseline"], profile, conditions, n_seeds=profile.seeds_table,
                              workers=workers, vjp_scale=vjp_scale)  # fmt: skip
    baseline = {c: got[c].pop("precision_baseline") for c in conditions}
    t51 = {c: modes.table_5_1(got[c]) for c in conditions}
    base = fragility.perturbed(presets["precision_baseline"], vjp_scale)
    base = dataclasses.replace(base, length=profile.length(400))
    grid = [{"condition": c, **cell} for c in conditions for cell in CELLS]
    sweep = run_sweep(base, grid, seeds=range(profile.seeds_table), batch_size=256, progress=False, workers=workers)
    moving = runs.run_conditions(["focus_moving"], profile, conditions, workers=workers, vjp_scale=vjp_scale)
    moving = {c: m["focus_moving"] for c, m in moving.items()}
    return {"t51": t51, "baseline": baseline, "sweep": sweep, "moving": moving}


def quantities(res: Mapping) -> pd.DataFrame:
    """One row per quantity: ours (mean, sd, n) under each condition, the original's value and its band."""
    conds = list(res["t51"])
    band = reference.reference_metrics()["baseline_replicates"]["stats"]
    author = {v: k for k, v in runs.AUTHOR.items()}
    rows = []

    def add(group: str, quantity: str, unit: str, per: dict, original: float, orig_sd: float = np.nan):
        row = {"group": group, "quantity": quantity, "unit": unit, "original": original, "original_sd": orig_sd}
        for c in conds:
            st = per[c] if isinstance(per[c], claims.SeedStats) else claims.SeedStats.of(per[c])
            row |= {f"{c} mean": st.mean, f"{c} sd": st.sd, f"{c} n": st.n}
        rows.append(row)

    for mode, vis in modes.TABLE_5_1_RUNS:
        label = f"{mode}, {vis}"
        for metric in modes.TABLE_5_1:
            per, thesis = {}, np.nan
            for c in conds:
                t = res["t51"][c]
                r = t[(t.run == label) & (t.metric == metric)]
                if len(r):
                    r = r.iloc[0]
                    per[c] = claims.SeedStats(float(r["ours_mean"]), float(r["ours_sd"]), int(r["n"]))
                    thesis = r["thesis"] if pd.notna(r["thesis"]) else r["original_log"]
                else:
                    per[c] = claims.SeedStats(np.nan, np.nan, 0)
            add("Table 5.1", f"{label}: {metric}", runs.UNITS[metric], per, float(thesis))
    sw = res["sweep"]
    base = {c: runs.metrics_frame(res["baseline"][c]) for c in conds}
    for metric in ("reach_error", "reach_time", "reach_stability", "perception_error_other", "opm"):
        st = band.get(author.get(metric, metric), {})
        per = {c: base[c][metric] for c in conds}
        add("baseline band", f"baseline: {metric}", runs.UNITS[metric], per, st.get("mean", np.nan),
            st.get("sd", np.nan))  # fmt: skip
    for var, value, orig in (("alpha", 1.0, 25.83), ("pi_vis", 1e-4, 15.35)):
        per = {c: sw[(sw.condition == c) & np.isclose(pd.to_numeric(sw[var], errors="coerce"), value)]["reach_error"]
               for c in conds}  # fmt: skip
        add("failures", f"{var} = {value:g}: reach_error", "px", per, orig)
    ex4 = reference.load("ex4-focus_on_moving/red")
    p2 = calibration.period2(ex4, 0)
    o = runs.original_metrics("ex4-focus_on_moving/red", 0, 1)
    for q, orig, f in (
        ("reach_time", o["reach_time"], lambda lg: runs.summarize_log(lg)["reach_time"]),
        ("reach_error", o["reach_error"], lambda lg: runs.summarize_log(lg)["reach_error"]),
        ("belief-error lag-1 autocorrelation", p2["lag1"], lambda lg: calibration.period2(lg, 0)["lag1"]),
        ("belief period-2 amplitude (px)", p2["amplitude"], lambda lg: calibration.period2(lg, 0)["amplitude"]),
    ):
        add("moving pursuit", f"focus_moving: {q}", "", {c: [f(lg) for lg in res["moving"][c]] for c in conds}, orig)
    return pd.DataFrame(rows)


def _claims(res: Mapping) -> dict[str, pd.DataFrame]:
    per = {}
    for c in res["t51"]:
        mode_claims = modes.claims_modes(res["t51"][c])
        sw = res["sweep"][res["sweep"].condition == c].drop(columns="condition")
        prec = precisions.claims_precisions(sw)
        prec = prec[prec["claim"].str.contains("fail|unstable")]
        per[c] = pd.concat([mode_claims, prec], ignore_index=True)
    return per


def verdicts(res: Mapping, replicate: Mapping | None = None) -> pd.DataFrame:
    """One row per claim: the verdict under each condition, the factors under which a claim that ideal does not
    reproduce is reproduced ("brought back by"), and those under which one that ideal reproduces is not
    ("lost by"). replicate: run()'s results with vjp_scale = fragility.LAST_BIT; with it each condition's
    verdict gets "<condition> perturbed" and "<condition> fragile" columns (fragility.mark_fragile), a row a
    `fragile` column, and a fragile verdict brings back nothing and loses nothing."""
    per = _claims(res)
    if replicate is not None:
        rep = _claims(replicate)
        per = {c: fragility.mark_fragile(per[c], rep[c]) for c in per}
    return merge(per)


def merge(per: Mapping[str, pd.DataFrame]) -> pd.DataFrame:
    """The claim tables of each condition (same claims, same order: columns claim, metric, verdict and
    optionally effect_ratio, verdict_perturbed and fragile) side by side, with "brought back by" and "lost by"
    (see verdicts)."""
    conds = list(per)
    first = per[conds[0]]
    keys = list(zip(first["claim"], first["metric"] if "metric" in first else [""] * len(first)))
    out = []
    for i, (claim, metric) in enumerate(keys):
        row = {"claim": claim, "metric": metric}
        sure = {}
        for c in conds:
            row[c] = per[c]["verdict"].iloc[i]
            if "effect_ratio" in per[c]:
                row[f"{c} ratio"] = per[c]["effect_ratio"].iloc[i]
            flag = False
            if "fragile" in per[c]:
                (twin, fcol), (p_twin, p_flag) = fragility.twins(c), fragility.twins("verdict")
                row[twin] = per[c][p_twin].iloc[i]
                row[fcol] = flag = bool(per[c][p_flag].iloc[i])
            sure[c] = fragility.counted(row[c], flag)
        ideal_ok = sure.get("ideal") == "reproduced"
        back = [FACTOR[c] for c in conds if c in FACTOR and sure[c] == "reproduced" and not ideal_ok]
        lost = [FACTOR[c] for c in conds if c in FACTOR and sure[c] != "reproduced" and ideal_ok]
        row["brought back by"] = ", ".join(back) if back else "(reproduced in ideal)" if ideal_ok else "none"
        row["lost by"] = ", ".join(lost)
        if any("fragile" in per[c] for c in conds):
            row["fragile"] = any(row.get(fragility.twins(c)[1], False) for c in conds)
        out.append(row)
    return pd.DataFrame(out)


def counts(v: pd.DataFrame) -> pd.DataFrame:
    """Verdict counts per condition (columns) from a verdicts() table; a fragile verdict counts as "fragile"
    (fragility.counted), not as its own."""
    conds = [c for c in CONDITIONS if c in v]
    per = {}
    for c in conds:
        fcol = fragility.twins(c)[1]
        flags = v[fcol] if fcol in v else pd.Series(False, index=v.index)
        per[c] = pd.Series([fragility.counted(x, f) for x, f in zip(v[c], flags)]).value_counts()
    return pd.DataFrame(per).fillna(0).astype(int)


def fit_set_trials(
    profile: Profile, conditions=CONDITIONS, seed: int = 0, workers: int | None = None
) -> dict[str, dict[str, pd.DataFrame]]:
    """Our counterpart of the original's fit set under each condition: the precision baseline with every value
    of the four Appendix B.2 grids (ex8) and focus_moving (ex4), one seed each, in one batch.
    {condition: {name: log}}, names "<parameter>=<value>" and "focus_moving". workers: processes (None: every
    core; 1: this process), where the trials pay for a pool (sweep.run_trials_pooled); the logs are the same."""
    jobs = [(c, name, spec) for c in conditions for name, spec in fit.fit_set_specs(c, profile.length(400), seed)]
    logs = run_trials_pooled([spec for *_, spec in jobs], workers=workers)
    out: dict[str, dict[str, pd.DataFrame]] = {c: {} for c in conditions}
    for (c, name, _), log in zip(jobs, logs):
        out[c][name] = log
    return out


def statistics_table(trials: Mapping[str, Mapping[str, pd.DataFrame]]) -> pd.DataFrame:
    """The perception statistics vector (calibration.statistics_vector) of the original's fit and check sets
    beside ours under each condition (fit_set_trials, with its pi_vis values as the pi sweep); "<condition>
    ratio" is ours over the original's fit set."""
    table = calibration.original_vector()
    for c, logs in trials.items():
        pis = {float(n.split("=")[1]): lg for n, lg in logs.items() if n.startswith("pi_vis=")}
        table = with_vector(table, c, calibration.statistics_vector(logs, pis))
    return table


def with_vector(stats: pd.DataFrame, name: str, vector: Mapping[str, float]) -> pd.DataFrame:
    """A statistics table (statistics_table) with one more vector as the column `name`, and "<name> ratio",
    its ratio to the original's fit set (a new table; `stats` is left as it is)."""
    out = stats.assign(**{name: stats["statistic"].map(vector)})
    with np.errstate(invalid="ignore", divide="ignore"):
        out[f"{name} ratio"] = out[name] / out["fit"]
    return out


def loss_table(stats: pd.DataFrame) -> pd.DataFrame:
    """The fit's loss (calibration.fit_loss) of every statistics vector of statistics_table against the
    original's fit set: one row per vector ("original check set", then each condition), one column per
    mechanism of calibration.LOSS_GROUPS and "loss" (their mean). The original's check set is the yardstick:
    how far the original's own logs of other trials lie from its fit set. Its period-2 statistics are not
    measured (no pi_vis sweep), so its period-2 loss is NaN and its total the mean of the other groups."""
    fit_v = dict(zip(stats["statistic"], stats["fit"]))
    cols = ["check", *[c.removesuffix(" ratio") for c in stats.columns if c.endswith(" ratio")]]
    rows = []
    for c in cols:
        ours = dict(zip(stats["statistic"], stats[c]))
        target = fit_v if c != "check" else {s: v for s, v in fit_v.items() if not s.startswith("period2_")}
        loss = calibration.fit_loss(ours, target)
        rows.append({"vector": "original check set" if c == "check" else c, **loss})
    return pd.DataFrame(rows)[["vector", *calibration.LOSS_GROUPS, "loss"]]


def fit_tradeoff(grid: pd.DataFrame) -> pd.DataFrame:
    """What each mechanism alone would have chosen on the fit's grid (a bundle card's fit.grid: one row per
    point, contrast, width_px, each group's loss and the total "loss"): one row per group of
    calibration.LOSS_GROUPS with its own best point (contrast, width_px), its loss there and the total loss
    there, beside its loss at the chosen point (least total loss; ties to the first)."""
    g = pd.DataFrame(grid)
    chosen = g.iloc[int(np.argmin(g["loss"].to_numpy()))]
    rows = []
    for group in calibration.LOSS_GROUPS:
        if group not in g:
            continue
        best = g.iloc[int(np.argmin(g[group].to_numpy()))]
        rows.append({"group": group, "contrast": best["contrast"], "width_px": best["width_px"],
                     "group_loss": best[group], "total_loss": best["loss"], "group_loss_at_chosen": chosen[group],
                     "total_loss_at_chosen": chosen["loss"]})  # fmt: skip
    return pd.DataFrame(rows)


def calibration_table(res: Mapping) -> pd.DataFrame:
    """The calibration statistics, original against ours under each condition: the baseline's relaxation rate
    and refresh-stall fraction, the moving trial's period-2 amplitude and lag-1 autocorrelation."""
    conds = list(res["t51"])
    orig_base = [reference.load(n) for n in calibration.BASELINES]
    ex4 = [reference.load("ex4-focus_on_moving/red")]
    stats = (
        ("baseline: relaxation rate (1/step)", "baseline", lambda lg: calibration.relaxation_rate(lg, 0)),
        ("baseline: saccade stall fraction", "baseline", lambda lg: calibration.stall_fraction(lg, 0)["fraction"]),
        ("focus_moving: period-2 amplitude (px)", "moving", lambda lg: calibration.period2(lg, 0)["amplitude"]),
        ("focus_moving: lag-1 autocorrelation", "moving", lambda lg: calibration.period2(lg, 0)["lag1"]),
    )
    rows = []
    for label, key, f in stats:
        o = claims.SeedStats.of(f(lg) for lg in (orig_base if key == "baseline" else ex4))
        row = {"statistic": label, "original": o.mean, "original_sd": o.sd}
        for c in conds:
            st = claims.SeedStats.of(f(lg) for lg in res[key][c])
            row |= {f"{c} mean": st.mean, f"{c} sd": st.sd}
        rows.append(row)
    return pd.DataFrame(rows)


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
_FORGETS_CLAIM = f"{modes.FORGETS} (invisible)"


def _label(claim: str) -> str:
    for text, label in _CLAIM_LABELS.items():
        if claim.startswith(text):
            return label
    return claim


def _signed(x: float) -> str:
    return "n/a" if not finite(x) else f"{x:+.2f}"


def factors_values(
    cal: pd.DataFrame,
    table: pd.DataFrame,
    verdicts: pd.DataFrame,
    gains: pd.DataFrame,
    lams: Mapping | None = None,
    calibration: Mapping | None = None,
) -> dict:
    """Notebook 08: which ingredient of the thesis condition brings which claim back, as the values
    notebooks/templates/08_factors.md.j2 words (conclusions.factors renders it).

    cal: factors.calibration_table; table: factors.quantities; verdicts: factors.verdicts; gains:
    stability.preset_gains of the calibrated model with a gain_ideal column; lams: stability.model_lambdas
    (the gains at the high pi_vis values), optional; calibration: the calibrated model card's "calibration"
    record (model_rate, target_rate; read from data/calibrated/ when None).
    """
    if calibration is None:
        from ..condition import VAES
        from ..vae import read_card

        calibration = read_card(VAES["calibrated"])["calibration"]

    conds = [c for c in CONDITIONS if c in verdicts]
    singles = [c for c in conds if c not in ("ideal", "thesis", "thesis-relax")]  # one ingredient each

    def q(quantity: str, c: str, stat: str = "mean") -> float:
        return number_at(table, f"{c} {stat}", quantity=quantity)

    def stat(statistic: str, c: str) -> float:
        return number_at(cal, f"{c} mean" if c != "original" else "original", statistic=statistic)

    def verdict(claim: str, c: str) -> str:
        return verdict_at(verdicts, c, claim=claim)

    def ratio(claim: str, c: str) -> float:
        return number_at(verdicts, f"{c} ratio", claim=claim)

    counts = [n for c in conds if f"{c} n" in table for n in numbers(table[f"{c} n"]).dropna().astype(int) if n]

    lag = {c: stat("focus_moving: lag-1 autocorrelation", c) for c in [*conds, "original"]}
    amp = {c: stat("focus_moving: period-2 amplitude (px)", c) for c in [*conds, "original"]}
    g = number_at(gains, "gain_ideal", preset="focus_moving")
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
    o, osd = number_at(table, "original", quantity=rt), number_at(table, "original_sd", quantity=rt)
    spread = [c for c in conds if q(rt, c, "sd") >= osd / 2]
    seeds = {
        "ideal_spreads": "ideal" in spread, "names": [FACTOR[c] for c in spread if c in singles],
        "ideal": pm(q(rt, "ideal"), q(rt, "ideal", "sd")), "n": q(rt, "ideal", "n"),
        "singles": [{"name": FACTOR[c], "pm": pm(q(rt, c), q(rt, c, "sd"))} for c in singles],
        "thesis": pm(q(rt, "thesis"), q(rt, "thesis", "sd")), "original": pm(o, osd),
    }  # fmt: skip

    r = {c: ratio(_FORGETS_CLAIM, c) for c in conds}
    carriers = [c for c in singles if finite(r["thesis"]) and r[c] >= 0.5 * r["thesis"] > 0]
    opm = f"{modes.OPM} (invisible)"
    back = text_at(verdicts, "brought back by", claim=opm)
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
             "original": number_at(table, "original", quantity=quantity)}
            for quantity, label in (("alpha = 1: reach_error", "α = 1"),
                                    ("pi_vis = 0.0001: reach_error", "π_vis = 1e-4"))
        ],
        "dead_reckons": q("alpha = 1: reach_error", "ideal") <= FAIL_PX,
        "focus": "ideal+focus" in backs[claims[0]], "vae": "ideal+vae" in backs[claims[0]],
    }  # fmt: skip

    lost = verdicts[verdicts["lost by"].fillna("").astype(str) != ""]
    losses = None
    if len(lost):
        drift = lost[lost.claim.str.startswith(modes.DRIFT)]
        by = list(dict.fromkeys(x for s in drift["lost by"] for x in str(s).split(", ") if x != "all together"))
        errs = [q(f"closest, {s}: reach_error", c) for s in ("visible", "invisible") for c in conds]
        high = bool((lost.claim == "a high pi_vis is unstable").any())
        g_ideal, g_cal = (
            (baseline_gain(lams, "ideal", 5e-2), baseline_gain(lams, "thesis", 1e-1)) if high else (np.nan, np.nan)
        )
        losses = {
            "labels": list(dict.fromkeys(_label(c) for c in lost.claim)),
            "drift": {"share": span(100 * numbers(drift["ideal ratio"]), 0), "by": by,
                      "focus": FACTOR["ideal+focus"] in by} if len(drift) else None,
            "small": max(errs) < FAIL_PX, "worst": max(errs),
            "original": [number_at(table, "original", quantity=f"closest, {s}: reach_error")
                         for s in ("visible", "invisible")],
            "g_ideal": g_ideal if finite(g_ideal) else None,
            "g_cal": g_cal if finite(g_cal) and g_cal < 2 else None,
        }  # fmt: skip

    none = verdicts[verdicts["brought back by"] == "none"]
    never = None
    if len(none):
        never = {
            "labels": list(dict.fromkeys(_label(c) for c in none.claim)),
            "opposite": all(numbers(none[f"{c} ratio"]).lt(0).all() for c in conds if f"{c} ratio" in none),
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
    return values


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


def statistics_values(table: pd.DataFrame, tradeoff: pd.DataFrame | None = None) -> dict:
    """Notebook 08's perception statistics: per condition, how many of the original's fit-set statistics ours
    match within STATISTIC_RATIO, and the first-encoding error and period-2 onset beside the original's; with
    `tradeoff` (fit_tradeoff of the thesis model's grid) also which mechanisms the fit traded against each
    other. table: statistics_table. The values notebooks/templates/08_statistics.md.j2 words (the trade-off
    bullet by _tradeoff; conclusions.statistics renders it)."""
    conds = [c.removesuffix(" ratio") for c in table.columns if c.endswith(" ratio")]
    defined = table[np.isfinite(numbers(table["fit"]))]
    lo, hi = STATISTIC_RATIO

    def stat(name: str, col: str) -> float:
        return number_at(table, col, statistic=name)

    def onset(col: str) -> str | None:
        pi = stat("period2_onset_pi", col)
        return prose.value(pi) if finite(pi) else None

    within = []
    for c in conds:
        r = numbers(defined[f"{c} ratio"])
        within.append({"c": c, "k": int(((r >= lo) & (r <= hi)).sum())})
    values = {
        "defined": in_words(len(defined)), "lo": f"{lo:g}", "hi": f"{hi:g}", "within": within,
        "first": {c: stat("first_error_median_px", c) for c in ("fit", "check", *conds)},
        "fit_onset": prose.value(stat("period2_onset_pi", "fit")), "onsets": [{"c": c, "pi": onset(c)} for c in conds],
        "tradeoff": _tradeoff(tradeoff) if tradeoff is not None and len(tradeoff) else None,
    }  # fmt: skip
    return values
