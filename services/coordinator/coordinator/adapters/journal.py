"""The coordinator's durable request journal: an SQLite file in WAL mode.

One row per request (``requests``: what is needed to take the request back after a restart:
its text, creation time, ``navigate``, the robot's goal id, a pending cancel's reason, when it
ended) and one per event (``events``: the ``RequestEvent`` JSON). A request is written with its
``accepted`` event in one transaction before its submit is answered; each later event by the
event publisher before it is published. Finished requests are forgotten beyond ``max_per_robot``
per robot (oldest first, as the in-memory book does) or once older than ``max_age_s``; a running
request never is.

One connection, shared by the writing threads under a lock; a commit in WAL mode with
``synchronous=NORMAL`` is a write to the log (tens of µs), and survives the coordinator being
killed; ``fsync`` makes it survive a power cut too, at a few ms per commit (``bench/journal.py``).
Checkpoints (copying the log into the database file, and syncing it) take tens of ms: a thread
of the journal's own runs them on a second connection, so no writer waits for one.
What cannot be read back (a damaged file, a row that does not parse) is set aside with a
warning, never fatal.
"""

from __future__ import annotations

import logging
import sqlite3
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pydantic import ValidationError

from coordinator.core.lifecycle import RequestRun
from shared.messages import RequestEvent, RequestRecord, RequestStage, decode, encode

log = logging.getLogger(__name__)

SCHEMA_VERSION = 1
"""``PRAGMA user_version`` of the journal's tables; another version is not read."""

PRUNE_EVERY = 16
"""Finished requests between two retention passes (each robot overshoots by at most this)."""
PRUNE_INTERVAL_S = 60.0
"""Longest time between two retention passes while requests finish (the age bound's slack)."""
OPEN_WAIT_S = 10.0
"""Longest wait of a new request for the commit that keeps it (a stuck disk refuses it)."""
CHECKPOINT_EVERY = 250
"""Commits between two checkpoints (about SQLite's own 1000 pages of log)."""
WAL_SIZE_LIMIT = 8 << 20
"""Bytes of log left on the disk after a checkpoint emptied it."""

_SCHEMA = f"""
CREATE TABLE IF NOT EXISTS requests (
    id INTEGER PRIMARY KEY,
    robot TEXT NOT NULL,
    request_id TEXT NOT NULL,
    text TEXT NOT NULL,
    created REAL NOT NULL,
    navigate INTEGER NOT NULL,
    goal_id TEXT,
    cancel_reason TEXT,
    ended REAL,
    UNIQUE (robot, request_id)
);
CREATE INDEX IF NOT EXISTS requests_ended ON requests (robot, ended);
CREATE TABLE IF NOT EXISTS events (
    robot TEXT NOT NULL,
    request_id TEXT NOT NULL,
    seq INTEGER NOT NULL,
    event TEXT NOT NULL,
    PRIMARY KEY (robot, request_id, seq)
) WITHOUT ROWID;
CREATE TRIGGER IF NOT EXISTS requests_forget AFTER DELETE ON requests BEGIN
    DELETE FROM events WHERE robot = OLD.robot AND request_id = OLD.request_id;
END;
PRAGMA user_version = {SCHEMA_VERSION};
"""

# The oldest finished requests of each robot beyond `keep` requests in all, and every finished
# one that ended before `before`.
_PRUNE = """
WITH finished AS (
    SELECT id, robot, ROW_NUMBER() OVER (PARTITION BY robot ORDER BY id) AS age_rank
    FROM requests WHERE ended IS NOT NULL
), totals AS (
    SELECT robot, COUNT(*) AS n FROM requests GROUP BY robot
)
DELETE FROM requests WHERE id IN (
    SELECT f.id FROM finished f JOIN totals t ON t.robot = f.robot WHERE f.age_rank <= t.n - :keep
) OR (ended IS NOT NULL AND ended < :before)
"""


class JournalError(RuntimeError):
    """The journal could not keep something it was asked to."""


@dataclass
class _Opening:
    """A request waiting for the commit that keeps it."""

    statements: list[tuple[str, tuple[Any, ...]]]
    done: bool = False
    error: sqlite3.Error | None = None


@dataclass(frozen=True)
class JournaledRequest:
    """A request as the journal kept it: its record and what else a restart needs."""

    record: RequestRecord
    navigate: bool
    cancel_reason: str | None


def _text(value: object) -> str:
    # Read with text_factory=bytes: a row that is not UTF-8 fails alone, not the whole query.
    if isinstance(value, bytes):
        return value.decode()
    raise TypeError(f"expected text, found {type(value).__name__}")


def _optional_text(value: object) -> str | None:
    return None if value is None else _text(value)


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
        self._closed = False
        self._ended_since_prune = 0
        self._last_prune = clock()
        self._commits = 0
        self._checkpoint_due = threading.Event()
        self._group = threading.Condition()
        self._opening: list[_Opening] = []
        self._committing = False
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise JournalError(
                f"cannot create the journal's directory {path.parent}: {exc}"
            ) from exc
        try:
            self._db = self._connect(fsync)
        except sqlite3.OperationalError as exc:
            # Cannot open, lock or write the file: nothing says its contents are bad.
            raise JournalError(f"cannot open the journal {path}: {exc}") from exc
        except sqlite3.DatabaseError as exc:
            self._set_aside(exc)
            try:
                self._db = self._connect(fsync)
            except sqlite3.Error as again:
                raise JournalError(f"cannot open the journal {path}: {again}") from again
        try:
            checkpoints = sqlite3.connect(path, isolation_level=None, check_same_thread=False)
        except sqlite3.Error as exc:
            self._db.close()
            raise JournalError(f"cannot open the journal {path}: {exc}") from exc
        self._checkpointer = threading.Thread(
            target=self._checkpoint_loop,
            args=(checkpoints,),
            name="coordinator-journal-checkpoints",
            daemon=True,
        )
        self._checkpointer.start()
        self.prune()

    def _connect(self, fsync: bool) -> sqlite3.Connection:
        db = sqlite3.connect(self.path, isolation_level=None, check_same_thread=False, timeout=5.0)
        try:
            (check,) = db.execute("PRAGMA quick_check").fetchone()
            if check != "ok":
                raise sqlite3.DatabaseError(f"integrity check: {check}")
            (version,) = db.execute("PRAGMA user_version").fetchone()
            if version not in (0, SCHEMA_VERSION):
                raise sqlite3.DatabaseError(f"schema version {version}, not {SCHEMA_VERSION}")
            (mode,) = db.execute("PRAGMA journal_mode=WAL").fetchone()
            if mode != "wal":
                raise sqlite3.OperationalError(f"WAL mode refused (journal_mode is {mode})")
            db.execute(f"PRAGMA synchronous={'FULL' if fsync else 'NORMAL'}")
            db.execute("PRAGMA wal_autocheckpoint=0")  # the checkpoint thread's work
            db.execute(f"PRAGMA journal_size_limit={WAL_SIZE_LIMIT}")
            db.executescript(_SCHEMA)
        except BaseException:
            db.close()
            raise
        return db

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
        """Keep a new request and its ``accepted`` event, durably (raises :class:`JournalError`).

        Requests opened at the same moment share a commit: while one caller commits, the
        others wait, and the next of them commits every request that arrived meanwhile (ten
        robots asked at once cost two commits, not ten in a row).
        """
        mine = _Opening(
            [
                # A request id may be reused once it has left the journal in memory.
                (
                    "DELETE FROM requests WHERE robot = ? AND request_id = ?",
                    (run.robot, run.request_id),
                ),
                (
                    "INSERT INTO requests (robot, request_id, text, created, navigate) "
                    "VALUES (?, ?, ?, ?, ?)",
                    (run.robot, run.request_id, run.text, run.created, run.navigate),
                ),
                (
                    "INSERT INTO events (robot, request_id, seq, event) VALUES (?, ?, ?, ?)",
                    (run.robot, run.request_id, event.seq, encode(event).decode()),
                ),
            ]
        )
        deadline = time.monotonic() + OPEN_WAIT_S
        with self._group:
            self._opening.append(mine)
            while not mine.done and self._committing:
                remaining = deadline - time.monotonic()
                if remaining <= 0 and mine in self._opening:
                    self._opening.remove(mine)
                    raise JournalError(
                        f"the journal could not keep request {run.request_id}: "
                        f"no commit within {OPEN_WAIT_S:g} s"
                    )
                self._group.wait(timeout=max(remaining, 0.05))
            batch: list[_Opening] = []
            if not mine.done:
                batch, self._opening = self._opening, []
                self._committing = True
        if batch:
            error: sqlite3.Error | None = None
            try:
                with self._lock:
                    self._transaction(*[s for opening in batch for s in opening.statements])
            except sqlite3.Error as exc:
                error = exc
            with self._group:
                for opening in batch:
                    opening.done, opening.error = True, error
                self._committing = False
                self._group.notify_all()
        if mine.error is not None:
            raise JournalError(
                f"the journal could not keep request {run.request_id}: {mine.error}"
            ) from mine.error

    def updated(self, run: RequestRun) -> None:
        """Keep the request's goal id and pending cancel (a failure is logged, not raised)."""
        goal_id, reason = run.goal_id, run.cancel_reason  # read before taking the journal's lock
        with self._lock:
            try:
                self._transaction(
                    (
                        "UPDATE requests SET goal_id = ?, cancel_reason = ? "
                        "WHERE robot = ? AND request_id = ?",
                        (goal_id, reason, run.robot, run.request_id),
                    )
                )
            except sqlite3.Error as exc:
                log.error(
                    "the journal could not keep the goal and cancel of request %s: %s",
                    run.request_id,
                    exc,
                )

    def append(self, events: Sequence[RequestEvent]) -> None:
        """Keep ``events`` in one transaction (raises :class:`JournalError`).

        An ``accepted`` event (seq 0) is left out: :meth:`opened` kept it with its request.
        """
        now = self._clock()
        statements: list[tuple[str, tuple[Any, ...]]] = []
        ended = 0
        for event in events:
            if event.seq == 0:
                continue
            statements.append(
                (
                    "INSERT OR REPLACE INTO events (robot, request_id, seq, event) "
                    "VALUES (?, ?, ?, ?)",
                    (event.robot, event.request_id, event.seq, encode(event).decode()),
                )
            )
            if event.stage.terminal:
                ended += 1
                statements.append(
                    (
                        "UPDATE requests SET ended = ? WHERE robot = ? AND request_id = ?",
                        (now, event.robot, event.request_id),
                    )
                )
        if not statements:
            return
        with self._lock:
            try:
                self._transaction(*statements)
            except sqlite3.Error as exc:
                raise JournalError(
                    f"the journal could not keep {len(events)} events: {exc}"
                ) from exc
            self._ended_since_prune += ended

    def maintain(self) -> None:
        """Apply the retention bounds if enough requests finished, or time passed, since last."""
        with self._lock:
            due = self._ended_since_prune >= PRUNE_EVERY or (
                self._ended_since_prune > 0 and self._clock() - self._last_prune >= PRUNE_INTERVAL_S
            )
        if due:
            self.prune()

    def prune(self) -> int:
        """Forget the finished requests beyond the bounds; return how many (failures logged)."""
        with self._lock:
            if self._closed:
                return 0
            now = self._clock()
            self._ended_since_prune = 0
            self._last_prune = now
            try:
                self._db.execute(
                    _PRUNE, {"keep": self.max_per_robot, "before": now - self.max_age_s}
                )
                # Not cursor.rowcount: Python leaves it -1 for a statement opening with WITH.
                (gone,) = self._db.execute("SELECT changes()").fetchone()
                # Events whose request row is missing (never written, or lost) have no owner.
                self._db.execute(
                    "DELETE FROM events WHERE NOT EXISTS (SELECT 1 FROM requests r "
                    "WHERE r.robot = events.robot AND r.request_id = events.request_id)"
                )
            except sqlite3.Error as exc:
                log.error("the journal could not apply its retention bounds: %s", exc)
                return 0
        if gone:
            log.debug("journal: forgot %d finished requests", gone)
        return int(gone)

    def _transaction(self, *statements: tuple[str, tuple[Any, ...]]) -> None:
        if self._closed:
            raise sqlite3.ProgrammingError("the journal is closed")
        self._db.execute("BEGIN IMMEDIATE")
        try:
            for sql, params in statements:
                self._db.execute(sql, params)
            self._db.execute("COMMIT")
        except BaseException:
            # SQLite rolls some failures back itself; the next transaction must start clean.
            if self._db.in_transaction:
                self._db.execute("ROLLBACK")
            raise
        self._commits += 1
        if self._commits >= CHECKPOINT_EVERY:
            self._commits = 0
            self._checkpoint_due.set()

    def _checkpoint_loop(self, db: sqlite3.Connection) -> None:
        try:
            while True:
                self._checkpoint_due.wait()
                self._checkpoint_due.clear()
                if self._closed:
                    return
                try:
                    # PASSIVE: copies what it can without waiting for, or blocking, a writer.
                    db.execute("PRAGMA wal_checkpoint(PASSIVE)").fetchone()
                except sqlite3.Error as exc:
                    log.warning("journal checkpoint failed (the log grows meanwhile): %s", exc)
        finally:
            db.close()

    # ------------------------------------------------------------ reading

    def restore(self, robot: str) -> list[JournaledRequest]:
        """Return the robot's journaled requests, oldest first.

        A row that cannot be read back is left out with a warning: a request without its
        request row, an event that does not parse or does not belong where it is filed.
        """
        with self._lock:
            self._db.text_factory = bytes
            try:
                heads = self._db.execute(
                    "SELECT request_id, text, created, navigate, goal_id, cancel_reason "
                    "FROM requests WHERE robot = ? ORDER BY id",
                    (robot,),
                ).fetchall()
                rows = self._db.execute(
                    "SELECT request_id, seq, event FROM events WHERE robot = ? "
                    "ORDER BY request_id, seq",
                    (robot,),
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
        for raw_id, text, created, navigate, goal_id, cancel_reason in heads:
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
        self._checkpoint_due.set()
        self._checkpointer.join(timeout_s)
        if self._checkpointer.is_alive():
            log.warning("the journal's checkpoint still runs after %.1f s at close", timeout_s)
        with self._lock:
            # The last connection to close checkpoints the whole log and removes it.
            self._db.close()
