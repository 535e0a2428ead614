"""A trial's log does not depend on its batch: the same trial alone, inside a batch of other seeds (at a
position other than the first), or as part of a sweep read partly from its cache gives bit-identical
results. The agent loop amplifies a last-bit difference into pixels within a few hundred steps, so every
comparison here is exact. Trials are shortened to 150 steps; the full lengths (400 steps of focus_moving in
both conditions, 304 of focus_static_invisible_red, 600 of shift_moving) were checked the same way by hand.
"""

import dataclasses

import pandas as pd
import pytest
import torch
from torch import nn

import aifpaper as ap
from aifpaper import sweep
from aifpaper.agent import _lanewise
from aifpaper.trial import presets, run_trials, with_seeds
from aifpaper.vae import decoder_vjp
from aifpaper.vae.model import ROW_CHUNK, alone_chunk

torch.set_num_threads(1)

STEPS = 150
SEEDS = list(range(2, 22)) + [0] + list(range(22, 41))  # 40 seeds; seed 0 at index 20, in the second chunk


def _alone_and_in_batch(spec, seeds=SEEDS):
    """The log of `spec` run alone and the one of the same spec inside a batch of `seeds` (one is spec.seed)."""
    alone = run_trials([spec], progress=False)[0]
    batch = run_trials(with_seeds(spec, seeds), progress=False)
    return alone, batch[seeds.index(spec.seed)]


@pytest.mark.parametrize("condition", ["thesis", "ideal"])
def test_moving_trial_alone_equals_the_same_trial_in_a_batch_of_40(condition):
    spec = dataclasses.replace(presets["focus_moving"], length=STEPS, condition=condition)
    alone, in_batch = _alone_and_in_batch(spec, SEEDS if condition == "thesis" else SEEDS[10:30])
    assert len(alone) == STEPS
    pd.testing.assert_frame_equal(alone, in_batch, check_exact=True)


def test_static_trial_alone_equals_the_same_trial_in_a_batch():
    spec = dataclasses.replace(presets["focus_static_visible_red"], length=STEPS)
    alone, in_batch = _alone_and_in_batch(spec, SEEDS[:24])
    pd.testing.assert_frame_equal(alone, in_batch, check_exact=True)


@pytest.mark.parametrize("condition", ["thesis", "ideal"])
def test_decoder_vjp_rows_do_not_depend_on_the_batch(condition):
    dec = ap.condition.vae(condition).decoder
    g = torch.Generator().manual_seed(5)
    z, image = 0.5 * torch.randn(100, 6, generator=g), torch.rand(100, 3, 32, 32, generator=g)
    alone = [decoder_vjp(dec, z[b : b + 1], image[b : b + 1]) for b in range(100)]
    for chunk in (None, ROW_CHUNK):  # probed (what the agent uses for a VAE) and the fixed default
        for B in (1, 3, 32, 33, 100):
            pred, grad = decoder_vjp(dec, z[:B], image[:B], chunk)
            for b in range(B):
                assert torch.equal(pred[b], alone[b][0][0]), (chunk, B, b)
                assert torch.equal(grad[b], alone[b][1][0]), (chunk, B, b)


class _BatchMean(nn.Module):
    """A decoder whose rows are not independent: it subtracts the batch mean of z."""

    def __init__(self):
        super().__init__()
        self.lin = nn.Linear(6, 3 * 4 * 4)

    def forward(self, z):
        return self.lin(z - z.mean(0)).view(-1, 3, 4, 4)


def test_alone_chunk_is_one_for_a_decoder_that_mixes_rows():
    z, image = torch.zeros(2, 6), torch.zeros(2, 3, 4, 4)
    assert alone_chunk(_BatchMean(), z, image) == 1


def test_lanewise_atan2_gives_every_element_its_bits_alone():
    g = torch.Generator().manual_seed(0)
    y, x = torch.randn(100, generator=g), torch.rand(100, generator=g) + 0.5
    together = _lanewise(torch.atan2, y, x)
    alone = torch.cat([_lanewise(torch.atan2, y[i : i + 1], x[i : i + 1]) for i in range(100)])
    assert torch.equal(together, alone)
    assert together.shape == (100,)


def test_a_sweep_partly_from_cache_equals_a_fresh_one(tmp_path):
    base = dataclasses.replace(presets["focus_moving"], length=60)
    grid, seeds = {"alpha": [0.1, 0.3]}, [0, 1, 2]
    kw = dict(progress=False)
    sweep.run_sweep(base, {"alpha": [0.3]}, [2, 0], cache_dir=tmp_path / "partial", batch_size=1, **kw)
    partial = sweep.run_sweep(base, grid, seeds, cache_dir=tmp_path / "partial", **kw)
    fresh = sweep.run_sweep(base, grid, seeds, cache_dir=tmp_path / "fresh", **kw)
    pd.testing.assert_frame_equal(partial, fresh, check_exact=True)
