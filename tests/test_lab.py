"""Stepping through a notebook in JupyterLab: git stays clean when a notebook is run and saved (the nbstrip
clean filter, figures under build/), progress bars are widgets in the lab and silent under `aifpaper
reproduce`, whose kernels talk over IPC."""

import io
import os
import re
import subprocess
import time
from pathlib import Path

import nbformat
import pytest
from nbclient import NotebookClient

from aifpaper import cli
from aifpaper.plumbing import nbstrip, paths, progress

ROOT = Path(__file__).resolve().parent.parent
NOTEBOOKS = sorted((ROOT / "notebooks").glob("[0-9][0-9]_*.ipynb"))
WIDGET = "application/vnd.jupyter.widget-view+json"


def git(*args: str) -> str:
    return subprocess.run(["git", *args], cwd=ROOT, capture_output=True, text=True, check=True).stdout


def executed(text: str, split_lines: bool = True) -> str:
    """A committed notebook as a run in the lab saves it: outputs, execution counts, the kernel's language
    info, widget state and per-cell timing and view metadata."""
    nb = nbformat.reads(text, as_version=4)
    for i, cell in enumerate(c for c in nb.cells if c.cell_type == "code"):
        cell.execution_count = i + 1
        cell.outputs = [
            nbformat.v4.new_output("stream", name="stderr", text="  0%|          | 0/3\n"),
            nbformat.v4.new_output("display_data", data={"image/png": "iVBORw0KGgo=", "text/plain": "<Figure>"}),
            nbformat.v4.new_output("execute_result", data={"text/plain": "1"}, execution_count=i + 1),
        ]
        cell.metadata["execution"] = {"iopub.execute_input": "2026-01-01T00:00:00.000000Z"}
        cell.metadata["scrolled"] = True
    nb.metadata["language_info"] = {"name": "python", "version": "3.11.9", "mimetype": "text/x-python"}
    nb.metadata["widgets"] = {"application/vnd.jupyter.widget-state+json": {"state": {}}}
    nb.metadata["kernelspec"]["display_name"] = "Python 3 (ipykernel)"
    return nbformat.writes(nb, split_lines=split_lines)


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.name)
def test_strip_leaves_a_committed_notebook_as_it_is(path):
    text = path.read_text(encoding="utf-8")
    assert nbstrip.strip(text) == text


@pytest.mark.parametrize("split_lines", [True, False])
@pytest.mark.parametrize("path", NOTEBOOKS[:3], ids=lambda p: p.name)
def test_strip_gives_back_the_committed_bytes_of_an_executed_notebook(path, split_lines):
    text = path.read_text(encoding="utf-8")
    run = executed(text, split_lines)
    assert run != text
    assert nbstrip.strip(run) == text


def test_strip_passes_what_is_not_a_notebook_through():
    for text in ("", "not json", '{"cells": 3}', "<<<<<<< HEAD\n{}\n"):
        assert nbstrip.strip(text) == text


def test_the_filter_as_git_runs_it():
    """The command .git/config names (a script: no package import), notebook on stdin, UTF-8 both ways."""
    text = NOTEBOOKS[2].read_text(encoding="utf-8")
    cmd = [str(ROOT / ".venv/bin/python"), "-I", "aifpaper/plumbing/nbstrip.py"]
    if not Path(cmd[0]).exists():
        pytest.skip("no .venv (make venv creates it)")
    out = subprocess.run(cmd, cwd=ROOT, input=executed(text).encode(), capture_output=True, check=True).stdout
    assert out.decode("utf-8") == text


def _status(*paths: str) -> str:
    return git("status", "--porcelain", "--untracked-files=all", "--", *paths)


def _lab(root: Path):
    """The lab's file manager as `make lab` configures it (notebooks/ as its root, nbstrip's post-save hook)."""
    from jupyter_server.services.contents.filemanager import FileContentsManager

    recipe = (ROOT / "Makefile").read_text()
    flag = re.search(r"--FileContentsManager\.post_save_hook=(\S+)", recipe)
    assert flag and "--notebook-dir=notebooks" in recipe, "make lab no longer configures the lab as this test does"
    return FileContentsManager(root_dir=str(root), post_save_hook=flag.group(1))


@pytest.mark.slow
def test_a_notebook_run_and_saved_in_the_lab_leaves_git_clean(monkeypatch, tmp_path):
    """Run notebooks/03_focus.ipynb in profile smoke as the lab does (kernel in the notebook's folder) and save it
    with the lab's own file manager over the committed file: git sees no change, neither to the notebook nor to
    figures/. Paths other engineers may be editing are compared with their state before the run, not assumed
    clean."""
    try:
        clean = git("config", "--get", "filter.nbstrip.clean").strip()
    except (OSError, subprocess.CalledProcessError):
        clean = ""
    if not clean:
        pytest.skip("git's notebook filter is not configured in .git/config: `make hooks` installs it")
    path = ROOT / "notebooks" / "03_focus.ipynb"
    rel = str(path.relative_to(ROOT))
    checkpoint = path.parent / ".ipynb_checkpoints" / f"{path.stem}-checkpoint.ipynb"
    had_checkpoint = checkpoint.exists()
    watched = ("notebooks", "figures")
    before = _status(*watched), git("diff", "--", *watched)
    monkeypatch.setenv("AIFPAPER_PROFILE", "smoke")
    monkeypatch.setenv("JUPYTER_DATA_DIR", str(tmp_path))  # the lab's notebook signatures, kernel connection files
    for name in (paths.FIGURES_ENV, progress.ENV):
        monkeypatch.delenv(name, raising=False)  # as in a lab started by hand: figures under build/, bars on
    original = path.read_bytes()
    nb = nbformat.reads(original.decode("utf-8"), as_version=4)
    t0 = time.perf_counter()
    NotebookClient(nb, timeout=300, kernel_name="python3", resources={"metadata": {"path": str(path.parent)}}).execute()
    seconds = time.perf_counter() - t0
    assert any(c.get("outputs") for c in nb.cells if c.cell_type == "code"), "the notebook ran without output"
    if path.read_bytes() != original:
        pytest.skip(f"{rel} was edited while the test ran; left as it is")
    lab = _lab(path.parent)
    written = None
    try:
        lab.save({"type": "notebook", "format": "json", "content": nb}, path.name)  # what the lab's Save does
        written = path.read_bytes()
        assert written != original
        after = _status(*watched), git("diff", "--", *watched)
        assert after == before, f"git sees a change after running {rel} ({seconds:.0f} s):\n{after[0]}"
    finally:
        if written is not None and path.read_bytes() == written:  # never undo an edit someone made meanwhile
            path.write_bytes(original)
            nbstrip.post_save({"type": "notebook"}, str(path))  # git records the restored file's size again
        if not had_checkpoint:
            checkpoint.unlink(missing_ok=True)
    assert (_status(*watched), git("diff", "--", *watched)) == before


def test_bar_is_a_widget_in_a_kernel_and_silent_when_reproduce_turns_it_off(monkeypatch):
    monkeypatch.delenv(progress.ENV, raising=False)
    nb = nbformat.v4.new_notebook()
    loop = "from aifpaper.plumbing.progress import bar\nfor _ in bar(range(3), desc='work'):\n    pass"
    off = f"import os\nos.environ['{progress.ENV}'] = '0'"  # what `aifpaper reproduce` sets
    nb.cells = [nbformat.v4.new_code_cell(code) for code in (loop, off, loop)]
    NotebookClient(nb, timeout=120, kernel_name="python3").execute()
    lab, _, reproduce = (c.outputs for c in nb.cells)
    assert any(WIDGET in o.get("data", {}) for o in lab), lab
    assert not [o for o in lab if o.get("name") == "stderr"]
    assert reproduce == []


class _Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_no_bar_on_a_terminal_when_turned_off(monkeypatch):
    term = _Terminal()
    monkeypatch.setenv(progress.ENV, "0")
    list(progress.bar(range(3), file=term))
    assert term.getvalue() == ""
    monkeypatch.delenv(progress.ENV)
    list(progress.bar(range(3), file=term))
    assert "3/3" in term.getvalue()
    quiet = _Terminal()
    list(progress.bar(range(3), enabled=False, file=quiet))
    assert quiet.getvalue() == ""


def test_reproduce_turns_bars_off_and_talks_to_its_kernels_over_ipc(monkeypatch, tmp_path, capsys):
    """`aifpaper reproduce` with papermill replaced by a copy: what each notebook's kernel is started with."""
    import papermill as pm

    seen = []

    def execute(src, out, **kw):
        seen.append((os.environ.get(progress.ENV), kw["config"].KernelManager.transport))
        Path(out).write_bytes(Path(src).read_bytes())

    for name in ("AIFPAPER_PROFILE", "AIFPAPER_JOURNAL", paths.FIGURES_ENV, progress.ENV):
        monkeypatch.setenv(name, "")  # reproduce sets them; monkeypatch puts back what was there
    monkeypatch.setenv("AIFPAPER_BUILD", str(tmp_path))
    monkeypatch.setattr(pm, "execute_notebook", execute)
    assert cli.main(["reproduce", "--profile", "smoke", "--only", "01", "03"]) == 0
    assert seen == [("0", "ipc"), ("0", "ipc")]
    assert capsys.readouterr().err == ""
