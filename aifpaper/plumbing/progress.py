"""Progress bars for long work: shown on a terminal, silent elsewhere (notebooks, CI logs, pipes)."""

from __future__ import annotations

from tqdm import tqdm


def bar(iterable=None, enabled: bool = True, **kw) -> tqdm:
    """A tqdm bar that draws only when `enabled` and stderr is a terminal (so notebooks get no stderr)."""
    return tqdm(iterable, disable=None if enabled else True, mininterval=1.0, **kw)
