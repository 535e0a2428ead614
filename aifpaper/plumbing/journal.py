"""A run journal: failed or diverged trials are noted here, and `aifpaper reproduce` summarises them."""

from __future__ import annotations

import json
import os


def note(kind: str, **info) -> None:
    """Append one event (e.g. kind="diverged", trial=..., error=...) to $AIFPAPER_JOURNAL, if set."""
    path = os.environ.get("AIFPAPER_JOURNAL")
    if path:
        with open(path, "a") as f:
            f.write(json.dumps({"kind": kind, **info}, default=str) + "\n")


def read(path: str) -> list[dict]:
    """All events of a journal file (empty if there is none)."""
    if not os.path.exists(path):
        return []
    with open(path) as f:
        return [json.loads(line) for line in f if line.strip()]
