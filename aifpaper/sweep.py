"""Parameter sweeps: a grid of cells x seeds, run batched, cached per cell under build/sweeps/.

`run_sweep(base, {"alpha": [0.0, 0.5, 1.0]}, seeds=range(5))` returns a tidy DataFrame, one row per cell
and seed: the swept parameters, the seed, every metric under both definitions (`<metric>` for the
author's definitions, `<metric>_vector` for the thesis text's), and the status ("ok" or "diverged").
A repeated or interrupted sweep recomputes only the cells it has no cached result for. A cell's cache key
holds its resolved trial spec, the model's weights, the focus sets and the hash of the package's source
files (aifpaper.plumbing.cache.source_hash), so no edit to the code or the models can bring back a stale entry; each
entry carries its own checksum, and a damaged one is removed and recomputed with a warning.
"""

from __future__ import annotations

import dataclasses
import hashlib
import io
import itertools
import json
import sys
from collections.abc import Mapping, Sequence
from concurrent.futures import Executor, as_completed
from pathlib import Path

import numpy as np
import pandas as pd
import torch

from . import condition as conditions
from . import metrics, numerics
from .agent import AgentParams, ModeSchedule
from .plumbing import cache as caches
from .plumbing import journal, paths
from .plumbing.progress import bar as progress_bar
from .trial import TrialSpec, run_trials, usable_device
from .vae.model import numerics_of
from .world import Timing

PARAM_FIELDS = tuple(f.name for f in dataclasses.fields(AgentParams) if f.name != "n_orders")
SPEC_FIELDS = ("length", "modes", "condition")
TIMING_FIELDS = tuple(f.name for f in dataclasses.fields(Timing))
VALID = PARAM_FIELDS + SPEC_FIELDS + TIMING_FIELDS
METRICS = metrics.KEYS
"""The metrics of every sweep row (and their `_vector` twins): metrics.summarize's keys."""


def expand(grid: Mapping[str, Sequence] | Sequence[Mapping]) -> list[dict]:
    """Cells of a grid: a mapping name -> values is a Cartesian product; a list of mappings is taken as is."""
    cells = [dict(c) for c in grid] if isinstance(grid, Sequence) else None
    if cells is None:
        if not grid:
            raise ValueError("run_sweep: the grid is empty (give at least one parameter with values)")
        names = list(grid)
        for n in names:
            if len(grid[n]) == 0:
                raise ValueError(f"run_sweep: parameter {n!r} has no values")
        cells = [dict(zip(names, vals)) for vals in itertools.product(*(grid[n] for n in names))]
    if not cells:
        raise ValueError("run_sweep: the grid is empty")
    for c in cells:
        _check_names(c)
    return cells


def _check_names(cell: Mapping):
    bad = [n for n in cell if n not in VALID]
    if bad:
        raise ValueError(f"unknown parameter(s) {bad}; valid names: {', '.join(VALID)}")


def apply(base: TrialSpec, cell: Mapping, seed: int) -> TrialSpec:
    """The spec of one cell and seed (validated: a value out of range raises ValueError here)."""
    _check_names(cell)
    p = {k: v for k, v in cell.items() if k in PARAM_FIELDS}
    t = {k: v for k, v in cell.items() if k in TIMING_FIELDS}
    s = {k: v for k, v in cell.items() if k in SPEC_FIELDS}
    if isinstance(s.get("modes"), str):
        s["modes"] = ModeSchedule.fixed(s["modes"])
    return dataclasses.replace(
        base, params=dataclasses.replace(base.params, **p), timing=dataclasses.replace(base.timing, **t),
        seed=seed, **s,
    )  # fmt: skip


def model_hash(vae) -> str:
    """SHA-256 (first 16 hex digits) of a model's weights: sweep caches belong to one VAE."""
    buf = io.BytesIO()
    torch.save({k: v.cpu() for k, v in vae.state_dict().items()}, buf)
    return hashlib.sha256(buf.getvalue()).hexdigest()[:16]


def focus_hash(focus) -> str:
    """SHA-256 (first 16 hex digits) of focus sets: a cache entry belongs to one model and one set of intentions."""
    h = hashlib.sha256()
    for f in focus:
        h.update(np.ascontiguousarray(f.numpy() if hasattr(f, "numpy") else f, dtype=np.float32).tobytes())
        h.update(b"|")
    return h.hexdigest()[:16]


REQUIRED = ("status", "error", "steps", "numerics", *METRICS, *(f"{m}_vector" for m in METRICS))
"""Fields every cached row must have."""


def _key(spec: TrialSpec, mhash: str, source: str | None = None, record: dict | None = None) -> str:
    """Cache key of one trial: its spec with the condition's sensing resolved, the model + focus-set hash, the
    package's source hash (default: this process's, caches.source_hash()) and the numerics that compute it
    (aifpaper.numerics.record: decoder path, kernel ISA, MKL branch, ATen build, torch, renderer...; default:
    this process's for the spec's condition), since each of them can change the last bits."""
    if record is None:
        record = numerics_of(conditions.load(spec.condition)[0].decoder, spec.scene.renderer)
    blob = json.dumps(
        {
            "spec": conditions.resolve(spec).to_dict(),
            "vae": mhash,
            "source": source or caches.source_hash(),
            "numerics": {k: record[k] for k in numerics.FIELDS},
        },
        sort_keys=True,
        default=str,
    )
    return hashlib.sha256(blob.encode()).hexdigest()[:24]


def summarize_log(log: pd.DataFrame) -> dict:
    """Both metric definitions of one trial log, flattened (target and other object from log.attrs)."""
    row = {"status": log.attrs.get("status", "ok"), "error": log.attrs.get("error"), "steps": len(log)}
    if row["status"] != "ok" or len(log) == 0:
        return row | {m: None for m in METRICS} | {f"{m}_vector": None for m in METRICS}
    orig = metrics.summarize(log, target=log.attrs["target"], other=log.attrs["other"], definition="original")
    vec = metrics.summarize(log, target=log.attrs["target"], other=log.attrs["other"], definition="vector")
    return row | orig | {f"{k}_vector": v for k, v in vec.items()}


def run_batch(specs: Sequence[TrialSpec], vae, focus, device: torch.device | str = "cpu") -> list[dict]:
    """Run one batch of trials (in this process, on `device`) and return one summary row per spec."""
    logs = run_trials(specs, vae, focus, progress=False, on_divergence="mark", device=device)
    return [summarize_log(log) | {"numerics": log.attrs["numerics"]} for log in logs]


def run_sweep(
    base: TrialSpec,
    grid: Mapping[str, Sequence] | Sequence[Mapping],
    seeds: Sequence[int],
    vae=None,
    focus=None,
    executor: Executor | None = None,
    batch_size: int = 64,
    cache: bool = True,
    cache_dir: Path | None = None,
    progress: bool = True,
    device: torch.device | str = "cpu",
) -> pd.DataFrame:
    """Run every cell of `grid` for every seed; one row per (cell, seed), in grid order then seed order.

    vae/focus: None: each spec's condition brings its model and focus sets (aifpaper.condition); a VAE (and
    focus sets, default the shipped ones) replaces them for every cell. A grid may vary "condition".
    executor: any concurrent.futures.Executor (a ProcessPoolExecutor,
    a Dask ``client.get_executor()``); None runs the batches in this process. Every cell is validated
    before any trial runs. device: where each batch's worlds, renderer and agents run (run_trials); results
    are cached per device type too, since a GPU's rounding differs from the CPU's.
    """
    seeds = list(seeds)  # TrialSpec validates each (no silent coercion of 1.7, "3" or True)
    if not seeds:
        raise ValueError("run_sweep: no seeds given")
    if not (isinstance(batch_size, int) and batch_size >= 1):
        raise ValueError(f"run_sweep: batch_size = {batch_size!r} must be an integer >= 1")
    cells = expand(grid)
    jobs = [(c, s, apply(base, c, s)) for c in cells for s in seeds]  # validates every value first
    names = sorted({spec.condition for _, _, spec in jobs})
    if vae is None:
        models = {c: conditions.load(c) for c in names}
    else:
        if focus is None:
            from .vae import load_focus

            focus = load_focus()
        models = {c: (vae, focus) for c in names}
    folder = Path(cache_dir) if cache_dir else paths.build("sweeps")
    mhash = {c: model_hash(v) + focus_hash(f) for c, (v, f) in models.items()}
    where = usable_device(device).type
    renderers = {s.scene.renderer for _, _, s in jobs}
    records = {(c, r): numerics_of(models[c][0].decoder, r, device) for c in names for r in renderers}
    keys = [_key(spec, mhash[spec.condition] + ("" if where == "cpu" else where), None,
                 records[spec.condition, spec.scene.renderer]) for _, _, spec in jobs]  # fmt: skip
    results: dict[str, dict] = {}
    if cache:
        spec_of = {k: spec for (_, _, spec), k in zip(jobs, keys)}
        for k in dict.fromkeys(keys):
            spec = spec_of[k]  # a row is checked against what its trial could give (caches.sweep_row)
            reach = caches.reach_max_px(spec.cam.clip_px, metrics.CENTER)
            check = caches.sweep_row(REQUIRED, spec.length, reach, numerics.FIELDS)
            row = caches.read_json(folder / f"{k}.json", k, REQUIRED, check, root=folder)  # None if damaged
            if row is not None:
                results[k] = row
    first = {k: i for i, k in reversed(list(enumerate(keys)))}  # a repeated cell runs once
    todo = sorted(i for k, i in first.items() if k not in results)
    batches = []
    for c in names:  # one model per batch
        mine = [i for i in todo if jobs[i][2].condition == c]
        batches += [mine[i : i + batch_size] for i in range(0, len(mine), batch_size)]

    def done(batch, rows):
        for i, row in zip(batch, rows):
            results[keys[i]] = row
            if cache:
                caches.write_json(folder / f"{keys[i]}.json", keys[i], row)
            if row["status"] != "ok":
                journal.note("diverged", trial=jobs[i][2].name, cell=jobs[i][0], seed=jobs[i][1], error=row["error"])

    bar = progress_bar(None, progress and bool(todo), total=len(todo), desc=f"sweep {base.name}")
    try:
        if executor is None:
            for batch in batches:
                done(batch, run_batch([jobs[i][2] for i in batch], *models[jobs[batch[0]][2].condition], device))
                bar.update(len(batch))
        else:
            futures = {
                executor.submit(run_batch, [jobs[i][2] for i in b], *models[jobs[b[0]][2].condition], device): b
                for b in batches
            }
            for fut in as_completed(futures):
                done(futures[fut], fut.result())
                bar.update(len(futures[fut]))
    except KeyboardInterrupt:
        where = f"cached in {folder}; rerun the same sweep to compute only the rest" if cache else "not cached"
        print(f"run_sweep interrupted: {len(results)} of {len(set(keys))} trials done, {where}", file=sys.stderr)
        raise
    finally:
        bar.close()
    rows, used = [], {}
    for (cell, seed, spec), k in zip(jobs, keys):
        row = dict(results[k])
        used.setdefault(spec.condition, row.pop("numerics", None))
        rows.append({**{n: _label(v) for n, v in cell.items()}, "seed": seed, "trial": spec.name, **row})
    df = pd.DataFrame(rows)
    df.attrs["numerics"] = used  # per condition: what computed its cells (aifpaper.numerics.record)
    return df


def _label(v):
    return v.label if isinstance(v, ModeSchedule) else v
