"""VAE bundles: one folder per model, written as a unit and trusted only when every member matches its card.

Covers: training never touches another model's files (the shipped focus sets above all), a kill while a
bundle is written leaves the previous one usable, edited or mismatched members are refused naming the file,
small trainings give distinct focus sets, and the full profile writes a complete card before replacing the
shipped bundle (with a short fake training)."""

import dataclasses
import json
import shutil

import numpy as np
import pytest
import torch

from aifpaper import analysis, cli, dataset, numerics
from aifpaper import vae as V
from aifpaper.plumbing import profiles
from aifpaper.vae import workflow

SHIPPED = V.DEFAULT_BUNDLE


def digests(folder) -> dict[str, str]:
    """SHA-256 of every file under a folder, by relative path."""
    return {str(f.relative_to(folder)): V.files._sha256(f) for f in sorted(folder.rglob("*")) if f.is_file()}


def tiny_cfg(**kw) -> V.VAEConfig:
    return V.VAEConfig(width=8, dec_width=4, enc_hidden=16, **kw)


@pytest.fixture()
def bundle(tmp_path):
    """A small bundle with history and focus sets: (vae, folder, focus sets)."""
    torch.manual_seed(0)
    vae = V.VAE(tiny_cfg()).eval()
    g = torch.Generator().manual_seed(1)
    focus = [torch.randn(7, 6, generator=g), torch.randn(5, 6, generator=g)]
    folder = tmp_path / "m"
    V.save_vae(vae, folder, {"note": "test"}, history={"epochs": [{"epoch": 1}]}, focus=focus)
    return vae, folder, focus


@pytest.fixture()
def tiny_build(tmp_path, monkeypatch):
    """Dataset caches of this test under tmp_path (never the repository's build/)."""
    monkeypatch.setenv("AIFPAPER_BUILD", str(tmp_path / "build"))
    return tmp_path / "build"


# -- layout and loading ----------------------------------------------------------------------------------------
def test_shipped_bundles_verify_and_keep_their_weights():
    from aifpaper import condition

    for name, folder in condition.VAES.items():
        card = V.verify(folder)
        assert card["file"] == "model.pt" and card["members"]["model.pt"] == card["sha256"]
        assert {"focus_0.csv", "focus_1.csv", "model.pt"} <= set(card["members"]), name
        assert set(card["members"]) == {f.name for f in folder.iterdir()} - {"card.json", "manifest.json"}
    assert V.paths()["dir"] == SHIPPED and V.DEFAULT_PATH == SHIPPED / "model.pt"
    assert V.read_card()["sha256"] == "636e8dae7168f327e843ecd57340d3bccb563a17089a2259a5c018f19122024c"


def test_roundtrip_and_path_forms(bundle):
    vae, folder, focus = bundle
    card = V.verify(folder)
    assert card["focus"]["counts"] == [7, 5] and card["note"] == "test"
    assert set(card["members"]) == {"model.pt", "history.json", "focus_0.csv", "focus_1.csv"}
    for path in (folder, folder / "model.pt", folder.with_suffix(".pt")):  # three names of one bundle
        assert V.bundle(path) == folder
        loaded = V.load_vae(path).state_dict()
        assert all(torch.equal(loaded[k], v) for k, v in vae.state_dict().items())
    for a, b in zip(V.load_focus(folder), focus):
        torch.testing.assert_close(a, b, rtol=1e-6, atol=1e-6)
    assert V.read_history(folder) == {"epochs": [{"epoch": 1}]}
    assert sorted(p.name for p in folder.parent.iterdir()) == ["m"]  # no temporary folder left


def test_a_card_whose_focus_hash_does_not_match_is_refused(bundle):
    _, folder, _ = bundle
    card_path = folder / "card.json"
    card = json.loads(card_path.read_text())
    card["members"]["focus_1.csv"] = "0" * 64
    card_path.write_text(json.dumps(card))
    for load in (V.load_focus, V.load_vae, V.read_history):  # the edited card is refused by the manifest
        with pytest.raises(ValueError, match=r"m/card\.json has SHA-256 .* manifest\.json expects"):
            load(folder)
    (folder / "manifest.json").unlink()
    with pytest.raises(ValueError, match=r"m/focus_1\.csv has SHA-256 .* expects 0000000000000000"):
        V.files.write_manifest(folder)  # nor does the card pass the checks a new manifest needs


def test_an_edited_member_is_refused_naming_it(bundle):
    _, folder, _ = bundle
    f = folder / "focus_0.csv"
    text = f.read_text()
    f.write_text(text.replace(text[3], "9" if text[3] != "9" else "8", 1))  # one digit
    with pytest.raises(ValueError, match=r"m/focus_0\.csv has SHA-256"):
        V.load_focus(folder)
    f.unlink()
    with pytest.raises(FileNotFoundError, match=r"m/focus_0\.csv is missing \(a member of the bundle"):
        V.load_vae(folder)


def test_focus_sets_with_the_wrong_width_are_refused(bundle):
    """A focus file whose hash the card agrees with but whose columns do not fit the model."""
    _, folder, _ = bundle
    f = folder / "focus_0.csv"
    np.savetxt(f, np.zeros((4, 5)), delimiter=",")
    card = json.loads((folder / "card.json").read_text())
    card["members"]["focus_0.csv"] = V.files._sha256(f)
    (folder / "card.json").write_text(json.dumps(card))
    (folder / "manifest.json").unlink()
    V.files.write_manifest(folder)  # a forger who rewrites the manifest too
    with pytest.raises(ValueError, match=r"focus_0\.csv has 5 columns, but .* latent size 6"):
        V.load_focus(folder)
    with pytest.raises(ValueError, match=r"focus set 0 has shape \(4, 5\)"):
        V.save_vae(V.load_vae(folder), folder.parent / "n", {}, focus=[torch.zeros(4, 5), torch.zeros(4, 6)])


def test_missing_bundle_messages(tmp_path):
    old = tmp_path / "old.pt"
    old.write_bytes(b"x")
    with pytest.raises(FileNotFoundError, match=r"old\.pt is a single-file checkpoint of the earlier layout"):
        V.load_vae(old)
    (tmp_path / ".gone.old-abc").mkdir()
    with pytest.raises(FileNotFoundError, match=r"gone is missing \(an interrupted replacement left .*\.gone\.old-abc"):
        V.load_focus(tmp_path / "gone")


# -- writing as a unit -----------------------------------------------------------------------------------------
@pytest.mark.parametrize("where", ["model", "focus", "card"])
def test_a_kill_while_writing_leaves_the_previous_bundle(where, bundle, monkeypatch):
    vae, folder, focus = bundle
    before = digests(folder)
    target = {"model": (V.files, "save_checkpoint"), "focus": (V.files, "_write_focus"),
              "card": (V.files, "_write_json")}[where]  # fmt: skip
    real = getattr(*target)

    def dies(*a, **k):
        if where != "card" or str(a[0]).endswith("card.json"):
            raise KeyboardInterrupt
        return real(*a, **k)

    monkeypatch.setattr(*target, dies)
    other = V.VAE(tiny_cfg()).eval()
    with pytest.raises(KeyboardInterrupt):
        V.save_vae(other, folder, {"note": "new"}, history={"epochs": []}, focus=[f + 1 for f in focus])
    assert digests(folder) == before
    assert sorted(p.name for p in folder.parent.iterdir()) == ["m"]
    V.load_vae(folder), V.load_focus(folder)


def test_a_new_bundle_replaces_the_old_one_whole(bundle):
    _, folder, focus = bundle
    other = V.VAE(tiny_cfg()).eval()
    card = V.save_vae(other, folder, {"note": "new"})  # no history, no focus sets this time
    assert set(card["members"]) == {"model.pt"} and {f.name for f in folder.iterdir()} == {
        "model.pt",
        "card.json",
        "manifest.json",
    }
    with pytest.raises(FileNotFoundError, match="lists none"):
        V.load_focus(folder)
    V.save_focus(focus, [1.0, 2.0], folder)  # focus sets alone: a new bundle again, the weights copied
    assert V.verify(folder)["focus"]["radius_px"] == [1.0, 2.0] and V.verify(folder)["sha256"] == card["sha256"]


def test_never_replaces_a_folder_that_is_not_a_bundle_or_nests_in_one(bundle, tmp_path):
    vae, folder, _ = bundle
    (tmp_path / "notes.txt").write_text("keep me")
    with pytest.raises(ValueError, match=r"is not a VAE bundle \(no card\.json\)"):
        V.save_vae(vae, tmp_path, {})
    with pytest.raises(ValueError, match=r"inside the bundle .*/m; write it elsewhere"):
        V.save_vae(vae, folder / "inner.pt", {})
    assert (tmp_path / "notes.txt").read_text() == "keep me" and not (folder / "inner").exists()


# -- training ----------------------------------------------------------------------------------------------------
def test_small_trainings_give_distinct_focus_sets():
    frames = dataset.collect(dataset.DatasetConfig(n_frames=200, seed=7), cache=False, progress=False)
    vae = V.VAE(tiny_cfg()).eval()
    sets, radii = V.build_focus_sets(vae, frames)  # target 500 frames of 200
    assert 20 <= len(sets[0]) < 40 and 20 <= len(sets[1]) < 40 and max(radii) < 16
    assert not torch.equal(sets[0], sets[1])
    uncapped, _ = V.build_focus_sets(vae, frames, max_fraction=1.0)  # the old rule: every frame in every set
    assert torch.equal(uncapped[0], uncapped[1]) and len(uncapped[0]) == 200


def test_train_out_into_data_never_touches_the_shipped_bundles(tmp_path, tiny_build, capsys):
    data = tmp_path / "data"
    shutil.copytree(SHIPPED, data / "ideal")
    before = digests(data)
    for out in (data / "exp.pt", tmp_path / "exp2"):  # beside the shipped bundle, and anywhere else
        assert cli.main(["train", "--frames", "200", "--epochs", "1", "--out", str(out)]) == 0
        folder = V.bundle(out)
        assert f"saved the bundle {folder}" in capsys.readouterr().out
        card = V.verify(folder)
        assert set(card) >= set(V.read_card()) - set(V.CARRIED_CARD_FIELDS)
        focus = V.load_focus(folder)
        assert len(focus) == 2 and not torch.equal(focus[0], focus[1])
        V.load_vae(folder, expect_arch="compact", expect_latent=6)
    assert digests(data) == {**before, **{k: v for k, v in digests(data).items() if k.startswith("exp/")}}
    assert sorted(p.name for p in data.iterdir()) == ["exp", "ideal"]
    for bad, why in ((data, "is not a VAE bundle"), (data / "ideal" / "x.pt", "inside the bundle")):
        assert cli.main(["train", "--frames", "200", "--epochs", "1", "--out", str(bad)]) == 2
        assert why in capsys.readouterr().err
    assert digests(data / "ideal") == {k[len("ideal/") :]: v for k, v in before.items()}


def fake_full_training(monkeypatch):
    """The full profile with its 47,000 frames cut to 200 and 1 epoch of a small network."""
    real_collect, real_train = dataset.collect, V.train

    def collect(cfg, *a, **k):
        return real_collect(dataclasses.replace(cfg, n_frames=200) if cfg.n_frames > 5000 else cfg, *a, **k)

    def train(cfg, frames, **k):
        small = dataclasses.replace(cfg, width=8, dec_width=4, enc_hidden=16, epochs=1, warmup_steps=1)
        return real_train(small, frames, **k)

    monkeypatch.setattr(dataset, "collect", collect)
    monkeypatch.setattr(workflow, "train", train)


def test_full_profile_writes_a_complete_card_then_replaces_the_bundle(tmp_path, tiny_build, monkeypatch):
    copy = tmp_path / "data" / "ideal"
    shutil.copytree(SHIPPED, copy)
    shipped = V.read_card(copy)
    fake_full_training(monkeypatch)
    vae, history, card = analysis.vae_for_profile(profiles.PROFILES["full"], bundle=copy)
    # the same fields as the shipped card, and the numerics it was trained under (cards written since they exist)
    assert set(card) - {"numerics"} == set(shipped) - {"numerics"}
    assert list(card["numerics"]) == list(numerics.FIELDS) and card["numerics"]["decoder"] == "autograd (training)"
    assert all(card[k] == shipped[k] for k in V.CARRIED_CARD_FIELDS)
    assert card["dataset"]["train"]["n_frames"] == 200 and card["epochs_run"] == 1
    assert set(card["mean_intention"]) == set(shipped["mean_intention"]) == {"focus_0", "focus_1"}
    assert set(card["mean_intention"]["focus_0"]) == set(shipped["mean_intention"]["focus_0"])
    assert set(card["validation"]) == set(shipped["validation"]) and set(card["focus"]) == set(shipped["focus"])
    assert V.verify(copy) == card and card["sha256"] != shipped["sha256"]
    assert set(card["members"]) == set(shipped["members"])
    V.load_vae(copy), V.load_focus(copy), V.read_history(copy), V.read_recon(copy)
    assert sorted(p.name for p in copy.parent.iterdir()) == ["ideal"]


def test_full_profile_interrupted_leaves_the_shipped_bundle(tmp_path, tiny_build, monkeypatch):
    copy = tmp_path / "data" / "ideal"
    shutil.copytree(SHIPPED, copy)
    before = digests(copy)
    fake_full_training(monkeypatch)

    def dies(*a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr(V.files, "_write_focus", dies)  # killed with the new weights already written
    with pytest.raises(KeyboardInterrupt):
        analysis.vae_for_profile(profiles.PROFILES["full"], bundle=copy)
    assert digests(copy) == before and sorted(p.name for p in copy.parent.iterdir()) == ["ideal"]
