"""The visual action rules (aifpaper.actions) by brute force, the agent's action under each rule and switch
from Eq. 3.1 / 3.3-3.4 worked out by hand, and the log's diagnostic columns (focus rows, what moved the
belief) against the quantities they report."""

import dataclasses
import math

import numpy as np
import pytest
import torch

import aifpaper as ap
from aifpaper import actions, intentions
from aifpaper.agent import Agent, AgentParams
from aifpaper.vae import decoder_vjp


def _gradients(seed=0, B=5, K=3):
    g = torch.randn(B, K, 2, generator=torch.Generator().manual_seed(seed))
    return g, torch.tensor([0, 1, 2, 1, 0])[:B]


def test_rules_pick_the_gradient_they_name():
    g, j = _gradients()
    size = (g.double() ** 2).sum(2).numpy()
    for b in range(len(g)):
        assert torch.equal(actions.attended(g, j)[b], g[b, j[b]])
        assert torch.equal(actions.largest_error(g, j)[b], g[b, int(size[b].argmax())])
        assert torch.equal(actions.smallest_error(g, j)[b], g[b, int(size[b].argmin())])
    np.testing.assert_allclose(actions.mean(g, j).numpy(), g.double().mean(1).numpy(), rtol=1e-6, atol=1e-7)


def test_ties_go_to_the_lower_object():
    g = torch.tensor([[[3.0, 4.0], [4.0, 3.0], [0.0, 5.0]]])  # |g_i| = 5 for all three
    j = torch.tensor([2])
    assert torch.equal(actions.largest_error(g, j), g[:, 0]) and torch.equal(actions.smallest_error(g, j), g[:, 0])


def test_visual_selects_each_agents_rule_and_the_registry_guards_its_names():
    g, j = _gradients()
    rule = torch.tensor([actions.index(n) for n in ("mean", "attended", "largest_error", "smallest_error", "mean")])
    out = actions.visual(g, j, rule)
    for b, name in enumerate(("mean", "attended", "largest_error", "smallest_error", "mean")):
        assert torch.equal(out[b], actions.RULES[name](g, j)[b])
    assert actions.names() == ["attended", "largest_error", "smallest_error", "mean"]
    with pytest.raises(ValueError, match="registered: attended, largest_error"):
        actions.index("loudest")
    with pytest.raises(ValueError, match="already registered"):
        actions.register("mean", actions.mean)
    with pytest.raises(ValueError, match="outside the registry"):
        actions.visual(g, j, torch.full((5,), 99))
    actions.register("first", lambda g, j: g[:, 0])
    try:
        assert torch.equal(actions.visual(g, j, torch.full((5,), actions.index("first"))), g[:, 0])
        assert AgentParams(action_rule="first").action_rule == "first"
    finally:
        del actions.RULES["first"]


def test_params_validate_the_rule_and_the_switches():
    with pytest.raises(ValueError, match="not registered"):
        AgentParams(action_rule="bottom_up")
    with pytest.raises(ValueError, match="not a bool"):
        AgentParams(intentions=1)
    with pytest.raises(ValueError, match="not a bool"):
        AgentParams(prop_action="no")


def _first_action(vae, focus, params: AgentParams, seed: int = 4):
    """One agent step from a reset at s_p0, stepped at s_p1: (agent.a, the expected a by hand)."""
    torch.manual_seed(seed)
    img = torch.rand(1, 3, 32, 32)
    s_n, s_p0, s_p1 = torch.tensor([[0.0, 1.0]]), torch.tensor([[1.0, -2.0]]), torch.tensor([[1.5, -1.0]])
    agent = Agent(vae, focus, params=params, seeds=[0])
    agent.reset(s_n, s_p0, img)
    K, cam, p = agent.K, agent.cam, params
    mu = agent.mu[0, 0].double()
    z = agent.mu[:, 0, K + 2 :]
    _, JTe = decoder_vjp(vae.decoder, z, img)
    eps_v = (1 - p.alpha) * p.pi_vis * JTe[0].double()
    eps_p = p.alpha * p.pi_prop * (s_p1[0].double() - mu[K : K + 2])
    g = eps_v[: 2 * K].reshape(K, 2)
    j = int(s_n.argmax())
    size = (g**2).sum(1)
    pick = {"attended": g[j], "largest_error": g[int(size.argmax())], "smallest_error": g[int(size.argmin())],
            "mean": g.mean(0)}[p.action_rule]  # fmt: skip
    half = cam.width / 2
    visual = torch.tensor([math.degrees(math.atan2(half * pick[1], cam.f)),
                           math.degrees(math.atan2(-half * pick[0], cam.f))], dtype=torch.float64)  # fmt: skip
    a_dot = p.dt * visual - (p.dt * eps_p if p.prop_action else 0.0)  # Eq. 3.1 with the inverse models 3.3-3.4
    agent.step(s_n, s_p1, img)
    return agent.a[0].double(), (p.dt * a_dot).clamp(-p.a_max, p.a_max)


@pytest.mark.parametrize("rule", ["attended", "largest_error", "smallest_error", "mean"])
@pytest.mark.parametrize("prop_action", [True, False])
def test_the_first_action_follows_the_rule_and_the_switch(tiny_vae, tiny_focus, rule, prop_action):
    p = AgentParams(pi_vis=2.0, noise_var=0.0, action_rule=rule, prop_action=prop_action)
    a, expected = _first_action(tiny_vae, tiny_focus, p)
    assert float(expected.abs().max()) > 1e-4  # a non-trivial action
    torch.testing.assert_close(a, expected, rtol=1e-4, atol=1e-7)


def test_without_intentions_only_vision_moves_the_belief(tiny_vae, tiny_focus):
    torch.manual_seed(5)
    img = torch.rand(2, 3, 32, 32)
    s_n, s_p = torch.tensor([[1.0, 0.0]] * 2), torch.zeros(2, 2)
    params = [AgentParams(noise_var=0.0), AgentParams(noise_var=0.0, intentions=False)]
    agent = Agent(tiny_vae, tiny_focus, params=params, seeds=[0, 0])
    agent.reset(s_n, s_p, img)
    moved = torch.zeros(2)
    for _ in range(5):
        before = agent.mu[:, 0].clone()
        s_p = agent.step(s_n, s_p, img)
        K = agent.K
        change = agent.mu[:, 0, K + 2 : 3 * K + 2] - before[:, K + 2 : 3 * K + 2]
        torch.testing.assert_close(change, agent.du_intention + agent.du_vision, rtol=1e-5, atol=1e-7)
        moved += agent.du_intention.abs().sum(1)
    assert float(moved[0]) > 0 and float(moved[1]) == 0.0  # f = 0: mu' never leaves 0
    assert torch.equal(agent.mu[1, 1], torch.zeros_like(agent.mu[1, 1]))


def test_visual_rows_report_the_row_closest_took():
    g = torch.Generator().manual_seed(3)
    focus = intentions.FocusSets.of([torch.randn(7, 6, generator=g), torch.randn(4, 6, generator=g)])
    z = torch.randn(3, 6, generator=g)
    mode = torch.tensor([intentions.index("closest"), intentions.index("mean"), intentions.index("closest")])
    h, rows = intentions.visual_rows(z, focus, mode)
    assert torch.equal(h, intentions.visual(z, focus, mode))
    for b in (0, 2):
        for i, c in enumerate(focus.sets):
            assert int(rows[b, i]) == int(((c.double() - z[b].double()) ** 2).sum(1).argmin())
            assert torch.equal(h[b, i], c[rows[b, i]])
    assert rows[1].tolist() == [-1, -1]


def test_the_log_reports_focus_rows_and_what_moved_the_belief():
    closest = dataclasses.replace(ap.presets["modes_visible_closest"], length=40, condition="ideal")
    mean = dataclasses.replace(ap.presets["modes_visible_mean"], length=40, condition="ideal")
    c, m = ap.run_trials([closest, mean], progress=False)
    n_rows = [len(f) for f in ap.condition.load("ideal")[1]]
    for k in range(2):
        assert (c[f"focus_row_{k}"] >= 0).all() and (c[f"focus_row_{k}"] < n_rows[k]).all()
        assert (m[f"focus_row_{k}"] == -1).all()
        for axis in "uv":
            est = c[f"est_{axis}_{k}"].to_numpy()
            moved = (c[f"d{axis}_int_{k}"] + c[f"d{axis}_vis_{k}"]).to_numpy()[1:]
            np.testing.assert_allclose(np.diff(est), moved, rtol=0, atol=2e-5)  # px, float32 rounding
    assert c["du_vis_0"].abs().max() > 0 and c["du_int_0"].abs().max() > 0
