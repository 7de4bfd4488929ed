"""One chat websocket: admission, then submissions, cancels, resumes and follows in, frames out.

Every submission, cancel and resume runs as its own task, so several requests proceed at once on
one socket; frames are written under a lock so they never interleave. A bad frame gets an error
frame and nothing else: the socket and the requests it follows carry on. A socket that sent
``follow`` also gets every other request of its robot (another tab's, curl's, a Zenoh app's):
its record, then its events, each request once.
"""

from __future__ import annotations

import asyncio
import logging
import re
import time
import uuid
from collections.abc import Coroutine
from dataclasses import dataclass
from typing import Any

from pydantic import BaseModel, ValidationError
from starlette.types import Message
from starlette.websockets import WebSocket, WebSocketDisconnect, WebSocketDisconnected

from gateway.adapters.coordinator import CoordinatorClient, EventSubscription
from gateway.config import GatewaySettings
from gateway.core.access import KeyRing, RateLimiter, bearer_token, origin_allowed
from gateway.core.errors import ApiError, quoted
from gateway.core.frames import (
    STARTS_REQUEST,
    AcceptedFrame,
    AuthenticatedFrame,
    AuthFrame,
    CancelFrame,
    CancelReplyFrame,
    ErrorFrame,
    EventFrame,
    FollowedFrame,
    FollowFrame,
    FollowingFrame,
    ReplyFrame,
    ResumedFrame,
    ResumeFrame,
    SubmitFrame,
    parse_client_frame,
)
from gateway.core.inputs import ID_PATTERN
from shared.messages import ErrorCode, ErrorInfo, RequestEvent, decode

log = logging.getLogger(__name__)

# Close codes: 4000 + the HTTP status of the same failure.
CLOSE_IDLE = 4408
_SEEN_MAX = 1000
"""Request ids a socket remembers having streamed (a followed robot's late events of an ended
request must not bring it back)."""


def close_code(error: ApiError) -> int:
    """Return the websocket close code that reports an error (4000 + HTTP status)."""
    return 4000 + error.status


@dataclass(frozen=True)
class Gate:
    """What every chat socket is admitted by: keys, origins, the submit rate limit."""

    keys: KeyRing
    limiter: RateLimiter
    settings: GatewaySettings


async def _send_frame(websocket: WebSocket, frame: BaseModel) -> None:
    await websocket.send_text(frame.model_dump_json())


async def _first_frame_key(websocket: WebSocket, settings: GatewaySettings) -> str:
    """Wait (bounded) for the auth frame a browser sends instead of a header."""
    need = "send the API key in an 'Authorization: Bearer' header or as the first frame"
    example = '{"type": "auth", "api_key": "<key>"}'
    try:
        async with asyncio.timeout(settings.auth_timeout_s):
            message = await websocket.receive()
    except TimeoutError:
        raise ApiError(
            ErrorCode.UNAUTHORIZED,
            f"no API key within {settings.auth_timeout_s:g} s; {need}, {example}",
        ) from None
    if message["type"] == "websocket.disconnect":
        raise WebSocketDisconnect(message.get("code", 1000))
    text = message.get("text")
    try:
        if text is None or len(text.encode("utf-8", "surrogatepass")) > settings.max_body_bytes:
            raise ApiError(ErrorCode.INVALID_REQUEST, "not an auth frame")
        frame = parse_client_frame(text, settings.max_text_length)
    except ApiError:
        frame = None
    if not isinstance(frame, AuthFrame):
        raise ApiError(ErrorCode.UNAUTHORIZED, f"{need}, {example}")
    return frame.api_key


async def admit(
    websocket: WebSocket, robot: str, client: CoordinatorClient, gate: Gate
) -> str | None:
    """Accept the socket and check origin, key and robot; return the client's name or None.

    Refusals are explained (one error frame) before closing with 4000 + the HTTP status, which
    a refused handshake could not do.
    """
    await websocket.accept()
    try:
        if not origin_allowed(
            websocket.headers.get("origin"),
            websocket.headers.get("host"),
            gate.settings.allowed_origins,
        ):
            raise ApiError(
                ErrorCode.UNAUTHORIZED,
                f"pages of {quoted(websocket.headers.get('origin'))} may not use this gateway",
                status=403,
            )
        if "api_key" in websocket.query_params:
            raise ApiError(
                ErrorCode.UNAUTHORIZED,
                "never put the API key in a URL (logs and proxies keep it): send it in an "
                "'Authorization: Bearer' header or as the first frame",
            )
        name = None
        if not gate.keys.open:
            presented = bearer_token(websocket.headers.get("authorization"))
            from_frame = presented is None
            if from_frame:
                presented = await _first_frame_key(websocket, gate.settings)
            name = gate.keys.identify(presented)
            if name is None:
                raise ApiError(ErrorCode.UNAUTHORIZED, "the API key is not valid")
            if from_frame:
                await _send_frame(websocket, AuthenticatedFrame(client=name))
        if not re.fullmatch(ID_PATTERN, robot):
            raise ApiError(
                ErrorCode.INVALID_REQUEST,
                f"robot names match {ID_PATTERN}; {quoted(robot)} does not",
            )
        await client.require_robot(robot)
    except ApiError as exc:
        try:
            await _send_frame(websocket, ErrorFrame(error=exc.info))
            await websocket.close(code=close_code(exc), reason=exc.info.code.value)
        except (WebSocketDisconnect, WebSocketDisconnected):
            pass  # the client did not wait for the answer
        return None
    except (WebSocketDisconnect, WebSocketDisconnected):
        return None  # left before sending its key
    client_host = websocket.client.host if websocket.client else "unknown"
    return name if name is not None else f"address {client_host}"


class ChatSession:
    """Serve one admitted chat websocket of one robot until the client leaves or idles."""

    def __init__(
        self,
        websocket: WebSocket,
        robot: str,
        client: CoordinatorClient,
        gate: Gate,
        identity: str,
    ) -> None:
        self._ws = websocket
        self._robot = robot
        self._client = client
        self._gate = gate
        self._settings = gate.settings
        self._identity = identity
        self._send_lock = asyncio.Lock()
        self._tasks: set[asyncio.Task[None]] = set()
        self._following: dict[str, object] = {}
        """Requests whose events this socket streams, each by the task that claimed it (each
        request once: one terminal event)."""
        self._seen: dict[str, None] = {}
        """Every request claimed here, oldest first, at most ``_SEEN_MAX``."""
        self._follows_robot = False

    async def send(self, frame: BaseModel) -> None:
        """Write one frame (JSON text)."""
        async with self._send_lock:
            await self._ws.send_text(frame.model_dump_json())

    async def run(self) -> None:
        """Read client frames until disconnect or idle timeout, then stop every task."""
        try:
            while True:
                try:
                    # asyncio.timeout, not wait_for: Python 3.11's wait_for can swallow a
                    # cancellation that arrives as the frame does, and the socket never ends.
                    async with asyncio.timeout(self._settings.ws_idle_timeout_s):
                        message = await self._ws.receive()
                except TimeoutError:
                    if self._tasks:
                        continue
                    log.info("closing idle chat socket of %s", self._robot)
                    await self._ws.close(code=CLOSE_IDLE, reason="idle")
                    return
                if message["type"] == "websocket.disconnect":
                    return
                try:
                    await self._on_message(message)
                except (WebSocketDisconnect, WebSocketDisconnected):
                    return
                except Exception:
                    # A frame must never take the socket (and its requests) down with it.
                    log.exception("chat frame of %s failed", self._robot)
                    await self._error(ErrorCode.INTERNAL, "the gateway failed; see its log")
        finally:
            for task in self._tasks:
                task.cancel()
            await asyncio.gather(*self._tasks, return_exceptions=True)

    async def _on_message(self, message: Message) -> None:
        text = message.get("text")
        if text is None:
            await self._error(ErrorCode.INVALID_REQUEST, "send JSON as text frames, not binary")
            return
        if len(text.encode("utf-8", "surrogatepass")) > self._settings.max_body_bytes:
            await self._error(
                ErrorCode.PAYLOAD_TOO_LARGE,
                f"frames may have at most {self._settings.max_body_bytes} bytes",
            )
            return
        try:
            frame = parse_client_frame(text, self._settings.max_text_length)
        except ApiError as exc:
            await self.send(ErrorFrame(error=exc.info))
            return
        if isinstance(frame, SubmitFrame):
            wait = self._gate.limiter.take(self._identity, time.monotonic())
            if wait:
                refusal = self._gate.limiter.refusal(wait)
                await self.send(ErrorFrame(error=refusal.info, ref=frame.ref))
                return
            self._spawn(self._submit(frame))
        elif isinstance(frame, CancelFrame):
            self._spawn(self._cancel(frame))
        elif isinstance(frame, ResumeFrame):
            self._spawn(self._resume(frame))
        elif isinstance(frame, FollowFrame):
            await self._follow_robot(frame)
        elif self._gate.keys.open:
            # A page still holding a key from when keys were configured: anyone is let in.
            await self.send(AuthenticatedFrame(client=self._identity))
        else:
            await self._error(
                ErrorCode.INVALID_REQUEST, "an auth frame is only taken as the socket's first"
            )

    async def _error(self, code: ErrorCode, message: str) -> None:
        await self.send(ErrorFrame(error=ErrorInfo(code=code, message=message)))

    def _spawn(self, work: Coroutine[Any, Any, None]) -> None:
        task = asyncio.create_task(self._guard(work))
        self._tasks.add(task)
        task.add_done_callback(self._tasks.discard)

    async def _guard(self, work: Coroutine[Any, Any, None]) -> None:
        try:
            await work
        except (WebSocketDisconnect, WebSocketDisconnected):
            log.debug("chat client of %s left while a frame was being sent", self._robot)
        except Exception:
            log.exception("chat task of %s failed", self._robot)
            try:
                await self._error(ErrorCode.INTERNAL, "the gateway failed; see its log")
            except (WebSocketDisconnect, WebSocketDisconnected):
                pass

    def _claim(self, request_id: str) -> object | None:
        """Mark a request as streamed here; None if it is already."""
        if request_id in self._following:
            return None
        claim = self._following[request_id] = object()
        self._seen[request_id] = None
        if len(self._seen) > _SEEN_MAX:
            del self._seen[next(iter(self._seen))]
        return claim

    def _release(self, request_id: str, claim: object) -> None:
        if self._following.get(request_id) is claim:
            del self._following[request_id]

    async def _stream(
        self, subscription: EventSubscription, claim: object, ref: str | None, after: int | None
    ) -> None:
        """Send a followed request's events; a request lost track of gets an error frame."""
        request_id = subscription.request_id
        events = self._client.follow(
            subscription,
            check_s=self._settings.event_check_s,
            retry_s=self._settings.record_retry_s,
            after=after,
        )
        try:
            async for event in events:
                if event.stage.terminal:
                    # Released before it is sent: the client may resume it again once it has it.
                    self._release(request_id, claim)
                await self.send(EventFrame(event=event))
        except ApiError as exc:
            log.warning("lost track of request %s: %s", request_id, exc.info.message)
            await self.send(ErrorFrame(error=exc.info, request_id=request_id, ref=ref))

    def _subscribe(self, request_id: str) -> EventSubscription:
        return self._client.subscribe_events(self._robot, request_id, asyncio.get_running_loop())

    async def _submit(self, frame: SubmitFrame) -> None:
        request_id = uuid.uuid4().hex
        claim = self._claim(request_id)  # a fresh id: never claimed yet
        subscription = self._subscribe(request_id)
        try:
            try:
                reply = await self._client.submit(
                    self._robot,
                    frame.text,
                    request_id,
                    navigate=frame.navigate,
                    answer=frame.answer,
                )
            except ApiError as exc:
                await self.send(ErrorFrame(error=exc.info, ref=frame.ref))
                return
            if reply.intent not in STARTS_REQUEST:
                await self.send(
                    ReplyFrame(
                        intent=reply.intent,
                        text=reply.reply or "",
                        request_id=reply.request_id or None,
                        ref=frame.ref,
                    )
                )
                return
            log.info("chat request %s for %s by %s", request_id, self._robot, self._identity)
            await self.send(
                AcceptedFrame(
                    request_id=request_id, robot=self._robot, text=frame.text, ref=frame.ref
                )
            )
            await self._stream(subscription, claim, frame.ref, after=None)
        finally:
            self._release(request_id, claim)
            subscription.close()

    async def _resume(self, frame: ResumeFrame) -> None:
        claim = self._claim(frame.request_id)
        if claim is None:
            await self.send(
                ErrorFrame(
                    error=ErrorInfo(
                        code=ErrorCode.INVALID_REQUEST,
                        message=f"request {frame.request_id!r} is followed on this socket already",
                    ),
                    request_id=frame.request_id,
                    ref=frame.ref,
                )
            )
            return
        # Subscribed before the record is read: nothing published in between is missed.
        subscription = self._subscribe(frame.request_id)
        try:
            try:
                record = await self._client.record(self._robot, frame.request_id)
            except ApiError as exc:
                await self.send(
                    ErrorFrame(error=exc.info, request_id=frame.request_id, ref=frame.ref)
                )
                return
            await self.send(
                ResumedFrame(
                    request_id=frame.request_id,
                    robot=self._robot,
                    stage=record.stage,
                    seq=frame.seq,
                    ref=frame.ref,
                )
            )
            await self._stream(subscription, claim, frame.ref, after=frame.seq)
        finally:
            self._release(frame.request_id, claim)
            subscription.close()

    async def _follow_robot(self, frame: FollowFrame) -> None:
        if self._follows_robot:
            await self.send(FollowingFrame(robot=self._robot, ref=frame.ref))
            return
        self._follows_robot = True
        # Subscribed before the active request is asked for: a request begun in between
        # is seen on the subscription.
        subscription = self._client.subscribe_robot(self._robot, asyncio.get_running_loop())
        self._spawn(self._watch_robot(subscription, frame.ref))

    async def _watch_robot(self, subscription: EventSubscription, ref: str | None) -> None:
        """Adopt the robot's active request, then each request whose event shows up.

        While no event comes for ``event_check_s`` the robot's active request is asked for
        again: a request whose events were lost (an outage) is still adopted.
        """
        try:
            await self.send(FollowingFrame(robot=self._robot, ref=ref))
            while True:
                try:
                    status = await self._client.status(self._robot)
                except ApiError as exc:
                    log.debug("status of %s out of reach: %s", self._robot, exc)
                    status = None
                if status is not None and status.active_request:
                    self._adopt(status.active_request)
                while payload := await subscription.get(timeout=self._settings.event_check_s):
                    try:
                        event = decode(RequestEvent, payload)
                    except ValidationError as exc:
                        log.warning("dropping an invalid RequestEvent: %s", exc.errors()[:1])
                        continue
                    self._adopt(event.request_id)
        finally:
            subscription.close()

    def _adopt(self, request_id: str) -> None:
        if request_id in self._seen:
            return  # streamed here already, or being streamed
        claim = self._claim(request_id)
        if claim is not None:
            self._spawn(self._stream_adopted(request_id, claim))

    async def _stream_adopted(self, request_id: str, claim: object) -> None:
        # As a resume: subscribed before the record is read, so nothing in between is missed.
        subscription = self._subscribe(request_id)
        try:
            try:
                record = await self._client.record(self._robot, request_id)
            except ApiError as exc:
                log.info("could not follow request %s of %s: %s", request_id, self._robot, exc)
                return
            await self.send(FollowedFrame(record=record))
            if not record.stage.terminal:
                last = record.events[-1].seq if record.events else -1
                await self._stream(subscription, claim, None, after=last)
        finally:
            self._release(request_id, claim)
            subscription.close()

    async def _cancel(self, frame: CancelFrame) -> None:
        try:
            reply = await self._client.cancel(self._robot, frame.request_id)
        except ApiError as exc:
            await self.send(ErrorFrame(error=exc.info, request_id=frame.request_id, ref=frame.ref))
            return
        await self.send(CancelReplyFrame(reply=reply, ref=frame.ref))
