"""The package's layers, read from its source: every import statement counts, those inside functions too.

The contract in pyproject.toml states the same layers for `lint-imports`; this test reads the imports itself
(with the standard library's ast), so it holds even where import-linter is not installed, and it names the
line of every offending import.
"""

from __future__ import annotations

import ast
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PKG = ROOT / "aifpaper"


def modules() -> dict[str, Path]:
    """Every module of the package by its dotted name (a package by its own name, not "...__init__")."""
    out = {}
    for p in sorted(PKG.rglob("*.py")):
        name = ".".join(p.relative_to(ROOT).with_suffix("").parts).removesuffix(".__init__")
        out[name] = p
    return out


def imports(name: str, path: Path, known: set[str]) -> list[tuple[str, int]]:
    """(imported module of the package, line) for every import statement of one module, at any depth."""
    pkg = name if path.name == "__init__.py" else name.rsplit(".", 1)[0]
    found = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                parts = pkg.split(".")
                base = ".".join(parts[: len(parts) - node.level + 1] + ([node.module] if node.module else []))
            else:
                base = node.module or ""
            subs = [f"{base}.{a.name}" for a in node.names if f"{base}.{a.name}" in known]
            targets = subs or [base]
        elif isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        else:
            continue
        for t in targets:
            while t not in known and "." in t:
                t = t.rsplit(".", 1)[0]
            if t in known and t != name:
                found.append((t, node.lineno))
    return found


MODS = modules()
# The package's own __init__ is its public facade: it imports every layer, and a module that reads
# `from . import __version__` imports it. It stands above all layers, so edges into it are not counted.
EDGES = {n: [(t, line) for t, line in imports(n, p, set(MODS)) if t != "aifpaper"] for n, p in MODS.items()}


def layer_of(name: str, layers: list[list[str]]) -> int | None:
    """Index of the layer holding `name` (0 the highest), by its top-level module under aifpaper."""
    top = name.split(".")[1] if "." in name else None
    for i, group in enumerate(layers):
        if top in group:
            return i
    return None


def contract_layers() -> list[list[str]]:
    cfg = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["importlinter"]["contracts"]
    (layers,) = [c["layers"] for c in cfg if c["type"] == "layers"]
    return [[m.strip() for m in group.replace("|", ":").split(":")] for group in layers]


def test_the_reader_finds_imports_inside_functions(tmp_path):
    src = "def f():\n    from .. import condition\n    from . import files as F\n    import aifpaper.trial\n"
    path = tmp_path / "_probe.py"  # read as if it were aifpaper/vae/_probe.py
    path.write_text(src)
    got = imports("aifpaper.vae._probe", path, set(MODS) | {"aifpaper.vae._probe"})
    assert got == [("aifpaper.condition", 2), ("aifpaper.vae.files", 3), ("aifpaper.trial", 4)]


def strongly_connected(edges: dict[str, list[tuple[str, int]]]) -> list[list[str]]:
    """Tarjan's components of more than one module (each a circle of imports)."""
    index, low, stack, on, out, n = {}, {}, [], set(), [], [0]

    def visit(v):
        index[v] = low[v] = n[0]
        n[0] += 1
        stack.append(v)
        on.add(v)
        for w, _ in edges[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in edges:
        if v not in index:
            visit(v)
    return out


def test_circle_finder_finds_a_circle():
    assert strongly_connected({"a": [("b", 1)], "b": [("c", 1)], "c": [("a", 1)], "d": [("a", 1)]}) == [["a", "b", "c"]]
    assert strongly_connected({"a": [("b", 1)], "b": []}) == []


def test_the_import_graph_has_no_circle():
    circles = strongly_connected(EDGES)
    detail = [
        f"{a} -> {b} (line {line})" for comp in circles for a in comp for b, line in EDGES[a] if b in comp
    ]  # fmt: skip
    assert not circles, "import circles: " + "; ".join(detail)


def test_plumbing_imports_nothing_of_the_model():
    bad = [
        f"{a} -> {b} (line {line})"
        for a, targets in EDGES.items()
        if a.startswith("aifpaper.plumbing")
        for b, line in targets
        if not b.startswith("aifpaper.plumbing")
    ]
    assert not bad, bad


def test_every_module_is_in_a_layer_and_imports_only_downwards():
    layers = contract_layers()
    tops = {n.split(".")[1] for n in MODS if "." in n}
    assert tops == {m for group in layers for m in group}, "a module in no layer, or a layer naming no module"
    upward = []
    for a, targets in EDGES.items():
        la = layer_of(a, layers)
        for b, line in targets:
            lb = layer_of(b, layers)
            if la is not None and lb is not None and lb < la:
                upward.append(f"{a} (layer {la}) -> {b} (layer {lb}), line {line}")
    assert not upward, upward


@pytest.mark.parametrize("low, high", [("plumbing", "trial"), ("vae", "condition"), ("trial", "analysis")])
def test_the_layers_are_in_the_stated_order(low, high):
    layers = contract_layers()
    assert layer_of(f"aifpaper.{high}", layers) < layer_of(f"aifpaper.{low}", layers)
