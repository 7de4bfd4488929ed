"""The ``keys.vlm_locate()`` queryable: Image CDR + LocateQuery in, LocateResult out.

With ``LocateQuery.compressed`` the payload is a CompressedImage (the robot's own JPEG or PNG),
which goes to the VLM server as it is.
"""

from __future__ import annotations

import logging
import time
from functools import partial
from typing import Protocol

import numpy as np
from pydantic import ValidationError

from shared import keys
from shared.bus import Bus, Closeable, Query, reply_error, reply_model
from shared.messages import ErrorCode, LocateQuery, LocateResult, decode
from shared.ros import (
    COMPRESSED_IMAGE,
    IMAGE,
    RosCodec,
    check_colour_format,
    encoded_size,
    image_to_array,
)
from vlm.core import EncodedImage, Frame, ImageFormat
from vlm.errors import VlmError

log = logging.getLogger(__name__)


class Locator(Protocol):
    """Anything that can answer a locate request (the VLM backend client)."""

    def locate(self, frame: Frame, text: str) -> LocateResult: ...


def serve_locate(bus: Bus, locator: Locator, codec: RosCodec) -> Closeable:
    """Serve ``keys.vlm_locate()`` on ``bus``, answering with ``locator``."""
    return bus.serve(keys.vlm_locate(), partial(handle_locate, locator=locator, codec=codec))


def handle_locate(query: Query, *, locator: Locator, codec: RosCodec) -> None:
    """Answer one locate query (errors go back as ``ServiceError`` with their code)."""
    start = time.perf_counter()
    if query.attachment is None:
        reply_error(query, ErrorCode.INVALID_REQUEST, "missing LocateQuery attachment")
        return
    try:
        request = decode(LocateQuery, query.attachment)
    except ValidationError as exc:
        reply_error(
            query, ErrorCode.INVALID_REQUEST, f"attachment is not a LocateQuery: {_first(exc)}"
        )
        return
    if not request.text.strip():
        reply_error(query, ErrorCode.INVALID_REQUEST, "the request text is empty")
        return
    try:
        frame = _frame(query.payload, codec, compressed=request.compressed)
    except ValueError as exc:
        reply_error(query, ErrorCode.INVALID_REQUEST, str(exc))
        return
    try:
        result = locator.locate(frame, request.text)
    except VlmError as exc:
        log.warning("request %s: %s (%s)", request.request_id, exc.message, exc.code)
        reply_error(query, exc.code, exc.message)
        return
    reply_model(query, result)
    # Debug, not info: the coordinator's journal keeps each request's reply and chosen box,
    # and a line per call costs about a tenth of a millisecond of CPU under load.
    log.debug(
        "request %s: found=%s target=%r boxes=%d vlm %.3f s, total %.3f s",
        request.request_id,
        result.found,
        result.target,
        len(result.detections),
        result.server_time_s,
        time.perf_counter() - start,
    )


def _first(exc: ValidationError) -> str:
    error = exc.errors()[0]
    where = ".".join(str(p) for p in error["loc"]) or "attachment"
    return f"{where}: {error['msg']}"


def _frame(payload: bytes, codec: RosCodec, *, compressed: bool) -> Frame:
    """Read the payload's colour frame; raise ``ValueError`` saying what is wrong with it."""
    if compressed:
        try:
            message = codec.decode(payload, COMPRESSED_IMAGE)
            check_colour_format(str(message.format))
            data = bytes(message.data)
            kind, width, height = encoded_size(data)
        except ValueError as exc:
            raise ValueError(
                f"payload is not a usable sensor_msgs/CompressedImage: {exc}"
            ) from None
        return EncodedImage(data=data, format=ImageFormat(kind), width=width, height=height)
    try:
        pixels = image_to_array(codec.decode(payload, IMAGE))
    except ValueError as exc:
        raise ValueError(f"payload is not a usable sensor_msgs/Image: {exc}") from None
    if pixels.ndim != 3:
        raise ValueError("payload is a depth image; the VLM needs the colour image")
    return pixels.astype(np.uint8, copy=False)
