"""Bundle manifests: manifest.json, written last, holds the SHA-256 of every member of a bundle, card.json
included, and every reader refuses a bundle whose manifest is missing or disagrees with a file, naming it.

Covers: save_vae and save_focus write the manifest last; the shipped bundles carry one that checks out; a
flipped byte in card.json, a forged card field (valid JSON), a deleted manifest and an edited manifest are
each refused by every reader with one line naming the file and the fix; an untouched copy loads; and
write_manifest vouches only for a bundle whose card checks out."""

import json
import re
import shutil
from pathlib import Path

import pytest
import torch

from aifpaper import vae as V
from aifpaper.vae import files

SHIPPED = V.DEFAULT_BUNDLE
READERS = {
    "read_card": V.read_card,
    "verify": V.verify,
    "load_vae": V.load_vae,
    "load_focus": V.load_focus,
    "read_history": V.read_history,
    "read_recon": V.read_recon,
}


def shipped_bundles() -> list[Path]:
    return sorted(d for d in V.DATA.iterdir() if (d / "card.json").is_file())


@pytest.fixture()
def copy(tmp_path) -> Path:
    """A copy of the shipped ideal bundle (every member: model, card, history, recon, focus sets, manifest)."""
    d = tmp_path / "ideal"
    shutil.copytree(SHIPPED, d)
    return d


def manifest(folder: Path) -> dict:
    return json.loads((folder / "manifest.json").read_text())


def refused_by_every_reader(folder: Path, pattern: str) -> None:
    """Every reader of a bundle raises one ValueError, on one line, matching `pattern` and giving the fix."""
    for name, read in READERS.items():
        with pytest.raises(ValueError, match=pattern) as err:
            read(folder)
        assert "\n" not in str(err.value) and "aifpaper train" in str(err.value), name


# -- writing ---------------------------------------------------------------------------------------------------
def test_save_vae_writes_the_manifest_last_over_every_member(tmp_path, monkeypatch):
    written, real = [], files._write_json
    monkeypatch.setattr(files, "_write_json", lambda path, obj: written.append(Path(path).name) or real(path, obj))
    vae = V.VAE(V.VAEConfig(width=8, dec_width=4, enc_hidden=16)).eval()
    focus = [torch.randn(5, 6), torch.randn(4, 6)]
    folder = tmp_path / "m"
    V.save_vae(vae, folder, {"note": "test"}, history={"epochs": [{"epoch": 1}]}, focus=focus)
    assert written == ["history.json", "card.json", "manifest.json"]
    m = manifest(folder)
    assert set(m) == {"format", "members", "sha256"} and m["format"] == files.MANIFEST_FORMAT == 1
    assert m["members"] == {f.name: files._sha256(f) for f in sorted(folder.iterdir()) if f.name != "manifest.json"}
    assert set(m["members"]) == {"card.json", "model.pt", "history.json", "focus_0.csv", "focus_1.csv"}
    written.clear()
    V.save_focus([f + 1 for f in focus], [1.0, 2.0], folder)  # a new bundle: a new card, a new manifest
    assert written[-2:] == ["card.json", "manifest.json"]
    assert manifest(folder)["members"]["card.json"] == files._sha256(folder / "card.json")
    assert V.verify(folder)["focus"]["radius_px"] == [1.0, 2.0]


@pytest.mark.parametrize("folder", shipped_bundles(), ids=lambda d: d.name)
def test_shipped_bundles_carry_a_manifest_that_checks_out(folder):
    m = manifest(folder)
    assert m["format"] == 1
    assert set(m["members"]) == {f.name for f in folder.iterdir()} - {"manifest.json"}
    card = V.verify(folder)
    assert m["members"] == {**card["members"], "card.json": files._sha256(folder / "card.json")}
    before = (folder / "manifest.json").read_bytes()
    assert files.write_manifest(folder) == m and (folder / "manifest.json").read_bytes() == before  # kept as is


def test_an_untouched_copy_loads(copy):
    assert V.read_card(copy) == V.read_card(SHIPPED)
    vae = V.load_vae(copy, expect_arch="compact", expect_latent=6)
    assert all(torch.equal(a, b) for a, b in zip(vae.state_dict().values(), V.load_vae().state_dict().values()))
    assert all(torch.equal(a, b) for a, b in zip(V.load_focus(copy), V.load_focus()))
    assert V.read_history(copy) == V.read_history() and set(V.read_recon(copy)) == set(V.read_recon())


# -- the card ----------------------------------------------------------------------------------------------------
def test_a_flipped_byte_in_the_card_is_refused_naming_it(copy):
    card = copy / "card.json"
    data = bytearray(card.read_bytes())
    i = data.index(b'"validation"') + 3  # a byte inside a key: the JSON may still parse, or not
    data[i] ^= 0x01
    card.write_bytes(bytes(data))
    at = re.escape(str(copy))
    refused_by_every_reader(copy, rf"{at}/card\.json has SHA-256 .*, but the bundle's manifest\.json expects")


@pytest.mark.parametrize("field", ["validation", "focus.radius_px", "description"])
def test_a_forged_card_field_is_refused_naming_the_card(field, copy):
    card = json.loads((copy / "card.json").read_text())
    head, _, leaf = field.rpartition(".")
    where = card[head] if head else card
    where[leaf] = {"forged": True} if field == "validation" else [3.0, 3.0] if leaf == "radius_px" else "forged"
    (copy / "card.json").write_text(json.dumps(card, indent=1) + "\n")  # valid JSON, member hashes untouched
    refused_by_every_reader(copy, r"ideal/card\.json has SHA-256 .*manifest\.json expects")


def test_a_card_whose_member_hashes_disagree_with_the_manifest_is_refused(copy):
    """A manifest that vouches for the card's bytes, but the card lists other hashes (only a hand-made
    manifest can do that): the card's own list is checked against the manifest."""
    card = json.loads((copy / "card.json").read_text())
    card["members"]["focus_1.csv"] = "0" * 64
    (copy / "card.json").write_text(json.dumps(card))
    files._write_manifest(copy, {**manifest(copy)["members"], "card.json": files._sha256(copy / "card.json")})
    V.read_card(copy)  # the card is the one the manifest names
    with pytest.raises(ValueError, match=r"ideal/card\.json and the bundle's manifest\.json disagree .*focus_1\.csv"):
        V.load_vae(copy)


# -- the manifest ------------------------------------------------------------------------------------------------
def test_a_missing_manifest_is_refused_with_the_fix(copy):
    (copy / "manifest.json").unlink()
    at = re.escape(str(copy))
    refused_by_every_reader(copy, rf"manifest {at}/manifest\.json is missing.*write_manifest\('{at}'\)")
    files.write_manifest(copy)  # the files are the shipped ones: vouch for them again
    V.load_vae(copy), V.load_focus(copy)


def _rewrite(folder: Path, edit, checksum: bool) -> None:
    m = manifest(folder)
    edit(m)
    if checksum:
        m["sha256"] = files._manifest_digest(m)
    (folder / "manifest.json").write_text(json.dumps(m, indent=1))


EDITS = {
    "a hash changed": (lambda m: m["members"].update({"model.pt": "f" * 64}), False, r"fails its own checksum"),
    "a member dropped": (lambda m: m["members"].pop("focus_1.csv"), False, r"fails its own checksum"),
    "a hash changed, checksum redone": (
        lambda m: m["members"].update({"model.pt": "f" * 64}),
        True,
        r"ideal/model\.pt has SHA-256 636e8dae7168f327\.\.\., but the bundle's manifest\.json expects ffffffff",
    ),
    "another format": (lambda m: m.update({"format": 2}), True, r"has format 2, but this version reads format 1"),
    "format true": (lambda m: m.update({"format": True}), True, r"has format True"),
    "a path outside": (lambda m: m["members"].update({"../x": "0" * 64}), True, r"manifest\.json is malformed"),
    "no card": (lambda m: m["members"].pop("card.json"), True, r"manifest\.json is malformed"),
    "not hex": (lambda m: m["members"].update({"model.pt": "xyz"}), True, r"manifest\.json is malformed"),
}


@pytest.mark.parametrize("edit", list(EDITS))
def test_an_edited_manifest_is_refused_naming_the_file(edit, copy):
    change, checksum, pattern = EDITS[edit]
    _rewrite(copy, change, checksum)
    refused_by_every_reader(copy, pattern)


@pytest.mark.parametrize("text", [b"{", b"\xff\xfe", b"[1, 2]"])
def test_an_unreadable_manifest_is_refused_naming_it(text, copy):
    (copy / "manifest.json").write_bytes(text)
    at = re.escape(str(copy))
    refused_by_every_reader(copy, rf"manifest {at}/manifest\.json (is unreadable|has format None)")


def test_a_member_the_manifest_names_must_exist(copy):
    (copy / "recon.npz").unlink()
    for read in READERS.values():
        with pytest.raises(FileNotFoundError, match=r"ideal/recon\.npz is missing \(a member of the bundle"):
            read(copy)


# -- write_manifest ------------------------------------------------------------------------------------------------
def test_write_manifest_vouches_only_for_a_bundle_whose_card_checks_out(copy):
    (copy / "manifest.json").unlink()
    focus = copy / "focus_0.csv"
    good = focus.read_bytes()
    focus.write_bytes(good.replace(b"1", b"2", 1))
    with pytest.raises(ValueError, match=r"ideal/focus_0\.csv has SHA-256 .*, but its card card\.json expects"):
        files.write_manifest(copy)
    assert not (copy / "manifest.json").exists()
    focus.write_bytes(good)
    m = files.write_manifest(copy)
    assert m == manifest(SHIPPED)  # the same files give the shipped manifest, byte for byte in content
    (copy / "card.json").write_text((copy / "card.json").read_text() + " ")  # the card edited after
    with pytest.raises(ValueError, match=r"write_manifest: .*manifest\.json exists and fails .*card\.json has SHA"):
        files.write_manifest(copy)


def test_write_manifest_needs_a_bundle(tmp_path):
    with pytest.raises(FileNotFoundError, match=r"bundle .*nothere is missing"):
        files.write_manifest(tmp_path / "nothere")
    (tmp_path / "empty").mkdir()
    with pytest.raises(FileNotFoundError, match=r"model card .*empty/card\.json is missing"):
        files.write_manifest(tmp_path / "empty")
