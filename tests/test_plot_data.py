"""The figures draw the data they are given: line counts and the plotted values equal the log's columns or the
table's statistics (tests/test_plots.py checks labels and files)."""

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
import pytest
from test_plots import synthetic_log

from aifpaper import metrics, plots


@pytest.fixture(autouse=True)
def _close_figures():
    yield
    plt.close("all")


def data_lines(ax):
    """Lines with data (legend-only proxies and axhlines left out)."""
    return [ln for ln in ax.get_lines() if len(ln.get_xdata()) > 2]


def test_positions_draws_true_and_believed_radius_and_coordinates_of_every_object():
    log = synthetic_log(n=50)
    fig = plots.positions(log)
    ax_r, ax_uv = fig.axes[:2]
    lines = data_lines(ax_r)
    assert len(lines) == 4  # 2 objects x (true, believed)
    by_label = {ln.get_label(): ln for ln in lines}
    np.testing.assert_array_equal(by_label["red true $r_0$"].get_xdata(), log["step"])
    np.testing.assert_allclose(by_label["red true $r_0$"].get_ydata(), metrics.radial(log, 0, "true"))
    np.testing.assert_allclose(by_label["blue believed $\\rho_1$"].get_ydata(), metrics.radial(log, 1, "est"))
    uv = data_lines(ax_uv)
    assert len(uv) == 8  # 2 objects x (u, v) x (true, believed)
    np.testing.assert_allclose(uv[0].get_ydata(), log["true_u_0"])
    np.testing.assert_allclose(uv[3].get_ydata(), log["est_v_0"])


def test_positions_overlays_the_reference_in_gray():
    log, ref = synthetic_log(n=50, seed=1), synthetic_log(n=40, seed=2)
    lines = data_lines(plots.positions(log, reference=ref).axes[0])
    gray = [ln for ln in lines if ln.get_color() == plots.REFERENCE_COLOR]
    assert len(lines) == 8 and len(gray) == 4
    np.testing.assert_allclose(gray[0].get_ydata(), metrics.radial(ref, 0, "true"))


def test_permanence_draws_both_distances_of_the_other_object():
    log = synthetic_log(n=60)
    ax = plots.permanence(log, other=1).axes[0]
    lines = data_lines(ax)
    assert len(lines) == 2
    np.testing.assert_allclose(lines[0].get_ydata(), metrics.perception_distance(log, 1, "original"))
    np.testing.assert_allclose(lines[1].get_ydata(), metrics.perception_distance(log, 1, "vector"))


def test_compare_draws_the_median_over_seeds_and_the_original():
    logs = [synthetic_log(n=n, seed=s) for s, n in ((0, 50), (1, 45), (2, 48))]
    original = synthetic_log(n=40, seed=9)
    ax = plots.compare(logs, original, k=0).axes[0]
    median, orig = data_lines(ax)
    r = np.stack([metrics.radial(d, 0, "true")[:45] for d in logs])  # the 45 steps all runs share
    np.testing.assert_allclose(median.get_ydata(), np.median(r, axis=0))
    np.testing.assert_allclose(orig.get_ydata(), metrics.radial(original, 0, "true"))
    (band,) = ax.collections
    ys = band.get_paths()[0].vertices[:, 1]
    assert ys.min() == pytest.approx(r.min()) and ys.max() == pytest.approx(r.max())


def test_metric_bars_draws_mean_and_sd_over_seeds_and_the_original_runs():
    df = pd.DataFrame({"m": [0.1, 0.1, 0.2, 0.2, 0.5, 0.5], "opm": [1.0, 3.0, 2.0, 2.0, 5.0, 7.0]})
    ref = pd.DataFrame({"m": [0.1, 0.2, 0.5], "opm": [1.5, 2.5, 4.0]})
    ax = plots.metric_bars(df, x="m", metrics=["opm"], reference=ref).axes[0]
    (ours,) = [ln for ln in ax.get_lines() if ln.get_marker() == "o"]
    (crosses,) = [ln for ln in ax.get_lines() if ln.get_marker() == "x"]
    np.testing.assert_allclose(ours.get_ydata(), [2.0, 2.0, 6.0])  # means per m
    (bars,) = ax.collections  # the error bars: mean +- sd (ddof = 1)
    segs = np.array([s[:, 1] for s in bars.get_segments()])
    np.testing.assert_allclose(segs[:, 1] - segs[:, 0], 2 * np.array([np.sqrt(2), 0.0, np.sqrt(2)]))
    np.testing.assert_allclose(crosses.get_ydata(), ref["opm"])
    np.testing.assert_array_equal(crosses.get_xdata(), [0, 1, 2])  # categorical positions
