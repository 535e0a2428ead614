"""The original trial logs of the thesis (data/reference/, see its README.md) in the package's log format.

A log is named "folder/stem" after its CSV, e.g. "ex6-mean_vs_closest/vis_mean" or
"ex8-precisions/alpha/alpha0.5". load(name) returns it like a log of aifpaper.trial, author_summary(name)
the author's own 12 metric fields, and table_5_1(), mode_ratios(), precision_sweeps() the reference numbers
of reference_metrics.json as tidy DataFrames (one row per run and metric). original_focus() returns the
author's two focus sets and original_figure(path) the path of one of the author's PNGs (both described in
data/reference/README.md). Reads files only; imports no model code.
"""

import difflib
import json
from functools import cache
from pathlib import Path

import numpy as np
import pandas as pd

from .plumbing import paths

SIM_DT_PER_STEP = 0.0867  # simulated seconds per agent step observed in the logs (data/reference/README.md)
N_OBJECTS = 2
FIELDS = (
    "red_reach_err",
    "blue_reach_err",
    "red_reach_time",
    "blue_reach_time",
    "red_reach_stab",
    "blue_reach_stab",
    "red_perc_err",
    "blue_perc_err",
    "red_perc_stab",
    "blue_perc_stab",
    "blue_angle_std",
    "opm",
)  # the author's .txt fields, in order (keys of reference_metrics.json)
_INT_FIELDS = {"red_reach_time", "blue_reach_time"}
FOCUS_DIR = "original-focus"  # the author's focus sets, data/reference/original-focus/focus<k>.csv
FIGURES_DIR = "original-figures"  # the author's PNGs, same folder names as the logs


class UnknownLogError(KeyError, ValueError):
    """No original log of that name."""

    def __str__(self) -> str:
        return str(self.args[0])


def root() -> Path:
    """The folder of the original's logs, focus sets and figures (data/reference/ of the shipped data)."""
    return paths.data("reference")


@cache
def _names() -> tuple[str, ...]:
    paths = (p.relative_to(root()) for p in root().rglob("*.csv"))
    return tuple(sorted(p.with_suffix("").as_posix() for p in paths if p.parts[0] not in (FOCUS_DIR, FIGURES_DIR)))


def names() -> list[str]:
    """Sorted names ("folder/stem") of the original logs."""
    return list(_names())


def _resolve(name: str) -> str:
    """Accept "folder/stem", with or without ".csv", and the original "|" in folder names."""
    key = name.removesuffix(".csv").replace("|", "_")
    if key not in _names():
        close = difflib.get_close_matches(key, _names(), n=5, cutoff=0.5)
        hint = f"; close matches: {', '.join(close)}" if close else ""
        raise UnknownLogError(f"no original log named {name!r}{hint} (see aifpaper.reference.names())")
    return key


def _columns() -> list[str]:
    """CSV column names: needs, believed (u, v) per object, true (u, v) per object."""
    needs = [f"need_{k}" for k in range(N_OBJECTS)]
    est = [f"est_{c}_{k}" for k in range(N_OBJECTS) for c in "uv"]
    true = [f"true_{c}_{k}" for k in range(N_OBJECTS) for c in "uv"]
    return needs + est + true


def read_csv(name: str) -> pd.DataFrame:
    """The raw CSV of a log, all rows, with named columns (pixels, needs as sensed)."""
    path = root() / f"{_resolve(name)}.csv"
    return pd.read_csv(path, header=None, names=_columns())


def load(name: str, drop_last: bool = True) -> pd.DataFrame:
    """One original log in the package's log format.

    Columns: step (1, 2, ...), t = step * SIM_DT_PER_STEP (simulated s at the end of the step; the CSV has no
    clock, 0.0867 s per step is the rate observed in the logs), need_<k> (needs as sensed), est_u_<k>,
    est_v_<k>, true_u_<k>, true_v_<k> (px), pitch and yaw (NaN, not logged), attended (argmax of the needs;
    the attention shifts of ex2, ex3 and ex5 came from an internal timer and are not visible in the needs) and
    mode ("unknown", not logged). drop_last drops the last CSV row, as the author's metric script did, so that
    metrics.author_summary(load(name)) reproduces the author's .txt. attrs: source, name, rows_in_file.
    """
    raw = read_csv(name)
    n = len(raw)
    if drop_last:
        raw = raw.iloc[:-1]
    step = np.arange(1, len(raw) + 1)
    needs = raw[[f"need_{k}" for k in range(N_OBJECTS)]].to_numpy()
    log = pd.DataFrame({"step": step, "t": step * SIM_DT_PER_STEP})
    log = pd.concat([log, raw.reset_index(drop=True)], axis=1)
    log["pitch"], log["yaw"] = np.nan, np.nan
    log["attended"] = np.argmax(needs, axis=1).astype(np.int64)
    log["mode"] = "unknown"
    log.attrs = {"source": "original", "name": _resolve(name), "rows_in_file": n}
    return log


def summary_path(name: str) -> Path:
    """The author's summary file of a log: data/<stem without dots>.txt beside its CSV."""
    folder, _, stem = _resolve(name).rpartition("/")
    return root() / folder / "data" / f"{stem.replace('.', '')}.txt"


def _parse(token: str, field: str) -> int | float | None:
    if token == "None":
        return None
    return int(token) if field in _INT_FIELDS else float(token)


def author_summary(name: str) -> list:
    """The author's 12 metric fields of a log (FIELDS order), None where the author wrote None."""
    tokens = summary_path(name).read_text().split()
    if len(tokens) != len(FIELDS):
        raise ValueError(f"{summary_path(name)}: expected {len(FIELDS)} fields, found {len(tokens)}")
    return [_parse(tok, field) for tok, field in zip(tokens, FIELDS)]


# -----------------------------------------------------------------------------
# the author's focus sets and figures


def original_focus() -> list[np.ndarray]:
    """The author's focus sets [focus0, focus1]: (N, 6) float32 arrays in latent units (z = px / 16 - 1).

    Row = one encoded frame with object k (0 red, 1 blue) near the image centre; columns red u, v, blue u, v,
    free latent 1, free latent 2 (the original VAE's latent order). 564 and 529 rows.
    """
    return [np.loadtxt(root() / FOCUS_DIR / f"focus{k}.csv", delimiter=",", dtype=np.float32) for k in range(2)]


@cache
def _figures() -> tuple[str, ...]:
    base = root() / FIGURES_DIR
    return tuple(sorted(p.relative_to(base).as_posix() for p in base.rglob("*") if p.is_file()))


def original_figure(path: str) -> Path:
    """Absolute path of one of the author's figures, given relative to data/reference/original-figures.

    E.g. "ex4-focus_on_moving/graphs/red.png"; a "|" in the folder name is read as "_". Raises
    FileNotFoundError (with close matches) if there is no such figure.
    """
    key = str(path).replace("|", "_").lstrip("/")
    if key not in _figures():
        close = difflib.get_close_matches(key, _figures(), n=5, cutoff=0.5)
        hint = f"; close matches: {', '.join(close)}" if close else ""
        raise FileNotFoundError(f"no original figure {path!r} under {root() / FIGURES_DIR}{hint}")
    return root() / FIGURES_DIR / key


# -----------------------------------------------------------------------------
# reference_metrics.json as tidy tables


@cache
def _json() -> dict:
    return json.loads((root() / "reference_metrics.json").read_text())


def reference_metrics() -> dict:
    """The parsed reference_metrics.json (a fresh copy; values rounded to 4 decimals)."""
    return json.loads(json.dumps(_json()))


def _name_of(source_csv: str) -> str:
    """Log name from a JSON source path like "act_inf_logs/ex6-.../vis_mean.csv rows 93-492"."""
    path = source_csv.split(" ")[0].removeprefix("act_inf_logs/")
    return _resolve(path)


def _long(entry: dict, key: str) -> pd.DataFrame:
    """One row per metric of entry[key] (a FIELDS -> value dict); metric order as in FIELDS."""
    values = entry.get(key, {})
    return pd.DataFrame({"metric": list(FIELDS), "value": [values.get(f) for f in FIELDS]})


def table_5_1() -> pd.DataFrame:
    """Thesis Table 5.1 (exclusive modes), one row per run and metric.

    Columns: run, mode ("mean" / "closest"), scenario ("visible" / "invisible"), name (original log), metric
    (FIELDS), value (the author's summary), thesis (the value printed in Table 5.1, NaN if not printed),
    vector_L2 (the vector-definition value, NaN where not given: only red/blue perception error and OPM).
    """
    parts = []
    for run, entry in _json()["table_5_1"].items():
        mode, scenario = run.split("_")
        df = _long(entry, "txt")
        thesis, vector = entry.get("thesis_table_5_1", {}), entry.get("vector_L2_alternative", {})
        df["thesis"] = [thesis.get(m) for m in df["metric"]]
        df["vector_L2"] = [vector.get(f"{m}_L2") for m in df["metric"]]
        df.insert(0, "run", run)
        df.insert(1, "mode", mode)
        df.insert(2, "scenario", scenario)
        df.insert(3, "name", _name_of(entry["source_csv"]))
        parts.append(df)
    return _numeric(pd.concat(parts, ignore_index=True), ["value", "thesis", "vector_L2"])


def mode_ratios() -> pd.DataFrame:
    """Appendix B.1 mode ratios (invisible scenario), one row per run and metric.

    Columns: run (change_10 ... change_50, change_50_clean), m (ratio of mean-mode steps), name, rows (CSV
    rows used), metric, value, source ("txt": the author's summary; "recomputed": change_50_clean, rows 93-492
    only, not in the thesis).
    """
    ratios = _json()["appendix_B1_mode_ratios"]
    parts = []
    for run, entry in ratios.items():
        source = "txt" if "txt" in entry else "recomputed"
        df = _long(entry, "txt" if source == "txt" else "recomputed_plot_py")
        # change_50_clean has no ratio of its own: it is a part of change_50
        m = entry.get("m_mean_ratio", ratios["change_50"]["m_mean_ratio"])
        df.insert(0, "run", run)
        df.insert(1, "m", m)
        df.insert(2, "name", _name_of(entry["source_csv"]))
        df.insert(3, "rows", entry["rows"])
        df["source"] = source
        parts.append(df)
    return _numeric(pd.concat(parts, ignore_index=True), ["value"])


def precision_sweeps() -> pd.DataFrame:
    """Appendix B.2 one-at-a-time precision sweeps, one row per run and metric.

    Columns: variable ("alpha", "beta", "k", "pi"), setting (its value), name, baseline (True for the four
    runs of the baseline configuration alpha 0.5, beta 0.1, k 0.06, pi 0.006), metric, value (the author's
    summary).
    """
    baseline = set(_json()["baseline_replicates"]["runs"])
    parts = []
    for variable, runs in _json()["appendix_B2_precision_sweeps"].items():
        if variable.startswith("_"):
            continue
        for setting, entry in runs.items():
            df = _long(entry, "txt")
            df.insert(0, "variable", variable)
            df.insert(1, "setting", float(setting))
            df.insert(2, "name", _name_of(entry["source_csv"]))
            df.insert(3, "baseline", f"{variable}{setting}" in baseline)
            parts.append(df)
    return _numeric(pd.concat(parts, ignore_index=True), ["value"])


def _numeric(df: pd.DataFrame, columns: list[str]) -> pd.DataFrame:
    """Cast value columns to float (None -> NaN)."""
    df[columns] = df[columns].astype(np.float64)
    return df
