"""The coordinator as the gateway sees it: async calls over the bus, failures as ``ApiError``.

Bus calls block (a Zenoh ``get`` waits for its replies), so they run in worker threads via
``asyncio.to_thread``, each bounded by the query timeout. Subscription callbacks arrive on the
bus's own threads and are handed to the event loop with ``call_soon_threadsafe``.

Request events come through one subscription per robot (:class:`EventHub`), held while any
request of that robot is followed here: a subscription per request would be declared to, and
undeclared from, every Zenoh session in the system for each chat message.

Publications can be lost (a router outage, a full queue); the coordinator's record of a request
is the truth. A followed request whose next event does not come is completed from its record,
asked again while the coordinator is out of reach, and after such a gap the robot's
subscription is declared anew.
"""

from __future__ import annotations

import asyncio
import logging
import threading
import time
from collections.abc import AsyncIterator
from typing import TypeVar

from pydantic import BaseModel, ValidationError

from gateway.core.errors import ApiError
from gateway.core.frames import STARTS_REQUEST, EventSequencer
from gateway.core.health import Health, assess_health
from shared import keys
from shared.bus import ZENOH_TIMEOUT_REPLY, Bus, Closeable, Reply, Sample
from shared.errors import error_of
from shared.messages import (
    CancelReply,
    ErrorCode,
    ErrorInfo,
    HistoryQuery,
    MemoryQuery,
    MemorySnapshot,
    RememberedObject,
    RequestEvent,
    RequestPage,
    RequestRecord,
    RobotStatus,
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


def _first(replies: list[Reply], model: type[M]) -> M:
    """Return the first successful reply as ``model``, or raise the first error reply."""
    reply = next((r for r in replies if r.ok), replies[0])
    if not reply.ok:
        raise ApiError.from_info(error_of(reply.payload, "the coordinator"))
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
        """Return the replies and whether the query ran into its timeout.

        Zenoh's own error for a queryable that did not answer in time is not a reply: it says
        the coordinator was silent, not that it failed.
        """
        start = time.monotonic()
        replies = await asyncio.to_thread(self._bus.query, key, payload, timeout=self.timeout)
        answers = [r for r in replies if r.ok or r.payload != ZENOH_TIMEOUT_REPLY.encode()]
        # A query with no matching queryable ends at once; only a silent one waits it out.
        return answers, len(answers) < len(replies) or time.monotonic() - start >= self.timeout

    async def coordinators(self) -> int:
        """Count live coordinator instances (liveliness tokens)."""
        tokens = await asyncio.to_thread(
            self._bus.alive, keys.alive(COORDINATOR), timeout=self.timeout
        )
        return len(set(tokens))

    async def health(self) -> Health:
        """Ask which services are alive and how each robot is, at once."""
        tokens, (replies, _) = await asyncio.gather(
            asyncio.to_thread(self._bus.alive, keys.alive(keys.ANY), timeout=self.timeout),
            self._query(keys.robot_status()),
        )
        return assess_health(tokens, self._statuses(replies))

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
        found = self._statuses(replies)
        if not found and await self.coordinators() == 0:
            raise ApiError(ErrorCode.SERVICE_UNAVAILABLE, "no coordinator is running")
        return found

    @staticmethod
    def _statuses(replies: list[Reply]) -> list[RobotStatus]:
        """Return the valid statuses among ``replies``, one per robot, sorted by robot."""
        found: dict[str, RobotStatus] = {}
        for reply in replies:
            if not reply.ok:
                log.warning(
                    "robot status query answered with an error: %s",
                    error_of(reply.payload, "the coordinator"),
                )
                continue
            try:
                status = decode(RobotStatus, reply.payload)
            except ValidationError as exc:
                log.warning("invalid RobotStatus from %s: %s", reply.key, exc.errors()[:1])
                continue
            found.setdefault(status.robot, status)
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
        self,
        robot: str,
        text: str,
        request_id: str,
        *,
        navigate: bool = True,
        answer: tuple[str, int] | None = None,
    ) -> SubmitReply:
        """Submit a request with a gateway-made id (``answer``: a button's answer to a request's
        question); raise unless the coordinator accepted it.

        A message that starts no request is answered in the reply (``intent``, ``reply``), whose
        ``request_id`` is then the request it acted on."""
        answer_to, option = answer if answer is not None else (None, None)
        message = SubmitRequest(
            text=text, request_id=request_id, navigate=navigate, answer_to=answer_to, option=option
        )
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
        if reply.intent in STARTS_REQUEST and reply.request_id != request_id:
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

    async def history(self, robot: str, *, limit: int, before: float | None = None) -> RequestPage:
        """Return a page of the robot's requests from the coordinator's journal, newest first."""
        query = HistoryQuery(limit=limit, before=before)
        replies, timed_out = await self._query(keys.request_history(robot), encode(query))
        if not replies:
            raise await self._explain_silence(
                robot,
                "for the history",
                timed_out,
                ApiError(
                    ErrorCode.SERVICE_UNAVAILABLE,
                    f"no coordinator keeps a history for robot {robot!r}",
                ),
            )
        return _first(replies, RequestPage)

    async def remembered(self, robot: str) -> list[RememberedObject]:
        """Return the objects the coordinator remembers for the robot's site (none if no
        coordinator answers)."""
        replies, _ = await self._query(keys.memory(), encode(MemoryQuery(robot=robot)))
        return _first(replies, MemorySnapshot).objects if replies else []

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

    def subscribe_robot(self, robot: str, loop: asyncio.AbstractEventLoop) -> EventSubscription:
        """Start receiving the events of every request of ``robot``, whoever made it."""
        return EventSubscription(self._events, robot, keys.ANY, loop)

    async def follow(
        self,
        subscription: EventSubscription,
        *,
        check_s: float,
        retry_s: float,
        after: int | None = None,
    ) -> AsyncIterator[RequestEvent]:
        """Yield a request's events in order, once each, up to the terminal one.

        ``after``: resume after this seq (-1: from the first event) with the record at once;
        None: a request just submitted, whose events are all still to come.

        When no next event arrives for ``check_s`` (silence, or a gap from a lost event), the
        request record is fetched and its events fill in. While the record is out of reach (no
        coordinator, a timeout: a router outage, a restart) it is asked again every ``check_s``
        for up to ``retry_s``; then, or on any other failure, ``ApiError`` is raised.
        """
        robot, request_id = subscription.robot, subscription.request_id
        sequencer = EventSequencer(request_id, after=-1 if after is None else after)
        loop = asyncio.get_running_loop()
        deadline = loop.time() + (check_s if after is None else 0.0)
        out_of_reach_since: float | None = None
        while not sequencer.finished:
            payload = await subscription.get(timeout=max(0.0, deadline - loop.time()))
            deadline = loop.time() + check_s
            if payload is not None:
                try:
                    event = decode(RequestEvent, payload)
                except ValidationError as exc:
                    log.warning("dropping an invalid RequestEvent: %s", exc.errors()[:1])
                    continue
                for ready in sequencer.push(event):
                    yield ready
                continue
            try:
                record = await self.record(robot, request_id)
            except ApiError as exc:
                if exc.status not in (503, 504):
                    raise
                now = loop.time()
                if out_of_reach_since is None:
                    log.info("record of %s out of reach (%s); asking again", request_id, exc)
                    out_of_reach_since = now
                if now - out_of_reach_since >= retry_s:
                    raise ApiError(
                        exc.info.code,
                        f"the record of {request_id!r} stayed out of reach for {retry_s:g} s "
                        f"({exc.info.message}); resume the request later",
                        status=exc.status,
                    ) from None
                continue
            filled = [e for event in record.events for e in sequencer.push(event)]
            if out_of_reach_since is not None or filled:
                # Events went missing: the robot's subscription may not have survived.
                await asyncio.to_thread(self._events.resubscribe, robot)
                out_of_reach_since = None
            for ready in filled:
                yield ready
            if record.stage.terminal and not sequencer.finished:
                last = record.events[-1].seq if record.events else -1
                if last <= sequencer.last_seq:
                    return  # the client had the terminal event already
                raise ApiError(
                    ErrorCode.INTERNAL,
                    f"the coordinator's record of {record.request_id!r} ended "
                    f"({record.stage}) without its terminal event",
                    status=502,
                )


def _unknown_request(robot: str, request_id: str) -> ApiError:
    return ApiError(ErrorCode.UNKNOWN_REQUEST, f"robot {robot!r} has no request {request_id!r}")


class EventHub:
    """Each robot's request events from one subscription, handed to the requests followed.

    A request may be followed by several subscriptions at once (two sockets resuming it); a
    subscription for request ``*`` gets every request's events of its robot.
    """

    def __init__(self, bus: Bus) -> None:
        self._bus = bus
        self._lock = threading.Lock()
        self._followed: dict[tuple[str, str], set[EventSubscription]] = {}
        self._robots: dict[str, tuple[Closeable | None, int]] = {}
        """Per robot: its subscription (None while being declared) and how many followers its
        requests have."""

    def _subscribe(self, robot: str) -> Closeable:
        return self._bus.subscribe(
            keys.request_events(robot), lambda sample: self._deliver(robot, sample)
        )

    def follow(self, subscription: EventSubscription) -> None:
        """Deliver ``subscription``'s request's events to it until :meth:`unfollow`."""
        robot, key = subscription.robot, (subscription.robot, subscription.request_id)
        with self._lock:
            self._followed.setdefault(key, set()).add(subscription)
            handle, count = self._robots.get(robot, (None, 0))
            self._robots[robot] = (handle, count + 1)
            if count:
                return  # subscribed, or its first follower is declaring the subscription
        # Declared outside the lock: Zenoh's threads take it to deliver samples meanwhile.
        try:
            handle = self._subscribe(robot)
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

    def resubscribe(self, robot: str) -> None:
        """Declare the robot's subscription anew (after an outage may have cost it)."""
        with self._lock:
            entry = self._robots.get(robot)
        if entry is None or entry[0] is None:
            return  # nobody follows the robot, or its subscription is being declared
        fresh = self._subscribe(robot)
        with self._lock:
            current = self._robots.get(robot)
            if current is not None and current[0] is entry[0]:
                self._robots[robot] = (fresh, current[1])
                stale: Closeable = entry[0]
            else:
                stale = fresh  # its followers left, or another resubscribe won
        # Both were declared for a moment: a duplicate event is dropped by seq.
        stale.close()

    def unfollow(self, subscription: EventSubscription) -> None:
        """Stop delivering; the robot's subscription ends with its last follower."""
        robot, closing = subscription.robot, None
        key = (robot, subscription.request_id)
        with self._lock:
            followers = self._followed.get(key)
            if followers is None or subscription not in followers:
                return  # closed already
            followers.discard(subscription)
            if not followers:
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
            log.warning("dropping an event on an unexpected key %r", sample.key[:200])
            return
        with self._lock:
            followers = [
                *self._followed.get((robot, request_id), ()),
                *self._followed.get((robot, keys.ANY), ()),
            ]
        for subscription in followers:  # none: a request nobody here follows (another app's)
            subscription.on_sample(sample)


class EventSubscription:
    """One request's events (``*``: every request's), bridged from the bus's threads into an
    asyncio queue."""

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
        if not self._queue.empty():
            return self._queue.get_nowait()
        try:
            async with asyncio.timeout(timeout):  # not wait_for: see ChatSession.run
                return await self._queue.get()
        except TimeoutError:
            return None

    def close(self) -> None:
        """Stop receiving events."""
        self._hub.unfollow(self)
