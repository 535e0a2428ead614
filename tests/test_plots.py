"""Tests of aifpaper.plots: every figure function draws on small synthetic data or original logs, labels its
axes, and writes non-empty PNG / GIF files."""

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
import pytest
from matplotlib.figure import Figure
from PIL import Image, ImageSequence

from aifpaper import plots, reference

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(autouse=True)
def _close_figures():
    yield
    plt.close("all")


def synthetic_log(n=60, seed=0, attended_switch=None) -> pd.DataFrame:
    """A two-object log in the package's format: red converges to the centre, blue drifts out of view."""
    rng = np.random.default_rng(seed)
    s = np.arange(1, n + 1)
    frac = s / n
    d = {"step": s, "t": s * 0.0867}
    for k in range(2):
        d[f"need_{k}"] = np.full(n, 1.0 if k == 0 else 0.0)
    true = {0: (16 + 8 * (1 - frac), 16 - 6 * (1 - frac)), 1: (16 - 4 - 30 * frac, 16 + 2 * frac)}
    for k, (u, v) in true.items():
        u, v = np.clip(u, -10, 42), np.clip(v, -10, 42)
        d[f"est_u_{k}"] = u + rng.normal(0, 0.5, n)
        d[f"est_v_{k}"] = v + rng.normal(0, 0.5, n)
        d[f"true_u_{k}"] = u
        d[f"true_v_{k}"] = v
        d[f"visible_{k}"] = (u >= 0) & (u < 32) & (v >= 0) & (v < 32)
    for c in ("pitch", "yaw", "mu_pitch", "mu_yaw", "a_pitch", "a_yaw", "cmd_pitch", "cmd_yaw"):
        d[c] = rng.normal(0, 1, n)
    att = np.zeros(n, dtype=int)
    if attended_switch:
        att[attended_switch:] = 1
    d["attended"] = att
    d["mode"] = "mean"
    log = pd.DataFrame(d)
    log.attrs.update(name="synthetic", target=0, other=1, seed=seed)
    return log


def pov_frame(step=0, K=2) -> dict:
    rng = np.random.default_rng(step)
    return {
        "image": rng.random((3, 32, 32)),
        "prediction": rng.random((3, 32, 32)),
        "believed": rng.uniform(4, 28, (K, 2)),
        "intended": rng.uniform(4, 28, (K, K, 2)),
        "attended": step % K,
        "mode": "mean",
    }


def assert_labelled(fig, n_axes=None):
    assert isinstance(fig, Figure)
    axes = [a for a in fig.axes if a.get_visible() and a.get_label() != "<colorbar>"]
    if n_axes is not None:
        axes = axes[:n_axes]
    assert axes
    for a in axes:
        assert a.get_xlabel(), f"axes {a.get_title()!r} has no x label"
        assert a.get_ylabel(), f"axes {a.get_title()!r} has no y label"


def assert_png(path):
    assert path.exists() and path.stat().st_size > 0
    assert path.read_bytes()[:8] == PNG_MAGIC
    assert not [p for p in path.parent.iterdir() if p.name.startswith(".")], "temporary file left behind"


# -----------------------------------------------------------------------------
# chapter 5


def test_positions_on_original_log_with_reference_and_save(tmp_path):
    log = reference.load("ex1-focus_on_static/ex1_red-out")
    ours = synthetic_log(len(log))
    out = tmp_path / "sub" / "pos.png"
    fig = plots.positions(ours, reference=log, phase_period=20, title="Fig 5.1", save=out)
    assert_labelled(fig)
    assert len(fig.axes) == 2
    assert fig.axes[0].get_title() == "Fig 5.1"
    assert fig.axes[0].get_legend() is not None
    assert_png(out)


def test_positions_phases_from_attended_column_and_single_axis():
    log = synthetic_log(50, attended_switch=25)
    assert plots._phases(log, None) == [(1.0, 26.0, 0), (26.0, 51.0, 1)]
    assert [p[2] for p in plots._phases(log, 10)] == [0, 1, 0, 1, 0]
    fig, ax = plt.subplots()
    out = plots.positions(log, ax=ax)
    assert out is fig
    assert ax.get_xlabel() and ax.get_ylabel()


def test_positions_draws_the_logs_distances_and_coordinates():
    log = reference.load("ex5-attn_change_moving/attn300")
    ax_r, ax_uv = plots.positions(log).axes
    assert (ax_r.get_xlabel(), ax_uv.get_xlabel()) == ("step", "step")
    assert "(px)" in ax_r.get_ylabel() and "(px)" in ax_uv.get_ylabel() and ax_r.get_ylim()[0] == 0

    def data(lines):
        """y of the one line in `lines`, after checking that it runs over the log's steps 1, 2, ..."""
        assert len(lines) == 1, [ln.get_label() for ln in lines]
        assert np.array_equal(lines[0].get_xdata(), np.arange(1, len(log) + 1))
        return np.asarray(lines[0].get_ydata(), dtype=float)

    for k, name in enumerate(("red", "blue")):
        for which, label, ls in (("true", f"{name} true $r_{k}$", "-"), ("est", f"{name} believed $\\rho_{k}$", "--")):
            r = np.hypot(log[f"{which}_u_{k}"] - 16, log[f"{which}_v_{k}"] - 16)  # px from the image centre
            y = data([ln for ln in ax_r.lines if ln.get_label() == label and ln.get_linestyle() == ls])
            np.testing.assert_allclose(y, r, rtol=1e-12)
        for c in "uv":  # the true coordinate solid and labelled, the believed one dashed in its colour and alpha
            true = [ln for ln in ax_uv.lines if ln.get_label() == f"{name} {c}" and ln.get_linestyle() == "-"]
            assert np.array_equal(data(true), log[f"true_{c}_{k}"])
            style = (true[0].get_color(), true[0].get_alpha())
            est = [ln for ln in ax_uv.lines if (ln.get_color(), ln.get_alpha()) == style and ln.get_linestyle() == "--"]
            assert np.array_equal(data(est), log[f"est_{c}_{k}"])
    reach = [ln for ln in ax_r.lines if ln.get_label() == "reach radius 1.5 px"]
    assert len(reach) == 1 and set(reach[0].get_ydata()) == {1.5}


def test_permanence(tmp_path):
    log = synthetic_log(80)
    fig = plots.permanence(
        log, other=1, reference=reference.load("ex1-focus_on_static/ex1_red-out"), save=tmp_path / "perm.png"
    )
    assert_labelled(fig)
    ax = fig.axes[0]
    # two measured curves + two reference curves; out-of-view and reach lines are vertical lines
    vlines = [ln for ln in ax.lines if len(set(np.asarray(ln.get_xdata(), dtype=float))) == 1]
    assert len(vlines) == 2
    assert_png(tmp_path / "perm.png")


def test_pov_and_save(tmp_path):
    fig = plots.pov(pov_frame(1), title="step 1", save=tmp_path / "pov.png")
    assert_labelled(fig)
    assert len(fig.axes) == 2
    assert fig.axes[0].get_xlim() == (0.0, 32.0)
    assert fig.axes[0].get_ylim() == (32.0, 0.0)
    assert len(fig.axes[0].texts) == 2  # one arrow per object
    assert_png(tmp_path / "pov.png")


def test_pov_animation_frames(tmp_path):
    frames = {s: pov_frame(s) for s in (1, 2, 5)}
    path = plots.pov_animation(frames, tmp_path / "anim" / "pov.gif", fps=5)
    assert path.exists()
    with Image.open(path) as im:
        assert im.format == "GIF"
        assert sum(1 for _ in ImageSequence.Iterator(im)) == 3
    assert not [p for p in path.parent.iterdir() if p.name.startswith(".")]


def test_compare(tmp_path):
    original = reference.load("ex1-focus_on_static/ex1_red-in")
    ours = [synthetic_log(100, seed=s) for s in range(3)]
    fig = plots.compare(ours, original, k=0, title="ours vs original", save=tmp_path / "cmp.png")
    assert_labelled(fig)
    assert fig.axes[0].get_title() == "ours vs original"
    assert_png(tmp_path / "cmp.png")


# -----------------------------------------------------------------------------
# Appendix B and tables


def test_metric_bars(tmp_path):
    xs = [0.0001, 0.001, 0.01, 0.1]
    rows = [{"pi": x, "reach_error": x * 10 + s * 0.1, "opm": 1 + s} for x in xs for s in range(3)]
    df = pd.DataFrame(rows)
    ref = pd.DataFrame({"pi": [0.0001, 0.01, 0.05], "reach_error": [0.1, 0.2, 0.3], "opm": [1.0, 2.0, 3.0]})
    fig = plots.metric_bars(
        df,
        "pi",
        ["reach_error", "opm"],
        reference=ref,
        baseline_band={"reach_error": (0.5, 0.1)},
        title="B.2",
        xlabel="pi",
    )
    assert_labelled(fig)
    ax = fig.axes[0]
    assert [t.get_text() for t in ax.get_xticklabels()] == ["0.0001", "0.001", "0.01", "0.05", "0.1"]
    assert ax.get_ylabel() == "reach error (px)"
    plots.save_figure(fig, tmp_path / "bars.png")
    assert_png(tmp_path / "bars.png")


def test_sweep_metric(tmp_path):
    rows = []
    for var, values in {"alpha": [0.0, 0.5, 1.0], "beta": [0.01, 0.1], "pi_vis": [1e-4, 6e-3], "k": [0.06]}.items():
        for v in values:
            for s in range(3):
                row = dict.fromkeys(("alpha", "beta", "pi_vis", "k"), np.nan) | {var: v, "seed": s}
                rows.append(row | {"reach_error": v + 0.1 * s, "opm": 1.0 + s})
    df = pd.DataFrame(rows)
    refs = {"alpha": pd.DataFrame({"alpha": [0.0, 0.5, 1.0], "reach_error": [1.0, 1.2, 25.8]})}
    fig = plots.sweep_metric(df, "reach_error", refs, baseline_band={"reach_error": (1.2, 0.1)}, title="Fig. B.2",
                             save=tmp_path / "b2.png")  # fmt: skip
    assert_labelled(fig, n_axes=4)
    assert [a.get_title() for a in fig.axes] == ["(a) α", "(b) β", "(c) $\\pi_{vis}$", "(d) k"]
    assert [t.get_text() for t in fig.axes[0].get_xticklabels()] == ["0", "0.5", "1"]
    assert [t.get_text() for t in fig.axes[2].get_xticklabels()] == ["0.0001", "0.006"]
    assert fig.axes[0].get_ylabel() == "reach error (px)"
    assert len(fig.axes[0].lines) >= 2  # ours and the original's crosses
    assert fig._suptitle.get_text() == "Fig. B.2"
    assert_png(tmp_path / "b2.png")


def test_original_figures_exist():
    for key, paths in plots.ORIGINAL_FIGURES.items():
        assert paths, key
        for p in paths:
            assert reference.original_figure(p).is_file(), (key, p)
    assert len(plots.ORIGINAL_FIGURES["figB_1"]) == 8
    for no in range(2, 8):
        assert len(plots.ORIGINAL_FIGURES[f"figB_{no}"]) == 4
    assert plots.ORIGINAL_FIGURES["fig5_9"] == ("ex3-attn_change_static_obj_permanence/graphs/only_closest_perm.png",)
    with pytest.raises(FileNotFoundError):
        reference.original_figure("ex1-focus_on_static/graphs/none.png")


def test_show_original(tmp_path):
    fig = plots.show_original(plots.ORIGINAL_FIGURES["fig5_1"], "Fig. 5.1")
    assert len(fig.axes) == 1 and not fig.axes[0].axison
    assert fig._suptitle.get_text() == "original (author's figure): Fig. 5.1"
    assert fig.axes[0].images[0].get_array().shape[-1] == 3
    two = plots.show_original(plots.ORIGINAL_FIGURES["fig5_4"])
    assert [a.get_title() for a in two.axes] == ["sensory_50", "prediction_50"]
    assert two._suptitle.get_text() == "original (author's figure)"
    eight = plots.show_original(plots.ORIGINAL_FIGURES["figB_1"])
    assert len(eight.axes) == 8 and all(len(a.images) == 1 for a in eight.axes)
    plots.save_figure(eight, tmp_path / "b1.png")
    assert_png(tmp_path / "b1.png")


def test_markdown_table():
    df = pd.DataFrame({"name": ["a", "b|c", "d"], "value": [1.23456, np.nan, 1e-5], "n": [1, 2, 3]})
    md = plots.markdown_table(df)
    lines = md.strip().split("\n")
    assert lines[0] == "| name | value | n |"
    assert lines[1] == "| --- | ---: | ---: |"
    assert len(lines) == 2 + len(df)
    assert lines[2] == "| a | 1.23 | 1 |"
    assert lines[3] == "| b\\|c |  | 2 |"
    assert "1e-05" in lines[4]
    assert plots.markdown_table(df, index=True).split("\n")[0] == "| index | name | value | n |"


# -----------------------------------------------------------------------------
# chapter 4


def test_world_schematic(tmp_path):
    fig = plots.world_schematic(
        {"red": (4, 2.5, 1), "blue": (4, -2.5, 1)}, pitch=10, yaw=-20, save=tmp_path / "world.png"
    )
    assert_labelled(fig)
    assert len(fig.axes[1].patches) == 2
    assert_png(tmp_path / "world.png")


def test_frames_grid(tmp_path):
    rng = np.random.default_rng(0)
    images = (rng.random((7, 3, 32, 32)) * 255).astype(np.uint8)
    labels = [rng.uniform(0, 32, (2, 2)) for _ in range(7)]
    fig = plots.frames_grid(
        images, labels=labels, titles=[f"f{i}" for i in range(7)], ncols=4, save=tmp_path / "grid.png"
    )
    visible = [a for a in fig.axes if a.get_visible()]
    assert len(visible) == 7
    assert visible[0].get_ylabel() and visible[-1].get_xlabel()
    assert_png(tmp_path / "grid.png")
    assert plots.frames_grid(rng.random((2, 3, 32, 32))).axes[0].get_xlabel()


def test_step_response(tmp_path):
    t = np.linspace(0, 4, 50)
    fig = plots.step_response(
        t, np.minimum(t * 28.6, 30), np.maximum(-t * 28.6, -45), (30.0, -45.0), save=tmp_path / "step.png"
    )
    assert_labelled(fig)
    assert len(fig.axes[0].lines) == 4
    assert_png(tmp_path / "step.png")
    assert_labelled(plots.step_response(t, t, t, np.ones_like(t)))


def test_trajectories(tmp_path):
    t = np.linspace(0, 10, 100)
    y = 1.5 * np.sin(t)
    fig = plots.trajectories(t, {"red": y, "blue": -y}, save=tmp_path / "traj.png")
    assert_labelled(fig)
    assert fig.axes[0].lines[0].get_color() == "red"
    assert_png(tmp_path / "traj.png")


def test_coverage(tmp_path):
    rng = np.random.default_rng(0)
    proj = np.clip(rng.normal(16, 15, (500, 2, 2)), -10, 42)
    vis = ((proj >= 0) & (proj < 32)).all(axis=-1)
    fig = plots.coverage(proj, vis, save=tmp_path / "cov.png")
    assert_labelled(fig, n_axes=2)
    assert "visible" in fig.axes[0].get_title()
    assert_png(tmp_path / "cov.png")


def test_training_history_full_and_partial(tmp_path):
    e = list(range(1, 11))
    h = {"epoch": e, "train_loss": [100 / i for i in e], "val_loss": [110 / i for i in e]}
    for k in range(2):
        h[f"val_err_mean_{k}"] = [3 / i for i in e]
        h[f"val_err_p95_{k}"] = [6 / i for i in e]
    fig = plots.training_history(h, save=tmp_path / "hist.png")
    assert_labelled(fig)
    assert fig.axes[0].get_yscale() == "log"
    assert_png(tmp_path / "hist.png")
    assert_labelled(plots.training_history({"train_loss": [3.0, 2.0, 1.0]}))
    assert_labelled(plots.training_history({}))


def test_reconstructions(tmp_path):
    rng = np.random.default_rng(0)
    orig = rng.random((4, 3, 32, 32))
    snaps = {10: rng.random((4, 3, 32, 32)), 1: rng.random((4, 3, 32, 32))}
    fig = plots.reconstructions(snaps, orig, save=tmp_path / "rec.png")
    assert len(fig.axes) == 12
    assert fig.axes[0].get_ylabel().startswith("original")
    assert fig.axes[4].get_ylabel().startswith("epoch 1")
    assert fig.axes[-1].get_xlabel()
    assert_png(tmp_path / "rec.png")


def test_error_hist(tmp_path):
    rng = np.random.default_rng(0)
    errs = {"red": np.abs(rng.normal(0, 1, 200)), "blue": rng.normal(0, 1, (200, 2))}
    pos = {"red": rng.uniform(0, 32, (200, 2)), "blue": rng.uniform(0, 16, 200)}
    fig = plots.error_hist(errs, positions=pos, save=tmp_path / "err.png")
    assert_labelled(fig)
    assert len(fig.axes) == 2
    assert_png(tmp_path / "err.png")
    assert_labelled(plots.error_hist(errs))


def test_traversal(tmp_path):
    rng = np.random.default_rng(0)
    imgs = rng.random((3, 5, 3, 32, 32))
    fig = plots.traversal(imgs, np.linspace(-2, 2, 5), ["u red", "v red", "free 0"], save=tmp_path / "tr.png")
    assert len(fig.axes) == 15
    assert fig.axes[5].get_ylabel().startswith("v red")
    assert fig.axes[-1].get_xlabel()
    assert_png(tmp_path / "tr.png")


def test_save_table_writes_csv_and_markdown_atomically(tmp_path):
    df = pd.DataFrame({"a": [1.5, 2.0], "b": ["x", "y"]})
    out = plots.save_table(df, tmp_path / "t.csv", markdown=True)
    assert out is df
    pd.testing.assert_frame_equal(pd.read_csv(tmp_path / "t.csv"), df)
    assert (tmp_path / "t.md").read_text() == plots.markdown_table(df)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["t.csv", "t.md"]  # no temp files left


def test_committed_figures_get_a_pdf_with_the_same_bytes_on_every_save(tmp_path, monkeypatch):
    committed = tmp_path / "figures"
    monkeypatch.setattr(plots.paths, "committed_figures", lambda: committed)
    log = synthetic_log()
    fig = plots.positions(log, title="pdf")
    plots.save_figure(fig, tmp_path / "by_hand" / "a.png")
    assert sorted(p.name for p in (tmp_path / "by_hand").iterdir()) == ["a.png"]  # a run by hand: the PNG only
    plots.save_figure(fig, committed / "a.png")
    first = (committed / "a.pdf").read_bytes()
    assert_png(committed / "a.png")
    assert first.startswith(b"%PDF") and b"CreationDate" not in first  # a date would change on every run
    plots.save_figure(plots.positions(log, title="pdf"), committed / "a.png")  # a new figure, as a rerun draws it
    assert (committed / "a.pdf").read_bytes() == first
    assert sorted(p.name for p in committed.iterdir()) == ["a.pdf", "a.png"]


def test_the_style_file_is_applied():
    import matplotlib

    style = matplotlib.rc_params_from_file(plots.STYLE, use_default_template=False)
    assert {"legend.fontsize", "savefig.dpi", "savefig.bbox"} <= set(style)
    assert all(matplotlib.rcParams[k] == v for k, v in style.items())
