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


def fake_record(red: float, blue: float) -> tuple[dict, pd.DataFrame, pd.DataFrame]:
    """A record whose statistics are the original fit set's x 1.25, with the statistics and loss tables."""
    from aifpaper.analysis import factors

    stats = calibration.original_vector().assign(thesis=lambda d: d["fit"] * 1.5, ideal=lambda d: d["fit"] * 3)
    for c in ("thesis", "ideal"):
        stats[f"{c} ratio"] = stats[c] / stats["fit"]
    rec = {
        "training": {"epochs_run": 5, "epochs_planned": 250, "wall_time_s": 9000.0,
                     "validation": {"per_ball": [{"mean": red, "p95": 9.5}, {"mean": blue, "p95": 8.5}]}},
        "history": EPOCHS, "lambda_max_jtj": 512.0, "condition": "thesis-relax",
        "statistics": dict(zip(stats["statistic"], stats["fit"] * 1.25)),
    }  # fmt: skip
    both = network.beside(stats, rec)
    return rec, both, factors.loss_table(both)


def test_summary_states_the_records_numbers_beside_the_originals():
    rec, stats, losses = fake_record(4.25, 3.5)
    s = network.summary(rec, stats, losses, {"fitted": 396.0, "ideal": 1200.0})
    orig = dict(zip(stats["statistic"], stats["fit"]))
    assert (s["epochs"], s["hours"], s["red_mean"], s["blue_p95"]) == (5, 2.5, 4.25, 8.5)
    assert s["first_epoch_mean"] == 10.5 and s["lam"] == 512.0 and s["lam_fitted"] == 396.0
    assert s["near"] == pytest.approx(1.25 * np.mean([orig[k] for k in network.NEAR]), rel=1e-12)
    assert s["first_median"] == pytest.approx(1.25 * orig["first_error_median_px"], rel=1e-12)
    # a vector at 1.25x the original is closer than one at 1.5x: log(1.25)^2 per statistic against log(1.5)^2
    assert s["loss"] == pytest.approx(math.log(1.25) ** 2, rel=1e-9) and s["closer_than_thesis"]
    assert not s["within_thesis_bar"]
    assert network.summary(*fake_record(1.9, 2.0)[:3], {"fitted": 1, "ideal": 1})["within_thesis_bar"]


def test_the_notebook_paragraph_words_the_summary():
    from aifpaper.analysis import prose

    rec, stats, losses = fake_record(4.25, 3.5)
    text = prose.render("08_thesis_network", network.summary(rec, stats, losses, {"fitted": 396.0, "ideal": 1200.0}))
    assert "for 5 of\nits 250 epochs" in text and "2.5 hours" in text and "of the 3 hours" in text
    assert "4.25 / 3.50 px" in text and "512.00 per latent unit², 1.2929 of the\n  396" in text
    assert "not yet within the thesis's own bar" in text and "more like the original" in text
    rec, stats, losses = fake_record(1.5, 1.75)
    text = prose.render("08_thesis_network", network.summary(rec, stats, losses, {"fitted": 396.0, "ideal": 1200.0}))
    assert "That is within the thesis's own bar" in text and "1.50 / 1.75 px" in text


def test_a_template_with_an_undefined_value_is_an_error(tmp_path):
    import jinja2

    from aifpaper.analysis import prose

    (tmp_path / "t.md.j2").write_text("{{ a | px(1) }} and {{ b }}\n")
    assert prose.render("t", {"a": 1.26, "b": "x"}, where=tmp_path) == "1.3 and x\n"
    with pytest.raises(jinja2.UndefinedError, match="'b' is undefined"):
        prose.render("t", {"a": 1.0}, where=tmp_path)
