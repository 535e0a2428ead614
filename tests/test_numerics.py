"""Pinned numerics: what aifpaper sets before numpy and torch load, what it verifies, what it records, and that
every recorded field reaches the sweep cache key."""

import os
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest
import torch

import aifpaper as ap
from aifpaper import numerics, sweep
from aifpaper.vae import fused
from aifpaper.vae.model import decoder_path


def expected(name: str, pinned: str) -> str:
    """What a pinned variable is here: the user's own value where CI or the user set one (it wins)."""
    return numerics.USER_SET.get(name, pinned)


def test_the_tests_run_pinned():
    rec = numerics.record("fused", "torch", fused.kernel_record())
    assert list(rec) == list(numerics.FIELDS)
    assert rec["numerics"] == "pinned"
    assert rec["mkl"] == "COMPATIBLE"
    assert rec["aten"] == expected("ATEN_CPU_CAPABILITY", "avx2").upper()
    assert rec["numpy_simd"] in ("X86_V3", "AVX2")
    assert rec["onednn"] == "off"
    assert rec["kernel_isa"] == ("avx2+fma" if {"avx2", "fma"} <= fused.cpu_flags() else "generic")
    assert rec["torch"] == torch.__version__
    assert numerics.check() == []


def test_exact_turns_onednn_off_only_inside():
    assert torch.backends.mkldnn.enabled
    with numerics.exact():
        assert not torch.backends.mkldnn.enabled
    assert torch.backends.mkldnn.enabled


def run(code: str, **env) -> subprocess.CompletedProcess:
    base = {k: v for k, v in os.environ.items() if k not in numerics.PINS and k != numerics.ENV}
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=base | env, timeout=120)


def test_a_fresh_process_is_pinned_and_records_it():
    rec = "ap.numerics.record('fused', 'torch', ap.vae.fused.kernel_record())"
    out = run(f"import aifpaper as ap, json; print(json.dumps({rec}))")
    assert out.returncode == 0 and "RuntimeWarning" not in out.stderr, out.stderr
    rec = __import__("json").loads(out.stdout)
    assert rec["mkl"] == "COMPATIBLE" and rec["aten"] == "AVX2" and rec["numpy_simd"] in ("X86_V3", "AVX2")


def test_mkl_that_ran_first_is_named_in_one_warning():
    out = run("import torch; torch.ones(64, 64) @ torch.ones(64, 64); import aifpaper")
    assert out.returncode == 0
    lines = [line for line in out.stderr.splitlines() if "RuntimeWarning" in line]
    mkl = [line for line in lines if "MKL" in line]
    assert len(mkl) == 1 and "import aifpaper first" in mkl[0] and "MKL_CBWR=COMPATIBLE" in mkl[0]


def test_torch_imported_first_without_a_product_is_still_pinned():
    out = run("import torch; import aifpaper as ap; print(ap.numerics.mkl_mode())")
    assert out.returncode == 0 and out.stdout.strip() == "COMPATIBLE", out.stderr


def test_native_says_so_and_a_bad_mode_is_one_error():
    code = "print(ap.numerics.record('fused')['numerics'], ap.vae.fused.kernel_record()['kernel_isa'])"
    out = run("import aifpaper as ap; " + code, AIFPAPER_NUMERICS="native")
    assert out.returncode == 0
    mode, isa = out.stdout.split()
    assert mode == "native" and isa == fused.isa_name(fused.isa_flags(native=True))
    assert "AIFPAPER_NUMERICS=native" in out.stderr
    bad = run("import aifpaper", AIFPAPER_NUMERICS="fast")
    assert bad.returncode != 0 and "valid: pinned, native" in bad.stderr


def test_decoder_path_names_the_reason(monkeypatch):
    vae = ap.load_vae()
    assert decoder_path(vae.decoder) == ("fused" if fused.available() else decoder_path(vae.decoder))
    assert decoder_path(torch.nn.Linear(4, 3)) == "autograd (unsupported decoder Linear)"
    monkeypatch.setattr(numerics, "DECODER", "autograd")  # $AIFPAPER_FUSED=0 at import
    assert decoder_path(vae.decoder) == "autograd (disabled by $AIFPAPER_FUSED=0)"


def test_a_trial_log_records_its_numerics():
    spec = ap.presets["focus_moving"]
    log = ap.run_trials([spec.__class__(**{**spec.__dict__, "length": 3})], progress=False)[0]
    path = decoder_path(ap.load_vae().decoder)
    kernel = fused.kernel_record() if path == "fused" else None
    assert log.attrs["numerics"] == numerics.record(path, spec.scene.renderer, kernel)
    assert (log.attrs["numerics"]["kernel_isa"] != "-") == (path == "fused")


@pytest.mark.parametrize("field", numerics.FIELDS)
def test_every_numerics_field_is_in_the_sweep_key(field):
    spec = sweep.apply(ap.presets["precision_baseline"], {"alpha": 0.3}, 0)
    rec = numerics.record("fused", "torch", fused.kernel_record())
    changed = dict(rec, **{field: rec[field] + "-other"})
    assert sweep._key(spec, "m", record=changed) != sweep._key(spec, "m", record=rec)
    assert sweep._key(spec, "m", record=dict(rec)) == sweep._key(spec, "m", record=rec)


def test_the_decoder_path_is_an_argument_and_the_environment_is_read_once(monkeypatch):
    vae = ap.load_vae()
    asked = decoder_path(vae.decoder, path="autograd")
    assert asked == ("autograd (disabled by $AIFPAPER_FUSED=0)" if numerics.DECODER == "autograd" else
                     "autograd (asked for)")  # fmt: skip
    with pytest.raises(ValueError, match="'fused' asked for, but unsupported decoder Linear"):
        decoder_path(torch.nn.Linear(4, 3), path="fused")
    with pytest.raises(ValueError, match="valid: 'auto', 'fused', 'autograd'"):
        decoder_path(vae.decoder, path="fast")
    before, default = decoder_path(vae.decoder), numerics.DECODER
    monkeypatch.setenv(numerics.FUSED_ENV, "0")  # after import: no effect on this process
    assert decoder_path(vae.decoder) == before and numerics.DECODER == default
    child = run("import aifpaper.numerics as n, aifpaper.vae.fused as f; print(n.DECODER, f.disabled())",
                AIFPAPER_FUSED="0")  # fmt: skip
    assert child.returncode == 0 and child.stdout.split() == ["autograd", "True"], child.stderr
    child = run("import aifpaper.numerics as n; print(n.DECODER)", AIFPAPER_FUSED="1")
    assert child.stdout.split() == ["auto"], child.stderr


def test_run_trials_takes_its_numerics_as_arguments_and_records_them(tiny_vae, tiny_focus):
    import dataclasses

    spec = dataclasses.replace(ap.presets["focus_moving"], length=6)
    (auto,) = ap.run_trials([spec], progress=False)
    (grad,) = ap.run_trials([spec], progress=False, decoder="autograd")
    assert grad.attrs["numerics"]["decoder"].startswith("autograd (") and grad.attrs["device"] == "cpu"
    assert auto.attrs["numerics"]["decoder"] == decoder_path(ap.load_vae().decoder)
    est = [c for c in auto.columns if c.startswith("est_")]
    np.testing.assert_allclose(grad[est].to_numpy(), auto[est].to_numpy(), rtol=0, atol=1e-3)  # float32 rounding
    (drawn,) = ap.run_trials([spec], progress=False, renderer="pybullet")
    assert drawn.attrs["numerics"]["renderer"] == "pybullet" and drawn.attrs["spec"]["scene"]["renderer"] == "pybullet"
    pb_scene = dataclasses.replace(spec, scene=dataclasses.replace(spec.scene, renderer="pybullet"))
    pd.testing.assert_frame_equal(drawn, ap.run_trials([pb_scene], progress=False)[0], check_exact=True)
    with pytest.raises(ValueError, match="decoder = 'fast'"):
        ap.run_trials([spec], progress=False, decoder="fast")
    with pytest.raises(ValueError, match="renderer"):
        ap.run_trials([spec], progress=False, renderer="opengl")
    if not fused.supports(tiny_vae.decoder):
        with pytest.raises(ValueError, match="'fused' asked for"):
            ap.run_trials([spec], tiny_vae, tiny_focus, progress=False, decoder="fused")
