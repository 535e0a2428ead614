"""No underscore name crosses a module boundary inside the package.

A name with one leading underscore (`_run`, not `__version__`) belongs to its module: no other module of
aifpaper may import it (`from .trial import _run`) or reach it through an imported module of the package
(`trial._run`, `aifpaper.plots._finish`), imports inside functions included. `self._x` and a module's own
private names are fine. The check reads the source with the standard library's ast and names file and line.
"""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PKG = ROOT / "aifpaper"


def private(name: str) -> bool:
    """One leading underscore, not a dunder."""
    return name.startswith("_") and not (name.startswith("__") and name.endswith("__"))


def modules(pkg: Path) -> dict[str, Path]:
    """Every module under `pkg` by its dotted name (a package by its own name, not "...__init__")."""
    return {".".join(p.relative_to(pkg.parent).with_suffix("").parts).removesuffix(".__init__"): p
            for p in sorted(pkg.rglob("*.py"))}  # fmt: skip


def crossings(name: str, path: Path, known: set[str]) -> list[tuple[int, str]]:
    """(line, what) for every private name of another module of the package that module `name` uses."""
    tree = ast.parse(path.read_text(), str(path))
    here = name if path.name == "__init__.py" else name.rsplit(".", 1)[0]  # the package of relative imports
    top = name.split(".")[0]
    bound: dict[str, str] = {}  # a name the module binds to a module of the package -> that module
    found = []
    for node in ast.walk(tree):  # imports at any depth, those inside functions too
        if isinstance(node, ast.ImportFrom):
            parts = here.split(".")
            base = ".".join(parts[: len(parts) - node.level + 1] + [node.module or ""]).strip(".")
            if not node.level:
                base = node.module or ""
            if base.split(".")[0] != top:
                continue
            for a in node.names:
                if private(a.name) and base != name:
                    found.append((node.lineno, f"from {base} import {a.name}"))
                if f"{base}.{a.name}" in known:
                    bound[a.asname or a.name] = f"{base}.{a.name}"
        elif isinstance(node, ast.Import):
            for a in node.names:
                if a.name.split(".")[0] == top:
                    bound[a.asname or top] = a.name if a.asname else top
                    if any(private(p) for p in a.name.split(".")):
                        found.append((node.lineno, f"import {a.name}"))

    def module(e: ast.expr) -> str | None:
        """The module of the package that expression `e` names (`trial`, `aifpaper.vae.fused`), else None."""
        if isinstance(e, ast.Name):
            return bound.get(e.id)
        if isinstance(e, ast.Attribute) and (m := module(e.value)) and f"{m}.{e.attr}" in known:
            return f"{m}.{e.attr}"
        return None

    for node in ast.walk(tree):
        if isinstance(node, ast.Attribute) and private(node.attr) and (m := module(node.value)) and m != name:
            found.append((node.lineno, f"{ast.unparse(node)} ({m}.{node.attr})"))
    return sorted(found)


def crossings_in(pkg: Path) -> list[str]:
    """'file:line: what' for every private name of one module of `pkg` that another module uses."""
    mods = modules(pkg)
    return [f"{p.relative_to(pkg.parent)}:{line}: {what}"
            for n, p in mods.items() for line, what in crossings(n, p, set(mods))]  # fmt: skip


def test_no_private_name_crosses_a_module_boundary():
    found = crossings_in(PKG)
    assert not found, "private names used across modules (make them public where they live):\n" + "\n".join(found)


def test_the_check_catches_a_planted_crossing(tmp_path):
    pkg = tmp_path / "aifpaper"
    (pkg / "sub").mkdir(parents=True)
    (pkg / "__init__.py").write_text("__version__ = '0'\n")
    (pkg / "one.py").write_text("def _hidden():\n    pass\n\n\ndef shown():\n    return _hidden()\n")
    (pkg / "sub" / "__init__.py").write_text("")
    (pkg / "sub" / "two.py").write_text(
        "import numpy as np\n"
        "from .. import __version__, one\n"
        "from ..one import _hidden, shown\n"
        "\n\n"
        "class A:\n"
        "    def f(self):\n"
        "        from .. import one as o\n"
        "        import aifpaper.sub\n"
        "        return self._x, np._core, o._hidden, one.shown, shown._fine, aifpaper.one._hidden\n"
    )
    assert crossings_in(pkg) == [
        "aifpaper/sub/two.py:3: from aifpaper.one import _hidden",
        "aifpaper/sub/two.py:10: aifpaper.one._hidden (aifpaper.one._hidden)",
        "aifpaper/sub/two.py:10: o._hidden (aifpaper.one._hidden)",
    ]
