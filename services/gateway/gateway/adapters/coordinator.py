"""The coordinator as the gateway sees it: async calls over the bus, failures as ``ApiError``.

Bus calls block (a Zenoh ``get`` waits for its replies), so they run in worker threads via
``asyncio.to_thread``, each bounded by the query timeout. Subscription callbacks arrive on the
bus's own threads and are handed to the event loop with ``call_soon_threadsafe``.

Request events come through one subscription per robot (:class:`EventHub`), held while any
request of that robot is followed here: a subscription per request would be declared to, and
undeclared from, every Zenoh session in the system for each chat message.
"""

from __future__ import annotations

import asyncio
import logging
import threading
import time
from collections.abc import AsyncIterator
from typing import TypeVar

from pydantic import BaseModel, ValidationError

from gateway.core import ApiError, EventSequencer
from shared import keys
from shared.bus import Bus, Closeable, Reply, Sample
from shared.messages import (
    CancelReply,
    ErrorCode,
    ErrorInfo,
    RequestEvent,
    RequestRecord,
    RobotStatus,
    ServiceError,
    SubmitReply,
    SubmitRequest,
    decode,
    encode,
)

log = logging.getLogger(__name__)

M = TypeVar("M", bound=BaseModel)

COORDINATOR = "coordinator"
# Far above the events of one request (Nav2 feedback for minutes); beyond it the record fills in.
_EVENT_QUEUE_MAX = 10_000


def _error_of(reply: Reply) -> ErrorInfo:
    try:
        return decode(ServiceError, reply.payload).error
    except ValidationError:
        text = reply.payload.decode(errors="replace")[:200]
        return ErrorInfo(code=ErrorCode.INTERNAL, message=f"the coordinator failed: {text}")


def _first(replies: list[Reply], model: type[M]) -> M:
    """Return the first successful reply as ``model``, or raise the first error reply."""
    reply = next((r for r in replies if r.ok), replies[0])
    if not reply.ok:
        raise ApiError.from_info(_error_of(reply))
    try:
        return decode(model, reply.payload)
    except ValidationError as exc:
        raise ApiError(
            ErrorCode.INTERNAL,
            f"the coordinator sent an invalid {model.__name__}: {exc.errors()[:1]}",
            status=502,
        ) from None


class CoordinatorClient:
    """Ask the coordinator over the bus; every call is bounded by ``timeout`` seconds."""

    def __init__(self, bus: Bus, *, timeout: float) -> None:
        self._bus = bus
        self.timeout = timeout
        self._events = EventHub(bus)

    async def _query(self, key: str, payload: bytes | None = None) -> tuple[list[Reply], bool]:
        """Return the replies and whether the query ran into its timeout."""
        start = time.monotonic()
        replies = await asyncio.to_thread(self._bus.query, key, payload, timeout=self.timeout)
        # A query with no matching queryable ends at once; only a silent one waits it out.
        return replies, time.monotonic() - start >= self.timeout

    async def coordinators(self) -> int:
        """Count live coordinator instances (liveliness tokens)."""
        tokens = await asyncio.to_thread(
            self._bus.alive, keys.alive(COORDINATOR), timeout=self.timeout
        )
        return len(set(tokens))

    async def _explain_silence(
        self, robot: str, what: str, timed_out: bool, otherwise: ApiError
    ) -> ApiError:
        """Say why nobody answered a query about ``robot``."""
        if await self.coordinators() == 0:
            return ApiError(ErrorCode.SERVICE_UNAVAILABLE, "no coordinator is running")
        if timed_out:
            return ApiError(
                ErrorCode.TIMEOUT,
                f"the coordinator did not answer {what} within {self.timeout:g} s",
            )
        if await self.status(robot) is None:
            return ApiError(ErrorCode.UNKNOWN_ROBOT, f"no robot named {robot!r}")
        return otherwise

    async def robots(self) -> list[RobotStatus]:
        """Return the status of every robot a coordinator serves, sorted by name."""
        replies, _ = await self._query(keys.robot_status())
        found: dict[str, RobotStatus] = {}
        for reply in replies:
            if not reply.ok:
                log.warning("robot status query answered with an error: %s", _error_of(reply))
                continue
            try:
                status = decode(RobotStatus, reply.payload)
            except ValidationError as exc:
                log.warning("invalid RobotStatus from %s: %s", reply.key, exc.errors()[:1])
                continue
            found.setdefault(status.robot, status)
        if not found and await self.coordinators() == 0:
            raise ApiError(ErrorCode.SERVICE_UNAVAILABLE, "no coordinator is running")
        return [found[name] for name in sorted(found)]

    async def status(self, robot: str) -> RobotStatus | None:
        """Return one robot's status, or None when no coordinator answers for it."""
        replies, _ = await self._query(keys.robot_status(robot))
        return _first(replies, RobotStatus) if replies else None

    async def require_robot(self, robot: str) -> RobotStatus:
        """Return one robot's status, or raise 404 ``unknown_robot`` / 503 / 504."""
        replies, timed_out = await self._query(keys.robot_status(robot))
        if replies:
            return _first(replies, RobotStatus)
        if await self.coordinators() == 0:
            raise ApiError(ErrorCode.SERVICE_UNAVAILABLE, "no coordinator is running")
        if timed_out:
            raise ApiError(
                ErrorCode.TIMEOUT,
                f"the coordinator did not answer for robot {robot!r} within {self.timeout:g} s",
            )
        raise ApiError(ErrorCode.UNKNOWN_ROBOT, f"no robot named {robot!r}")

    async def submit(
        self, robot: str, text: str, request_id: str, *, navigate: bool = True
    ) -> SubmitReply:
        """Submit a request with a gateway-made id; raise unless the coordinator accepted it."""
        message = SubmitRequest(text=text, request_id=request_id, navigate=navigate)
        replies, timed_out = await self._query(keys.requests(robot), encode(message))
        if not replies:
            raise await self._explain_silence(
                robot,
                "the submission",
                timed_out,
                ApiError(
                    ErrorCode.SERVICE_UNAVAILABLE,
                    f"no coordinator takes requests for robot {robot!r}",
                ),
            )
        reply = _first(replies, SubmitReply)
        if not reply.accepted:
            raise ApiError.from_info(
                reply.error
                or ErrorInfo(
                    code=ErrorCode.INTERNAL,
                    message="the coordinator refused the request without saying why",
                )
            )
        if reply.request_id != request_id:
            raise ApiError(
                ErrorCode.INTERNAL,
                f"the coordinator accepted {reply.request_id!r} instead of {request_id!r}",
                status=502,
            )
        return reply

    async def record(self, robot: str, request_id: str) -> RequestRecord:
        """Return everything known about one request (404 ``unknown_request`` if nothing)."""
        replies, timed_out = await self._query(keys.request(robot, request_id))
        if not replies:
            raise await self._explain_silence(
                robot, "for the request", timed_out, _unknown_request(robot, request_id)
            )
        return _first(replies, RequestRecord)

    async def cancel(self, robot: str, request_id: str) -> CancelReply:
        """Ask the coordinator to cancel one request."""
        replies, timed_out = await self._query(keys.request_cancel(robot, request_id))
        if not replies:
            raise await self._explain_silence(
                robot, "the cancel", timed_out, _unknown_request(robot, request_id)
            )
        return _first(replies, CancelReply)

    def subscribe_events(
        self, robot: str, request_id: str, loop: asyncio.AbstractEventLoop
    ) -> EventSubscription:
        """Start receiving one request's events (before submitting it, so none is missed)."""
        return EventSubscription(self._events, robot, request_id, loop)

    async def follow(
        self, subscription: EventSubscription, *, check_s: float
    ) -> AsyncIterator[RequestEvent]:
        """Yield a request's events in ``seq`` order, without duplicates, up to the terminal one.

        When no next event arrives for ``check_s`` (silence, or a gap from a lost event), the
        request record is fetched and its events fill in; failures raise ``ApiError``.
        """
        sequencer = EventSequencer(subscription.request_id)
        loop = asyncio.get_running_loop()
        deadline = loop.time() + check_s
        while not sequencer.finished:
            payload = await subscription.get(timeout=max(0.0, deadline - loop.time()))
            if payload is None:
                record = await self.record(subscription.robot, subscription.request_id)
                ready = [e for event in record.events for e in sequencer.push(event)]
                if record.stage.terminal and not sequencer.finished:
                    raise ApiError(
                        ErrorCode.INTERNAL,
                        f"the coordinator's record of {record.request_id!r} ended "
                        f"({record.stage}) without its terminal event",
                        status=502,
                    )
                deadline = loop.time() + check_s
            else:
                try:
                    event = decode(RequestEvent, payload)
                except ValidationError as exc:
                    log.warning("dropping an invalid RequestEvent: %s", exc.errors()[:1])
                    continue
                ready = sequencer.push(event)
                if ready:
                    deadline = loop.time() + check_s
            for event in ready:
                yield event


def _unknown_request(robot: str, request_id: str) -> ApiError:
    return ApiError(ErrorCode.UNKNOWN_REQUEST, f"robot {robot!r} has no request {request_id!r}")


class EventHub:
    """Each robot's request events from one subscription, handed to the requests followed."""

    def __init__(self, bus: Bus) -> None:
        self._bus = bus
        self._lock = threading.Lock()
        self._followed: dict[tuple[str, str], EventSubscription] = {}
        self._robots: dict[str, tuple[Closeable | None, int]] = {}
        """Per robot: its subscription (None while being declared) and how many of its
        requests are followed."""

    def follow(self, subscription: EventSubscription) -> None:
        """Deliver ``subscription``'s request's events to it until :meth:`unfollow`.

        Raises ``ValueError`` if that request is followed here already.
        """
        robot, key = subscription.robot, (subscription.robot, subscription.request_id)
        with self._lock:
            if key in self._followed:
                raise ValueError(f"request {key[1]!r} of {robot!r} is followed already")
            self._followed[key] = subscription
            handle, count = self._robots.get(robot, (None, 0))
            self._robots[robot] = (handle, count + 1)
            if count:
                return  # subscribed, or its first follower is declaring the subscription
        # Declared outside the lock: Zenoh's threads take it to deliver samples meanwhile.
        try:
            handle = self._bus.subscribe(
                keys.request_events(robot), lambda sample: self._deliver(robot, sample)
            )
        except BaseException:
            self.unfollow(subscription)
            raise
        with self._lock:
            entry = self._robots.get(robot)
            if entry is not None and entry[0] is None:
                self._robots[robot] = (handle, entry[1])
                return
        # Every follower left while it was being declared (or a newer one declared its own).
        handle.close()

    def unfollow(self, subscription: EventSubscription) -> None:
        """Stop delivering; the robot's subscription ends with its last followed request."""
        robot, closing = subscription.robot, None
        key = (robot, subscription.request_id)
        with self._lock:
            if self._followed.get(key) is not subscription:
                return  # closed already
            del self._followed[key]
            handle, count = self._robots[robot]
            if count == 1:
                del self._robots[robot]
                closing = handle
            else:
                self._robots[robot] = (handle, count - 1)
        if closing is not None:
            closing.close()

    def _deliver(self, robot: str, sample: Sample) -> None:
        try:
            request_id = keys.event_request_id(sample.key)
        except ValueError:
            log.warning("dropping an event on an unexpected key %r", sample.key)
            return
        with self._lock:
            subscription = self._followed.get((robot, request_id))
        if subscription is not None:  # else a request nobody here follows (another app's)
            subscription.on_sample(sample)


class EventSubscription:
    """One request's events, bridged from the bus's threads into an asyncio queue."""

    def __init__(
        self, hub: EventHub, robot: str, request_id: str, loop: asyncio.AbstractEventLoop
    ) -> None:
        self.robot = robot
        self.request_id = request_id
        self._loop = loop
        self._queue: asyncio.Queue[bytes] = asyncio.Queue(maxsize=_EVENT_QUEUE_MAX)
        self._hub = hub
        hub.follow(self)

    def on_sample(self, sample: Sample) -> None:
        """Take one event sample (called on a bus thread)."""
        # Runs on a bus thread: only the loop may touch the queue.
        try:
            self._loop.call_soon_threadsafe(self._enqueue, sample.payload)
        except RuntimeError:  # the loop is closed: nobody listens any more
            log.debug("event for %s after its loop closed", self.request_id)

    def _enqueue(self, payload: bytes) -> None:
        try:
            self._queue.put_nowait(payload)
        except asyncio.QueueFull:
            log.warning("event queue of %s is full; the record will fill in", self.request_id)

    async def get(self, *, timeout: float) -> bytes | None:
        """Return the next raw event, or None after ``timeout`` seconds without one."""
        try:
            return await asyncio.wait_for(self._queue.get(), timeout)
        except TimeoutError:
            return None

    def close(self) -> None:
        """Stop receiving events."""
        self._hub.unfollow(self)
