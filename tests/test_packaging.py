"""What `pip install` brings (docs/install.md): a core for `import aifpaper`, extras for the rest, all locked.

The core holds every package that the package's modules import, except the book's and the notebook runner's
(their extras); `make lock` installs every extra, and environment.lock pins every requirement within its range.
"""

import ast
import os
import re
import shutil
import subprocess
import sys
import tomllib
from functools import cache
from importlib import metadata
from pathlib import Path

import pytest
from packaging.requirements import Requirement
from packaging.utils import canonicalize_name
from packaging.version import Version

ROOT = Path(__file__).resolve().parent.parent
PYPROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text())
PROJECT = PYPROJECT["project"]
EXTRAS: dict[str, list[str]] = PROJECT["optional-dependencies"]
# the modules whose imports are an extra's, not the core's: the book (aifpaper book) and the notebook runner
# (aifpaper reproduce, inside cli's functions; its module level is the core's like every other module's)
MODULE_EXTRA = {"aifpaper/book.py": "book", "aifpaper/plumbing/sanitise.py": "book", "aifpaper/cli.py": "notebooks",
                "aifpaper/analysis/rl.py": "notebooks", "aifpaper/analysis/prose.py": "notebooks"}  # fmt: skip
FREEZE_LEAVES_OUT = {"pip", "setuptools", "wheel", "distribute"}  # `pip freeze` (make lock) never lists them
NOT_CORE = {"jupyterlab", "notebook", "papermill", "nbclient", "ipykernel", "nbconvert", "playwright", "dask"}


def names(requirements: list[str]) -> set[str]:
    return {canonicalize_name(Requirement(r).name) for r in requirements}


CORE = names(PROJECT["dependencies"])


def extra_names(extra: str) -> set[str]:
    """The packages an extra names, through its references to the package's own extras."""
    out = set()
    for text in EXTRAS[extra]:
        req = Requirement(text)
        if canonicalize_name(req.name) == "aifpaper":
            for e in req.extras:
                out |= extra_names(e)
        else:
            out.add(canonicalize_name(req.name))
    return out


@cache
def distributions_of() -> dict[str, list[str]]:
    return {k: [canonicalize_name(d) for d in v] for k, v in metadata.packages_distributions().items()}


def third_party_imports(path: Path) -> tuple[set[str], set[str]]:
    """(module-level, inside functions or classes) top-level names of the third-party modules a file imports."""
    tree = ast.parse(path.read_text())
    top, inner = set(), set()

    def visit(node, nested):
        for child in ast.iter_child_nodes(node):
            if isinstance(child, ast.Import | ast.ImportFrom):
                mods = [a.name for a in child.names] if isinstance(child, ast.Import) else [child.module or ""]
                if isinstance(child, ast.ImportFrom) and child.level:
                    continue
                for m in mods:
                    root = m.split(".")[0]
                    if root and root not in sys.stdlib_module_names and root != "aifpaper":
                        (inner if nested else top).add(root)
            visit(child, nested or isinstance(child, ast.FunctionDef | ast.AsyncFunctionDef | ast.ClassDef))

    visit(tree, False)
    return top, inner


def dists(modules: set[str]) -> set[str]:
    found = distributions_of()
    missing = sorted(m for m in modules if m not in found)
    assert not missing, f"not installed here, so no distribution is known for: {missing}"
    return {d for m in modules for d in found[m]}


def package_files() -> list[Path]:
    return sorted((ROOT / "aifpaper").rglob("*.py"))


@pytest.mark.parametrize("path", package_files(), ids=lambda p: p.relative_to(ROOT).as_posix())
def test_every_import_is_in_the_core_or_its_modules_extra(path):
    top, inner = third_party_imports(path)
    rel = path.relative_to(ROOT).as_posix()
    extra = MODULE_EXTRA.get(rel)
    allowed = CORE | (extra_names(extra) if extra else set())
    top_allowed = allowed if rel != "aifpaper/cli.py" else CORE  # `aifpaper trial` works with the core alone
    assert dists(top) <= top_allowed, f"{rel} imports at module level {sorted(dists(top) - top_allowed)}"
    assert dists(inner) <= allowed, f"{rel} imports {sorted(dists(inner) - allowed)}, in neither core nor [{extra}]"


def test_import_aifpaper_loads_no_module_of_an_extra():
    code = "import sys, aifpaper; print(*(m.__file__ for n, m in sys.modules.items() if n.startswith('aifpaper')))"
    env = {k: v for k, v in os.environ.items() if not k.startswith("AIFPAPER_")}
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, env=env, check=True)
    loaded = {Path(f).resolve().relative_to(ROOT).as_posix() for f in run.stdout.split()}
    assert "aifpaper/trial.py" in loaded
    assert not loaded & set(MODULE_EXTRA), sorted(loaded & set(MODULE_EXTRA))


def test_the_core_holds_no_notebook_book_or_cluster_tooling():
    assert {"torch", "pybullet", "numpy", "pandas", "matplotlib", "gymnasium"} <= CORE
    assert not CORE & NOT_CORE, sorted(CORE & NOT_CORE)
    assert set(EXTRAS) == {"notebooks", "book", "dask", "dev"}
    assert extra_names("dev") >= extra_names("notebooks") | extra_names("book") | extra_names("dask")


def lock() -> dict[str, Version]:
    pins = {}
    for line in (ROOT / "environment.lock").read_text().splitlines():
        line = line.split("#", 1)[0].strip()
        if line:
            name, _, version = line.partition("==")
            pins[canonicalize_name(name)] = Version(version)
    return pins


def test_the_lock_pins_every_requirement_within_its_range():
    pins = lock()
    bad = []
    for text in PROJECT["dependencies"] + [r for reqs in EXTRAS.values() for r in reqs]:
        req = Requirement(text)
        name = canonicalize_name(req.name)
        if name == "aifpaper" or (req.marker is not None and not req.marker.evaluate({"extra": ""})):
            continue
        if name not in pins or not req.specifier.contains(pins[name], prereleases=True):
            bad.append(f"{text}: locked {pins.get(name, 'nowhere')}")
    assert not bad, "environment.lock does not meet pyproject.toml (make lock): " + "; ".join(bad)


def closure(requirements: list[str]) -> tuple[set[str], set[str]]:
    """(installed distributions, missing ones) that requirements need here, transitively; the package's own
    requirements come from pyproject.toml, not from the (possibly older) metadata of its editable install."""
    seen, missing, todo = set(), set(), [Requirement(r) for r in requirements]
    while todo:
        req = todo.pop()
        name = canonicalize_name(req.name)
        if (name, frozenset(req.extras)) in seen:
            continue
        seen.add((name, frozenset(req.extras)))
        if name == "aifpaper":
            todo += [Requirement(r) for r in PROJECT["dependencies"]]
            todo += [Requirement(r) for e in req.extras for r in EXTRAS[e]]
            continue
        try:
            requires = metadata.distribution(req.name).requires or []
        except metadata.PackageNotFoundError:
            missing.add(name)
            continue
        for text in requires:
            sub = Requirement(text)
            if sub.marker is None or any(sub.marker.evaluate({"extra": e}) for e in {"", *req.extras}):
                todo.append(sub)
    return {n for n, _ in seen} - {"aifpaper"} - missing, missing


def test_the_lock_holds_everything_every_extra_needs():
    needed, missing = closure([f"aifpaper[{','.join(EXTRAS)}]"])
    assert not missing, f"not installed in this environment: {sorted(missing)}"
    unpinned = needed - set(lock()) - FREEZE_LEAVES_OUT
    assert not unpinned, f"needed but not in environment.lock (make lock): {sorted(unpinned)}"


def test_dev_is_everything_make_test_runs():
    needed, _ = closure(["aifpaper[dev]"])
    imported = set()
    for path in sorted((ROOT / "tests").glob("*.py")):
        try:
            top, inner = third_party_imports(path)
        except SyntaxError:  # a file being edited; pytest itself reports it
            continue
        imported |= top | inner
    imported -= {p.stem for p in (ROOT / "tests").glob("*.py")}  # tests importing each other
    tools = {"ruff", "pytest", "nbval", "ipykernel", "jupyterlab", "playwright", "mutmut"}  # the Makefile's
    assert tools | dists(imported) <= needed, sorted(tools | dists(imported) - needed)


def test_make_lock_installs_every_extra():
    recipe = re.search(r"^lock:.*?(?=^\S)", (ROOT / "Makefile").read_text(), re.M | re.S).group(0)
    (installed,) = re.findall(r"pip install --quiet -e '\.\[([^\]]*)\]'", recipe)
    assert set(installed.split(",")) == set(EXTRAS)


def test_setuptools_writes_beside_the_projects_build_folder():
    base = PYPROJECT["tool"]["distutils"]["build"]["build-base"]
    assert Path(base).parts[0] != "build"
    assert re.search(rf"^clean:\n\trm -rf build {re.escape(base)}$", (ROOT / "Makefile").read_text(), re.M)


@pytest.mark.slow
def test_building_the_wheel_leaves_build_alone(tmp_path):
    src = tmp_path / "src"
    src.mkdir()
    for name in ("pyproject.toml", "README.md", "LICENSE"):
        shutil.copy2(ROOT / name, src / name)
    shutil.copytree(ROOT / "aifpaper", src / "aifpaper", ignore=shutil.ignore_patterns("__pycache__"))
    (src / "data").mkdir()  # the shipped data would only make the wheel slower to build
    (src / "data" / "README.md").write_text("data\n")
    (src / "build").mkdir()
    (src / "build" / "mine").write_text("make's\n")
    pip = [sys.executable, "-m", "pip", "--disable-pip-version-check", "-q"]
    subprocess.run([*pip, "wheel", "--no-deps", "--no-build-isolation", "-w", tmp_path / "wheel", src],
                   check=True, capture_output=True)  # fmt: skip
    assert [p.name for p in (src / "build").iterdir()] == ["mine"]
    assert (src / PYPROJECT["tool"]["distutils"]["build"]["build-base"] / "lib" / "aifpaper").is_dir()
    assert len(list((tmp_path / "wheel").glob("aifpaper-*.whl"))) == 1
