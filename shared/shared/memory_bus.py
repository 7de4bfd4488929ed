"""The ``Bus`` in one process, for unit tests: Zenoh's matching, threads and replies."""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from concurrent.futures import FIRST_COMPLETED, Future, ThreadPoolExecutor, wait
from dataclasses import dataclass, field
from typing import TypeVar

from shared.bus import (
    ZENOH_TIMEOUT_REPLY,
    Cancellation,
    Closeable,
    Query,
    Reply,
    Sample,
    internal_error_reply,
    key_matches,
)

log = logging.getLogger(__name__)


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
