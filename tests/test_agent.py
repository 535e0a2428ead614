"""Tests of aifpaper.agent. Expected values come from an independent float64 numpy transcription of
docs/model.md, The agent step (with the thesis literals 16 px and f = 32 / (2 tan(1.3963 / 2))), from closed
forms on a linear decoder, or are written out by hand; never from what the agent returns."""

import dataclasses
import math
from types import SimpleNamespace

import numpy as np
import pytest
import torch
from torch import nn

from aifpaper import actions, intentions
from aifpaper import agent as agent_module
from aifpaper.agent import Agent, AgentParams, Attention, DivergenceError, ModeSchedule
from aifpaper.vae import decoder_vjp

torch.set_num_threads(1)

K, L, H, W = 2, 6, 32, 32
D = K + 2 + L
F_PX = 32 / (2 * math.tan(1.3963 / 2))  # 19.0673 px


class LinearVAE:
    """Test VAE: decoder D(z) = W z + b (so J^T e = W^T e), encoder mean E x."""

    def __init__(self, Wd, bd, E, n_objects=K):
        self.latent_dim = Wd.shape[1]
        self.config = SimpleNamespace(n_objects=n_objects)
        self.decoder = nn.Sequential(nn.Linear(self.latent_dim, 3 * H * W), nn.Unflatten(1, (3, H, W)))
        with torch.no_grad():
            self.decoder[0].weight.copy_(torch.as_tensor(Wd))
            self.decoder[0].bias.copy_(torch.as_tensor(bd))
        self.E = torch.as_tensor(E, dtype=torch.float32)

    def encode(self, images):
        m = images.flatten(1) @ self.E.T
        return m, torch.zeros_like(m)


def make_world(seed=0, w_scale=0.02, n_objects=K, latent=L):
    rng = np.random.default_rng(seed)
    Wd = (w_scale * rng.standard_normal((3 * H * W, latent))).astype(np.float32)
    bd = (0.5 + 0.1 * rng.standard_normal(3 * H * W)).astype(np.float32)
    E = (0.01 * rng.standard_normal((latent, 3 * H * W))).astype(np.float32)
    focus = [(0.3 * rng.standard_normal((7 - i, latent))).astype(np.float32) for i in range(n_objects)]
    return LinearVAE(Wd, bd, E, n_objects), Wd, bd, E, focus


def images(rng, n):
    return rng.random((n, 3, H, W)).astype(np.float32)


# --- the independent float64 reference (docs/model.md, The agent step) -------------------------------------


def deg(x):
    return math.degrees(x)


def ref_reset(s_n, s_p, img, E):
    mu = np.concatenate([s_n, s_p, E.astype(np.float64) @ img.astype(np.float64).ravel()])
    return mu, np.zeros_like(mu), np.zeros(2)


def ref_step(state, s_n, s_p, img, p, mean_mode, j_timer, focus, Wd, bd):
    mu, mu1, a = state
    Wd, bd, img = Wd.astype(np.float64), bd.astype(np.float64), img.astype(np.float64).ravel()
    k_, l_ = len(focus), Wd.shape[1]
    z = mu[k_ + 2 :]
    # 1. predictions
    P = Wd @ z + bd
    JTe = Wd.T @ (img - P)
    # 2. intentions
    h = np.zeros((k_, len(mu)))
    for i in range(k_):
        u, v = 16 * (z[2 * i] + 1), 16 * (z[2 * i + 1] + 1)
        c = focus[i].astype(np.float64)
        h[i, :k_] = mu[:k_]
        h[i, k_ : k_ + 2] = mu[k_ : k_ + 2] + [
            deg(math.atan2(v - 16, F_PX)),
            deg(math.atan2(-(u - 16), F_PX)),
        ]
        h[i, k_ + 2 :] = c.mean(0) if mean_mode else c[np.argmin(np.linalg.norm(c - z, axis=1))]
    # 3. attention
    j = int(np.argmax(mu[:k_])) if j_timer is None else j_timer
    Bj = np.array([1.0] * (k_ + 2) + [p.beta] * l_)
    # 4. sensory errors
    e_n, e_p = s_n - mu[:k_], s_p - mu[k_ : k_ + 2]
    # 5. dynamics errors
    E_i = p.k * (h - mu)
    E_f = mu1 - E_i
    # 6. likelihood
    eps = np.concatenate([p.pi_need * e_n, p.alpha * p.pi_prop * e_p, (1 - p.alpha) * p.pi_vis * JTe])
    # 7. belief derivative
    mu_dot = mu1 + eps
    mu1_dot = -Bj * E_f[j]
    # 8. action derivative
    gu, gv = eps[k_ + 2 + 2 * j], eps[k_ + 3 + 2 * j]
    vis = np.array([deg(math.atan2(16 * gv, F_PX)), deg(math.atan2(-16 * gu, F_PX))])
    a_dot = p.dt * vis - p.dt * p.alpha * p.pi_prop * e_p
    # 9. integration
    mu, mu1 = mu + p.dt * mu_dot, mu1 + p.dt * mu1_dot
    a = np.clip(a + p.dt * a_dot, -p.a_max, p.a_max)
    return (mu, mu1, a), s_p + p.dt * a


REF_CASES = [
    # params, modes, attention, mean mode at steps 1, 2, attended object at steps 1, 2 (None = needs argmax)
    (AgentParams(pi_vis=0.05, noise_var=0.0), ModeSchedule.toggle(5), Attention(), (0, 0), (None, None)),
    (
        AgentParams(alpha=0.3, beta=0.7, pi_vis=0.08, pi_prop=0.9, pi_need=0.2, k=0.2, dt=0.3, noise_var=0.0),
        ModeSchedule.ratio(1),
        Attention.timer(2, first=1),
        (0, 1),
        (1, 0),
    ),
    (
        AgentParams(alpha=0.8, pi_vis=0.5, a_max=0.05, noise_var=0.0),  # a_max small: the clip is active
        ModeSchedule.fixed("mean"),
        Attention.timer(1),
        (1, 1),
        (1, 0),
    ),
    (
        AgentParams(alpha=0.0, k=0.5, noise_var=0.0),
        ModeSchedule.fixed("closest"),
        Attention(),
        (0, 0),
        (None, None),
    ),
]


def test_two_steps_equal_hand_reference_for_a_batch_of_configurations():
    vae, Wd, bd, E, focus = make_world(0)
    rng = np.random.default_rng(1)
    n = len(REF_CASES)
    agent = Agent(
        vae,
        [torch.tensor(c) for c in focus],
        params=[c[0] for c in REF_CASES],
        modes=[c[1] for c in REF_CASES],
        attention=[c[2] for c in REF_CASES],
        seeds=range(n),
    )
    s_n = np.array([[0.9, 0.1], [0.2, 0.7], [0.5, 0.4], [0.3, 0.6]])
    s_p = rng.uniform(-10, 10, (n, 2))
    img = images(rng, n)
    agent.reset(s_n, s_p, img)
    states = [ref_reset(s_n[b], s_p[b], img[b], E) for b in range(n)]
    for t in range(2):
        s_n = np.clip(s_n + rng.normal(0, 0.05, s_n.shape), 0, 1)
        s_p = s_p + rng.normal(0, 1.0, s_p.shape)
        img = images(rng, n)
        cmd = agent.step(torch.tensor(s_n), torch.tensor(s_p), torch.tensor(img)).numpy()
        for b, (p, _, _, means, js) in enumerate(REF_CASES):
            mu_old = states[b][0]
            states[b], cmd_ref = ref_step(states[b], s_n[b], s_p[b], img[b], p, means[t], js[t], focus, Wd, bd)
            mu, mu1, a = states[b]
            np.testing.assert_allclose(agent.mu[b, 0].numpy(), mu, rtol=1e-5, atol=1e-5)
            np.testing.assert_allclose(agent.mu[b, 1].numpy(), mu1, rtol=1e-5, atol=1e-5)
            np.testing.assert_allclose(agent.a[b].numpy(), a, rtol=1e-5, atol=1e-5)
            np.testing.assert_allclose(cmd[b], cmd_ref, rtol=1e-5, atol=1e-5)
            pred_ref = (Wd.astype(np.float64) @ mu_old[4:] + bd).reshape(3, H, W)
            np.testing.assert_allclose(agent.pred[b].numpy(), pred_ref, rtol=1e-5, atol=1e-5)
            assert agent.mode_names()[b] == ("mean" if means[t] else "closest")
            assert int(agent.attended[b]) == (int(np.argmax(mu_old[:2])) if js[t] is None else js[t])
    assert float(agent.a[2].abs().max()) == pytest.approx(0.05)  # the clip was active in case 2


def test_three_objects_follow_the_same_reference():
    vae, Wd, bd, E, focus = make_world(9, n_objects=3, latent=9)  # D = 3 + 2 + 9
    rng = np.random.default_rng(10)
    p = AgentParams(pi_vis=0.05, noise_var=0.0)
    agent = Agent(vae, focus, params=p, modes=ModeSchedule.ratio(2), attention=Attention.timer(2, first=2))
    s_n, s_p = np.array([[0.1, 0.2, 0.9]]), np.array([[3.0, -4.0]])
    img = images(rng, 1)
    agent.reset(s_n, s_p, img)
    assert agent.mu.shape == (1, 2, 14) and agent.K == 3
    state = ref_reset(s_n[0], s_p[0], img[0], E)
    for mean_mode, j in [(0, 2), (0, 0), (1, 0), (0, 1)]:  # ratio 2: mean at step 3; timer: 2, 0, 0, 1
        img = images(rng, 1)
        cmd = agent.step(s_n, s_p, img)
        state, cmd_ref = ref_step(state, s_n[0], s_p[0], img[0], p, mean_mode, j, focus, Wd, bd)
        np.testing.assert_allclose(agent.mu[0].numpy(), np.stack(state[:2]), rtol=1e-5, atol=1e-5)
        np.testing.assert_allclose(cmd[0].numpy(), cmd_ref, rtol=1e-5, atol=1e-5)
        assert int(agent.attended[0]) == j and agent.mode_names()[0] == ("mean" if mean_mode else "closest")
        s_p = cmd.numpy()
    assert agent.h.shape == (1, 3, 14) and agent.believed_pixels().shape == (1, 3, 2)
    assert agent.attended.dtype == torch.long and agent.mode.dtype == torch.long
    u_v = 16 * (state[0][5:11].reshape(3, 2) + 1)
    np.testing.assert_allclose(agent.believed_pixels()[0].numpy(), u_v, rtol=1e-5, atol=1e-4)


def run(agent, inputs):
    """Reset on inputs[0] and step through the rest; returns (mu, a, command) stacked over steps."""
    agent.reset(*inputs[0])
    out = []
    for s_n, s_p, img in inputs[1:]:
        cmd = agent.step(s_n, s_p, img)
        out.append((agent.mu.clone(), agent.a.clone(), cmd.clone()))
    return [torch.stack(x) for x in zip(*out)]


def make_inputs(n, steps, seed):
    rng = np.random.default_rng(seed)
    s_n = torch.tensor(rng.random((n, K)), dtype=torch.float32)
    seq = []
    for _ in range(steps + 1):
        s_p = torch.tensor(rng.uniform(-20, 20, (n, 2)), dtype=torch.float32)
        seq.append((s_n, s_p, torch.tensor(images(rng, n))))
    return seq


BATCH = [
    (AgentParams(), ModeSchedule.toggle(5), Attention(), 11),
    (AgentParams(alpha=0.2, beta=0.05, pi_vis=0.05, noise_var=1e-2), ModeSchedule.ratio(3), Attention(), 5),
    (AgentParams(k=0.3, dt=0.2, a_max=0.5), ModeSchedule.fixed("mean"), Attention.timer(4, first=1), 7),
    (
        AgentParams(pi_vis=0.02, pi_prop=2.0, noise_var=0.1),
        ModeSchedule.fixed("closest"),
        Attention.timer(3),
        5,
    ),
    (AgentParams(alpha=1.0, pi_need=1.5), ModeSchedule.toggle(2), Attention(), 123),
]


class RowWise(nn.Module):
    """A decoder run one row at a time: its rows have the bits they have alone, as the module docstring asks of
    a decoder that is not a VAE's (an nn.Linear on several rows reduces otherwise than on one)."""

    def __init__(self, inner: nn.Module):
        super().__init__()
        self.inner = inner

    def forward(self, z):
        return torch.cat([self.inner(z[i : i + 1]) for i in range(len(z))])


@pytest.mark.parametrize("model", ["vae", "row-wise linear"])
def test_a_batch_equals_the_agents_run_one_at_a_time(model, tiny_vae, tiny_focus):
    if model == "vae":  # the package's VAE: probed chunks or the fused kernel
        vae, focus = tiny_vae, tiny_focus
    else:  # any other model: chunks of ROW_CHUNK rows
        vae, *_, focus = make_world(2)
        vae.decoder = RowWise(vae.decoder)
    n, steps = len(BATCH), 12
    seq = make_inputs(n, steps, seed=3)
    p, m, att, seeds = zip(*BATCH)
    batch = run(Agent(vae, focus, params=p, modes=m, attention=att, seeds=seeds), seq)
    for b in range(n):
        single = Agent(vae, focus, params=p[b], modes=m[b], attention=att[b], seeds=[seeds[b]])
        alone = run(single, [tuple(x[b : b + 1] for x in inp) for inp in seq])
        for name, got, want in zip(("mu", "a", "command"), batch, alone):
            assert torch.equal(got[:, b], want[:, 0]), f"agent {b}: {name} differs from its run alone"


PROP_ONLY = AgentParams(alpha=0.5, pi_prop=0.5, pi_vis=0.0, dt=0.5, noise_var=0.0, intentions=False)
"""Vision (pi_vis = 0), intentions and action noise off: only the proprioceptive terms move a and mu."""


def test_proprioceptive_action_term_by_hand():
    vae, *_, focus = make_world(0)
    off = dataclasses.replace(PROP_ONLY, prop_action=False)
    img = torch.tensor(images(np.random.default_rng(1), 2))
    for params in ([PROP_ONLY], [PROP_ONLY, off]):  # alone, and beside an agent without the term
        n = len(params)
        agent = Agent(vae, focus, params=params, seeds=list(range(n)))
        agent.reset(torch.tensor([[1.0, 0.0]] * n), torch.tensor([[10.0, -20.0]] * n), img[:n])  # mu_p = s_p
        s_p = torch.tensor([[14.0, -28.0]] * n)
        # step 1: e_p = s_p - mu_p = (4, -8); eps_p = alpha pi_prop e_p = 0.25 e_p = (1, -2);
        # a_dot = -dt eps_p = (-0.5, 1); a = 0 + dt a_dot = (-0.25, 0.5); command = s_p + dt a = (13.875, -27.75);
        # mu_p = (10, -20) + dt eps_p = (10.5, -21) (mu' stays 0 without intentions)
        cmd = agent.step(torch.tensor([[1.0, 0.0]] * n), s_p, img[:n])
        # step 2, same s_p: e_p = (3.5, -7); eps_p = (0.875, -1.75); a_dot = (-0.4375, 0.875);
        # a = (-0.25, 0.5) + 0.5 a_dot = (-0.46875, 0.9375); mu_p = (10.5, -21) + 0.5 eps_p = (10.9375, -21.875)
        a1, mu1 = agent.a.clone(), agent.mu[:, 0, K : K + 2].clone()
        cmd2 = agent.step(torch.tensor([[1.0, 0.0]] * n), s_p, img[:n])
        # short binary fractions: float32 holds every one exactly
        assert a1[0].tolist() == [-0.25, 0.5] and cmd[0].tolist() == [13.875, -27.75]
        assert mu1[0].tolist() == [10.5, -21.0]
        assert agent.a[0].tolist() == [-0.46875, 0.9375] and cmd2[0].tolist() == [13.765625, -27.53125]
        assert agent.mu[0, 0, K : K + 2].tolist() == [10.9375, -21.875]
        if n == 2:  # prop_action=False: no action, the command is the sensed orientation; the belief moves alike
            assert a1[1].tolist() == [0.0, 0.0] and agent.a[1].tolist() == [0.0, 0.0] and cmd2[1].tolist() == [14, -28]
            assert agent.mu[1, 0, K : K + 2].tolist() == [10.9375, -21.875]


def test_proprioceptive_action_term_is_minus_the_gradient_of_its_free_energy():
    """a_dot = -dF_p/da, F_p = alpha pi_prop ||s_p(a) - mu_p||^2 / 2 with the command model s_p(a) = s_p + dt a
    (the inverse model ds_p/da = dt); its gradient at a = 0 by central differences."""
    vae, *_, focus = make_world(0)
    p = dataclasses.replace(PROP_ONLY, alpha=0.3, pi_prop=0.7, dt=0.4)
    rng = np.random.default_rng(2)
    mu_p, s_p = rng.uniform(-20, 20, 2), rng.uniform(-20, 20, 2)
    mu_p, s_p = (np.float32(x).astype(np.float64) for x in (mu_p, s_p))  # the values the agent sees
    agent = Agent(vae, focus, params=p, seeds=[0])
    img = torch.tensor(images(rng, 1))
    agent.reset(torch.tensor([[1.0, 0.0]]), torch.tensor(mu_p[None], dtype=torch.float32), img)
    agent.step(torch.tensor([[1.0, 0.0]]), torch.tensor(s_p[None], dtype=torch.float32), img)

    def energy(a):
        return 0.5 * p.alpha * p.pi_prop * np.sum((s_p + p.dt * a - mu_p) ** 2)

    h = 1e-3
    grad = np.array([(energy(h * e) - energy(-h * e)) / (2 * h) for e in np.eye(2)])
    a_dot = agent.a[0].double().numpy() / p.dt  # a = 0 + dt a_dot
    np.testing.assert_allclose(a_dot, -grad, rtol=1e-5)


def test_decoder_vjp_equals_finite_differences_of_the_squared_error():
    torch.manual_seed(0)
    dec = nn.Sequential(nn.Linear(L, 16), nn.Tanh(), nn.Linear(16, 3 * 8 * 8), nn.Unflatten(1, (3, 8, 8)))
    dec = dec.double()
    z = torch.randn(3, L, dtype=torch.float64)
    img = torch.rand(3, 3, 8, 8, dtype=torch.float64)
    pred, g = decoder_vjp(dec, z, img)
    torch.testing.assert_close(pred, dec(z).detach())

    def energy(zb, b):
        with torch.no_grad():
            return 0.5 * float(((img[b] - dec(zb[None])[0]) ** 2).sum())

    eps = 1e-6
    fd = torch.zeros_like(z)
    for b in range(3):
        for i in range(L):
            dz = torch.zeros(L, dtype=torch.float64)
            dz[i] = eps
            fd[b, i] = (energy(z[b] + dz, b) - energy(z[b] - dz, b)) / (2 * eps)
    # d/dz 0.5 ||s - D(z)||^2 = -J^T (s - D(z)), so the VJP is minus the gradient of the energy
    torch.testing.assert_close(g, -fd, rtol=1e-6, atol=1e-8)


def test_visual_belief_converges_to_the_true_latent_with_a_perfect_decoder():
    vae, Wd, bd, *_ = make_world(4, w_scale=0.01)
    focus = [torch.zeros(3, L), torch.zeros(3, L)]
    z_true = torch.tensor([0.3, -0.2, -0.5, 0.4, 0.1, -0.1])
    with torch.no_grad():
        img = vae.decoder(z_true[None])
    # W^T W ~ 3072 * 1e-4 I, so dt (1 - alpha) pi_vis W^T W ~ 0.25: a contraction of ~0.75 per step
    p = AgentParams(alpha=0.0, beta=1e-9, k=1e-9, pi_vis=2.0, noise_var=0.0)
    agent = Agent(vae, focus, params=p, seeds=[0])
    s_n, s_p = torch.tensor([[1.0, 0.0]]), torch.zeros(1, 2)
    agent.reset(s_n, s_p, img)
    z0 = agent.mu[0, 0, K + 2 :].clone()
    assert float((z0 - z_true).abs().max()) > 0.1
    for _ in range(150):
        agent.step(s_n, s_p, img)
    torch.testing.assert_close(agent.mu[0, 0, K + 2 :], z_true, rtol=0, atol=1e-4)
    u_v = 16 * (z_true[:4] + 1)
    torch.testing.assert_close(agent.believed_pixels()[0], u_v.reshape(2, 2), rtol=0, atol=2e-3)


def test_same_seed_same_trajectory_different_seed_differs_and_noise_has_the_set_variance():
    vae, *_, focus = make_world(5)
    seq = [tuple(x[:1].expand(3, *x.shape[1:]) for x in inp) for inp in make_inputs(1, 300, seed=6)]
    p = AgentParams(noise_var=1e-2)
    first = run(Agent(vae, focus, params=p, seeds=[7, 7, 8]), seq)
    again = run(Agent(vae, focus, params=p, seeds=[7, 7, 8]), seq)
    for x, y in zip(first, again):
        assert torch.equal(x, y)
    mu, a, cmd = first
    for x in first:  # same inputs: agents 0 and 1 (seed 7) agree exactly
        torch.testing.assert_close(x[:, 0], x[:, 1], rtol=0, atol=0)
    # open loop, so seed 8 changes only the command: the noise never enters the belief or a
    assert not torch.allclose(cmd[:, 0], cmd[:, 2])
    torch.testing.assert_close(mu[:, 0], mu[:, 2], rtol=0, atol=0)
    torch.testing.assert_close(a[:, 0], a[:, 2], rtol=0, atol=0)
    s_p = torch.stack([inp[1] for inp in seq[1:]])
    noise = (cmd - s_p) / p.dt - a  # command = s_p + dt (a + noise), the agent's own a is noise-free
    assert float(noise[:, 2].var()) == pytest.approx(1e-2, rel=0.15)
    assert float(noise[:, 2].mean().abs()) < 0.02


def test_different_seeds_give_different_closed_loop_trajectories():
    vae, *_, focus = make_world(5)
    rng = np.random.default_rng(8)
    img = torch.tensor(images(rng, 1)).expand(2, 3, H, W)
    s_n, s_p = torch.tensor([[1.0, 0.0]] * 2), torch.zeros(2, 2)
    agent = Agent(vae, focus, params=AgentParams(noise_var=1e-2), seeds=[7, 8])
    agent.reset(s_n, s_p, img)
    for _ in range(20):
        s_p = agent.step(s_n, s_p, img)  # the camera does exactly what it is told
    assert not torch.allclose(agent.mu[0], agent.mu[1])
    assert not torch.allclose(agent.a[0], agent.a[1])


# --- schedules -------------------------------------------------------------------------------------------


def means(schedule, last=20):
    return [s for s in range(1, last + 1) if schedule.mode_at(s) == "mean"]


def test_mode_schedules():
    assert means(ModeSchedule.fixed("closest")) == []
    assert means(ModeSchedule.fixed("mean")) == list(range(1, 21))
    assert means(ModeSchedule.ratio(5), 30) == [6, 11, 16, 21, 26]
    assert means(ModeSchedule.ratio(2), 10) == [3, 5, 7, 9]
    assert means(ModeSchedule.toggle(5), 30) == [6, 7, 8, 9, 10, 16, 17, 18, 19, 20, 26, 27, 28, 29, 30]
    assert means(ModeSchedule(), 12) == [6, 7, 8, 9, 10]  # default: the committed toggle-5
    closest, mean = intentions.index("closest"), intentions.index("mean")
    idx = ModeSchedule.toggle(5).index(torch.arange(1, 13))
    assert idx.dtype == torch.long and idx.tolist() == [closest] * 5 + [mean] * 5 + [closest] * 2
    assert ModeSchedule.ratio(5).index([5, 6, 7]).tolist() == [closest, mean, closest]
    # the pair reversed: mean by default, closest every fifth step
    assert ModeSchedule(kind="ratio", n=5, pair=("mean", "closest")).index([5, 6, 7]).tolist() == [mean, closest, mean]


def test_schedule_labels():
    assert [ModeSchedule.fixed("mean").label, ModeSchedule.ratio(7).label, ModeSchedule.toggle(5).label] == [
        "fixed-mean", "ratio-7", "toggle-5"]  # fmt: skip
    assert ModeSchedule(kind="toggle", block=3, pair=("mean", "closest")).label == "toggle-3-mean/closest"


def test_agent_uses_the_scheduled_mode_at_each_step():
    vae, *_, focus = make_world(0)
    seq = make_inputs(3, 12, seed=1)
    modes = [ModeSchedule.toggle(5), ModeSchedule.ratio(5), ModeSchedule.fixed("mean")]
    agent = Agent(vae, focus, modes=modes, seeds=[0, 1, 2])
    agent.reset(*seq[0])
    used = []
    for inp in seq[1:]:
        agent.step(*inp)
        used.append([m == "mean" for m in agent.mode_names()])
    used = np.array(used)  # (step, agent)
    assert np.flatnonzero(used[:, 0]).tolist() == [5, 6, 7, 8, 9]  # steps 6-10
    assert np.flatnonzero(used[:, 1]).tolist() == [5, 10]  # steps 6, 11
    assert used[:, 2].all()
    # in mean mode the visual intention is the focus-set mean (Eq. 3.14)
    torch.testing.assert_close(agent.h[2, :, K + 2 :], torch.stack([torch.tensor(c).mean(0) for c in focus]))


def test_attention_timer_shifts_at_step_equal_to_period():
    vae, *_, focus = make_world(0)
    seq = make_inputs(3, 10, seed=2)
    att = [Attention.timer(4), Attention.timer(3, first=1), Attention.needs()]
    agent = Agent(vae, focus, attention=att, seeds=[0, 1, 2])
    needs = torch.tensor([[0.2, 0.9]] * 3)  # the needs favour object 1 throughout
    agent.reset(needs, *seq[0][1:])
    got = []
    for _, s_p, img in seq[1:]:
        agent.step(needs, s_p, img)
        got.append(agent.attended.tolist())
    got = np.array(got)
    assert got[:, 0].tolist() == [0, 0, 0, 1, 1, 1, 1, 0, 0, 0]  # switches at steps 4 and 8
    assert got[:, 1].tolist() == [1, 1, 0, 0, 0, 1, 1, 1, 0, 0]  # steps 3, 6, 9
    assert got[:, 2].tolist() == [1] * 10  # argmax of the needs belief
    assert Attention.timer(100).timer_index(99, 2) == 0 and Attention.timer(100).timer_index(100, 2) == 1
    assert Attention.timer(2, first=2).timer_index(1, 3) == 2 and Attention.timer(2, first=2).timer_index(2, 3) == 0


def test_needs_attention_follows_the_belief_not_the_sensor():
    vae, *_, focus = make_world(0)
    seq = make_inputs(1, 8, seed=3)
    agent = Agent(vae, focus, params=AgentParams(pi_need=0.5, dt=0.4), seeds=[0])
    agent.reset(torch.tensor([[1.0, 0.0]]), *seq[0][1:])
    got = []
    for _, s_p, img in seq[1:]:
        agent.step(torch.tensor([[0.0, 1.0]]), s_p, img)
        got.append(int(agent.attended[0]))
    # the needs belief closes 20 % of its error per step: mu_0 = 0.8^t, mu_1 = 1 - 0.8^t, they cross after
    # t = 3.1 steps, so steps 1-4 (beliefs from t = 0..3) still attend object 0
    assert got == [0, 0, 0, 0, 1, 1, 1, 1]


# --- divergence (decision 12) ----------------------------------------------------------------------------


class NaNRows(nn.Module):
    """Wraps a decoder; from its `start`-th call on, the output rows in `rows` are NaN."""

    def __init__(self, inner, rows, start):
        super().__init__()
        self.inner, self.rows, self.start, self.calls = inner, rows, start, 0

    def forward(self, z):
        out = self.inner(z)
        self.calls += 1
        if self.calls >= self.start:
            bad = torch.zeros(len(z), dtype=torch.bool)
            bad[self.rows] = True
            out = torch.where(bad[:, None, None, None], torch.full_like(out, math.nan), out)
        return out


def test_a_nan_prediction_flags_only_its_agents_and_names_step_and_quantity():
    vae, *_, focus = make_world(0)
    seq = make_inputs(3, 6, seed=4)
    clean = run(Agent(vae, focus, seeds=[0, 1, 2]), seq)
    vae.decoder = NaNRows(vae.decoder, rows=[0, 2], start=3)
    agent = Agent(vae, focus, seeds=[0, 1, 2])
    agent.reset(*seq[0])
    for t, inp in enumerate(seq[1:], start=1):
        agent.step(*inp)
        assert agent.diverged.tolist() == ([True, False, True] if t >= 3 else [False] * 3)
        if t < 3:
            agent.raise_if_diverged()  # nothing to raise yet
    assert agent.divergence_report() == [
        {"agent": 0, "step": 3, "quantity": "prediction"},
        {"agent": 2, "step": 3, "quantity": "prediction"},
    ]
    torch.testing.assert_close(agent.mu[1], clean[0][-1, 1], rtol=0, atol=0)  # agent 1 is untouched
    with pytest.raises(DivergenceError) as err:
        agent.raise_if_diverged()
    msg = str(err.value)
    assert "agent 0 diverged at step 3: non-finite prediction" in msg and "agent 2" in msg
    assert "agent 1" not in msg and "AgentParams(alpha=0.5" in msg
    assert isinstance(err.value, FloatingPointError)


def test_a_huge_visual_precision_blows_up_the_belief_of_that_agent_only():
    vae, *_, focus = make_world(0)
    seq = make_inputs(2, 40, seed=5)
    params = [AgentParams(), AgentParams(alpha=0.0, pi_vis=1e7)]
    agent = Agent(vae, focus, params=params, seeds=[0, 1])
    agent.reset(*seq[0])
    for inp in seq[1:]:
        agent.step(*inp)
    assert agent.diverged.tolist() == [False, True]
    (rep,) = agent.divergence_report()
    assert rep["agent"] == 1 and rep["quantity"] == "mu" and 1 < rep["step"] < 40
    assert torch.isfinite(agent.mu[0]).all() and torch.isfinite(agent.a[0]).all()
    with pytest.raises(DivergenceError, match=rf"step {rep['step']}: non-finite mu .*pi_vis=10000000.0"):
        agent.raise_if_diverged()


# --- validation ------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "field, value, text",
    [
        ("alpha", 1.5, r"alpha = 1.5 is outside the valid range \[0.0, 1.0\]"),
        ("alpha", math.nan, "alpha = nan"),
        ("beta", 0.0, r"beta = 0.0 is outside the valid range \(0.0, inf\)"),
        ("pi_vis", -1e-3, "pi_vis"),
        ("pi_prop", math.inf, "pi_prop = inf"),
        ("pi_need", -1.0, "pi_need"),
        ("k", 0.0, "k = 0.0"),
        ("dt", -0.4, "dt"),
        ("a_max", 0.0, "a_max"),
        ("noise_var", -1.0, "noise_var"),
        ("n_orders", 3, "only 2"),
    ],
)
def test_agent_params_validation(field, value, text):
    with pytest.raises(ValueError, match=text):
        AgentParams(**{field: value})


def test_schedule_validation():
    with pytest.raises(ValueError, match="kind"):
        ModeSchedule(kind="sometimes")
    with pytest.raises(ValueError) as err:
        ModeSchedule.fixed("nearest")
    assert str(err.value) == "ModeSchedule.mode = 'nearest' is not one of the intention modes ['closest', 'mean']"
    with pytest.raises(ValueError) as err:
        ModeSchedule(kind="ratio", pair=("closest", "median"))
    assert str(err.value) == "ModeSchedule.pair[1] = 'median' is not one of the intention modes ['closest', 'mean']"
    with pytest.raises(ValueError, match=r"n = 0"):
        ModeSchedule.ratio(0)
    with pytest.raises(ValueError, match=r"block = 2.5"):
        ModeSchedule.toggle(2.5)
    with pytest.raises(ValueError, match="1-based"):
        ModeSchedule().index(0)
    with pytest.raises(ValueError, match="kind"):
        Attention(kind="random")
    with pytest.raises(ValueError, match="period = 0"):
        Attention.timer(0)
    with pytest.raises(ValueError, match="first = -1"):
        Attention.timer(5, first=-1)


def test_constructor_validation():
    vae, *_, focus = make_world(0)
    with pytest.raises(ValueError, match="got 1 focus sets for K = 2"):
        Agent(vae, focus[:1])
    with pytest.raises(ValueError, match=r"focus\[1\] has shape \(6, 4\)"):
        Agent(vae, [focus[0], focus[1][:, :4]])
    with pytest.raises(ValueError, match="params: got 2 entries for 3 agents"):
        Agent(vae, focus, params=[AgentParams()] * 2, seeds=[0, 1, 2])
    with pytest.raises(ValueError, match="modes: got 1 entries for 2 agents"):
        Agent(vae, focus, modes=[ModeSchedule()], seeds=[0, 1])
    with pytest.raises(ValueError, match=r"attention\[0\].first = 2"):
        Agent(vae, focus, attention=Attention.timer(5, first=2))


def test_input_validation():
    vae, *_, focus = make_world(0)
    agent = Agent(vae, focus, seeds=[0, 1])
    s_n, s_p, img = make_inputs(2, 0, seed=0)[0]
    with pytest.raises(RuntimeError, match="before Agent.reset"):
        agent.step(s_n, s_p, img)
    with pytest.raises(ValueError, match=r"image has shape \(2, 3, 16, 16\): expected .* \(2, 3, 32, 32\)"):
        agent.reset(s_n, s_p, img[:, :, :16, :16])
    agent.reset(s_n, s_p, img)
    bad = [
        ((s_n, s_p, img[:1]), r"image has shape \(1, 3, 32, 32\)"),
        ((s_n, s_p, img[:, :1]), r"image has shape \(2, 1, 32, 32\)"),
        ((s_n, s_p, (img * 255).to(torch.uint8)), "image has dtype torch.uint8: expected a floating dtype"),
        ((s_n[:, :1], s_p, img), r"needs s_n has shape \(2, 1\): expected \(B, K\) = \(2, 2\)"),
        ((torch.tensor([[0.5, math.nan], [1, 0]]), s_p, img), "needs s_n contains NaN"),
        ((s_n, s_p[:, :1], img), r"proprioception s_p has shape \(2, 1\): expected \(B, 2\)"),
        ((s_n, s_p[0], img), r"proprioception s_p has shape \(2,\)"),
        ((s_n, s_p * math.inf, img), "proprioception s_p contains NaN or inf"),
    ]
    for args, text in bad:
        with pytest.raises(ValueError, match=text):
            agent.step(*args)
    agent.step(s_n.double(), s_p.double(), img.double())  # other float dtypes are fine
    assert agent.mu.dtype == torch.float32 and agent.step_no == 2


def test_reset_encodes_each_distinct_image_once_and_alone(tiny_vae, monkeypatch):
    from aifpaper import agent as A

    g = torch.Generator().manual_seed(2)
    a, b, c = (torch.rand(1, 3, 32, 32, generator=g) for _ in range(3))
    images = torch.cat([a, b, a, a, c])
    alone = torch.cat([tiny_vae.encode(x)[0] for x in images.split(1)])
    calls = []
    real = tiny_vae.encode
    monkeypatch.setattr(tiny_vae, "encode", lambda x: calls.append(len(x)) or real(x))
    z = A._encode_each(tiny_vae, images)
    assert calls == [1, 1, 1]  # a, b and c, one image per call
    assert torch.equal(z, alone)  # the bits of each image encoded alone


# --- agent.c: the step after the decoder, compiled ------------------------------------------------------------
OUTPUTS = ("mu", "a", "command", "pred", "h", "attended", "mode", "focus_row", "du_intention", "du_vision",
           "diverged", "_div_step", "_div_what")  # fmt: skip
"""Everything a step leaves on the agent (private names: the divergence record)."""

compiled = pytest.mark.skipif(agent_module.compiled_unavailable() is not None,
                              reason=f"no agent.c: {agent_module.compiled_unavailable()}")  # fmt: skip


def bits(t: torch.Tensor) -> torch.Tensor:
    """A tensor's bits: floats as integers of their width, so that -0 and +0 differ, with every NaN as one
    (a new NaN's sign depends on the order of an operation's operands, which no log or figure shows)."""
    if t.dtype != torch.float32:
        return t
    return torch.where(torch.isnan(t), math.nan, t).view(torch.int32)


def varied(n: int, seed: int) -> tuple[list, list, list, list]:
    """n agents' params, modes, attention and seeds drawn to cover every branch of the step: each action rule,
    both modes and their schedules, timer and needs attention, intentions and the proprioceptive action term
    on and off, a perturbed VJP, a clamp that binds."""
    rng = np.random.default_rng(seed)
    rules = ["attended", "largest_error", "smallest_error", "mean"]
    schedules = [ModeSchedule(), ModeSchedule.fixed("mean"), ModeSchedule.ratio(2), ModeSchedule.toggle(3)]
    p, m, att = [], [], []
    for b in range(n):
        p.append(AgentParams(alpha=float(rng.uniform(0, 1)), beta=float(rng.uniform(0, 2)),
                             pi_vis=float(10 ** rng.uniform(-2, 0.5)), pi_prop=float(rng.uniform(0.1, 2)),
                             pi_need=float(rng.uniform(0.1, 2)), k=float(rng.uniform(0, 1)),
                             dt=float(rng.uniform(0.05, 1)), a_max=float(10 ** rng.uniform(-2, 1)),
                             vjp_scale=[1.0, float(rng.uniform(0.5, 2))][b % 3 == 2], intentions=b % 5 != 4,
                             prop_action=b % 4 != 3, action_rule=rules[b % 4],
                             noise_var=[0.0, 0.05][b % 2]))  # fmt: skip
        m.append(schedules[b % 4])
        att.append(Attention.timer(int(rng.integers(1, 4)), first=b % K) if b % 3 == 1 else Attention())
    return p, m, att, list(range(n))


@compiled
@pytest.mark.parametrize("model", ["fused", "linear"])
def test_compiled_step_equals_the_torch_step(model, tiny_vae, tiny_focus):
    """agent.c leaves every output of the torch code's step, bit for bit, at every step of agents that cover
    every branch (two decoders: the package's VAE on the fused kernel, and a linear one whose predictions are
    the autograd path's); the compiled agent does run agent.c."""
    vae, focus = (tiny_vae, tiny_focus) if model == "fused" else make_world(5)[::4]
    n, steps = 24, 15
    seq = make_inputs(n, steps, seed=9)
    p, m, att, seeds = varied(n, seed=1)
    a, b = (Agent(vae, focus, params=p, modes=m, attention=att, seeds=seeds, compiled=c) for c in (True, False))
    assert a.compiled and not b.compiled
    for agent in (a, b):
        agent.reset(*seq[0])
    calls = []
    lib_step = a._compiled_step
    a._compiled_step = lambda *args: calls.append(1) or lib_step(*args)
    for t, inp in enumerate(seq[1:], start=1):
        assert torch.equal(bits(a.step(*inp)), bits(b.step(*inp)))
        for name in OUTPUTS:
            assert torch.equal(bits(getattr(a, name)), bits(getattr(b, name))), f"step {t}: {name} differs"
    assert len(calls) == steps


@compiled
def test_compiled_step_flags_divergence_as_the_torch_step():
    """Non-finite predictions (two agents from step 3) and a belief that overflows (a huge visual precision):
    the same diverged agents, steps and quantities, and the same values (inf and NaN included), as the torch
    code."""
    vae, *_, focus = make_world(0)
    vae.decoder = NaNRows(vae.decoder, rows=[0, 2], start=3)
    seq = make_inputs(4, 10, seed=4)
    params = [AgentParams(), AgentParams(), AgentParams(), AgentParams(pi_vis=1e38, dt=1.0)]
    a, b = (Agent(vae, focus, params=params, seeds=range(4), compiled=c) for c in (True, False))
    for agent in (a, b):
        agent.reset(*seq[0])
    for inp in seq[1:]:
        a.step(*inp), b.step(*inp)
        for name in OUTPUTS:
            assert torch.equal(bits(getattr(a, name)), bits(getattr(b, name))), name
    assert a.divergence_report() == b.divergence_report() and len(a.divergence_report()) >= 3


def test_agent_c_enumerates_the_registries_first_entries():
    """agent.c's mode and rule numbers are the built-in modes' and rules' registry indices."""
    assert tuple(intentions.names()[:2]) == agent_module.BUILT_IN_MODES
    assert tuple(actions.names()[:4]) == agent_module.BUILT_IN_RULES


def test_compiled_true_names_why_it_cannot(tiny_vae, tiny_focus):
    """compiled=True refuses agents agent.c cannot step (deferred checks: the sync-free loop's), naming why."""
    with pytest.raises(RuntimeError, match="eager checks only"):
        Agent(tiny_vae, tiny_focus, checks="deferred", compiled=True)
    assert not Agent(tiny_vae, tiny_focus, checks="deferred").compiled


def _c_closest_rows(z: torch.Tensor, focus: intentions.FocusSets) -> torch.Tensor:
    (B, L), (K, N) = z.shape, focus.padded.shape[:2]
    rows = torch.empty(B, K, dtype=torch.long)
    agent_module.LIBRARY.get().aif_closest_rows(B, K, L, N, z.data_ptr(), focus.latent_major.data_ptr(),
                                                rows.data_ptr())  # fmt: skip
    return rows


@compiled
@pytest.mark.parametrize("sizes", [(1, 1), (5, 3), (8, 8), (13, 9), (40, 17), (564, 529)])
def test_compiled_closest_rows_equal_torch_argmin(sizes):
    """agent.c's nearest focus row (8 rows per vector, then the rows past the last 8) is torch's argmin of the
    squared distances (intentions.closest_rows): the first smallest, the first NaN, shorter sets padded with inf.
    Beliefs cover every case: random, on a row, equidistant from rows in the same and in different lanes,
    NaN and infinite entries, and a set with a NaN row."""
    g = torch.Generator().manual_seed(sum(sizes))
    L = 6
    sets = [torch.randn(n, L, generator=g) for n in sizes]
    big = sets[0]
    if len(big) >= 13:  # duplicates of one row at rows 2, 10 (the same lane) and 11 (another lane)
        big[10] = big[2]
        big[11] = big[2]
        sets.append(big.clone())
        sets[-1][7, 3] = math.nan  # a NaN row: it wins wherever it stands
    focus = intentions.FocusSets.of(sets)
    z = [torch.randn(64, L, generator=g), big[:1], big[2:3], big[len(big) // 2 : len(big) // 2 + 1]]
    z += [torch.full((1, L), math.nan), torch.full((1, L), math.inf), torch.zeros(2, L)]
    z.append(torch.tensor([[math.nan] + [0.0] * (L - 1), [-math.inf] + [0.0] * (L - 1)]))
    z = torch.cat(z).contiguous()
    assert torch.equal(_c_closest_rows(z, focus), intentions.closest_rows(z, focus))
    if len(big) >= 13:
        on_dup = intentions.closest_rows(big[2:3].contiguous(), focus)
        assert on_dup[0, 0] == 2 and on_dup[0, -1] == 7  # the first of the equal rows; the NaN row
