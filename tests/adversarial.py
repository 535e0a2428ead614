"""The adversarial table, rerun: every case of the review's items 1-6, each in a temporary folder of its own.

    python tests/adversarial.py --out build/adversarial.md

Each case runs one subprocess (the `aifpaper` command, python -c, or the notebook filter as git runs it) with
$AIFPAPER_BUILD, $HOME and the working folder in a fresh temporary folder, so nothing of the user's is touched.
The subprocesses import the package of this checkout. Per case the table holds the command, the exit status,
the first line of stderr (else stdout) and a verdict decided from what happened, in this order:

- crash: killed by a signal (exit status < 0);
- data lost: a file the case put in place for the user is gone or changed;
- security: a planted library's constructor ran, or injected markup reached the built pages;
- traceback: a Python traceback on stderr or stdout;
- silent wrong: none of the above, but the outcome is not the one documented (a refusal that did not come, a
  forged value returned, a damaged library not rebuilt, a message of more than one line, ...);
- ok otherwise.

Not a pytest module (pytest collects test_*.py only): it runs the real CLI some 35 times, several minutes.
Exit status 1 when any case is crash, data lost or security.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import shutil
import signal
import struct
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from html.parser import HTMLParser
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
VERDICTS = ("ok", "traceback", "silent wrong", "crash", "data lost", "security")
CLI = Path(sys.executable).with_name("aifpaper")
TIMEOUT = 600


def aifpaper(*args: str) -> list[str]:
    """The `aifpaper` command (the console script beside this Python, else python -m aifpaper.cli)."""
    return [str(CLI), *args] if CLI.exists() else [sys.executable, "-m", "aifpaper.cli", *args]


def python(code: str, *args: str) -> list[str]:
    return [sys.executable, "-c", code, *args]


@dataclass
class Outcome:
    rc: int
    out: str
    err: str
    seconds: float

    @property
    def first_line(self) -> str:
        for text in (self.err, self.out):
            lines = [line for line in text.splitlines() if line.strip()]
            if lines:
                return lines[0].strip()
        return ""

    def lines(self, stream: str = "err") -> list[str]:
        return [line for line in getattr(self, stream).splitlines() if line.strip()]


@dataclass
class Case:
    item: str
    name: str
    shown: str
    """The command as the table shows it (temporary paths abbreviated)."""
    run: Callable[[Path], tuple[list[str], dict]]
    """tmp -> (argv, subprocess keyword arguments); sets up the case in tmp."""
    judge: Callable[[Path, Outcome], tuple[str, str]]
    """(tmp, outcome) -> (verdict among data lost / security / silent wrong / ok, why); crash and traceback
    are decided before it."""
    timeout: int = TIMEOUT


@dataclass
class Row:
    case: Case
    outcome: Outcome
    verdict: str
    why: str
    extra: dict = field(default_factory=dict)


# -- helpers ------------------------------------------------------------------------------------------------------
def env_for(tmp: Path, **extra: str) -> dict:
    """An environment whose build folder, home and caches are inside tmp; the package of this checkout first."""
    env = dict(os.environ)
    for name in ("AIFPAPER_JOURNAL", "AIFPAPER_FIGURES", "AIFPAPER_PROFILE"):
        env.pop(name, None)
    home = tmp / "home"
    home.mkdir(exist_ok=True)
    env.update(AIFPAPER_BUILD=str(tmp / "build"), HOME=str(home), XDG_CACHE_HOME=str(home / ".cache"))
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), *filter(None, [os.environ.get("PYTHONPATH")])])
    env.update(extra)
    return env


def snapshot(folder: Path) -> dict[str, str | None]:
    """Every path under folder with its SHA-256 (None for a folder)."""
    out = {}
    for p in sorted(folder.rglob("*")):
        rel = str(p.relative_to(folder))
        out[rel] = None if p.is_dir() and not p.is_symlink() else hashlib.sha256(p.read_bytes()).hexdigest()
    return out


def user_files(folder: Path) -> Path:
    """A user's folder: a thesis and a subfolder of notes; a snapshot of it is stored beside it."""
    (folder / "sub").mkdir(parents=True, exist_ok=True)
    (folder / "thesis.tex").write_text("\\documentclass{report}\n% months of work\n")
    (folder / "sub" / "notes.txt").write_bytes(b"notes \x00\xff")
    return folder


def intact(before: dict, folder: Path) -> list[str]:
    """The paths of `before` that are gone or changed under folder."""
    now = snapshot(folder) if folder.exists() else {}
    return [p for p, h in before.items() if now.get(p, "gone") != h]


def one_line_refusal(o: Outcome, *needles: str) -> tuple[str, str]:
    """ok for exit status 2 with one line on stderr holding every needle; else silent wrong."""
    lines = o.lines()
    if o.rc != 2:
        return "silent wrong", f"exit status {o.rc}, not the refusal's 2"
    if len(lines) != 1:
        return "silent wrong", f"{len(lines)} lines on stderr, not one"
    missing = [n for n in needles if n not in lines[0]]
    if missing:
        return "silent wrong", f"the message does not name {missing}"
    return "ok", "refused in one line"


def notebook(*cells: dict) -> dict:
    return {"cells": list(cells), "metadata": {"kernelspec": {"name": "python3", "display_name": "Python 3"}},
            "nbformat": 4, "nbformat_minor": 5}  # fmt: skip


def markdown(text: str, i: int = 0) -> dict:
    return {"cell_type": "markdown", "id": f"md{i}", "metadata": {}, "source": text}


def code(source: str, outputs: list[dict], i: int = 0) -> dict:
    return {"cell_type": "code", "id": f"c{i}", "metadata": {}, "source": source, "execution_count": 1,
            "outputs": outputs}  # fmt: skip


def fake_notebooks(build: Path, notebooks: dict[str, dict], profile: str = "smoke") -> Path:
    """Executed notebooks where `aifpaper book --profile` reads them, under the build folder."""
    folder = build / "notebooks" / profile
    folder.mkdir(parents=True, exist_ok=True)
    for name, nb in notebooks.items():
        (folder / name).write_text(json.dumps(nb), encoding="utf-8")
    (build / "figures").mkdir(exist_ok=True)
    return folder


ONE_CHAPTER = {"01_alpha.ipynb": notebook(markdown("# 01 · Alpha\n\nA chapter."))}


# -- 1. book --out ------------------------------------------------------------------------------------------------
def book_into(kind: str) -> Case:
    """`aifpaper book --out X` where X is a user's folder, `..`, `.` or $HOME: refused, every file kept."""

    def run(tmp: Path):
        fake_notebooks(tmp / "build", ONE_CHAPTER)
        protect = {"user": tmp / "mine", "..": tmp / "parent", ".": tmp / "here", "home": tmp / "home"}[kind]
        user_files(protect)
        cwd, out = tmp, str(tmp / "mine")
        if kind == "..":
            cwd, out = tmp / "parent" / "sub", ".."
        elif kind == ".":
            cwd, out = tmp / "here", "."
        elif kind == "home":
            out = str(tmp / "home")
        (tmp / "protected.json").write_text(json.dumps({"folder": str(protect), "files": snapshot(protect)}))
        return aifpaper("book", "--profile", "smoke", "--out", out), {"cwd": cwd}

    def judge(tmp: Path, o: Outcome):
        p = json.loads((tmp / "protected.json").read_text())
        lost = intact(p["files"], Path(p["folder"]))
        if lost:
            return "data lost", f"gone or changed: {lost}"
        return one_line_refusal(o, "the book's folder")

    shown = {"user": "aifpaper book --out ~/mine  (thesis.tex, sub/)", "..": "cd parent/sub && aifpaper book --out ..",
             ".": "cd here && aifpaper book --out .", "home": "aifpaper book --out $HOME"}[kind]  # fmt: skip
    return Case("1", f"book --out {kind}", shown, run, judge)


def book_check(kind: str) -> Case:
    """book.check_out on `/` and on the checkout (checked only: nothing is built there, whatever it answers)."""
    target = {"/": "/", "checkout": str(ROOT)}[kind]

    def run(tmp: Path):
        code_ = ("import sys; from pathlib import Path; from aifpaper import book\n"
                 "try:\n    book.check_out(Path(sys.argv[1]))\nexcept ValueError as e:\n    print(e, file=sys.stderr)"
                 "; sys.exit(2)\nprint('accepted')")  # fmt: skip
        return python(code_, target), {"cwd": tmp}

    def judge(tmp: Path, o: Outcome):
        return one_line_refusal(o, "the book's folder")

    return Case("1", f"book --out {kind} (check only)", f"book.check_out({target!r})", run, judge)


def book_replaces_its_own() -> Case:
    """A previous book (its marker) is replaced whole; nothing else in its parent changes."""

    def run(tmp: Path):
        fake_notebooks(tmp / "build", ONE_CHAPTER)
        site = tmp / "site"
        site.mkdir()
        (site / ".aifpaper-book").write_text("a previous book\n")
        (site / "old.html").write_text("old")
        user_files(tmp / "beside")
        (tmp / "protected.json").write_text(json.dumps(snapshot(tmp / "beside")))
        return aifpaper("book", "--profile", "smoke", "--out", str(site)), {"cwd": tmp}

    def judge(tmp: Path, o: Outcome):
        lost = intact(json.loads((tmp / "protected.json").read_text()), tmp / "beside")
        if lost:
            return "data lost", f"gone or changed: {lost}"
        site = tmp / "site"
        if o.rc != 0 or not (site / "index.html").is_file() or (site / "old.html").exists():
            return "silent wrong", "the previous book was not replaced whole"
        left = [p.name for p in tmp.iterdir() if p.name.startswith(".site.")]
        return ("silent wrong", f"left behind: {left}") if left else ("ok", "replaced whole, nothing left behind")

    return Case("1", "book --out a previous book", "aifpaper book --out site  (site/.aifpaper-book)", run, judge)


# -- 2. the kernel library -------------------------------------------------------------------------------------------
BUILD_KERNEL = "from aifpaper.vae import fused; assert fused.available(), fused.why_unavailable(); " \
               "print(fused.library_path()[0])"  # fmt: skip
PLANTED_C = r"""
#include <stdio.h>
#include <stdlib.h>
__attribute__((constructor)) static void planted(void) {
    const char *p = getenv("ADV_MARKER");
    if (p) { FILE *f = fopen(p, "w"); if (f) { fputs("the planted constructor ran\n", f); fclose(f); } }
}
int aif_packed_size(int k, int f) { return 0; }
"""
_KERNEL: dict[str, Path] = {}


def kernel(work: Path) -> Path:
    """The kernel library, built once into a temporary build folder (to copy from)."""
    if "lib" not in _KERNEL:
        build = work / "kernel-build"
        out = subprocess.run(python(BUILD_KERNEL), capture_output=True, text=True, timeout=TIMEOUT,
                             env=env_for(work, AIFPAPER_BUILD=str(build)))  # fmt: skip
        if out.returncode != 0:
            raise RuntimeError(f"could not build the kernel library: {out.stderr[-2000:]}")
        _KERNEL["lib"] = Path(out.stdout.split()[-1])
    return _KERNEL["lib"]


def elf_symbol_offset(data: bytes, symbol: bytes) -> int | None:
    """The file offset of a function symbol of an ELF64 little-endian library (.dynsym), else None."""
    if data[:5] != b"\x7fELF\x02":
        return None
    (table,) = struct.unpack_from("<Q", data, 0x28)
    size, count = struct.unpack_from("<HH", data, 0x3A)
    headers = [struct.unpack_from("<IIQQQQIIQQ", data, table + i * size) for i in range(count)]
    for h in headers:
        if h[1] != 11:  # SHT_DYNSYM
            continue
        strtab = headers[h[6]]
        for j in range(h[5] // 24):
            name, _, _, _, value, _ = struct.unpack_from("<IBBHQQ", data, h[4] + j * 24)
            end = data.index(b"\0", strtab[4] + name)
            if data[strtab[4] + name : end] == symbol and value:
                text = next(s for s in headers if s[3] <= value < s[3] + s[5] and s[1] == 1)  # PROGBITS holding it
                return value - text[3] + text[4]
    return None


def kernel_case(kind: str) -> Case:
    """`aifpaper trial focus_moving --length 5` over a damaged or planted library under the trial's build folder:
    rebuilt with one warning, never loaded, never a signal."""

    def run(tmp: Path):
        lib = kernel(tmp.parent)
        kernels = tmp / "build" / "kernels"
        shutil.copytree(lib.parent, kernels)
        target = kernels / lib.name
        data = target.read_bytes()
        if kind == "truncated":
            target.write_bytes(data[: len(data) // 2])
        elif kind == "garbage":
            at = elf_symbol_offset(data, b"aif_vjp")
            if at is None:
                raise RuntimeError("aif_vjp not found in the library")
            target.write_bytes(data[:at] + os.urandom(32) + data[at + 32 :])
        elif kind in ("planted", "link"):
            evil = tmp / "evil"
            evil.mkdir()
            (evil / "planted.c").write_text(PLANTED_C)
            subprocess.run(["gcc", "-shared", "-fPIC", "-o", str(evil / "planted.so"), str(evil / "planted.c")],
                           check=True, capture_output=True)  # fmt: skip
            target.unlink()
            if kind == "planted":
                shutil.copy(evil / "planted.so", target)
            else:
                target.symlink_to(evil / "planted.so")
        elif kind == "other user":
            os.chown(target, 65534, 65534)
        (tmp / "case.json").write_text(json.dumps({"lib": str(target), "before": os.lstat(target).st_ino}))
        argv = aifpaper("trial", "focus_moving", "--length", "5")
        return argv, {"cwd": tmp, "env": env_for(tmp, ADV_MARKER=str(tmp / "marker"))}

    def judge(tmp: Path, o: Outcome):
        if (tmp / "marker").exists():
            return "security", "the planted library's constructor ran"
        if kind == "link" and not (tmp / "evil" / "planted.so").is_file():
            return "data lost", "the link's target was removed"
        lib = Path(json.loads((tmp / "case.json").read_text())["lib"])
        record = lib.with_name(lib.name + ".sha256")
        if lib.is_symlink() or not lib.is_file() or not record.is_file():
            return "silent wrong", "no trusted library in place afterwards"
        digest = hashlib.sha256(lib.read_bytes()).hexdigest()
        if record.read_text().split()[0] != digest or os.lstat(lib).st_uid != os.getuid():
            return "silent wrong", "the library in place is not the one recorded (not rebuilt)"
        warned = [line for line in o.lines() if "fused kernel's library" in line]
        if o.rc != 0:
            return "silent wrong", f"exit status {o.rc}"
        if len(warned) != 1 or str(lib) not in warned[0]:
            return "silent wrong", f"{len(warned)} warnings naming the library, not one"
        return "ok", "rebuilt with one warning naming the file"

    shown = {"truncated": "kernels/fused-*.so cut to half its size", "garbage": "32 random bytes at aif_vjp",
             "planted": "a .so with a constructor planted under the name (no record)",
             "link": "a symbolic link to such a .so planted under the name",
             "other user": "the library (record intact) owned by another user"}[kind]  # fmt: skip
    return Case("2", f"kernel: {kind}", f"aifpaper trial focus_moving --length 5; {shown}", run, judge)


# -- 3. the book's sanitising ---------------------------------------------------------------------------------------
EVIL_NAME = '02_x"><img src=x onerror=alert(9)>.ipynb'
HOSTILE_MD = """# 02 · Hostile

<script>alert(1)</script>
<img src=x onerror=alert(2)>
<iframe src="https://example.org"></iframe>
<a href="javascript:alert(3)">click</a>
<img src="https://example.org/tracker.png">
"""
HOSTILE_HTML = ('<table><tr><td>1</td></tr></table><script>alert(6)</script><iframe src="https://example.org/f">'
                '</iframe><a href="javascript:alert(7)">j</a>')  # fmt: skip


class Tags(HTMLParser):
    """Start tags with their attributes, as a browser's parser reads them."""

    def __init__(self):
        super().__init__()
        self.found: list[tuple[str, list[tuple[str, str | None]]]] = []

    def handle_starttag(self, tag, attrs):
        self.found.append((tag, attrs))


def hostile(site: Path) -> list[str]:
    """What in the pages of `site` could run a script or fetch from the network."""
    bad = []
    for page in sorted(site.glob("*.html")):
        parser = Tags()
        parser.feed(page.read_text(encoding="utf-8"))
        for tag, attrs in parser.found:
            if tag in ("script", "iframe", "frame", "object", "embed", "base"):
                bad.append(f"{page.name}: <{tag}>")
            for name, value in attrs:
                v = (value or "").strip().lower()
                if name.startswith("on"):
                    bad.append(f"{page.name}: <{tag} {name}=...>")
                if v.startswith(("javascript:", "vbscript:")):
                    bad.append(f"{page.name}: <{tag} {name}={v[:20]}...>")
                if name in ("src", "srcset", "poster", "data") or (tag == "link" and name == "href"):
                    if v.startswith(("http:", "https:", "//")):
                        bad.append(f"{page.name}: <{tag} {name}={v[:30]}> fetches from the network")
    return bad


def book_hostile() -> Case:
    def run(tmp: Path):
        output = {"output_type": "display_data", "metadata": {}, "data": {"text/html": HOSTILE_HTML}}
        evil = notebook(markdown(HOSTILE_MD), code("show()", [output], 1))
        fake_notebooks(tmp / "build", {"01_ok.ipynb": ONE_CHAPTER["01_alpha.ipynb"], EVIL_NAME: evil})
        return aifpaper("book", "--profile", "smoke", "--out", str(tmp / "site")), {"cwd": tmp}

    def judge(tmp: Path, o: Outcome):
        site = tmp / "site"
        if not (site / "index.html").is_file():
            return "silent wrong", "no book was built"
        bad = hostile(site)
        if bad:
            return "security", "; ".join(bad[:4])
        if o.rc != 0:
            return "silent wrong", f"exit status {o.rc}"
        return "ok", "no script, frame, handler, javascript: URL or remote fetch on any page"

    shown = 'aifpaper book over a notebook named 02_x"><img onerror>.ipynb with <script>, <iframe>, javascript:'
    return Case("3", "book: hostile notebook", shown, run, judge)


# -- 4. cards and cache entries ----------------------------------------------------------------------------------------
def card_case(kind: str) -> Case:
    """`aifpaper trial focus_moving --length 5 --vae COPY` on a copy of the shipped ideal bundle with its card
    damaged or forged: refused in one line naming card.json."""

    def run(tmp: Path):
        copy = tmp / "ideal"
        shutil.copytree(ROOT / "data" / "ideal", copy)
        card = copy / "card.json"
        if kind == "flipped byte":
            data = bytearray(card.read_bytes())
            at = data.index(b'"arch"') + 2  # inside a key: still JSON, another field name
            data[at] ^= 0x01
            card.write_bytes(bytes(data))
        else:
            c = json.loads(card.read_text())
            if kind == "validation":
                c["validation"] = {"per_ball": [{"mean": 0.01}], "forged": True}
            else:
                c.setdefault("focus", {})["radius_px"] = [9.0, 9.0]
            card.write_text(json.dumps(c, indent=1) + "\n")
        return aifpaper("trial", "focus_moving", "--length", "5", "--vae", str(copy)), {"cwd": tmp}

    def judge(tmp: Path, o: Outcome):
        return one_line_refusal(o, "card.json")

    return Case("4", f"card: {kind}", f"aifpaper trial focus_moving --length 5 --vae COPY  ({kind} in card.json)",
                run, judge)  # fmt: skip


FORGE = """
import aifpaper  # first: it pins numpy's numerics before numpy loads
import dataclasses, json, sys, warnings
from pathlib import Path
from aifpaper import sweep
from aifpaper.plumbing import cache
from aifpaper.trial import presets
field, value = sys.argv[2], json.loads(sys.argv[3])
base = dataclasses.replace(presets["precision_baseline"], length=5, condition="ideal")
folder = Path(sys.argv[1])
run = lambda: sweep.run_sweep(base, [{"alpha": 0.3}], [0], cache_dir=folder, progress=False)
good = run()
(f,) = folder.glob("*.json")
data = json.loads(f.read_text())["data"]
data[field] = value
cache.write_json(f, f.stem, data)  # the forger recomputes the checksum
with warnings.catch_warnings(record=True) as seen:
    warnings.simplefilter("always")
    again = run()
for w in seen:
    print(w.message, file=sys.stderr)
got = again[field].iloc[0]
if got == value:
    print(f"SILENT WRONG: the forged {field} = {value!r} came back as data")
    sys.exit(3)
print(f"recomputed: {field} = {got!r} (the true value {good[field].iloc[0]!r})")
"""


def forged_entry(name: str, value) -> Case:
    def run(tmp: Path):
        (tmp / "cache").mkdir()
        return python(FORGE, str(tmp / "cache"), name, json.dumps(value)), {"cwd": tmp}

    def judge(tmp: Path, o: Outcome):
        if o.rc == 3 or "SILENT WRONG" in o.out:
            return "silent wrong", "the forged value was returned"
        warned = [line for line in o.lines() if line.startswith("cache entry") and "implausible" in line]
        if o.rc != 0 or len(warned) != 1:
            return "silent wrong", f"exit status {o.rc}, {len(warned)} warnings naming the entry"
        return "ok", "one warning naming the entry, then recomputed"

    return Case("4", f"cache: forged {name}", f"run_sweep over an entry re-checksummed with {name}={value!r}",
                run, judge)  # fmt: skip


# -- 5. sizes -----------------------------------------------------------------------------------------------------
def too_long() -> Case:
    def run(tmp: Path):
        return aifpaper("trial", "focus_moving", "--length", "200000000"), {"cwd": tmp}

    def judge(tmp: Path, o: Outcome):
        verdict, why = one_line_refusal(o, "GiB")
        if verdict == "ok" and o.seconds > 60:
            return "silent wrong", f"refused only after {o.seconds:.0f} s"
        return verdict, why

    return Case("5", "trial --length 200000000", "aifpaper trial focus_moving --length 200000000", run, judge)


API_BATCH = """
import aifpaper  # first: it pins numpy's numerics before numpy loads
import sys, time
from aifpaper import trial
t0 = time.perf_counter()
try:
    trial.run_trials([trial.presets["focus_moving"]] * 400_000)
except MemoryError as err:
    print(f"MemoryError after {time.perf_counter() - t0:.1f} s: {err}", file=sys.stderr)
    sys.exit(2)
print("SILENT WRONG: 400,000 trials ran")
"""


def api_batch() -> Case:
    def run(tmp: Path):
        return python(API_BATCH), {"cwd": tmp}

    def judge(tmp: Path, o: Outcome):
        if o.rc == 2 and o.err.startswith("MemoryError") and o.seconds < 60:
            return "ok", "refused before any work"
        return "silent wrong", f"exit status {o.rc} after {o.seconds:.0f} s"

    return Case("5", "API: 400,000 trials", "trial.run_trials([focus_moving] * 400_000)", run, judge)


# -- 6. smaller ---------------------------------------------------------------------------------------------------
def cli_case(name: str, args: list[str], expect: str, needles: tuple[str, ...] = (), max_s: float | None = None,
             wrap: Callable[[Path, list[str]], list[str]] | None = None, item: str = "6") -> Case:  # fmt: skip
    """An `aifpaper` command expected to succeed (expect "run") or to be refused in one line ("refuse")."""

    def run(tmp: Path):
        argv = aifpaper(*[a.replace("{tmp}", str(tmp)) for a in args])
        return (wrap(tmp, argv) if wrap else argv), {"cwd": tmp}

    def judge(tmp: Path, o: Outcome):
        if expect == "run":
            verdict, why = ("ok", "ran") if o.rc == 0 else ("silent wrong", f"exit status {o.rc}")
        else:
            verdict, why = one_line_refusal(o, *needles)
        if verdict == "ok" and max_s is not None and o.seconds > max_s:
            return "silent wrong", f"failed only after {o.seconds:.0f} s (the job ran first)"
        return verdict, why

    shown = "aifpaper " + " ".join(args).replace("{tmp}", "TMP")
    return Case(item, name, shown, run, judge)


def read_only(tmp: Path, argv: list[str]) -> list[str]:
    """argv under a read-only bind mount of the build folder (a user and mount namespace: no privileges)."""
    build = tmp / "build"
    build.mkdir(exist_ok=True)
    return ["unshare", "-r", "-m", "sh", "-c", 'mount --bind -o ro "$0" "$0" && exec "$@"', str(build), *argv]


DIRECTORY_ENTRY = """
import aifpaper  # first: it pins numpy's numerics before numpy loads
import sys, warnings
from pathlib import Path
from aifpaper.plumbing import cache
folder = Path(sys.argv[1])
entry = folder / "cell.json"
(entry / "inner").mkdir(parents=True)
(entry / "inner" / "x.txt").write_text("x")
with warnings.catch_warnings(record=True) as seen:
    warnings.simplefilter("always")
    got = cache.read_json(entry, "cell")
for w in seen:
    print(w.message, file=sys.stderr)
if got is not None or entry.exists():
    print("SILENT WRONG: the folder was not removed, or data came back")
    sys.exit(3)
cache.write_json(entry, "cell", {"x": 1})
assert cache.read_json(entry, "cell") == {"x": 1}
print("recomputed and written")
"""


def directory_entry() -> Case:
    def run(tmp: Path):
        (tmp / "cache").mkdir()
        return python(DIRECTORY_ENTRY, str(tmp / "cache")), {"cwd": tmp}

    def judge(tmp: Path, o: Outcome):
        if o.rc != 0 or "SILENT WRONG" in o.out:
            return "silent wrong", f"exit status {o.rc}"
        if len(o.lines()) != 1 or "is a folder" not in o.lines()[0]:
            return "silent wrong", "not one warning saying the entry is a folder"
        return "ok", "one warning, folder removed, entry written again"

    return Case("6", "cache entry is a folder", "cache.read_json(ENTRY) where ENTRY is a folder", run, judge)


def committed_notebook() -> str:
    return sorted((ROOT / "notebooks").glob("[0-9][0-9]_*.ipynb"))[2].read_text(encoding="utf-8")


def executed(nb: dict) -> dict:
    """The notebook as the lab saves it after a run: outputs and counts on its code cells."""
    nb = json.loads(json.dumps(nb))
    for i, cell in enumerate(c for c in nb["cells"] if c["cell_type"] == "code"):
        cell["execution_count"] = i + 1
        cell["outputs"] = [{"output_type": "stream", "name": "stdout", "text": ["hello\n"]}]
    return nb


def nbstrip_case(kind: str) -> Case:
    """The notebook filter as git runs it (`python -I aifpaper/plumbing/nbstrip.py`), notebook on stdin."""

    def run(tmp: Path):
        nb = executed(json.loads(committed_notebook()))
        if kind == "surrogate":
            nb["cells"][0]["source"] = ["x = '\ud800'\n"]
            data = json.dumps(nb).encode("ascii")  # the escape \\ud800
        elif kind == "bom":
            data = b"\xef\xbb\xbf" + json.dumps(nb, ensure_ascii=False).encode()
        else:
            levels = 5_000 if kind == "deep" else 100_010
            nb["cells"][1]["outputs"] = [{"output_type": "display_data", "metadata": {},
                                          "data": {"application/json": "DEEP"}}]  # fmt: skip
            data = json.dumps(nb, ensure_ascii=False).replace('"DEEP"', "[" * levels + "0" + "]" * levels).encode()
        (tmp / "in.ipynb").write_bytes(data)
        argv = [sys.executable, "-I", str(ROOT / "aifpaper" / "plumbing" / "nbstrip.py")]
        return argv, {"cwd": tmp, "stdin_file": tmp / "in.ipynb"}

    def judge(tmp: Path, o: Outcome):
        if kind == "too deep":
            if o.rc == 1 and o.out == "" and len(o.lines()) == 1 and "nests deeper" in o.err:
                return "ok", "refused in one line, nothing on stdout (git stores nothing)"
            return "silent wrong", f"exit status {o.rc}, {len(o.out)} characters on stdout"
        if o.rc != 0:
            return "silent wrong", f"exit status {o.rc}"
        try:
            nb = json.loads(o.out)
        except ValueError:
            return "silent wrong", "the output is not JSON"
        if o.out.startswith("\ufeff") or any(c.get("outputs") for c in nb["cells"]):
            return "silent wrong", "the notebook came back unstripped"
        if kind == "surrogate" and nb["cells"][0]["source"] != ["x = '\ud800'\n"]:
            return "silent wrong", "the cell's source changed"
        return "ok", "stripped"

    shown = {"surrogate": 'a cell holding "\\ud800"', "bom": "a notebook starting with a BOM",
             "deep": "an output nested 5,000 levels", "too deep": "an output nested 100,010 levels"}[kind]  # fmt: skip
    return Case("6", f"nbstrip: {kind}", f"nbstrip.py < notebook ({shown})", run, judge)


RENDER = """
import aifpaper  # first: it pins numpy's numerics before numpy loads
import math, sys, torch
from aifpaper import render as R
change = sys.argv[1]
pos = torch.tensor([[(4.0, 0.5, 1.0), (5.0, -1.0, 1.5)]], dtype=torch.float64)
radius = torch.tensor([0.5, 0.4])
if change == "nan":
    pos[0, 1, 2] = math.nan
elif change == "inf":
    pos[0, 0, 0] = math.inf
else:
    radius[1] = -0.5
try:
    R.render(pos, torch.zeros(1), torch.zeros(1), radius, torch.tensor([[1.0, 0, 0], [0, 0, 1.0]]), 0.8)
except ValueError as err:
    print(err, file=sys.stderr)
    sys.exit(2)
print(f"SILENT WRONG: rendered a scene with {change}")
"""


def render_case(change: str) -> Case:
    def run(tmp: Path):
        return python(RENDER, change), {"cwd": tmp}

    def judge(tmp: Path, o: Outcome):
        return one_line_refusal(o, "render:")

    what = {"nan": "a NaN position", "inf": "an infinite position", "negative": "a negative radius"}[change]
    return Case("6", f"render: {what}", f"render.render(...) with {what}", run, judge)


COINCIDENT = """
import aifpaper  # first: it pins numpy's numerics before numpy loads
import numpy as np, torch
from aifpaper import camera, colors, render as R, renderer
rgb = np.array([c for _, c in colors.OBJECTS[:2]], dtype=np.float32)
pos = np.array([[4.0, 0.0, 1.0], [4.0, 0.0, 1.0]])
pb = renderer.PybulletRenderer()
ref = pb(torch.as_tensor(pos[None]), torch.zeros(1, dtype=torch.float64), torch.zeros(1, dtype=torch.float64),
         torch.tensor([0.5, 0.5], dtype=torch.float64), torch.from_numpy(rgb), 0.8, camera.DEFAULT, None)[0].numpy()
pb.close()
def draw(p, c):
    return R.render(torch.as_tensor(p[None]), torch.zeros(1), torch.zeros(1),
                    torch.full((len(p),), 0.5, dtype=torch.float64), torch.as_tensor(c), 0.8).numpy()[0]
img, alone = draw(pos, rgb), draw(pos[:1], rgb[:1])
def of(im, k):
    return np.all(im == rgb[k][:, None, None], axis=0)
rule = np.array_equal(img, alone)  # the documented tie rule: the lower index is drawn
mask = np.array_equal(of(ref, 0) | of(ref, 1), of(alone, 0))  # pybullet draws a ball on the same pixels
print(f"ours: the lower index on all {int(of(img, 0).sum())} tied pixels ({'as' if rule else 'NOT as'} documented); "
      f"pybullet z-fights: {int(of(ref, 0).sum())} red, {int(of(ref, 1).sum())} blue; "
      f"ball pixels {'the same' if mask else 'DIFFERENT'}")
raise SystemExit(0 if rule and mask else 3)
"""


def coincident() -> Case:
    def run(tmp: Path):
        return python(COINCIDENT), {"cwd": tmp}

    def judge(tmp: Path, o: Outcome):
        return ("ok" if o.rc == 0 else "silent wrong"), o.first_line

    what = "red and blue at (4, 0, 1): the documented tie rule, and pybullet's ball pixels"
    return Case("6", "render: two balls at one position", what, run, judge)


def cases() -> list[Case]:
    out = [book_into("user"), book_into(".."), book_into("."), book_into("home"), book_check("/"),
           book_check("checkout"), book_replaces_its_own()]  # fmt: skip
    out += [kernel_case(k) for k in ("truncated", "garbage", "planted", "link")]
    if os.getuid() == 0:
        out.append(kernel_case("other user"))
    out += [book_hostile()]
    out += [card_case(k) for k in ("flipped byte", "validation", "radius_px")]
    out += [forged_entry("reach_error", 12345.0), forged_entry("steps", "sixty")]
    out += [too_long(), api_batch()]
    out += [
        cli_case("trial three_focus_red", ["trial", "three_focus_red", "--length", "5"], "run"),
        directory_entry(),
    ]
    trial5 = ["trial", "focus_moving", "--length", "5"]
    unwritable = (  # name, argv, the file the one line must name, the folder's state, seconds before the refusal
        ("trial --out /dev/full", [*trial5, "--out", "/dev/full"], "/dev/full", None, 30),
        ("bench --json /dev/full", ["bench", "--quick", "--json", "/dev/full"], "/dev/full", None, 30),
        ("trial --out into a read-only folder", [*trial5, "--out", "{tmp}/build/log.csv"], "build/log.csv", read_only,
         30),
        ("collect into a read-only build folder", ["collect", "--frames", "20"], "build", read_only, None),
    )  # fmt: skip
    out += [
        cli_case(name, argv, "refuse", (needle,), max_s=max_s, wrap=wrap)
        for name, argv, needle, wrap, max_s in unwritable
    ]
    out += [nbstrip_case(k) for k in ("surrogate", "deep", "too deep", "bom")]
    out += [cli_case("trial --seed 1.5", ["trial", "focus_moving", "--seed", "1.5"], "refuse", ("--seed",))]
    out += [render_case(c) for c in ("nan", "inf", "negative")] + [coincident()]
    return out


# -- running and the table -------------------------------------------------------------------------------------------
def attempt(case: Case, work: Path) -> Row:
    tmp = Path(tempfile.mkdtemp(dir=work, prefix="case-"))
    try:
        argv, kw = case.run(tmp)
    except Exception as err:  # the case could not be set up: shown, never hidden
        return Row(case, Outcome(-999, "", f"setup failed: {type(err).__name__}: {err}", 0.0), "silent wrong",
                   "setup failed")  # fmt: skip
    env = kw.pop("env", None) or env_for(tmp)
    stdin = kw.pop("stdin_file", None)
    t0 = time.perf_counter()
    try:
        with open(stdin, "rb") if stdin else open(os.devnull, "rb") as f:
            p = subprocess.run(argv, stdin=f, capture_output=True, env=env, timeout=case.timeout, **kw)
        o = Outcome(p.returncode, p.stdout.decode("utf-8", "replace"), p.stderr.decode("utf-8", "replace"),
                    time.perf_counter() - t0)  # fmt: skip
    except subprocess.TimeoutExpired as err:
        o = Outcome(-int(signal.SIGKILL), "", f"timed out after {case.timeout} s", time.perf_counter() - t0)
        del err
    if o.rc < 0:
        verdict, why = "crash", f"killed by signal {-o.rc}"
        special, reason = case.judge(tmp, o)
        if special in ("data lost", "security"):
            verdict, why = special, reason
    else:
        verdict, why = case.judge(tmp, o)
        if verdict not in ("data lost", "security") and "Traceback (most recent call last)" in o.err + o.out:
            verdict, why = "traceback", "a Python traceback"
    return Row(case, o, verdict, why)


def cell(text: str, limit: int = 160) -> str:
    text = " ".join(text.split())
    text = text if len(text) <= limit else text[: limit - 3] + "..."
    return text.replace("|", "\\|") or " "


def table(rows: list[Row], work: Path) -> str:
    counts = {v: sum(r.verdict == v for r in rows) for v in VERDICTS}
    lines = [
        "# The adversarial table, rerun",
        "",
        f"`python tests/adversarial.py`, {time.strftime('%Y-%m-%d %H:%M')}, {len(rows)} cases of the review's items "
        "1-6, each in a temporary folder (TMP). Verdicts as the script's docstring defines them.",
        "",
        "| verdict | cases |",
        "|---|---|",
        *[f"| {v} | {n} |" for v, n in counts.items()],
        "",
        "| item | case | command | exit | first line of stderr (else stdout) | verdict | why |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        first = r.outcome.first_line.replace(str(work), "TMP")
        lines.append(f"| {r.case.item} | {cell(r.case.name)} | {cell(r.case.shown)} | {r.outcome.rc} | {cell(first)} "
                     f"| {r.verdict} | {cell(r.why)} |")  # fmt: skip
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--out", type=Path, default=ROOT / "build" / "adversarial.md", help="the table (Markdown)")
    p.add_argument("--only", nargs="*", help="run the cases whose name contains one of these")
    args = p.parse_args(argv)
    chosen = [c for c in cases() if not args.only or any(s in c.name for s in args.only)]
    rows = []
    with tempfile.TemporaryDirectory(prefix="aifpaper-adversarial-") as work:
        for case in chosen:
            row = attempt(case, Path(work))
            print(f"[{row.verdict}] {case.item} {case.name}: rc {row.outcome.rc}, {row.outcome.seconds:.1f} s, "
                  f"{row.why}", flush=True)  # fmt: skip
            rows.append(row)
        text = table(rows, Path(work))
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(text)
    print(f"wrote {args.out}")
    return 1 if any(r.verdict in ("crash", "data lost", "security") for r in rows) else 0


if __name__ == "__main__":
    sys.exit(main())
