"""An installed package (a wheel, outside the checkout) finds its shipped VAE and the original's logs."""

import os
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

from aifpaper import reference
from aifpaper.plumbing import paths

ROOT = Path(__file__).resolve().parent.parent


def tracked_files() -> list[str]:
    try:
        out = subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True, check=True).stdout
    except (OSError, subprocess.CalledProcessError):
        pytest.skip("not a git checkout: the tracked files are unknown")
    return [f for f in out.splitlines() if (ROOT / f).is_file()]


def test_every_subpackage_is_listed_for_the_wheel():
    listed = set(tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"])
    found = {".".join(p.parent.relative_to(ROOT).parts) for p in (ROOT / "aifpaper").rglob("__init__.py")}
    assert found <= listed and listed - found == {"aifpaper.data"}


def test_pip_installed_package_outside_the_checkout(tmp_path):
    src = tmp_path / "src"  # the working tree's tracked files: a stale build/ cannot leak into the wheel
    for f in tracked_files():
        (src / f).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(ROOT / f, src / f)
    pip = [sys.executable, "-m", "pip", "--disable-pip-version-check", "-q"]
    subprocess.run([*pip, "wheel", "--no-deps", "--no-build-isolation", "-w", tmp_path / "wheel", src],
                   check=True, capture_output=True)  # fmt: skip
    (wheel,) = (tmp_path / "wheel").glob("aifpaper-*.whl")
    site = tmp_path / "site"
    subprocess.run([*pip, "install", "--no-deps", "--target", site, wheel], check=True, capture_output=True)
    code = (
        "import aifpaper as ap; vae = ap.load_vae(); log = ap.reference.load('ex4-focus_on_moving/red');"
        "print(ap.__file__); print(ap.paths.repo()); print(ap.paths.data()); print(ap.paths.build());"
        "print(vae.config.n_objects, len(log))"
    )
    env = {k: v for k, v in os.environ.items() if not k.startswith("AIFPAPER_")}
    env |= {"PYTHONPATH": str(site), "HOME": str(tmp_path / "home"), "XDG_CACHE_HOME": ""}
    run = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, env=env, capture_output=True, text=True)
    assert run.returncode == 0, run.stderr
    module, repo, data, build, sizes = run.stdout.splitlines()
    assert Path(module).is_relative_to(site)  # the installed copy, not the checkout's
    assert repo == "None" and Path(data) == site / "aifpaper" / "data"
    assert Path(build) == tmp_path / "home" / ".cache" / "aifpaper"
    rows = len(reference.load("ex4-focus_on_moving/red"))  # the same log read from the checkout
    assert sizes == f"2 {rows}"


def test_build_follows_the_environment_at_call_time(monkeypatch, tmp_path):
    monkeypatch.setenv("AIFPAPER_BUILD", str(tmp_path))
    assert paths.build("sweeps") == tmp_path / "sweeps"
    monkeypatch.delenv("AIFPAPER_BUILD")
    assert paths.build() == ROOT / "build"


def test_figures_go_to_build_unless_reproduce_says_otherwise(monkeypatch, tmp_path):
    monkeypatch.delenv("AIFPAPER_FIGURES", raising=False)
    monkeypatch.setenv("AIFPAPER_BUILD", str(tmp_path))
    assert paths.figures("smoke") == tmp_path / "figures"
    assert paths.figures("default") == tmp_path / "figures-default"  # a notebook run by hand
    monkeypatch.setenv("AIFPAPER_FIGURES", str(ROOT / "figures"))  # what `aifpaper reproduce` sets
    assert paths.figures("default") == ROOT / "figures"
