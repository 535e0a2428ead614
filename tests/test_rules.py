"""Notebook 08's bottom-up section (aifpaper.analysis.rules): the per-trial distances on hand-built logs, the
table's counts and the words that follow them."""

import numpy as np
import pandas as pd
import pytest

import aifpaper as ap
from aifpaper.analysis import conclusions, rules


def _log(seed, est_other, true_target, est_target, reach_time):
    T = len(est_other)
    log = pd.DataFrame({"true_u_0": true_target[:, 0], "true_v_0": true_target[:, 1],
                        "est_u_0": est_target[:, 0], "est_v_0": est_target[:, 1],
                        "true_u_1": np.zeros(T), "true_v_1": np.zeros(T),
                        "est_u_1": est_other[:, 0], "est_v_1": est_other[:, 1]})  # fmt: skip
    log.attrs.update(target=0, other=1, seed=seed, reach_time=reach_time)
    return log


@pytest.fixture
def fake_reach(monkeypatch):
    monkeypatch.setattr(rules, "summarize_log", lambda log: {"reach_time": log.attrs["reach_time"]})


def test_trial_row_measures_drift_path_and_radii(fake_reach):
    other = np.array([[20.0, 16.0], [23.0, 20.0], [20.0, 16.0], [26.0, 16.0]])  # steps of 5, 5 and 6 px
    target = np.array([[30.0, 16.0], [20.0, 16.0], [17.0, 16.0], [16.0, 19.0]])
    row = rules.trial_row(_log(3, other, target, target + [1.0, 0.0], 42.0))
    assert row["seed"] == 3 and row["reach_time"] == 42.0
    assert row["other_path_px"] == pytest.approx(16.0) and row["other_drift_px"] == pytest.approx(6.0)
    assert row["final_radius_px"] == pytest.approx(3.0)
    assert row["final_believed_radius_px"] == pytest.approx(np.hypot(1.0, 3.0))


def test_table_counts_the_seeds_that_reach_and_says_which_rules_do(fake_reach):
    s = np.full((3, 2), 16.0)  # still at the centre
    far = np.array([[30.0, 16.0]] * 3)
    runs = {"thesis": {"action_attended": [_log(0, s, s, s, 10.0), _log(1, s, s, s, 30.0)],
                       "action_mean": [_log(0, s, far, far, np.nan), _log(1, s, far, far, np.nan)]},
            "ideal": {"action_attended": [_log(0, s, s, s, 5.0), _log(1, s, far, far, np.nan)],
                      "action_mean": [_log(0, s, s, s, 7.0), _log(1, s, s, s, 9.0)]}}  # fmt: skip
    t = rules.table(runs)
    assert t.set_index(["condition", "rule"])["reached"].to_dict() == {
        ("thesis", "attended"): "2/2", ("thesis", "mean"): "0/2", ("ideal", "attended"): "1/2",
        ("ideal", "mean"): "2/2"}  # fmt: skip
    assert rules.reaching(t, "thesis") == ["attended"] and rules.reaching(t, "ideal") == ["attended", "mean"]
    text = conclusions.rules(t)
    assert "**Under `thesis` `attended` reaches the target in every seed.**" in text
    assert "`mean` 14.0 px from the centre" in text and "`attended` 20" in text
    assert "**Under `ideal` `attended` and `mean` reach the target.**" in text


def test_every_rule_has_a_preset_on_the_baseline_scene():
    base = ap.presets["precision_baseline"]
    for rule, name in zip(rules.RULES, rules.PRESETS):
        spec = ap.presets[name]
        assert spec.params.action_rule == rule and spec.scene == base.scene and spec.length == base.length
        assert spec.params == ap.AgentParams(action_rule=rule)
