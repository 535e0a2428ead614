"""Parameter sweeps: a grid of cells x seeds, run batched, cached per cell under build/sweeps/.

`run_sweep(base, {"alpha": [0.0, 0.5, 1.0]}, seeds=range(5))` returns a tidy DataFrame, one row per cell
and seed: the swept parameters, the seed, every metric under both definitions (`<metric>` for the
author's definitions, `<metric>_vector` for the thesis text's), and the status ("ok" or "diverged").
A repeated or interrupted sweep recomputes only the cells it has no cached result for. A cell's cache key
holds its resolved trial spec, the model's weights, the focus sets and the hash of the package's source
files (aifpaper.plumbing.cache.source_hash), so no edit to the code or the models can bring back a stale entry; each
entry carries its own checksum, and a damaged one is removed and recomputed with a warning.

On a process pool (an executor, or `workers` > 1) the trials are split into tasks for its workers (task_count);
a row's bits depend neither on its batch nor on the process that ran it, so the DataFrame and the cache entries
are those of one process, and no key names the pool. run_trials_pooled does the same for run_trials."""

from __future__ import annotations

import dataclasses
import hashlib
import io
import itertools
import json
import math
import multiprocessing
import os
import sys
from collections.abc import Mapping, Sequence
from concurrent.futures import Executor, ProcessPoolExecutor, as_completed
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
from .trial import TrialSpec, drawn_by, run_trials, usable_device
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


# -- process pools ------------------------------------------------------------------------------------------
MIN_TASK_TRIALS = 32
"""The fewest trials per task where a pool's trials are split further than batch_size: a smaller batch costs
more per agent-step than one more worker wins back (measured on a 2-core machine, run_trials on one thread did
about 0.6x the agent-steps/s of B = 64 at B = 16, and 0.8x at B = 32)."""
MIN_TASK_STEPS = 20_000
"""The fewest agent-steps (trials x steps) per task for which run_sweep and run_trials_pooled start a pool of
their own: each worker is a fresh interpreter that imports torch and aifpaper and loads its models (seconds),
which the work has to pay back."""


def default_workers() -> int:
    """The workers of a default pool, and what an executor is taken to have where no `workers` is given:
    os.cpu_count() (1 where it is unknown)."""
    return os.cpu_count() or 1


def _check_workers(workers: int | None) -> int:
    """`workers` checked (an integer >= 1); None: default_workers()."""
    if workers is None:
        return default_workers()
    if not (isinstance(workers, int) and not isinstance(workers, bool) and workers >= 1):
        raise ValueError(f"workers = {workers!r} must be an integer >= 1 or None")
    return workers


def _init_worker(mode: str, derived: dict | None = None) -> None:
    """A pool worker's start. Unpickling this function imports aifpaper first, which pins the arithmetic before
    numpy and torch load; the worker then checks that it runs the caller's numerics, sets torch to one thread,
    as the agent loop runs, and adopts what the caller has computed from the original's logs
    (condition.derived)."""
    if numerics.MODE != mode:
        raise RuntimeError(f"pool worker: numerics {numerics.MODE!r}, but the caller runs {mode!r}")
    torch.set_num_threads(1)
    conditions.adopt(derived or {})


def process_pool(workers: int | None = None) -> ProcessPoolExecutor:
    """A process pool of `workers` (None: default_workers()) for run_sweep and run_trials_pooled; the caller shuts
    it down (a `with` block). Its workers start by "spawn": each is a fresh interpreter that sees this process's
    environment as it is now (torch is not safe to fork once used, and a forkserver would hand on the
    environment of when it started), and runs _init_worker first, which hands them what this process has
    computed from the original's logs."""
    workers = _check_workers(workers)
    ctx = multiprocessing.get_context("spawn")
    initargs = (numerics.MODE, conditions.derived())
    return ProcessPoolExecutor(workers, mp_context=ctx, initializer=_init_worker, initargs=initargs)


def _split(trials: int, workers: int, steps: int | None = None) -> int:
    """Tasks worth making of `trials` trials for `workers` workers: 2 x workers, as far as each keeps
    MIN_TASK_TRIALS trials and, where `steps` (the agent-steps of all of them) is given, MIN_TASK_STEPS."""
    split = min(2 * workers, trials // MIN_TASK_TRIALS)
    return split if steps is None else min(split, steps // MIN_TASK_STEPS)


def task_count(trials: int, workers: int, batch_size: int, steps: int | None = None) -> int:
    """How many tasks `trials` trials make for a pool of `workers` (before they are split by model): at least
    ceil(trials / batch_size), and where that is fewer, 2 x workers (so that the last task is not left to one
    worker while the others idle), as far as each task keeps MIN_TASK_TRIALS trials and, where `steps` (the
    agent-steps of all the trials) is given, MIN_TASK_STEPS agent-steps."""
    least = math.ceil(trials / batch_size)
    return least if workers <= 1 else max(least, _split(trials, workers, steps))


def _chunks(items: Sequence[int], size: int) -> list[list[int]]:
    """`items` in consecutive chunks of at most `size`, as even as that allows."""
    n = math.ceil(len(items) / size)
    bounds = [i * len(items) // n for i in range(n + 1)]
    return [list(items[a:b]) for a, b in zip(bounds, bounds[1:])]


class _OwnPool:
    """A pool of `workers` started for one call and shut down after it: the workers are waited for, except after
    an exception or an interrupt (what has not started is cancelled and the call returns at once)."""

    def __init__(self, workers: int):
        self.pool = process_pool(workers)

    def __enter__(self) -> ProcessPoolExecutor:
        return self.pool

    def __exit__(self, kind, err, tb) -> None:
        self.pool.shutdown(wait=kind is None, cancel_futures=True)


def run_trials_pooled(
    specs: Sequence[TrialSpec],
    vae=None,
    focus=None,
    pov_steps: Sequence[int] = (),
    on_divergence: str = "raise",
    workers: int | None = None,
    executor: Executor | None = None,
    decoder: str | None = None,
) -> list[pd.DataFrame]:
    """run_trials(specs, vae, focus, pov_steps, progress=False, on_divergence, decoder=decoder) on a process
    pool: the same logs, in order, bit for bit (a trial's log depends neither on its batch nor on the process
    that ran it).

    executor: a pool to run on, of `workers` workers (None: default_workers()); the specs are split into
    task_count tasks. Without one: a pool of `workers` (None: default_workers()) started for the call where
    the specs make at least two tasks of MIN_TASK_TRIALS trials and MIN_TASK_STEPS agent-steps, else (and with
    workers=1) run_trials in this process. A pool's workers load the conditions' models themselves."""
    specs = list(specs)
    w = _check_workers(workers)
    decoder = numerics.decoder_choice(decoder)
    if executor is None:
        if w <= 1 or _split(len(specs), w, sum(s.length for s in specs)) < 2:
            return run_trials(specs, vae, focus, pov_steps=pov_steps, progress=False, on_divergence=on_divergence,
                              decoder=decoder)  # fmt: skip
        with _OwnPool(w) as pool:
            return run_trials_pooled(specs, vae, focus, pov_steps, on_divergence, w, pool, decoder)
    if not specs:
        raise ValueError("run_trials: no specs given")
    size = math.ceil(len(specs) / task_count(len(specs), w, len(specs)))
    futures = [executor.submit(run_trials, [specs[i] for i in part], vae, focus, pov_steps=pov_steps, progress=False,
                               on_divergence=on_divergence, decoder=decoder)
               for part in _chunks(range(len(specs)), size)]  # fmt: skip
    try:
        return [log for fut in futures for log in fut.result()]
    except BaseException:
        for fut in futures:
            fut.cancel()
        raise


def run_batch(specs: Sequence[TrialSpec], vae, focus, device: torch.device | str = "cpu",
              decoder: str | None = None) -> list[dict]:  # fmt: skip
    """Run one batch of trials (in this process, on `device`, with decoder path `decoder`) and return one
    summary row per spec."""
    logs = run_trials(specs, vae, focus, progress=False, on_divergence="mark", device=device, decoder=decoder)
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
    workers: int | None = None,
    decoder: str | None = None,
    renderer: str | None = None,
) -> pd.DataFrame:
    """Run every cell of `grid` for every seed; one row per (cell, seed), in grid order then seed order.

    vae/focus: None: each spec's condition brings its model and focus sets (aifpaper.condition); a VAE (and
    focus sets, default the shipped ones) replaces them for every cell. A grid may vary "condition".
    executor: any concurrent.futures.Executor (a ProcessPoolExecutor, process_pool(), a Dask
    ``client.get_executor()``); None runs the batches in this process, or on a pool of its own (workers).
    batch_size: the most trials per batch. workers: with an executor, how many workers it has (None:
    default_workers(), since an executor's own count is not public), and the trials are split into task_count
    tasks, more than batch_size alone makes where that keeps every worker busy; without one, None or 1 runs
    the batches in this process, and more starts a pool of that many for the call (process_pool) where the
    trials make two tasks or more of MIN_TASK_TRIALS trials and MIN_TASK_STEPS agent-steps. The rows and the
    cache entries are the same either way.
    Every cell is validated before any trial runs. device, decoder and renderer: the numerics of every trial
    (run_trials: where it runs, the decoder path, what draws the images; None: the defaults); each is part
    of the cache key (the device by its type: a GPU's rounding differs from the CPU's).
    """
    seeds = list(seeds)  # TrialSpec validates each (no silent coercion of 1.7, "3" or True)
    if not seeds:
        raise ValueError("run_sweep: no seeds given")
    if not (isinstance(batch_size, int) and batch_size >= 1):
        raise ValueError(f"run_sweep: batch_size = {batch_size!r} must be an integer >= 1")
    w = _check_workers(workers) if executor is not None or workers is not None else 1
    decoder = numerics.decoder_choice(decoder)  # here, not in a worker, which reads its own environment
    cells = expand(grid)
    jobs = [(c, s, drawn_by(apply(base, c, s), renderer)) for c in cells for s in seeds]  # validates every value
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
    records = {(c, r): numerics_of(models[c][0].decoder, r, device, decoder) for c in names for r in renderers}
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
    steps = sum(jobs[i][2].length for i in todo)
    own = executor is None and w > 1 and _split(len(todo), w, steps) >= 2  # a pool of its own pays
    pooled = executor is not None or own
    size = math.ceil(len(todo) / task_count(len(todo), w, batch_size)) if pooled and todo else batch_size
    batches = []
    for c in names:  # one model per batch; on a pool, tasks as even as task_count allows
        mine = [i for i in todo if jobs[i][2].condition == c]
        batches += _chunks(mine, size) if pooled else [mine[i : i + size] for i in range(0, len(mine), size)]

    def done(batch, rows):
        for i, row in zip(batch, rows):
            results[keys[i]] = row
            if cache:
                caches.write_json(folder / f"{keys[i]}.json", keys[i], row)
            if row["status"] != "ok":
                journal.note("diverged", trial=jobs[i][2].name, cell=jobs[i][0], seed=jobs[i][1], error=row["error"])

    def run_on(pool: Executor) -> None:
        futures = {pool.submit(run_batch, [jobs[i][2] for i in b], *models[jobs[b[0]][2].condition], device,
                               decoder): b for b in batches}  # fmt: skip
        try:
            for fut in as_completed(futures):
                done(futures[fut], fut.result())
                bar.update(len(futures[fut]))
        except BaseException:
            for fut in futures:
                fut.cancel()
            raise

    bar = progress_bar(None, progress and bool(todo), total=len(todo), desc=f"sweep {base.name}")
    try:
        if own:
            with _OwnPool(w) as pool:
                run_on(pool)
        elif executor is not None:
            run_on(executor)
        else:
            for batch in batches:
                done(batch, run_batch([jobs[i][2] for i in batch], *models[jobs[batch[0]][2].condition], device,
                                      decoder))  # fmt: skip
                bar.update(len(batch))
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
