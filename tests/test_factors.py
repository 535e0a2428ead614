"""Notebook 08's factor analysis: merging the claim verdicts of the conditions."""

import pandas as pd

from aifpaper.analysis import factors


def _claims(*verdicts):
    return pd.DataFrame({"claim": ["a", "b", "c"], "metric": ["m", "m", "m"], "verdict": list(verdicts)})


def test_merge_names_the_factors_that_bring_a_claim_back_and_those_that_lose_it():
    per = {
        "ideal": _claims("not reproduced", "reproduced", "direction only"),
        "ideal+vae": _claims("reproduced", "not reproduced", "direction only"),
        "ideal+focus": _claims("direction only", "reproduced", "direction only"),
        "ideal+async": _claims("reproduced", "reproduced", "not reproduced"),
        "thesis": _claims("reproduced", "direction only", "direction only"),
    }
    m = factors.merge(per).set_index("claim")
    assert m.loc["a", "brought back by"] == "calibrated VAE, asynchronous sensing, all together"
    assert m.loc["a", "lost by"] == ""
    assert m.loc["b", "brought back by"] == "(reproduced in ideal)"
    assert m.loc["b", "lost by"] == "calibrated VAE, all together"
    assert m.loc["c", "brought back by"] == "none" and m.loc["c", "lost by"] == ""
    assert list(m.loc["a", list(per)]) == [per[c]["verdict"][0] for c in per]


def test_counts_per_condition():
    per = {"ideal": _claims("reproduced", "reproduced", "not reproduced"),
           "thesis": _claims("reproduced", "direction only", "not reproduced")}  # fmt: skip
    c = factors.counts(factors.merge(per))
    assert c.loc["reproduced", "ideal"] == 2 and c.loc["reproduced", "thesis"] == 1
    assert c.loc["direction only", "ideal"] == 0 and c.loc["not reproduced", "thesis"] == 1


def test_statistics_table_of_the_original_itself_has_ratio_one():
    """The original's own fit-set logs, renamed as our trials, must give its fit-set vector exactly."""
    import numpy as np

    from aifpaper import calibration, reference
    from aifpaper.analysis import conclusions

    fit, _ = calibration.split(reference.names())
    ours = {}
    for name in fit:
        key = f"pi_vis={name.removeprefix(calibration.PI_SWEEP)}" if name.startswith(calibration.PI_SWEEP) else name
        ours[key] = calibration.load(name)
    table = factors.statistics_table({"copy": ours})
    finite = np.isfinite(table["fit"].astype(float))
    np.testing.assert_allclose(table.loc[finite, "copy ratio"].astype(float), 1.0, rtol=1e-12)
    assert table.loc[finite, "copy"].tolist() == table.loc[finite, "fit"].tolist()
    text = conclusions.statistics(table)
    assert f"ours lie within 0.67-1.5 times the original's for {int(finite.sum())} under `copy`" in text
    assert "from π_vis = 0.02 on; ours from 0.02 on under `copy`" in text


def test_fit_tradeoff_names_each_mechanisms_own_best_point():
    grid = [  # total = mean of the five groups; point 1 has the least total
        {"contrast": 0.5, "width_px": 2.0, "relax_target": 1.0, "relax_other": 3.0, "period2": 3.0,
         "saccade_lag": 3.0, "unattended": 3.0, "loss": 2.6},
        {"contrast": 1.0, "width_px": 4.0, "relax_target": 2.0, "relax_other": 2.0, "period2": 2.0,
         "saccade_lag": 2.0, "unattended": 2.0, "loss": 2.0},
        {"contrast": 1.4, "width_px": 1.5, "relax_target": 3.0, "relax_other": 2.0, "period2": 0.5,
         "saccade_lag": 3.0, "unattended": 3.0, "loss": 2.3},
    ]  # fmt: skip
    t = factors.fit_tradeoff(grid).set_index("group")
    assert (t["total_loss_at_chosen"] == 2.0).all() and (t["group_loss_at_chosen"] == 2.0).all()
    assert (t.loc["relax_target", ["contrast", "width_px", "group_loss", "total_loss"]] == [0.5, 2.0, 1.0, 2.6]).all()
    assert (t.loc["period2", ["contrast", "width_px", "group_loss", "total_loss"]] == [1.4, 1.5, 0.5, 2.3]).all()
    assert t.loc["relax_other", "contrast"] == 1.0  # a tie (2.0 at points 1 and 2) goes to the first
    text = factors._tradeoff(t.reset_index())
    assert "the target's relaxation profile at contrast 0.50 and width 2.0 px" in text
    assert "the period-2 alternation at contrast 1.4 and width 1.5 px" in text
    assert "saccade lag" not in text and "unattended" not in text  # their best is the chosen point
    same = factors.fit_tradeoff([grid[1]])
    assert "no trade-off" in factors._tradeoff(same)
