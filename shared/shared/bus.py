"""The ``Bus`` port every service talks through, and an in-memory bus for unit tests.

Services see four verbs — publish, subscribe, serve (a queryable), query — plus liveliness
tokens. ``shared.zenoh_bus.ZenohBus`` implements them on a Zenoh session; ``InMemoryBus`` here
implements the same semantics in one process (key-expression matching included) so cores and
adapters can be tested without a router.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from concurrent.futures import FIRST_COMPLETED, Future, ThreadPoolExecutor, wait
from dataclasses import dataclass, field
from typing import Protocol, TypeVar

import zenoh
from pydantic import BaseModel, ValidationError

from shared.errors import error_of
from shared.messages import ErrorCode, ErrorInfo, ServiceError, decode, encode, encoding_of

log = logging.getLogger(__name__)

M = TypeVar("M", bound=BaseModel)


@dataclass(frozen=True)
class Sample:
    """A publication as received."""

    key: str
    payload: bytes
    attachment: bytes | None = None
    encoding: str | None = None


@dataclass(frozen=True)
class Reply:
    """One reply to a query: a sample when ``ok``, an error payload otherwise."""

    key: str
    payload: bytes
    ok: bool
    attachment: bytes | None = None


class Cancellation:
    """Stops the queries it is given, from any thread: a stopped query returns what it has.

    A request that no longer wants an answer (it was canceled, or preempted) frees its thread
    at once instead of waiting out the query's timeout.
    """

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._cancelled = False
        self._listeners: list[Callable[[], None]] = []

    @property
    def cancelled(self) -> bool:
        """Whether :meth:`cancel` was called."""
        with self._lock:
            return self._cancelled

    def cancel(self) -> None:
        """Stop every query given this cancellation (and any given it later)."""
        with self._lock:
            if self._cancelled:
                return
            self._cancelled = True
            listeners, self._listeners = self._listeners, []
        for listener in listeners:
            listener()

    def on_cancel(self, listener: Callable[[], None]) -> None:
        """Call ``listener`` on :meth:`cancel` (at once if it was already called)."""
        with self._lock:
            if not self._cancelled:
                self._listeners.append(listener)
                return
        listener()


class Query(Protocol):
    """A query being served; answer it with :meth:`reply` or :meth:`reply_err`."""

    @property
    def key(self) -> str: ...
    @property
    def payload(self) -> bytes: ...
    @property
    def attachment(self) -> bytes | None: ...
    def reply(
        self,
        payload: bytes,
        *,
        key: str | None = None,
        attachment: bytes | None = None,
        encoding: str | None = None,
    ) -> None: ...
    def reply_err(self, payload: bytes) -> None: ...


class Closeable(Protocol):
    """Anything declared on the bus: undeclare it with ``close``."""

    def close(self) -> None: ...


class Bus(Protocol):
    """Publish / subscribe / serve / query, as a service sees the network."""

    def publish(
        self,
        key: str,
        payload: bytes,
        *,
        attachment: bytes | None = None,
        encoding: str | None = None,
        reliable: bool = False,
    ) -> None:
        """Publish ``payload`` on ``key``.

        ``reliable``: never dropped, the publisher waits while the network is congested (for
        control messages); otherwise a congested link drops it, as sensor data wants.
        """
        ...

    def subscribe(self, key: str, callback: Callable[[Sample], None]) -> Closeable: ...

    def serve(
        self, key: str, handler: Callable[[Query], None], *, inline: bool = False
    ) -> Closeable:
        """Serve ``key``; ``handler`` runs on a worker thread and the query ends when it returns.

        ``inline``: run it on the thread that received the query instead, which saves a thread
        hand-off per query. Only for a handler that never waits (no query, no sleep, no
        reliable publish, no lock another thread holds across one): it holds up whatever else
        that thread receives.
        """
        ...

    def query(
        self,
        key: str,
        payload: bytes | None = None,
        *,
        attachment: bytes | None = None,
        timeout: float,
        accept_any_key: bool = False,
        cancel: Cancellation | None = None,
    ) -> list[Reply]:
        """Query ``key``; ``accept_any_key`` also takes replies on keys outside it (a cache's).

        ``cancel``: stop waiting when it is cancelled, with the replies received so far.
        """
        ...

    def declare_token(self, key: str) -> Closeable: ...

    def watch_tokens(self, key: str, callback: Callable[[str, bool], None]) -> Closeable:
        """Call ``callback(token_key, alive)`` for each token matching ``key``: those alive now
        (``True``), then each one declared (``True``) or gone (``False``, also when its
        process dies or loses the router)."""
        ...

    def alive(self, key: str, *, timeout: float) -> list[str]:
        """Return the keys of live tokens matching ``key``."""
        ...

    def close(self) -> None: ...


# ---------------------------------------------------------------- typed helpers


ZENOH_TIMEOUT_REPLY = "Timeout"
"""The error reply Zenoh itself gives a query whose queryable did not answer in time."""


class BusError(Exception):
    """A query failed: nobody answered, the answer was an error, or it did not validate."""

    def __init__(self, error: ErrorInfo, *, timed_out: bool = False) -> None:
        super().__init__(error.message)
        self.error = error
        self.timed_out = timed_out
        """Nobody answered within the query's timeout (rather than: nobody was there)."""


def publish_model(bus: Bus, key: str, message: BaseModel, *, reliable: bool = True) -> None:
    """Publish a message as JSON with its schema-named encoding, by default reliably.

    ``reliable=False`` for a message the next one supersedes (progress, a pose), which may be
    dropped rather than make the publisher wait.
    """
    bus.publish(key, encode(message), encoding=encoding_of(type(message)), reliable=reliable)


def reply_model(query: Query, message: BaseModel, *, key: str | None = None) -> None:
    """Answer a query with a message."""
    query.reply(encode(message), key=key, encoding=encoding_of(type(message)))


def reply_error(query: Query, code: ErrorCode, message: str) -> None:
    """Answer a query with a :class:`ServiceError`."""
    query.reply_err(encode(ServiceError(error=ErrorInfo(code=code, message=message))))


def internal_error_reply() -> bytes:
    """The error a query gets when its handler raised (the details stay in the server's log)."""
    return encode(ServiceError(error=ErrorInfo(code=ErrorCode.INTERNAL, message="internal error")))


def query_model(
    bus: Bus,
    key: str,
    reply_type: type[M],
    payload: bytes | None = None,
    *,
    attachment: bytes | None = None,
    timeout: float,
    service: str,
    cancel: Cancellation | None = None,
) -> M:
    """Query ``key`` and return the first reply as ``reply_type``, or raise :class:`BusError`.

    No answer raises ``service_unavailable``; :attr:`BusError.timed_out` tells a query that
    ran out of time from one whose answerer was missing or went away (Zenoh ends such a query
    as soon as the router knows) — they call for different words to the user.
    """
    started = time.monotonic()
    replies = bus.query(key, payload, attachment=attachment, timeout=timeout, cancel=cancel)
    if not replies:
        elapsed = time.monotonic() - started
        if cancel is not None and cancel.cancelled:
            raise BusError(
                ErrorInfo(
                    code=ErrorCode.SERVICE_UNAVAILABLE, message=f"the {service} query was abandoned"
                ),
            )
        timed_out = elapsed >= timeout * 0.95
        raise BusError(
            ErrorInfo(
                code=ErrorCode.SERVICE_UNAVAILABLE,
                message=f"{service} did not answer within {timeout:g} s"
                if timed_out
                else f"no {service} answered: none is running, or it stopped while answering",
            ),
            timed_out=timed_out,
        )
    first = replies[0]
    if not first.ok:
        if first.payload == ZENOH_TIMEOUT_REPLY.encode():
            # A queryable that was alive but did not answer in time: Zenoh's own error.
            raise BusError(
                ErrorInfo(
                    code=ErrorCode.SERVICE_UNAVAILABLE,
                    message=f"{service} did not answer within {timeout:g} s",
                ),
                timed_out=True,
            )
        raise BusError(error_of(first.payload, service))
    try:
        return decode(reply_type, first.payload)
    except ValidationError as exc:
        raise BusError(
            ErrorInfo(
                code=ErrorCode.INTERNAL,
                message=f"{service} sent an invalid {reply_type.__name__}: {exc.errors()[:1]}",
            )
        ) from None


def latched_cache_key(key: str) -> str:
    """Return where zenoh-ext's AdvancedPublisher caches ``key`` (the bridge's latch)."""
    return f"{key}/@adv/pub/**"


def fetch_latched(bus: Bus, key: str, *, timeout: float) -> list[Reply]:
    """Return the latest samples of a latched (transient-local) topic, wherever they are kept.

    zenoh-bridge-ros2dds keeps a robot's latched topics in an AdvancedPublisher cache that only
    answers on ``<key>/@adv/pub/**`` with replies on the topic's own key; the simulator (and a
    plain publication cache) answers on the key itself. Ask the key first, then the cache.
    """
    replies = [r for r in bus.query(key, timeout=timeout) if r.ok]
    if replies:
        return replies
    cached = bus.query(latched_cache_key(key), timeout=timeout, accept_any_key=True)
    return [r for r in cached if r.ok and key_matches(key, r.key)]


# ---------------------------------------------------------------- in-memory bus


def key_matches(pattern: str, key: str) -> bool:
    """Whether two key expressions intersect (Zenoh's own rules)."""
    return bool(zenoh.KeyExpr(pattern).intersects(zenoh.KeyExpr(key)))


@dataclass
class _Handle:
    on_close: Callable[[], None]
    closed: bool = False

    def close(self) -> None:
        if not self.closed:
            self.closed = True
            self.on_close()


@dataclass
class _MemoryQuery:
    key: str
    payload: bytes
    attachment: bytes | None
    reply_key: str
    replies: list[Reply] = field(default_factory=list)

    def reply(
        self,
        payload: bytes,
        *,
        key: str | None = None,
        attachment: bytes | None = None,
        encoding: str | None = None,
    ) -> None:
        self.replies.append(
            Reply(key=key or self.reply_key, payload=payload, ok=True, attachment=attachment)
        )

    def reply_err(self, payload: bytes) -> None:
        self.replies.append(Reply(key=self.key, payload=payload, ok=False))


@dataclass(frozen=True)
class _Queryable:
    key: str
    handler: Callable[[Query], None]
    inline: bool


class InMemoryBus:
    """A process-local bus with Zenoh's matching rules.

    Threads as on a Zenoh session delivering to itself: a subscriber callback and an ``inline``
    handler run on the publisher's or querier's thread, any other handler on a worker.
    """

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._subs: list[tuple[str, Callable[[Sample], None]]] = []
        self._queryables: list[_Queryable] = []
        self._tokens: list[str] = []
        self._watchers: list[tuple[str, Callable[[str, bool], None]]] = []
        self._pool = ThreadPoolExecutor(max_workers=8, thread_name_prefix="membus")

    def publish(
        self,
        key: str,
        payload: bytes,
        *,
        attachment: bytes | None = None,
        encoding: str | None = None,
        reliable: bool = False,
    ) -> None:
        # Delivered synchronously: never dropped, reliable or not.
        with self._lock:
            targets = [cb for pattern, cb in self._subs if key_matches(pattern, key)]
        sample = Sample(key=key, payload=payload, attachment=attachment, encoding=encoding)
        for callback in targets:
            callback(sample)

    def subscribe(self, key: str, callback: Callable[[Sample], None]) -> Closeable:
        entry = (key, callback)
        with self._lock:
            self._subs.append(entry)
        return _Handle(lambda: self._remove(self._subs, entry))

    def serve(
        self, key: str, handler: Callable[[Query], None], *, inline: bool = False
    ) -> Closeable:
        entry = _Queryable(key, handler, inline)
        with self._lock:
            self._queryables.append(entry)
        return _Handle(lambda: self._remove(self._queryables, entry))

    def query(
        self,
        key: str,
        payload: bytes | None = None,
        *,
        attachment: bytes | None = None,
        timeout: float,
        accept_any_key: bool = False,
        cancel: Cancellation | None = None,
    ) -> list[Reply]:
        with self._lock:
            matched = [q for q in self._queryables if key_matches(q.key, key)]
        # Like Zenoh's best-matching target: a queryable on exactly this key answers alone.
        complete = [q for q in matched if q.key == key]
        if complete:
            matched = complete[:1]
        # Like ZenohBus: a queryable on a concrete key answers on that key.
        queries = [
            _MemoryQuery(
                key=key,
                payload=payload or b"",
                attachment=attachment,
                reply_key=key if "*" in q.key or "$" in q.key else q.key,
            )
            for q in matched
        ]
        futures: list[Future[None] | None] = [
            None if q.inline else self._pool.submit(q.handler, query)
            for q, query in zip(matched, queries, strict=True)
        ]
        for q, query in zip(matched, queries, strict=True):
            if q.inline:
                try:
                    q.handler(query)
                except Exception:
                    log.exception("in-memory queryable failed on %s", key)
                    query.reply_err(internal_error_reply())
        stopped: Future[None] = Future()
        if cancel is not None:
            cancel.on_cancel(lambda: stopped.set_result(None))
        deadline = time.monotonic() + timeout
        replies: list[Reply] = []
        unanswered = False
        for fut, query in zip(futures, queries, strict=True):
            if fut is not None:
                left = max(0.0, deadline - time.monotonic())
                wait([fut, stopped], timeout=left, return_when=FIRST_COMPLETED)
                if not fut.done():
                    unanswered = True  # what the others answered still counts
                    continue
                if (error := fut.exception()) is not None:
                    log.error("in-memory queryable failed on %s", key, exc_info=error)
                    query.reply_err(internal_error_reply())
            replies.extend(query.replies)
        if unanswered and not stopped.done():
            # Zenoh ends a query that a queryable left unanswered with one error reply.
            replies.append(Reply(key=key, payload=ZENOH_TIMEOUT_REPLY.encode(), ok=False))
        return replies

    def declare_token(self, key: str) -> Closeable:
        with self._lock:
            self._tokens.append(key)
        self._notify(key, alive=True)

        def undeclare() -> None:
            with self._lock:
                if key not in self._tokens:
                    return
                self._tokens.remove(key)
            self._notify(key, alive=False)

        return _Handle(undeclare)

    def watch_tokens(self, key: str, callback: Callable[[str, bool], None]) -> Closeable:
        entry = (key, callback)
        with self._lock:
            self._watchers.append(entry)
            present = [t for t in self._tokens if key_matches(key, t)]
        for token in present:
            callback(token, True)
        return _Handle(lambda: self._remove(self._watchers, entry))

    def _notify(self, token: str, *, alive: bool) -> None:
        with self._lock:
            targets = [cb for pattern, cb in self._watchers if key_matches(pattern, token)]
        for callback in targets:
            callback(token, alive)

    def alive(self, key: str, *, timeout: float) -> list[str]:
        with self._lock:
            return [t for t in self._tokens if key_matches(key, t)]

    def close(self) -> None:
        self._pool.shutdown(wait=False, cancel_futures=True)

    def _remove(self, items: list[_T], item: _T) -> None:
        with self._lock:
            if item in items:
                items.remove(item)


_T = TypeVar("_T")
