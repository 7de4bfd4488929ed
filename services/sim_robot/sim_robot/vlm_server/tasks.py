"""The three things the server is asked, read from the instructions as a model reads them.

- locate (the default): which object the request means, every visible instance of it, the one
  its words pick and an attribute none has;
- describe (instructions that ask to describe, with no ``"target"``): every object in view;
- choose (instructions asking for an ``"index"``; text only): which listed object a request
  means, the options numbered ``<n>: <text>`` after an ``Objects:`` (or ``Options:``) line.

Only what the image shows counts as seen: an object covering fewer than ``min_visible_pixels``
pixels, or with a box side under ``min_visible_side_px``, is not there for the model.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from enum import StrEnum

from sim_robot.core.ground_truth import VisibleObject
from sim_robot.vlm_server.settings import VlmServerSettings
from sim_robot.vlm_server.wire import ApiError


class Task(StrEnum):
    """What a chat request asks the model for."""

    LOCATE = "locate"
    DESCRIBE = "describe"
    CHOOSE = "choose"


_DESCRIBE = re.compile(r"\bdescribe\b", re.IGNORECASE)
_OPTIONS = re.compile(r"\n\s*(?:objects|options)\s*:\s*\n", re.IGNORECASE)
_OPTION = re.compile(r"^\s*(\d+)\s*[:.)]\s*(.+?)\s*$", re.MULTILINE)


def task_of(instructions: str, schema: dict[str, object] | None) -> Task:
    """Read the task from the system instructions (and the answer schema, when one is sent)."""
    properties = schema.get("properties") if isinstance(schema, dict) else None
    keys = set(properties) if isinstance(properties, dict) else set()
    if "index" in keys or '"index"' in instructions:
        return Task.CHOOSE
    if "target" not in keys and '"target"' not in instructions:
        if "objects" in keys or _DESCRIBE.search(instructions):
            return Task.DESCRIBE
    return Task.LOCATE


def split_options(text: str) -> tuple[str, list[str]]:
    """Return the request and its numbered options; raise 400 when there are none."""
    parts = _OPTIONS.split(text, maxsplit=1)
    if len(parts) < 2:
        raise ApiError(400, "missing_options", "a choice needs an 'Objects:' line and options")
    numbered = [(int(n), option) for n, option in _OPTION.findall(parts[1])]
    if not numbered or [n for n, _ in numbered] != list(range(len(numbered))):
        raise ApiError(400, "missing_options", "the options must be numbered 0, 1, 2, … in order")
    return parts[0].strip(), [option for _, option in numbered]


def seen(visible: Sequence[VisibleObject], settings: VlmServerSettings) -> list[VisibleObject]:
    """Keep the objects large enough in the image for a model to see them."""
    return [
        o
        for o in visible
        if o.pixel_count >= settings.min_visible_pixels
        and min(o.bbox.x_max - o.bbox.x_min, o.bbox.y_max - o.bbox.y_min)
        >= settings.min_visible_side_px
    ]
