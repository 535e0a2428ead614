"""Verdicts that survive the last bit: the perturbed replicate (AgentParams.vjp_scale) and how a verdict that
differs on it is marked (analysis.mark_fragile), counted (factors, the book) and said (conclusions)."""

import dataclasses
import io

import numpy as np
import pandas as pd
import pytest
import torch

import aifpaper as ap
from aifpaper import analysis, book
from aifpaper.agent import Agent, AgentParams
from aifpaper.analysis import conclusions as C
from aifpaper.analysis import factors
from aifpaper.analysis import ratios as R
from aifpaper.analysis import tables as T


def _claims(verdicts, conditions=("thesis", "thesis", "ideal")):
    n = len(verdicts)
    return pd.DataFrame({"condition": list(conditions)[:n], "claim": [f"claim {i}" for i in range(n)],
                         "metric": ["opm"] * n, "unit": ["1/px"] * n, "larger": ["a"] * n, "smaller": ["b"] * n,
                         "ours_effect": [0.5] * n, "thesis_effect": [1.0] * n, "verdict": list(verdicts)})  # fmt: skip


# --- the replicate -----------------------------------------------------------------------------------------


def test_last_bit_is_one_float32_ulp_above_one():
    assert np.float32(analysis.LAST_BIT) == np.nextafter(np.float32(1), np.float32(2))


def _one_step(vae, focus, scale: float, seed: int = 3):
    torch.manual_seed(seed)
    img = torch.rand(1, 3, 32, 32)
    s_n, s_p = torch.tensor([[1.0, 0.0]]), torch.tensor([[2.0, -3.0]])
    p = AgentParams(noise_var=0.0, pi_vis=0.5, vjp_scale=scale)
    agent = Agent(vae, focus, params=p, seeds=[0])
    agent.reset(s_n, s_p, img)
    before = agent.mu.clone()
    agent.step(s_n, s_p, img)
    return agent.mu - before, agent.a.clone()


def test_vjp_scale_scales_the_visual_term_of_the_belief_update(tiny_vae, tiny_focus):
    """mu_dot = mu' + eps_s, eps_v = (1 - alpha) pi_vis vjp_scale J^T e_v (Eq. 3.9-3.10): the first step's
    belief change is affine in vjp_scale, so equal steps of the scale give equal steps of the change, and the
    visual latents' change at scale 0+ is that of the other terms alone."""
    K = tiny_vae.config.n_objects
    d1, _ = _one_step(tiny_vae, tiny_focus, 1.0)
    d2, _ = _one_step(tiny_vae, tiny_focus, 2.0)
    d3, _ = _one_step(tiny_vae, tiny_focus, 3.0)
    vis = slice(K + 2, None)
    assert float((d2 - d1)[:, 0, vis].abs().max()) > 1e-4  # vision moves the belief at all
    torch.testing.assert_close(d3 - d2, d2 - d1, rtol=1e-4, atol=1e-6)
    # needs and proprioception do not see the VJP
    torch.testing.assert_close(d2[:, 0, : K + 2], d1[:, 0, : K + 2], rtol=0, atol=0)


def test_scale_one_is_the_model_and_the_last_bit_moves_a_trial():
    base = dataclasses.replace(ap.presets["focus_moving"], length=60, condition="ideal")
    same, again, moved = ap.run_trials([base, analysis.perturbed(base, 1.0), analysis.perturbed(base)], progress=False)
    pd.testing.assert_frame_equal(same, again, check_exact=True)
    numbers = [c for c in same.columns if c != "mode"]
    differ = (same[numbers].to_numpy() != moved[numbers].to_numpy()).any(axis=1)
    assert differ.any()  # a last bit of every VJP reaches the log
    assert np.abs(same[numbers].to_numpy() - moved[numbers].to_numpy()).max() < 1.0  # but only as rounding does
    assert analysis.perturbed(base).params.vjp_scale == analysis.LAST_BIT and base.params.vjp_scale == 1.0


def test_vjp_scale_is_validated_and_sweepable():
    with pytest.raises(ValueError, match="vjp_scale"):
        AgentParams(vjp_scale=0.0)
    assert "vjp_scale" in ap.sweep.PARAM_FIELDS
    spec = ap.sweep.apply(ap.presets["precision_baseline"], {"vjp_scale": analysis.LAST_BIT}, 0)
    assert spec.params.vjp_scale == analysis.LAST_BIT
    specs = analysis.specs_for("precision_baseline", ap.profiles.get("smoke"), 2, vjp_scale=analysis.LAST_BIT)
    assert [s.params.vjp_scale for s in specs] == [analysis.LAST_BIT] * 2


# --- marking -----------------------------------------------------------------------------------------------


def test_mark_fragile_flags_exactly_the_verdicts_that_differ():
    run = _claims(["reproduced", "direction only", "not reproduced"])
    rep = _claims(["reproduced", "not reproduced", "not reproduced"])
    m = analysis.mark_fragile(run, rep)
    assert m["fragile"].tolist() == [False, True, False]
    assert m["verdict_perturbed"].tolist() == rep["verdict"].tolist()
    assert m["verdict"].tolist() == run["verdict"].tolist()  # the run's own verdict stays
    assert analysis.fragile_rows(m)["claim"].tolist() == ["claim 1"]
    assert analysis.fragile_rows(run).empty  # not checked: nothing is fragile
    assert [analysis.counted(v, f) for v, f in zip(m["verdict"], m["fragile"])] == [
        "reproduced", analysis.FRAGILE, "not reproduced"
    ]  # fmt: skip


def test_mark_fragile_refuses_tables_of_other_claims():
    run = _claims(["reproduced", "direction only"])
    other = run.assign(claim=["claim 1", "claim 0"])
    with pytest.raises(ValueError, match="same claim rows"):
        analysis.mark_fragile(run, other)
    with pytest.raises(ValueError, match="same claim rows"):
        analysis.mark_fragile(run, run.iloc[:1])
    with pytest.raises(ValueError, match="same claim rows"):
        analysis.mark_fragile(run, run.assign(condition=["ideal", "thesis"]))


def test_a_fragile_verdict_brings_back_nothing_and_counts_as_fragile():
    def per_condition(verdicts):
        return pd.DataFrame({"claim": ["a", "b"], "metric": ["m", "m"], "verdict": verdicts})

    run = {"ideal": per_condition(["not reproduced", "reproduced"]),
           "ideal+vae": per_condition(["reproduced", "reproduced"]),
           "ideal+focus": per_condition(["reproduced", "not reproduced"])}  # fmt: skip
    rep = {"ideal": per_condition(["not reproduced", "reproduced"]),
           "ideal+vae": per_condition(["direction only", "reproduced"]),
           "ideal+focus": per_condition(["reproduced", "not reproduced"])}  # fmt: skip
    plain = factors.merge(run).set_index("claim")
    assert plain.loc["a", "brought back by"] == "calibrated VAE, original-statistics focus sets"
    m = factors.merge({c: analysis.mark_fragile(run[c], rep[c]) for c in run}).set_index("claim")
    assert m.loc["a", "brought back by"] == "original-statistics focus sets"  # the fragile one left out
    assert bool(m.loc["a", "ideal+vae fragile"]) and m.loc["a", "ideal+vae perturbed"] == "direction only"
    assert m["fragile"].tolist() == [True, False]
    assert m.loc["b", "lost by"] == "original-statistics focus sets"
    counts = factors.counts(m.reset_index())
    assert counts.loc[analysis.FRAGILE, "ideal+vae"] == 1 and counts.loc["reproduced", "ideal+vae"] == 1
    assert analysis.FRAGILE not in counts.index or counts.loc[analysis.FRAGILE, "ideal"] == 0


# --- what is said ------------------------------------------------------------------------------------------


def test_conclusions_name_every_fragile_verdict():
    m = analysis.mark_fragile(_claims(["reproduced", "direction only", "reproduced"]),
                              _claims(["reproduced", "not reproduced", "direction only"]))  # fmt: skip
    text = C.fragile(m)
    assert text.startswith("* **Fragile verdicts: two of three.**")
    assert '"claim 1" under `thesis` (direction only; not reproduced on the replicate)' in text
    assert '"claim 2" under `ideal` (reproduced; direction only on the replicate)' in text
    assert "claim 0" not in text and "1 + 1e-7" in text
    robust = analysis.mark_fragile(_claims(["reproduced"]), _claims(["reproduced"]))
    assert C.fragile(robust).endswith("none changed.") and "one of one" in C.fragile(robust)
    assert C.fragile(_claims(["reproduced"])) == ""  # not checked: nothing said
    assert T.verdict_at(m, condition="thesis", claim="claim 1") == "direction only (fragile)"
    assert T.verdict_at(m, condition="thesis", claim="claim 0") == "reproduced"


def test_ratio_comparisons_count_a_fragile_one_apart():
    rows = pd.DataFrame({"larger": ["m = 0.2", "m = 0.2", "m = 0.5"], "smaller": ["m = 0.1", "m = 0.25", "m = 0.2"],
                         "metric": ["opm", "opm", "perception_error"],
                         "verdict": ["reproduced", "reproduced", "not reproduced"],
                         "fragile": [False, True, False]})  # fmt: skip
    text = R._comparisons(rows)
    assert "one is beyond the seed spread in the thesis's direction (OPM against m = 0.1)" in text
    assert "one is fragile (another verdict on the perturbed replicate) (OPM against m = 0.25)" in text
    assert "one goes the other way (perception error against m = 0.5)" in text


def test_book_shows_both_verdicts_of_a_fragile_claim_and_counts_it_apart():
    m = analysis.mark_fragile(_claims(["reproduced", "reproduced", "direction only"]),
                              _claims(["reproduced", "direction only", "direction only"]))  # fmt: skip
    table = book.claims_html(m)
    assert "reproduced (fragile: direction only on the replicate)" in table
    assert table.count("v-fragile") == 1 and table.count("v-reproduced") == 1
    assert book._tally(m) == "thesis: 1 reproduced, 1 fragile; ideal: 1 direction only"
    read_back = pd.read_csv(io.StringIO(m.to_csv(index=False)))  # as the book reads the CSV
    assert book._tally(read_back) == book._tally(m)
