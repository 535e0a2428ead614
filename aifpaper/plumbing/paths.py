"""Where things live: the package's data, the repository (in a checkout), and build/ (everything generated).

Three places, each found one way:

- data(): the shipped VAEs and the original's reference logs. In a checkout they are the repository's
  `data/`; a wheel (`pip install .`) carries the same files as the package data `aifpaper/data/`.
- repo(): the checkout holding notebooks/ and figures/, or None for an installed package.
- build(): every generated file (datasets, sweep caches, executed notebooks, smoke figures, trained models).
  $AIFPAPER_BUILD if set, else the checkout's build/, else ~/.cache/aifpaper ($XDG_CACHE_HOME honoured).

Functions, not constants, so that setting $AIFPAPER_BUILD after import (a test, a notebook) takes effect.
"""

from __future__ import annotations

import os
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1]
"""The package's folder (aifpaper/)."""

BUILD_ENV = "AIFPAPER_BUILD"
"""Environment variable that relocates build/."""

FIGURES_ENV = "AIFPAPER_FIGURES"
"""Environment variable naming the folder a notebook writes its figures into (`aifpaper reproduce` sets it)."""


def repo() -> Path | None:
    """The repository checkout this package runs from, or None when it is installed (no pyproject.toml beside
    the package folder)."""
    root = PACKAGE.parent
    return root if (root / "pyproject.toml").is_file() and (root / "aifpaper").is_dir() else None


def data(*parts: str) -> Path:
    """A path under the shipped data: the wheel's aifpaper/data/ if present, else the checkout's data/."""
    for base in (PACKAGE / "data", PACKAGE.parent / "data" if repo() else None):
        if base is not None and (base / "reference").is_dir():
            return base.joinpath(*parts)
    raise FileNotFoundError(
        f"the package data (shipped VAEs, reference logs) is neither in {PACKAGE / 'data'} (an installed "
        f"package) nor in a checkout's data/ folder; reinstall aifpaper"
    )


def build(*parts: str) -> Path:
    """A path under build/ (not created): $AIFPAPER_BUILD, else the checkout's build/, else the user cache."""
    env = os.environ.get(BUILD_ENV)
    if env:
        base = Path(env)
    elif (root := repo()) is not None:
        base = root / "build"
    else:
        base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "aifpaper"
    return base.joinpath(*parts)


def notebooks() -> Path:
    """The notebooks folder of the checkout (notebooks ship with the repository, not with the wheel)."""
    root = repo()
    if root is None:
        raise FileNotFoundError(
            "the notebooks ship with the repository, not with the installed package: clone it to run them"
        )
    return root / "notebooks"


def figures(profile: str) -> Path:
    """Where a notebook run of `profile` writes figures and tables: $AIFPAPER_FIGURES (set by `aifpaper
    reproduce` to the repository's figures/ for the default and full profiles), else build/figures/ for
    smoke and build/figures-<profile>/ otherwise, so that a notebook run by hand never rewrites figures/."""
    env = os.environ.get(FIGURES_ENV)
    if env:
        return Path(env)
    return build("figures") if profile == "smoke" else build(f"figures-{profile}")


def committed_figures() -> Path:
    """The repository's figures/ folder (the committed figures of the default profile)."""
    root = repo()
    return root / "figures" if root is not None else build("figures-default")
