"""The ``keys.vlm_locate()`` queryable: Image CDR + LocateQuery in, LocateResult out.

With ``LocateQuery.compressed`` the payload is a CompressedImage (the robot's own JPEG or PNG),
which goes to the VLM server as it is.

A publication on ``keys.vlm_cancel(<id>)`` abandons request ``<id>``'s locate: one waiting
for a slot never reaches the VLM server, one in flight has its connection closed, and either
is answered ``interrupted`` at once (so the coordinator's worker is free at once too). A locate
that arrives after its cancel (they travel separately) is answered the same way without a
call: cancelled ids are remembered, boundedly (``vlm.cancels``).
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Protocol

import numpy as np
from pydantic import ValidationError

from shared import keys
from shared.bus import Bus, Closeable, Query, Sample, reply_error, reply_model
from shared.messages import ErrorCode, LocateQuery, LocateResult, decode
from shared.ros import (
    COMPRESSED_IMAGE,
    IMAGE,
    RosCodec,
    check_colour_format,
    encoded_size,
    image_to_array,
)
from vlm.adapters.abort import Abort, AbortReason
from vlm.cancels import CanceledIds
from vlm.core import EncodedImage, Frame, ImageFormat
from vlm.errors import VlmError

log = logging.getLogger(__name__)


class Locator(Protocol):
    """Anything that can answer a locate request (the VLM backend client)."""

    def locate(self, frame: Frame, text: str, *, abort: Abort | None = None) -> LocateResult: ...


class Cancellations:
    """The locates under way by request id, and the ids cancelled lately; thread-safe."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._canceled = CanceledIds(clock=time.monotonic)
        self._running: dict[str, set[Abort]] = {}

    def cancel(self, request_id: str) -> int:
        """Abandon ``request_id``'s locates now and any that arrive later; return how many ran."""
        with self._lock:
            self._canceled.add(request_id)
            running = self._running.pop(request_id, set())
            # Under the lock: a locate registered after this sees the id as cancelled.
            for abort in running:
                abort.fire(AbortReason.CANCELED)
        return len(running)

    @contextmanager
    def track(self, request_id: str) -> Iterator[Abort]:
        """Yield the token that abandons this locate (already fired if the id was cancelled)."""
        abort = Abort()
        with self._lock:
            if request_id in self._canceled:
                abort.fire(AbortReason.CANCELED)
            else:
                self._running.setdefault(request_id, set()).add(abort)
        try:
            yield abort
        finally:
            with self._lock:
                running = self._running.get(request_id)
                if running is not None:
                    running.discard(abort)
                    if not running:
                        del self._running[request_id]


class LocateServer:
    """Serves ``keys.vlm_locate()`` with ``locator`` and abandons locates cancelled on
    ``keys.vlm_cancel()``."""

    def __init__(self, bus: Bus, locator: Locator, codec: RosCodec) -> None:
        self._locator = locator
        self._codec = codec
        self._cancellations = Cancellations()
        # Cancels first: a locate served before the subscription could miss its cancel.
        self._handles: list[Closeable] = [bus.subscribe(keys.vlm_cancel(), self._on_cancel)]
        self._handles.append(bus.serve(keys.vlm_locate(), self.handle))

    def close(self) -> None:
        """Stop serving and listening for cancels."""
        for handle in reversed(self._handles):
            handle.close()
        self._handles.clear()

    def _on_cancel(self, sample: Sample) -> None:
        request_id = sample.key.rsplit("/", 1)[-1]
        try:
            keys.chunk(request_id)
        except ValueError:
            log.warning("ignoring a cancel on %r: not a request id", sample.key)
            return
        if self._cancellations.cancel(request_id):
            log.info("request %s: cancelled; its VLM call is abandoned", request_id)

    def handle(self, query: Query) -> None:
        """Answer one locate query (errors go back as ``ServiceError`` with their code)."""
        handle_locate(
            query, locator=self._locator, codec=self._codec, cancellations=self._cancellations
        )


def serve_locate(bus: Bus, locator: Locator, codec: RosCodec) -> Closeable:
    """Serve ``keys.vlm_locate()`` on ``bus``, answering with ``locator``; heed cancels."""
    return LocateServer(bus, locator, codec)


def handle_locate(
    query: Query, *, locator: Locator, codec: RosCodec, cancellations: Cancellations
) -> None:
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
        with cancellations.track(request.request_id) as abort:
            result = locator.locate(frame, request.text, abort=abort)
    except VlmError as exc:
        # A cancelled request's end is the coordinator's news, not a problem of ours.
        level = logging.DEBUG if exc.code is ErrorCode.INTERRUPTED else logging.WARNING
        log.log(level, "request %s: %s (%s)", request.request_id, exc.message, exc.code)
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
