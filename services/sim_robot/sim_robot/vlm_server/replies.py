"""The reply sentences, in the style of the paper's table, always naming the target."""

from __future__ import annotations

import re
from dataclasses import dataclass

from shared.messages import BBox
from sim_robot.vlm_server.choice import Choice, _article, _spoken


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
_PLURALS = {"person": "people"}
_NUMBERS = ("no", "one", "two", "three", "four", "five", "six", "seven", "eight", "nine", "ten")


def _plural(label: str) -> str:
    spoken = _spoken(label)
    if spoken in _PLURALS:
        return _PLURALS[spoken]
    return spoken + ("es" if spoken.endswith(("s", "x", "z", "ch", "sh")) else "s")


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
    """Write the reply sentence the way the paper's VLM did, always naming the target."""
    if choice.target is None:
        return "I could not find anything in view that matches your request."
    spoken = _spoken(choice.target)
    if not choice.objects:
        return f"I cannot see {_article(choice.target)} {spoken}: it is not visible from here."
    count = len(choice.objects)
    side = image_side(choice.objects[0].bbox, width)
    several = f"{_count(count).capitalize()} {_plural(choice.target)} are in view"
    if choice.landmark is not None:
        label, preposition = choice.landmark
        reply = f"I found the {spoken} {preposition} the {_spoken(label)}."
        return reply if count == 1 else f"{reply} {several}; the nearest is {side}."
    if choice.named:
        verb = "found" if _FIND.search(text) else "have located"
        if count == 1:
            thing = f"{_article(choice.target)} {spoken}" if verb == "found" else f"the {spoken}"
            return f"I {verb} {thing}."
        return f"I {verb} {_count(count)} {_plural(choice.target)}; the nearest is {side}."
    purpose = _purpose_reply(choice.target, text)
    if purpose is not None:
        return purpose if count == 1 else f"{purpose} {several}; the nearest is {side}."
    if count == 1:
        return f"I found {_article(choice.target)} {spoken} {side}."
    return f"I found {_count(count)} {_plural(choice.target)}; the nearest is {side}."
