"""The ``Bus`` port every service talks through, and the typed helpers on top of it.

Services see four verbs — publish, subscribe, serve (a queryable), query — plus liveliness
tokens. ``shared.zenoh_bus.ZenohBus`` implements them on a Zenoh session;
``shared.memory_bus.InMemoryBus`` implements the same semantics in one process (key-expression
matching included) so cores and adapters can be tested without a router.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol, TypeVar

import zenoh
from pydantic import BaseModel, ValidationError

from shared.errors import error_of
from shared.messages import ErrorCode, ErrorInfo, ServiceError, decode, encode, encoding_of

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


def key_matches(pattern: str, key: str) -> bool:
    """Whether two key expressions intersect (Zenoh's own rules)."""
    return bool(zenoh.KeyExpr(pattern).intersects(zenoh.KeyExpr(key)))
