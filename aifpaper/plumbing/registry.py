"""Name -> function registries whose index is the order of registration (intention modes, action rules).

An agent turns names into indices once and selects by index every step, so a name is never replaced or
removed: every index handed out stays valid.
"""

from __future__ import annotations

from collections.abc import Callable


def add(table: dict[str, Callable], kind: str, name: str, fn: Callable, expected: str) -> None:
    """table[name] = fn for a new non-empty string name and a callable fn; errors name the `kind` of entry
    ("intention mode") and what a function of it looks like (`expected`, e.g. "(z, focus) -> (B, K, L)")."""
    if not isinstance(name, str) or not name:
        raise ValueError(f"an {kind} needs a non-empty string name, got {name!r}")
    if name in table:
        raise ValueError(f"{kind} {name!r} is already registered; registered: {', '.join(table)}")
    if not callable(fn):
        raise ValueError(f"{kind} {name!r}: expected a function {expected}, got {fn!r}")
    table[name] = fn


def position(table: dict[str, Callable], kind: str, name: str) -> int:
    """The index of `name` in the registry `table` (the order of registration)."""
    if name not in table:
        raise ValueError(f"{kind} {name!r} is not registered; registered: {', '.join(table)}")
    return list(table).index(name)
