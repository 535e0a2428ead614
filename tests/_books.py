"""Fake checkouts for the book's tests: executed notebooks under build/notebooks/default and a figures folder."""

import io
from pathlib import Path

import nbformat
from nbformat import v4
from PIL import Image

KERNEL = {"kernelspec": {"name": "python3", "display_name": "Python 3"}}
"""The metadata of every fake notebook."""


def png(color=(200, 30, 30), size=(60, 40)) -> bytes:
    """A one-colour PNG image's bytes."""
    buf = io.BytesIO()
    Image.new("RGB", size, color).save(buf, format="PNG")
    return buf.getvalue()


def fake_checkout(root: Path, notebooks: dict[str, nbformat.NotebookNode]) -> Path:
    """`root` laid out as a checkout after `aifpaper reproduce`: each notebook (file name -> notebook) under
    build/notebooks/default, and an empty figures/ folder. Returns root."""
    nbs = root / "build" / "notebooks" / "default"
    nbs.mkdir(parents=True)
    for name, nb in notebooks.items():
        nbformat.write(nb, nbs / name)
    (root / "figures").mkdir()
    return root


def notebook(*cells) -> nbformat.NotebookNode:
    """A notebook of the given cells with the fake kernel's metadata."""
    nb = v4.new_notebook(metadata=KERNEL)
    nb.cells = list(cells)
    return nb
