"""The objects' colours: one table for the world that renders the balls and the plots that draw them.

Object k of a scene is named and coloured by entry k (0 red and 1 blue, as in the thesis). Each name is a
matplotlib colour name whose RGB is exactly the flat colour the world renders, so a ball drawn in a figure
has the colour it has in the camera image. Every channel is a multiple of 1/255, so a rendered frame
survives the round trip to uint8 and back unchanged (the Gymnasium observation, aifpaper.env).
"""

from __future__ import annotations

OBJECTS: tuple[tuple[str, tuple[float, float, float]], ...] = (
    ("red", (1.0, 0.0, 0.0)),
    ("blue", (0.0, 0.0, 1.0)),
    ("green", (0.0, 128 / 255, 0.0)),  # matplotlib's "green" is #008000, not (0, 1, 0)
    ("yellow", (1.0, 1.0, 0.0)),
    ("magenta", (1.0, 0.0, 1.0)),
    ("cyan", (0.0, 1.0, 1.0)),
)
"""(name, flat RGB in [0, 1]) of object k, in object-index order."""

NAMES: tuple[str, ...] = tuple(name for name, _ in OBJECTS)
"""Name of object k (a matplotlib colour name)."""

RGB: dict[str, tuple[float, float, float]] = dict(OBJECTS)
"""Flat RGB of each named colour, [0, 1] per channel."""
