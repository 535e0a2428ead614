"""One function per thesis figure type (chapters 4-5, Appendix B); notebooks only call these.

Every function takes data (logs, arrays, tidy DataFrames), draws with matplotlib and returns the Figure; those
that accept ``save=path`` also write a PNG there (parent folders created, written atomically: a temporary file
in the same folder, then a rename: plumbing.atomic), plus a PDF beside it in the committed figures/. One style
file, ``aifpaper/aifpaper.mplstyle``, holds what all figures share; importing this module applies it. Logs are
the package's DataFrames (one row per step, columns ``step, t, est_u_<k>, est_v_<k>, true_u_<k>, true_v_<k>,
attended, ...``; see ``aifpaper.trial`` and ``aifpaper.reference``). Pixel coordinates: origin at the image's
top-left corner, u right, v down, pixel i covering [i, i + 1). Objects are coloured by ``OBJECT_COLORS`` (0 red,
1 blue).

This module reads logs and arrays only; it imports none of the model (aifpaper.metrics, aifpaper.plumbing.atomic for
safe writes, aifpaper.plumbing.paths for the committed figures folder, and aifpaper.reference for the author's
figures).
"""

import os
from collections.abc import Mapping, Sequence
from pathlib import Path

import matplotlib
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
from matplotlib.colors import LogNorm
from matplotlib.figure import Figure
from PIL import Image

from aifpaper import colors, metrics, reference
from aifpaper.camera import DEFAULT as CAMERA
from aifpaper.plumbing import atomic, paths


def _backend_is_set() -> bool:
    """True if a backend was chosen (MPLBACKEND, as ipykernel's inline, or matplotlib.use / rcParams)."""
    if os.environ.get("MPLBACKEND"):
        return True
    get = getattr(matplotlib.rcParams, "_get_backend_or_none", None)
    return get is not None and get() is not None


if not _backend_is_set():
    matplotlib.use("Agg")  # headless by default; notebooks keep their inline backend

STYLE = Path(__file__).with_name("aifpaper.mplstyle")
"""The matplotlib style of every figure (legend size, resolution and bounding box of saved files)."""
plt.style.use(STYLE)

OBJECT_COLORS: tuple[str, ...] = colors.NAMES
"""Colour of object k, the world's (aifpaper.colors: 0 red, 1 blue as in the thesis, then green, yellow, magenta,
cyan; more objects cycle)."""
OBJECT_NAMES: tuple[str, ...] = colors.NAMES
"""Display name of object k."""
REFERENCE_COLOR = "0.55"  # gray of the original log's curves
IMAGE_SIZE = CAMERA.width  # px, width and height of the camera image
CENTER = metrics.CENTER  # (u, v) image centre, px
REACH_RADIUS_PX = metrics.REACH_PX  # target reached when its true radial distance is <= this, px
OUT_OF_VIEW_PX = 16.0  # an object is out of view when its true radial distance is >= this, px
CLIP_PX = CAMERA.clip_px  # projections are clipped to this range on both axes, px


# -----------------------------------------------------------------------------
# helpers


def color(k: int | str) -> str:
    """Colour of object k (an index) or of a ball named like "red" / "blue"."""
    if isinstance(k, str):
        return k if k in OBJECT_COLORS else OBJECT_COLORS[sum(map(ord, k)) % len(OBJECT_COLORS)]
    return OBJECT_COLORS[int(k) % len(OBJECT_COLORS)]


def name(k: int) -> str:
    """Display name of object k."""
    return OBJECT_NAMES[k] if k < len(OBJECT_NAMES) else f"object {k}"


def save_figure(fig: Figure, path: str | os.PathLike, dpi: float | None = None) -> Path:
    """Write fig as a PNG to path atomically (temp file in the same folder, then a rename); return path.
    `dpi` (dots per inch): None for the style's 120. Into the committed figures/ folder (`aifpaper reproduce`)
    also `<stem>.pdf`, without a date, so that the same figure always gives the same bytes."""
    path = Path(path)
    atomic.write(path, lambda tmp: fig.savefig(tmp, format="png", dpi=dpi))
    if path.parent.resolve() == paths.committed_figures().resolve():
        pdf = {"format": "pdf", "metadata": {"CreationDate": None}}
        atomic.write(path.with_suffix(".pdf"), lambda tmp: fig.savefig(tmp, **pdf))
    return path


def finish(fig: Figure, save) -> Figure:
    """The figure, saved first where `save` is a path (save_figure): the last step of every plot function."""
    if save is not None:
        save_figure(fig, save)
    return fig


def _single(fig: Figure, ax, xlabel: str, ylabel: str, title: str, save) -> Figure:
    """Label a one-axes figure, add its legend, lay it out and save it if asked."""
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.legend()
    fig.tight_layout()
    return finish(fig, save)


def n_objects(log: pd.DataFrame) -> int:
    """Number of objects K in a log (counted from its est_u_<k> columns)."""
    k = 0
    while f"est_u_{k}" in log.columns:
        k += 1
    return k


def _steps(log: pd.DataFrame) -> np.ndarray:
    return log["step"].to_numpy() if "step" in log.columns else np.arange(1, len(log) + 1)


def _hwc(img) -> np.ndarray:
    """(3, H, W) or (H, W, 3) image, float in [0, 1] or uint8 -> (H, W, 3) float in [0, 1]."""
    a = np.asarray(img)
    if a.ndim == 3 and a.shape[0] in (1, 3, 4) and a.shape[-1] not in (3, 4):
        a = np.moveaxis(a, 0, -1)
    a = a.astype(np.float64) / 255.0 if np.issubdtype(a.dtype, np.integer) else a.astype(np.float64)
    if a.shape[-1] == 1:
        a = np.repeat(a, 3, axis=-1)
    return np.clip(a, 0.0, 1.0)


def _imshow(ax, img) -> None:
    """Show an image in pixel coordinates: pixel i covers [i, i + 1) on both axes, v down."""
    a = _hwc(img)
    h, w = a.shape[:2]
    ax.imshow(a, extent=(0, w, h, 0), interpolation="nearest")
    ax.set_xlim(0, w)
    ax.set_ylim(h, 0)


def _phases(log: pd.DataFrame, phase_period: int | None) -> list[tuple[float, float, int]]:
    """Attention phases as (first step, last step + 1, object) triples.

    With phase_period P: [0, P), [P, 2P), ... (0-based rows), the first attended to the object attended at
    step 1, then cycling through the objects. Without: runs of equal values of the ``attended`` column.
    """
    steps = _steps(log).astype(float)
    if len(steps) == 0:
        return []
    K = max(n_objects(log), 1)
    has_att = "attended" in log.columns and log["attended"].notna().all()
    if phase_period:
        first = int(log["attended"].iloc[0]) if has_att else 0
        out = []
        for i, start in enumerate(range(0, len(steps), int(phase_period))):
            stop = min(start + int(phase_period), len(steps))
            out.append((steps[start], steps[stop - 1] + 1, (first + i) % K))
        return out
    if not has_att:
        return []
    return [(steps[a], steps[b - 1] + 1, k) for a, b, k in metrics.phases(log)]


def _shade_phases(ax, phases, alpha=0.08) -> None:
    for a, b, k in phases:
        ax.axvspan(a, b, color=color(k), alpha=alpha, lw=0)


def _axes_pair(ax, nrows=2, figsize=(9, 6.5), sharex=True):
    """(fig, axes) for a function drawing nrows panels: ax None -> a new figure; a sequence -> those."""
    if ax is None:
        fig, axes = plt.subplots(nrows, 1, figsize=figsize, sharex=sharex, squeeze=False)
        return fig, list(axes[:, 0])
    axes = list(np.ravel(ax)) if isinstance(ax, Sequence | np.ndarray) else [ax]
    return axes[0].figure, axes


# -----------------------------------------------------------------------------
# chapter 5: trials


def positions(
    log: pd.DataFrame,
    ax=None,
    reference: pd.DataFrame | None = None,
    phase_period: int | None = None,
    title: str | None = None,
    save=None,
) -> Figure:
    """Fig. 5.1 style: object projections and beliefs over a trial.

    Row 1: radial distance from the image centre of each object, true r_k (solid) and believed rho_k
    (dashed), with the reach radius (1.5 px) and attention phases shaded in the attended object's colour
    (from ``phase_period`` if given, else from the ``attended`` column). Row 2: the u and v coordinates
    (true solid, believed dashed; u darker, v lighter). ``reference``, an original log, is overlaid in thin
    gray. ``ax``: None (new 2-row figure), one Axes (row 1 only) or two Axes.
    """
    fig, axes = _axes_pair(ax)
    K = n_objects(log)
    steps = _steps(log)
    phases = _phases(log, phase_period)
    ax_r = axes[0]
    _shade_phases(ax_r, phases)
    if reference is not None:
        rs = _steps(reference)
        for k in range(min(K, n_objects(reference))):
            ax_r.plot(rs, metrics.radial(reference, k, "true"), color=REFERENCE_COLOR, lw=0.8, ls="-")
            ax_r.plot(rs, metrics.radial(reference, k, "est"), color=REFERENCE_COLOR, lw=0.8, ls="--")
        ax_r.plot([], [], color=REFERENCE_COLOR, lw=0.8, label="original (true / believed)")
    for k in range(K):
        c = color(k)
        ax_r.plot(steps, metrics.radial(log, k, "true"), color=c, lw=1.5, label=f"{name(k)} true $r_{k}$")
        ax_r.plot(
            steps,
            metrics.radial(log, k, "est"),
            color=c,
            lw=1.5,
            ls="--",
            label=f"{name(k)} believed $\\rho_{k}$",
        )
    ax_r.axhline(REACH_RADIUS_PX, color="k", lw=0.8, ls=":", label=f"reach radius {REACH_RADIUS_PX} px")
    ax_r.set_ylabel("distance from centre (px)")
    ax_r.set_xlabel("step")
    ax_r.set_ylim(bottom=0)
    ax_r.legend(loc="upper right", ncol=2)
    ax_r.set_title(title if title is not None else str(log.attrs.get("name", "positions")))
    if len(axes) > 1:
        ax_uv = axes[1]
        _shade_phases(ax_uv, phases)
        if reference is not None:
            rs = _steps(reference)
            for k in range(min(K, n_objects(reference))):
                for c_ in "uv":
                    ax_uv.plot(rs, reference[f"true_{c_}_{k}"], color=REFERENCE_COLOR, lw=0.6)
                    ax_uv.plot(rs, reference[f"est_{c_}_{k}"], color=REFERENCE_COLOR, lw=0.6, ls="--")
        for k in range(K):
            for c_, alpha in (("u", 1.0), ("v", 0.5)):
                ax_uv.plot(steps, log[f"true_{c_}_{k}"], color=color(k), alpha=alpha, label=f"{name(k)} {c_}")
                ax_uv.plot(steps, log[f"est_{c_}_{k}"], color=color(k), alpha=alpha, ls="--")
        ax_uv.axhline(CENTER[0], color="k", lw=0.6, ls=":")
        ax_uv.plot([], [], color="k", label="true")
        ax_uv.plot([], [], color="k", ls="--", label="believed")
        ax_uv.set_xlabel("step")
        ax_uv.set_ylabel("pixel coordinate (px)")
        ax_uv.set_title("u (right) and v (down) coordinates")
        ax_uv.legend(loc="upper right", ncol=3)
        ax_r.set_xlabel("step")
    fig.tight_layout()
    return finish(fig, save)


def permanence(
    log: pd.DataFrame,
    other: int = 1,
    reference: pd.DataFrame | None = None,
    target: int | None = None,
    title: str | None = None,
    save=None,
) -> Figure:
    """Fig. 5.5: permanence of the belief over the other object.

    Plots |r_other - rho_other| (the original's radial definition) and ||true - est|| (L2) of object
    ``other`` over steps, with vertical lines at the first step it is out of view (r >= 16 px) and the first
    step the target (default: the other of two objects) is reached (r <= 1.5 px). ``reference`` (an original
    log) is overlaid in gray.
    """
    if target is None:
        target = int(log.attrs.get("target", 0 if other != 0 else 1))
    fig, ax = plt.subplots(figsize=(9, 4))
    steps = _steps(log)
    c = color(other)
    curves = [(log, steps, c, "original", "-", f"{name(other)} $|r - \\rho|$"),
              (log, steps, c, "vector", "--", f"{name(other)} $\\|$true $-$ believed$\\|$")]  # fmt: skip
    if reference is not None:
        rs = _steps(reference)
        curves = [(reference, rs, REFERENCE_COLOR, "original", "-", "original |r - ρ|"),
                  (reference, rs, REFERENCE_COLOR, "vector", "--", "original ||true - est||"), *curves]  # fmt: skip
    for data, x, col, definition, ls, label in curves:
        lw = 0.8 if data is reference else 1.5 if ls == "-" else 1.2
        ax.plot(x, metrics.perception_distance(data, other, definition), color=col, lw=lw, ls=ls, label=label)
    t_out = metrics.time_out_of_view(log, other, OUT_OF_VIEW_PX)
    if t_out is not None:
        ax.axvline(steps[t_out], color=c, lw=1, ls=":", label=f"{name(other)} out of view (step {steps[t_out]})")
    reached = np.flatnonzero(metrics.radial(log, target, "true") <= REACH_RADIUS_PX)
    if reached.size:
        s = steps[reached[0]]
        ax.axvline(s, color=color(target), lw=1, ls="-.", label=f"{name(target)} reached (step {s})")
    ax.set_xlabel("step")
    ax.set_ylabel("perception error (px)")
    ax.set_ylim(bottom=0)
    ax.set_title(title if title is not None else f"Permanence of belief over the {name(other)} object")
    ax.legend()
    fig.tight_layout()
    return finish(fig, save)


def pov(frame: Mapping, ax=None, title: str | None = None, save=None) -> Figure:
    """Fig. 4.7: the agent's point of view at one step: sensed image | visual prediction.

    frame: {"image": (3, H, W), "prediction": (3, H, W), "believed": (K, 2) px, "intended": (K, K, 2) px
    (intention i's target pixel for object k), "attended": int, "mode": str}. Both panels show the believed
    positions (circles) and arrows from each object's belief to its intended position under the attended
    intention, in the objects' colours; the attended object's arrow is thick and solid, the others thin and
    dashed. ax: None or two Axes.
    """
    if ax is None:
        fig, axes = plt.subplots(1, 2, figsize=(8, 4.3))
    else:
        axes = list(np.ravel(ax))
        fig = axes[0].figure
    believed = np.asarray(frame.get("believed", np.zeros((0, 2))), dtype=float).reshape(-1, 2)
    att = frame.get("attended")
    intended = frame.get("intended")
    arrows = None
    if intended is not None and att is not None:
        arrows = np.asarray(intended, dtype=float)[int(att)]
    for a, key, label in zip(axes, ("image", "prediction"), ("sensed image", "prediction")):
        if frame.get(key) is not None:
            _imshow(a, frame[key])
        else:
            a.set_xlim(0, IMAGE_SIZE)
            a.set_ylim(IMAGE_SIZE, 0)
        for k, (u, v) in enumerate(believed):
            a.plot(u, v, "o", mfc="none", mec=color(k), mew=1.5, ms=7, label=f"{name(k)} believed")
            if arrows is not None and k < len(arrows):
                highlight = att is not None and k == int(att)
                a.annotate(
                    "",
                    xy=tuple(arrows[k]),
                    xytext=(u, v),
                    annotation_clip=False,
                    arrowprops={
                        "arrowstyle": "-|>",
                        "color": color(k),
                        "lw": 2.5 if highlight else 1.0,
                        "alpha": 1.0 if highlight else 0.6,
                        "ls": "-" if highlight else "--",
                        "shrinkA": 0,
                        "shrinkB": 0,
                    },
                )
        a.set_xlabel("u (px)")
        a.set_ylabel("v (px)")
        a.set_title(label)
    if len(believed):
        axes[0].legend(fontsize="x-small", loc="lower left")
    parts = [title] if title else []
    if att is not None:
        parts.append(f"attended: {name(int(att))}")
    if frame.get("mode"):
        parts.append(f"mode: {frame['mode']}")
    fig.suptitle(", ".join(parts) if parts else "point of view")
    fig.tight_layout()
    return finish(fig, save)


def _figure_rgba(fig: Figure) -> np.ndarray:
    fig.canvas.draw()
    return np.asarray(fig.canvas.buffer_rgba()).copy()


def pov_animation(frames: Mapping[int, Mapping], path: str | os.PathLike, fps: float = 10) -> Path:
    """Animated GIF of pov() panels, one frame per step (in step order); written atomically; returns path."""
    if not frames:
        raise ValueError("pov_animation needs at least one frame")
    images = []
    for step in sorted(frames):
        fig = pov(frames[step], title=f"step {step}")
        images.append(Image.fromarray(_figure_rgba(fig)).convert("RGB"))
        plt.close(fig)
    size = images[0].size
    images = [im if im.size == size else im.resize(size) for im in images]
    duration = max(int(round(1000.0 / fps)), 10)
    save = dict(format="GIF", save_all=True, append_images=images[1:], duration=duration, loop=0, optimize=False)
    return atomic.write(path, lambda tmp: images[0].save(tmp, **save))


def compare(
    ours: Sequence[pd.DataFrame],
    original: pd.DataFrame | None,
    k: int = 0,
    title: str | None = None,
    which: str = "true",
    save=None,
) -> Figure:
    """Our runs (several seeds) vs the original log: radial distance of object k over steps.

    Ours: median over seeds (line) and min-max band, over the steps all runs share; original: one gray line.
    ``which``: "true" (r_k) or "est" (rho_k).
    """
    fig, ax = plt.subplots(figsize=(9, 4))
    c = color(k)
    sym = "r" if which == "true" else "\\rho"
    if ours:
        n = min(len(d) for d in ours)
        r = np.stack([metrics.radial(d, k, which)[:n] for d in ours])
        steps = _steps(ours[0])[:n]
        ax.fill_between(
            steps,
            r.min(axis=0),
            r.max(axis=0),
            color=c,
            alpha=0.2,
            lw=0,
            label=f"ours, min-max over {len(ours)} seeds",
        )
        ax.plot(steps, np.median(r, axis=0), color=c, lw=1.5, label="ours, median")
    if original is not None:
        ax.plot(_steps(original), metrics.radial(original, k, which), color="k", lw=1.0, ls="--", label="original")
    ax.axhline(REACH_RADIUS_PX, color="k", lw=0.8, ls=":", label=f"reach radius {REACH_RADIUS_PX} px")
    ax.set_xlabel("step")
    ax.set_ylabel(f"{name(k)} ${sym}_{k}$, distance from centre (px)")
    ax.set_ylim(bottom=0)
    ax.set_title(title if title is not None else f"{name(k)}: ours vs original")
    ax.legend()
    fig.tight_layout()
    return finish(fig, save)


# -----------------------------------------------------------------------------
# Appendix B and tables


def _category_key(v):
    try:
        return (0, float(v), "")
    except (TypeError, ValueError):
        return (1, 0.0, str(v))


def _categories(df: pd.DataFrame, x: str, reference: pd.DataFrame | None) -> dict:
    """Value -> categorical position for the x values of df and reference (sorted numerically)."""
    values = set(df[x].dropna().tolist()) if x in df else set()
    if reference is not None and x in reference:
        values |= set(reference[x].dropna().tolist())
    return {v: i for i, v in enumerate(sorted(values, key=_category_key))}


def _bars_panel(
    ax,
    df: pd.DataFrame,
    x: str,
    m: str,
    reference: pd.DataFrame | None,
    baseline_band: Mapping[str, tuple[float, float]] | None,
    xlabel: str,
    ylabel: str,
    title: str,
) -> None:
    """One Appendix B panel: metric m against parameter x, ours mean +- sd over seeds, the original's
    single runs as black crosses and the baseline band (gray), at categorical x positions."""
    pos = _categories(df, x, reference)
    if baseline_band is not None and baseline_band.get(m) is not None:
        mu, sd = baseline_band[m]
        ax.axhspan(mu - sd, mu + sd, color="0.6", alpha=0.25, lw=0, label="baseline mean ± sd")
        ax.axhline(mu, color="0.4", lw=0.8)
    d = df[df[x].notna()] if x in df else df.iloc[:0]
    if len(d) and m in d:
        stats = d.groupby(x)[m].agg(["mean", "std"])
        ax.errorbar([pos[v] for v in stats.index], stats["mean"].to_numpy(), yerr=stats["std"].fillna(0.0).to_numpy(),
                    fmt="o-", color="C0", capsize=3, ms=4, label="ours, mean ± sd over seeds")  # fmt: skip
    if reference is not None and m in reference.columns:
        ref = reference[[x, m]].dropna()
        ax.plot([pos[v] for v in ref[x]], ref[m].to_numpy(dtype=float), "x", color="k", ms=7, mew=1.5,
                label="original (single run)")  # fmt: skip
    ax.set_xticks(range(len(pos)))
    ax.set_xticklabels([f"{v:g}" if isinstance(v, float) else str(v) for v in pos], rotation=45, fontsize="small")
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title)


def metric_bars(
    df: pd.DataFrame,
    x: str,
    metrics: Sequence[str],
    reference: pd.DataFrame | None = None,
    baseline_band: Mapping[str, tuple[float, float]] | None = None,
    title: str | None = None,
    xlabel: str | None = None,
    units: Mapping[str, str] | None = None,
    ncols: int = 3,
    save=None,
) -> Figure:
    """Appendix B style: each metric as a function of a swept parameter, one subplot per metric (Fig. B.1).

    df is tidy: one row per (cell, seed), column ``x`` the parameter value and one column per metric. Each
    subplot shows mean +- sd over seeds at categorical x positions (labelled with the values, as the grids are
    non-uniform), the original single-run values from ``reference`` (a DataFrame with ``x`` and metric
    columns) as black crosses and, from ``baseline_band`` (metric -> (mean, sd)), the baseline noise band.
    ``units`` (metric -> unit string) labels the y axes; the defaults follow the metric names.
    """
    metrics_ = list(metrics)
    nc = max(1, min(ncols, len(metrics_)))
    nr = int(np.ceil(len(metrics_) / nc))
    fig, axes = plt.subplots(nr, nc, figsize=(4.2 * nc, 3.2 * nr), squeeze=False)
    for i, m in enumerate(metrics_):
        ylabel = units.get(m, m) if units else _metric_label(m)
        _bars_panel(axes.flat[i], df, x, m, reference, baseline_band, xlabel or x, ylabel, m.replace("_", " "))
        if i == 0:
            axes.flat[i].legend(fontsize="x-small")
    for j in range(len(metrics_), nr * nc):
        axes.flat[j].set_visible(False)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    return finish(fig, save)


PARAM_LABELS = {"alpha": "α", "beta": "β", "pi_vis": "$\\pi_{vis}$", "k": "k"}
"""Axis labels of the Appendix B.2 parameters."""


def sweep_metric(
    df: pd.DataFrame,
    metric: str,
    references: Mapping[str, pd.DataFrame] | None = None,
    baseline_band: Mapping[str, tuple[float, float]] | None = None,
    params: Sequence[str] = ("alpha", "beta", "pi_vis", "k"),
    title: str | None = None,
    save=None,
) -> Figure:
    """Fig. B.2-B.7: one metric against each swept parameter, panels (a)-(d) = ``params`` in a 2 x 2 grid.

    df is tidy: one row per (swept value, seed), the swept parameter's column set and the others NaN (as
    aifpaper.run_sweep returns the one-at-a-time sweeps). Each panel shows ours (mean +- sd over seeds), the
    original single runs from ``references[param]`` (a DataFrame with the parameter and metric columns) as
    black crosses and the original's baseline band (``baseline_band``: metric -> (mean, sd)).
    """
    n = len(params)
    nc = min(2, n)
    nr = int(np.ceil(n / nc))
    fig, axes = plt.subplots(nr, nc, figsize=(5.2 * nc, 3.4 * nr), squeeze=False)
    for i, var in enumerate(params):
        ref = references.get(var) if references is not None else None
        label = PARAM_LABELS.get(var, var)
        _bars_panel(axes.flat[i], df, var, metric, ref, baseline_band, label, _metric_label(metric),
                    f"({'abcdefgh'[i]}) {label}")  # fmt: skip
        if i == 0:
            axes.flat[i].legend(fontsize="x-small")
    for j in range(n, nr * nc):
        axes.flat[j].set_visible(False)
    fig.suptitle(title or f"{metric.replace('_', ' ')} for different values of {', '.join(params)}")
    fig.tight_layout()
    return finish(fig, save)


def _metric_label(m: str) -> str:
    """Axis label with the unit of a summarize() metric (by its name)."""
    n = m.lower()
    if "time" in n:
        unit = "steps"
    elif "opm" in n:
        unit = "1/px"
    elif "angle" in n:
        unit = "rad"
    elif "err" in n or "stab" in n:
        unit = "px"
    else:
        unit = "a.u."
    return f"{m.replace('_', ' ')} ({unit})"


def _cell(v, floatfmt: str) -> str:
    if v is None:
        return ""
    if isinstance(v, float | np.floating):
        return "" if np.isnan(v) else format(float(v), floatfmt)
    if isinstance(v, np.integer):
        return str(int(v))
    return str(v).replace("|", "\\|").replace("\n", " ")


def save_table(df: pd.DataFrame, path: str | os.PathLike, markdown: bool = False) -> pd.DataFrame:
    """Write df as CSV to `path` (its suffix replaced by .csv) and, with markdown, as a Markdown table beside it
    (.md), each atomically (a killed run leaves the old file or the new one, never half of one); returns df."""
    path = Path(path)
    atomic.write(path.with_suffix(".csv"), lambda tmp: df.to_csv(tmp, index=False))
    if markdown:
        atomic.write_text(path.with_suffix(".md"), markdown_table(df))
    return df


def markdown_table(df: pd.DataFrame, floatfmt: str = ".3g", index: bool = False) -> str:
    """A DataFrame as a GitHub Markdown table (header, separator, one line per row); NaN/None -> empty.

    Floats use ``floatfmt``; numeric columns are right-aligned. ``index=True`` adds the index as a first
    column.
    """
    d = df.reset_index() if index else df
    cols = [str(c) for c in d.columns]
    align = ["---:" if pd.api.types.is_numeric_dtype(d[c]) else "---" for c in d.columns]
    lines = ["| " + " | ".join(c.replace("|", "\\|") for c in cols) + " |", "| " + " | ".join(align) + " |"]
    for row in d.itertuples(index=False, name=None):
        lines.append("| " + " | ".join(_cell(v, floatfmt) for v in row) + " |")
    return "\n".join(lines) + "\n"


# -----------------------------------------------------------------------------
# the author's own figures (data/reference/original-figures/)

_EX1, _EX6 = "ex1-focus_on_static/", "ex6-mean_vs_closest/graphs/"
_EX3 = "ex3-attn_change_static_obj_permanence/graphs/"
_B1 = ("Object permanence metric", "Reach time (red ball)", "Reach error (red ball)", "Reach stability (red ball)",
       "Perception error (red ball)", "Perception stability (red ball)", "Perception error (blue ball)",
       "Perception stability (blue ball)")  # fmt: skip
_B2 = {"B_2": "Reach error (red ball)", "B_3": "Reach stability (red ball)", "B_4": "Reach time (red ball)",
       "B_5": "Perception error (red ball)", "B_6": "Perception error (blue ball)",
       "B_7": "Object permanence metric"}  # fmt: skip
_SWEEP_FOLDERS = ("alpha", "beta", "pi", "k")  # panels (a)-(d) of Fig. B.2-B.7

ORIGINAL_FIGURES: dict[str, tuple[str, ...]] = {
    "fig4_7": (_EX1 + "blue_out_of_sight/sensory_1.png", _EX1 + "blue_out_of_sight/prediction_1.png"),
    "fig5_1": (_EX1 + "graphs/ex1_red-in.png",),
    "fig5_2": (_EX1 + "graphs/ex1_blue-in.png",),
    "fig5_3": (_EX1 + "graphs/ex1_red-out.png",),
    "fig5_4": (_EX1 + "blue_out_of_sight/sensory_50.png", _EX1 + "blue_out_of_sight/prediction_50.png"),
    "fig5_5": (_EX1 + "graphs/ex1_red-out_perm.png",),
    "fig5_6": ("ex4-focus_on_moving/graphs/red.png",),
    "fig5_7": ("ex2-attn_change_static/graphs/red_first.png",),
    "fig5_8": (_EX3 + "only_closest.png",),
    "fig5_9": (_EX3 + "only_closest_perm.png",),
    "fig5_10": ("ex5-attn_change_moving/graphs/attn300.png",),
    "fig5_11": (_EX6 + "vis_closest.png",),
    "fig5_12": (_EX6 + "invis_closest.png",),
    "fig5_13": (_EX6 + "vis_mean.png",),
    "fig5_14": (_EX6 + "invis_mean.png",),
    "figB_1": tuple(f"{_EX6}{m}.png" for m in _B1),
    **{f"fig{no}": tuple(f"ex8-precisions/{p}/graphs/{m}-{p}.png" for p in _SWEEP_FOLDERS) for no, m in _B2.items()},
    "focus_static_invisible_blue": (_EX1 + "graphs/ex1_blue-out.png",),
    "shift_static_invisible_toggle": (_EX3 + "exchanging_mean_closest.png",),
}
"""Our figure (file-name prefix "fig5_1" ..., or the trial name for trials the thesis shows no figure of) ->
the author's PNG(s) it reproduces, relative to data/reference/original-figures/ (panels in the thesis's order).
The thesis prints no PNG of the log folders for Fig. 5.15."""


def show_original(relpaths: str | Sequence[str], caption: str | None = None) -> Figure:
    """The author's own figure(s) (a path or paths relative to data/reference/original-figures/, e.g. a value
    of ORIGINAL_FIGURES) as images without axes, titled "original (author's figure)" and the caption; several
    PNGs are panels of one figure (two side by side, more in rows of up to four), each titled by its file name."""
    paths = [relpaths] if isinstance(relpaths, str) else list(relpaths)
    if not paths:
        raise ValueError("show_original needs at least one figure")
    n = len(paths)
    nc = min(n, 2 if n <= 4 else 4)
    nr = int(np.ceil(n / nc))
    size = (6.4, 4.8) if n == 1 else (3.6 * nc, 2.9 * nr)
    fig, axes = plt.subplots(nr, nc, figsize=size, squeeze=False)
    for i, ax in enumerate(axes.flat):
        ax.axis("off")
        if i < n:
            ax.imshow(np.asarray(Image.open(reference.original_figure(paths[i])).convert("RGB")))
            if n > 1:
                ax.set_title(Path(paths[i]).stem, fontsize="small")
    head = "original (author's figure)"
    fig.suptitle(f"{head}: {caption}" if caption else head)
    fig.tight_layout()
    return fig


# -----------------------------------------------------------------------------
# chapter 4: world, camera, dataset, VAE


def world_schematic(
    scene_positions: Mapping[str, Sequence[float]],
    walls_y: tuple[float, float] = (-4.75, 4.75),
    walls_z: tuple[float, float] = (-3.75, 5.75),
    cam_pos: Sequence[float] = (0.0, 0.0, 1.0),
    fov_deg: float = 80.0,
    pitch: float = 0.0,
    yaw: float = 0.0,
    ball_radius: float = 0.5,
    title: str | None = None,
    save=None,
) -> Figure:
    """Side view (x-z) and top view (x-y) of the scene: camera, field of view, balls, walls.

    scene_positions: ball name -> (x, y, z) world units (a name that is a colour, e.g. "red", is drawn in
    it). Positive pitch looks down, positive yaw to the left (+y), as aifpaper.camera.rotation.
    """
    fig, (ax_side, ax_top) = plt.subplots(1, 2, figsize=(11, 4.5))
    cx, cy, cz = (float(c) for c in cam_pos)
    pts = np.array([p for p in scene_positions.values()], dtype=float).reshape(-1, 3)
    reach = max(6.0, float(np.max(pts[:, 0])) + 1.5 if len(pts) else 6.0)
    half = np.radians(fov_deg) / 2.0
    p, y = np.radians(pitch), np.radians(yaw)
    # side view: the optical axis points along (cos p, -sin p) in (x, z)
    for ax, (c0, c1), ang, walls, sgn, ylab in (
        (ax_side, (cx, cz), p, walls_z, -1.0, "z (m)"),
        (ax_top, (cx, cy), y, walls_y, 1.0, "y (m)"),
    ):
        for w in walls:
            ax.axhline(w, color="0.3", ls="--", lw=1)
        for d in (-half, 0.0, half):
            a = sgn * ang + d
            ax.plot(
                [c0, c0 + reach * np.cos(a)],
                [c1, c1 + reach * np.sin(a)],
                color="k",
                lw=0.6 if d == 0 else 1.0,
                ls=":" if d == 0 else "-",
            )
        ax.plot(c0, c1, "ks", ms=8, label="camera")
        ax.set_xlabel("x (m)")
        ax.set_ylabel(ylab)
        ax.set_aspect("equal")
    for nm, (bx, by, bz) in scene_positions.items():
        c = color(str(nm))
        ax_side.add_patch(plt.Circle((bx, bz), ball_radius, color=c, alpha=0.8, label=str(nm)))
        ax_top.add_patch(plt.Circle((bx, by), ball_radius, color=c, alpha=0.8, label=str(nm)))
    ax_side.plot([], [], color="0.3", ls="--", label="walls")
    ax_side.plot([], [], color="k", label=f"field of view ({fov_deg:g}°)")
    ax_side.set_title("side view")
    ax_top.set_title("top view")
    ax_side.set_xlim(min(cx, 0) - 1, reach + 0.5)
    ax_top.set_xlim(min(cx, 0) - 1, reach + 0.5)
    ax_side.set_ylim(walls_z[0] - 0.5, walls_z[1] + 0.5)
    ax_top.set_ylim(walls_y[0] - 0.5, walls_y[1] + 0.5)
    ax_side.legend(fontsize="x-small", loc="upper left")
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    return finish(fig, save)


def _image_grid(n: int, ncols: int, cell: float = 1.6):
    ncols = max(1, min(ncols, n))
    nrows = int(np.ceil(n / ncols))
    fig, axes = plt.subplots(nrows, ncols, figsize=(cell * ncols + 0.6, cell * nrows + 0.6), squeeze=False)
    return fig, axes


def _label_outer(axes) -> None:
    nr, nc = axes.shape
    for i in range(nr):
        for j in range(nc):
            a = axes[i, j]
            if not a.get_visible():
                continue
            below = i + 1 < nr and axes[i + 1, j].get_visible()
            if not below:
                a.set_xlabel("u (px)", fontsize="small")
            if j == 0:
                a.set_ylabel(a.get_ylabel() or "v (px)", fontsize="small")
            a.tick_params(labelsize="x-small")


def frames_grid(
    images,
    labels: Sequence | None = None,
    titles: Sequence[str] | None = None,
    ncols: int = 6,
    suptitle: str | None = None,
    save=None,
) -> Figure:
    """A grid of camera frames (N, 3, H, W) float in [0, 1] or uint8, with optional (K, 2) px positions per
    frame drawn as black crosses on the balls. Outer axes carry the pixel labels."""
    images = np.asarray(images)
    n = len(images)
    fig, axes = _image_grid(n, ncols)
    for i, a in enumerate(axes.flat):
        if i >= n:
            a.set_visible(False)
            continue
        _imshow(a, images[i])
        if labels is not None and labels[i] is not None:
            for u, v in np.asarray(labels[i], dtype=float).reshape(-1, 2):
                a.plot(u, v, "+", color="black", ms=7, mew=1.2)  # black: a cross in the ball colour would vanish
        a.set_title(titles[i] if titles is not None else f"frame {i}", fontsize="small")
    _label_outer(axes)
    fig.suptitle(suptitle or "camera frames")
    fig.tight_layout()
    return finish(fig, save)


def step_response(t, pitch, yaw, command, title: str | None = None, save=None) -> Figure:
    """Camera controller response: pitch and yaw (degrees) over time (s) with the command (dashed).

    command: a scalar or (T,) array (the same for both axes), or a pair (pitch command, yaw command) of
    scalars / (T,) arrays, degrees.
    """
    t = np.asarray(t, dtype=float)
    if isinstance(command, Sequence | np.ndarray) and len(command) == 2 and len(t) != 2:
        cmd_p, cmd_y = command
    else:
        cmd_p = cmd_y = command
    fig, ax = plt.subplots(figsize=(7, 4))
    for val, cmd, lab, c in ((pitch, cmd_p, "pitch", "C0"), (yaw, cmd_y, "yaw", "C1")):
        ax.plot(t, np.asarray(val, dtype=float), color=c, lw=1.5, label=lab)
        ax.plot(
            t,
            np.broadcast_to(np.asarray(cmd, dtype=float), t.shape),
            color=c,
            ls="--",
            lw=1,
            label=f"{lab} command",
        )
    return _single(fig, ax, "time (s)", "angle (deg)", title or "camera controller step response", save)


def trajectories(
    t,
    y_by_name: Mapping[str, Sequence[float]],
    bounce: Sequence[float] | None = (-1.5, 1.5),
    title: str | None = None,
    save=None,
) -> Figure:
    """Ball y coordinate (m) over time (s) per ball, with the bounce positions as dashed lines."""
    t = np.asarray(t, dtype=float)
    fig, ax = plt.subplots(figsize=(8, 3.8))
    for nm, y in y_by_name.items():
        ax.plot(t, np.asarray(y, dtype=float), color=color(str(nm)), lw=1.5, label=str(nm))
    if bounce is not None:
        for i, b in enumerate(bounce):
            ax.axhline(b, color="0.4", ls="--", lw=0.8, label="bounce" if i == 0 else None)
    return _single(fig, ax, "time (s)", "y (m)", title or "ball trajectories", save)


def coverage(
    proj,
    visible=None,
    names: Sequence[str] | None = None,
    bins: int = 52,
    title: str | None = None,
    save=None,
) -> Figure:
    """Dataset coverage: per ball, a 2-D histogram (log colour scale) of the true projections (N, K, 2) px
    over the clip range [-10, 42]^2, with the image square [0, 32]^2 drawn; the title gives the visible
    fraction when ``visible`` (N, K) is given."""
    proj = np.asarray(proj, dtype=float)
    K = proj.shape[1]
    fig, axes = plt.subplots(1, K, figsize=(4.6 * K, 4.2), squeeze=False)
    lo, hi = CLIP_PX
    edges = np.linspace(lo, hi, bins + 1)
    for k in range(K):
        a = axes[0, k]
        h, _, _ = np.histogram2d(proj[:, k, 0], proj[:, k, 1], bins=(edges, edges))
        h = np.where(h > 0, h, np.nan)
        vmax = np.nanmax(h) if np.isfinite(h).any() else 1.0
        im = a.pcolormesh(edges, edges, h.T, norm=LogNorm(vmin=1, vmax=max(vmax, 1.0 + 1e-9)), cmap="viridis")
        fig.colorbar(im, ax=a, label="frames")
        a.add_patch(plt.Rectangle((0, 0), IMAGE_SIZE, IMAGE_SIZE, fill=False, ec=color(k), lw=1.5, label="image"))
        a.set_xlim(lo, hi)
        a.set_ylim(hi, lo)
        a.set_aspect("equal")
        a.set_xlabel("u (px)")
        a.set_ylabel("v (px)")
        nm = names[k] if names is not None else name(k)
        t = f"{nm} ball"
        if visible is not None:
            t += f", visible in {100.0 * np.mean(np.asarray(visible)[:, k]):.0f}% of {len(proj)} frames"
        a.set_title(t, fontsize="small")
        a.legend(fontsize="x-small", loc="lower right")
    fig.suptitle(title or "true projections in the dataset")
    fig.tight_layout()
    return finish(fig, save)


def training_history(history: Mapping[str, Sequence[float]], title: str | None = None, save=None) -> Figure:
    """VAE training: losses (log y) and per-ball coordinate errors (px) over epochs, with 1 and 2 px lines.

    Tolerant: plots whichever of "train_loss", "val_loss", "val_err_mean_<k>", "val_err_p95_<k>" exist;
    without "epoch" the epochs are 1, 2, ...
    """
    lengths = [len(v) for v in history.values() if isinstance(v, Sequence | np.ndarray)]
    n = max(lengths) if lengths else 0
    epoch = np.asarray(history.get("epoch", np.arange(1, n + 1)), dtype=float)
    fig, (ax_l, ax_e) = plt.subplots(1, 2, figsize=(11, 4))

    def _xy(key):
        y = np.asarray(history[key], dtype=float)
        return epoch[: len(y)], y[: len(epoch)]

    for key, c in (("train_loss", "C0"), ("val_loss", "C1")):
        if key in history and len(history[key]):
            ax_l.plot(*_xy(key), color=c, label=key.replace("_", " "))
    if ax_l.lines:
        ax_l.set_yscale("log")
        ax_l.legend()
    ax_l.set_xlabel("epoch")
    ax_l.set_ylabel("loss (per image)")
    ax_l.set_title("losses")
    k = 0
    keys = [key for key in history if key.startswith("val_err_")]
    ks = sorted({int(key.rsplit("_", 1)[1]) for key in keys if key.rsplit("_", 1)[1].isdigit()})
    for k in ks:
        for kind, ls in (("mean", "-"), ("p95", "--")):
            key = f"val_err_{kind}_{k}"
            if key in history and len(history[key]):
                ax_e.plot(*_xy(key), color=color(k), ls=ls, label=f"{name(k)} {kind}")
    ax_e.axhline(1.0, color="0.3", ls=":", lw=1, label="1 px")
    ax_e.axhline(2.0, color="0.5", ls="-.", lw=1, label="2 px")
    ax_e.set_xlabel("epoch")
    ax_e.set_ylabel("coordinate error (px)")
    ax_e.set_ylim(bottom=0)
    ax_e.set_title("validation coordinate error")
    ax_e.legend()
    fig.suptitle(title or "VAE training history")
    fig.tight_layout()
    return finish(fig, save)


def reconstructions(snapshots: Mapping[int, np.ndarray], originals, title: str | None = None, save=None) -> Figure:
    """Fig. 4.6: VAE reconstructions during training; rows = originals then one row per epoch (sorted),
    columns = frames."""
    originals = np.asarray(originals)
    rows = [("original", originals)] + [(f"epoch {e}", np.asarray(snapshots[e])) for e in sorted(snapshots)]
    ncols = len(originals)
    fig, axes = plt.subplots(len(rows), ncols, figsize=(1.5 * ncols + 0.8, 1.5 * len(rows) + 0.6), squeeze=False)
    for i, (lab, imgs) in enumerate(rows):
        for j in range(ncols):
            a = axes[i, j]
            if j < len(imgs):
                _imshow(a, imgs[j])
            if i == 0:
                a.set_title(f"frame {j}", fontsize="small")
        axes[i, 0].set_ylabel(f"{lab}\nv (px)", fontsize="small")
    _label_outer(axes)
    fig.suptitle(title or "reconstructions during training")
    fig.tight_layout()
    return finish(fig, save)


def error_hist(
    errors_by_ball: Mapping[str, np.ndarray],
    positions: Mapping[str, np.ndarray] | None = None,
    bins: int = 40,
    title: str | None = None,
    save=None,
) -> Figure:
    """Histograms of coordinate errors (px) per ball; with ``positions`` (name -> (N, 2) true px, or (N,)
    radial distances) a second panel scatters the error against the distance from the image centre.

    Errors may be (N,) magnitudes or (N, 2) vectors (their L2 norm is used).
    """

    def _mag(e):
        e = np.asarray(e, dtype=float)
        return np.linalg.norm(e, axis=-1) if e.ndim == 2 else e.ravel()

    errs = {nm: _mag(e) for nm, e in errors_by_ball.items()}
    ncol = 2 if positions is not None else 1
    fig, axes = plt.subplots(1, ncol, figsize=(5.5 * ncol, 4), squeeze=False)
    ax_h = axes[0, 0]
    finite = np.concatenate([e[np.isfinite(e)] for e in errs.values()]) if errs else np.zeros(0)
    hi = float(np.max(finite)) if finite.size else 1.0
    edges = np.linspace(0.0, max(hi, 1e-6), bins + 1)
    for nm, e in errs.items():
        e = e[np.isfinite(e)]
        lab = f"{nm} (mean {np.mean(e):.2f}, p95 {np.percentile(e, 95):.2f} px)" if e.size else str(nm)
        ax_h.hist(e, bins=edges, color=color(str(nm)), alpha=0.5, label=lab)
    ax_h.set_xlabel("coordinate error (px)")
    ax_h.set_ylabel("frames")
    ax_h.set_title("error histogram")
    ax_h.legend()
    if positions is not None:
        ax_s = axes[0, 1]
        for nm, e in errs.items():
            if nm not in positions:
                continue
            p = np.asarray(positions[nm], dtype=float)
            r = np.linalg.norm(p - np.asarray(CENTER), axis=-1) if p.ndim == 2 else p.ravel()
            ax_s.scatter(r, e, s=4, color=color(str(nm)), alpha=0.4, label=str(nm))
        ax_s.axvline(OUT_OF_VIEW_PX, color="0.4", ls=":", lw=1, label="image edge (16 px)")
        ax_s.set_xlabel("true distance from centre (px)")
        ax_s.set_ylabel("coordinate error (px)")
        ax_s.set_title("error vs position")
        ax_s.legend()
    fig.suptitle(title or "encoder coordinate errors")
    fig.tight_layout()
    return finish(fig, save)


def traversal(images, values, latent_names: Sequence[str] | None = None, title: str | None = None, save=None) -> Figure:
    """Latent traversal grid: rows = latents, columns = traversal steps; images (n_latents, n_steps, 3, H, W).

    values: (n_steps,) latent values shared by all rows, or (n_latents, n_steps).
    """
    images = np.asarray(images)
    nl, ns = images.shape[:2]
    vals = np.asarray(values, dtype=float)
    vals = np.broadcast_to(vals, (nl, ns)) if vals.ndim == 1 else vals
    fig, axes = plt.subplots(nl, ns, figsize=(1.4 * ns + 1.0, 1.4 * nl + 0.6), squeeze=False)
    for i in range(nl):
        for j in range(ns):
            a = axes[i, j]
            _imshow(a, images[i, j])
            a.set_title(f"z = {vals[i, j]:.2g}", fontsize="x-small")
        lab = latent_names[i] if latent_names is not None else f"z{i}"
        axes[i, 0].set_ylabel(f"{lab}\nv (px)", fontsize="small")
    _label_outer(axes)
    fig.suptitle(title or "latent traversal (value in latent units)")
    fig.tight_layout()
    return finish(fig, save)


def stability(
    lams: Mapping[str, float], points: pd.DataFrame, base: tuple[float, float, float] = (0.4, 0.5, 6e-3),
    title: str | None = None, save=None,
) -> Figure:  # fmt: skip
    """Per-step visual gain dt (1 - alpha) pi_vis lambda_max(J^T J) against alpha and against pi_vis (log), one
    line per model (lams: model name -> lambda_max, per latent unit^2), the other parameter at `base`
    (dt, alpha, pi_vis); `points` (columns alpha, pi_vis, dt: one row per preset) marked on every line. Above 1
    explicit Euler overshoots (period 2), above 2 it diverges."""
    dt, alpha, pi = base
    fig, axes = plt.subplots(1, 2, figsize=(10, 4), sharey=True)
    alphas, pis = np.linspace(0, 0.99, 100), np.logspace(-4, -1, 121)
    for i, (name, lam) in enumerate(lams.items()):
        c = f"C{i}"
        axes[0].plot(alphas, dt * (1 - alphas) * pi * lam, color=c, label=f"{name} (λ = {lam:.0f})")
        axes[1].plot(pis, dt * (1 - alpha) * pis * lam, color=c, label=name)
        g = points["dt"] * (1 - points["alpha"]) * points["pi_vis"] * lam
        axes[0].plot(points["alpha"], g, "o", color=c, ms=5)
        axes[1].plot(points["pi_vis"], g, "o", color=c, ms=5)
    for ax in axes:
        ax.axhline(1.0, color="k", lw=0.8, ls="--")
        ax.axhline(2.0, color="k", lw=0.8, ls=":")
        ax.set_yscale("log")
    axes[1].set_xscale("log")
    axes[0].set_xlabel(f"α ($\\pi_{{vis}}$ = {pi:g})")
    axes[1].set_xlabel(f"$\\pi_{{vis}}$ (α = {alpha:g})")
    axes[0].set_ylabel("per-step visual gain (1)")
    axes[0].legend(title="model (dots: the presets)")
    fig.suptitle(title or "Stability of the belief update: below 1 (dashed) stable, above 2 (dotted) divergent")
    fig.tight_layout()
    return finish(fig, save)


# -----------------------------------------------------------------------------
# beyond the thesis: K objects and other agents (notebooks 09 and 10)


def target_distance(
    logs_by_label: Mapping[str, Sequence[pd.DataFrame]],
    max_steps: int | None = None,
    title: str | None = None,
    save=None,
) -> Figure:
    """Distance of each log's target (attrs "target") from the image centre over the steps: one panel per
    label, one line per log (seed) in the target's colour, the reach radius dotted and, given `max_steps`,
    that step dashed (the bar: reached by then)."""
    n = len(logs_by_label)
    fig, axes = plt.subplots(1, n, figsize=(4.2 * n, 3.6), sharey=True, squeeze=False)
    for ax, (label, logs) in zip(axes[0], logs_by_label.items()):
        for log in logs:
            t = int(log.attrs["target"])
            ax.plot(_steps(log), metrics.radial(log, t, "true"), color=color(t), lw=1.0, alpha=0.7)
        ax.axhline(REACH_RADIUS_PX, color="k", lw=0.8, ls=":", label=f"reach radius {REACH_RADIUS_PX} px")
        if max_steps is not None:
            ax.axvline(max_steps, color="0.4", lw=0.8, ls="--", label=f"step {max_steps}")
        ax.set_title(f"{label} ({len(logs)} seed{'' if len(logs) == 1 else 's'})")
        ax.set_xlabel("step")
        ax.set_ylim(bottom=0)
    axes[0, 0].set_ylabel("target's distance from centre (px)")
    axes[0, 0].legend(loc="upper right")
    fig.suptitle(title or "distance of the target from the image centre")
    fig.tight_layout()
    return finish(fig, save)


# -----------------------------------------------------------------------------
# the factor table as a picture (notebook 08)

BAND_CLIP = 3.0
"""band_heatmap's colour scale: signed distances beyond ± this many band half-widths get the end colours."""


def _band_metric(quantity: str) -> str:
    """The metric a factor-table quantity measures: its text after the last ": " ("mean, visible: opm" -> "opm")."""
    return str(quantity).rsplit(": ", 1)[-1]


def band_distances(
    table: pd.DataFrame, band_sds: float = 2.0, noise: Mapping[str, float] | None = None
) -> pd.DataFrame:
    """The signed distance of ours from the original in units of the original's band, one row per quantity, one
    column per condition (each ``<condition> mean`` column, in the table's order): (ours mean - original) / half,
    0 at the original's value, +1 at the upper edge of its band, -1 at the lower edge.

    The half-width is the table's own band where it has one (``band_lo`` and ``band_hi`` columns: (hi - lo) / 2),
    else ``band_sds`` sqrt(ours_sd^2 + original_sd^2) (the band of Table 5.1, analysis.modes.band, whose
    BAND_SDS is the default): ours_sd from ``<condition> sd`` (0 where the table has no such column),
    original_sd from the row's ``original_sd``, else from the table's ``baseline: <metric>`` row of the same
    metric (the sd of the original's baseline repeats, Table 5.1's noise of a cell the original ran once), else
    from ``noise`` (metric -> sd, e.g. analysis.baseline_band()'s sds). NaN where a term is missing (one seed
    has no sd) or the band has no width."""
    conds = [str(c)[: -len(" mean")] for c in table.columns if str(c).endswith(" mean")]
    quantity = table["quantity"].astype(str) if "quantity" in table else pd.Series(table.index.astype(str))
    quantity.index = table.index
    metric = quantity.map(_band_metric)
    baseline = {}
    if "original_sd" in table:
        for q, sd in zip(quantity, pd.to_numeric(table["original_sd"], errors="coerce")):
            if q.startswith("baseline: ") and np.isfinite(sd):
                baseline[_band_metric(q)] = float(sd)
    own = pd.to_numeric(table["original_sd"], errors="coerce") if "original_sd" in table else np.nan
    original_sd = pd.Series(own, index=table.index, dtype=float)
    original_sd = original_sd.fillna(metric.map(baseline)).fillna(metric.map(dict(noise or {})))
    original = pd.to_numeric(table["original"], errors="coerce")
    given = None
    if {"band_lo", "band_hi"} <= set(table.columns):
        lo, hi = (pd.to_numeric(table[c], errors="coerce") for c in ("band_lo", "band_hi"))
        given = (hi - lo) / 2
    out = {}
    for c in conds:
        mean = pd.to_numeric(table[f"{c} mean"], errors="coerce")
        sd = pd.to_numeric(table[f"{c} sd"], errors="coerce") if f"{c} sd" in table else 0.0
        half = band_sds * np.hypot(sd, original_sd)
        if given is not None:
            half = given.where(given.notna(), half)
        half = half.where(half > 0)
        out[c] = ((mean - original) / half).to_numpy(dtype=float)
    return pd.DataFrame(out, index=pd.Index(quantity.tolist(), name="quantity"), columns=conds, dtype=float)


def _band_label(v: float) -> str:
    if not np.isfinite(v):
        return "n/a"
    if abs(v) < 9.95:
        return f"{v:+.1f}"
    return f"{v:+.0f}" if abs(v) < 999.5 else ("> +999" if v > 0 else "< -999")


def band_heatmap(
    table: pd.DataFrame, save=None, band_sds: float = 2.0, noise: Mapping[str, float] | None = None,
    title: str | None = None,
) -> Figure:  # fmt: skip
    """The factor table (analysis.factors.quantities: one row per quantity, ``original``, ``original_sd`` and
    ``<condition> mean`` / ``<condition> sd`` per condition) as a heatmap, quantity x condition, coloured by
    the signed distance of ours from the original in units of its band (band_distances: 0 at the original,
    ±1 at its band's edges, so |d| <= 1 is inside the band), on a diverging scale clipped at ±BAND_CLIP; each
    cell annotated with its distance (bold: inside the band; n/a, gray: no band). Rows are labelled by
    quantity (and unit), grouped by the table's ``group`` column where it has one."""
    d = band_distances(table, band_sds=band_sds, noise=noise)
    units = table["unit"].tolist() if "unit" in table else [None] * len(d)
    labels = [q if not isinstance(u, str) or not u or f"({u})" in q else f"{q} ({u})" for q, u in zip(d.index, units)]
    n_rows, n_cols = d.shape
    fig, ax = plt.subplots(figsize=(3.2 + 1.05 * max(n_cols, 1), 1.6 + 0.3 * max(n_rows, 1)))
    cmap = plt.get_cmap("RdBu_r").with_extremes(bad="0.85")
    values = np.ma.masked_invalid(d.to_numpy(dtype=float))
    im = ax.imshow(values, cmap=cmap, vmin=-BAND_CLIP, vmax=BAND_CLIP, aspect="auto", interpolation="nearest")
    for i in range(n_rows):
        for j in range(n_cols):
            v = float(d.iat[i, j])
            dark = np.isfinite(v) and abs(v) > 0.65 * BAND_CLIP
            inside = np.isfinite(v) and abs(v) <= 1
            ax.text(j, i, _band_label(v), ha="center", va="center", fontsize=7.5, color="white" if dark else "0.1",
                    fontweight="bold" if inside else "normal")  # fmt: skip
    ax.set_xticks(range(n_cols), list(d.columns), rotation=30, ha="right")
    ax.set_yticks(range(n_rows), labels, fontsize=8)
    ax.tick_params(top=False, bottom=True, length=0)
    if "group" in table:
        groups = table["group"].astype(str).tolist()
        for i in range(1, n_rows):
            if groups[i] != groups[i - 1]:
                ax.axhline(i - 0.5, color="k", lw=1.0)
    ax.set_xlabel("condition")
    ax.set_ylabel("quantity")
    bar = fig.colorbar(im, ax=ax, extend="both", fraction=0.05, pad=0.02)
    width = f"{band_sds:g} √(sd_ours² + sd_original²)"
    bar.set_label(f"(ours − original) / band half-width, {width}\n(in band half-widths; bold: inside the band)")
    ax.set_title(title or "Factor table: distance of ours from the original, in units of its band")
    fig.tight_layout()
    return finish(fig, save)
