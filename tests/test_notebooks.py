"""Notebook hygiene: committed notebooks are stripped, use kernel python3, start with a parameters cell, and
hold glue only (calls into the package), never model logic."""

import ast
import json
from pathlib import Path

import pytest

NOTEBOOKS = sorted((Path(__file__).resolve().parent.parent / "notebooks").glob("[0-9][0-9]_*.ipynb"))
MAX_STATEMENTS = 10
"""A code cell with more statements than this is logic that belongs in the package."""


def cells(nb, kind="code"):
    return [c for c in nb["cells"] if c["cell_type"] == kind]


def src(cell) -> str:
    return "".join(cell["source"]) if isinstance(cell["source"], list) else cell["source"]


def test_one_notebook_per_chapter():
    assert [p.name[:2] for p in NOTEBOOKS] == ["01", "02", "03", "04", "05", "06", "07", "08", "09", "10"]


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.name)
def test_stripped_and_python3(path):
    nb = json.loads(path.read_text())
    assert nb["metadata"]["kernelspec"]["name"] == "python3"
    for c in cells(nb):
        assert c.get("outputs") == [], f"{path.name}: a code cell has outputs"
        assert c.get("execution_count") is None, f"{path.name}: a code cell has an execution count"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.name)
def test_parameters_cell_first(path):
    first = cells(json.loads(path.read_text()))[0]
    assert "parameters" in first["metadata"].get("tags", [])
    assert 'profile = os.environ.get("AIFPAPER_PROFILE", "default")' in src(first)


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.name)
def test_cells_are_glue(path):
    for c in cells(json.loads(path.read_text())):
        code = src(c)
        tree = ast.parse(code)
        n = sum(isinstance(node, ast.stmt) for node in ast.walk(tree))
        assert n <= MAX_STATEMENTS, f"{path.name}: a cell of {n} statements:\n{code}"
        for node in ast.walk(tree):
            assert not isinstance(node, ast.FunctionDef | ast.ClassDef | ast.Lambda), (
                f"{path.name}: a definition in a notebook cell (move it into the package):\n{code}"
            )
            assert not isinstance(node, ast.While), f"{path.name}: a while loop in a notebook cell"
