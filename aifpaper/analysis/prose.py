"""The notebooks' generated prose: Jinja2 templates beside the notebooks, filled from analysis results.

A template (notebooks/templates/<name>.md.j2) only words a result; the analysis modules compute every number
and every comparison it states. Undefined values are errors (StrictUndefined), so a template cannot silently
print an empty gap where a number was meant to be.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import numpy as np

from ..plumbing import paths


def finite(x) -> bool:
    """Whether x is a finite number (False for anything float() cannot read)."""
    try:
        return bool(np.isfinite(float(x)))
    except (TypeError, ValueError):
        return False


def decimals(x: float, sig: int = 3) -> int:
    """Decimals that show x with `sig` significant digits (0 for large numbers)."""
    return 0 if not finite(x) or float(x) == 0 else max(0, sig - 1 - int(np.floor(np.log10(abs(float(x))))))


def num(x, digits: int | None = None, sig: int = 3) -> str:
    """x with `digits` decimals, else with `sig` significant digits (never an exponent); "n/a" if not a number."""
    if not finite(x):
        return "n/a"
    return f"{float(x):,.{decimals(x, sig) if digits is None else digits}f}"


def pct(ratio) -> str:
    """A ratio as a percentage with two significant digits ("71 %")."""
    return "n/a" if not finite(ratio) else f"{num(100 * float(ratio), sig=2)} %"


def folder() -> Path:
    """The templates folder (notebooks/templates/ of the checkout)."""
    return paths.notebooks() / "templates"


def _environment(where: Path | None):
    """The templates' Jinja2 environment: folder() (or `where`), undefined values are errors, filters px, num
    and pct."""
    import jinja2

    env = jinja2.Environment(
        loader=jinja2.FileSystemLoader(str(where or folder())),
        undefined=jinja2.StrictUndefined,
        keep_trailing_newline=True,
        autoescape=False,  # Markdown, not HTML: the book sanitises the rendered page
    )
    env.filters["px"] = lambda x, digits=2: f"{x:.{digits}f}"
    env.filters["num"], env.filters["pct"] = num, pct
    return env


def render(name: str, values: Mapping, where: Path | None = None) -> str:
    """The template `name` (without .md.j2) of folder() (or `where`) filled with `values`, as Markdown."""
    return _environment(where).get_template(f"{name}.md.j2").render(**values)


def source(name: str, where: Path | None = None) -> str:
    """The text of the template `name` (without .md.j2) of folder() (or `where`)."""
    return ((where or folder()) / f"{name}.md.j2").read_text()


def reads(name: str, where: Path | None = None) -> set[str]:
    """The names of the values the template `name` reads (what its caller must pass)."""
    from jinja2 import meta

    return meta.find_undeclared_variables(_environment(where).parse(source(name, where)))
