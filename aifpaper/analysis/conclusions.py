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

from collections.abc import Mapping

import numpy as np
import pandas as pd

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


def simulation(summary: Mapping, trajectory: Mapping) -> str:
    """Notebook 01: the world against the original (simulation.simulation_values), as Markdown."""
    return prose.render("01_simulation", simulation_values(summary, trajectory)).rstrip("\n")


def vae(err: Mapping, card: Mapping, prior: pd.DataFrame, intentions: Mapping, traversal: np.ndarray) -> str:
    """Notebook 02: the VAE of this run against the thesis (chapter4.vae_values), as Markdown."""
    return prose.render("02_vae", vae_values(err, card, prior, intentions, traversal)).rstrip("\n")


def focus(tables: pd.DataFrame, checks: pd.DataFrame, runs_by: Mapping, lams: Mapping | None = None) -> str:
    """Notebook 03 (§5.1): reaching a static ball, the seed spread, the unseen ball, pursuit and OPM
    (focus.focus_values), as Markdown."""
    return prose.render("03_focus", focus_values(tables, checks, runs_by, lams)).rstrip("\n")


def shifts(checks: pd.DataFrame, original: pd.DataFrame | None = None) -> str:
    """Notebook 04 (§5.2): the camera's turns toward the newly attended ball (focus.shifts_values), as Markdown."""
    return prose.render("04_shifts", shifts_values(checks, original)).rstrip("\n")


def modes(t51: pd.DataFrame, claims: pd.DataFrame, runs_by: Mapping) -> str:
    """Notebook 05 (§5.3): the claims on Table 5.1 (modes.modes_values), as Markdown."""
    return prose.render("05_modes", modes_values(t51, claims, runs_by)).rstrip("\n")


def ratios(df: pd.DataFrame, claims: pd.DataFrame) -> str:
    """Notebook 06 (Appendix B.1): is m = 0.2 the best compromise? (ratios.ratios_values), as Markdown."""
    return prose.render("06_ratios", ratios_values(df, claims)).rstrip("\n")


def precisions(df: pd.DataFrame, claims: pd.DataFrame, outliers: pd.DataFrame, lams: Mapping | None = None) -> str:
    """Notebook 07 (§5.4, Appendix B.2): the failure and permanence claims and the original's outliers
    (precisions.precisions_values), as Markdown."""
    return prose.render("07_precisions", precisions_values(df, claims, outliers, lams)).rstrip("\n")


def factors(
    cal: pd.DataFrame,
    table: pd.DataFrame,
    verdicts: pd.DataFrame,
    gains: pd.DataFrame,
    lams: Mapping | None = None,
    calibration: Mapping | None = None,
) -> str:
    """Notebook 08: which ingredient of the thesis condition brings which claim back (factors.factors_values),
    as Markdown."""
    return prose.render("08_factors", factors_values(cal, table, verdicts, gains, lams, calibration)).rstrip("\n")


def rules(table: pd.DataFrame) -> str:
    """Notebook 08's bottom-up section: which action rules reach the target (rules.rules_values), as Markdown."""
    return prose.render("08_rules", rules_values(table)).rstrip("\n")


def statistics(table: pd.DataFrame, tradeoff: pd.DataFrame | None = None) -> str:
    """Notebook 08's perception statistics beside the original's fit set (factors.statistics_values), as
    Markdown."""
    return prose.render("08_statistics", statistics_values(table, tradeoff)).rstrip("\n")
