"""The answers the server writes, boxes in the configured convention."""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any

from shared.boxes import BoxConvention, BoxFrame
from sim_robot.core.ground_truth import GroundTruthFrame, VisibleObject
from sim_robot.vlm_server.choice import Choice
from sim_robot.vlm_server.noise import box_in_image
from sim_robot.vlm_server.pick import describe


def _written(value: float, convention: BoxConvention) -> float | int:
    # Half-up rounding, like a model naming a pixel (or a short decimal when normalized).
    return math.floor(value + 0.5) if convention.integral else round(value, 4)


def answer_json(
    choice: Choice,
    reply: str,
    frame: GroundTruthFrame,
    box_frame: BoxFrame,
    offsets: Callable[[], tuple[float, float, float, float]] | None = None,
) -> dict[str, Any]:
    """Build the locate answer, boxes moved from frame pixels into ``box_frame``'s convention.

    ``box_frame`` is sized like the image as received, which may be a scaled copy of the frame.
    """
    found = choice.found
    return {
        "target": choice.target,
        "found": found,
        "reply": reply,
        "objects": objects_json(choice.objects, frame, box_frame, offsets),
        "selected": choice.pick.selected if found else None,
        "unmet": choice.pick.unmet if found else None,
    }


def objects_json(
    objects: Sequence[VisibleObject],
    frame: GroundTruthFrame,
    box_frame: BoxFrame,
    offsets: Callable[[], tuple[float, float, float, float]] | None = None,
) -> list[dict[str, Any]]:
    """Write each object's box (in ``box_frame``'s convention), label and description."""
    sx = box_frame.width / frame.width
    sy = box_frame.height / frame.height
    key = box_frame.convention.key
    out = []
    for o in objects:
        box = (o.bbox.x_min * sx, o.bbox.y_min * sy, o.bbox.x_max * sx, o.bbox.y_max * sy)
        if offsets is not None:
            d = offsets()
            box = (box[0] + d[0], box[1] + d[1], box[2] + d[2], box[3] + d[3])
        values = box_frame.from_source(box_in_image(box, box_frame.width, box_frame.height))
        out.append(
            {
                key: [_written(v, box_frame.convention) for v in values],
                "label": o.label,
                "description": describe(o),
            }
        )
    return out
