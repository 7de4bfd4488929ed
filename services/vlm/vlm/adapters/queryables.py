"""The vlm service's queryables, and the cancels that abandon their calls.

- ``keys.vlm_locate()``: Image CDR + ``LocateQuery`` attachment → ``LocateResult``;
- ``keys.vlm_describe()``: Image CDR + ``DescribeQuery`` attachment → ``SceneDescription``;
- ``keys.vlm_choose()``: ``ChooseQuery`` payload (text only) → ``ChooseResult``.

With ``compressed`` the payload is a CompressedImage (the robot's own JPEG or PNG), which goes
to the VLM server as it is.

A publication on ``keys.vlm_cancel(<id>)`` abandons request ``<id>``'s calls: one waiting for a
slot never reaches the VLM server, one in flight has its connection closed, and either is
answered ``interrupted`` at once (so the coordinator's worker is free at once too). A call
that arrives after its cancel (they travel separately) is answered the same way without a
call: cancelled ids are remembered, boundedly (``vlm.cancels``).
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from typing import Protocol, TypeVar

import numpy as np
from pydantic import BaseModel, ValidationError

from shared import keys
from shared.bus import Bus, Closeable, Query, Sample, reply_error, reply_model
from shared.errors import first_error
from shared.messages import (
    ChooseQuery,
    ChooseResult,
    DescribeQuery,
    ErrorCode,
    LocateQuery,
    LocateResult,
    SceneDescription,
    decode,
)
from shared.ros.codec import COMPRESSED_IMAGE, IMAGE, RosCodec
from shared.ros.images import check_colour_format, encoded_size, image_to_array
from shared.runtime import Handles
from vlm.adapters.abort import Abort, AbortReason
from vlm.cancels import CanceledIds
from vlm.core import EncodedImage, Frame, ImageFormat
from vlm.errors import VlmError

log = logging.getLogger(__name__)

M = TypeVar("M", bound=BaseModel)


class VlmBackend(Protocol):
    """Anything that can answer the three calls (the VLM server client)."""

    def locate(self, frame: Frame, text: str, *, abort: Abort | None = None) -> LocateResult: ...

    def describe(self, frame: Frame, *, abort: Abort | None = None) -> SceneDescription: ...

    def choose(
        self, text: str, options: Sequence[str], *, abort: Abort | None = None
    ) -> ChooseResult: ...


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


class VlmQueryables:
    """Serves the locate, describe and choose queryables with ``backend`` and abandons the
    calls cancelled on ``keys.vlm_cancel()``."""

    def __init__(self, bus: Bus, backend: VlmBackend, codec: RosCodec) -> None:
        self._backend = backend
        self._codec = codec
        self._cancellations = Cancellations()
        # Cancels first: a call served before the subscription could miss its cancel.
        self._handles = Handles()
        self._handles.add(bus.subscribe(keys.vlm_cancel(), self._on_cancel))
        self._handles.add(
            bus.serve(keys.vlm_locate(), self.handle_locate),
            bus.serve(keys.vlm_describe(), self.handle_describe),
            bus.serve(keys.vlm_choose(), self.handle_choose),
        )

    def close(self) -> None:
        """Stop serving and listening for cancels."""
        self._handles.close()

    def _on_cancel(self, sample: Sample) -> None:
        request_id = sample.key.rsplit("/", 1)[-1]
        try:
            keys.chunk(request_id)
        except ValueError:
            log.warning("ignoring a cancel on %r: not a request id", sample.key)
            return
        if self._cancellations.cancel(request_id):
            log.info("request %s: cancelled; its VLM call is abandoned", request_id)

    def handle_locate(self, query: Query) -> None:
        """Answer one locate query (errors go back as ``ServiceError`` with their code)."""
        request = _read(query, query.attachment, LocateQuery, "attachment")
        if request is None:
            return
        if not request.text.strip():
            reply_error(query, ErrorCode.INVALID_REQUEST, "the request text is empty")
            return
        self._answer_on_frame(
            query,
            request.request_id,
            request.compressed,
            lambda frame, abort: self._backend.locate(frame, request.text, abort=abort),
        )

    def handle_describe(self, query: Query) -> None:
        """Answer one describe query (errors go back as ``ServiceError`` with their code)."""
        request = _read(query, query.attachment, DescribeQuery, "attachment")
        if request is not None:
            self._answer_on_frame(
                query,
                request.request_id,
                request.compressed,
                lambda frame, abort: self._backend.describe(frame, abort=abort),
            )

    def handle_choose(self, query: Query) -> None:
        """Answer one choose query (errors go back as ``ServiceError`` with their code)."""
        request = _read(query, query.payload, ChooseQuery, "payload")
        if request is None:
            return
        problem = _choose_problem(request)
        if problem is not None:
            reply_error(query, ErrorCode.INVALID_REQUEST, problem)
            return
        self._answer(
            query,
            request.request_id,
            lambda abort: self._backend.choose(request.text, request.options, abort=abort),
        )

    def _answer_on_frame(
        self,
        query: Query,
        request_id: str,
        compressed: bool,
        call: Callable[[Frame, Abort], BaseModel],
    ) -> None:
        """Read the query's colour frame and answer with ``call`` on it (or why there is none)."""
        try:
            frame = _frame(query.payload, self._codec, compressed=compressed)
        except ValueError as exc:
            reply_error(query, ErrorCode.INVALID_REQUEST, str(exc))
            return
        self._answer(query, request_id, lambda abort: call(frame, abort))

    def _answer(self, query: Query, request_id: str, call: Callable[[Abort], BaseModel]) -> None:
        """Run ``call`` abandonably for ``request_id`` and answer with its result or error."""
        start = time.perf_counter()
        try:
            with self._cancellations.track(request_id) as abort:
                result = call(abort)
        except VlmError as exc:
            # A cancelled request's end is the coordinator's news, not a problem of ours.
            level = logging.DEBUG if exc.code is ErrorCode.INTERRUPTED else logging.WARNING
            log.log(level, "request %s: %s (%s)", request_id, exc.message, exc.code)
            reply_error(query, exc.code, exc.message)
            return
        reply_model(query, result)
        # Debug, not info: the coordinator's journal keeps each request's reply and chosen box,
        # and a line per call costs about a tenth of a millisecond of CPU under load.
        log.debug(
            "request %s: %s on %s in %.3f s",
            request_id,
            result.model_dump_json(exclude={"detections", "objects"}),
            query.key,
            time.perf_counter() - start,
        )


def serve_vlm(bus: Bus, backend: VlmBackend, codec: RosCodec) -> Closeable:
    """Serve the vlm queryables on ``bus``, answering with ``backend``; heed cancels."""
    return VlmQueryables(bus, backend, codec)


MAX_CHOOSE_OPTIONS = 100
"""A choice among more options is refused: the prompt would outgrow a model's context."""


def _choose_problem(request: ChooseQuery) -> str | None:
    """Say what makes a choose query unanswerable, or None."""
    if not request.text.strip():
        return "the request text is empty"
    if len(request.options) > MAX_CHOOSE_OPTIONS:
        return f"{len(request.options)} options, more than {MAX_CHOOSE_OPTIONS}"
    blank = [i for i, option in enumerate(request.options) if not option.strip()]
    if blank:
        return f"option {blank[0]} is empty"
    return None


def _read(query: Query, data: bytes | None, model: type[M], where: str) -> M | None:
    """Decode ``data`` as ``model``, or answer why it is not one and return None."""
    if data is None:
        reply_error(query, ErrorCode.INVALID_REQUEST, f"missing {model.__name__} {where}")
        return None
    try:
        return decode(model, data)
    except ValidationError as exc:
        reply_error(
            query,
            ErrorCode.INVALID_REQUEST,
            f"{where} is not a {model.__name__}: {first_error(exc, where)}",
        )
        return None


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
