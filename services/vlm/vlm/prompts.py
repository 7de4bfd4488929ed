"""Model families: how each is asked for the target, its boxes and a reply, and in which form.

- ``qwen2.5``: JSON, ``bbox_2d`` [x1, y1, x2, y2] in pixels of its resized input (``qwen2.5``).
- ``qwen3``: JSON, ``bbox_2d`` [x1, y1, x2, y2] in 0-1000, also Qwen2-VL (``qwen3``).
- ``gemini``: JSON, ``box_2d`` [ymin, xmin, ymax, xmax] in 0-1000 (``gemini``).
- ``internvl``: ``Target:`` and ``Reply:`` lines, then
  ``<ref>label</ref><box>[[x1, y1, x2, y2]]</box>`` in 0-1000 (``qwen3``).
- ``generic``: JSON, ``bbox_2d`` [x1, y1, x2, y2] in 0-1 (``normalized``).

The convention in brackets is the family's default.
Each family is asked in the form its model card documents for grounding; the coordinate sentence
of the prompt follows the box convention in use, so an overridden convention is asked for too.
"""

from __future__ import annotations

import re
from enum import StrEnum
from typing import Any

from shared.boxes import BoxConvention


class ModelFamily(StrEnum):
    """A family of vision-language models that share a prompt and an answer form."""

    QWEN25 = "qwen2.5"
    QWEN3 = "qwen3"
    GEMINI = "gemini"
    INTERNVL = "internvl"
    GENERIC = "generic"

    @property
    def answers_json(self) -> bool:
        """Return whether the family is asked for JSON (and so can be held to a schema)."""
        return self is not ModelFamily.INTERNVL

    @property
    def default_convention(self) -> BoxConvention:
        """Return the box convention the family's models write."""
        return _DEFAULT_CONVENTIONS[self]


_DEFAULT_CONVENTIONS = {
    ModelFamily.QWEN25: BoxConvention.QWEN25,
    ModelFamily.QWEN3: BoxConvention.QWEN3,
    ModelFamily.GEMINI: BoxConvention.GEMINI,
    ModelFamily.INTERNVL: BoxConvention.QWEN3,
    ModelFamily.GENERIC: BoxConvention.NORMALIZED,
}
_NAME_NOISE = re.compile(r"[\s_\-:/]+")


def guess_family(model: str) -> ModelFamily:
    """Guess the family from a model name as servers spell it (HF id, Ollama tag, GGUF file)."""
    # "Qwen/Qwen2.5-VL-7B-Instruct", "qwen2.5vl:7b", "Qwen2_5-VL-7B-Q4_K_M.gguf" -> "qwen25vl..."
    name = _NAME_NOISE.sub("", model.lower()).replace("2.5", "25")
    if "internvl" in name:
        return ModelFamily.INTERNVL
    if "gemini" in name:
        return ModelFamily.GEMINI
    if "qwen25vl" in name or "qwen25omni" in name:
        return ModelFamily.QWEN25
    # Qwen2-VL already drew boxes in 0-1000, like Qwen3-VL.
    if re.search(r"qwen(3|2vl)", name) and ("vl" in name or "omni" in name):
        return ModelFamily.QWEN3
    return ModelFamily.GENERIC


_INTRO = (
    "You are the eyes of a mobile robot. You get one image from the robot's camera and one "
    "request from a person. Decide which object in the image the person wants the robot to go "
    "to."
)
_RULES = """\
- A direct request names the object ("Reach the mailbox", "Find a chair"): the target is that \
object.
- A contextual request describes a need, a person or a relation instead ("I need to send a \
letter", "I want to sit", "My father is next to the mailbox"): infer the one object that meets \
the need, or the person described, and make it the target.
- The label is a short lower-case common noun for the object class, such as "person", \
"mailbox", "bus stop" or "chair". The target is exactly the label of the object meant.
- Give one box per visible instance of the target: when several match, list them all, so the \
robot can choose.
- The reply is one short sentence to the person that names the object, for example \
"I have located the mailbox." or "You can send the letter by placing it in the mailbox."
- Judge only what the image shows: you cannot see distances, so leave "nearest" or \
"farthest" to the robot, which measures depth.
"""
_PICK_RULES = """\
- Each object has a description: a few words on what that instance looks like (colour, \
size, material), for example "red wooden chair" or "small blue mailbox".
- "selected" is the index in "objects" (0 for the first) of the instance the request's words \
pick by what the image shows: on the left or right, its colour, its size, next to another \
object. It is 0 when there is one instance, and null when several are visible and the words \
pick none of them (distance words such as "nearest" pick none: the robot judges those).
- "unmet" is null, unless the request asks for an attribute that no visible instance has \
("the red mailbox" when the mailbox you see is blue): then a short phrase for the person \
saying what you see instead, such as "the mailbox I can see is blue, not red", with \
"selected": null and the instances you see still listed.
"""


def _corners(convention: BoxConvention) -> str:
    if convention is BoxConvention.GEMINI:
        return "[ymin, xmin, ymax, xmax]"
    return "[x1, y1, x2, y2]"


def _coordinates(convention: BoxConvention, width: int, height: int) -> str:
    """Say in which frame the box numbers are, the one sentence that differs per convention."""
    if convention is BoxConvention.GEMINI:
        return (
            "the top and left edges, then the bottom and right edges, normalized to 0-1000: "
            "0 is the top or left border of the image and 1000 the bottom or right border."
        )
    corners = "the top-left and bottom-right corners"
    if convention is BoxConvention.QWEN25:
        return f"{corners}, in absolute pixel coordinates of the image you see."
    if convention is BoxConvention.QWEN3:
        return (
            f"{corners}, in relative coordinates from 0 to 1000: (0, 0) is the top-left corner "
            "of the image and (1000, 1000) the bottom-right corner, whatever its size."
        )
    if convention is BoxConvention.NORMALIZED:
        return (
            f"{corners}, as fractions of the image width and height from 0.0 to 1.0: (0, 0) is "
            "the top-left corner and (1, 1) the bottom-right corner."
        )
    return (
        f"{corners}, in pixels of the {width}x{height} image: (0, 0) is the top-left corner "
        f"and ({width}, {height}) the bottom-right corner."
    )


def system_prompt(
    family: ModelFamily, convention: BoxConvention, *, width: int, height: int
) -> str:
    """Return the instructions for ``family`` with boxes in ``convention`` (image size given)."""
    corners = _corners(convention)
    where = _coordinates(convention, width, height)
    if family is ModelFamily.INTERNVL:
        return (
            f"{_INTRO} Answer in exactly this form and write nothing else:\n"
            "Target: <label of that object, or none>\n"
            "Reply: <one short sentence to the person>\n"
            "Selected: <index of the instance the words pick, 0 for the first, or none>\n"
            "Unmet: <short phrase, or none>\n"
            f"<ref><label></ref><box>[{corners}]</box>\n\n"
            f"Rules:\n{_RULES}"
            '- "Selected" is the index among the boxes (0 for the first) of the instance the '
            "request's words pick by what the image shows: on the left or right, its colour, "
            "its size, next to another object. It is 0 for one instance, none when several are "
            "visible and the words pick none (distance words pick none).\n"
            '- "Unmet" is none, unless the request asks for an attribute that no visible '
            'instance has: then a short phrase saying what you see instead, such as "the '
            'mailbox I can see is blue, not red", and "Selected: none".\n'
            f"- The <box> holds one {corners} per visible instance of the target "
            f"([[...], [...]] for two): {where}\n"
            "- If the object is not visible, write its label as the target (or none if you "
            'cannot tell), a reply saying that it is not visible, for example "The mailbox is '
            'not visible from here.", and no <ref> or <box>.'
        )
    key = convention.key
    return (
        f"{_INTRO} Answer with JSON only, in exactly this form:\n"
        '{"target": "<label of that object, or null>", "found": true or false, '
        '"reply": "<one short sentence to the person>", '
        f'"objects": [{{"{key}": {corners}, "label": "<label>", '
        '"description": "<a few words>"}], '
        '"selected": <index in objects, or null>, "unmet": <short phrase, or null>}\n\n'
        f"Rules:\n{_RULES}{_PICK_RULES}"
        f'- "objects" holds one entry per visible instance of the target. "{key}" is '
        f"{corners}: {where}\n"
        '- If the object is not visible, answer "found": false, "objects": [], "target": the '
        "label you looked for (or null if you cannot tell), and a reply saying that it is not "
        'visible, for example "The mailbox is not visible from here."\n'
        "- Write nothing but the JSON object."
    )


def user_text(text: str) -> str:
    """Return the user message's text part (the agreed ``Request: <text>``)."""
    return f"Request: {text}"


def answer_schema(convention: BoxConvention) -> dict[str, Any]:
    """Return the JSON schema of the answer, with boxes under the convention's key."""
    key = convention.key
    return {
        "type": "object",
        "properties": {
            "target": {"type": ["string", "null"]},
            "found": {"type": "boolean"},
            "reply": {"type": "string"},
            "objects": {
                "type": "array",
                "items": {
                    "type": "object",
                    "properties": {
                        key: {
                            "type": "array",
                            "items": {"type": "number"},
                            "minItems": 4,
                            "maxItems": 4,
                        },
                        "label": {"type": "string"},
                        "description": {"type": "string"},
                    },
                    "required": [key, "label", "description"],
                    "additionalProperties": False,
                },
            },
            "selected": {"type": ["integer", "null"]},
            "unmet": {"type": ["string", "null"]},
        },
        "required": ["target", "found", "reply", "objects", "selected", "unmet"],
        "additionalProperties": False,
    }


def describe_prompt(
    family: ModelFamily, convention: BoxConvention, *, width: int, height: int
) -> str:
    """Return the instructions to describe a frame: every object with its box, and a reply."""
    corners = _corners(convention)
    where = _coordinates(convention, width, height)
    intro = (
        "You are the eyes of a mobile robot. You get one image from the robot's camera. "
        "Describe to a person what the robot sees."
    )
    rules = (
        "- List every object you can see that a person could ask the robot to go to, one "
        "entry per instance; leave out walls, floor, ceiling and sky.\n"
        '- The label is a short lower-case common noun, such as "person", "chair" or '
        '"mailbox"; the description a few words on what it looks like, such as "red wooden '
        'chair".\n'
        "- The reply is one or two short sentences to the person naming the main things in "
        'view and where they are, for example "I can see a red chair on the left and a '
        'blue mailbox on the right."\n'
    )
    if family is ModelFamily.INTERNVL:
        return (
            f"{intro} Answer in exactly this form and write nothing else:\n"
            "Reply: <one or two short sentences to the person>\n"
            f"<ref><label></ref><box>[{corners}]</box> for each object\n\n"
            f"Rules:\n{rules}"
            f"- Each <box> holds the object's {corners}: {where}"
        )
    key = convention.key
    return (
        f"{intro} Answer with JSON only, in exactly this form:\n"
        '{"reply": "<one or two short sentences to the person>", '
        f'"objects": [{{"{key}": {corners}, "label": "<label>", '
        '"description": "<a few words>"}]}\n\n'
        f"Rules:\n{rules}"
        f'- "{key}" is {corners}: {where}\n'
        "- Write nothing but the JSON object."
    )


def describe_schema(convention: BoxConvention) -> dict[str, Any]:
    """Return the JSON schema of a description: a reply and every object with its box."""
    locate = answer_schema(convention)
    return {
        "type": "object",
        "properties": {
            "reply": {"type": "string"},
            "objects": locate["properties"]["objects"],
        },
        "required": ["reply", "objects"],
        "additionalProperties": False,
    }


CHOOSE_PROMPT = (
    "You help a mobile robot understand a person. The robot has seen the numbered objects "
    "listed after the person's request. Decide which one of them the request refers to: the "
    "object named, or the one that meets the need it describes (a letter to send: a mailbox). "
    "Answer with JSON only, in exactly this form:\n"
    '{"index": <number of that object, or null>, "reply": "<one short sentence to the person>"}\n'
    "Rules:\n"
    '- "index" is the number of the listed object the request refers to, or null when it '
    "refers to none of them.\n"
    "- The reply names the object chosen, or says that none of them fits.\n"
    "- Write nothing but the JSON object."
)
"""The instructions to choose among listed options (text only: no image)."""


def choose_text(text: str, options: list[str]) -> str:
    """Return the user message of a choice: the request, then the options numbered from 0."""
    listed = "\n".join(f"{i}: {option}" for i, option in enumerate(options))
    return f"{user_text(text)}\nObjects:\n{listed}"


def choose_schema() -> dict[str, Any]:
    """Return the JSON schema of a choice."""
    return {
        "type": "object",
        "properties": {"index": {"type": ["integer", "null"]}, "reply": {"type": "string"}},
        "required": ["index", "reply"],
        "additionalProperties": False,
    }
