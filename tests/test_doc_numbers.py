"""The measured numbers of README.md and docs/*.md are those of their sources.

Each test finds a number in a page by a pattern that quotes the words around it, and compares it with the
value it was measured as: a model card (data/<bundle>/card.json), a committed table (figures/*.csv), the
original's logs and the project's summary of them (data/reference/), or the code's constants. The comparison
is strict: the source rounded as the page rounds it (as many decimals as the page writes), never a tolerance.
A page whose number disagrees with its source fails here, naming both; the fix is the page, or, where the
source itself looks wrong, a regenerated source.

Not covered: docs/performance.md and docs/timings.md (timings of one machine, kept as a dated record),
docs/mutation.md (a dated run report), docs/layout.md, and the thesis's own numbers quoted as such.
"""

import ast
import functools
import json
import math
import os
import re
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import torch

import aifpaper as ap
from aifpaper import calibration, camera, dataset, env, fit, metrics, reference, render
from aifpaper import vae as V
from aifpaper.agent import AgentParams
from aifpaper.analysis import claims as claims_mod
from aifpaper.analysis import conclusions, fragility, modes
from aifpaper.condition import FIELD_PX
from aifpaper.plumbing import profiles
from aifpaper.vae import fused, recipes
from aifpaper.world import Timing

ROOT = Path(__file__).resolve().parent.parent
DATA = ROOT / "data"
FIGURES = ROOT / "figures"
WORDS = {"one": 1, "two": 2, "three": 3, "four": 4, "five": 5, "six": 6, "seven": 7, "eight": 8, "nine": 9, "ten": 10}


# -- reading the pages --------------------------------------------------------------------------------------------


@functools.cache
def page(name: str) -> str:
    """README.md ("README") or docs/<name>.md with every run of white space made one space, so that a quoted
    phrase may wrap across lines."""
    path = ROOT / "README.md" if name == "README" else ROOT / "docs" / f"{name}.md"
    return re.sub(r"\s+", " ", path.read_text(encoding="utf-8"))


def quoted(name: str, pattern: str) -> tuple[str, ...]:
    """The groups of the one place in page `name` that `pattern` matches; fails where it matches nowhere (the
    sentence was reworded: update the pattern with it) or more than once (the pattern is ambiguous)."""
    hits = list(re.finditer(pattern, page(name)))
    assert len(hits) == 1, f"{name}: {len(hits)} matches of {pattern!r}, expected exactly one"
    return hits[0].groups()


def written(value: float, text: str) -> str:
    """`value` written as `text` writes a number: as many decimals, a thousands comma where it has one."""
    places = len(text.partition(".")[2])
    return f"{value:,.{places}f}" if "," in text else f"{value:.{places}f}"


def same(text: str, value: float, what: str) -> None:
    """The page's `text` is `value` rounded as the page rounds it."""
    assert written(value, text) == text, f"{what}: the page says {text}, the source gives {value!r}"


def count(text: str) -> int:
    """A count as a page writes it: a digit string or a word ("two", "eight")."""
    return WORDS[text.lower()] if text.lower() in WORDS else int(text.replace(",", ""))


# -- the sources --------------------------------------------------------------------------------------------------


@functools.cache
def card(bundle: str) -> dict:
    """The card of a shipped bundle, read through the package (every member hash-checked first)."""
    return V.read_card(DATA / bundle)


@functools.cache
def table(name: str) -> pd.DataFrame:
    """A committed table, figures/<name>.csv."""
    return pd.read_csv(FIGURES / f"{name}.csv")


@functools.cache
def reference_metrics() -> dict:
    return json.loads((DATA / "reference" / "reference_metrics.json").read_text())


@functools.cache
def original_logs() -> dict[str, pd.DataFrame]:
    """Every original log as the calibration reads it (change_50 from its clean part on)."""
    return {n: calibration.load(n) for n in reference.names()}


def sweep_logs() -> dict[str, pd.DataFrame]:
    """The logs of the four precision-sweep sessions (ex8)."""
    return {n: log for n, log in original_logs().items() if n.startswith("ex8-")}


@functools.cache
def stall_table() -> pd.DataFrame:
    return calibration.log_stall_fractions()


def source_constant(path: Path, pattern: str) -> str:
    """The one value `pattern` (one group) finds in a source file: a test's bound or a constant."""
    (hit,) = re.findall(pattern, path.read_text(), re.S)
    return hit


# -- README.md and docs/notebooks.md: the notebooks and the profiles ----------------------------------------------


def test_the_notebook_count():
    n = len(list((ROOT / "notebooks").glob("[0-9][0-9]_*.ipynb")))
    assert count(quoted("README", r"runs the (\w+) notebooks with papermill")[0]) == n
    assert count(quoted("notebooks", r"The (\w+) notebooks in `notebooks/`")[0]) == n


@pytest.mark.parametrize("name", ["README", "notebooks"])
def test_the_profile_table(name):
    smoke, default = profiles.PROFILES["smoke"], profiles.PROFILES["default"]
    epochs, frames, quarter, lo, hi, stride = quoted(
        name,
        r"trains (\d+) epochs on ([\d,]+) frames into `build/` \(notebook 02 only\) \| every trial type at 1/(\d+) "
        r"length, (\d+)-(\d+) seeds, every (\d+)th sweep value",
    )
    tiny = source_constant(
        ROOT / "aifpaper" / "analysis" / "chapter4.py", r'train == "tiny":\s*cfg = [^\n]*epochs=(\d+)'
    )
    assert int(epochs) == int(tiny) and count(frames) == smoke.sample_frames
    assert 1 / int(quarter) == smoke.length_scale and int(stride) == smoke.sweep_stride
    per = (smoke.seeds, smoke.seeds_table, smoke.seeds_sweep)
    assert (int(lo), int(hi)) == (min(per), max(per))
    seeds = quoted(name, r"thesis lengths; (\d+) seeds per trial, (\d+) per Table 5\.1 cell, (\d+) per sweep point")
    assert tuple(map(int, seeds)) == (default.seeds, default.seeds_table, default.seeds_sweep)
    (full,) = quoted(name, r"retrains the shipped recipe on all ([\d,]+) frames")
    assert count(full) == dataset.DatasetConfig().n_frames == card("ideal")["dataset"]["train"]["n_frames"]


def test_the_seeds_per_trial_in_decision_28():
    default = profiles.PROFILES["default"]
    seeds = quoted("decisions", r"(\d+) per trial, (\d+) per Table 5\.1 cell and (\d+) per sweep point in the default")
    assert tuple(map(int, seeds)) == (default.seeds, default.seeds_table, default.seeds_sweep)


def test_the_venv_size():
    (gb,) = quoted("README", r"about (\d+) GB for `\.venv` with torch's CPU build")
    if Path(sys.prefix).resolve() != (ROOT / ".venv").resolve() or torch.version.cuda is not None:
        pytest.skip("not the repository's .venv with torch's CPU build")
    size = 0
    for folder, _, files in os.walk(sys.prefix):
        size += sum(os.lstat(os.path.join(folder, f)).st_size for f in files)
    same(gb, size / 1e9, ".venv, GB")


# -- docs/glossary.md and docs/models.md: the bundles and their cards ---------------------------------------------


def test_the_shipped_bundles_are_the_folders_of_data():
    quoted("glossary", r"the shipped bundles are the folders of `data/` but `reference/`")
    folders = {p.name for p in DATA.iterdir() if p.is_dir() and p.name != "reference"}
    assert folders == {p.parent.name for p in DATA.glob("*/card.json")}, "a folder of data/ without a card"
    for name in sorted(folders):
        assert f"`data/{name}/`" in page("models"), f"docs/models.md does not describe data/{name}/"
        card(name)  # every member hash-checked


def test_the_reach_threshold():
    same(quoted("glossary", r"within (\d\.\d) px of the image centre")[0], metrics.REACH_PX, "glossary")
    same(quoted("model", r"first row with r_target <= (\S+) px")[0], metrics.REACH_PX, "model.md, Metrics")


def test_the_ideal_bundle_size():
    same(quoted("models", r"`data/ideal/` \((\S+) MB of weights\)")[0], card("ideal")["file_bytes"] / 1e6, "MB")


def test_the_thesis_network_parameter_counts():
    net = V.VAE(recipes.thesis_network())
    enc = sum(p.numel() for p in net.encoder.parameters()) / 1e6
    dec = sum(p.numel() for p in net.decoder.parameters()) / 1e6
    for name, pattern in [
        ("models", r'decoder="resnet"`, (\S+) M \+ (\S+) M parameters'),
        ("decisions", r"\((\S+) M encoder and (\S+) M decoder parameters\)"),
        ("model", r"head 512 -> 12; (\S+) M parameters .*? no output activation; (\S+) M parameters"),
    ]:
        e, d = quoted(name, pattern)
        same(e, enc, f"{name}: encoder, M parameters")
        same(d, dec, f"{name}: decoder, M parameters")


@pytest.mark.parametrize(
    "name, pattern",
    [
        ("models", r"within (\S+) / (\S+) px \(red / blue, mean\) and (\S+) / (\S+) px \(95th percentile\)"),
        ("decisions", r"It reaches (\S+) / (\S+) px mean and (\S+) / (\S+) px p95 \(red / blue\)"),
    ],
)
def test_the_ideal_models_held_out_errors(name, pattern):
    red_mean, blue_mean, red_p95, blue_p95 = quoted(name, pattern)
    red, blue = card("ideal")["validation"]["per_ball"]
    same(red_mean, red["mean"], "red mean")
    same(blue_mean, blue["mean"], "blue mean")
    same(red_p95, red["p95"], "red p95")
    same(blue_p95, blue["p95"], "blue p95")


def test_the_held_out_set_and_the_bar():
    n = card("ideal")["dataset"]["held_out"]["n_frames"]
    assert count(quoted("models", r"projections on ([\d,]+) held-out frames")[0]) == n
    mean, p95, frames = quoted(
        "decisions", r"at most (\S+) px mean and (\S+) px at the 95th percentile per ball on ([\d,]+) held-out frames"
    )
    bar = re.fullmatch(r"mean <= (\S+) px and p95 <= (\S+) px per ball", card("ideal")["validation"]["bar"]).groups()
    assert (mean, p95) == bar and count(frames) == n and card("ideal")["validation"]["meets_bar"]


def test_the_ideal_models_size_and_training_time_in_decision_15():
    params, minutes = quoted("decisions", r"`vae\.recipes\.ideal\(\)`, (\S+) M parameters, trained in (\d+) minutes")
    same(params, card("ideal")["params"]["total"] / 1e6, "M parameters")
    same(minutes, card("ideal")["wall_time_s"] / 60, "minutes")


def test_the_prior_variances():
    shipped, thesis = quoted(
        "models", r"It uses prior variance (\S+) on the coordinate latents instead of the thesis's (\d+)"
    )
    assert float(shipped) == card("ideal")["prior_var_coord"]
    assert float(thesis) == recipes.thesis_network().prior_var_coord
    coord, free = quoted(
        "decisions", r"The shipped model uses prior variance (\S+) on the coordinate latents and (\d+) on"
    )
    assert (float(coord), float(free)) == (card("ideal")["prior_var_coord"], card("ideal")["prior_var_free"])


def test_the_prior_variance_comparison_of_decision_16():
    cmp = card("ideal")["prior_variance_comparison"]
    thesis, ours = cmp["thesis_var_1.0"], cmp["ours_var_0.001"]
    same(quoted("decisions", r"Its std is about (\d+) px")[0], thesis["posterior_std_px"], "posterior std")
    got = quoted(
        "decisions",
        r"variance 1 gave posterior std (\S+) px and mean errors of (\S+) / (\S+) px \(red / blue\), variance 0\.001 "
        r"gave posterior std (\S+) px and (\S+) / (\S+) px\.",
    )
    want = [thesis["posterior_std_px"], *thesis["mean_px"], ours["posterior_std_px"], *ours["mean_px"]]
    for text, value in zip(got, want):
        same(text, value, "prior variance comparison")


def test_the_thesis_recipe():
    cfg = recipes.thesis_network()
    epochs, batch, lr, warmup, var = quoted(
        "models",
        r"with the thesis's settings \((\d+) epochs, batch (\d+), AdamW (\S+) with (\d+) warm-up steps, prior "
        r"variance (\d+)\)",
    )
    assert (int(epochs), int(batch), float(lr), int(warmup), float(var)) == (
        cfg.epochs,
        cfg.batch_size,
        cfg.lr,
        cfg.warmup_steps,
        cfg.prior_var_coord,
    )
    frames, batch, epochs, lr, wd, warmup, kl, train, val = quoted(
        "decisions",
        r"the thesis recipe: ([\d,]+) frames, batch (\d+), (\d+) epochs, AdamW lr (\S+) with weight decay (\S+), "
        r"a linear warm-up from 0\.01 lr over the first (\d+) optimizer steps and then a constant rate, KL weight "
        r"(\d+), and a (\d+) / (\d+) split",
    )
    assert count(frames) == dataset.DatasetConfig().n_frames
    assert (int(batch), int(epochs), float(lr), float(wd), int(warmup), float(kl)) == (
        cfg.batch_size,
        cfg.epochs,
        cfg.lr,
        cfg.weight_decay,
        cfg.warmup_steps,
        cfg.kl_weight,
    )
    assert (int(train), int(val)) == (round(100 * (1 - cfg.val_fraction)), round(100 * cfg.val_fraction))
    assert cfg.lr_schedule == "constant"


def test_the_k_ball_bundles():
    trained = sorted(
        p.parent.name
        for p in DATA.glob("*/card.json")
        if card(p.parent.name)["config"]["n_objects"] > 2 and "epochs_run" in card(p.parent.name)
    )
    assert count(quoted("models", r"(\w+) more bundles are trained by the ideal recipe")[0]) == len(trained)
    (more,) = quoted("library", r"and (\w+) more shipped bundles, `data/three/` and `data/four/`")
    assert count(more) == len(trained)
    assert trained == ["four", "three"]
    (frames,) = quoted("models", r"`n_objects = K` on ([\d,]+) frames of K balls")
    assert all(count(frames) == card(b)["dataset"]["train"]["n_frames"] for b in trained)
    got = quoted("models", r"held-out coordinate error (\S+) / (\S+) / (\S+) px mean and (\S+) / (\S+) / (\S+) px p95")
    balls = card("three")["validation"]["per_ball"]
    for text, value in zip(got, [b["mean"] for b in balls] + [b["p95"] for b in balls]):
        same(text, value, "data/three/")
    lo, hi, lo95, hi95 = quoted("models", r"`data/four/` \([\d.]+ minutes; (\S+)-(\S+) px mean, (\S+)-(\S+) px p95\)")
    balls = card("four")["validation"]["per_ball"]
    for text, value in [
        (lo, min(b["mean"] for b in balls)),
        (hi, max(b["mean"] for b in balls)),
        (lo95, min(b["p95"] for b in balls)),
        (hi95, max(b["p95"] for b in balls)),
    ]:
        same(text, value, "data/four/")
    lo, hi = quoted("extending", r"K = 3 and K = 4 took (\d+)-(\d+) minutes each")
    minutes = [round(card(b)["wall_time_s"] / 60) for b in trained]
    assert (int(lo), int(hi)) == (min(minutes), max(minutes))


# -- docs/calibration.md: what is measured in the original's logs -------------------------------------------------


def test_the_calibration_constants():
    assert float(quoted("calibration", r"refreshes that turned the camera < (\S+) deg")[0]) == calibration.MOVING_DEG
    assert float(quoted("calibration", r"turned it by less than (\S+) deg")[0]) == calibration.MOVING_DEG
    (bins,) = quoted("calibration", r"in error bins ((?:[\d]+-[\d]+,? (?:and )?)+)px")
    edges = calibration.ERROR_BINS
    assert re.findall(r"(\d+)-(\d+)", bins) == [(f"{a:g}", f"{b:g}") for a, b in zip(edges[:-1], edges[1:])]
    seeds = [
        quoted("calibration", r"focus sets, over (\w+) seeds")[0],
        quoted("decisions", r"counterpart trials \((\w+) seeds\)")[0],
    ]
    assert {count(s) for s in seeds} == {len(fit.SEEDS)} == {len(card("fitted")["fit"]["seeds"])}
    lo, hi = quoted("calibration", r"clipped to 1/(\d+)-(\d+),")
    assert float(lo) == float(hi) == calibration.RATIO_CLIP == card("fitted")["fit"]["ratio_clip"]
    epochs, frames = quoted("calibration", r"`vae\.calibrated\.retrain_decoder`, (\w+) epochs on ([\d,]+) frames")
    recipe = card("calibrated")["recipe"]
    assert (count(epochs), count(frames)) == (recipe["epochs"], recipe["n_frames"])


def test_the_first_encoding_and_the_saccade_lag_of_the_precision_sweeps():
    first, lag = quoted(
        "calibration",
        r"the first encoding of the target, near the image border, was (\S+) px off at the median, and the belief then "
        r"trailed the truth by (\S+) px at the median",
    )
    logs = sweep_logs()
    firsts = calibration.first_encodings(logs)
    targets = firsts[[calibration.target(n) == k for n, k in zip(firsts["name"], firsts["k"])]]
    assert targets["border"].all()
    same(first, targets["error"].median(), "first encoding of the target, px")
    lags = [calibration.saccade_lag(log, calibration.target(n)) for n, log in logs.items()]
    same(lag, -np.nanmedian(lags), "saccade lag, px (trailing)")


def saccade_rotations() -> np.ndarray:
    """The camera rotation (deg) at every sensor refresh of the saccades of the precision sweeps."""
    out = []
    for name, log in sweep_logs().items():
        s = calibration.stall_fraction(log, calibration.target(name))
        if s["start"] is None or s["reach"] is None:
            continue
        m = calibration.camera_motion(log)
        m = m[(m["n_balls"] > 0) & (m["row"] >= s["start"]) & (m["row"] <= s["reach"])]
        out.append(m["rotation_deg"].to_numpy())
    return np.concatenate(out)


def test_the_camera_turn_per_refresh():
    rot = saccade_rotations()
    same(quoted("calibration", r"the camera turned by (\S+) deg per refresh at the median")[0], np.median(rot), "deg")
    same(quoted("model", r"the camera turns by (\S+) deg per refresh at the median")[0], np.median(rot), "deg")
    stalls = rot[rot < calibration.MOVING_DEG]
    same(quoted("calibration", r"less than [\d.]+ deg \((\S+) deg at the median\)")[0], np.median(stalls), "deg")


def test_the_stall_fractions_track_the_reach_time():
    got = quoted(
        "calibration",
        r"runs reaching red at rows (\d+)-(\d+) stall at (\d+) % of their saccade's refreshes at the median "
        r"\((\d+)-(\d+) %\), runs reaching it at rows (\d+)-(\d+) at (\d+) % \((\d+)-(\d+) %\), and beta = 0\.07 "
        r"\(row (\d+)\) at (\d+) %",
    )
    logs = stall_table()[stall_table()["session"].str.startswith("ex8-")]
    for lo, hi, median, least, most in (got[0:5], got[5:10]):
        rows = logs[(logs["reach"] >= int(lo)) & (logs["reach"] <= int(hi))]
        assert (rows["reach"].min(), rows["reach"].max()) == (int(lo), int(hi))
        same(median, 100 * rows["fraction"].median(), f"rows {lo}-{hi}, median %")
        same(least, 100 * rows["fraction"].min(), f"rows {lo}-{hi}, least %")
        same(most, 100 * rows["fraction"].max(), f"rows {lo}-{hi}, most %")
    assert not ((logs["reach"] > int(got[1])) & (logs["reach"] < int(got[5]))).any(), "a run between the groups"
    (beta,) = logs[logs["name"].str.endswith("/beta0.07")].itertuples()
    assert beta.reach == int(got[10])
    same(got[11], 100 * beta.fraction, "beta = 0.07, %")


def test_the_refresh_gaps_of_the_other_sessions():
    lo, hi = quoted("calibration", r"\(gaps of (\d+)-(\d+) rows between refreshes\)")
    gaps = []
    for session, names in calibration.sessions().items():
        if not session.startswith("ex8-"):
            for name in names:
                g = np.diff(calibration.refresh_rows(original_logs()[name]))
                gaps += list(g[g > 2])
    assert (int(lo), int(hi)) == (min(gaps), max(gaps))


# -- docs/model.md: constants, the camera, the original's focus sets and Table 5.1 -------------------------------


@pytest.mark.parametrize("field", ["alpha", "beta", "pi_vis", "pi_prop", "pi_need", "k", "dt", "a_max", "noise_var"])
def test_the_agent_constants(field):
    (text,) = quoted("model", rf"\| `{field}` \| (\S+) \|")
    assert float(text) == getattr(AgentParams(), field)


@pytest.mark.parametrize(
    "field", ["sim_dt_per_step", "sensor_period_steps", "controller_dt", "controller_speed", "snap_deg", "limit_deg"]
)
def test_the_timing_constants(field):
    (text,) = quoted("model", rf"\| `{field}` \| ([\d.]+)")
    assert float(text) == getattr(Timing(), field)


def test_the_gains_derived_from_the_constants():
    p, t = AgentParams(), Timing()
    got = quoted(
        "model",
        r"alpha pi_prop = (\S+) per unit time, needs correction (\S+), visual likelihood weight \(1 - alpha\) pi_vis = "
        r"(\S+)\. Per step, a changes by dt\^2 = (\S+) times the visual angle plus (\S+) \(mu_p - s_p\)\. The largest "
        r"command offset is dt a_max = (\S+) degrees",
    )
    want = [
        p.alpha * p.pi_prop,
        p.pi_need,
        (1 - p.alpha) * p.pi_vis,
        p.dt**2,
        p.dt**2 * p.alpha * p.pi_prop,
        p.dt * p.a_max,
    ]
    for text, value in zip(got, want):
        same(text, value, "model.md, The agent step")
    same(quoted("model", r"\(std (\S+)\)")[0], math.sqrt(p.noise_var), "noise std")
    same(
        quoted("model", r"one or two ticks per agent step \((\S+) on average\)")[0],
        t.sim_dt_per_step / t.controller_dt,
        "controller ticks per step",
    )
    rad, deg = quoted("model", r"0\.5 rad/s x 0\.05 s = (\S+) rad \((\S+) deg\)")
    same(rad, t.controller_speed * t.controller_dt, "rad per tick")
    same(deg, math.degrees(t.controller_speed * t.controller_dt), "deg per tick")
    over = math.degrees(t.controller_speed * t.controller_dt) - t.snap_deg
    same(quoted("model", r"overshoot by up to (\S+) deg")[0], over, "overshoot")
    same(quoted("model", r"one refresh about (\S+) s\.")[0], t.sim_dt_per_step * t.sensor_period_steps, "s")


def test_the_simulated_time_per_step_and_the_reversals():
    mapping = reference_metrics()["trial_setups"]["observed_time_mapping"]
    assert Timing().sim_dt_per_step == mapping["sim_seconds_per_agent_step"]
    for name, pattern in [
        ("decisions", r"`sim_dt_per_step = (\S+)` s"),
        ("model", r"one agent step took about (\S+) s"),
    ]:
        assert float(quoted(name, pattern)[0]) == Timing().sim_dt_per_step
    lo, hi, *rows = quoted(
        "model", r"a reversal every (\d+)-(\d+) rows \(ex4 rows (\d+) and (\d+); ex5 rows (\d+), (\d+), (\d+), (\d+)\)"
    )
    evidence = re.search(r"ex4: rows (\d+)->(\d+); ex5: (\d+),(\d+),(\d+),(\d+)", mapping["evidence"]).groups()
    assert rows == list(evidence)
    ex4, ex5 = np.array(rows[:2], dtype=int), np.array(rows[2:], dtype=int)
    gaps = np.concatenate([np.diff(ex4), np.diff(ex5)])
    assert (int(lo), int(hi)) == (gaps.min(), gaps.max())


def test_the_camera():
    cam = camera.DEFAULT
    same(quoted("model", r"= \*\*(\S+) px\*\*")[0], cam.f, "focal length")
    fov, f = quoted("model", r"FOV of (\S+) rad would give (\S+) px")
    same(f, cam.width / (2 * math.tan(float(fov) / 2)), "focal length of the world file's FOV")
    same(quoted("model", r"At distance 4 a ball appears about (\S+) px in radius")[0], cam.f * 0.5 / 4, "px")
    (rows,) = quoted("model", r"Values the tests check .*?\|---\|---\| (.*?) and pixels_to_angles")
    for points, pixels in re.findall(r"\| ([^|]+) \| ([^|]+) \|", rows):
        for point, pixel in zip(points.split(" / "), pixels.split(" / ")):
            uv = camera.project(np.array(ast.literal_eval(point), dtype=float), 0.0, 0.0)
            for text, value in zip(re.findall(r"[-\d.]+", pixel), uv):
                same(text, value, f"projection of {point}")
    u, v, pitch, yaw = quoted("model", r"pixels_to_angles\((\S+), (\S+)\) = \(pitch (\S+) deg, yaw \+(\S+) deg\)")
    got = camera.pixels_to_angles(float(u), float(v))
    same(pitch, float(got[0]), "pitch")
    same(yaw, float(got[1]), "yaw")


def test_the_widest_thesis_layout_and_the_baseline_reach_times():
    angles = []
    for spec in ap.presets.values():
        if spec.reference is None:
            continue
        for ball in spec.scene.balls:
            uv, _ = camera.project_unclipped(np.array(ball.position), 0.0, 0.0)
            angles.append(float(np.hypot(*camera.pixels_to_angles(uv[0], uv[1]))))
    same(quoted("decisions", r"puts a ball (\d+) deg from the optical axis")[0], max(angles), "deg")
    stats = reference_metrics()["baseline_replicates"]["stats"]["red_reach_time"]
    lo, hi, saccade = quoted("decisions", r"reach times of the four baseline runs, (\d+)-(\d+) steps, for a (\d+) deg")
    assert (int(lo), int(hi)) == (stats["min"], stats["max"])
    same(saccade, max(angles), "deg")


def test_the_moving_trials_start():
    setups = reference_metrics()["trial_setups"]
    got = quoted(
        "model",
        r"ex4 at red y = (\S+) moving toward -y and blue at (\S+); "
        r"ex5 at red y = (\S+) moving toward \+y and blue at (\S+) ",
    )
    ex4, ex5 = setups["moving ex4 red.csv"], setups["moving ex5 attn300.csv"]
    assert [float(x) for x in got] == [ex4["red"][1], ex4["blue"][1], ex5["red"][1], ex5["blue"][1]]
    assert ex4["red_vy"] < 0 < ex5["red_vy"]


def test_the_authors_focus_sets():
    sets = [np.asarray(s) for s in reference.original_focus()]
    red, blue = quoted("model", r"have (\d+) rows with red centred and (\d+) rows with blue centred")
    assert (int(red), int(blue)) == tuple(len(s) for s in sets)
    stats = calibration.focus_stats(sets)
    got = quoted(
        "model", r"mean position is \((\S+), (\S+)\) px in the red set and \((\S+), (\S+)\) px in the blue set"
    )
    want = [*stats.loc[0, ["target_u_mean", "target_v_mean"]], *stats.loc[1, ["target_u_mean", "target_v_mean"]]]
    for text, value in zip(got, want):
        same(text, value, "focus set mean, px")
    u, v = quoted("model", r"The column means of the red set put blue at about \((\S+), (\S+)\) px")
    blue_px = 16 * (sets[0][:, 2:4].mean(axis=0) + 1)
    same(u, blue_px[0], "blue u")
    same(v, blue_px[1], "blue v")


def test_the_shipped_focus_sets():
    focus = card("ideal")["focus"]
    rows = {
        quoted("model", r"The shipped model's sets have (\d+) rows each \(")[0],
        quoted("decisions", r"The shipped model's sets have (\d+) rows each, at")[0],
    }
    assert {int(r) for r in rows} == set(focus["counts"])
    for name, pattern in [
        ("model", r"\(r = (\S+) px for red, (\S+) px for blue\)"),
        ("decisions", r"at r = (\S+) px \(red\) and (\S+) px \(blue\)"),
    ]:
        for text, value in zip(quoted(name, pattern), focus["radius_px"]):
            same(text, value, f"{name}: focus radius")


def test_the_original_summaries_and_table_5_1():
    n = len(reference.names())
    assert int(quoted("model", r"all (\d+) summaries of the author match")[0]) == n
    assert int(quoted("decisions", r"all (\d+) summaries of the original logs")[0]) == n
    t51 = reference.table_5_1()
    assert int(quoted("model", r"The (\d+) numbers printed in Table 5\.1")[0]) == t51["thesis"].notna().sum()
    printed = t51[t51["thesis"].notna()]
    truncated = printed[[f"{v:.2f}" != f"{t:.2f}" for v, t in zip(printed["value"], printed["thesis"])]]
    want = [x for r in truncated.itertuples() for x in (f"{r.value:.3f}", f"{r.thesis:.2f}")]
    assert list(quoted("model", r"(\S+) printed as (\S+) and (\S+) as (\S+) \(decision 28\)")) == want
    assert list(quoted("decisions", r"\((\S+) as (\S+) and (\S+) as (\S+)\)\. The outliers")) == want
    fields = reference_metrics()["_meta"]["field_order_in_txt"]
    assert int(quoted("model", r"gives his (\d+) fields of a two-ball log")[0]) == len(fields)
    cell = t51[t51["run"] == "closest_invisible"].set_index("metric")
    got = quoted(
        "model", r"blue's perception error is (\S+) px radial and (\S+) px vector, and OPM (\S+) against (\S+) \("
    )
    want = [
        cell.loc["blue_perc_err", "value"],
        cell.loc["blue_perc_err", "vector_L2"],
        cell.loc["opm", "value"],
        cell.loc["opm", "vector_L2"],
    ]
    for text, value in zip(got, want):
        same(text, value, "closest, invisible")


def test_the_clipped_other_ball():
    lo, hi = camera.DEFAULT.clip_px
    cu = camera.DEFAULT.width / 2
    fields = reference_metrics()["_meta"]["field_order_in_txt"]
    blue = [reference.author_summary(n)[fields.index("blue_reach_err")] for n in calibration.BASELINES]
    for name, pattern in [
        ("model", r"blue's final radial distance of about (\d+) px"),
        ("decisions", r"RE_b of about (\d+) px"),
    ]:
        (text,) = quoted(name, pattern)
        assert all(written(b, text) == text for b in blue) and float(text) == hi - cu, f"{name}: {blue}"
    assert float(quoted("decisions", r"at least (\d+) px from the centre")[0]) == min(hi - cu, cu - lo)
    (far,) = quoted("decisions", r"places such a point 10\^(\d+) px from")
    assert camera.BEHIND_PX == 10 ** int(far)


# -- docs/decisions.md: the rest ----------------------------------------------------------------------------------


def test_the_needs_belief_delay_of_decision_5():
    p = AgentParams()
    (share,) = quoted("decisions", r"closes pi_need dt = (\d+) % of its error per step")
    same(share, 100 * p.pi_need * p.dt, "% per step")
    keep, n = quoted("decisions", r"\((\S+)\^n < 0\.5 needs n > (\S+)\)")
    same(keep, 1 - p.pi_need * p.dt, "kept per step")
    same(n, math.log(0.5) / math.log(1 - p.pi_need * p.dt), "steps")


@pytest.mark.parametrize(
    "name, pattern",
    [
        (
            "decisions",
            r"plane x = (\S+) at random pixel positions: (\d+) % inside the image, the rest in the margin band up "
            r"to the clip range, and (\d+) % of frames with blue within (\d+) px of red\. The camera orientation is "
            r"random \(pitch in \[(\S+), (\S+)\] deg, yaw in \[(\S+), (\S+)\] deg\)",
        ),
        (
            "model",
            r"both balls at x = (\S+) at random pixel positions \((\d+) % inside the image, the rest in the margin "
            r"up to the clip range; (\d+) % of frames with blue within (\d+) px of red\), under random camera "
            r"orientations \(pitch in \[(\S+), (\S+)\] deg, yaw in \[(\S+), (\S+)\] deg\)",
        ),
    ],
)
def test_the_training_frames(name, pattern):
    got = [float(x) for x in quoted(name, pattern)]
    cfg = dataset.DatasetConfig()
    want = [
        cfg.depth_x,
        100 * cfg.p_in_view,
        100 * cfg.p_overlap,
        cfg.overlap_px,
        *cfg.pitch_range_deg,
        *cfg.yaw_range_deg,
    ]
    assert got == [round(w, 9) for w in want]
    shipped = card("ideal")["dataset"]["train"]
    assert [shipped["p_in_view"], shipped["p_overlap"], shipped["overlap_px"]] == [
        cfg.p_in_view,
        cfg.p_overlap,
        cfg.overlap_px,
    ]
    (frames,) = quoted("model", r"Training frames \(`aifpaper/dataset\.py`, decision 19\): ([\d,]+) frames")
    assert count(frames) == cfg.n_frames


def test_the_mode_ratio_runs_of_decision_21():
    log = reference.load("ex6-mean_vs_closest/change_50", drop_last=False)
    first = calibration.FIRST_ROW["ex6-mean_vs_closest/change_50"]
    got = quoted(
        "decisions",
        r"rows (\d+)-(\d+) are an aborted run in the visible layout, and rows (\d+)-(\d+) are the "
        r"intended (\d+)-step run",
    )
    assert [int(x) for x in got] == [0, first - 1, first, len(log) - 1, len(log) - first]
    ns, ms = quoted("decisions", r"use the ratio kind with n = ([\d, and]+) \(m = ([\d., ]+)\)")
    assert [int(n) for n in re.findall(r"\d+", ns)] == list(modes.RATIOS.values())
    assert [float(m) for m in ms.split(", ")] == list(modes.RATIOS)


def test_the_trial_lengths_of_decision_25():
    lengths = {n: len(reference.load(n, drop_last=False)) for n in reference.names()}
    ex1 = [v for n, v in lengths.items() if n.startswith("ex1-")]
    lo, hi, moving = quoted(
        "decisions",
        r"the static focus trials have (\d+)-(\d+) rows against 300, and the moving "
        r"focus trial (\d+) against 300",
    )
    assert (int(lo), int(hi), int(moving)) == (min(ex1), max(ex1), lengths["ex4-focus_on_moving/red"])
    seen, hidden = quoted("decisions", r"The ex1 focus trials run (\d+) \(in view\) and (\d+) \(out of view\) steps")
    for preset, steps in [("focus_static_visible_red", seen), ("focus_static_invisible_red", hidden)]:
        spec = ap.presets[preset]
        assert spec.length == int(steps) == lengths[spec.reference] - 1
    others = quoted("decisions", r"The others run their logged lengths, (\d+), (\d+) and (\d+)\.")
    for preset, steps in zip(("focus_moving", "shift_static_visible", "shift_moving"), others):
        spec = ap.presets[preset]
        assert spec.length == int(steps) == lengths[spec.reference], preset


def test_the_outliers_and_the_baseline_band_of_decision_28():
    out = table("sweep_outliers")
    out = out[out["condition"] == out["condition"].iloc[0]].set_index(["parameter", "value"])
    got = quoted(
        "decisions",
        r"\(alpha (\S+), pi_vis (\S+) and beta (\S+) with reach errors of (\d+)-(\d+) px; beta (\S+) with reach time "
        r"(\d+); pi_vis (\S+) and k (\S+) with (\d+)-(\d+)\)",
    )
    by_error = [("alpha", float(got[0])), ("pi_vis", float(got[1])), ("beta", float(got[2]))]
    by_time = [("beta", float(got[5])), ("pi_vis", float(got[7])), ("k", float(got[8]))]
    assert set(out.index) == set(by_error + by_time), "the outliers named are not sweep_outliers.csv's"
    errors = [round(out.loc[c, "original_reach_error"]) for c in by_error]
    assert (int(got[3]), int(got[4])) == (min(errors), max(errors))
    assert int(got[6]) == out.loc[by_time[0], "original_reach_time"]
    times = [out.loc[c, "original_reach_time"] for c in by_time[1:]]
    assert (int(got[9]), int(got[10])) == (min(times), max(times))
    band = reference_metrics()["baseline_replicates"]
    assert count(quoted("decisions", r"while none of the (\w+) repeated baseline runs failed")[0]) == len(band["runs"])
    assert None not in band["stats"]["red_reach_time"]["values"]
    got = quoted(
        "decisions", r"reach error (\S+) \+- (\S+) px, reach time (\S+) \+- (\S+) steps, OPM (\S+) \+- (\S+)\)"
    )
    s = band["stats"]
    want = [
        s["red_reach_err"]["mean"],
        s["red_reach_err"]["sd"],
        s["red_reach_time"]["mean"],
        s["red_reach_time"]["sd"],
        s["opm"]["mean"],
        s["opm"]["sd"],
    ]
    for text, value in zip(got, want):
        same(text, value, "baseline band")


def test_the_renderer_of_decision_32():
    normals, offsets = render.hull_planes()
    points, midpoints, faces, near, far = quoted(
        "decisions",
        r"convex hull of (\d+) points on it \(an icosahedron and its (\d+) edge midpoints, (\d+) faces "
        r"lying (\S+) r to (\S+) r from the centre\)",
    )
    assert int(points) == 12 + int(midpoints) and int(faces) == len(normals)
    same(near, offsets.min(), "hull, nearest face")
    same(far, offsets.max(), "hull, farthest face")
    tests = ROOT / "tests" / "test_render.py"
    scenes, lo, hi = quoted("decisions", r"over ([\d,]+) random scenes with (\d+)-(\d+) balls")
    assert count(scenes) == int(source_constant(tests, r"(?m)^N_SCENES = (\d+)$"))
    assert (int(lo), int(hi) + 1) == tuple(
        map(int, source_constant(tests, r"K = int\(rng\.integers\((\d+), (\d+)\)\)"))
    )
    share, centroid = quoted("decisions", r"which requires at least (\S+) % and every ball's centroid within (\S+) px")
    hull = r"def test_thousand_scenes_match_pybullet\(.*?"
    assert written(100 * float(source_constant(tests, hull + r"frac >= ([\d.]+)")), share) == share
    assert float(source_constant(tests, hull + r"np\.abs\(errs\)\.max\(\) <= ([\d.]+)")) == float(centroid)
    scale, share = quoted(
        "decisions",
        r"sphere of radius (\S+) r \(`hull=False`\) differs on more pixels at the rims "
        r"\(the test requires (\S+) %\)",
    )
    assert float(scale) == render.RADIUS_SCALE
    (most,) = quoted("decisions", r"\(the test allows up to (\d+) px\)")
    sphere = r"def test_sphere_model_within_99_5_percent\(.*?"
    assert written(100 * float(source_constant(tests, sphere + r"frac >= ([\d.]+)")), share) == share
    assert float(source_constant(tests, sphere + r"np\.abs\(errs\)\.max\(\) < ([\d.]+)")) == float(most)


def test_the_fused_kernel_of_decision_33():
    width, objects = quoted("decisions", r"\(dec_width (\d+), any K up to (\d+)\)")
    assert (int(width), int(objects)) == (fused.WIDTH, fused.MAX_OBJECTS)
    tol = float(source_constant(ROOT / "tests" / "test_fused.py", r"(?m)^TOL = (\S+)$"))
    for name in ("decisions", "reproducibility"):
        assert float(quoted(name, r"`tests/test_fused\.py` requires (\S+) relative")[0]) == tol


def test_the_golden_logs_and_the_batch_invariance_test():
    n = len(json.loads((ROOT / "tests" / "golden.json").read_text())["sha256"])
    for name in ("decisions", "reproducibility"):
        assert count(quoted(name, r"holds the SHA-256 of (\w+) short logs")[0]) == n
    line = source_constant(ROOT / "tests" / "test_batch_invariance.py", r"(?m)^SEEDS = ([^#\n]+)")
    seeds = eval(line, {"__builtins__": {}, "range": range, "list": list})  # the test's list of seeds
    assert int(quoted("reproducibility", r"in a batch of (\d+) seeds")[0]) == len(seeds)


def test_the_last_bit_of_decision_35():
    assert fragility.LAST_BIT == 1 + float(quoted("decisions", r"\(1 \+ (\S+), which float32 rounds to")[0])
    (power,) = quoted("decisions", r"which float32 rounds to 1 \+ 2\^(-\d+), one ulp")
    assert float(np.float32(fragility.LAST_BIT)) == 1 + 2.0 ** int(power)
    for name, pattern in [
        ("decisions", r"scaling every step's VJP by 1 \+ (\S+) moves single trials"),
        ("reproducibility", r"scaling every step's VJP by 1 \+ (\S+) moves the first reach"),
        ("reproducibility", r"every step's VJP × \(1 \+ (\S+)\), one float32 ulp"),
    ]:
        assert fragility.LAST_BIT == 1 + float(quoted(name, pattern)[0]), name


def claims_tables() -> dict[str, pd.DataFrame]:
    """The claims tables the book counts (figures/claims_*.csv), by thesis section."""
    sections = {"claims_5_3": "§5.3", "claims_5_4": "§5.4", "claims_B_1": "Appendix B.1"}
    assert {p.stem for p in FIGURES.glob("claims_*.csv")} == set(sections)
    return {sections[name]: table(name) for name in sections}


def test_the_fragile_verdicts_of_decision_35():
    claim, condition, verdict, perturbed = quoted(
        "decisions",
        r"With the committed figures one verdict is fragile: \"([^\"]+)\" under `([\w+-]+)` in notebook 08 \(([^;]+); "
        r"([^)]+) on the replicate\)\. No verdict of the claims tables of §5\.3, §5\.4, Appendix B\.1 and notebook 09 "
        r"is fragile\.",
    )
    for section, df in [*claims_tables().items(), ("notebook 09", table("three_mode_claims"))]:
        assert not df["fragile"].astype(bool).any(), f"a fragile verdict in {section}"
    v = table("factor_verdicts")
    hits = [
        (r["claim"], c.removesuffix(" fragile"))
        for _, r in v.iterrows()
        for c in v.columns
        if c.endswith(" fragile") and bool(r[c])
    ]
    assert hits == [(claim, condition)], hits
    (row,) = v[v["claim"] == claim].to_dict("records")
    assert (row[condition], row[f"{condition} perturbed"]) == (verdict, perturbed)


def test_the_counts_of_decision_36():
    lo, hi = quoted("decisions", r"our effect within (\S+)-(\S+) times the thesis's \(`EFFECT_RATIO`\)")
    assert (float(lo), float(hi)) == claims_mod.EFFECT_RATIO
    assert float(quoted("decisions", r"its value ± (\d+) sqrt\(sd_ours")[0]) == modes.BAND_SDS
    c53 = table("claims_5_3").set_index(["condition", "claim"])
    ratio = 100 * c53.loc[("ideal", "closest mode drifts off the target (visible)"), "effect_ratio"]
    same(
        quoted("decisions", r"was reproduced with (\S+) % of the thesis's drift")[0], ratio, "effect, % of the thesis's"
    )
    same(quoted("decisions", r"so an effect of (\d+) % of the thesis's counted")[0], ratio, "effect, % of the thesis's")
    got = quoted(
        "decisions", r"(\d+) of (\d+) cells under `thesis` and (\d+) of (\d+) under `ideal` lie inside their band"
    )
    bands = modes.in_band_counts(table("table_5_1"))
    assert [int(x) for x in got] == [*bands["thesis"], *bands["ideal"]]
    got = quoted(
        "decisions",
        r"`thesis` reproduces (\d+) claim rows? \(§5\.3: (\d+), §5\.4: (\d+), Appendix B\.1: (\d+)\) and `ideal` (\d+) "
        r"\(§5\.3: (\d+), §5\.4: (\d+), Appendix B\.1: (\d+)\)",
    )
    want = []
    for condition in ("thesis", "ideal"):
        per = [
            sum(
                fragility.counted(r["verdict"], r["fragile"]) == "reproduced"
                for _, r in df.iterrows()
                if r["condition"] == condition
            )
            for df in claims_tables().values()
        ]
        want += [sum(per), *per]
    assert [int(x) for x in got] == want


def test_the_first_encoding_error_of_decision_38():
    every, p90, red, blue, ours = quoted(
        "decisions",
        r"was (\S+) px off at the median over all its logs \((\S+) px at p90; red (\S+) px, blue (\S+) px at the "
        r"median in the precision sweeps' scene\), ours (\S+) px",
    )
    model = calibration.encoder_error_model(calibration.first_encodings(original_logs()))["all"]
    same(every, model["median"], "first error, all logs, median")
    same(p90, model["p90"], "first error, all logs, p90")
    sweeps = calibration.first_encodings(sweep_logs())
    same(red, sweeps.loc[sweeps["k"] == 0, "error"].median(), "red, sweeps")
    same(blue, sweeps.loc[sweeps["k"] == 1, "error"].median(), "blue, sweeps")
    stats = table("factor_statistics").set_index("statistic")
    same(ours, stats.loc["first_error_median_px", "ideal"], "ours")
    assert float(quoted("decisions", r"the Gaussian-weighted \((\d+) px\) mean")[0]) == FIELD_PX


def test_the_encoder_factor_of_decision_38():
    ideal, encoder, original, sd = quoted(
        "decisions", r"moves the baseline's OPM from (\S+) under `ideal` to (\S+) \(original (\S+) ± (\S+)\)"
    )
    opm = table("factor_table").set_index("quantity").loc["baseline: opm"]
    for text, value in [
        (ideal, opm["ideal mean"]),
        (encoder, opm["ideal+encoder mean"]),
        (original, opm["original"]),
        (sd, opm["original_sd"]),
    ]:
        same(text, value, "baseline OPM")
    claim, before, after = quoted(
        "decisions", r"and no verdict of notebook 08 but \"([^\"]+)\" \(([^)]+?) to ([^)]+)\)"
    )
    v = table("factor_verdicts")
    changed = v[v["ideal"] != v["ideal+encoder"]]
    assert len(changed) == 1 and changed["claim"].iloc[0].startswith(claim), list(changed["claim"])
    assert (changed["ideal"].iloc[0], changed["ideal+encoder"].iloc[0]) == (before, after)


def test_the_fitted_condition_of_decision_39():
    stats = table("factor_statistics").set_index("statistic")
    assert float(quoted("decisions", r"\(period 2 at pi_vis = (\S+)\)")[0]) == stats.loc["period2_onset_pi", "fit"]
    near, far = quoted("decisions", r"belief moved (\S+) of its error per step at 3-5 px but (\S+) at 5-8 px")
    same(near, stats.loc["relax_target_3-5", "fit"], "relaxation at 3-5 px")
    same(far, stats.loc["relax_target_5-8", "fit"], "relaxation at 5-8 px")
    lo, hi = quoted("decisions", r"which statistics stay outside (\S+)-(\S+) times the original's")
    assert (float(lo), float(hi)) == conclusions.STATISTIC_RATIO


# -- docs/library.md and docs/caches.md ---------------------------------------------------------------------------


def test_the_environment():
    same(quoted("library", r"= (\S+) deg, the agent's own largest step")[0], env.action_bound(), "deg")
    longest = max(spec.length for spec in ap.presets.values())
    assert int(quoted("library", r"is the longest preset's, (\d+)\)")[0]) == env.MAX_EPISODE_STEPS == longest
    steps = int(quoted("library", r"attention red -> blue -> green, (\d+) steps each")[0])
    assert steps == ap.presets["three_cycle"].attention.period


def test_the_dataset_cache():
    same(quoted("caches", r"\(about (\d+) KB per frame\)")[0], dataset.frame_bytes(1, 2) / 1e3, "KB per frame")
    assert count(quoted("caches", r"the ([\d,]+)-frame dataset")[0]) == dataset.DatasetConfig().n_frames


# -- docs/model.md and docs/decisions.md: the tables of constants -------------------------------------------------


def test_the_two_recipes():
    thesis, shipped = recipes.thesis_network(), V.VAEConfig(**card("ideal")["config"])
    got = quoted(
        "model", r"\| prior variance \(coordinates / free\) \| (\S+) / (\S+) \| (\S+) / (\S+) \(decision 16\) \|"
    )
    assert [float(x) for x in got] == [
        thesis.prior_var_coord,
        thesis.prior_var_free,
        shipped.prior_var_coord,
        shipped.prior_var_free,
    ]
    got = quoted(
        "model",
        r"\| optimiser \| AdamW lr (\S+), weight decay (\S+), linear warm-up from 0\.01 lr over (\d+) steps, then "
        r"constant \| AdamW lr (\S+), weight decay (\S+), (\d+) warm-up steps, cosine decay to (\S+) \|",
    )
    assert [float(x) for x in got] == [
        thesis.lr,
        thesis.weight_decay,
        thesis.warmup_steps,
        shipped.lr,
        shipped.weight_decay,
        shipped.warmup_steps,
        shipped.lr_min,
    ]
    assert (thesis.lr_schedule, shipped.lr_schedule) == ("constant", "cosine")
    got = quoted("model", r"\| batch, epochs \| (\d+), (\d+) \| (\d+), (\d+) \|")
    assert [int(x) for x in got] == [thesis.batch_size, thesis.epochs, shipped.batch_size, shipped.epochs]
    got = quoted("model", r"\| split \| (\d+) / (\d+) \| (\d+) / (\d+) \|")
    assert [int(x) for x in got] == [
        round(100 * f) for c in (thesis, shipped) for f in (1 - c.val_fraction, c.val_fraction)
    ]


def test_the_presets_table():
    trials = page("model").split("## Trials", 1)[1].split("## ", 1)[0]
    rows = re.findall(r"\| `(\w+)` \| [^|]+ \| (\d+) \| ([^|]+) \| ([^|]+) \| ([^|]+) \| [^|]+ \|", trials)
    assert len(rows) >= 10
    base = AgentParams()
    for name, length, schedule, attention, params in rows:
        spec = ap.presets[name]
        assert spec.length == int(length), name
        if schedule.strip() == "toggle-5":
            assert (spec.modes.kind, spec.modes.block) == ("toggle", 5), name
        else:
            assert (spec.modes.kind, spec.modes.mode) == ("fixed", schedule.strip()), name
        period = re.fullmatch(r"timer (\d+)", attention.strip())
        assert (spec.attention.kind, spec.attention.period if period else None) == (
            ("timer", int(period.group(1))) if period else ("needs", None)
        ), name
        alpha_beta = re.fullmatch(r"alpha (\S+), beta (\S+)", params.strip())
        want = tuple(map(float, alpha_beta.groups())) if alpha_beta else (base.alpha, base.beta)
        assert (spec.params.alpha, spec.params.beta) == want, name
    static, moving = quoted(
        "decisions", r"\(period (\d+) for the static trials, (\d+) for the moving one; decision 22\)"
    )
    assert (int(static), int(moving)) == (
        ap.presets["shift_static_visible"].attention.period,
        ap.presets["shift_moving"].attention.period,
    )


def test_the_walls_and_the_moving_balls():
    scene = ap.presets["shift_moving"].scene
    got = quoted("model", r"inner faces at y = (\S+) and (\S+) and at z = (\S+) and (\S+) \(the thesis")
    assert [float(x) for x in got] == [*scene.walls_y, *scene.walls_z]
    y, z_lo, z_hi = quoted("decisions", r"planes at their inner faces \(y = \+-(\S+), z = (\S+) and (\S+)\)")
    assert (-float(y), float(y), float(z_lo), float(z_hi)) == (*scene.walls_y, *scene.walls_z)
    lo, hi, speed = quoted("decisions", r"a triangle wave between y = (\S+) and (\S+) at (\S+) units/s")
    red = scene.balls[0]
    assert (float(lo), float(hi), float(speed)) == (-red.bounce_y, red.bounce_y, abs(red.velocity[0]))
    speed, turn, period = quoted(
        "model",
        r"at (\S+) world units per simulated second and turn at y = \+-(\S+), a triangle wave of period (\d+) s",
    )
    assert (float(speed), float(turn)) == (abs(red.velocity[0]), red.bounce_y)
    same(period, 2 * (2 * red.bounce_y) / abs(red.velocity[0]), "period, s")
