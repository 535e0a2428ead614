"""Tests of aifpaper.vae: the loss against its closed form, the VJP against finite differences, training,
the thesis network's size, the registry of networks and the config checks, configs of the earlier layout,
checkpoint validation, focus sets and the shipped model's accuracy bar."""

from __future__ import annotations

import json
import math
import shutil
from dataclasses import asdict

import numpy as np
import pytest
import torch
from torch import nn

from aifpaper import vae as V
from aifpaper.dataset import DatasetConfig, collect

torch.set_num_threads(1)


class FixedEncoder(nn.Module):
    """Returns the same (N, 2L) [mu | logvar] rows whatever the image."""

    def __init__(self, out: torch.Tensor):
        super().__init__()
        self.register_buffer("out", out)

    def forward(self, x):
        return self.out[: len(x)]


class AffineDecoder(nn.Module):
    """D(z) = a * sum_j w_j z_j + b, with fixed images a, b (3, 32, 32) and weights w (L,)."""

    def __init__(self, a, b, w):
        super().__init__()
        self.register_buffer("a", a)
        self.register_buffer("b", b)
        self.register_buffer("w", w)

    def forward(self, z):
        return self.a * (z @ self.w)[:, None, None, None] + self.b


def tiny_cfg(**kw) -> V.VAEConfig:
    return V.VAEConfig(width=4, dec_width=2, enc_hidden=16, **kw)


def test_loss_equals_closed_form():
    rng = np.random.default_rng(1)
    cfg = tiny_cfg(n_objects=1, n_free=1, prior_var_coord=0.04, prior_var_free=1.5, kl_weight=2.0)
    L, N = 3, 2
    mu, logvar = rng.normal(size=(N, L)), rng.normal(scale=0.5, size=(N, L))
    a, b, w = rng.normal(size=(3, 32, 32)), rng.uniform(size=(3, 32, 32)), rng.normal(size=L)
    x, y, eps = rng.uniform(size=(N, 3, 32, 32)), rng.normal(size=(N, L)), rng.normal(size=(N, L))
    vae = V.VAE(cfg)
    t = torch.from_numpy
    vae.encoder = FixedEncoder(t(np.concatenate([mu, logvar], 1)))
    vae.decoder = AffineDecoder(t(a), t(b), t(w))
    got = V.loss(vae, t(x), t(y), eps=t(eps))

    # by hand, float64
    z = mu + np.exp(logvar / 2) * eps
    pred = a[None] * (z @ w)[:, None, None, None] + b[None]
    recon = np.mean([np.sum(0.5 * (math.log(2 * math.pi) + (x[n] - pred[n]) ** 2)) for n in range(N)]) / 3072
    pv = np.array([0.04, 0.04, 1.5])
    kl = 0.0
    for n in range(N):
        for d in range(L):
            var = math.exp(logvar[n, d])
            kl += 0.5 * (math.log(pv[d] / var) + (var + (mu[n, d] - y[n, d]) ** 2) / pv[d] - 1)
    kl = kl / N / 3072
    assert got["recon"].item() == pytest.approx(recon, rel=1e-12)
    assert got["kl"].item() == pytest.approx(kl, rel=1e-12)
    assert got["total"].item() == pytest.approx(recon + 2.0 * kl, rel=1e-12)


def test_kl_is_zero_when_the_encoder_matches_the_prior():
    cfg = tiny_cfg(prior_var_coord=0.01, prior_var_free=1.0)
    y = torch.tensor([[0.1, -0.2, 0.5, 0.9, 0.0, 0.0], [-1.0, 0.3, 0.2, -0.4, 0.0, 0.0]], dtype=torch.float64)
    logvar = torch.log(torch.tensor([0.01] * 4 + [1.0] * 2, dtype=torch.float64)).expand(2, -1)
    vae = V.VAE(cfg).double()
    vae.encoder = FixedEncoder(torch.cat([y, logvar], 1))
    out = V.loss(vae, torch.rand(2, 3, 32, 32, dtype=torch.float64), y)
    assert abs(out["kl"].item()) < 1e-15
    # and positive when the mean is off by 1 px (1/16 latent unit) in one coordinate
    vae.encoder = FixedEncoder(torch.cat([y + torch.tensor([1 / 16, 0, 0, 0, 0, 0]), logvar], 1))
    kl = V.loss(vae, torch.rand(2, 3, 32, 32, dtype=torch.float64), y)["kl"].item()
    assert kl == pytest.approx(0.5 * (1 / 16) ** 2 / 0.01 / 3072, rel=1e-12)


@pytest.mark.parametrize("decoder", ["upsample", "heatmap"])
def test_decoder_vjp_equals_finite_differences(decoder):
    torch.manual_seed(0)
    dec = V.VAE(tiny_cfg(decoder=decoder)).decoder.double()
    z = torch.randn(2, 6, dtype=torch.float64) * 0.5
    image = torch.rand(2, 3, 32, 32, dtype=torch.float64)
    pred, g = V.decoder_vjp(dec, z, image)
    with torch.no_grad():
        assert torch.allclose(pred, dec(z))
        e = image - dec(z)
        h = 1e-6
        fd = torch.empty_like(z)
        for j in range(6):
            dz = torch.zeros_like(z)
            dz[:, j] = h
            fd[:, j] = ((dec(z + dz) - dec(z - dz)) / (2 * h) * e).flatten(1).sum(1)
    assert torch.allclose(g, fd, rtol=1e-6, atol=1e-8)


@pytest.fixture(scope="module")
def small_frames():
    return collect(DatasetConfig(n_frames=300, seed=4242), cache=False, progress=False)


def test_one_epoch_lowers_the_loss(small_frames):
    cfg = tiny_cfg(epochs=1, batch_size=32, warmup_steps=0, prior_var_coord=0.01)
    x = torch.from_numpy(small_frames.images).double() / 255
    y = torch.from_numpy(V.prior_means(small_frames.proj, cfg)).double()
    eps = torch.randn(len(x), 6, generator=torch.Generator().manual_seed(1), dtype=torch.float64)
    torch.manual_seed(cfg.seed)
    before = V.VAE(cfg).double()  # the initialisation train() starts from
    vae, hist = V.train(cfg, small_frames, progress=False)
    with torch.no_grad():
        l0 = V.loss(before, x, y, eps)["total"].item()
        l1 = V.loss(vae.double(), x, y, eps)["total"].item()
    assert l1 < l0
    assert len(hist["epochs"]) == 1 and set(hist["recon"]) == {1}
    row = hist["epochs"][0]
    assert len(row["val_err_mean"]) == 2 and row["seconds"] > 0
    assert hist["recon"][1].dtype == np.uint8 and hist["recon"][1].shape == (8, 3, 32, 32)


def test_resnet_parameter_counts():
    n = V.VAE(V.recipes.thesis_network()).n_params()
    assert f"{n['encoder'] / 1e6:.3g}" == "5.33"
    assert f"{n['decoder'] / 1e6:.3g}" == "4.1"  # 4.10 M
    assert round(n["decoder"] / 1e4) == 410


def test_resnet_shapes():
    vae = V.VAE(V.VAEConfig(encoder="resnet", decoder="resnet"))
    mu, logvar = vae.encode(torch.rand(2, 3, 32, 32))
    assert mu.shape == logvar.shape == (2, 6)
    assert vae.decode(mu).shape == (2, 3, 32, 32)


def test_keypoint_encoder_adds_soft_argmax_keypoints():
    vae = V.VAE(tiny_cfg(encoder="keypoint"))
    enc = vae.encoder
    nn.init.zeros_(enc.head[-1].weight)  # a silent head: mu = [keypoints, 0, 0], logvar = 0
    nn.init.zeros_(enc.head[-1].bias)
    x = torch.rand(2, 3, 32, 32)
    with torch.no_grad():
        enc.heat.weight.zero_()
        enc.heat.bias.zero_()
        mu, logvar = vae.encode(x)  # uniform heat: the mean of the cell centres, the image centre
        assert torch.allclose(mu[:, :4], torch.zeros(2, 4), atol=1e-6)
        assert torch.equal(mu[:, 4:], torch.zeros(2, 2)) and torch.equal(logvar, torch.zeros(2, 6))
        # peaked heat: object 0 at cell (row 3, column 10), object 1 at (row 12, column 5); centres 2i + 1 px
        h = torch.zeros(2, 4, 16, 16)
        h[:, 0, 3, 10] = h[:, 1, 12, 5] = 100.0
        enc.trunk = FixedEncoder(h)
        enc.heat.weight[0, 0] = enc.heat.weight[1, 1] = 1.0
        mu, _ = vae.encode(x)
    want = torch.tensor([21.0, 7.0, 11.0, 25.0]) / 16 - 1
    assert torch.allclose(mu[:, :4], want.expand(2, -1), atol=1e-6)


def test_gated_keypoint_encoder():
    vae = V.VAE(tiny_cfg(encoder="gated_keypoint"))
    enc = vae.encoder
    x = torch.rand(3, 3, 32, 32)
    mu, logvar = vae.encode(x)
    assert mu.shape == logvar.shape == (3, 6)
    with torch.no_grad():
        # a closed gate (visibility 1) leaves the pure soft-argmax keypoints: uniform heat -> the image centre
        enc.heat.weight.zero_()
        enc.heat.bias.zero_()
        enc.gate.copy_(torch.tensor([0.0, 50.0]))
        mu, _ = vae.encode(x)
        assert torch.allclose(mu[:, :4], torch.zeros(3, 4), atol=1e-6)
        # an open gate (visibility 0) adds the head's coordinates
        enc.gate.copy_(torch.tensor([0.0, -50.0]))
        mu2, _ = vae.encode(x)
        head = enc.head(enc.trunk(enc.coord(x)))
        assert torch.allclose(mu2[:, :4], head[:, :4], atol=1e-6)
        assert torch.allclose(mu2[:, 4:], head[:, 4:6], atol=1e-6)


def test_train_needs_validation_frames(small_frames):
    with pytest.raises(ValueError, match="val_fraction = 0"):
        V.train(tiny_cfg(val_fraction=0.0, epochs=1), small_frames, progress=False)


@pytest.mark.parametrize(
    "field, value",
    [
        ("encoder", "mlp"),
        ("decoder", "conv"),
        ("encoder", None),
        ("n_objects", 0),
        ("n_free", -1),
        ("image_size", 64),
        ("prior_var_coord", 0.0),
        ("prior_var_free", float("nan")),
        ("kl_weight", -1.0),
        ("lr", 0.0),
        ("lr_schedule", "step"),
        ("batch_size", 0),
        ("epochs", 2.5),
        ("val_fraction", 1.0),
        ("warmup_steps", -5),
        ("width", 2),
    ],
)
def test_config_validation(field, value):
    with pytest.raises(ValueError, match=rf"VAEConfig\.{field} = .*valid range"):
        V.VAEConfig(**{field: value})


def test_config_lr_min_above_lr():
    with pytest.raises(ValueError, match=r"VAEConfig\.lr_min = 0\.1 .*lr = 0\.001"):
        V.VAEConfig(lr_min=0.1)


@pytest.mark.parametrize("field, table", [("encoder", V.ENCODERS), ("decoder", V.DECODERS)])
def test_unknown_network_name(field, table):
    with pytest.raises(ValueError, match=rf"VAEConfig\.{field} = 'mlp' .*registered {field}s") as err:
        V.VAEConfig(**{field: "mlp"})
    assert all(repr(name) in str(err.value) for name in table)


@pytest.mark.parametrize(
    "encoder, decoder, option, value",
    [
        ("resnet", "resnet", "width", 8),
        ("resnet", "resnet", "enc_hidden", 64),
        ("resnet", "resnet", "dec_width", 8),
        ("resnet", "resnet", "coord_channels", True),
        ("gated_keypoint", "heatmap", "coord_channels", True),  # the gated encoder always has them
        ("gated_keypoint", "resnet", "dec_width", 8),
        ("resnet", "heatmap", "width", 8),
    ],
)
def test_option_that_does_not_apply_is_rejected(encoder, decoder, option, value):
    pattern = rf"VAEConfig\.{option} = {value!r} does not apply to encoder '{encoder}' with decoder '{decoder}'"
    with pytest.raises(ValueError, match=pattern):
        V.VAEConfig(encoder=encoder, decoder=decoder, **{option: value})


def test_options_that_apply_are_accepted():
    assert V.VAEConfig(encoder="conv", decoder="upsample", width=8, enc_hidden=64, dec_width=4, coord_channels=True)
    assert V.VAEConfig(encoder="keypoint", coord_channels=True).coord_channels
    assert V.VAEConfig(encoder="resnet", decoder="heatmap", dec_width=8).arch == "compact"  # a mixed pair
    for arch, pair in V.ARCHS.items():
        assert V.VAEConfig(**pair).arch == arch


def test_registry_round_trip():
    """A new decoder is one registered builder; configs and VAEs use it by name."""

    @V.register_decoder("toy_test")
    def toy(cfg: V.VAEConfig) -> nn.Module:
        return nn.Sequential(nn.Linear(cfg.latent_dim, 3 * 32 * 32), nn.Unflatten(1, (3, 32, 32)))

    try:
        assert V.DECODERS["toy_test"].build is toy and V.DECODERS["toy_test"].options == frozenset()
        vae = V.VAE(V.VAEConfig(width=4, enc_hidden=16, decoder="toy_test"))
        assert vae.n_params()["decoder"] == 7 * 3072
        assert vae(torch.rand(2, 3, 32, 32))[0].shape == (2, 3, 32, 32)
        with pytest.raises(ValueError, match=r"dec_width = 2 does not apply .*decoder 'toy_test'"):
            V.VAEConfig(decoder="toy_test", dec_width=2)
        with pytest.raises(ValueError, match="already registered"):
            V.register_decoder("toy_test")
    finally:
        del V.DECODERS["toy_test"]
    with pytest.raises(ValueError, match=r"VAEConfig\.decoder = 'toy_test'"):
        V.VAEConfig(decoder="toy_test")
    with pytest.raises(ValueError, match=r"options \['depth'\] are not in"):
        V.register_encoder("toy_test", options=("width", "depth"))
    assert "toy_test" not in V.ENCODERS


def test_recipes():
    assert V.recipes.ideal() == V.VAEConfig(**V.read_card()["config"])
    # the thesis recipe is the thesis network with VAEConfig's (the thesis's) training defaults
    assert V.recipes.thesis_network() == V.VAEConfig(**V.ARCHS["resnet"])
    assert V.recipes.thesis_network().arch == "resnet" and V.recipes.ideal().arch == "compact"


def test_upgrade_config_of_the_shipped_card():
    raw = json.loads(V.paths()["card"].read_text())["config"]
    assert raw["arch"] == "compact" and raw["gated_keypoints"] and raw["heatmap_decoder"]  # the earlier layout
    new = V.VAEConfig(**V.upgrade_config(raw))
    assert new == V.recipes.ideal()
    assert V.upgrade_config(asdict(new)) == asdict(new)  # the current layout comes back unchanged


def test_upgrade_config_of_every_earlier_layout():
    up = V.upgrade_config
    old = {"n_free": 3, "width": 8, "dec_width": 4, "enc_hidden": 16, "coord_channels": True}
    assert up({"arch": "resnet", **old}) == {"encoder": "resnet", "decoder": "resnet", "n_free": 3}
    plain = {"arch": "compact", "gated_keypoints": False, "heatmap_decoder": False, **old}
    assert up(plain) == {"encoder": "conv", "decoder": "upsample", **old}
    assert up(plain | {"keypoint_head": True, "coord_channels": False})["encoder"] == "keypoint"
    assert not up(plain | {"keypoint_head": True, "coord_channels": False})["coord_channels"]
    gated = up({"arch": "compact", **old})  # the earlier defaults: gated keypoints, heatmap decoder
    assert gated == {"encoder": "gated_keypoint", "decoder": "heatmap", "n_free": 3, "width": 8, "dec_width": 4,
                     "enc_hidden": 16}  # fmt: skip
    assert up({"heatmap_decoder": False})["decoder"] == "upsample"  # a flag alone marks the earlier layout
    assert up({"epochs": 3}) == {"epochs": 3}
    for cfg in (up({"arch": "resnet", **old}), plain, gated):
        V.VAEConfig(**up(cfg))
    with pytest.raises(ValueError, match="mixes"):
        up({"arch": "compact", "encoder": "conv"})
    with pytest.raises(ValueError, match="arch = 'mlp'"):
        up({"arch": "mlp"})


def test_lr_schedule():
    cfg = V.VAEConfig(lr=1e-3, lr_min=1e-5, warmup_steps=10, lr_schedule="cosine")
    f = V.lr_factor(cfg, total_steps=110)
    assert f(0) == pytest.approx(0.01) and f(10) == pytest.approx(1.0) and f(110) == pytest.approx(0.01)
    assert f(60) == pytest.approx(0.5 * (1 + 0.01))
    g = V.lr_factor(V.VAEConfig(warmup_steps=10), total_steps=110)
    assert g(5) == pytest.approx(0.505) and g(100) == 1.0


@pytest.fixture()
def saved(tmp_path):
    torch.manual_seed(0)
    vae = V.VAE(tiny_cfg()).eval()
    path = tmp_path / "m" / "tiny.pt"
    card = V.save_vae(vae, path, {"note": "test"}, history={"epochs": [{"epoch": 1}]})
    return vae, path, card


def test_save_and_load_roundtrip(saved):
    vae, path, card = saved
    p = V.paths(path)
    assert p["dir"] == path.with_suffix("") and p["pt"] == p["dir"] / "model.pt"  # `tiny.pt` names the bundle tiny/
    assert card["sha256"] == V.files._sha256(p["pt"]) and card["note"] == "test" and card["arch"] == "compact"
    assert V.read_history(path)["epochs"] == [{"epoch": 1}]
    blob = torch.load(p["pt"], weights_only=True)
    assert set(blob) == {"config", "state_dict"}
    loaded = V.load_vae(path, expect_arch="compact", expect_latent=6)
    assert not loaded.training
    x = torch.rand(3, 3, 32, 32)
    assert torch.equal(loaded.encode(x)[0], vae.encode(x)[0])
    assert sorted(f.name for f in path.parent.iterdir()) == ["tiny"]  # no temporary folder left


def test_missing_checkpoint(tmp_path):
    with pytest.raises(FileNotFoundError, match=r"bundle .*nothere is missing.*aifpaper train"):
        V.load_vae(tmp_path / "nothere.pt")


def test_missing_card(saved):
    _, path, _ = saved
    V.paths(path)["card"].unlink()
    with pytest.raises(FileNotFoundError, match=r"tiny/card\.json"):
        V.load_vae(path)


def test_hash_mismatch(saved):
    _, path, _ = saved
    pt = V.paths(path)["pt"]
    data = bytearray(pt.read_bytes())
    data[-100] ^= 0xFF
    pt.write_bytes(bytes(data))
    with pytest.raises(ValueError, match=r"tiny/model\.pt has SHA-256 .*expects .*aifpaper train"):
        V.load_vae(path)


def test_truncated_checkpoint(saved):
    _, path, _ = saved
    pt = V.paths(path)["pt"]
    pt.write_bytes(pt.read_bytes()[:200])
    with pytest.raises(ValueError, match=r"tiny/model\.pt has SHA-256"):
        V.load_vae(path)
    # and when the card is made to agree with the damaged file, loading itself fails, naming the file
    card_path = V.paths(path)["card"]
    card = json.loads(card_path.read_text())
    card["sha256"] = card["members"]["model.pt"] = V.files._sha256(pt)
    card_path.write_text(json.dumps(card))
    (card_path.parent / "manifest.json").unlink()
    V.files.write_manifest(path)  # and the manifest too
    with pytest.raises(ValueError, match=r"tiny/model\.pt is unreadable.*save_vae"):
        V.load_vae(path)


def test_wrong_arch_or_latent(saved):
    _, path, _ = saved
    with pytest.raises(ValueError, match=r"tiny/model\.pt has arch 'compact', but the caller expects 'resnet'"):
        V.load_vae(path, expect_arch="resnet")
    with pytest.raises(ValueError, match=r"tiny/model\.pt has latent size 6, but the caller expects 8"):
        V.load_vae(path, expect_latent=8)
    card_path = V.paths(path)["card"]
    card = json.loads(card_path.read_text())
    card["latent_dim"] = 10
    card_path.write_text(json.dumps(card))
    (card_path.parent / "manifest.json").unlink()
    V.files.write_manifest(path)  # a forger who rewrites the manifest too
    with pytest.raises(ValueError, match=r"tiny/model\.pt has latent size 6, but its card expects 10"):
        V.load_vae(path)


def test_focus_sets(saved, small_frames):
    vae, path, _ = saved
    sets, radii = V.build_focus_sets(vae, small_frames, target_count=20)
    centre = np.array([16.0, 16.0])
    mu = V.encode_means(vae, small_frames)
    for k in range(2):
        d = np.linalg.norm(small_frames.proj[:, k] - centre, axis=1)
        assert len(sets[k]) == int(np.sum(d <= radii[k])) >= 20
        assert np.sum(d < radii[k]) < 20  # r is the smallest radius giving the target count
        assert torch.allclose(sets[k], mu[torch.from_numpy(d <= radii[k])])
    V.save_focus(sets, radii, path)
    back = V.load_focus(path)
    assert [s.shape for s in back] == [s.shape for s in sets]
    assert all(torch.allclose(a, b, rtol=1e-6, atol=1e-7) for a, b in zip(back, sets))
    card = V.read_card(path)
    assert card["focus"]["counts"] == [len(s) for s in sets]
    assert card["focus"]["radius_px"] == pytest.approx(radii)
    V.load_vae(path)  # rewriting the card keeps the hash valid


@pytest.mark.skipif(not V.DEFAULT_PATH.exists(), reason=f"the shipped {V.DEFAULT_PATH} is not there yet")
def test_shipped_checkpoint_meets_the_bar(tmp_path):
    vae = V.load_vae(expect_arch="compact", expect_latent=6)
    assert vae.config == V.recipes.ideal()
    assert torch.load(V.DEFAULT_PATH, weights_only=True)["config"]["arch"] == "compact"  # the earlier layout
    frames = collect(DatasetConfig(n_frames=1000, seed=2468), cache=False, progress=False)
    err = V.coordinate_errors(vae, frames)
    for k, p in enumerate(err["per_ball"]):
        assert p["n"] > 500
        assert p["mean"] <= 1.0, f"ball {k}: mean error {p['mean']:.2f} px > 1.0 px"
        assert p["p95"] <= 2.0, f"ball {k}: p95 error {p['p95']:.2f} px > 2.0 px"
    focus = V.load_focus()
    assert len(focus) == 2 and all(f.shape[1] == 6 and len(f) >= 400 for f in focus)
    # a copy elsewhere loads too (the bundle travels as one folder)
    shutil.copytree(V.DEFAULT_BUNDLE, tmp_path / "copy")
    V.load_vae(tmp_path / "copy")
    V.load_vae(tmp_path / "copy" / "model.pt")


def test_decoder_vjp_in_chunks_equals_one_piece():
    torch.manual_seed(3)
    dec = V.VAE(V.VAEConfig()).decoder
    z, image = 0.3 * torch.randn(7, 6), torch.rand(7, 3, 32, 32)
    p1, g1 = V.decoder_vjp(dec, z, image, chunk=1000)
    p2, g2 = V.decoder_vjp(dec, z, image, chunk=3)
    torch.testing.assert_close(p2, p1)
    torch.testing.assert_close(g2, g1, rtol=1e-5, atol=1e-6)
