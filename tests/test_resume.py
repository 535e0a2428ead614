"""Tests of resumable VAE training (aifpaper.vae.train with out_dir and resume): a run stopped after k epochs
and resumed gives the weights and history of the run done at once, bit for bit; a state from another config
or other frames, or a damaged one, is refused with a clear error; the state is written atomically; and the
`aifpaper train --resume` command line."""

from __future__ import annotations

import dataclasses

import pytest
import torch

from aifpaper import cli
from aifpaper import vae as V
from aifpaper.dataset import DatasetConfig, collect
from aifpaper.vae.train import CHECKPOINT, STATE, load_train_state, save_train_state
from aifpaper.vae.workflow import state_folder

torch.set_num_threads(1)

LOSSES = (
    "train_loss",
    "train_recon",
    "train_kl",
    "val_loss",
    "val_recon",
    "val_kl",
    "val_err_mean",
    "val_err_p95",
    "lr",
)
"""The history columns that must agree between a run done at once and a resumed one (not "seconds")."""


def tiny_cfg(**kw) -> V.VAEConfig:
    """A compact network small enough to train 3 epochs on 240 frames in about a second; warm-up and a cosine
    schedule, so that a resume restoring the wrong optimizer step would show in the lr column."""
    base = {"epochs": 3, "batch_size": 32, "warmup_steps": 4, "lr_schedule": "cosine"}
    return V.VAEConfig(width=4, dec_width=2, enc_hidden=16, **(base | kw))


@pytest.fixture(scope="module")
def frames():
    return collect(DatasetConfig(n_frames=240, seed=4242), cache=False, progress=False)


@pytest.fixture(scope="module")
def at_once(frames, tmp_path_factory):
    """(vae, history, out_dir) of the 3 epochs run in one go, by resume=True on an empty folder."""
    out = tmp_path_factory.mktemp("at_once")
    vae, history = V.train(tiny_cfg(), frames, progress=False, out_dir=out, resume=True)
    return vae, history, out


@pytest.fixture()
def stopped(frames, tmp_path):
    """The out_dir of the same run stopped after epoch 1."""
    V.train(tiny_cfg(), frames, progress=False, out_dir=tmp_path, stop_after_epoch=1)
    return tmp_path


def assert_same_run(a, ha, b, hb):
    sa, sb = a.state_dict(), b.state_dict()
    assert list(sa) == list(sb)
    for k in sa:
        assert torch.equal(sa[k], sb[k]), k
    assert [r["epoch"] for r in ha["epochs"]] == [r["epoch"] for r in hb["epochs"]]
    for ra, rb in zip(ha["epochs"], hb["epochs"]):
        assert {k: ra[k] for k in LOSSES} == {k: rb[k] for k in LOSSES}
    assert (ha["recon_truth"] == hb["recon_truth"]).all() and ha["recon_val_index"] == hb["recon_val_index"]
    for e, img in ha["recon"].items():
        assert (hb["recon"][e] == img).all()


def test_resumed_training_is_bit_identical(frames, at_once, tmp_path):
    a, ha, out_a = at_once
    assert ha["stopped_early"] is False and len(ha["epochs"]) == 3 and set(ha["recon"]) == {1, 2, 3}
    # stopped after epoch 1, then after epoch 2, then resumed to the end: three invocations
    b, hb = V.train(tiny_cfg(), frames, progress=False, out_dir=tmp_path, stop_after_epoch=1)
    assert hb["stopped_early"] is True and [r["epoch"] for r in hb["epochs"]] == [1]
    assert load_train_state(tmp_path / STATE)["epoch"] == 1
    b, hb = V.train(tiny_cfg(), frames, progress=False, out_dir=tmp_path, resume=True, stop_after_epoch=2)
    assert hb["stopped_early"] is True and [r["epoch"] for r in hb["epochs"]] == [1, 2]
    first_wall = hb["wall_s"]
    b, hb = V.train(tiny_cfg(), frames, progress=False, out_dir=tmp_path, resume=True)
    assert hb["stopped_early"] is False and hb["wall_s"] > first_wall  # every session's time together
    assert_same_run(a, ha, b, hb)
    # the per-epoch checkpoint.pt is still written, and holds the final weights
    blob = torch.load(tmp_path / CHECKPOINT, weights_only=True)
    assert all(torch.equal(blob["state_dict"][k], v) for k, v in a.state_dict().items())
    # a finished run keeps its state: resuming it returns the finished model without training
    c, hc = V.train(tiny_cfg(), frames, progress=False, out_dir=out_a, resume=True)
    assert_same_run(a, ha, c, hc)
    assert hc["wall_s"] == pytest.approx(load_train_state(out_a / STATE)["elapsed_s"], abs=0.5)


def test_without_resume_an_old_state_is_replaced(frames, at_once, stopped):
    a, ha, _ = at_once
    b, hb = V.train(tiny_cfg(), frames, progress=False, out_dir=stopped)  # starts over from epoch 1
    assert_same_run(a, ha, b, hb)
    assert load_train_state(stopped / STATE)["epoch"] == 3


def test_max_minutes_counts_this_invocation_only(frames, at_once, tmp_path):
    a, ha, _ = at_once
    walls = []
    for epoch in (1, 2, 3):  # a limit shorter than an epoch: one epoch per invocation
        b, hb = V.train(tiny_cfg(), frames, progress=False, out_dir=tmp_path, resume=True, max_minutes=1e-9)
        assert len(hb["epochs"]) == epoch and hb["stopped_early"] is (epoch < 3)
        walls.append(hb["wall_s"])
    assert walls == sorted(walls)
    assert_same_run(a, ha, b, hb)
    with pytest.raises(ValueError, match="max_minutes = 0 "):
        V.train(tiny_cfg(), frames, progress=False, max_minutes=0)
    with pytest.raises(ValueError, match="resume=True needs out_dir"):
        V.train(tiny_cfg(), frames, progress=False, resume=True)


def test_a_resume_at_its_last_epoch_trains_nothing_and_returns_the_state(frames, stopped):
    """Stopped after epoch 1; resumed with stop_after_epoch=1: no epoch runs, the model is the state's own."""
    saved = load_train_state(stopped / STATE)
    b, hb = V.train(tiny_cfg(), frames, progress=False, out_dir=stopped, resume=True, stop_after_epoch=1)
    assert [r["epoch"] for r in hb["epochs"]] == [1] and hb["stopped_early"] is True and 1 in hb["recon"]
    for k, v in b.state_dict().items():
        assert torch.equal(v, saved["model"][k]), k
    assert load_train_state(stopped / STATE)["epoch"] == 1  # untouched
    c, hc = V.train(tiny_cfg(), frames, progress=False, out_dir=stopped, resume=True, stop_after_epoch=2)
    assert [r["epoch"] for r in hc["epochs"]] == [1, 2] and hc["stopped_early"] is True


@pytest.mark.parametrize(
    "change, match",
    [
        ({"cfg": {"epochs": 4}}, r"another VAEConfig \(epochs: 3 there, 4 now\)"),
        ({"cfg": {"lr": 2e-3, "seed": 1}}, r"another VAEConfig \(lr: 0.001 there, 0.002 now; seed: 0 there, 1 now\)"),
        ({"pixel": True}, r"other training frames \(SHA-256 [0-9a-f]{12}\.\.\. there, SHA-256 [0-9a-f]{12}\.\.\. now"),
        ({"val": True}, r"other validation frames, frames_val \(none given there, SHA-256"),
        ({"n_recon": 4}, "n_recon = 8, not 4"),
    ],
)
def test_resume_of_another_run_is_refused(frames, stopped, change, match):
    before = (stopped / STATE).read_bytes()
    cfg = tiny_cfg(**change.get("cfg", {}))
    data, val = frames, None
    if change.get("pixel"):
        images = frames.images.copy()
        images[17, 1, 5, 5] ^= 1  # one bit of one pixel
        data = dataclasses.replace(frames, images=images)
    if change.get("val"):
        val = frames.subset(slice(0, 40))  # the same training frames, but validation frames given
    with pytest.raises(ValueError, match=match) as err:
        V.train(cfg, data, val, progress=False, out_dir=stopped, resume=True, n_recon=change.get("n_recon", 8))
    assert str(stopped / STATE) in str(err.value) and "without resume to start over" in str(err.value)
    assert (stopped / STATE).read_bytes() == before  # refused before any training


def test_damaged_state_is_refused_clearly(frames, stopped):
    path = stopped / STATE
    good = path.read_bytes()
    damaged = {
        "truncated": good[: len(good) // 2],
        "empty": b"",
        "not a torch file": b"not a torch file\n" * 10,
    }
    for what, blob in damaged.items():
        path.write_bytes(blob)
        with pytest.raises(ValueError, match=r"is unreadable \(.*\): it is truncated or damaged; delete it") as err:
            V.train(tiny_cfg(), frames, progress=False, out_dir=stopped, resume=True)
        assert str(path) in str(err.value) and "\n" not in str(err.value), what
    torch.save({"weights": torch.zeros(3)}, path)  # a torch file, but not a training state
    with pytest.raises(ValueError, match="is not a training state of format 1"):
        load_train_state(path)
    state = torch.load(stopped / CHECKPOINT, weights_only=True) | {"format": 1}
    torch.save(state, path)
    with pytest.raises(ValueError, match=r"lacks the fields \['epoch'"):
        load_train_state(path)


def test_state_is_written_atomically(frames, stopped, monkeypatch):
    path = stopped / STATE
    before = path.read_bytes()
    real_save = torch.save

    def dies_half_way(obj, f, *a, **k):
        """torch.save that is killed half-way through writing a training state."""
        if "train_state" in str(f):
            real_save(obj, f, *a, **k)
            with open(f, "r+b") as fh:
                fh.truncate(len(before) // 2)
            raise KeyboardInterrupt
        return real_save(obj, f, *a, **k)

    monkeypatch.setattr(torch, "save", dies_half_way)
    with pytest.raises(KeyboardInterrupt):
        save_train_state(path, {"format": 1})
    assert path.read_bytes() == before
    assert sorted(p.name for p in stopped.iterdir()) == sorted([STATE, CHECKPOINT])  # no partial file left
    with pytest.raises(KeyboardInterrupt):  # killed while writing epoch 2's state
        V.train(tiny_cfg(), frames, progress=False, out_dir=stopped, resume=True)
    assert path.read_bytes() == before and len(list(stopped.iterdir())) == 2
    monkeypatch.setattr(torch, "save", real_save)
    assert load_train_state(path)["epoch"] == 1


# -- the command line ------------------------------------------------------------------------------------------
def test_cli_train_resume(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("AIFPAPER_BUILD", str(tmp_path / "build"))
    monkeypatch.setenv("COLUMNS", "400")  # --help on one line per option: no path broken across lines
    out = tmp_path / "exp"
    state = state_folder(out)
    assert state.parent == tmp_path / "build" / "train" and state.name.startswith("exp-")
    with pytest.raises(SystemExit):
        cli.main(["train", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "--resume" in text and "--max-minutes" in text and "<bundle name>-<hash of its path>" in text
    assert str(tmp_path / "build" / "train") in text
    base = ["train", "--frames", "200", "--epochs", "2", "--out", str(out)]
    # a limit shorter than one epoch: the bundle of epoch 1 is written and the state kept
    assert cli.main([*base, "--max-minutes", "1e-9"]) == 0
    printed = capsys.readouterr().out
    assert f"saved the bundle {out}" in printed
    assert "stopped after epoch 1 of 2 (--max-minutes, --stop-after-epoch)" in printed
    assert str(state) in printed and (state / STATE).is_file()
    card = V.verify(out)
    assert card["epochs_run"] == 1 and card["stopped_early"] is True
    # other options do not resume it
    assert cli.main(["train", "--frames", "200", "--epochs", "3", "--out", str(out), "--resume"]) == 2
    assert "epochs: 2 there, 3 now" in capsys.readouterr().err
    assert cli.main(["train", "--calibrated", "--resume"]) == 2
    assert "not to --calibrated" in capsys.readouterr().err
    # the same options with --resume finish the run; the finished run deletes its state
    assert cli.main([*base, "--resume"]) == 0
    assert "stopped after" not in capsys.readouterr().out
    card = V.verify(out)
    assert card["epochs_run"] == 2 and card["stopped_early"] is False
    assert [r["epoch"] for r in V.read_history(out)["epochs"]] == [1, 2]
    assert not state.exists() and sorted(p.name for p in tmp_path.iterdir()) == ["build", "exp"]
