"""The reply sentences, in the style of the paper's table, always naming the target."""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass

from shared.messages import BBox
from sim_robot.core.ground_truth import VisibleObject
from sim_robot.vlm_server.choice import Choice, _article, _spoken
from sim_robot.vlm_server.pick import describe, plural


@dataclass(frozen=True)
class Purpose:
    """How to tell a person that an object meets their need (a contextual request)."""

    reply: str
    """The sentence; ``{thing}`` is the object of the need named in the request."""
    things: tuple[str, ...] = ()
    """Words that may fill ``{thing}``."""
    otherwise: str = ""
    """The sentence when the request names none of ``things``."""


PURPOSES: dict[str, Purpose] = {
    "mailbox": Purpose(
        "You can send the {thing} by placing it in the mailbox.",
        ("letter", "parcel", "package", "postcard", "card", "mail"),
        "You can post your mail in the mailbox.",
    ),
    "microwave": Purpose(
        "You can heat up your {thing} in the microwave.",
        ("food", "meal", "lunch", "dinner", "breakfast", "soup", "coffee", "tea", "milk"),
        "You can heat it up in the microwave.",
    ),
    "refrigerator": Purpose(
        "You can keep your {thing} cold in the refrigerator.",
        ("food", "drink", "milk", "juice", "water", "beer", "leftover"),
        "You will find something cold in the refrigerator.",
    ),
    "bus stop": Purpose("You can catch a bus at the bus stop."),
    "chair": Purpose("You can sit on the chair."),
    "sofa": Purpose("You can sit and relax on the sofa."),
    "bench": Purpose("You can sit down on the bench."),
    "bed": Purpose("You can lie down on the bed."),
    "table": Purpose("You can put it on the table."),
    "sink": Purpose("You can wash your hands at the sink."),
    "toilet": Purpose("The toilet is right over there."),
    "trash can": Purpose("You can throw it away in the trash can."),
    "tv": Purpose("You can watch it on the tv."),
    "door": Purpose("You can leave the room through the door."),
}
_FIND = re.compile(r"\b(?:find|look for|looking for|search for|spot)\b", re.IGNORECASE)
_NUMBERS = ("no", "one", "two", "three", "four", "five", "six", "seven", "eight", "nine", "ten")


def _count(n: int) -> str:
    return _NUMBERS[n] if n < len(_NUMBERS) else str(n)


def image_side(box: BBox, width: int) -> str:
    """Say where a box lies across the image: left side, centre or right side."""
    u = (box.x_min + box.x_max) / 2.0 / width
    if u < 0.4:
        return "on the left side of the image"
    if u > 0.6:
        return "on the right side of the image"
    return "in the centre of the image"


def _purpose_reply(label: str, text: str) -> str | None:
    purpose = PURPOSES.get(_spoken(label))
    if purpose is None:
        return None
    if not purpose.things:
        return purpose.reply
    words = "|".join(re.escape(t) for t in purpose.things)
    match = re.search(rf"\b({words})(?:s|es)?\b", text, re.IGNORECASE)
    return purpose.reply.format(thing=match.group(1).lower()) if match else purpose.otherwise


def compose_reply(text: str, choice: Choice, width: int) -> str:
    """Write the reply sentence the way the paper's VLM did, always naming the target.

    Several instances are told apart by what the image shows (colour and side), never by
    distance: the one the words pick, or all of them when the words pick none.
    """
    if choice.target is None:
        return "I could not find anything in view that matches your request."
    spoken = _spoken(choice.target)
    if not choice.objects:
        return f"I cannot see {_article(choice.target)} {spoken}: it is not visible from here."
    if choice.pick.unmet is not None:
        unmet = choice.pick.unmet
        return f"{unmet[:1].upper()}{unmet[1:]}."
    count = len(choice.objects)
    verb = "found" if _FIND.search(text) else "have located"
    purpose = None if choice.named else _purpose_reply(choice.target, text)
    if count == 1:
        return _one(text, choice, verb, purpose, width)
    selected = choice.pick.selected
    if selected is not None:
        obj = choice.objects[selected]
        chosen = f"the {describe(obj)} {image_side(obj.bbox, width)}"
        if choice.landmark is not None:
            label, preposition = choice.landmark
            return f"I found the {spoken} {preposition} the {_spoken(label)}: {chosen}."
        if choice.named:
            return f"I {verb} {chosen}."
        if purpose is not None:
            return f"{purpose} Of the {_count(count)} {plural(choice.target)} in view, {chosen}."
        return f"I found {chosen}."
    listing = _listing(choice.objects, width)
    several = f"{_count(count)} {plural(choice.target)}"
    if choice.named:
        return f"I {verb} {several}: {listing}."
    if purpose is not None:
        return f"{purpose} {several.capitalize()} are in view: {listing}."
    return f"I found {several}: {listing}."


def _one(text: str, choice: Choice, verb: str, purpose: str | None, width: int) -> str:
    """The reply for a single visible instance (the paper's table)."""
    assert choice.target is not None
    spoken = _spoken(choice.target)
    if choice.landmark is not None:
        label, preposition = choice.landmark
        return f"I found the {spoken} {preposition} the {_spoken(label)}."
    if choice.named:
        thing = f"{_article(choice.target)} {spoken}" if verb == "found" else f"the {spoken}"
        return f"I {verb} {thing}."
    if purpose is not None:
        return purpose
    return (
        f"I found {_article(choice.target)} {spoken} {image_side(choice.objects[0].bbox, width)}."
    )


def _listing(objects: Sequence[VisibleObject], width: int) -> str:
    """Name each instance by its looks and side: "a red chair on the left … and a green …"."""
    parts = [f"{_article(describe(o))} {describe(o)} {image_side(o.bbox, width)}" for o in objects]
    return parts[0] if len(parts) == 1 else ", ".join(parts[:-1]) + f" and {parts[-1]}"


def describe_scene(objects: Sequence[VisibleObject], width: int) -> str:
    """Say in a sentence or two what is in view (the most prominent four at most)."""
    if not objects:
        return "I cannot see anything in particular from here, only walls and floor."
    prominent = sorted(objects, key=lambda o: -o.pixel_count)[:4]
    return f"I can see {_listing([o for o in objects if o in prominent], width)}."
