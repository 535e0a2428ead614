"""The notebooks' conclusions: each notebook's values, computed by the analysis module of its topic, rendered
by its Jinja2 template (notebooks/templates/, analysis.prose) as the Markdown the notebook shows.

Each notebook ends with what matches the thesis and what does not, written from the tables of the run that
shows them, so that a rerun in another profile or with other parameters never shows prose that contradicts
its own figures. The analysis modules compute every number and comparison (the `<name>_values` functions);
the templates only word them; this module is the loader between the two. One function per notebook:
simulation (01), vae (02), focus (03), shifts (04), modes (05), ratios (06), precisions (07), factors, rules
and statistics (08); replay_focus is notebook 03's interactive trial. The wording helpers and the former
public names of this module are re-exported from their homes (analysis.prose, analysis.tables, ...).
"""

from __future__ import annotations

import inspect
from collections.abc import Callable

from . import prose
from .chapter4 import BALL_CHANNELS, traversal_shifts, vae_values
from .factors import STATISTIC_RATIO, factors_values, statistics_values
from .focus import focus_values, original_shift_checks, replay_focus, shifts_values
from .modes import modes_values
from .precisions import CLIPPED_PX, precisions_values
from .prose import EDGE_PX, NEAR_CENTRE_PX, decimals, finite, joined, num, pct, pm, printed, span, under, value
from .ratios import ratios_values
from .rules import rules_values
from .simulation import ORIGINAL_REVERSALS, reversals, simulation_values
from .tables import FRAGILE_TAG, fragile

__all__ = [
    "BALL_CHANNELS", "CLIPPED_PX", "EDGE_PX", "FRAGILE_TAG", "NEAR_CENTRE_PX", "ORIGINAL_REVERSALS", "STATISTIC_RATIO",
    "decimals", "factors", "finite", "focus", "fragile", "joined", "modes", "num", "original_shift_checks", "pct",
    "pm", "precisions", "printed", "ratios", "replay_focus", "reversals", "rules", "shifts", "simulation", "span",
    "statistics", "traversal_shifts", "under", "vae", "value",
]  # fmt: skip


def _loader(name: str, template: str, values: Callable[..., dict], what: str) -> Callable[..., str]:
    """conclusions.<name>: the Markdown of `template` filled with values(...), which takes its arguments (and
    gives the function its signature)."""

    def render(*args, **kwargs) -> str:
        return prose.render(template, values(*args, **kwargs)).rstrip("\n")

    render.__name__ = render.__qualname__ = name
    render.__doc__ = f"{what} ({values.__module__.rsplit('.', 1)[-1]}.{values.__name__}), as Markdown."
    render.__signature__ = inspect.signature(values).replace(return_annotation=str)
    return render


simulation = _loader("simulation", "01_simulation", simulation_values, "Notebook 01: the world against the original")
vae = _loader("vae", "02_vae", vae_values, "Notebook 02: the VAE of this run against the thesis")
focus = _loader("focus", "03_focus", focus_values, "Notebook 03 (§5.1): reaching a static ball, the seed spread, "
                "the unseen ball, pursuit and OPM")  # fmt: skip
shifts = _loader("shifts", "04_shifts", shifts_values, "Notebook 04 (§5.2): the camera's turns toward the newly "
                 "attended ball")  # fmt: skip
modes = _loader("modes", "05_modes", modes_values, "Notebook 05 (§5.3): the claims on Table 5.1")
ratios = _loader("ratios", "06_ratios", ratios_values, "Notebook 06 (Appendix B.1): is m = 0.2 the best compromise?")
precisions = _loader("precisions", "07_precisions", precisions_values, "Notebook 07 (§5.4, Appendix B.2): the "
                     "failure and permanence claims and the original's outliers")  # fmt: skip
factors = _loader("factors", "08_factors", factors_values, "Notebook 08: which ingredient of the thesis condition "
                  "brings which claim back")  # fmt: skip
rules = _loader("rules", "08_rules", rules_values, "Notebook 08's bottom-up section: which action rules reach the "
                "target")  # fmt: skip
statistics = _loader("statistics", "08_statistics", statistics_values, "Notebook 08's perception statistics "
                     "beside the original's fit set")  # fmt: skip
