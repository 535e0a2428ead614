"""Small fixes of an adversarial review, and tests that pin behaviour hand mutations would change.

Fixes: `trial PRESET` keeps the preset's own condition; a bad integer option is one line; render() refuses NaN
and infinite positions and angles and non-positive radii; the notebook filter strips a notebook with a lone
surrogate, a byte-order mark or deep nesting (or fails loudly). Pinned: the stall threshold and its boundary
(calibration.stall_fraction), the fused kernel's need for FMA, rounding (not truncation) to uint8, every part
of the sweep cache key."""

import inspect
import json
import math
import subprocess
import sys
import threading
from pathlib import Path

import numpy as np
import pytest
import torch
from _logs import make_log

from aifpaper import calibration as cal
from aifpaper import camera, cli, dataset, env, numerics, sweep, trial
from aifpaper import render as R
from aifpaper.plumbing import nbstrip
from aifpaper.vae import fused
from aifpaper.vae.train import reconstruct

ROOT = Path(__file__).resolve().parent.parent
NOTEBOOK = sorted((ROOT / "notebooks").glob("[0-9][0-9]_*.ipynb"))[2]
FILTER = [sys.executable, "-I", "aifpaper/plumbing/nbstrip.py"]  # as .git/config names it (make hooks)


# -- trial: the preset's own condition ---------------------------------------------------------------------
def _condition_used(argv, monkeypatch) -> str:
    """The condition whose model `aifpaper trial` would load (the run stops there)."""
    seen = []

    def model(path, condition):
        seen.append(condition)
        raise ValueError("stop here")

    monkeypatch.setattr(cli, "_model", model)
    assert cli.main(argv) == 2
    return seen[0]


@pytest.mark.parametrize(
    "argv, condition",
    [(["trial", "three_focus_red"], "ideal3"), (["trial", "three_cycle"], "ideal3"),
     (["trial", "focus_moving"], "thesis"), (["trial", "focus_moving", "--condition", "ideal"], "ideal"),
     (["trial", "three_focus_red", "--condition", "thesis3"], "thesis3")],
)  # fmt: skip
def test_trial_keeps_the_presets_condition_unless_told(argv, condition, monkeypatch, capsys):
    assert _condition_used(argv, monkeypatch) == condition
    capsys.readouterr()


def test_trial_three_focus_red_runs_by_default(capsys):
    # once: "the VAE models 2 objects but the scenes have K = 3 balls" (--condition defaulted to thesis)
    assert cli.main(["trial", "three_focus_red", "--length", "2"]) == 0
    assert json.loads(capsys.readouterr().out)["steps"] == 2


# -- bad integers: one line -------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "argv, message",
    [(["trial", "focus_moving", "--seed", "1.5"], "trial --seed = '1.5' is not an integer (valid: an integer in "
                                                  "[0, 2^63 - 1])"),
     (["trial", "focus_moving", "--length", "2e3"], "trial --length = '2e3' is not an integer (valid: an integer "
                                                    ">= 1 (agent steps))"),
     (["trial", "focus_moving", "--seed", "x", "--length", "3"], "trial --seed = 'x' is not an integer (valid: an "
                                                                  "integer in [0, 2^63 - 1])"),
     (["collect", "--frames", "ten"], "collect --frames = 'ten' is not an integer (valid: an integer >= 1)"),
     (["collect", "--seed", "0.5"], "collect --seed = '0.5' is not an integer (valid: an integer >= 0)"),
     (["reproduce", "--jobs", "2.0"], "reproduce --jobs = '2.0' is not an integer (valid: an integer >= 1)")],
)  # fmt: skip
def test_a_bad_integer_is_one_line(argv, message, capsys, monkeypatch):
    # once: argparse's usage (four lines) and "invalid int value"
    for name in ("_trial", "_collect", "_reproduce"):
        monkeypatch.setattr(cli, name, lambda args: pytest.fail("the command ran with a bad integer"))
    assert cli.main(argv) == 2
    captured = capsys.readouterr()
    assert captured.err == f"aifpaper: error: {message}\n" and captured.out == ""


def test_good_integers_still_parse():
    args = cli.parser().parse_args(["trial", "focus_moving", "--seed", "12", "--length", " 7 "])
    assert (args.seed, args.length) == (12, 7) and type(args.seed) is int
    assert cli.parser().parse_args(["collect"]).frames == 47_000


# -- render: finite positions and angles, positive radii ----------------------------------------------------
def _scene(**change):
    kw = {"pos": torch.tensor([[(4.0, 0.5, 1.0), (5.0, -1.0, 1.5)]] * 3, dtype=torch.float64),
          "pitch": torch.zeros(3), "yaw": torch.zeros(3), "radius": torch.tensor([0.5, 0.4]),
          "color": torch.tensor([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]), "background": 0.8}  # fmt: skip
    for name, (index, value) in change.items():
        kw[name] = kw[name].clone()
        kw[name][index] = value
    return kw


@pytest.mark.parametrize(
    "change, message",
    [({"pos": ((1, 1, 2), math.nan)}, "render: pos[1, 1] of ball 1 = (5.0, -1.0, nan) is not finite (valid: 3 "
                                      "finite numbers, world units)"),
     ({"pos": ((2, 0, 0), math.inf)}, "render: pos[2, 0] of ball 0 = (inf, 0.5, 1.0) is not finite"),
     ({"pos": ((0, 1, 1), -math.inf)}, "render: pos[0, 1] of ball 1 = (5.0, -inf, 1.5) is not finite"),
     ({"radius": (1, -0.5)}, "render: radius of ball 1 = -0.5 is outside the valid range (0, inf) world units"),
     ({"radius": (0, 0.0)}, "render: radius of ball 0 = 0.0 is outside the valid range (0, inf) world units"),
     ({"radius": (0, math.nan)}, "render: radius of ball 0 = nan is outside the valid range"),
     ({"radius": (1, math.inf)}, "render: radius of ball 1 = inf is outside the valid range"),
     ({"pitch": (2, math.nan)}, "render: pitch[2] = nan is not finite (valid: finite degrees)"),
     ({"yaw": (0, math.inf)}, "render: yaw[0] = inf is not finite (valid: finite degrees)"),
     ({"color": ((1, 2), 1.5)}, "render: color of ball 1 = (0.0, 0.0, 1.5) is outside the valid range: 3 numbers "
                                "in [0, 1]"),
     ({"color": ((0, 0), math.nan)}, "render: color of ball 0 = (nan, 0.0, 0.0) is outside the valid range")],
)  # fmt: skip
def test_render_refuses_what_it_cannot_draw(change, message):
    # once: NaN and infinite positions and negative radii gave an image without a word
    with pytest.raises(ValueError) as err:
        R.render(**_scene(**change))
    assert str(err.value).startswith(message), str(err.value)
    with pytest.raises(ValueError, match="ball|pitch|yaw"):  # numpy input too
        R.render(**{k: v.numpy() if isinstance(v, torch.Tensor) else v for k, v in _scene(**change).items()})


def test_render_still_draws_valid_scenes():
    img = R.render(**_scene())
    assert img.shape == (3, 3, 32, 32) and bool(((img >= 0) & (img <= 1)).all())
    far = R.render(**_scene(pos=((0, 0, 0), 1e6)))  # finite, beyond the far plane: not drawn
    assert far.shape == img.shape


# -- the notebook filter, run as git runs it ---------------------------------------------------------------
def _executed(nb: dict) -> dict:
    """The committed notebook as the lab saves it after a run: outputs, counts, metadata. Its cell 1 is code."""
    nb = json.loads(json.dumps(nb))
    assert nb["cells"][1]["cell_type"] == "code"
    for i, cell in enumerate(c for c in nb["cells"] if c["cell_type"] == "code"):
        cell["execution_count"] = i + 1
        cell["outputs"] = [{"output_type": "stream", "name": "stdout", "text": ["hello\n"]}]
        cell["metadata"]["scrolled"] = True
    nb["metadata"]["widgets"] = {"state": {}}
    return nb


def _filter(data: bytes) -> subprocess.CompletedProcess:
    return subprocess.run(FILTER, cwd=ROOT, input=data, capture_output=True, timeout=120)


def _committed() -> tuple[str, dict]:
    text = NOTEBOOK.read_text(encoding="utf-8")
    return text, json.loads(text)


def test_filter_strips_a_lone_surrogate():
    # once: UnicodeEncodeError, and git stored the notebook unstripped
    text, nb = _committed()
    run = _executed(nb)
    run["cells"][0]["source"] = ["x = '\ud800'\n"]
    run["cells"][1]["outputs"][0]["text"] = ["\udfff\n"]  # in an output: goes
    out = _filter(json.dumps(run).encode("ascii"))  # json.dumps writes them as the escapes \ud800, \udfff
    assert out.returncode == 0 and out.stderr == b""
    stripped = out.stdout.decode("utf-8")  # strict: valid UTF-8
    assert "\"x = '\\ud800'\\n\"" in stripped and "udfff" not in stripped
    back = json.loads(stripped)
    assert back["cells"][0]["source"] == ["x = '\ud800'\n"]
    assert all(c.get("outputs", []) == [] for c in back["cells"])
    assert nbstrip.strip(stripped) == stripped  # a committed form passes through unchanged
    nb["cells"][0]["source"] = ["x = '\ud800'\n"]
    assert json.loads(stripped) == json.loads(json.dumps(nb))  # nothing else changed


def test_filter_keeps_bytes_that_are_not_utf8():
    # as before the fixes: a byte that is not UTF-8 (Latin-1 \xe9) comes back as that byte, not as an escape
    run = _executed(_committed()[1])
    run["cells"][0]["source"] = ["# cafXYZ\n"]
    out = _filter(json.dumps(run).encode().replace(b"XYZ", b"\xe9"))
    assert out.returncode == 0 and b'"# caf\xe9\\n"' in out.stdout and b"hello" not in out.stdout


def test_filter_strips_a_byte_order_mark():
    # once: json.loads refused the BOM and the filter passed the notebook through unstripped
    text, nb = _committed()
    out = _filter(b"\xef\xbb\xbf" + json.dumps(_executed(nb), ensure_ascii=False).encode())
    assert out.returncode == 0 and out.stdout.decode("utf-8") == text
    assert nbstrip.strip("\ufeff" + text) == text


def _deep_output(levels: int) -> bytes:
    """An executed notebook whose first output holds a JSON value nested `levels` deep."""
    run = _executed(_committed()[1])
    run["cells"][1]["outputs"] = [{"output_type": "display_data", "data": {"application/json": "DEEP"}, "metadata": {}}]
    text = json.dumps(run, ensure_ascii=False)
    return text.replace('"DEEP"', "[" * levels + "0" + "]" * levels).encode()


@pytest.mark.parametrize("levels", [5_000, 90_000])
def test_filter_strips_deep_nesting(levels):
    # once: RecursionError (the parser stops near 1,000 levels), and git stored the notebook unstripped
    out = _filter(_deep_output(levels))
    assert out.returncode == 0 and out.stderr == b"" and out.stdout.decode("utf-8") == _committed()[0]


def test_filter_fails_loudly_where_it_cannot_parse():
    out = _filter(_deep_output(nbstrip.DEPTH + 10))
    assert out.returncode == 1 and out.stdout == b""
    err = out.stderr.decode()
    assert err == "nbstrip: error: the notebook nests deeper than 100,000 levels: it cannot be stripped\n"


def test_strip_in_process_restores_the_limits():
    limit, stack = sys.getrecursionlimit(), threading.stack_size()
    assert nbstrip.strip(_deep_output(3_000).decode()) == _committed()[0]
    with pytest.raises(RecursionError):
        nbstrip.strip(_deep_output(nbstrip.DEPTH + 10).decode())
    assert (sys.getrecursionlimit(), threading.stack_size()) == (limit, stack)


def test_git_stores_the_stripped_notebook_or_nothing(tmp_path):
    """In a scratch repository with the filter as `make hooks` installs it (plus `required`, which makes git
    refuse what the filter refuses): git's index holds the committed bytes, or the add fails."""

    def git(*args, check=True):
        return subprocess.run(["git", "-c", f"filter.nbstrip.clean={' '.join(FILTER[:-1])} {ROOT / FILTER[-1]}",
                               "-c", "filter.nbstrip.required=true", *args], cwd=tmp_path, capture_output=True,
                              check=check, timeout=120)  # fmt: skip

    git("init", "-q", ".")
    (tmp_path / ".gitattributes").write_text("*.ipynb filter=nbstrip\n")
    text, nb = _committed()
    cases = {"bom.ipynb": b"\xef\xbb\xbf" + json.dumps(_executed(nb)).encode(), "deep.ipynb": _deep_output(5_000)}
    for name, data in cases.items():
        (tmp_path / name).write_bytes(data)
        git("add", name)
        assert git("show", f":{name}").stdout.decode("utf-8") == text, name
    (tmp_path / "too-deep.ipynb").write_bytes(_deep_output(nbstrip.DEPTH + 10))
    refused = git("add", "too-deep.ipynb", check=False)
    assert refused.returncode != 0 and b"nests deeper than" in refused.stderr
    assert git("ls-files").stdout.decode().split() == ["bom.ipynb", "deep.ipynb"]


# -- calibration: the stall threshold (MOVING_DEG) and its boundary ------------------------------------------
def _saccade(slow: dict[int, float], n_before: int = 3, n_saccade: int = 50):
    """A static scene seen by a camera turning in yaw, refreshes at odd rows: n_before creeping refreshes
    (0.1 deg), then 0.8 deg a refresh but slow[i] deg at the saccade's refresh i, then rest; the balls lie at
    camera height, where the inferred rotation is exact to float rounding. Red is centred at the end."""
    steps = [0.1] * n_before + [slow.get(i, 0.8) for i in range(n_saccade)]
    balls = np.array([[4.0, 2.5, 1.0], [4.0, -2.5, 1.0]])  # red 32 deg to the left
    angle = np.concatenate([[0.0], np.cumsum(steps)])
    T = 2 * len(steps) + 20
    j = np.minimum((np.arange(T) + 1) // 2, len(steps))
    uv = np.array([camera.project(balls, 0.0, a) for a in angle[j]])
    return make_log(uv[:, 0], true1=uv[:, 1])


def test_moving_deg_is_0_4_and_the_default_threshold():
    assert cal.MOVING_DEG == 0.4
    for fn in (cal.stall_fraction, cal.log_stall_fractions, cal.session_stall_fractions):
        default = next(p.default for p in inspect.signature(fn).parameters.values() if p.name == "moving_deg")
        assert default == cal.MOVING_DEG, fn.__name__
    assert inspect.signature(cal.saccade_lag).parameters["min_deg"].default == cal.MOVING_DEG
    assert cal.SACCADE_PX == pytest.approx(camera.DEFAULT.f * math.tan(math.radians(0.4)), rel=1e-12)


def test_a_refresh_of_0_35_deg_is_a_stall_at_0_4_not_at_0_3():
    log = _saccade({4: 0.35, 9: 0.35, 15: 0.35})
    rot = cal.camera_motion(log)["rotation_deg"].to_numpy()
    assert np.sum(np.abs(rot - 0.35) < 1e-6) == 3  # the three slow refreshes, measured as 0.35 deg
    s = cal.stall_fraction(log, 0)  # the default: MOVING_DEG = 0.4
    assert s["n_stalls"] == 3 and s["n_refreshes"] > 3 and s["fraction"] == 3 / s["n_refreshes"]
    assert cal.stall_fraction(log, 0, moving_deg=0.3)["n_stalls"] == 0
    assert cal.stall_fraction(log, 0, moving_deg=0.3)["start"] == s["start"]


def test_a_refresh_of_exactly_the_threshold_is_no_stall():
    # the docstring: "a refresh rotating < moving_deg is a stall" (and the saccade starts at one >= moving_deg)
    log = _saccade({6: 0.5})
    motion = cal.camera_motion(log)
    at = float(motion["rotation_deg"].to_numpy()[9])  # refresh 9 = the saccade's refresh 6 (3 creep before)
    assert at == pytest.approx(0.5, abs=1e-9)
    s = cal.stall_fraction(log, 0, moving_deg=at)
    assert s["n_stalls"] == 0 and s["start"] == 2 * 3 + 1 and s["n_refreshes"] > 10
    above = cal.stall_fraction(log, 0, moving_deg=float(np.nextafter(at, np.inf)))
    assert above["n_stalls"] == 1 and above["n_refreshes"] == s["n_refreshes"]


# -- the fused kernel's ISA: AVX2 needs FMA too ---------------------------------------------------------------
AVX512_NO_FMA = {"avx512f", "avx512vl", "avx512bw", "avx512dq", "avx2"}


@pytest.mark.parametrize("native", [False, True])
@pytest.mark.parametrize("features", [{"avx2"}, {"avx2", "avx", "sse4_2"}, AVX512_NO_FMA],
                         ids=["avx2", "avx2+avx+sse4_2", "avx512-without-fma"])  # fmt: skip
def test_no_fma_no_avx2_flags(features, native):
    flags = fused.isa_flags(features=set(features), native=native)
    assert flags == () and "-mfma" not in flags and "-mavx2" not in flags
    assert fused.isa_name(flags) == "generic"
    with_fma = fused.isa_flags(features=set(features) | {"fma"}, native=native)
    assert "-mfma" in with_fma and "-mavx2" in with_fma


# -- float images in [0, 1] -> uint8: rounded, not truncated -------------------------------------------------
VALUES = np.array([0.0, 0.4 / 255, 0.6 / 255, 127.5 / 255 - 1e-6, 254.6 / 255, 0.999, 1.0], dtype=np.float32)
ROUNDED = [0, 0, 1, 127, 255, 255, 255]  # truncation: 0, 0, 0, 127, 254, 254, 255


def test_env_observation_rounds():
    assert env._to_uint8(VALUES).tolist() == ROUNDED


def test_collected_frames_round(monkeypatch):
    image = np.broadcast_to(np.resize(VALUES, 32 * 32).reshape(32, 32), (3, 32, 32)).astype(np.float32)
    drawn = torch.from_numpy(image)
    monkeypatch.setattr(dataset.Worlds, "render", lambda self: drawn.expand(self.B, -1, -1, -1).clone())
    frames = dataset._render(dataset.DatasetConfig(n_frames=2), camera.DEFAULT, progress=False)
    assert frames.images.dtype == np.uint8
    assert frames.images[1, 2].ravel()[: len(VALUES)].tolist() == ROUNDED


def test_reconstructions_round():
    class Fixed(torch.nn.Module):  # decodes every input to VALUES
        def encode(self, images):
            return (images,)

        def decode(self, z):
            return torch.from_numpy(VALUES).expand(len(z), -1)

    out = reconstruct(Fixed(), torch.zeros(2, len(VALUES)))
    assert out.dtype == np.uint8 and out.tolist() == [ROUNDED, ROUNDED]


# -- the sweep cache key: every part of it -------------------------------------------------------------------
BASE = sweep.apply(trial.presets["precision_baseline"], {"alpha": 0.3}, 0)
RECORD = numerics.record("fused", "torch", fused.kernel_record())


def _key(spec=BASE, mhash="m", source="s", record=None):
    return sweep._key(spec, mhash, source, dict(RECORD) if record is None else record)


@pytest.mark.parametrize(
    "change",
    ["seed", "alpha", "length", "condition", "target", "scene", "mhash", "source"],
)
def test_every_part_of_the_spec_and_model_is_in_the_sweep_key(change):
    import dataclasses

    other = {
        "seed": lambda: _key(spec=sweep.apply(trial.presets["precision_baseline"], {"alpha": 0.3}, 1)),
        "alpha": lambda: _key(spec=sweep.apply(trial.presets["precision_baseline"], {"alpha": 0.4}, 0)),
        "length": lambda: _key(spec=dataclasses.replace(BASE, length=BASE.length + 1)),
        "condition": lambda: _key(spec=dataclasses.replace(BASE, condition="ideal")),
        "target": lambda: _key(spec=dataclasses.replace(BASE, target=1, other=0)),
        "scene": lambda: _key(spec=dataclasses.replace(BASE, scene=trial.VISIBLE)),
        "mhash": lambda: _key(mhash="m2"),
        "source": lambda: _key(source="s2"),
    }[change]()
    assert other != _key() and _key() == _key()


@pytest.mark.parametrize("field", numerics.FIELDS)
def test_every_numerics_field_is_in_the_sweep_key(field):
    assert _key(record=dict(RECORD, **{field: RECORD[field] + "-other"})) != _key()
    assert _key(record=dict(RECORD, extra="not a numerics field")) == _key()  # only the FIELDS count


def test_the_default_key_names_this_process_decoder_path(monkeypatch):
    # record=None: the numerics of the spec's condition's decoder here; the fused kernel off changes the key
    from aifpaper import condition
    from aifpaper.vae.model import numerics_of

    if not fused.available():
        pytest.skip("no fused kernel here: the decoder path is autograd either way")
    decoder = condition.load(BASE.condition)[0].decoder
    assert sweep._key(BASE, "m", "s") == _key(record=numerics_of(decoder, BASE.scene.renderer))
    fast = sweep._key(BASE, "m", "s")
    monkeypatch.setattr(numerics, "DECODER", "autograd")  # $AIFPAPER_FUSED=0 at import
    assert numerics_of(decoder, BASE.scene.renderer)["decoder"].startswith("autograd")
    assert sweep._key(BASE, "m", "s") != fast
