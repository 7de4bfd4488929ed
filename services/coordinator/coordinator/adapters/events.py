"""Request events, journaled then published, in order, by one thread of their own."""

from __future__ import annotations

import logging
import queue
import threading

from coordinator.adapters.journal import JournalError, RequestJournal
from shared.bus import Bus, publish_model
from shared.messages import RequestEvent, RequestStage

log = logging.getLogger(__name__)

EVENT_BATCH = 64
"""Most events journaled in one transaction by the publisher (those queued meanwhile)."""


class EventPublisher:
    """Journals, then publishes, request events reliably, in the order handed over, on a
    thread of its own.

    A request's thread only queues its event: a put releases the GIL and, with ten requests
    in flight, waited ~0.75 ms to take it back (its own CPU ~0.08 ms), five times on each
    request's way to its goal. And no request's lock is held across a reliable put, which
    may wait on a congested link. One thread keeps every event in the order emitted. The
    queue is unbounded: a congested link holds up this thread, not the requests, and the
    router closes a link that stays stuck (``wait_before_close``), which ends the wait.

    An event is in the journal before it is on the bus: what a client saw, a restarted
    coordinator still knows. The events queued while a batch was on its way are journaled
    together, in one commit.
    """

    def __init__(self, bus: Bus) -> None:
        self._bus = bus
        self._journal: RequestJournal | None = None
        self._journal_failing = False
        self._queue: queue.SimpleQueue[tuple[str, RequestEvent] | None] = queue.SimpleQueue()
        self._lock = threading.Lock()
        self._closed = False
        self._gave_up = False
        """close() stopped waiting: the session is about to go."""
        self._thread = threading.Thread(target=self._run, name="coordinator-events", daemon=True)

    def start(self, journal: RequestJournal | None = None) -> None:
        """Start the publishing thread; with ``journal``, each event is journaled first."""
        self._journal = journal
        self._thread.start()

    def publish(self, key: str, event: RequestEvent) -> None:
        """Queue ``event`` for ``key`` (never waits)."""
        with self._lock:
            if not self._closed:
                self._queue.put((key, event))
                return
        log.warning(
            "event #%d (%s) of request %s not published: the coordinator has closed",
            event.seq,
            event.stage,
            event.request_id,
        )

    def close(self, timeout_s: float) -> None:
        """Publish every queued event (within ``timeout_s``), then stop the thread."""
        with self._lock:
            self._closed = True
            self._queue.put(None)
        if not self._thread.is_alive():
            return
        self._thread.join(timeout_s)
        if self._thread.is_alive():
            self._gave_up = True
            log.warning("request events still unpublished after %.1f s at close", timeout_s)

    def _run(self) -> None:
        done = False
        while not done:
            batch: list[tuple[str, RequestEvent]] = []
            item = self._queue.get()
            while item is not None:
                batch.append(item)
                if len(batch) >= EVENT_BATCH:
                    break
                try:
                    item = self._queue.get_nowait()
                except queue.Empty:
                    break
            done = item is None
            self._keep(batch)
            for key, event in batch:
                if not self._send(key, event):
                    return

    def _keep(self, batch: list[tuple[str, RequestEvent]]) -> None:
        if self._journal is None or not batch:
            return
        try:
            self._journal.append([event for _, event in batch])
        except JournalError as exc:
            # Publishing them still tells the clients; their records are in memory. One line
            # while it lasts, not one per batch.
            if not self._journal_failing:
                log.error("%s; publishing them anyway (until it recovers)", exc)
            self._journal_failing = True
            return
        if self._journal_failing:
            self._journal_failing = False
            log.info("the journal keeps events again")

    def _send(self, key: str, event: RequestEvent) -> bool:
        """Publish one event; False once close() gave up on the session."""
        try:
            # A line per request at its start and end; the stages between are in its record.
            quiet = event.stage is not RequestStage.ACCEPTED and not event.stage.terminal
            log.log(
                logging.DEBUG if quiet else logging.INFO,
                "%s %s #%d %s: %s",
                event.robot,
                event.request_id,
                event.seq,
                event.stage,
                event.message,
            )
            publish_model(self._bus, key, event)
        except Exception:
            if self._gave_up:
                # Past close()'s wait the session goes: one line, not one per event.
                log.warning("request events left unpublished: the session closed")
                return False
            # The link or session is broken: the event stays in the request's record.
            log.exception("publishing event #%d of request %s failed", event.seq, event.request_id)
        return True
