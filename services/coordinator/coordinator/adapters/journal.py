"""The coordinator's durable request journal: an SQLite file in WAL mode.

One row per request (``requests``: what a restart needs to take the request back: its text,
creation time, ``navigate``, where the robot started (the ``Pose2D`` JSON "go back" drives to),
the robot's goal id, a pending cancel's reason, when it ended) and one per event (``events``:
the ``RequestEvent`` JSON); the tables and statements are in ``journal_sql``. A request is
committed with its ``accepted`` event before its submit is answered; each later event by the
event publisher before it is published. Finished requests are forgotten beyond
``max_per_robot`` per robot (oldest first, as the in-memory book does) or once ``max_age_s``
old; a running request never is.

Writers share one connection under a lock. A commit in WAL mode with ``synchronous=NORMAL`` is
a write to the log (tens of µs) and survives the coordinator being killed; ``fsync`` makes it
survive a power cut too, at milliseconds per commit (``bench/journal.py``). The slow work —
checkpoints (copying the log into the database file and syncing it: tens of ms) and the
retention passes — runs on a housekeeping thread of the journal's own, never on a request's
way. What cannot be read back (a damaged file, a row that does not parse) is set aside with a
warning, never fatal.

The object memory (``coordinator.core.memory``) is kept in a table of its own, ``objects``: one
row per remembered object (its ``RememberedObject`` JSON), written as sightings come and read
back at start-up.
"""

from __future__ import annotations

import logging
import sqlite3
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pydantic import ValidationError

from coordinator.adapters.journal_sql import (
    ENDED,
    EVENT,
    FORGET_OBJECT,
    OBJECT,
    OPEN_REQUEST,
    ORPHANS,
    PRUNE,
    UPDATED,
    connect,
)
from coordinator.core.lifecycle import RequestRun
from shared.messages import (
    Pose2D,
    RememberedObject,
    RequestEvent,
    RequestPage,
    RequestRecord,
    RequestStage,
    decode,
    encode,
)

log = logging.getLogger(__name__)

PRUNE_EVERY = 16
"""Finished requests between two retention passes (a robot overshoots its count by at most
this)."""
PRUNE_INTERVAL_S = 60.0
"""Longest time between two retention passes while requests finish (the age bound's slack)."""
CHECKPOINT_EVERY = 250
"""Commits between two checkpoints (about SQLite's own 1000 pages of log)."""
_Rows = list[tuple[Any, ...]]


class JournalError(RuntimeError):
    """The journal could not keep something it was asked to."""


@dataclass
class _Chores:
    """Housekeeping owed: set by the writers, done by the housekeeping thread."""

    commits: int = 0
    ended: int = 0
    last_prune: float = 0.0
    wake: threading.Event = field(default_factory=threading.Event)


@dataclass(frozen=True)
class JournaledRequest:
    """A request as the journal kept it: its record and what else a restart needs."""

    record: RequestRecord
    navigate: bool
    cancel_reason: str | None
    start: Pose2D | None = None
    """Where the robot was when the request came (None: not known, or not readable)."""


def _text(value: object) -> str:
    # Read with text_factory=bytes: a row that is not UTF-8 fails alone, not the whole query.
    if isinstance(value, bytes):
        return value.decode()
    raise TypeError(f"expected text, found {type(value).__name__}")


def _optional_text(value: object) -> str | None:
    return None if value is None else _text(value)


def _start(robot: str, request_id: str, value: object) -> Pose2D | None:
    """The journaled start pose; None when there is none or it does not parse (logged)."""
    if value is None:
        return None
    try:
        return decode(Pose2D, _text(value))
    except (ValueError, TypeError, ValidationError) as exc:
        log.warning(
            "journal: the start pose of %s request %s is unreadable, left out: %s",
            robot,
            request_id,
            str(exc).splitlines()[0],
        )
        return None


class RequestJournal:
    """Requests and their events in an SQLite file, within an age and a count per robot."""

    def __init__(
        self,
        path: Path,
        *,
        max_per_robot: int,
        max_age_s: float,
        fsync: bool = False,
        clock: Callable[[], float] = time.time,
    ) -> None:
        """Open (or create) the journal at ``path``; raise :class:`JournalError` if impossible.

        A file that is not a readable journal is renamed aside (``<name>.unreadable-<time>``)
        with an error in the log, and a new journal is started in its place.
        """
        self.path = path
        self.max_per_robot = max_per_robot
        self.max_age_s = max_age_s
        self._clock = clock
        self._lock = threading.Lock()
        """Serializes the writers (and readers) of the shared connection."""
        self._closed = False
        self._chores = _Chores(last_prune=clock())
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise JournalError(
                f"cannot create the journal's directory {path.parent}: {exc}"
            ) from exc
        try:
            self._db = connect(path, fsync)
        except sqlite3.OperationalError as exc:
            # Cannot open, lock or write the file: nothing says its contents are bad.
            raise JournalError(f"cannot open the journal {path}: {exc}") from exc
        except sqlite3.DatabaseError as exc:
            self._set_aside(exc)
            try:
                self._db = connect(path, fsync)
            except sqlite3.Error as again:
                raise JournalError(f"cannot open the journal {path}: {again}") from again
        try:
            checkpoints = sqlite3.connect(path, isolation_level=None, check_same_thread=False)
            self._db.execute(ORPHANS)
        except sqlite3.Error as exc:
            self._db.close()
            raise JournalError(f"cannot open the journal {path}: {exc}") from exc
        self.prune()
        self._housekeeper = threading.Thread(
            target=self._housekeeping,
            args=(checkpoints,),
            name="coordinator-journal",
            daemon=True,
        )
        self._housekeeper.start()

    def _set_aside(self, error: Exception) -> None:
        aside = self.path.with_name(f"{self.path.name}.unreadable-{int(self._clock())}")
        log.error(
            "the journal %s is unreadable (%s): moved to %s; starting an empty one",
            self.path,
            error,
            aside,
        )
        try:
            self.path.rename(aside)
            for suffix in ("-wal", "-shm"):
                side = self.path.with_name(self.path.name + suffix)
                if side.exists():
                    side.rename(aside.with_name(aside.name + suffix))
        except OSError as exc:
            raise JournalError(f"cannot move the unreadable journal {self.path}: {exc}") from exc

    # ------------------------------------------------------------ writing

    def opened(self, run: RequestRun, event: RequestEvent) -> None:
        """Keep a new request and its ``accepted`` event, durably (raises :class:`JournalError`)."""
        start = None if run.start is None else encode(run.start).decode()
        try:
            self._commit(
                (
                    OPEN_REQUEST,
                    [(run.robot, run.request_id, run.text, run.created, run.navigate, start)],
                ),
                (EVENT, [(run.robot, run.request_id, event.seq, encode(event).decode())]),
            )
        except sqlite3.Error as exc:
            raise JournalError(
                f"the journal could not keep request {run.request_id}: {exc}"
            ) from exc

    def updated(self, run: RequestRun) -> None:
        """Keep the request's goal id and pending cancel (a failure is logged, not raised)."""
        row = (run.goal_id, run.cancel_reason, run.robot, run.request_id)
        try:
            self._commit((UPDATED, [row]))
        except sqlite3.Error as exc:
            log.error(
                "the journal could not keep the goal and cancel of request %s: %s",
                run.request_id,
                exc,
            )

    def append(self, events: Sequence[RequestEvent]) -> None:
        """Keep ``events`` in one commit (raises :class:`JournalError`).

        An ``accepted`` event is left out: :meth:`opened` kept it with its request.
        """
        now = self._clock()
        later = [e for e in events if e.stage is not RequestStage.ACCEPTED]
        if not later:
            return
        rows = [(e.robot, e.request_id, e.seq, encode(e).decode()) for e in later]
        ended = [(now, e.robot, e.request_id) for e in later if e.stage.terminal]
        try:
            self._commit((EVENT, rows), (ENDED, ended))
        except sqlite3.Error as exc:
            raise JournalError(f"the journal could not keep {len(rows)} events: {exc}") from exc
        if ended:
            chores = self._chores
            with self._lock:
                chores.ended += len(ended)
                due = chores.ended >= PRUNE_EVERY
            if due:
                chores.wake.set()

    def keep_objects(self, kept: Sequence[RememberedObject], forgotten: Sequence[str]) -> None:
        """Store remembered objects and drop forgotten ones, in one commit (failures logged)."""
        try:
            self._commit(
                (OBJECT, [(o.object_id, encode(o).decode()) for o in kept]),
                (FORGET_OBJECT, [(object_id,) for object_id in forgotten]),
            )
        except sqlite3.Error as exc:
            log.error("the journal could not keep %d remembered objects: %s", len(kept), exc)

    def objects(self) -> list[RememberedObject]:
        """Return every remembered object; a row that does not parse is left out, logged."""
        with self._lock:
            try:
                rows = self._db.execute("SELECT object_id, object FROM objects").fetchall()
            except sqlite3.Error as exc:
                log.error("the journal could not read the remembered objects: %s", exc)
                return []
        out = []
        for object_id, body in rows:
            try:
                out.append(decode(RememberedObject, body))
            except ValidationError as exc:
                log.warning(
                    "journal: remembered object %s unreadable, left out: %s", object_id, exc
                )
        return out

    def prune(self) -> int:
        """Forget the finished requests beyond the bounds; return how many (failures logged)."""
        with self._lock:
            if self._closed:
                return 0
            now = self._clock()
            self._chores.ended = 0
            self._chores.last_prune = now
            try:
                self._db.execute(
                    PRUNE, {"keep": self.max_per_robot, "before": now - self.max_age_s}
                )
                # Not cursor.rowcount: Python leaves it -1 for a statement opening with WITH.
                (gone,) = self._db.execute("SELECT changes()").fetchone()
            except sqlite3.Error as exc:
                log.error("the journal could not apply its retention bounds: %s", exc)
                return 0
        if gone:
            log.debug("journal: forgot %d finished requests", gone)
        return int(gone)

    def _commit(self, *statements: tuple[str, _Rows]) -> None:
        with self._lock:
            if self._closed:
                raise sqlite3.ProgrammingError("the journal is closed")
            self._db.execute("BEGIN IMMEDIATE")
            try:
                for sql, rows in statements:
                    if rows:
                        self._db.executemany(sql, rows)
                self._db.execute("COMMIT")
            except BaseException:
                # SQLite rolls some failures back itself; the next commit must start clean.
                if self._db.in_transaction:
                    self._db.execute("ROLLBACK")
                raise
            self._chores.commits += 1
            due = self._chores.commits >= CHECKPOINT_EVERY
        if due:
            self._chores.wake.set()

    def _housekeeping(self, checkpoints: sqlite3.Connection) -> None:
        chores = self._chores
        try:
            while True:
                chores.wake.wait(timeout=PRUNE_INTERVAL_S)
                chores.wake.clear()
                with self._lock:
                    if self._closed:
                        return
                    checkpoint = chores.commits >= CHECKPOINT_EVERY
                    if checkpoint:
                        chores.commits = 0
                    prune = chores.ended >= PRUNE_EVERY or (
                        chores.ended > 0 and self._clock() - chores.last_prune >= PRUNE_INTERVAL_S
                    )
                if prune:
                    self.prune()
                if checkpoint:
                    try:
                        # PASSIVE, on a connection of its own: copies what it can without
                        # waiting for a writer or holding one up.
                        checkpoints.execute("PRAGMA wal_checkpoint(PASSIVE)").fetchone()
                    except sqlite3.Error as exc:
                        log.warning("journal checkpoint failed (the log grows meanwhile): %s", exc)
        finally:
            checkpoints.close()

    # ------------------------------------------------------------ reading

    def restore(self, robot: str) -> list[JournaledRequest]:
        """Return the robot's journaled requests, oldest first.

        A row that cannot be read back is left out with a warning: a request without its
        request row, an event that does not parse or does not belong where it is filed.
        """
        return self._read(robot, "ORDER BY id", ())

    def history(self, robot: str, *, limit: int, before: float | None = None) -> RequestPage:
        """Return a page of the robot's requests, newest first, created before ``before``.

        A failed read is logged and answers an empty page (as :meth:`restore` does).
        """
        since = "" if before is None else "AND created < ? "
        # One more than asked: whether an older page follows.
        kept = self._read(
            robot,
            f"{since}ORDER BY created DESC, id DESC LIMIT ?",
            (() if before is None else (before,)) + (limit + 1,),
        )
        records = [k.record for k in kept[:limit]]
        more = len(kept) > limit and records
        return RequestPage(records=records, next_before=records[-1].created if more else None)

    def _read(self, robot: str, order: str, params: tuple[Any, ...]) -> list[JournaledRequest]:
        """Return the robot's requests chosen by the ``WHERE … ORDER BY`` tail ``order``."""
        with self._lock:
            self._db.text_factory = bytes
            try:
                heads = self._db.execute(
                    "SELECT request_id, text, created, navigate, start, goal_id, cancel_reason "
                    f"FROM requests WHERE robot = ? {order}",
                    (robot, *params),
                ).fetchall()
                # The same choice again (under the same lock): a page's events, not all.
                rows = self._db.execute(
                    "SELECT request_id, seq, event FROM events WHERE robot = ? AND request_id IN "
                    f"(SELECT request_id FROM requests WHERE robot = ? {order}) "
                    "ORDER BY request_id, seq",
                    (robot, robot, *params),
                ).fetchall()
            except sqlite3.Error as exc:
                log.error("the journal could not be read for %s: %s", robot, exc)
                return []
            finally:
                self._db.text_factory = str
        events: dict[bytes, list[RequestEvent]] = {}
        for raw_id, seq, body in rows:
            event = self._event(robot, raw_id, seq, body)
            if event is not None:
                events.setdefault(raw_id, []).append(event)
        restored = []
        for raw_id, text, created, navigate, start, goal_id, cancel_reason in heads:
            try:
                if not isinstance(navigate, int):
                    raise TypeError(f"navigate is {navigate!r}")
                kept = events.get(raw_id, [])
                record = RequestRecord(
                    request_id=_text(raw_id),
                    robot=robot,
                    text=_text(text),
                    created=created,
                    stage=kept[-1].stage if kept else RequestStage.ACCEPTED,
                    reply=next((e.reply for e in reversed(kept) if e.reply is not None), None),
                    events=kept,
                    goal_id=_optional_text(goal_id),
                )
                restored.append(
                    JournaledRequest(
                        record=record,
                        navigate=bool(navigate),
                        cancel_reason=_optional_text(cancel_reason),
                        start=_start(robot, record.request_id, start),
                    )
                )
            except (ValueError, TypeError, ValidationError) as exc:
                log.warning("journal: skipping an unreadable request row of %s: %s", robot, exc)
        return restored

    @staticmethod
    def _event(robot: str, raw_id: object, seq: object, body: object) -> RequestEvent | None:
        try:
            event = decode(RequestEvent, body if isinstance(body, bytes) else str(body))
            if (event.robot, event.request_id, event.seq) != (robot, _text(raw_id), seq):
                raise ValueError(f"filed as {robot}/{raw_id!r} #{seq!r}")
        except (ValueError, TypeError, ValidationError) as exc:
            log.warning(
                "journal: skipping unreadable event #%s of %s request %r: %s",
                seq,
                robot,
                raw_id,
                str(exc).splitlines()[0],
            )
            return None
        return event

    def close(self, timeout_s: float = 5.0) -> None:
        """Close the file (later writes fail with :class:`JournalError`)."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
        self._chores.wake.set()
        self._housekeeper.join(timeout_s)
        if self._housekeeper.is_alive():
            log.warning("the journal's housekeeping still runs after %.1f s at close", timeout_s)
        with self._lock:
            # The last connection to close checkpoints the whole log and removes it.
            self._db.close()
