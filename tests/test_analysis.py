"""Tests of the claim rules of aifpaper.analysis on small hand-built per-seed tables whose verdicts are known,
of Table 5.1's run parsing and layout, and of float keys matched with a tolerance.

The thesis's directions are written out here, independently of the package's claim tables, so that a
comparison flipped in the package makes a test fail."""

import dataclasses

import numpy as np
import pandas as pd
import pytest

import aifpaper as ap
from aifpaper import analysis as A
from aifpaper import reference
from aifpaper.trial import presets

S = A.SeedStats


# -----------------------------------------------------------------------------
# the rule


def test_seed_stats_over_defined_seeds():
    s = S.of([1.0, 2.0, None, 3.0, np.nan])
    assert (s.mean, s.sd, s.n) == (2.0, 1.0, 3)  # sd with ddof = 1
    assert S.of([True, False, False, True]) == S(0.5, pytest.approx(np.std([1, 0, 0, 1], ddof=1)), 4)
    one = S.of([4.0])
    assert one.mean == 4.0 and np.isnan(one.sd) and one.n == 1
    assert S.of([]).n == 0


@pytest.mark.parametrize(
    "larger, smaller, expected",
    [
        ([10, 11, 12], [1, 2, 3], "reproduced"),
        ([1, 2, 3], [10, 11, 12], "not reproduced"),
        ([2, 4, 6], [1, 3, 5], "direction only"),  # 1 apart, spread sqrt(2^2 + 2^2)
        ([1, 3, 5], [2, 4, 6], "not reproduced"),  # opposite, even within the spread
        ([1, 1], [1, 1], "not reproduced"),  # no difference is not the thesis's direction
        ([10], [1, 2, 3], "undecided"),  # one seed: no spread
        ([10, 11], [None, None, 3], "undecided"),
    ],
)
def test_verdict(larger, smaller, expected):
    assert A.verdict(S.of(larger), S.of(smaller)) == expected


@pytest.mark.parametrize(
    "thesis_effect, expected",
    [
        (9.0, "reproduced"),  # ours 9: ratio 1
        (4.5, "reproduced"),  # ratio 2, the band's edge
        (18.0, "reproduced"),  # ratio 0.5, the other edge
        (4.4, "sign only"),  # ratio 2.05: the thesis's sign, not its size
        (18.5, "sign only"),  # ratio 0.49
        (-9.0, "sign only"),  # the thesis's own runs went the other way
        (0.0, "sign only"),  # no size to compare against
        (np.nan, "sign only"),
        (None, "reproduced"),  # a claim without a thesis size: direction and spread alone
    ],
)
def test_verdict_weighs_the_size(thesis_effect, expected):
    ours = S.of([10, 11, 12]), S.of([1, 2, 3])  # effect 9, well beyond the spread
    assert A.verdict(*ours, thesis_effect) == expected
    assert A.verdict(S.of([2, 4, 6]), S.of([1, 3, 5]), thesis_effect) == "direction only"  # size never rescues
    assert A.verdict(S.of([1, 2, 3]), S.of([10, 11, 12]), thesis_effect) == "not reproduced"


def test_spread_rule_is_strict_and_combines_both_sds():
    assert A.verdict(S(2.0, 2.0, 5), S(0.0, 0.0, 5)) == "direction only"  # |d| = spread
    assert A.verdict(S(2.01, 2.0, 5), S(0.0, 0.0, 5)) == "reproduced"
    assert A.verdict(S(5.0, 3.0, 5), S(0.0, 4.0, 5)) == "direction only"  # sqrt(9 + 16) = 5
    assert A.verdict(S(5.1, 3.0, 5), S(0.0, 4.0, 5)) == "reproduced"
    assert A.beyond_spread(S(0.0, 0.0, 2), S(0.1, 0.0, 2))  # either order


def test_combined():
    assert A.combined(["reproduced", "reproduced"]) == "reproduced"
    assert A.combined(["reproduced", "direction only"]) == "direction only"
    assert A.combined(["direction only", "undecided"]) == "undecided"
    assert A.combined(["undecided", "not reproduced", "reproduced"]) == "not reproduced"
    assert A.combined([]) == "undecided"


def test_comparison_effects():
    row = A.comparison("c", "reach_error", "px", ("a", S(5.0, 0.3, 4)), ("b", S(1.0, 0.4, 4)), 8.0)
    assert row["ours_effect"] == 4.0 and row["thesis_effect"] == 8.0 and row["effect_ratio"] == 0.5
    assert row["ours_spread"] == pytest.approx(0.5) and row["verdict"] == "reproduced"
    assert np.isnan(A.comparison("c", "m", "px", ("a", S(1, 0, 2)), ("b", S(0, 0, 2)), 0.0)["effect_ratio"])
    assert np.isnan(A.comparison("c", "m", "px", ("a", S(1, 0, 2)), ("b", S(0, 0, 2)), None)["effect_ratio"])


def test_float_keys_matched_with_a_tolerance():
    assert A.at([0.1429, 1 / 7, 0.2, np.nan], 1 / 7).tolist() == [True, True, False, False]
    assert A.at([1e-4 * (1 + 1e-9), 5e-4, 1e-3], 1e-4).tolist() == [True, False, False]
    assert A.at(pd.Series([0.2 + 1e-12, 0.25]), 0.2).tolist() == [True, False]


# -----------------------------------------------------------------------------
# §5.3, Table 5.1

THESIS_MODES = [  # (metric, scenario, the mode the thesis finds larger), from the §5.3 text
    ("reach_error", "visible", "closest"),  # closest drifts off the target
    ("reach_error", "invisible", "closest"),
    ("reach_stability", "visible", "closest"),  # mean keeps the more stable reach
    ("reach_stability", "invisible", "closest"),
    ("perception_error_other", "invisible", "mean"),  # mean forgets the unseen ball
    ("opm", "invisible", "closest"),  # closest has the higher object permanence
]


def t51_table(n: int = 5, cells: dict | None = None, thesis: dict | None = None) -> pd.DataFrame:
    """A hand-built Table 5.1: every cell 1 ± 0.1 px over n seeds (thesis 1), except `cells`:
    (mode, scenario, metric) -> (mean, sd), and `thesis`: (mode, scenario, metric) -> the thesis's value."""
    rows = []
    for mode, vis in A.TABLE_5_1_RUNS:
        for key in A.TABLE_5_1:
            mean, sd = (cells or {}).get((mode, vis, key), (1.0, 0.1))
            t = (thesis or {}).get((mode, vis, key), 1.0)
            rows.append({"run": f"{mode}, {vis}", "mode": mode, "scenario": vis, "metric": key, "ours_mean": mean,
                         "ours_sd": sd, "n": n, "thesis": t, "original_log": t, "ours_vector_mean": mean,
                         "ours_vector_sd": sd, "n_vector": n, "original_vector": t})  # fmt: skip
    return pd.DataFrame(rows)


def mode_rows(claims: pd.DataFrame, metric: str, vis: str) -> pd.DataFrame:
    rows = claims[claims.metric.str.startswith(metric) & claims.claim.str.endswith(f"({vis})")]
    assert len(rows) == (2 if metric == "perception_error_other" else 1)  # the author's and the vector definition
    return rows


@pytest.mark.parametrize("metric, vis, larger", THESIS_MODES)
def test_claims_modes_both_ways(metric, vis, larger):
    smaller = "mean" if larger == "closest" else "closest"
    cells = {(larger, vis, metric): (3.0, 0.1), (smaller, vis, metric): (1.0, 0.1)}
    sized = {(larger, vis, metric): 4.0, (smaller, vis, metric): 1.5}  # the thesis's effect 2.5: ratio 0.8
    ok = A.claims_modes(t51_table(cells=cells, thesis=sized))
    assert (mode_rows(ok, metric, vis).verdict == "reproduced").all()
    assert mode_rows(ok, metric, vis).ours_effect.tolist() == pytest.approx([2.0] * len(mode_rows(ok, metric, vis)))
    assert mode_rows(ok, metric, vis).effect_ratio.tolist() == pytest.approx([0.8] * len(mode_rows(ok, metric, vis)))
    big = A.claims_modes(t51_table(cells=cells, thesis={(larger, vis, metric): 9.0}))  # thesis's effect 8
    assert (mode_rows(big, metric, vis).verdict == "sign only").all()
    equal = A.claims_modes(t51_table(cells=cells))  # the thesis's cells equal: no size to match
    assert (mode_rows(equal, metric, vis).verdict == "sign only").all()
    bad = A.claims_modes(t51_table(cells={(larger, vis, metric): (1.0, 0.1), (smaller, vis, metric): (3.0, 0.1)}))
    assert (mode_rows(bad, metric, vis).verdict == "not reproduced").all()
    near = A.claims_modes(t51_table(cells={(larger, vis, metric): (1.2, 0.5), (smaller, vis, metric): (1.0, 0.5)}))
    assert (mode_rows(near, metric, vis).verdict == "direction only").all()
    few = A.claims_modes(t51_table(n=1, cells={(larger, vis, metric): (3.0, np.nan)}))
    assert (mode_rows(few, metric, vis).verdict == "undecided").all()


def test_claims_modes_covers_the_thesis_claims_only():
    claims = A.claims_modes(t51_table())
    assert len(claims) == len(THESIS_MODES) + 1  # + the vector definition of the unseen ball's error
    assert (claims.verdict == "not reproduced").all()  # all cells equal: no difference anywhere


def test_claims_modes_missing_run_is_undecided():
    t51 = t51_table()
    claims = A.claims_modes(t51[t51.run != "mean, invisible"])
    assert (mode_rows(claims, "opm", "invisible").verdict == "undecided").all()
    assert mode_rows(claims, "reach_error", "visible").verdict.iloc[0] == "not reproduced"


def original_runs(n_seeds: int = 2) -> dict:
    """The four original Table 5.1 logs dressed as our runs (n_seeds identical copies), under names that
    say nothing about the run (the spec decides)."""
    runs = {}
    for i, name in enumerate(["modes_visible_mean", "modes_invisible_mean", "modes_visible_closest",
                              "modes_invisible_closest"]):  # fmt: skip
        spec = dataclasses.replace(presets[name], name=f"trial_{i}")
        logs = []
        for s in range(n_seeds):
            log = reference.load(spec.reference)
            log.attrs.update(name=spec.name, seed=s, target=0, other=1, status="ok", spec=spec.to_dict())
            logs.append(log)
        runs[f"x_{i}"] = logs
    return runs


def test_table_5_1_run_from_the_spec():
    for name, expected in [("modes_visible_mean", ("mean", "visible")), ("modes_invisible_mean", ("mean", "invisible")),
                           ("modes_visible_closest", ("closest", "visible")),
                           ("modes_invisible_closest", ("closest", "invisible"))]:  # fmt: skip
        spec = presets[name]
        assert A.table_5_1_run(spec.to_dict()) == expected
        assert A.table_5_1_run(dataclasses.replace(spec, name="closest_visible_x").to_dict()) == expected
    with pytest.raises(ValueError, match="exclusive modes"):
        A.table_5_1_run(presets["ratio_20"].to_dict())
    with pytest.raises(ValueError, match="Table 5.1 scenes"):
        A.table_5_1_run(dataclasses.replace(presets["shift_static_visible"], modes=presets["modes_visible_mean"].modes)
                        .to_dict())  # fmt: skip


def test_table_5_1_of_the_original_logs_reproduces_the_thesis():
    t51 = A.table_5_1(original_runs())
    assert len(t51) == 4 * len(A.TABLE_5_1)
    assert set(t51.run) == {f"{m}, {v}" for m, v in A.TABLE_5_1_RUNS}
    assert (t51.n == 2).all() and (t51.ours_sd == 0).all() and (t51.defined == "2/2").all()
    np.testing.assert_allclose(t51.ours_mean, t51.original_log, rtol=1e-3, atol=1e-4)
    r = t51[(t51.run == "closest, visible") & (t51.metric == "reach_error")].iloc[0]
    assert r.thesis == 24.67 and r.unit == "px"
    # the thesis's own numbers reproduce the thesis's claims, with the thesis's effect
    claims = A.claims_modes(t51)
    assert (claims.verdict == "reproduced").all()
    np.testing.assert_allclose(claims.effect_ratio, 1.0, rtol=0.03)
    # ours = the original with no seed spread: each band is the original ± 2 sd of its baseline repeats
    repeats = ap.reference.reference_metrics()["baseline_replicates"]["stats"]
    author = {v: k for k, v in A.AUTHOR.items()}
    sd = t51.metric.map(lambda m: repeats[author[m]]["sd"])
    np.testing.assert_allclose(t51.original_sd, sd)
    np.testing.assert_allclose(t51.band_hi - t51.band_lo, 4 * sd)
    assert t51.in_band.all() and A.in_band_counts(t51) == {"": (32, 32)}


def test_band_combines_both_sds_and_counts_per_condition():
    assert A.band(10.0, 3.0, 4.0) == (0.0, 20.0)  # 2 sqrt(3^2 + 4^2) = 10
    lo, hi = A.band(1.0, 0.1, np.nan)
    assert np.isnan(lo) and np.isnan(hi)  # one seed: no band, so never inside
    t = pd.DataFrame({"condition": ["thesis"] * 3 + ["ideal"] * 2, "in_band": [True, False, True, False, False]})
    assert A.in_band_counts(t) == {"thesis": (2, 3), "ideal": (0, 2)}


def test_table_5_1_thesis_layout():
    t51 = t51_table(cells={("mean", "visible", "reach_error"): (0.115, 0.0068)})
    t51.loc[(t51.run == "mean, visible") & (t51.metric == "reach_error"), "thesis"] = 2.52
    layout = A.table_5_1_thesis_layout(t51)
    assert layout.shape == (8, 5)
    assert list(layout.columns) == ["metric", "mean, visible", "mean, invisible", "closest, visible",
                                    "closest, invisible"]  # fmt: skip
    assert layout.metric.tolist()[:2] == ["Reach error (px)", "Reach time (steps)"]
    assert layout.metric.iloc[-1] == "OPM (1/px)"
    assert layout.loc[0, "mean, visible"] == "0.115 ± 0.0068 (2.52)"
    assert layout.loc[0, "closest, visible"] == "1 ± 0.1 (1)"
    one = A.table_5_1_thesis_layout(t51[t51.run != "closest, invisible"])
    assert one.loc[0, "closest, invisible"] == "n/a (n/a)"


# -----------------------------------------------------------------------------
# Appendix B.1


def ratio_frame(opm: dict, pe: dict, sd: float = 0.01, n: int = 3) -> pd.DataFrame:
    """Per-seed rows at every m (keys slightly off their printed values, as computed keys are): OPM and
    target perception error = the given mean (default 1) +- sd over n seeds."""
    keys = {0.1: 0.1, 0.1429: 1 / 7, 0.2: 1 / 5 + 1e-12, 0.25: 0.25, 0.5: 0.5}
    offsets = np.linspace(-sd, sd, n) * (n > 1) * np.sqrt((n - 1) / np.sum(np.linspace(-1, 1, n) ** 2))
    rows = [{"m": keys[m], "seed": s, "status": "ok", "opm": opm.get(m, 1.0) + offsets[s],
             "perception_error": pe.get(m, 1.0) + offsets[s]} for m in keys for s in range(n)]  # fmt: skip
    return pd.DataFrame(rows)


def _thesis_sized(scale: float = 1.0) -> tuple[dict, dict]:
    """OPM and perception error per m whose differences from m = 0.2 are `scale` times the original runs'."""
    ref = A.mode_ratio_reference().set_index("m")
    best = ref.index[np.isclose(ref.index, 0.2)][0]
    opm = {m: 2.0 - scale * (ref.opm[best] - ref.opm[r]) for m, r in zip(A.RATIOS, ref.index)}
    pe = {m: 0.5 - scale * (ref.perception_error[best] - ref.perception_error[r]) for m, r in zip(A.RATIOS, ref.index)}
    return opm, pe


def test_claims_ratios_best_at_0_2():
    opm_at, pe_at = _thesis_sized()
    c = A.claims_ratios(ratio_frame(opm=opm_at, pe=pe_at))
    assert len(c) == 9
    assert (c.verdict == "reproduced").all()
    assert c.effect_ratio.iloc[:-1].tolist() == pytest.approx([1.0] * 8)
    opm = c[c.metric == "opm"]
    assert (opm.larger == "m = 0.2").all()
    pe = c[c.metric == "perception_error"]
    assert (pe.smaller == "m = 0.2").all()
    # the thesis's effects: its single runs at m = 0.2 against m = 0.1
    assert opm.thesis_effect.iloc[0] == pytest.approx(0.5658 - 0.1753, abs=1e-3)
    assert pe.thesis_effect.iloc[0] == pytest.approx(0.7188 - 0.1037, abs=1e-3)
    assert opm.ours_effect.iloc[0] == pytest.approx(0.5658 - 0.1753, abs=1e-3)
    triple = A.claims_ratios(ratio_frame(*_thesis_sized(3.0)))  # the right sign, three times the size
    assert (triple.verdict.iloc[:-1] == "sign only").all() and triple.verdict.iloc[-1] == "sign only"


def test_claims_ratios_each_direction():
    opm_at, pe_at = _thesis_sized()
    low_opm = A.claims_ratios(ratio_frame(opm={0.2: 0.5}, pe=pe_at))
    assert (low_opm[low_opm.metric == "opm"].verdict == "not reproduced").all()
    assert (low_opm[low_opm.metric == "perception_error"].verdict == "reproduced").all()
    assert low_opm.verdict.iloc[-1] == "not reproduced"
    high_pe = A.claims_ratios(ratio_frame(opm=opm_at, pe={0.2: 2.0}))
    assert (high_pe[high_pe.metric == "perception_error"].verdict == "not reproduced").all()
    assert (high_pe[high_pe.metric == "opm"].verdict == "reproduced").all()


def test_claims_ratios_within_spread_and_missing():
    near = A.claims_ratios(ratio_frame(opm={0.2: 1.01}, pe={0.2: 0.99}, sd=0.1))
    assert (near.verdict == "direction only").all()
    one = A.claims_ratios(ratio_frame(opm={0.2: 2.0}, pe={0.2: 0.5}, n=1))
    assert (one.verdict == "undecided").all()
    df = ratio_frame(opm={0.2: 2.0}, pe={0.2: 0.5})
    gone = A.claims_ratios(df[~A.at(df.m, 0.25)])
    assert gone[gone.smaller == "m = 0.25"].verdict.tolist() == ["undecided"]
    assert gone.verdict.iloc[-1] == "undecided"


# -----------------------------------------------------------------------------
# §5.4, Appendix B.2


def sweep_frame(var: str, values: dict, n: int = 3) -> pd.DataFrame:
    """One-at-a-time sweep rows of `var`: value -> per-seed dicts of metrics (a dict: the same for all seeds;
    a list: one per seed); the other parameters NaN."""
    rows = []
    for v, metrics in values.items():
        for s in range(n):
            m = metrics[s] if isinstance(metrics, list) else metrics
            row = dict.fromkeys(A.SWEEP_PARAMS, np.nan) | {var: v, "seed": s, "status": "ok"}
            rows.append(row | {"reach_error": 1.0, "opm": 1.0, "perception_error_other": 8.0} | m)
    return pd.DataFrame(rows)


FAILS, OK = {"reach_error": 20.0}, {"reach_error": 1.0}


def claim(df: pd.DataFrame, text: str) -> pd.Series:
    c = A.claims_precisions(df)
    return c[c.claim == text].iloc[0]


def test_alpha_near_1_fails_both_ways():
    r = claim(sweep_frame("alpha", {0.5: OK, 1.0: FAILS}), "alpha near 1 makes reach fail")
    assert r.verdict == "reproduced" and r.ours_effect == 1.0 and r.thesis_effect == 1.0 and r.effect_ratio == 1.0
    assert claim(sweep_frame("alpha", {0.5: FAILS, 1.0: OK}), "alpha near 1 makes reach fail").verdict == (
        "not reproduced"
    )
    assert claim(sweep_frame("alpha", {0.5: OK, 1.0: OK}), "alpha near 1 makes reach fail").verdict == (
        "not reproduced"
    )
    some = claim(sweep_frame("alpha", {0.5: OK, 1.0: [FAILS, OK, OK]}), "alpha near 1 makes reach fail")
    assert some.verdict == "direction only" and some.ours_effect == pytest.approx(1 / 3)
    assert claim(sweep_frame("alpha", {0.5: OK, 0.9: FAILS}), "alpha near 1 makes reach fail").verdict == "undecided"


def test_diverged_runs_fail():
    df = sweep_frame("alpha", {0.5: OK, 1.0: OK})
    df.loc[df.alpha == 1.0, "status"] = "diverged"
    assert claim(df, "alpha near 1 makes reach fail").verdict == "reproduced"
    df.loc[df.alpha == 1.0, "reach_error"] = None  # as a diverged run's summary has it
    assert claim(df, "alpha near 1 makes reach fail").verdict == "reproduced"


def test_pi_vis_extremes_both_ways():
    lo, base, hi = 1e-4 * (1 + 1e-9), 6e-3, 1e-1  # computed keys are never exact
    ok = sweep_frame("pi_vis", {lo: FAILS, base: OK, 5e-2: FAILS, hi: FAILS})
    assert claim(ok, "a low pi_vis fails to adapt").verdict == "reproduced"
    r = claim(ok, "a high pi_vis is unstable")
    assert r.verdict == "reproduced" and r.larger_n == 6 and r.thesis_effect == 1.0  # both values pooled
    bad = sweep_frame("pi_vis", {lo: OK, base: FAILS, 5e-2: OK, hi: OK})
    assert claim(bad, "a low pi_vis fails to adapt").verdict == "not reproduced"
    assert claim(bad, "a high pi_vis is unstable").verdict == "not reproduced"


def grid(var: str, opm_per_seed, reach_per_seed) -> dict:
    """A sweep of `var` over 4 grid values: per value, per seed (3) OPM and reach error."""
    values = A.GRIDS[var][:4]
    return {v: [{"opm": opm_per_seed[s][i], "reach_error": reach_per_seed[s][i]} for s in range(3)]
            for i, v in enumerate(values)}  # fmt: skip


@pytest.mark.parametrize("var", ["beta", "k"])
def test_beta_k_permanence_both_ways(var):
    text = f"{var} matters little for accuracy, more for object permanence"
    wide = [[1, 2, 3, 4], [1, 2.2, 3, 4.2], [1.1, 2, 3.1, 4]]  # relative spread ~1.2-1.3
    flat = [[1, 1.01, 1.02, 1.0], [1, 1.0, 1.03, 1.0], [1.01, 1, 1, 1.02]]  # ~0.02-0.03
    r = claim(sweep_frame(var, grid(var, wide, flat)), text)
    assert r.larger_n == 3 and r.ours_effect > 1 and r.ours_effect > r.ours_spread  # beyond the spread
    assert r.verdict == ("reproduced" if 0.5 <= r.ours_effect / r.thesis_effect <= 2 else "sign only")
    assert claim(sweep_frame(var, grid(var, flat, wide)), text).verdict == "not reproduced"
    noisy = [[1, 2, 3, 4], [1, 1.01, 1.0, 1.02], [1, 1, 1, 1.01]]
    assert claim(sweep_frame(var, grid(var, noisy, flat)), text).verdict == "direction only"
    one = sweep_frame(var, grid(var, wide, flat))
    assert claim(one[one.seed == 0], text).verdict == "undecided"


def test_beta_k_leave_out_failing_values():
    text = "beta matters little for accuracy, more for object permanence"
    wide = [[1, 2, 3, 4]] * 3
    flat = [[1, 1.01, 1.02, 40.0]] * 3  # the last value fails in every seed: left out
    r = claim(sweep_frame("beta", grid("beta", wide, flat)), text)
    assert r.smaller_mean == pytest.approx(0.02, abs=1e-3)
    # the thesis's: its own runs without the failed one (beta = 2, reach error 10.8 px)
    ref = A.sweep_reference("beta")
    kept = ref[ref.reach_error <= A.FAIL_PX]
    acc = A.rel_spread(kept.reach_error)
    perm = max(A.rel_spread(kept.opm), A.rel_spread(kept.perception_error_other))
    assert r.thesis_effect == pytest.approx(perm - acc)
    assert len(kept) == len(ref) - 1


def test_claims_precisions_without_data_is_undecided():
    c = A.claims_precisions(sweep_frame("alpha", {0.5: OK, 1.0: FAILS}).iloc[:0])
    assert (c.verdict == "undecided").all() and len(c) == 5


def test_belief_terms_split_the_pull_toward_the_truth():
    T = 10
    log = pd.DataFrame({"true_u_0": np.full(T, 20.0), "true_v_0": np.full(T, 16.0),
                        "est_u_0": np.full(T, 17.0), "est_v_0": np.full(T, 16.0),  # 3 px left of the truth
                        "du_int_0": np.full(T, -0.05), "dv_int_0": np.full(T, 0.3),  # away, and across
                        "du_vis_0": np.full(T, 0.08), "dv_vis_0": np.zeros(T)})  # fmt: skip
    t = A.belief_terms(log, 0)
    assert t["error_px"] == pytest.approx(3.0)
    assert t["intention_px"] == pytest.approx(-0.05) and t["vision_px"] == pytest.approx(0.08)
    assert t["intention_abs_px"] == pytest.approx(np.hypot(0.05, 0.3)) and t["vision_abs_px"] == pytest.approx(0.08)
    log.loc[: T // 2 - 1, "du_vis_0"] = 10.0  # the first half is left out
    assert A.belief_terms(log, 0)["vision_px"] == pytest.approx(0.08)
    table = A.belief_terms_table({"thesis": {"trial": [log, log]}})
    assert table.loc[0, "vision_px"] == pytest.approx(0.08) and list(table[["condition", "trial"]].iloc[0]) == [
        "thesis", "trial"]  # fmt: skip
