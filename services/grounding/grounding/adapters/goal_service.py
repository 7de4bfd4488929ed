"""The ``keys.grounding_goal()`` queryable: depth Image CDR + GoalQuery in, GoalEstimate out."""

from __future__ import annotations

import logging
import time
from functools import partial

from pydantic import ValidationError

from grounding.adapters.maps import MapSource
from grounding.core import FreeSpace, GroundingError, GroundingParameters, estimate_goal
from shared import keys
from shared.bus import Bus, Closeable, Query, reply_error, reply_model
from shared.errors import first_error
from shared.messages import ErrorCode, GoalQuery, GroundingMethod, decode
from shared.ros.codec import IMAGE, RosCodec
from shared.ros.images import image_to_array

log = logging.getLogger(__name__)

DEPTH_ENCODINGS = ("16UC1", "32FC1")


def serve_goal(
    bus: Bus, params: GroundingParameters, codec: RosCodec, maps: MapSource | None = None
) -> Closeable:
    """Serve ``keys.grounding_goal()`` on ``bus``, checking robust goals against ``maps``.

    Inline: an answer is a computation of about a millisecond that never waits.
    """
    return bus.serve(
        keys.grounding_goal(),
        partial(handle_goal, params=params, codec=codec, maps=maps),
        inline=True,
    )


def handle_goal(
    query: Query,
    *,
    params: GroundingParameters,
    codec: RosCodec,
    maps: MapSource | None = None,
) -> None:
    """Answer one goal query (errors go back as ``ServiceError`` with their code)."""
    start = time.perf_counter()
    if query.attachment is None:
        reply_error(query, ErrorCode.INVALID_REQUEST, "missing GoalQuery attachment")
        return
    try:
        request = decode(GoalQuery, query.attachment)
    except ValidationError as exc:
        reply_error(
            query,
            ErrorCode.INVALID_REQUEST,
            f"attachment is not a GoalQuery: {first_error(exc, 'attachment')}",
        )
        return
    try:
        image = codec.decode(query.payload, IMAGE)
        encoding = str(image.encoding)
        if encoding not in DEPTH_ENCODINGS:
            raise ValueError(f"encoding {encoding!r} is not a depth encoding {DEPTH_ENCODINGS}")
        depth = image_to_array(image)
    except ValueError as exc:
        reply_error(
            query,
            ErrorCode.INVALID_REQUEST,
            f"payload is not a usable depth sensor_msgs/Image: {exc}",
        )
        return
    try:
        estimate = estimate_goal(depth, request, params, _map_for(request, params, maps))
    except GroundingError as exc:
        log.warning("request %s: %s (%s)", request.request_id, exc.message, exc.code)
        reply_error(query, exc.code, exc.message)
        return
    reply_model(query, estimate)
    goal = estimate.goal.position
    # Debug, not info: the coordinator's journal keeps each request's goal estimate, and a
    # line per call costs about a tenth of a millisecond of CPU under load.
    log.debug(
        "request %s: %r at %.2f m -> %s goal (%.2f, %.2f) in %s%s, %.1f ms",
        request.request_id,
        request.label,
        estimate.depth_m,
        estimate.method,
        goal.x,
        goal.y,
        estimate.goal.frame_id,
        "" if estimate.snapped_m is None else f", moved {estimate.snapped_m:.2f} m to free space",
        (time.perf_counter() - start) * 1000.0,
    )


def _map_for(
    request: GoalQuery, params: GroundingParameters, maps: MapSource | None
) -> FreeSpace | None:
    """Return the map the query's goal is checked against, if there is a usable one."""
    if maps is None or request.robot is None or params.method_for(request) is GroundingMethod.PAPER:
        return None
    free_space = maps.get(request.robot)
    if free_space is None:
        log.debug(
            "request %s: no map of robot %r; goal unchecked", request.request_id, request.robot
        )
        return None
    frame = request.camera_to_map.parent_frame.lstrip("/")
    if free_space.frame_id != frame:
        log.warning(
            "request %s: the map of %r is in %r, the goal in %r; goal unchecked",
            request.request_id,
            request.robot,
            free_space.frame_id,
            frame,
        )
        return None
    return free_space
