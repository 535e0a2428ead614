"""Documentation references resolve inside the repository.

Code, notebooks and docs cite docs/decisions.md as "decision N" (or "decisions N-M", "decisions N and M") and
docs/model.md as "docs/model.md, <heading>". Every such reference must name a heading that exists, and no
text may point at files a user of the repository does not have (the design notes the project started from,
numbered tracker issues).
"""

import json
import re
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
SCOPE = ("aifpaper", "notebooks", "tests", "docs", "data/reference/README.md", "README.md")
TEXT_SUFFIXES = {".py", ".md", ".ipynb", ".txt", ".toml", ".cfg", ".json", ".yaml", ".yml"}
SELF = Path(__file__).resolve()

# Built from pieces so that this file does not match its own patterns.
FORBIDDEN = {
    "a numbered issue": re.compile(r"\bissue \d", re.IGNORECASE),
    "the design note on the model": re.compile("thesis" + "-model", re.IGNORECASE),
    "the design note on the architecture": re.compile(r"architecture" + r"\.md", re.IGNORECASE),
    "the design folder": re.compile(r"shared/" + "design"),
    "the shared folder": re.compile(r"\.\./" + "shared"),
}
DECISION_REF = re.compile(r"\bdecisions? (\d+)((?:\s*(?:-|–|,|and|to)\s*\d+)*)", re.IGNORECASE)
MODEL_REF = re.compile(r"docs/model\.md, (?=(.{1,80}))")  # a lookahead: references may follow closely


def tracked_files() -> list[Path]:
    """The text files in SCOPE that git tracks (every file there when git is unavailable), this one excluded."""
    try:
        out = subprocess.run(
            ["git", "ls-files", "--", *SCOPE], cwd=ROOT, capture_output=True, text=True, check=True
        ).stdout.split()
        files = [ROOT / f for f in out]
    except (OSError, subprocess.CalledProcessError):
        files = []
    if not files:
        files = [p for s in SCOPE for p in ([ROOT / s] if (ROOT / s).is_file() else (ROOT / s).rglob("*"))]
    keep = []
    for p in files:
        if p.resolve() == SELF or not p.is_file():
            continue
        if p.suffix in TEXT_SUFFIXES or p.name == "README.md":
            keep.append(p)
    return sorted(set(keep))


FILES = tracked_files()


def read(path: Path) -> str:
    return path.read_text(encoding="utf-8", errors="replace")


def prose(path: Path) -> str:
    """The text a reader sees: a notebook's cell sources joined, any other file as it is."""
    if path.suffix != ".ipynb":
        return read(path)
    cells = json.loads(read(path))["cells"]
    return "\n".join("".join(c["source"]) if isinstance(c["source"], list) else c["source"] for c in cells)


def headings(path: Path) -> list[str]:
    return [line[3:].strip() for line in read(path).splitlines() if line.startswith("## ")]


DECISIONS = {
    int(m.group(1)) for h in headings(ROOT / "docs" / "decisions.md") if (m := re.match(r"Decision (\d+):", h))
}
MODEL_HEADINGS = sorted(headings(ROOT / "docs" / "model.md"), key=len, reverse=True)


def decision_numbers(match: re.Match) -> list[int]:
    """The decisions one reference names: "decision 3", "decisions 8-10", "decisions 3 and 10"."""
    first = int(match.group(1))
    numbers = [first]
    prev = first
    for sep, num in re.findall(r"\s*(-|–|,|and|to)\s*(\d+)", match.group(2)):
        n = int(num)
        numbers.extend(range(prev + 1, n + 1) if sep in ("-", "–", "to") else [n])
        prev = n
    return numbers


def rel(path: Path) -> str:
    return path.relative_to(ROOT).as_posix()


def test_scope_is_not_empty():
    names = {rel(p) for p in FILES}
    assert {"README.md", "docs/model.md", "docs/decisions.md", "data/reference/README.md"} <= names
    assert any(n.startswith("aifpaper/") for n in names) and any(n.startswith("notebooks/") for n in names)


def test_decisions_are_numbered_in_order():
    hs = [h for h in headings(ROOT / "docs" / "decisions.md") if h.startswith("Decision")]
    nums = [int(re.match(r"Decision (\d+):", h).group(1)) for h in hs]
    assert nums == list(range(1, len(nums) + 1)), nums
    assert len(nums) >= 13


@pytest.mark.parametrize("path", FILES, ids=rel)
def test_no_references_outside_the_repository(path):
    text = read(path)
    for what, pattern in FORBIDDEN.items():
        hits = [text[max(0, m.start() - 30) : m.end() + 30] for m in pattern.finditer(text)]
        assert not hits, f"{rel(path)} cites {what}: {hits}"


@pytest.mark.parametrize("path", FILES, ids=rel)
def test_decision_references_resolve(path):
    bad = [
        (m.group(0), n) for m in DECISION_REF.finditer(prose(path)) for n in decision_numbers(m) if n not in DECISIONS
    ]
    assert not bad, f"{rel(path)}: no such heading in docs/decisions.md: {bad}"


@pytest.mark.parametrize("path", FILES, ids=rel)
def test_model_references_resolve(path):
    bad = []
    for m in MODEL_REF.finditer(re.sub(r"\s+", " ", prose(path))):  # a citation may wrap across lines
        rest = m.group(1)
        if rest.startswith("<"):  # the placeholder of the citation format itself
            continue
        ok = any(rest.startswith(h) and not rest[len(h) : len(h) + 1].isalnum() for h in MODEL_HEADINGS)
        if not ok:
            bad.append(rest[:40])
    assert not bad, f"{rel(path)}: no such heading in docs/model.md: {bad}"


def test_decision_range_parsing():
    found = [decision_numbers(m) for m in DECISION_REF.finditer("decision 3; decisions 8-10; decisions 5 and 22")]
    assert found == [[3], [8, 9, 10], [5, 22]]


def test_the_checks_can_fail():
    assert 99 not in DECISIONS and "The agent step" in MODEL_HEADINGS and "Timing" in MODEL_HEADINGS
