"""The thesis network's record (aifpaper.analysis.network): what it measures, how it is written and read."""

import math

import numpy as np
import pandas as pd
import pytest
import torch

from aifpaper import calibration, fit
from aifpaper import vae as V
from aifpaper.analysis import network

EPOCHS = [
    {"epoch": 1, "train_loss": 1.0, "val_loss": 0.9, "val_err_mean": [11.0, 10.0], "val_err_p95": [18.0, 17.0],
     "seconds": 30.0, "lr": 1e-4},
    {"epoch": 2, "train_loss": 0.8, "val_loss": 0.7, "val_err_mean": [6.5, 6.0], "val_err_p95": [13.0, 12.5],
     "seconds": 29.0, "lr": 2e-4},
]  # fmt: skip
VALIDATION = {"per_ball": [{"mean": 6.5, "p95": 13.0}, {"mean": 6.0, "p95": 12.5}]}


@pytest.fixture(scope="module")
def tiny_resnet(tmp_path_factory):
    """An untrained thesis ResNet VAE saved as a bundle with a card, a history and focus sets."""
    torch.manual_seed(0)
    cfg = V.VAEConfig(encoder="resnet", decoder="resnet")  # the full size: it has no width options
    vae = V.VAE(cfg).eval()
    g = torch.Generator().manual_seed(1)
    focus = [0.1 * torch.randn(12, vae.latent_dim, generator=g) for _ in range(2)]
    out = tmp_path_factory.mktemp("net") / "resnet"
    card = {"description": "tiny", "epochs_planned": 250, "epochs_run": 2, "stopped_early": True,
            "wall_time_s": 59.0, "machine": "test", "torch": torch.__version__, "validation": VALIDATION}  # fmt: skip
    V.save_vae(vae, out, card, history={"epochs": EPOCHS}, focus=focus)
    return out


def test_the_record_measures_the_bundles_own_network(tiny_resnet, monkeypatch):
    every = fit.fit_set_specs
    monkeypatch.setattr(fit, "fit_set_specs", lambda *a, **k: every(*a, **k)[-3:])  # a pi_vis pair + focus_moving
    rec = network.record(tiny_resnet, length=4, gain_rows=2, progress=False)
    vae = V.load_vae(tiny_resnet)
    assert rec["parameters"] == sum(p.numel() for p in vae.parameters())
    assert rec["training"]["epochs_run"] == 2 and rec["training"]["validation"] == VALIDATION
    assert [e["val_err_mean"] for e in rec["history"]] == [[11.0, 10.0], [6.5, 6.0]]
    assert "lr" not in rec["history"][0]
    # the statistics are those of the fit-set counterpart trials with this network, under thesis-relax sensing
    from aifpaper.condition import original_focus

    focus = original_focus(V.load_focus(tiny_resnet), vae.config.n_coord)
    want = fit.run_point(vae, focus, network.CONDITION, seeds=network.SEEDS, length=4)
    assert rec["statistics"].keys() == want.keys()
    assert all((math.isnan(a) and math.isnan(b)) or a == b for a, b in zip(rec["statistics"].values(), want.values()))
    assert set(rec["loss"]) == {*calibration.LOSS_GROUPS, "loss"}
    assert rec["lambda_max_jtj"] > 0


def test_only_a_thesis_network_is_recorded():
    with pytest.raises(ValueError, match="not the thesis network"):
        network.record(V.DEFAULT_BUNDLE, progress=False)


def test_save_then_load_gives_the_record_back(tmp_path):
    rec = {"statistics": {"a": 1.5, "b": float("nan")}, "history": EPOCHS}
    path = network.save(rec, tmp_path / "r.json")
    back = network.load(path)
    assert back["history"] == EPOCHS and back["statistics"]["a"] == 1.5 and math.isnan(back["statistics"]["b"])
    with pytest.raises(ValueError, match="aifpaper train --record"):
        network.load(tmp_path / "missing.json")


def test_training_table_has_one_row_per_epoch_in_px():
    t = network.training_table({"history": EPOCHS})
    assert t["epoch"].tolist() == [1, 2]
    assert t[["red_mean_px", "blue_mean_px", "red_p95_px", "blue_p95_px"]].to_numpy().tolist() == [
        [11.0, 10.0, 18.0, 17.0],
        [6.5, 6.0, 13.0, 12.5],
    ]


def test_beside_adds_the_network_and_its_ratio_to_the_fit_set():
    stats = pd.DataFrame({"statistic": ["x", "y"], "fit": [2.0, 4.0], "check": [1.0, 1.0]})
    out = network.beside(stats, {"statistics": {"x": 3.0, "y": 1.0}})
    assert out["thesis network"].tolist() == [3.0, 1.0]
    np.testing.assert_array_equal(out["thesis network ratio"].to_numpy(), [1.5, 0.25])
    assert "thesis network" not in stats
