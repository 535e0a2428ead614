"""Git's clean filter for the notebooks: what git stores is the notebook as committed, whatever the lab saved.

`strip(text)` removes outputs and execution counts, keeps only the `tags` of each cell's metadata and
replaces the notebook's metadata by the committed kernelspec (python3) and language, then writes the JSON
the way nbformat writes it (indent 1, keys sorted, non-ASCII as is, sources as lists of lines, a final
newline), so a committed notebook passes through unchanged. `.gitattributes` names the filter for
notebooks/*.ipynb; `make` installs it into .git/config as

    git config filter.nbstrip.clean ".venv/bin/python -I aifpaper/plumbing/nbstrip.py"

(run as a script, it imports nothing but the standard library, so git pays milliseconds per notebook, not the
package's import of torch). `python -m aifpaper.plumbing.nbstrip` does the same: notebook on stdin, stripped
notebook on stdout.

Awkward notebooks are stripped too: one that starts with a byte-order mark (the committed form has none), one
whose strings hold lone surrogates (JSON escapes such as \\ud800, written back as the same escapes), one nested
deeper than Python's parser goes by default (up to DEPTH levels). A notebook nested deeper still cannot be
parsed: the filter then exits with status 1 and a one-line message on stderr rather than hand git the
unstripped text; git refuses to store it where `filter.nbstrip.required` is true, and otherwise stores the
file as it is, with an error message.

The filter alone does not keep `git status` quiet: git reports a file whose size differs from the one it
recorded as modified without running the filter (`git diff` runs it and shows nothing). `post_save`, the
Jupyter server's post-save hook under `make lab`, therefore lets git record the saved file again when its
stripped form is what git already holds.
"""

from __future__ import annotations

import json
import re
import subprocess
import sys
import threading
from pathlib import Path

KERNELSPEC = {"display_name": "Python 3", "language": "python", "name": "python3"}
LANGUAGE_INFO = {"name": "python"}
CELL_METADATA = ("tags",)
"""The only cell metadata kept: tags (papermill's `parameters`, nbval's); the lab's scroll, collapse and
execution-timing metadata go."""
DEPTH = 100_000
"""The deepest nesting of JSON arrays and objects that strip parses (Python's parser alone stops near 1,000
levels): past that, it retries in a thread with STACK bytes of stack and this recursion limit."""
STACK = 256 * 2**20
"""Stack of that thread, bytes: the parser takes well under 200 bytes of it a level (measured: 100,000 levels
fit in 16 MiB)."""
BOM = "\ufeff"
SURROGATE = re.compile("[\ud800-\udfff]")


def _lines(source: str | list[str]) -> list[str]:
    return source.splitlines(keepends=True) if isinstance(source, str) else source


def strip(text: str) -> str:
    """The committed form of a notebook's JSON text. Text that is not a notebook (a file in the middle of a
    merge conflict, say) comes back unchanged, so that the filter never loses what git was given.

    A leading byte-order mark goes. A lone surrogate in a string (a JSON escape such as \\ud800, which UTF-8
    cannot encode) is written as that escape; one that stands in the text itself (main's stand-in for a byte
    that is not UTF-8) stays as it is. RecursionError where the notebook nests deeper than DEPTH levels."""
    try:
        return _strip(text)
    except RecursionError:
        return _deep(_strip, text)


def _deep(fn, *args):
    """fn(*args) in a thread with a STACK-byte stack and a recursion limit of DEPTH, then the old limit again."""
    out: dict = {}

    def run():
        try:
            out["value"] = fn(*args)
        except BaseException as err:  # handed to the caller
            out["error"] = err

    limit = sys.getrecursionlimit()
    stack = threading.stack_size(STACK)
    try:
        sys.setrecursionlimit(max(limit, DEPTH))
        thread = threading.Thread(target=run, name="nbstrip-deep")
        thread.start()
        thread.join()
    finally:
        threading.stack_size(stack)
        sys.setrecursionlimit(limit)
    if "error" in out:
        raise out["error"]
    return out["value"]


def _strip(text: str) -> str:
    """strip, at the recursion limit in force."""
    body = text.removeprefix(BOM)
    try:
        nb = json.loads(body)
        nb["metadata"] = {"kernelspec": dict(KERNELSPEC), "language_info": dict(LANGUAGE_INFO)}
        for cell in nb["cells"]:
            cell["metadata"] = {k: v for k, v in cell.get("metadata", {}).items() if k in CELL_METADATA}
            cell["source"] = _lines(cell.get("source", []))
            if cell.get("cell_type") == "code":
                cell["outputs"] = []
                cell["execution_count"] = None
    except (ValueError, KeyError, TypeError, AttributeError):
        return text
    out = json.dumps(nb, indent=1, sort_keys=True, ensure_ascii=False) + "\n"
    raw = set(SURROGATE.findall(body))  # stand-ins for bytes that are not UTF-8 (main): written back as bytes
    return SURROGATE.sub(lambda m: m[0] if m[0] in raw else f"\\u{ord(m[0]):04x}", out)


def post_save(model: dict, os_path: str, **_) -> None:
    """Jupyter server post-save hook (`--FileContentsManager.post_save_hook`): after a tracked notebook is saved
    whose stripped form equals git's index, `git add` it, which stores nothing new but records the file's new
    size and time, so that `git status` stays clean. A notebook with real changes is left alone; failures
    (no git, not a checkout, a busy index) are ignored, never raised into the save."""
    if model.get("type") != "notebook":
        return
    path = Path(os_path)

    def git(*args: str) -> bool:
        run = subprocess.run(["git", *args, "--", path.name], cwd=path.parent, capture_output=True, timeout=30)
        return run.returncode == 0

    try:
        if git("ls-files", "--error-unmatch") and git("diff", "--quiet"):
            git("add")
    except (OSError, subprocess.SubprocessError):
        pass


def main() -> int:
    """Read a notebook on stdin, write its stripped form on stdout (UTF-8; bytes that are not UTF-8 pass
    through as they came). Exit status 1, a line on stderr and nothing on stdout where it cannot be parsed."""
    text = sys.stdin.buffer.read().decode("utf-8", "surrogateescape")
    try:
        out = strip(text)
    except RecursionError:
        print(f"nbstrip: error: the notebook nests deeper than {DEPTH:,} levels: it cannot be stripped",
              file=sys.stderr)  # fmt: skip
        return 1
    sys.stdout.buffer.write(out.encode("utf-8", "surrogateescape"))
    return 0


if __name__ == "__main__":
    sys.exit(main())
