"""Visual action rules: whose visual prediction error turns the camera (Alg. 1 line 13).

The action derivative maps a latent likelihood gradient g = (g_u, g_v) to angles (agent step 8). In the
thesis that gradient is the attended object's: eps_v at its two coordinate latents. The original code
(`get_a_dot`) carries three more choices, commented out, which the rules here make runnable:

- attended (the thesis, default): the attended object j's gradient;
- largest_error (bottom-up attention): the object whose gradient is largest, |g_i|^2 = g_u^2 + g_v^2;
- smallest_error: the object whose gradient is smallest;
- mean: the mean of every object's gradient.

A rule is a function (g (B, K, 2) every object's (g_u, g_v), j (B,) the attended index) -> (B, 2). RULES is the
registry, like intentions.MODES: an agent turns its rule names into indices once, and every step selects each
agent's gradient by its index. A new rule is one `register` call. Ties go to the lower object index.
"""

from __future__ import annotations

from collections.abc import Callable

import torch
from torch import Tensor

from .plumbing import registry

ActionRule = Callable[[Tensor, Tensor], Tensor]
"""(g (B, K, 2) latent units, j (B,) long) -> (B, 2): the gradient the action follows."""


def _pick(g: Tensor, i: Tensor) -> Tensor:
    return g[torch.arange(g.shape[0], device=g.device), i]


def _size(g: Tensor) -> Tensor:
    return g[..., 0] * g[..., 0] + g[..., 1] * g[..., 1]  # (B, K), written out so every build rounds it alike


def attended(g: Tensor, j: Tensor) -> Tensor:
    """The thesis: the attended object's gradient."""
    return _pick(g, j)


def largest_error(g: Tensor, j: Tensor) -> Tensor:
    """Bottom-up attention: the gradient of the object whose gradient is largest."""
    return _pick(g, _size(g).argmax(1))


def smallest_error(g: Tensor, j: Tensor) -> Tensor:
    """The gradient of the object whose gradient is smallest."""
    return _pick(g, _size(g).argmin(1))


def mean(g: Tensor, j: Tensor) -> Tensor:
    """The mean of every object's gradient (summed in object order)."""
    total = g[:, 0]
    for i in range(1, g.shape[1]):
        total = total + g[:, i]
    return total / g.shape[1]


RULES: dict[str, ActionRule] = {"attended": attended, "largest_error": largest_error,
                                "smallest_error": smallest_error, "mean": mean}  # fmt: skip
"""The action rules by name; a rule's index is its position (the order of registration)."""


def register(name: str, fn: ActionRule) -> None:
    """Add the action rule `name`; its index is len(RULES) before the call. Names are never replaced, so
    indices stay valid for every agent already built."""
    registry.add(RULES, "action rule", name, fn, "(g, j) -> (B, 2)")


def index(name: str) -> int:
    """The index of the registered rule `name`."""
    return registry.position(RULES, "action rule", name)


def names() -> list[str]:
    """The registered rule names, by index."""
    return list(RULES)


def visual(g: Tensor, j: Tensor, rule: Tensor, used: tuple[int, ...] | None = None) -> Tensor:
    """Each agent's action gradient (B, 2) under its rule index rule (B,): every rule used by some agent is
    computed for all of them, then each agent takes its own (an exact selection). used: the rule indices that
    occur in `rule`, when the caller knows them (an agent's are fixed), so that no step asks the device which;
    a batch of one rule then runs it alone."""
    fns = list(RULES.values())
    if used is None:
        used = tuple(sorted(set(rule.tolist())))
    if not used or not all(0 <= i < len(fns) for i in used):
        raise ValueError(f"rule indices {list(used)} are outside the registry ({len(fns)} rules)")
    if len(used) == 1:
        return fns[used[0]](g, j)
    out = fns[used[0]](g, j)
    for i in used[1:]:
        out = torch.where((rule == i)[:, None], fns[i](g, j), out)
    return out
