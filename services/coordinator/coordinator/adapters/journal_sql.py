"""The journal's SQL: its tables and their version, the columns added since, opening a
connection on them, and the statements the journal runs on them."""

from __future__ import annotations

import sqlite3
from pathlib import Path

SCHEMA_VERSION = 1
"""``PRAGMA user_version`` of the journal's tables; a file of another version is set aside.

An additive change (a table, a nullable column) keeps the version: opening a file adds what it
lacks (:data:`COLUMNS_ADDED`), and an older coordinator still reads and writes the file."""

WAL_SIZE_LIMIT = 8 << 20
"""Bytes of log left on the disk after a checkpoint emptied it."""

SCHEMA = f"""
CREATE TABLE IF NOT EXISTS requests (
    id INTEGER PRIMARY KEY,
    robot TEXT NOT NULL,
    request_id TEXT NOT NULL,
    text TEXT NOT NULL,
    created REAL NOT NULL,
    navigate INTEGER NOT NULL,
    start TEXT,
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
CREATE TABLE IF NOT EXISTS objects (
    object_id TEXT PRIMARY KEY,
    object TEXT NOT NULL
) WITHOUT ROWID;
PRAGMA user_version = {SCHEMA_VERSION};
"""

COLUMNS_ADDED = {"requests": (("start", "TEXT"),)}
"""Columns added since a table was first made: a file written before them gets them, NULL."""

# A reused request id (it left the journal in memory) replaces the old request; with
# recursive_triggers on, the replaced row's events go with it (requests_forget).
OPEN_REQUEST = (
    "INSERT OR REPLACE INTO requests (robot, request_id, text, created, navigate, start) "
    "VALUES (?, ?, ?, ?, ?, ?)"
)
EVENT = "INSERT OR REPLACE INTO events (robot, request_id, seq, event) VALUES (?, ?, ?, ?)"
ENDED = "UPDATE requests SET ended = ? WHERE robot = ? AND request_id = ?"
OBJECT = "INSERT OR REPLACE INTO objects (object_id, object) VALUES (?, ?)"
FORGET_OBJECT = "DELETE FROM objects WHERE object_id = ?"
UPDATED = "UPDATE requests SET goal_id = ?, cancel_reason = ? WHERE robot = ? AND request_id = ?"

# The oldest finished requests of each robot beyond `keep` requests in all, and every finished
# one that ended before `before`.
PRUNE = """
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

# Events whose request row is missing (a row lost to damage, say) belong to nobody.
ORPHANS = """
DELETE FROM events WHERE NOT EXISTS (
    SELECT 1 FROM requests r WHERE r.robot = events.robot AND r.request_id = events.request_id
)
"""


def add_columns(db: sqlite3.Connection) -> None:
    """Give a file written before a column was added that column (see :data:`COLUMNS_ADDED`)."""
    for table, columns in COLUMNS_ADDED.items():
        have = {row[1] for row in db.execute(f"PRAGMA table_info({table})")}
        for name, kind in columns:
            if name not in have:
                db.execute(f"ALTER TABLE {table} ADD COLUMN {name} {kind}")


def connect(path: Path, fsync: bool) -> sqlite3.Connection:
    """Open the journal file, check it and make its tables (raises :class:`sqlite3.Error`)."""
    db = sqlite3.connect(path, isolation_level=None, check_same_thread=False, timeout=5.0)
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
        db.execute("PRAGMA wal_autocheckpoint=0")  # the housekeeping thread's work
        db.execute(f"PRAGMA journal_size_limit={WAL_SIZE_LIMIT}")
        db.execute("PRAGMA recursive_triggers=ON")  # see OPEN_REQUEST
        db.executescript(SCHEMA)
        add_columns(db)
    except BaseException:
        db.close()
        raise
    return db
