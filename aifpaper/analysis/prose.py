"""The notebooks' generated prose: Jinja2 templates beside the notebooks, filled from analysis results.

A template (notebooks/templates/<name>.md.j2) only words a result; the analysis modules compute every number
and every comparison it states. Undefined values are errors (StrictUndefined), so a template cannot silently
print an empty gap where a number was meant to be.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

from ..plumbing import paths


def folder() -> Path:
    """The templates folder (notebooks/templates/ of the checkout)."""
    return paths.notebooks() / "templates"


def render(name: str, values: Mapping, where: Path | None = None) -> str:
    """The template `name` (without .md.j2) of folder() (or `where`) filled with `values`, as Markdown."""
    import jinja2

    env = jinja2.Environment(
        loader=jinja2.FileSystemLoader(str(where or folder())),
        undefined=jinja2.StrictUndefined,
        keep_trailing_newline=True,
        autoescape=False,  # Markdown, not HTML: the book sanitises the rendered page
    )
    env.filters["px"] = lambda x, digits=2: f"{x:.{digits}f}"
    return env.get_template(f"{name}.md.j2").render(**values)
