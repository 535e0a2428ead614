"""Chapter-level analysis the notebooks call: run a preset over seeds, tabulate metrics against the original
log, and check the thesis's behavioural claims with numbers (so no logic lives in a notebook)."""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence

import numpy as np
import pandas as pd

from . import metrics, reference
from .agent import ModeSchedule
from .profiles import ROOT, Profile
from .sweep import METRICS, summarize_log
from .trial import TrialSpec, presets, run_trials

REACH_PX = 1.5
"""A target counts as reached within this distance of the image centre, px (the author's threshold)."""


def specs_for(name: str, profile: Profile, n_seeds: int | None = None, **changes) -> list[TrialSpec]:
    """The preset `name` shortened for the profile, one spec per seed (seeds 0 .. n-1)."""
    spec = presets[name]
    n = profile.seeds if n_seeds is None else n_seeds
    length = changes.pop("length", profile.length(spec.length))
    if spec.attention.kind == "timer" and "attention" not in changes:  # shortened trials keep their phases
        period = max(5, round(spec.attention.period * length / spec.length))
        changes["attention"] = dataclasses.replace(spec.attention, period=period)
    return [dataclasses.replace(spec, seed=s, length=length, **changes) for s in range(n)]


def run_presets(names: Sequence[str], profile: Profile, vae, focus, n_seeds=None, pov_steps=(), **changes):
    """Run several presets x seeds in one batch; returns {name: [log per seed]}."""
    specs = [s for n in names for s in specs_for(n, profile, n_seeds, **changes)]
    logs = run_trials(specs, vae, focus, pov_steps=pov_steps, progress=False)
    out: dict[str, list[pd.DataFrame]] = {n: [] for n in names}
    for s, log in zip(specs, logs):
        out[s.name].append(log)
    return out


def metrics_frame(logs: Sequence[pd.DataFrame]) -> pd.DataFrame:
    """One row per log (seed): every metric under both definitions."""
    rows = []
    for log in logs:
        rows.append({"trial": log.attrs["name"], "seed": log.attrs["seed"], **summarize_log(log)})
    return pd.DataFrame(rows)


def original_metrics(name: str, target: int, other: int | None) -> dict:
    """The original log's metrics under both definitions (last row dropped by the loader)."""
    log = reference.load(name)
    o = metrics.summarize(log, target=target, other=other, definition="original")
    v = metrics.summarize(log, target=target, other=other, definition="vector")
    return o | {f"{k}_vector": x for k, x in v.items()}


def versus_original(logs: Sequence[pd.DataFrame], keys: Sequence[str] = METRICS) -> pd.DataFrame:
    """Ours (mean, sd, median over seeds, and how many seeds had the metric defined) beside the original."""
    df = metrics_frame(logs)
    a = logs[0].attrs
    orig = original_metrics(a["reference"], a["target"], a["other"]) if a.get("reference") else {}
    rows = []
    for k in keys:
        vals = pd.to_numeric(df[k], errors="coerce")
        rows.append({"metric": k, "ours_mean": vals.mean(), "ours_sd": vals.std(ddof=1) if len(vals) > 1 else np.nan,
                     "ours_median": vals.median(), "defined": f"{vals.notna().sum()}/{len(vals)}",
                     "original": orig.get(k)})  # fmt: skip
    return pd.DataFrame(rows)


def steps_to_reach(log: pd.DataFrame, k: int, start: int = 0, end: int | None = None) -> int | None:
    """Steps after row `start` until object k is first within REACH_PX of the centre (None if never)."""
    r = metrics.radial(log, k, "true")[start:end]
    hit = np.flatnonzero(r <= REACH_PX)
    return int(hit[0]) if len(hit) else None


def focus_checks(logs: Sequence[pd.DataFrame], unseen_window: int = 50) -> pd.DataFrame:
    """The §5.1 behaviour checks per seed: reach time, final error, and the unseen ball's belief.

    unseen_ok: the belief about the other ball stays within 5 px (radial difference) of the truth for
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
            row |= {"other_leaves_at": first, "unseen_max_err_px": float(gap.max()), "unseen_ok": bool(gap.max() <= 5)}
        moving = logs[0].attrs["spec"]["scene"]["balls"][t]["motion"] != "static"
        if moving and row["reach_steps"] is not None:
            row["mean_px_after_reach"] = float(r_t[row["reach_steps"] :].mean())
        rows.append(row)
    return pd.DataFrame(rows)


def phases(log: pd.DataFrame) -> list[tuple[int, int, int]]:
    """Attention phases of a log as (start row, end row exclusive, attended object), from `attended`."""
    att = log["attended"].to_numpy()
    cuts = [0, *(np.flatnonzero(np.diff(att) != 0) + 1).tolist(), len(att)]
    return [(s, e, int(att[s])) for s, e in zip(cuts[:-1], cuts[1:])]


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


# -- chapter 5.3-5.4 and Appendix B: the author's field names, Table 5.1, sweeps ---------------------------
AUTHOR = {"red_reach_err": "reach_error", "red_reach_time": "reach_time", "red_reach_stab": "reach_stability",
          "red_perc_err": "perception_error", "blue_perc_err": "perception_error_other",
          "red_perc_stab": "perception_stability", "blue_perc_stab": "perception_stability_other",
          "blue_angle_std": "angle_std_other", "opm": "opm"}  # fmt: skip
"""The author's summary fields (red = target, blue = other) -> our summarize() keys."""

TABLE_5_1 = ("reach_error", "reach_time", "reach_stability", "perception_error", "perception_error_other",
             "perception_stability", "perception_stability_other", "opm")  # fmt: skip
"""The rows of thesis Table 5.1, in order."""

SWEEP_METRICS = ("reach_error", "reach_time", "reach_stability", "perception_error", "perception_error_other",
                 "perception_stability", "perception_stability_other", "opm")  # fmt: skip
"""The metrics of Appendix B, Fig. B.1-B.7."""

GRIDS = {
    "alpha": [round(0.1 * i, 1) for i in range(11)],
    "beta": [0.01, 0.05, 0.07, 0.1, 0.15, 0.2, 0.5, 0.7, 1.0, 2.0, 5.0],
    "k": [0.02, 0.04, 0.06, 0.08, 0.1, 0.12, 0.14, 0.16, 0.2, 0.3, 0.5],
    "pi_vis": [1e-4, 5e-4, 1e-3, 2.5e-3, 5e-3, 6e-3, 7.5e-3, 1e-2, 2e-2, 5e-2, 1e-1],
}
"""The Appendix B.2 sweep grids (thesis-model.md section 3)."""

RATIOS = {0.1: 10, 0.1429: 7, 0.2: 5, 0.25: 4, 0.5: 2}
"""Appendix B.1: mean-mode ratio m -> 'mean every N-th step' (ModeSchedule.ratio(N))."""


def _ours(metric: str) -> str:
    return AUTHOR.get(metric, metric)


def table_5_1(runs: Mapping[str, Sequence[pd.DataFrame]]) -> pd.DataFrame:
    """Thesis Table 5.1 reproduced: per exclusive-mode run and metric, ours (mean, sd over seeds) under the
    author's and the vector definitions, beside the thesis value and the original log's vector value."""
    ref = reference.table_5_1()
    rows = []
    for name, logs in runs.items():
        df = metrics_frame(logs)
        vis, mode = name.split("_")[1:3]
        r = ref[(ref["mode"] == mode) & (ref["scenario"] == vis)]
        for key in TABLE_5_1:
            author = [a for a, o in AUTHOR.items() if o == key][0]
            rr = r[r.metric == author]
            o, v = pd.to_numeric(df[key], errors="coerce"), pd.to_numeric(df[f"{key}_vector"], errors="coerce")
            rows.append({"run": f"{mode}, {vis}", "metric": key, "ours_mean": o.mean(), "ours_sd": o.std(ddof=1),
                         "defined": f"{o.notna().sum()}/{len(o)}", "thesis": rr.thesis.iloc[0] if len(rr) else None,
                         "original_log": rr.value.iloc[0] if len(rr) else None, "ours_vector_mean": v.mean(),
                         "ours_vector_sd": v.std(ddof=1),
                         "original_vector": rr.vector_L2.iloc[0] if len(rr) else None})  # fmt: skip
    return pd.DataFrame(rows)


def mode_ratio_cells() -> list[dict]:
    """The Appendix B.1 sweep as run_sweep cells."""
    return [{"modes": ModeSchedule.ratio(n)} for n in RATIOS.values()]


def mode_ratio_reference() -> pd.DataFrame:
    """The original single runs of Appendix B.1, one row per m, our metric names as columns."""
    r = reference.mode_ratios()
    r = r[r.run != "change_50_clean"]
    wide = r.pivot_table(index="m", columns="metric", values="value", aggfunc="first").rename(columns=AUTHOR)
    return wide.reset_index()


def sweep_cells(stride: int = 1) -> list[dict]:
    """The Appendix B.2 one-at-a-time sweeps as run_sweep cells (every `stride`-th grid value)."""
    return [{var: v} for var, values in GRIDS.items() for v in values[::stride]]


def sweep_reference(var: str) -> pd.DataFrame:
    """The original single runs of one Appendix B.2 sweep: column `var` and our metric names."""
    r = reference.precision_sweeps()
    r = r[r.variable == ("pi" if var == "pi_vis" else var)]
    wide = r.pivot_table(index="setting", columns="metric", values="value", aggfunc="first").rename(columns=AUTHOR)
    return wide.rename_axis(var).reset_index()


def baseline_band() -> dict[str, tuple[float, float]]:
    """The original's baseline repeatability (four identical runs): metric -> (mean, sd)."""
    stats = reference.reference_metrics()["baseline_replicates"]["stats"]
    return {AUTHOR[k]: (v["mean"], v["sd"]) for k, v in stats.items() if k in AUTHOR}


# -- the thesis's claims, each checked by an explicit rule on our numbers ----------------------------------
def _claim(claim: str, rule: str, ours: str, holds: bool | None, partly: bool = False) -> dict:
    verdict = "reproduced" if holds else "partly" if partly else "not reproduced"
    return {"claim": claim, "rule": rule, "ours": ours, "verdict": verdict if holds is not None else "undecided"}


def claims_modes(t51: pd.DataFrame) -> pd.DataFrame:
    """§5.3: mean mode reaches stably but forgets the unseen ball; closest keeps it but drifts."""

    def m(run, key, col="ours_mean"):
        return float(t51[(t51.run == run) & (t51.metric == key)][col].iloc[0])

    rows = []
    for vis in ("visible", "invisible"):
        a, b = m(f"mean, {vis}", "reach_stability"), m(f"closest, {vis}", "reach_stability")
        rows.append(_claim(f"mean mode keeps a more stable reach ({vis})", "reach_stability mean < closest",
                           f"{a:.3g} vs {b:.3g} px", a < b))  # fmt: skip
        a, b = m(f"mean, {vis}", "reach_error"), m(f"closest, {vis}", "reach_error")
        rows.append(_claim(f"closest mode drifts off the target ({vis})", "reach_error closest > mean",
                           f"{b:.3g} vs {a:.3g} px", b > a))  # fmt: skip
    a, b = m("mean, invisible", "perception_error_other"), m("closest, invisible", "perception_error_other")
    av = m("mean, invisible", "perception_error_other", "ours_vector_mean")
    bv = m("closest, invisible", "perception_error_other", "ours_vector_mean")
    rows.append(_claim("mean mode forgets the unseen ball, closest keeps it (invisible)",
                       "perception_error_other mean > closest, author's and vector definitions",
                       f"radial {a:.3g} vs {b:.3g} px; vector {av:.3g} vs {bv:.3g} px", a > b and av > bv,
                       partly=(a > b) != (av > bv)))  # fmt: skip
    a, b = m("mean, invisible", "opm"), m("closest, invisible", "opm")
    rows.append(_claim("closest mode has the higher object permanence (invisible)", "opm closest > mean",
                       f"{b:.3g} vs {a:.3g} 1/px", b > a))  # fmt: skip
    return pd.DataFrame(rows)


def claims_ratios(df: pd.DataFrame) -> pd.DataFrame:
    """Appendix B.1: is m = 0.2 the best compromise (highest OPM and lowest perception error of the target)?"""
    g = df.groupby("m")[["opm", "perception_error", "reach_error"]].mean()
    best_opm, best_pe = g["opm"].idxmax(), g["perception_error"].idxmin()
    both = best_opm == 0.2 and best_pe == 0.2
    ours = f"highest OPM at m = {best_opm}, lowest target perception error at m = {best_pe}"
    return pd.DataFrame([_claim("20 % mean is the best compromise", "m = 0.2 has the highest OPM and the lowest "
                                "perception_error (means over seeds)", ours, both,
                                partly=0.2 in (best_opm, best_pe))])  # fmt: skip


def _spread(s: pd.Series) -> float:
    s = s.dropna()
    return float((s.max() - s.min()) / abs(s.median())) if len(s) > 1 and s.median() else float("nan")


def claims_precisions(df: pd.DataFrame, fail_px: float = 5.0) -> pd.DataFrame:
    """Appendix B.2 / §5.4: alpha near 1 fails, pi_vis extremes fail, beta and k matter more for permanence.

    A run "fails" when its final reach error exceeds `fail_px` or it diverged. Spreads are (max - min) / median
    of the per-value means over the grid, leaving out values where most seeds fail.
    """

    def part(var):
        d = df[df[var].notna()].copy()
        d["fail"] = (d["status"] != "ok") | (pd.to_numeric(d["reach_error"], errors="coerce") > fail_px)
        return d

    def fail_rate(var, value):
        d = part(var)
        return float(d[d[var] == value]["fail"].mean())

    rows = []
    if "alpha" in df:
        hi, mid = fail_rate("alpha", 1.0), fail_rate("alpha", 0.5)
        rows.append(_claim("alpha near 1 makes reach fail", "failure rate at alpha = 1 > at 0.5 and >= 0.5",
                           f"{hi:.0%} vs {mid:.0%} of seeds fail", hi > mid and hi >= 0.5))  # fmt: skip
    if "pi_vis" in df:
        hi = max(fail_rate("pi_vis", v) for v in (5e-2, 1e-1))
        lo, base = fail_rate("pi_vis", 1e-4), fail_rate("pi_vis", 6e-3)
        rows.append(_claim("a high pi_vis is unstable", "failure rate at pi_vis 0.05 or 0.1 > at 6e-3",
                           f"{hi:.0%} vs {base:.0%}", hi > base))  # fmt: skip
        rows.append(_claim("a low pi_vis fails to adapt", "failure rate at pi_vis = 1e-4 > at 6e-3",
                           f"{lo:.0%} vs {base:.0%}", lo > base))  # fmt: skip
    for var in ("beta", "k"):
        if var not in df:
            continue
        d = part(var)
        ok = d.groupby(var)["fail"].mean() < 0.5
        g = d[d[var].isin(ok[ok].index)].groupby(var)[["reach_error", "opm", "perception_error_other"]].mean()
        acc, perm = _spread(g["reach_error"]), max(_spread(g["opm"]), _spread(g["perception_error_other"]))
        rows.append(_claim(f"{var} matters little for accuracy, more for object permanence",
                           "relative spread over the grid: permanence (OPM or other-ball error) > reach error",
                           f"reach error {acc:.2f}, permanence {perm:.2f}", perm > acc))  # fmt: skip
    return pd.DataFrame(rows)


def outliers(df: pd.DataFrame, fail_px: float = 5.0) -> pd.DataFrame:
    """The original's single-run outliers (thesis-model.md 7.3) against our seeds at the same values."""
    cases = [("alpha", 0.8), ("pi_vis", 2.5e-3), ("beta", 2.0), ("beta", 0.07), ("pi_vis", 2e-2), ("k", 0.02)]
    rows = []
    for var, v in cases:
        if var not in df:
            continue
        d = df[np.isclose(pd.to_numeric(df[var], errors="coerce"), v)]
        if d.empty:
            continue
        re = pd.to_numeric(d["reach_error"], errors="coerce")
        rt = pd.to_numeric(d["reach_time"], errors="coerce")
        ref = sweep_reference(var)
        r = ref[np.isclose(ref[var], v)]
        rows.append(
            {
                "parameter": var,
                "value": v,
                "original_reach_error": r.reach_error.iloc[0],
                "original_reach_time": r.reach_time.iloc[0],
                "ours_reach_error_median": re.median(),
                "ours_reach_time_median": rt.median(),
                "ours_failed": f"{int((re > fail_px).sum())}/{len(d)}",
            }
        )
    return pd.DataFrame(rows)


# -- chapter 4: the VAE -----------------------------------------------------------------------------------
def layer_table(model, input_shape: tuple[int, ...]) -> pd.DataFrame:
    """Top-level layers of a network with their output shapes and parameter counts (one forward pass)."""
    import torch

    rows, hooks = [], []
    for name, mod in model.named_children():
        hooks.append(mod.register_forward_hook(
            lambda m, i, o, name=name: rows.append({"layer": name, "type": type(m).__name__,
                                                    "output": tuple(o.shape[1:]),
                                                    "params": sum(p.numel() for p in m.parameters())})))  # fmt: skip
    with torch.no_grad():
        model(torch.zeros(1, *input_shape))
    for h in hooks:
        h.remove()
    return pd.DataFrame(rows)


def history_frame(history: Mapping) -> pd.DataFrame:
    """A training history (vae.train / data/vae_compact.history.json) as one row per epoch, per-ball columns."""
    rows = []
    for r in history["epochs"]:
        row = {k: v for k, v in r.items() if not isinstance(v, list)}
        for key in ("val_err_mean", "val_err_p95"):
            for k, v in enumerate(r.get(key, [])):
                row[f"{key}_{k}"] = v
        rows.append(row)
    return pd.DataFrame(rows)


def traversal_images(vae, z0, values: Sequence[float]):
    """Decodings (L, n, 3, H, W) of z0 with one latent at a time set to each of `values`."""
    import torch

    z0 = torch.as_tensor(z0, dtype=torch.float32).reshape(1, -1)
    L = z0.shape[1]
    z = z0.repeat(L * len(values), 1).reshape(L, len(values), L)
    for i in range(L):
        z[i, :, i] = torch.as_tensor(values, dtype=torch.float32)
    with torch.no_grad():
        out = vae.decode(z.reshape(-1, L)).clamp(0, 1)
    return out.reshape(L, len(values), *out.shape[1:]).numpy()


def mean_intentions(vae, focus) -> dict:
    """The mean-mode visual intention of each object decoded as an image, and where it puts every object.

    Returns {"images": (K, 3, H, W), "pixels": (K, K, 2)}: pixels[i, k] is object k's position (px) in the
    intention "object i is centred".
    """
    import torch

    from .camera import latent_to_pixels

    K = len(focus)
    means = torch.stack([torch.as_tensor(f, dtype=torch.float32).mean(0) for f in focus])
    with torch.no_grad():
        images = vae.decode(means).clamp(0, 1).numpy()
    return {"images": images, "pixels": latent_to_pixels(means[:, : 2 * K].reshape(K, K, 2)).numpy()}


HELD_OUT = {"n_frames": 2000, "seed": 12345}
"""The freshly rendered held-out frames every VAE is evaluated on (never used in training)."""


def vae_for_profile(profile: Profile, progress: bool = False):
    """The VAE of a profile's notebook 02 run: (vae, history, card).

    tiny: trains the shipped recipe for 2 epochs on a few hundred frames into build/vae_smoke/ (never data/);
    shipped: loads data/vae_compact.* as they are; full: retrains the shipped recipe (its card's config) on
    the full 47,000 frames and rewrites data/ (the checkpoint, its card, history and focus sets).
    """
    import json

    from . import vae as V
    from .dataset import DatasetConfig, collect

    card = V.read_card()
    if profile.train == "shipped":
        hist_path = V.paths()["history"]
        return V.load_vae(), json.loads(hist_path.read_text()), card
    cfg = V.VAEConfig(**card["config"])
    if profile.train == "tiny":
        cfg = dataclasses.replace(cfg, epochs=2, batch_size=64, warmup_steps=10)
        frames, path = (
            collect(DatasetConfig(n_frames=profile.sample_frames, seed=2)),
            ROOT / "build" / "vae_smoke" / "vae.pt",
        )
    else:
        frames, path = collect(DatasetConfig()), V.DEFAULT_PATH
    model, history = V.train(cfg, frames, progress=progress, history_epochs=(1, 2, cfg.epochs))
    held = collect(DatasetConfig(**HELD_OUT))
    new_card = {"dataset": {"n_frames": len(frames)}, "epochs": cfg.epochs, "wall_time_s": history["wall_s"],
                "validation": {k: v for k, v in V.coordinate_errors(model, held).items() if k != "dist"}}  # fmt: skip
    written = V.save_vae(model, path, card=new_card, history=history)
    if profile.train == "full":
        sets, radii = V.build_focus_sets(model, frames)
        V.save_focus(sets, radii, path)
    return model, history, written
