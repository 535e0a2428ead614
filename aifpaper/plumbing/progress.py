"""Progress bars for long work: a widget in JupyterLab, a text bar on a terminal, silent everywhere else.

tqdm.auto picks the widget bar (ipywidgets) inside a Jupyter kernel and the text bar elsewhere; the text bar
draws only when stderr is a terminal, so CI logs, pipes and tests get nothing. `aifpaper reproduce` sets
$AIFPAPER_PROGRESS=0 for its papermill kernels, whose outputs land in the executed notebooks and the book:
no bar there, and nothing on stderr (which reproduce counts as a problem).
"""

from __future__ import annotations

import os

from tqdm.auto import tqdm

ENV = "AIFPAPER_PROGRESS"
"""Environment variable: "0" turns every bar off (read at each call)."""


def bar(iterable=None, enabled: bool = True, **kw) -> tqdm:
    """A tqdm bar over `iterable` that draws only when `enabled` and $AIFPAPER_PROGRESS is not "0": as a widget
    in a notebook kernel, else on stderr if that is a terminal. `kw` goes to tqdm (desc, total, ...)."""
    on = enabled and os.environ.get(ENV) != "0"
    return tqdm(iterable, disable=None if on else True, mininterval=1.0, **kw)
