"""`aifpaper reproduce | collect | train | trial | bench`: the command line.

Bad input (a config value out of range, an unknown preset, a broken checkpoint, an output folder that
cannot be written, a trial too large for the memory) ends with a one-line message on stderr and exit status
2, never a traceback; output paths and the trial's memory are checked before the work that would fill them.
"""

from __future__ import annotations

import argparse
import json
import os
import stat
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

from .plumbing import paths


def stderr_outputs(path: Path) -> list[str]:
    """The text every code cell of an executed notebook wrote to stderr (notebooks must write none)."""
    nb = json.loads(Path(path).read_text())
    return [
        "".join(o.get("text", ""))
        for c in nb["cells"]
        if c["cell_type"] == "code"
        for o in c.get("outputs", [])
        if o.get("output_type") == "stream" and o.get("name") == "stderr"
    ]


_STOP = threading.Event()  # set when a reproduce run is interrupted: running notebooks then claim nothing


def _execute(nb: Path, out: Path, profile: str) -> dict:
    """Execute one notebook with papermill into out/<name>; its status row (status, stderr outputs, seconds).

    Each notebook has its own kernel (a process), so several can run at once from threads of this one."""
    import papermill as pm
    from traitlets.config import Config

    from .plumbing import journal

    t0 = time.perf_counter()
    print(f"[{profile}] {nb.name} ...", flush=True)
    partial = out / f".partial-{nb.name}"  # papermill saves after every cell; the copy is renamed at the end
    row: dict = {"status": "ok"}
    try:
        # the kernel talks over Unix sockets in a private folder, not over TCP on localhost, so it does not
        # warn on stderr of "running over TCP without encryption"
        with tempfile.TemporaryDirectory(prefix="aifpaper-kernel-") as sockets:
            ipc = Config({"KernelManager": {"transport": "ipc", "ip": os.path.join(sockets, "kernel")}})
            pm.execute_notebook(
                str(nb), str(partial), parameters={"profile": profile}, kernel_name="python3",
                progress_bar=False, cwd=str(nb.parent), log_output=False, config=ipc,
            )  # fmt: skip
    except pm.PapermillExecutionError as err:
        row = {"status": "failed", "error": f"{err.ename}: {err.evalue}"}
        journal.note("notebook-failed", notebook=nb.name, error=row["error"])
    except BaseException:
        partial.unlink(missing_ok=True)  # interrupted: no half-executed copy under any name
        raise
    if _STOP.is_set():  # the run was interrupted while this one ran: its kernel may have been stopped too
        partial.unlink(missing_ok=True)
        raise KeyboardInterrupt
    if partial.exists():
        os.replace(partial, out / nb.name)  # complete (or stopped at its failing cell, marked as such)
    if row["status"] == "ok" and (out / nb.name).exists():
        texts = stderr_outputs(out / nb.name)
        for text in texts:
            journal.note("stderr", notebook=nb.name, text=text.strip()[:300])
        row["stderr_outputs"] = len(texts)
        if texts and profile == "smoke":
            row["status"] = "stderr"
    row["seconds"] = round(time.perf_counter() - t0, 1)
    print(f"[{profile}] {nb.name} {row['seconds']:.1f} s", flush=True)
    return row


def _shipped_numerics() -> dict:
    """The numerics the notebooks run under: the shipped model with the default renderer."""
    from .vae import load_vae
    from .vae.model import numerics_of
    from .world import SceneConfig

    return numerics_of(load_vae().decoder, SceneConfig.renderer)


def _last_seconds(summary: Path) -> dict[str, float]:
    """Seconds per notebook stem of the last complete run (its summary JSON); {} when there is none or it
    cannot be read."""
    try:
        rows = json.loads(summary.read_text())["notebooks"]
        return {str(k): float(v["seconds"]) for k, v in rows.items() if isinstance(v, dict) and "seconds" in v}
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        return {}


def run_order(nbs: list[Path], seconds: dict[str, float]) -> list[Path]:
    """The notebooks longest first by the last run's seconds, so that the pool never ends on one long notebook
    alone; a notebook the last run did not time goes first (it may be long), ties in name order."""
    return sorted(nbs, key=lambda nb: (-seconds.get(nb.stem, float("inf")), nb.name))


def _reproduce(args) -> int:
    """Run the notebooks (`--jobs` at a time, each in its own kernel); build/reproduce-<profile>.json
    (per-notebook status and seconds) is written only when every notebook has run, and each executed copy
    gets its name only once complete."""
    from concurrent.futures import ThreadPoolExecutor

    from .plumbing import atomic, journal, progress

    nbs = sorted(paths.notebooks().glob("[0-9][0-9]_*.ipynb"))
    if args.only:
        nbs = [nb for nb in nbs if any(nb.name.startswith(o) for o in args.only)]
    if not nbs:
        raise ValueError(f"no notebooks match {args.only!r} in {paths.notebooks()}")
    jobs = args.jobs if args.jobs is not None else min(2, os.cpu_count() or 1)
    if jobs < 1:
        raise ValueError(f"--jobs = {jobs} must be at least 1")
    out = paths.build("notebooks", args.profile)
    out.mkdir(parents=True, exist_ok=True)
    summary = paths.build(f"reproduce-{args.profile}.json")
    nbs = run_order(nbs, _last_seconds(summary))
    summary.unlink(missing_ok=True)  # a run that never reaches the end leaves no summary behind
    jpath = paths.build(f"journal-{args.profile}.jsonl")
    jpath.unlink(missing_ok=True)
    os.environ.update({"AIFPAPER_PROFILE": args.profile, "AIFPAPER_JOURNAL": str(jpath), progress.ENV: "0"})
    if args.profile != "smoke":  # the committed figures are the reproduce run's, never a run by hand
        os.environ[paths.FIGURES_ENV] = str(paths.committed_figures())
    if jobs > 1:  # idle OpenMP threads sleep instead of spinning on the core the other notebook needs (measured:
        os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")  # 10 took 31 s beside 09 spinning, 7.9 s passive)
    t_all = time.perf_counter()
    _STOP.clear()
    if jobs == 1 or len(nbs) == 1:
        rows = [_execute(nb, out, args.profile) for nb in nbs]
    else:  # notebooks are independent (each reads the shipped data and writes its own figures)
        pool = ThreadPoolExecutor(min(jobs, len(nbs)))
        futures = [pool.submit(_execute, nb, out, args.profile) for nb in nbs]
        try:
            rows = [f.result() for f in futures]
        except BaseException:
            _STOP.set()  # the notebooks still running discard their copies; the queued ones never start
            pool.shutdown(wait=True, cancel_futures=True)
            raise
        pool.shutdown()
    status = dict(sorted((nb.stem, row) for nb, row in zip(nbs, rows)))  # in name order, whatever ran first
    total = round(time.perf_counter() - t_all, 1)
    failed = [name for name, row in status.items() if row["status"] != "ok"]
    result = {"profile": args.profile, "status": "failed" if failed else "ok", "failed": failed, "total": total,
              "numerics": _shipped_numerics(), "notebooks": status}  # fmt: skip
    atomic.write_text(summary, json.dumps(result, indent=1) + "\n")
    events = journal.read(str(jpath))
    print(f"\nreproduce ({args.profile}): {len(nbs)} notebooks in {total:.0f} s; executed copies in {out}")
    if events:
        print(f"{len(events)} problem(s):")
        for e in events:
            print("  - " + ", ".join(f"{k}={v}" for k, v in e.items()))
    else:
        print("no failed notebooks, no diverged trials")
    return 1 if failed else 0


def _collect(args) -> int:
    from .dataset import DatasetConfig, collect

    frames = collect(DatasetConfig(n_frames=args.frames, seed=args.seed))
    print(f"{len(frames)} frames; visible fraction per ball {frames.visible.mean(0).round(3).tolist()}")
    return 0


def conditions_names() -> tuple[str, ...]:
    """Every condition's name, in the registry's order (aifpaper.condition)."""
    from .condition import conditions

    return tuple(conditions)


def _training_only(args, what: str) -> None:
    """A ValueError when options that only training reads come with `what`."""
    if args.resume or args.max_minutes is not None or args.stop_after_epoch is not None:
        raise ValueError(f"--resume, --max-minutes and --stop-after-epoch apply to training a VAE, not to {what}")


def _train(args) -> int:
    import dataclasses

    from . import vae as V

    if sum(map(bool, (args.calibrated, args.fitted, args.record))) > 1:
        raise ValueError("give one of --calibrated, --fitted and --record")
    if args.record:
        _training_only(args, "--record")
        from .analysis import network

        rec = network.record(args.record)
        path = network.save(rec)
        per = [round(p["mean"], 2) for p in rec["training"]["validation"]["per_ball"]]
        print(f"wrote {path}: {rec['training']['epochs_run']} epochs, held-out mean error per ball {per} px, "
              f"lambda_max(J^T J) {rec['lambda_max_jtj']:.1f}, fit loss {rec['loss']['loss']:.3f}")  # fmt: skip
        return 0
    if args.calibrated:
        _training_only(args, "--calibrated")
        from .fit import build_calibrated

        card = build_calibrated(progress=True)
        cal = card["calibration"]
        print(f"saved the calibrated model: sigma {cal['sigma_px']} px, per-step relaxation rate "
              f"{cal['model_rate']:.4f} (original baseline {cal['target_rate']:.4f})")  # fmt: skip
        return 0
    if args.fitted:
        _training_only(args, "--fitted")
        from .fit import build_fitted

        card = build_fitted(progress=True)
        best, grid = card["fit"]["best"], card["fit"]["grid"]
        loss = min(r["loss"] for r in grid)
        print(f"saved the fitted model: contrast {best['contrast']}, width {best['width_px']} px (loss {loss:.3f} "
              f"over {len(grid)} grid points); lambda_max(J^T J) {card['lambda_max_jtj']:.1f}")  # fmt: skip
        return 0
    from .dataset import DatasetConfig
    from .vae.train import STATE
    from .vae.workflow import state_folder

    # the thesis recipe (lr 1e-3 constant, 1000 warm-up steps, batch 1024, 250 epochs, prior variance 1) or
    # the shipped one, then the options given
    cfg = V.recipes.thesis_network() if args.thesis else V.recipes.ideal()
    changes = {k: getattr(args, k) for k in ("epochs", "batch_size", "prior_var_coord")}
    changes |= V.ARCHS[args.arch] if args.arch else {}
    cfg = dataclasses.replace(cfg, **{k: v for k, v in changes.items() if v is not None})
    what = "the thesis network" if args.thesis else "the shipped recipe"
    data_cfg = DatasetConfig(n_frames=args.frames, seed=0)
    out = V.bundle(args.out)  # a folder; `--out build/exp.pt` is the bundle build/exp/
    state = state_folder(out)  # the resumable training state, kept between invocations
    try:
        _, history, card = V.train_and_save(cfg, data_cfg, out, f"aifpaper train: {what}, {args.frames} frames",
                                            resume=args.resume, max_minutes=args.max_minutes,
                                            stop_after_epoch=args.stop_after_epoch)  # fmt: skip
    except KeyboardInterrupt:
        if (state / STATE).exists():
            print(f"aifpaper train: the state after the last finished epoch is in {state}; rerun with the same "
                  "options and --resume to continue", file=sys.stderr)  # fmt: skip
        raise
    per = [None if p["mean"] is None else round(p["mean"], 2) for p in card["validation"]["per_ball"]]
    print(f"saved the bundle {out} (model, card, history, focus sets); held-out mean error per ball {per} px")
    if history.get("stopped_early"):
        print(f"stopped after epoch {len(history['epochs'])} of {cfg.epochs} (--max-minutes, --stop-after-epoch); "
              f"the state is kept in {state}: rerun with the same options and --resume to continue")  # fmt: skip
    return 0


WRITABLE = "valid: a file in an existing folder that accepts new files"


def _special(path: Path) -> bool:
    """True for an existing file that is neither a regular file nor a folder (a device such as /dev/null)."""
    return path.exists() and not path.is_file() and not path.is_dir()


def _check_writable(flag: str, path: str) -> Path:
    """Fail before the work, not after it: `path` must be a new file or a writable regular one (os.access) in
    an existing folder that accepts new files (os.access, then tried by creating and removing an empty file
    there). An existing file that is not a regular one is written in place, never renamed over: a named pipe
    must be writable (os.access; a probe would end its reader's input); a device must also take an empty
    write, so /dev/null passes and /dev/full (no space left on device) fails here, not after the work.
    ValueError naming the flag and value."""
    p = Path(path)
    if not str(path).strip():
        raise ValueError(f"{flag} = {path!r} is empty ({WRITABLE})")
    if p.is_dir():
        raise ValueError(f"{flag} = {path!r} is a folder ({WRITABLE})")
    if _special(p):  # /dev/null, a named pipe: written in place, never renamed over
        if not os.access(p, os.W_OK):
            raise ValueError(f"{flag} = {path!r} cannot be written: permission denied ({WRITABLE})")
        if not stat.S_ISFIFO(p.stat().st_mode):
            try:
                fd = os.open(p, os.O_WRONLY | os.O_NONBLOCK)
                try:
                    os.write(fd, b"")
                finally:
                    os.close(fd)
            except OSError as err:
                raise ValueError(f"{flag} = {path!r} cannot be written: {err.strerror} ({WRITABLE})") from err
        return p
    if p.exists() and not os.access(p, os.W_OK):
        raise ValueError(f"{flag} = {path!r} cannot be written: the file exists and is read-only ({WRITABLE})")
    folder = p.parent
    if not folder.is_dir():
        why = "is not a folder" if folder.exists() else "does not exist"
        raise ValueError(f"{flag} = {path!r} cannot be written: the folder {folder} {why} ({WRITABLE})")
    if not os.access(folder, os.W_OK | os.X_OK):
        raise ValueError(
            f"{flag} = {path!r} cannot be written: the folder {folder} refuses new files (permission denied; "
            f"{WRITABLE})"
        )
    try:
        fd, probe = tempfile.mkstemp(dir=folder, prefix=".aifpaper-probe-")
        os.close(fd)
        os.remove(probe)
    except OSError as err:
        raise ValueError(
            f"{flag} = {path!r} cannot be written: the folder {folder} refuses new files ({err.strerror}; {WRITABLE})"
        ) from err
    return p


def _model(path: str | None, condition: str):
    """(vae, focus sets) of `trial --vae PATH` (a VAE bundle folder or its model.pt) or, with no path, of the
    condition. A card whose content has the wrong shape (a list where a mapping belongs, a missing field) is
    a one-line error naming the card, not an AttributeError, TypeError or KeyError from deep inside."""
    from . import condition as conditions
    from . import vae as V

    if path is None:
        bundle = conditions.VAES[conditions.get(condition).vae]
        where = f"the model of condition {condition!r}"

        def load():
            return conditions.load(condition)
    else:
        bundle, where = path, f"trial --vae = {path!r}"
        valid = "valid: a VAE bundle folder written by `aifpaper train --out FOLDER`, e.g. data/ideal, or its model.pt"
        if not path.strip():
            raise ValueError(f"{where} is empty ({valid})")
        pt = V.paths(path)["pt"]
        if Path(path).is_dir() and not pt.is_file():
            raise ValueError(f"{where} is a folder but not a VAE bundle: it holds no {pt.name} ({valid})")

        def load():
            return V.load_vae(path), V.load_focus(path)

    try:
        return load()
    except (AttributeError, TypeError, KeyError) as err:
        card = V.paths(bundle)["card"]
        why = f"{type(err).__name__}: {_message(err)}"
        raise ValueError(f"{where}: its model card {card} is malformed ({why}); {V.REGENERATE}") from err


def _trial(args) -> int:
    import dataclasses

    from . import metrics
    from .plumbing import atomic
    from .sweep import apply
    from .trial import check_memory, presets, run_trials

    spec = presets[args.preset]
    cell = dict(_assignment(a) for a in args.set or [])
    spec = apply(spec, cell, args.seed if args.seed is not None else spec.seed)
    if args.condition is not None:  # none: the preset's own (ideal3 for the three-ball presets)
        spec = dataclasses.replace(spec, condition=args.condition)
    if args.length is not None:  # --length 0 is an error, never "the preset's length"
        spec = dataclasses.replace(spec, length=args.length)
    if args.out is not None:
        _check_writable("trial --out", args.out)
    check_memory([spec])  # before the model loads
    vae, focus = _model(args.vae, spec.condition)
    (log,) = run_trials([spec], vae, focus)
    try:
        if args.out is not None and _special(Path(args.out)):
            log.to_csv(args.out, index=False)
        elif args.out is not None:
            atomic.write(args.out, lambda tmp: log.to_csv(tmp, index=False))
    except OSError as err:
        if err.filename is None and err.strerror:  # a failed write names no file: name the one given
            raise OSError(err.errno, err.strerror, args.out) from err
        raise
    m = metrics.summarize(log, target=spec.target, other=spec.other)
    print(json.dumps({"preset": spec.name, "seed": spec.seed, "steps": len(log), **m}, indent=1))
    return 0


def _assignment(text: str) -> tuple[str, object]:
    """'alpha=0.3' -> ("alpha", 0.3); 'modes=mean' -> ("modes", "mean")."""
    if "=" not in text:
        raise ValueError(f"--set {text!r}: expected NAME=VALUE, e.g. --set alpha=0.3")
    name, value = text.split("=", 1)
    try:
        return name.strip(), int(value) if value.strip().lstrip("-").isdigit() else float(value)
    except ValueError:
        return name.strip(), value.strip()


def _bench(args) -> int:
    if args.json is not None:  # before the benchmark's imports: a bad path fails at once
        _check_writable("bench --json", args.json)
    if args.device is not None:
        from .bench import device_run

        device_run(args.device, json_path=args.json)
        return 0
    from .bench import run

    run(quick=args.quick, json_path=args.json, reproduce=args.reproduce)
    return 0


def _book(args) -> int:
    from . import book

    print(f"book ({args.profile}): {book.build(args.profile, out=args.out)}")
    return 0


def _list(args) -> int:
    from .condition import conditions
    from .trial import presets

    print("presets (aifpaper trial NAME):")
    for name, s in presets.items():
        balls = s.scene.balls
        moving = sorted({b.motion for b in balls} - {"static"})
        att = "needs" if s.attention.kind == "needs" else f"timer every {s.attention.period} steps"
        print(
            f"  {name:32s} {s.length:4d} steps; {len(balls)} {'moving' if moving else 'static'} balls, target "
            f"{balls[s.target].name}; modes {s.modes.label}; attention {att}; "
            + (f"original log {s.reference}" if s.reference else "no original log (beyond the thesis)")
        )
    print("conditions (--condition NAME):")
    for c in conditions.values():
        print(f"  {c.name:32s} {c.description}")
    return 0


class _NotAnInteger(str):
    """The text of an integer option that is not an integer: reported by main as one line after parsing
    (argparse would print its usage first)."""

    def __new__(cls, flag: str, text: str, valid: str):
        self = super().__new__(cls, text)
        self.message = f"{flag} = {text!r} is not an integer (valid: {valid})"
        return self


def _integer(flag: str, valid: str):
    """argparse `type` of an integer option: int(text), else a _NotAnInteger that main reports."""

    def parse(text: str) -> int | _NotAnInteger:
        try:
            return int(text)
        except ValueError:
            return _NotAnInteger(flag, text, valid)

    return parse


def _check_integers(args: argparse.Namespace) -> None:
    """ValueError naming the first integer option given a value that is not an integer."""
    for value in vars(args).values():
        if isinstance(value, _NotAnInteger):
            raise ValueError(value.message)


class _Help(argparse.ArgumentDefaultsHelpFormatter):
    """`--help` gives each option's default, except where there is none to give (None, a flag's False) or the
    help text already says it."""

    def _get_help_string(self, action):
        if action.default is None or action.default is False or "default" in (action.help or ""):
            return action.help
        return super()._get_help_string(action)


def parser() -> argparse.ArgumentParser:
    from . import __version__

    p = argparse.ArgumentParser(prog="aifpaper", description=__doc__.splitlines()[0], formatter_class=_Help)
    p.add_argument("--version", action="version", version=f"aifpaper {__version__}")
    sub = p.add_subparsers(dest="cmd", required=True)

    def add(name: str, text: str) -> argparse.ArgumentParser:
        return sub.add_parser(name, help=text, description=text, formatter_class=_Help)

    add("list", "the presets and conditions").set_defaults(fn=_list)
    bk = add("book", "build the static HTML book of the executed notebooks (after `aifpaper reproduce`)")
    bk.add_argument("--profile", default="default", help="whose executed notebooks: smoke, default or full")
    bk.add_argument("--out", type=Path, help="the book's folder (default build/book/, smoke: build/book-smoke/): "
                    "a new or empty folder, or one an earlier `aifpaper book` wrote; any other is refused")  # fmt: skip
    bk.set_defaults(fn=_book)
    r = add("reproduce", "run every notebook in order with papermill")
    r.add_argument(
        "--profile",
        default="default",
        choices=["smoke", "default", "full"],
        help="smoke: make test's; full retrains the VAE",
    )
    r.add_argument("--only", nargs="*", help="notebook number prefixes, e.g. 03 04 (none: every notebook)")
    r.add_argument("--jobs", type=_integer("reproduce --jobs", "an integer >= 1"),
                   help="notebooks run at once, each in its own kernel (default: 2, or 1 on one core); the figures "
                   "do not depend on it")  # fmt: skip
    r.set_defaults(fn=_reproduce)
    c = add("collect", "render (or load from build/) the VAE training frames")
    c.add_argument("--frames", type=_integer("collect --frames", "an integer >= 1"), default=47_000,
                   help="number of frames")  # fmt: skip
    c.add_argument("--seed", type=_integer("collect --seed", "an integer >= 0"), default=0,
                   help="seed of the ball layouts and camera poses")  # fmt: skip
    c.set_defaults(fn=_collect)
    t = add("train", "train a VAE (the shipped recipe unless options say otherwise)")
    t.add_argument("--arch", choices=["compact", "resnet"], help="none: the shipped model's recipe")
    t.add_argument("--epochs", type=int, help="none: the recipe's")
    t.add_argument("--batch-size", type=int, help="none: the recipe's")
    t.add_argument("--prior-var-coord", type=float, help="prior variance of the coordinate latents (thesis: 1.0)")
    t.add_argument("--thesis", action="store_true", help="the thesis network and training (about a day on a CPU)")
    t.add_argument("--calibrated", action="store_true", help="the thesis-relax model into data/calibrated/")
    t.add_argument(
        "--fitted",
        action="store_true",
        help="fit the thesis perception model into data/fitted/ "
        "(a grid over the blob decoder's contrast and width, minutes)",
    )
    t.add_argument(
        "--record",
        metavar="DIR",
        help="measure a trained thesis-network bundle DIR (aifpaper train --thesis --out DIR) and write its "
        "record, data/thesis-network.json (its training and perception; notebook 08), instead of training",
    )
    t.add_argument("--frames", type=int, default=47_000, help="training frames")
    t.add_argument("--out", default=str(paths.build("vae", "vae.pt")), help="the bundle (folder, or its model.pt)")
    t.add_argument(
        "--resume",
        action="store_true",
        help="continue the last run of the same options and --out from its training state, written after every "
        f"epoch to {paths.build('train')}/<bundle name>-<hash of its path>/ and deleted when a run completes its "
        "epochs; starts from scratch when there is none. Without --resume a run starts over and replaces the state",
    )
    t.add_argument(
        "--max-minutes",
        type=float,
        help="stop after the first epoch that ends past this many minutes of this invocation (the bundle is "
        "written, the state kept for --resume)",
    )
    t.add_argument(
        "--stop-after-epoch",
        type=_integer("train --stop-after-epoch", "an integer >= 1"),
        metavar="N",
        help="train no epoch past epoch N (counted from the start); with --resume from a state at epoch N or "
        "later, write the bundle of that state without training",
    )
    t.set_defaults(fn=_train)
    tr = add("trial", "run one preset trial and print its metrics")
    tr.add_argument("preset", help="a preset name (aifpaper list)")
    tr.add_argument("--seed", type=_integer("trial --seed", "an integer in [0, 2^63 - 1]"),
                    help="integer in [0, 2^63 - 1] (none: the preset's)")  # fmt: skip
    tr.add_argument("--length", type=_integer("trial --length", "an integer >= 1 (agent steps)"),
                    help="agent steps, >= 1 (none: the preset's)")  # fmt: skip
    tr.add_argument("--out", help="write the log as CSV (into an existing folder)")
    tr.add_argument("--set", action="append", metavar="NAME=VALUE", help="change a parameter, e.g. alpha=0.3")
    tr.add_argument("--condition", choices=list(conditions_names()), metavar="CONDITION",
                    help=f"one of {', '.join(conditions_names())} (aifpaper list describes them; none: the preset's "
                    "own, thesis or, for the three-ball presets, ideal3)")  # fmt: skip
    tr.add_argument(
        "--vae", help="a VAE bundle folder (or its model.pt) instead of the condition's model, focus sets too"
    )
    tr.set_defaults(fn=_trial)
    b = add("bench", "benchmarks (ratios measured in one run)")
    b.add_argument("--quick", action="store_true", help="a run under a minute")
    b.add_argument("--json", help="write the results as JSON to this path (into an existing folder)")
    b.add_argument("--reproduce", action="store_true", help="also time `make reproduce` (default profile)")
    b.add_argument("--device", help="instead: the short bench on an accelerator (e.g. cuda): its FP32 peak and "
                   "run_trials at B = 256 / 1024 / 4096 as fractions of its ceiling")  # fmt: skip
    b.set_defaults(fn=_bench)
    return p


def _out_of_memory(err: BaseException) -> bool:
    """True for torch's allocation failures: a RuntimeError (CPU allocator) or torch.OutOfMemoryError (CUDA)."""
    text = str(err)
    return isinstance(err, RuntimeError) and ("can't allocate memory" in text or "out of memory" in text.lower())


def _message(err: BaseException) -> str:
    """The one-line text of an error: a KeyError's own message, an operating-system error's file and reason, a
    memory error's size (numpy names it; one without a message is "out of memory")."""
    if isinstance(err, KeyError) and err.args:
        text = str(err.args[0])
    elif isinstance(err, MemoryError) and not str(err).strip():
        text = "out of memory"
    elif isinstance(err, OSError) and err.filename is not None and err.strerror:
        names = str(err.filename) + (f" -> {err.filename2}" if err.filename2 is not None else "")
        text = f"{names}: {err.strerror}"
    else:
        text = str(err)
    return " ".join(text.split()) or type(err).__name__


def main(argv: list[str] | None = None) -> int:
    args = parser().parse_args(argv)
    try:
        _check_integers(args)
        return args.fn(args)
    except KeyboardInterrupt:
        print("aifpaper: interrupted; finished results are kept, rerun to continue", file=sys.stderr)
        return 130
    except (ValueError, KeyError, TypeError, FloatingPointError, OSError, MemoryError,
            subprocess.CalledProcessError) as err:  # fmt: skip
        print(f"aifpaper: error: {_message(err)}", file=sys.stderr)
        return 2
    except RuntimeError as err:
        if not _out_of_memory(err):
            raise
        print(f"aifpaper: error: {_message(err)}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
