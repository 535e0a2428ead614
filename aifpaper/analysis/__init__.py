"""Chapter-level analysis the notebooks call, one module per part of the thesis (no logic lives in a notebook).

runs (a preset over seeds and conditions, metrics beside the original log), claims (the verdict rule),
chapter4 (the VAE), focus (§5.1-5.2: focus and attention shifts), modes (§5.3, Table 5.1, Appendix B.1),
precisions (§5.4, Appendix B.2), fragility (each verdict again on a last-bit-perturbed replicate)
and factors (notebook 08: which ingredient brings which claim back). Each also computes the values its
notebook's conclusions state (`<notebook>_values`; simulation and ratios for notebooks 01 and 06), reading
the tables through tables and wording single values through prose; conclusions renders them.
Every public name of the chapter modules is also available here, as `analysis.<name>`.
"""

from ..vae.workflow import mean_intentions  # noqa: E402
from . import conclusions as conclusions
from .chapter4 import history_frame, layer_table, traversal_images, vae_for_profile
from .claims import (
    EFFECT_RATIO,
    KEY_RTOL,
    MIN_SEEDS,
    SPREAD_RULE,
    VERDICTS,
    SeedStats,
    at,
    beyond_spread,
    combined,
    comparison,
    summary_row,
    verdict,
)  # fmt: skip
from .focus import focus_checks, shift_checks, steps_to_reach
from .fragility import FRAGILE, LAST_BIT, counted, fragile_rows, is_fragile, mark_fragile, perturbed, shown
from .modes import (
    BAND_SDS,
    BEST_RATIO,
    MODE_CLAIMS,
    RATIO_CLAIMS,
    RATIOS,
    TABLE_5_1,
    TABLE_5_1_LABELS,
    TABLE_5_1_RUNS,
    TABLE_5_1_SCENES,
    band,
    belief_terms,
    belief_terms_table,
    claims_modes,
    claims_ratios,
    in_band_counts,
    mode_ratio_cells,
    mode_ratio_reference,
    ratio_of,
    table_5_1,
    table_5_1_run,
    table_5_1_thesis_layout,
)  # fmt: skip
from .precisions import (
    APPENDIX_B2,
    FAIL_PX,
    FAILURE_CLAIMS,
    GRIDS,
    SWEEP_METRICS,
    SWEEP_PARAMS,
    baseline_band,
    claims_precisions,
    failed,
    outliers,
    rel_spread,
    sweep_cells,
    sweep_reference,
    sweep_references,
)  # fmt: skip
from .runs import (
    AUTHOR,
    CONDITIONS,
    THESIS_METRICS,
    UNITS,
    by_condition,
    condition_cells,
    metrics_frame,
    original_metrics,
    per_trial,
    run_conditions,
    run_presets,
    specs_for,
    summarize_log,
    versus_original,
)  # fmt: skip

__all__ = [
    "APPENDIX_B2", "AUTHOR", "BAND_SDS", "BEST_RATIO", "CONDITIONS", "EFFECT_RATIO", "FAILURE_CLAIMS", "FAIL_PX",
    "FRAGILE", "GRIDS", "KEY_RTOL", "LAST_BIT", "MIN_SEEDS", "MODE_CLAIMS", "RATIOS", "RATIO_CLAIMS", "SPREAD_RULE",
    "SWEEP_METRICS", "SWEEP_PARAMS", "TABLE_5_1", "TABLE_5_1_LABELS", "TABLE_5_1_RUNS", "TABLE_5_1_SCENES",
    "THESIS_METRICS", "UNITS", "VERDICTS", "SeedStats", "at", "band", "baseline_band", "belief_terms",
    "belief_terms_table", "beyond_spread", "by_condition", "claims_modes", "claims_precisions", "claims_ratios",
    "combined", "comparison", "condition_cells", "counted", "failed", "focus_checks", "fragile_rows", "history_frame",
    "in_band_counts", "is_fragile", "layer_table", "mark_fragile", "mean_intentions", "metrics_frame",
    "mode_ratio_cells", "mode_ratio_reference", "original_metrics", "outliers", "per_trial", "perturbed", "ratio_of",
    "rel_spread", "run_conditions", "run_presets", "shift_checks", "shown", "specs_for", "steps_to_reach",
    "summarize_log", "summary_row", "sweep_cells", "sweep_reference", "sweep_references", "table_5_1", "table_5_1_run",
    "table_5_1_thesis_layout", "traversal_images", "vae_for_profile", "verdict", "versus_original"
]  # fmt: skip
