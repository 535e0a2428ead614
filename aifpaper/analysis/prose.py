"""The notebooks' generated prose: Jinja2 templates beside the notebooks, filled from analysis results.

A template (notebooks/templates/<name>.md.j2) only words a result; the analysis modules compute every number
and every comparison it states. Undefined values are errors (StrictUndefined), so a template cannot silently
print an empty gap where a number was meant to be. The wording helpers here (num, pm, span, under, ...) turn
one number, range or set of verdicts into text, for the values functions of the analysis modules and for the
templates' filters.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path

import numpy as np

from ..metrics import CENTER
from ..plumbing import paths

# --- wording -----------------------------------------------------------------------------------------------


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


NEAR_CENTRE_PX = 4.0
"""A believed position closer than this to the image centre is "near the centre", px."""
EDGE_PX = 14.0
"""A believed position at least this far from the centre along an axis is "at the image edge", px."""


def pm(mean, sd) -> str:
    """Mean and sd as "mean ± sd", the sd to the mean's decimals; the mean alone where the sd is undefined."""
    d = decimals(mean)
    return num(mean, d) if not finite(sd) else f"{num(mean, d)} ± {num(sd, d)}"


def span(values: Iterable, digits: int | None = None) -> str:
    """The range "lo-hi" of the finite values (one number where both print the same), "n/a" without any."""
    v = [float(x) for x in values if finite(x)]
    if not v:
        return "n/a"
    lo, hi = min(v), max(v)
    d = decimals(max(abs(lo), abs(hi))) if digits is None else digits
    a, b = num(lo, d), num(hi, d)
    return a if a == b else f"{a}-{b}"


def printed(x) -> str:
    """A value of the thesis's own tables as printed there (at most its two decimals, no trailing zeros)."""
    return "n/a" if not finite(x) else f"{float(x):g}"


def value(v: float) -> str:
    """A swept parameter value as the notebooks write it: 0.05, 2.5e-3, 1e-4."""
    if not finite(v) or abs(v) >= 0.01 or v == 0:
        return f"{v:g}"
    mantissa, exponent = f"{v:e}".split("e")
    return f"{mantissa.rstrip('0').rstrip('.')}e{int(exponent)}"


def joined(items: Sequence[str], word: str = "and") -> str:
    """The items joined as prose: "a", "a and b", "a, b and c" (`word` instead of "and")."""
    items = list(items)
    return items[0] if len(items) == 1 else f"{', '.join(items[:-1])} {word} {items[-1]}" if items else ""


_WORDS = ("none", "one", "two", "three", "four", "five", "six", "seven", "eight", "nine", "ten")


def in_words(n: int) -> str:
    """n in words up to ten."""
    return _WORDS[n] if n < len(_WORDS) else str(n)


def capitalised(s: str) -> str:
    """s with its first letter upper case."""
    return s[:1].upper() + s[1:]


def under(verdicts: Mapping[str, str]) -> str:
    """Verdicts per condition in words: "reproduced under both conditions", "reproduced under `thesis`,
    not reproduced under `ideal`"."""
    groups: dict[str, list[str]] = {}
    for c, v in verdicts.items():
        groups.setdefault(str(v), []).append(f"`{c}`")
    if len(groups) == 1 and len(verdicts) > 1:
        v = next(iter(groups))
        return f"{v} under {all_conditions(verdicts, len(verdicts), v == 'not reproduced')}"
    return ", ".join(f"{v} under {joined(cs)}" for v, cs in groups.items())


def all_conditions(conds: Sequence[str], n: int, negated: bool = False) -> str:
    """Conditions in words: "both conditions" / "every condition" ("either" / "any" when `negated`) where they
    are all n of the run's, else their names."""
    if len(conds) < n or n < 2:
        return joined([f"`{c}`" for c in conds])
    if negated:
        return "either condition" if n == 2 else "any condition"
    return "both conditions" if n == 2 else "every condition"


def trend(values: Sequence[float]) -> str:
    """The word "rises" / "falls" when the values do so strictly from each to the next, else ""."""
    d = np.diff(np.asarray(values, dtype=float))
    if len(d) and np.isfinite(d).all():
        return "rises" if (d > 0).all() else "falls" if (d < 0).all() else ""
    return ""


def where_in_image(u: float, v: float) -> str:
    """Where a believed position (px) lies in the image: near the centre, at the edge, or in between."""
    if np.hypot(u - CENTER[0], v - CENTER[1]) < NEAR_CENTRE_PX:
        return "near the image centre"
    if max(abs(u - CENTER[0]), abs(v - CENTER[1])) >= EDGE_PX:
        return "at the image edge"
    return "between the centre and the edge"


def xy(u: float, v: float) -> str:
    """A position as "(u, v) px", one decimal each."""
    return f"({num(u, 1)}, {num(v, 1)}) px"


# --- the templates -----------------------------------------------------------------------------------------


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
