"""The blob decoder (aifpaper.vae.blob) against its closed form, the fit's loss (calibration.fit_loss) on
hand-built vectors, and the fit (aifpaper.fit) reading the original's fit set only."""

import math
import shutil

import numpy as np
import pytest
import torch

from aifpaper import calibration, condition, fit, reference
from aifpaper.vae import blob as B
from aifpaper.vae.model import decoder_vjp


@pytest.fixture(scope="module")
def ideal():
    return condition.shipped("ideal")


def test_blob_image_is_the_formula(ideal):
    base, own = ideal
    b = B.Blob(contrast=0.6, width_px=2.5)
    vae = B.blob_vae(base, own, b)
    col, bg = B.colours(base, own)
    z = torch.tensor([[0.1, -0.2, -0.5, 0.4, 0.7, -1.3]])  # free latents draw nothing
    img = vae.decode(z)[0].detach().double()
    x = torch.arange(32, dtype=torch.float64) + 0.5  # pixel centres, px
    expect = bg.double()[:, None, None].expand(3, 32, 32).clone()
    for k in range(2):
        pu, pv = 16 * (z[0, 2 * k].double() + 1), 16 * (z[0, 2 * k + 1].double() + 1)
        heat = torch.exp(-((x[None, :] - pu) ** 2 + (x[:, None] - pv) ** 2) / (2 * 2.5**2))
        expect += 0.6 * (col[k].double() - bg.double())[:, None, None] * heat
    assert torch.allclose(img, expect, atol=1e-5)


def test_blob_gain_is_the_closed_form_and_independent_of_width(ideal):
    base, own = ideal
    col, bg = B.colours(base, own)
    z = torch.tensor([[0.0, 0.0, 5.0, 5.0, 0.0, 0.0]])  # ball 0 centred, ball 1 far outside
    for c, w in ((1.0, 2.0), (1.0, 4.0), (0.5, 3.0)):
        vae = B.blob_vae(base, own, B.Blob(c, w))
        J = torch.autograd.functional.jacobian(lambda q, v=vae: v.decode(q)[0].flatten(), z)[:, 0, :]
        M = (J.T @ J).double()
        closed = B.gain(B.Blob(c, w), col, bg)[0]
        assert M[0, 0].item() == pytest.approx(closed, rel=1e-3)
        assert M[1, 1].item() == pytest.approx(closed, rel=1e-3)
        assert abs(M[0, 1].item()) < 1e-3 * closed  # no cross term between u and v
    # by hand: (W/2)^2 pi/2 c^2 |col - bg|^2
    by_hand = 256 * math.pi / 2 * 0.25 * float(((col[1] - bg) ** 2).sum())
    assert B.gain(B.Blob(0.5, 3.0), col, bg)[1] == pytest.approx(by_hand)


def test_blob_capture_range_grows_with_width(ideal):
    """The pull toward a ball the belief misses by e px falls off beyond about the blob's width: at e = 8 px
    a wide blob still pulls, a narrow one hardly."""
    base, own = ideal
    truth = torch.tensor([[0.0, 0.0, 5.0, 5.0, 0.0, 0.0]])
    pulls = {}
    for w in (1.5, 4.0):
        vae = B.blob_vae(base, own, B.Blob(1.0, w))
        with torch.no_grad():
            image = vae.decode(truth)
        z = truth.clone()
        z[0, 0] += 8 / 16  # 8 px to the right
        _, g = decoder_vjp(vae.decoder, z, image)
        pulls[w] = -g[0, 0].item()  # toward the truth is -u
    assert pulls[4.0] > 0
    assert pulls[4.0] > 20 * abs(pulls[1.5])


def test_blob_parameters_are_checked():
    for bad in (0.0, -1.0, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="Blob.contrast"):
            B.Blob(bad, 2.0)
        with pytest.raises(ValueError, match="Blob.width_px"):
            B.Blob(1.0, bad)


def test_fit_loss_by_hand():
    orig = {"relaxation_rate": 0.05, "relax_target_0-1": 0.02, "relax_other_1-2": -0.1, "period2_onset_pi": 0.02,
            "period2_amplitude_at_0.02": 0.4, "saccade_lag_px": -3.0, "other_path_px": 180.0,
            "first_error_median_px": 4.0}  # fmt: skip
    ours = {"relaxation_rate": 0.1, "relax_target_0-1": 0.02, "relax_other_1-2": 0.3, "period2_onset_pi": float("nan"),
            "period2_amplitude_at_0.02": 4000.0, "saccade_lag_px": -1.0, "other_path_px": 18.0,
            "first_error_median_px": 400.0}  # fmt: skip
    out = calibration.fit_loss(ours, orig)
    L10 = math.log(10.0) ** 2
    assert out["relax_target"] == pytest.approx((math.log(2.0) ** 2 + 0.0) / 2)
    assert out["relax_other"] == pytest.approx(L10)  # the wrong sign costs as much as 10 times off
    assert out["period2"] == pytest.approx(L10)  # onset NaN counts as 1 (50 times 0.02, clipped), amplitude 10^4 times
    assert out["saccade_lag"] == pytest.approx(math.log(1 / 3) ** 2)
    assert out["unattended"] == pytest.approx(L10)
    assert "first" not in "".join(out)  # the first-encoding statistics are not fitted here
    assert out["loss"] == pytest.approx(np.mean([out[g] for g in out if g != "loss"]))
    assert calibration.fit_loss(orig, orig)["loss"] == 0.0


def test_fit_reads_only_the_fit_set(tmp_path, monkeypatch):
    """Fitting on a copy of the original logs without the check-set files gives the same grid and choice."""
    kw = {"contrasts": (0.5, 1.0), "widths_px": (2.0,), "seeds": (0,), "length": 40, "progress": False}
    full = fit.fit_blob(**kw)
    copy = tmp_path / "reference"
    shutil.copytree(reference.root(), copy)
    removed = 0
    for f in copy.rglob("*.csv"):
        rel = f.relative_to(copy).as_posix()
        if rel.startswith(calibration.CHECK_SET):
            f.unlink()
            removed += 1
    assert removed > 0
    caches = [reference._names, condition.first_encoding_samples, condition.stall_fractions]
    monkeypatch.setattr(reference, "root", lambda: copy)
    for c in caches:
        c.cache_clear()
    try:
        assert not any(n.startswith(calibration.CHECK_SET) for n in reference.names())
        part = fit.fit_blob(**kw)
    finally:
        monkeypatch.undo()
        for c in caches:
            c.cache_clear()
    assert part["best"] == full["best"]
    assert part["grid"]["loss"].tolist() == full["grid"]["loss"].tolist()
    assert part["statistics"].keys() == full["statistics"].keys()
    for k, v in full["statistics"].items():  # the same bits, NaN where the full fit has NaN
        assert part["statistics"][k] == v or (np.isnan(v) and np.isnan(part["statistics"][k])), k


def test_shipped_fitted_model_is_its_cards_grid_minimum_and_every_preset_is_stable():
    """data/fitted/: its decoder is the blob of the card's least-loss grid point, its gain is the card's, and
    every preset with an original log stays below the period-2 bound under it (the sweeps' high pi_vis values
    are not presets; there the original failed too)."""
    from aifpaper import stability
    from aifpaper import vae as V
    from aifpaper.vae.calibrated import coordinate_gain

    card = V.read_card(condition.VAES["fitted"])
    grid = card["fit"]["grid"]
    best = min(grid, key=lambda r: r["loss"])
    assert card["fit"]["best"] == {"contrast": best["contrast"], "width_px": best["width_px"]}
    assert card["fit"]["fit_logs"] and all(n.startswith(calibration.FIT_SET) for n in card["fit"]["fit_logs"])
    base, own = condition.shipped("ideal")
    vae, focus = condition.load("thesis")
    expect = B.blob_vae(base, own, B.Blob(**card["fit"]["best"]))
    for a, b in zip(vae.state_dict().values(), expect.state_dict().values()):
        assert torch.equal(a, b)
    lam = coordinate_gain(vae, focus)["lambda_max"]
    assert lam == pytest.approx(card["lambda_max_jtj"], rel=1e-4)
    gains = stability.preset_gains(lam)
    assert len(gains) > 10 and (gains["gain"] < 1).all(), gains
