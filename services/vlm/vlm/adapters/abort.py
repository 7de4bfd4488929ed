"""Abandoning a call from another thread: an ``Abort`` token and a deadline watchdog.

A locate can be abandoned while its thread waits for a slot, sleeps between retries or is
blocked in a socket read: its request was cancelled, its deadline passed, or the client is
closing. ``Abort.fire`` records the first reason and runs the hooks the call registered for
the step it is in (wake the slot wait, shut the socket down), so the call ends at once
instead of at its next timeout. ``Deadlines`` fires each call's token when its time is up,
from one thread for all calls.
"""

from __future__ import annotations

import heapq
import itertools
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from enum import StrEnum


class AbortReason(StrEnum):
    """Why a call was abandoned."""

    CANCELED = "canceled"
    """Its request no longer wants the answer."""
    DEADLINE = "deadline"
    """It ran out of time."""
    CLOSED = "closed"
    """The client is closing."""


class Abort:
    """A one-shot signal that a call should stop; thread-safe."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._fired = threading.Event()
        self._reason: AbortReason | None = None
        self._hooks: dict[int, Callable[[], None]] = {}
        self._ids = itertools.count()

    @property
    def reason(self) -> AbortReason | None:
        """Return why the call was abandoned, or None while it was not."""
        return self._reason

    def fire(self, reason: AbortReason) -> bool:
        """Abandon the call for ``reason``; return False if it already was (the first reason
        stands)."""
        with self._lock:
            if self._reason is not None:
                return False
            self._reason = reason
            self._fired.set()
            # Under the lock: a hook never runs after ``hooked`` returned, so it cannot touch a
            # socket its owner has closed since.
            for hook in self._hooks.values():
                hook()
            self._hooks.clear()
        return True

    def wait(self, timeout: float) -> bool:
        """Sleep up to ``timeout`` s; return True as soon as the call is abandoned."""
        return self._fired.wait(timeout)

    @contextmanager
    def hooked(self, hook: Callable[[], None]) -> Iterator[None]:
        """Run ``hook`` if the call is abandoned while inside (at once if it already was)."""
        with self._lock:
            if self._reason is not None:
                hook()
                key = None
            else:
                key = next(self._ids)
                self._hooks[key] = hook
        try:
            yield
        finally:
            if key is not None:
                with self._lock:
                    self._hooks.pop(key, None)


class Deadlines:
    """Fire ``Abort`` tokens with ``AbortReason.DEADLINE`` at their times, from one thread.

    A call's entry stays until its time at most, so the heap holds the calls of the last
    deadline's length, whatever happened to them.
    """

    def __init__(self) -> None:
        self._changed = threading.Condition()
        self._heap: list[_Due] = []
        self._order = itertools.count()
        self._closed = False
        self._thread = threading.Thread(target=self._run, name="vlm-deadlines", daemon=True)
        self._thread.start()

    @contextmanager
    def watch(self, abort: Abort, at: float) -> Iterator[None]:
        """Fire ``abort`` at ``at`` (``time.monotonic()`` time) if still inside by then."""
        due = _Due(at, next(self._order), abort)
        with self._changed:
            heapq.heappush(self._heap, due)
            self._changed.notify()
        try:
            yield
        finally:
            due.active = False

    def close(self, timeout: float = 5.0) -> None:
        """Stop the thread; tokens not yet due are not fired."""
        with self._changed:
            self._closed = True
            self._changed.notify()
        self._thread.join(timeout)

    def _run(self) -> None:
        with self._changed:
            while not self._closed:
                # Entries of calls that ended are dropped as they come to the top.
                while self._heap and not (self._heap[0].active and self._heap[0].pending):
                    heapq.heappop(self._heap)
                wait = self._heap[0].at - time.monotonic() if self._heap else _IDLE_S
                if wait > 0:
                    self._changed.wait(min(wait, _IDLE_S))
                    continue
                heapq.heappop(self._heap).abort.fire(AbortReason.DEADLINE)


_IDLE_S = 60.0
"""The watchdog re-checks at least this often, work or not."""


@dataclass(order=True)
class _Due:
    at: float
    order: int
    abort: Abort = field(compare=False)
    active: bool = field(default=True, compare=False)

    @property
    def pending(self) -> bool:
        return self.abort.reason is None
