"""Colour names for rendered pixels, as a person (or a VLM) would say them.

Names come from hue, saturation and value, so a shaded face of a red box is still red; dark
oranges are brown, pale ones beige. :func:`dominant_colours` names what most of an object's
pixels show, the way a model describes "a red chair" or "a man in red and blue".
"""

from __future__ import annotations

import colorsys
from collections import Counter
from collections.abc import Iterable

COLOUR_NAMES = (
    "red",
    "orange",
    "yellow",
    "green",
    "teal",
    "blue",
    "purple",
    "pink",
    "brown",
    "beige",
    "white",
    "grey",
    "black",
)
"""Every name :func:`colour_name` gives."""
SYNONYMS = {"gray": "grey", "cyan": "teal", "turquoise": "teal", "violet": "purple", "tan": "beige"}
"""Other words people use for those colours."""
MIN_SHARE = 0.25
"""A colour covering less of an object's pixels is not one of its colours."""
_HUES = (
    (15, "red"),
    (40, "orange"),
    (70, "yellow"),
    (165, "green"),
    (195, "teal"),
    (260, "blue"),
    (295, "purple"),
    (340, "pink"),
    (361, "red"),
)
"""Upper hue bound (degrees) of each chromatic name."""


def colour_name(rgb: tuple[int, ...]) -> str:
    """Name an 8-bit RGB colour."""
    h, s, v = colorsys.rgb_to_hsv(*(c / 255.0 for c in rgb))
    if v < 0.18:
        return "black"
    if s < 0.2:
        return "white" if v > 0.85 else ("grey" if v > 0.3 else "black")
    hue = h * 360.0
    name = next(name for bound, name in _HUES if hue < bound)
    if name in ("red", "orange") and v < 0.55 and hue >= 10:
        return "brown"
    if name == "orange" and s < 0.45:
        return "beige" if v > 0.6 else "brown"
    return name


def dominant_colours(counts: Iterable[tuple[tuple[int, ...], int]]) -> tuple[str, ...]:
    """Return the names covering at least :data:`MIN_SHARE` of the pixels, most first.

    ``counts`` pairs each colour drawn with how many of the object's pixels show it.
    """
    named: Counter[str] = Counter()
    for rgb, count in counts:
        named[colour_name(rgb)] += count
    total = sum(named.values())
    if total == 0:
        return ()
    return tuple(name for name, count in named.most_common() if count >= MIN_SHARE * total)
