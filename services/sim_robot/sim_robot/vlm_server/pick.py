"""Which instance of the target a request's words pick, from what the image shows.

Like a VLM, this sees the RGB image only: an instance's side (its box centre across the image),
its colours (``VisibleObject.colours``, as rendered), its apparent size (box area) and how close
its box is to a landmark's ("the chair next to the mailbox"). It never uses depth, so distance
words ("nearest", "farthest") pick nothing. Colour words filter first; when no instance has
the colour asked for, the attribute is unmet and nothing is picked.
"""

from __future__ import annotations

import math
import re
from collections.abc import Sequence
from dataclasses import dataclass

from sim_robot.core.colours import COLOUR_NAMES, SYNONYMS
from sim_robot.core.ground_truth import VisibleObject

_COLOUR_WORD = re.compile(r"\b(" + "|".join((*COLOUR_NAMES, *SYNONYMS)) + r")\b", re.IGNORECASE)
_LEFT = re.compile(r"\b(?:left|leftmost)\b", re.IGNORECASE)
_RIGHT = re.compile(r"\b(?:right|rightmost)\b", re.IGNORECASE)
_MIDDLE = re.compile(r"\b(?:middle|centre|center|central)\b", re.IGNORECASE)
_BIG = re.compile(r"\b(?:big|bigger|biggest|large|larger|largest|tall|taller|tallest)\b", re.I)
_SMALL = re.compile(r"\b(?:small|smaller|smallest|little|tiny|short|shorter|shortest)\b", re.I)
ADJECTIVES = "|".join(
    (*COLOUR_NAMES, *SYNONYMS, "big", "large", "small", "little", "tall", "tiny", "short")
)
"""Words that may stand between a determiner and a label ("next to the blue mailbox")."""
_NEUTRAL = ("white", "grey", "black")
_PLURALS = {"person": "people"}


def plural(label: str) -> str:
    """The plural of a label as spoken ("chairs", "buses", "people")."""
    spoken = label.replace("_", " ")
    if spoken in _PLURALS:
        return _PLURALS[spoken]
    return spoken + ("es" if spoken.endswith(("s", "x", "z", "ch", "sh")) else "s")


@dataclass(frozen=True)
class Pick:
    """The instance picked (an index), or None; and an attribute asked for that none has."""

    selected: int | None
    unmet: str | None = None


def in_image_order(objects: Sequence[VisibleObject]) -> tuple[VisibleObject, ...]:
    """Order instances as a model lists them: by their box centre, left to right."""
    return tuple(sorted(objects, key=lambda o: (o.bbox.center[0], o.bbox.center[1])))


def main_colour(obj: VisibleObject) -> str | None:
    """The colour a person names the object by: its first chromatic one, else its first."""
    return next(
        (c for c in obj.colours if c not in _NEUTRAL), obj.colours[0] if obj.colours else None
    )


def describe(obj: VisibleObject) -> str:
    """A few words on what an instance looks like ("red chair")."""
    colour = main_colour(obj)
    label = obj.label.replace("_", " ")
    return f"{colour} {label}" if colour else label


def pick(
    words: str,
    instances: Sequence[VisibleObject],
    *,
    landmark: VisibleObject | None = None,
    relation: str = "",
    width: int,
) -> Pick:
    """Pick the instance ``words`` (the request without its landmark phrase) mean.

    ``landmark`` is the visible reference object the request placed the target by, with the
    ``relation`` it named ("next to", "left of", …).
    """
    if not instances:
        return Pick(None)
    wanted = {SYNONYMS.get(w.lower(), w.lower()) for w in _COLOUR_WORD.findall(words)}
    candidates = list(range(len(instances)))
    if wanted:
        candidates = [i for i in candidates if wanted & set(instances[i].colours)]
        if not candidates:
            return Pick(None, _unmet(instances, wanted))
    if len(candidates) > 1:
        candidates = _by_words(words, instances, candidates, width)
    if len(candidates) > 1 and landmark is not None:
        candidates = [_nearest_to(landmark, relation, instances, candidates)]
    return Pick(candidates[0] if len(candidates) == 1 else None)


def _by_words(
    words: str, instances: Sequence[VisibleObject], candidates: list[int], width: int
) -> list[int]:
    """Narrow the candidates by side and apparent size, as the words say."""

    def centre(i: int) -> float:
        return instances[i].bbox.center[0]

    def area(i: int) -> float:
        b = instances[i].bbox
        return (b.x_max - b.x_min) * (b.y_max - b.y_min)

    if _LEFT.search(words) and not _RIGHT.search(words):
        return [min(candidates, key=centre)]
    if _RIGHT.search(words) and not _LEFT.search(words):
        return [max(candidates, key=centre)]
    if _MIDDLE.search(words):
        return [min(candidates, key=lambda i: abs(centre(i) - width / 2.0))]
    if _BIG.search(words) and not _SMALL.search(words):
        return [max(candidates, key=area)]
    if _SMALL.search(words) and not _BIG.search(words):
        return [min(candidates, key=area)]
    return candidates


def _nearest_to(
    landmark: VisibleObject,
    relation: str,
    instances: Sequence[VisibleObject],
    candidates: list[int],
) -> int:
    """The candidate whose box centre is closest in the image to the landmark's (on the side
    the relation names, when one is there)."""
    lu, lv = landmark.bbox.center
    side = [
        i
        for i in candidates
        if ("left" in relation and instances[i].bbox.center[0] < lu)
        or ("right" in relation and instances[i].bbox.center[0] > lu)
    ]
    return min(
        side or candidates,
        key=lambda i: math.dist(instances[i].bbox.center, (lu, lv)),
    )


def _unmet(instances: Sequence[VisibleObject], wanted: set[str]) -> str:
    """Say what colour the instances are instead of the one asked for."""
    label = instances[0].label.replace("_", " ")
    seen = list(dict.fromkeys(c for o in instances if (c := main_colour(o)) is not None))
    asked = " or ".join(sorted(wanted))
    shown = " and ".join(seen) if seen else "of no colour I can name"
    if len(instances) == 1:
        return f"the {label} I can see is {shown}, not {asked}"
    return f"the {plural(label)} I can see are {shown}, not {asked}"
