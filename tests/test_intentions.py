"""The intention-mode registry: closest and mean by their equations, and a third mode added in one place."""

import dataclasses

import numpy as np
import pytest
import torch

import aifpaper as ap
from aifpaper import intentions
from aifpaper.agent import Agent, ModeSchedule


def focus_sets(seed=0, K=2, L=6, sizes=(5, 3)):
    g = torch.Generator().manual_seed(seed)
    return intentions.FocusSets.of([torch.randn(n, L, generator=g) for n in sizes[:K]])


def test_closest_is_the_nearest_member_of_each_set():  # Eq. 3.15, by brute force in float64
    focus = focus_sets()
    z = torch.randn(4, 6, generator=torch.Generator().manual_seed(1))
    h = intentions.closest(z, focus)
    for b in range(4):
        for i, c in enumerate(focus.sets):
            d = ((c.double() - z[b].double()) ** 2).sum(1)
            torch.testing.assert_close(h[b, i], c[int(d.argmin())])


def test_mean_is_the_set_mean_for_every_belief():  # Eq. 3.14
    focus = focus_sets()
    h = intentions.mean(torch.zeros(3, 6), focus)
    assert h.shape == (3, 2, 6)
    for i, c in enumerate(focus.sets):
        torch.testing.assert_close(h[:, i], c.mean(0).expand(3, 6))


def test_visual_selects_each_agent_by_its_index():
    focus = focus_sets()
    z = torch.randn(3, 6, generator=torch.Generator().manual_seed(2))
    mode = torch.tensor([intentions.index("mean"), intentions.index("closest"), intentions.index("mean")])
    h = intentions.visual(z, focus, mode)
    assert torch.equal(h[1], intentions.closest(z, focus)[1])
    assert torch.equal(h[0], focus.mean) and torch.equal(h[2], focus.mean)


def first(z, focus):
    """The toy mode of docs/extending.md: always the first member of each focus set."""
    return focus.padded[:, 0].expand(z.shape[0], -1, -1)


@pytest.fixture
def toy_mode():
    intentions.register("first", first)
    yield "first"
    del intentions.MODES["first"]


def test_registry_names_and_errors(toy_mode):
    assert intentions.names() == ["closest", "mean", "first"] and intentions.index("first") == 2
    with pytest.raises(ValueError) as err:
        intentions.register("mean", first)
    assert str(err.value) == "intention mode 'mean' is already registered; registered: closest, mean, first"
    with pytest.raises(ValueError) as err:
        intentions.index("median")
    assert str(err.value) == "intention mode 'median' is not registered; registered: closest, mean, first"


def test_a_registered_mode_drives_the_agent(toy_mode):
    from test_agent import make_inputs, make_world

    vae, *_, focus = make_world(0)
    modes = [ModeSchedule.fixed("first"), ModeSchedule(kind="toggle", block=2, pair=("closest", "first"))]
    agent = Agent(vae, focus, modes=modes, seeds=[0, 1])
    seq = make_inputs(2, 6, seed=3)
    agent.reset(*seq[0])
    used = []
    for inp in seq[1:]:
        agent.step(*inp)
        used.append(agent.mode_names())
        K = agent.K
        expected = torch.stack([torch.as_tensor(f[0]) for f in focus])  # the first member of each set
        torch.testing.assert_close(agent.h[0, :, K + 2 :], expected)
    assert len(used) == 6 and [u[0] for u in used] == ["first"] * 6
    assert [u[1] for u in used] == ["closest", "closest", "first", "first", "closest", "closest"]  # toggle-2


def test_a_registered_mode_reaches_the_log(toy_mode):
    spec = dataclasses.replace(ap.presets["focus_static_visible_red"], length=6, modes=ModeSchedule.fixed("first"))
    log = ap.run_trials([spec], progress=False)[0]
    assert log["mode"].tolist() == ["first"] * 6
    assert log.attrs["spec"]["modes"]["mode"] == "first"
    assert np.isfinite(log["est_u_0"]).all()
