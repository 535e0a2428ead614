"""Visual intentions: the latent state the intention "object i is centred" pulls the belief toward.

An intention mode is a function of the current visual belief z (B, L) and the K focus sets that returns one
visual intention per object, (B, K, L). The thesis has two (docs/model.md, The agent step):

- closest (Eq. 3.15): the member of focus set i nearest to z;
- mean (Eq. 3.14): the mean of focus set i, whatever z is.

MODES is the registry. A schedule (agent.ModeSchedule) names its modes, the agent turns the names into
indices into MODES once, and every step selects each agent's intention by its (B,) index; the logs keep the
names. A new mode is one `register` call (docs/extending.md).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import torch
from torch import Tensor

from .plumbing import registry


@dataclass(frozen=True)
class FocusSets:
    """The K focus sets of an agent as tensors (built once, read every step)."""

    sets: tuple[Tensor, ...]
    """Focus set i, (N_i, L) latent vectors of frames with object i centred (latent units)."""
    padded: Tensor
    """All K sets as one (K, N_max, L) tensor, shorter sets padded with inf (never the closest)."""
    latent_major: Tensor
    """padded as (L, K, N_max), contiguous: each latent's values of every row side by side."""
    columns: tuple[Tensor, ...]
    """latent_major split by latent: L tensors (K, N_max), so distances are summed latent by latent, in order."""
    mean: Tensor
    """(K, L): the mean of each set (Eq. 3.14)."""

    @classmethod
    def of(cls, sets: Sequence[Tensor]) -> FocusSets:
        K, L = len(sets), sets[0].shape[1]
        padded = torch.full((K, max(len(c) for c in sets), L), math.inf, device=sets[0].device)
        for i, c in enumerate(sets):
            padded[i, : len(c)] = c
        latent_major = padded.permute(2, 0, 1).contiguous()
        return cls(tuple(sets), padded, latent_major, latent_major.unbind(0), torch.stack([c.mean(0) for c in sets]))


IntentionMode = Callable[[Tensor, FocusSets], Tensor]
"""(z (B, L), focus) -> visual intentions (B, K, L)."""


def closest_rows(z: Tensor, focus: FocusSets) -> Tensor:
    """(B, K) long: for each object i, the row of focus set i nearest to z (squared Euclidean distance)."""
    K = focus.padded.shape[0]
    d2 = torch.zeros(z.shape[0], K, focus.padded.shape[1], device=z.device)  # (B, K, N_max)
    for z_l, c_l in zip(z.T[:, :, None, None], focus.columns):  # summed latent by latent, in order
        d2 += (z_l - c_l) ** 2
    return d2.argmin(2)


def _rows(focus: FocusSets, rows: Tensor) -> Tensor:
    return focus.padded[torch.arange(focus.padded.shape[0], device=rows.device), rows]


def closest(z: Tensor, focus: FocusSets) -> Tensor:
    """Eq. 3.15: for each object i, the member of focus set i nearest to z (squared Euclidean distance)."""
    return _rows(focus, closest_rows(z, focus))


def mean(z: Tensor, focus: FocusSets) -> Tensor:
    """Eq. 3.14: the mean of focus set i for each object i, the same for every belief."""
    return focus.mean.expand(z.shape[0], *focus.mean.shape)


MODES: dict[str, IntentionMode] = {"closest": closest, "mean": mean}
"""The intention modes by name; a mode's index is its position (the order of registration)."""
PICKERS: dict[str, Callable[[Tensor, FocusSets], Tensor]] = {"closest": closest_rows}
"""The modes that take one row of each focus set, by name: (z, focus) -> (B, K) long, the rows they take
(visual_rows reports them; the logs' focus_row columns)."""


def register(name: str, fn: IntentionMode, rows: Callable[[Tensor, FocusSets], Tensor] | None = None) -> None:
    """Add the intention mode `name`; its index is len(MODES) before the call. Names are never replaced, so
    indices stay valid for every agent already built. rows: for a mode that takes one row of each focus set,
    the function (z, focus) -> (B, K) long of the rows it takes (fn must agree with it)."""
    if rows is not None and not callable(rows):
        raise ValueError(f"intention mode {name!r}: rows must be a function (z, focus) -> (B, K), got {rows!r}")
    registry.add(MODES, "intention mode", name, fn, "(z, focus) -> (B, K, L)")
    if rows is not None:
        PICKERS[name] = rows


def index(name: str) -> int:
    """The index of the registered mode `name`."""
    return registry.position(MODES, "intention mode", name)


def names() -> list[str]:
    """The registered mode names, by index."""
    return list(MODES)


def visual(z: Tensor, focus: FocusSets, mode: Tensor) -> Tensor:
    """Each agent's visual intentions (B, K, L) under its mode index mode (B,): every mode used by some
    agent is computed for all of them, then each agent takes its own (an exact selection)."""
    return visual_rows(z, focus, mode)[0]


def visual_rows(
    z: Tensor, focus: FocusSets, mode: Tensor, used: tuple[int, ...] | None = None
) -> tuple[Tensor, Tensor]:
    """visual() and, per agent and object, the focus-set row its mode took (B, K) long: -1 under a mode that
    takes no row (mean). used: the mode indices that occur in `mode`, when the caller knows them (an agent's
    schedules run on the host), so that no step asks the device which."""
    h = None
    rows = torch.full((z.shape[0], focus.padded.shape[0]), -1, dtype=torch.long, device=z.device)
    for i, (name, fn) in enumerate(MODES.items()):
        use = mode == i
        if (i not in used) if used is not None else not bool(use.any()):
            continue
        if name in PICKERS:  # a mode that takes rows: its intention is those rows (fn agrees by contract)
            r = PICKERS[name](z, focus)
            h_i = _rows(focus, r)
            rows = torch.where(use[:, None], r, rows)
        else:
            h_i = fn(z, focus)
        h = h_i if h is None else torch.where(use[:, None, None], h_i, h)
    if h is None:
        got = sorted(set(mode.tolist() if used is None else used))
        raise ValueError(f"mode indices {got} are outside the registry ({len(MODES)} modes)")
    return h, rows
