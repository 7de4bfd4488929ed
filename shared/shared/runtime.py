"""Process plumbing: wait for a stop signal, run a bus service, unwind a tool on a signal,
a service's background jobs."""

from __future__ import annotations

import logging
import signal
import threading
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from types import FrameType
from typing import Any, Protocol

from shared.bus import Bus, Closeable
from shared.settings import ZenohSettings

SIGNAL_POLL_S = 0.25
"""How often the main thread wakes to run a signal handler another thread received."""


def wait_for_stop(stop: threading.Event | None = None) -> None:
    """Block until SIGINT or SIGTERM (or ``stop`` is set by someone else)."""
    stop = stop or threading.Event()

    def on_signal(signum: int, frame: FrameType | None) -> None:
        stop.set()

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    # Not one unbounded wait: the kernel may hand the signal to one of Zenoh's threads, and
    # then nothing wakes the main thread from a lock wait to run the handler (a stack stop
    # found services still waiting here, their SIGINT unhandled). Waking now and then lets it.
    while not stop.wait(timeout=SIGNAL_POLL_S):
        pass


def interrupt_on_signals() -> None:
    """Make SIGINT raise KeyboardInterrupt, and SIGTERM SystemExit(143), in the main thread.

    For command-line tools that own child processes, so every ``finally`` and context manager
    runs. SIGTERM's default ends the process on the spot and leaves its children running; and
    under ``asyncio.run`` SIGINT only asks the main task to cancel, which a pending websocket
    receive did not heed. A handler of our own is not replaced by asyncio's.
    """

    def on_sigint(signum: int, frame: FrameType | None) -> None:
        _unwinding()
        raise KeyboardInterrupt

    def on_sigterm(signum: int, frame: FrameType | None) -> None:
        _unwinding()
        raise SystemExit(128 + signum)

    def _unwinding() -> None:
        # Once: a second Ctrl-C must not break off the cleanup the first one started (the
        # stack's own stop is bounded, and ends its children with SIGKILL if need be).
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        signal.signal(signal.SIGTERM, signal.SIG_IGN)

    signal.signal(signal.SIGINT, on_sigint)
    signal.signal(signal.SIGTERM, on_sigterm)


class Service(Protocol):
    """A service object wired on a bus: ``start`` declares, ``close`` undeclares and drains.

    ``close`` must also undo a ``start`` that failed part of the way.
    """

    def start(self) -> None: ...
    def close(self) -> None: ...


class Handles:
    """What a service declared on its bus, closed last first: each once, then forgotten."""

    def __init__(self) -> None:
        self._handles: list[Closeable] = []

    def add(self, *handles: Closeable) -> None:
        """Keep ``handles`` to close, after those kept before."""
        self._handles += handles

    def close(self) -> None:
        """Close every handle, the last added first."""
        while self._handles:
            self._handles.pop().close()


class Workers:
    """A service's background jobs, each named: its failure logged, waited for at close.

    A thread each (daemon: a job stuck on the robot's side does not keep the process alive),
    or with ``max_workers`` a bounded pool, where a flood of jobs waits for a worker instead
    of a thread each.
    """

    def __init__(
        self, log: logging.Logger, *, max_workers: int | None = None, prefix: str = "worker"
    ) -> None:
        self._log = log
        self._pool = (
            None
            if max_workers is None
            else ThreadPoolExecutor(max_workers=max_workers, thread_name_prefix=prefix)
        )
        self._pending = 0
        self._idle = threading.Condition()

    def spawn(self, name: str, target: Callable[..., None], *args: Any) -> None:
        """Run ``target(*args)`` in the background; what it raises is logged as ``name``'s."""

        def job() -> None:
            try:
                target(*args)
            except Exception:
                self._log.exception("%s failed", name)

        def own_thread() -> None:
            try:
                job()
            finally:
                self._ended()

        with self._idle:
            self._pending += 1
        try:
            if self._pool is None:
                threading.Thread(target=own_thread, name=name, daemon=True).start()
            else:  # done when it ran, or when close dropped it from the queue
                self._pool.submit(job).add_done_callback(lambda _: self._ended())
        except BaseException:  # not started: nothing to wait for
            self._ended()
            raise

    def close(self, timeout_s: float) -> bool:
        """Wait up to ``timeout_s`` for every job to end; return whether all did.

        A pool then takes no more: the jobs still queued are dropped, a running one is left to
        end by itself.
        """
        with self._idle:
            ended = self._idle.wait_for(lambda: self._pending <= 0, timeout=max(0.0, timeout_s))
        if self._pool is not None:
            self._pool.shutdown(wait=False, cancel_futures=True)
        return ended

    def _ended(self) -> None:
        with self._idle:
            self._pending -= 1
            self._idle.notify_all()


def run_service(
    zenoh: ZenohSettings, build: Callable[[Bus], Service], *, workers: int | None = None
) -> None:
    """Join Zenoh, start the service built on that bus, serve until SIGINT/SIGTERM, then close.

    ``workers``: the size of the bus's pool for queryable handlers, each of which holds a
    worker until it replies (None: :class:`ZenohBus`'s default).
    """
    from shared.zenoh_bus import ZenohBus, open_session

    with open_session(zenoh) as session:
        bus = ZenohBus(session) if workers is None else ZenohBus(session, workers=workers)
        try:
            service = build(bus)
            try:
                service.start()  # a start that fails half-way is closed as well
                wait_for_stop()
            finally:
                service.close()
        finally:
            bus.close()
