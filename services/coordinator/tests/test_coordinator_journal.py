"""The durable journal: the SQLite store itself, and runs restored from what it kept."""

from __future__ import annotations

import logging
import sqlite3
from pathlib import Path

import pytest

from coordinator.adapters.events import EventPublisher
from coordinator.adapters.journal import PRUNE_EVERY, JournalError, RequestJournal
from coordinator.core.book import BusyPolicy, DuplicateRequest, RequestBook, after_restart
from coordinator.core.lifecycle import RequestRun
from coordinator.core.memory import ObjectMemory
from shared import keys
from shared.bus import Sample
from shared.memory_bus import InMemoryBus
from shared.messages import (
    BBox,
    Detection,
    ErrorCode,
    ErrorInfo,
    NavOutcome,
    NavResult,
    Point3,
    Pose2D,
    RequestEvent,
    RequestStage,
    decode,
)
from tooling.procs import wait_until

S = RequestStage
ROBOT = "bot1"
BOX = Detection(label="mailbox", bbox=BBox(x_min=0, y_min=0, x_max=8, y_max=8))


class Clock:
    """Wall time under the test's control."""

    def __init__(self, now: float = 1000.0) -> None:
        self.now = now

    def __call__(self) -> float:
        return self.now


class Journaled:
    """A book kept in a journal, whose events go to the journal as the publisher's would."""

    def __init__(self, journal: RequestJournal, robot: str = ROBOT) -> None:
        self.journal = journal
        self.robot = robot
        self.book = RequestBook(robot, journal_size=100, policy=BusyPolicy.PREEMPT)
        self.book.restore([], journal)
        self.published: list[RequestEvent] = []

    def publish(self, event: RequestEvent) -> None:
        self.journal.append([event])
        self.published.append(event)

    def open(
        self,
        request_id: str,
        *,
        navigate: bool = True,
        created: float = 1.0,
        start: Pose2D | None = None,
    ) -> RequestRun:
        run = RequestRun(
            robot=self.robot,
            request_id=request_id,
            text=f"text of {request_id}",
            publish=self.publish,
            created=created,
            navigate=navigate,
            start=start,
        )
        self.book.open(run)
        return run


def navigating(run: RequestRun) -> None:
    assert run.advance(S.CAPTURING, "capturing")
    assert run.advance(S.LOCATING, "locating")
    assert run.advance(S.GROUNDING, "grounding", reply="It is there.", detection=BOX)
    assert run.advance(S.NAVIGATING, "navigating")


@pytest.fixture
def path(tmp_path: Path) -> Path:
    return tmp_path / "state" / "journal.sqlite3"


def open_journal(path: Path, **overrides: object) -> RequestJournal:
    values: dict[str, object] = {"max_per_robot": 100, "max_age_s": 3600.0}
    return RequestJournal(path, **(values | overrides))  # type: ignore[arg-type]


def test_the_file_is_in_wal_mode_and_its_directory_is_made(path: Path) -> None:
    journal = open_journal(path)
    try:
        other = sqlite3.connect(path)
        try:
            assert other.execute("PRAGMA journal_mode").fetchone() == ("wal",)
        finally:
            other.close()
    finally:
        journal.close()


def test_records_come_back_after_a_reopen(path: Path) -> None:
    journal = open_journal(path)
    kept = Journaled(journal)
    done = kept.open("r1")
    navigating(done)
    done.attach_goal("goal-1")
    assert done.succeed("Arrived at the mailbox")
    open_run = kept.open("r2", navigate=False, created=2.0)
    assert open_run.advance(S.CAPTURING, "capturing")
    journal.close()

    again = open_journal(path)
    try:
        restored = again.restore(ROBOT)
    finally:
        again.close()
    assert [r.record for r in restored] == [done.record(), open_run.record()]
    assert [r.navigate for r in restored] == [True, False]
    assert restored[0].record.goal_id == "goal-1"
    assert restored[0].record.reply == "It is there."
    assert restored[1].record.stage is S.CAPTURING
    assert again.restore("other-robot") == []


def test_history_pages_go_newest_first_with_their_events(path: Path) -> None:
    journal = open_journal(path)
    kept = Journaled(journal)
    runs = [kept.open(f"r{i}", navigate=False, created=10.0 + i) for i in range(5)]
    for run in runs[:4]:
        run.fail(ErrorInfo(code=ErrorCode.NO_FRAME, message="x"))
    navigating(runs[4])  # the active request heads the first page
    Journaled(journal, "bot2").open("other", created=99.0)
    try:
        first = journal.history(ROBOT, limit=2)
        assert [r.request_id for r in first.records] == ["r4", "r3"]
        assert first.records[0] == runs[4].record()
        assert first.records[1].stage is S.FAILED
        assert first.next_before == 13.0
        second = journal.history(ROBOT, limit=2, before=first.next_before)
        assert [r.request_id for r in second.records] == ["r2", "r1"]
        last = journal.history(ROBOT, limit=2, before=second.next_before)
        assert [r.request_id for r in last.records] == ["r0"]
        assert last.next_before is None
        exact = journal.history(ROBOT, limit=5)
        assert len(exact.records) == 5 and exact.next_before is None
        assert journal.history(ROBOT, limit=5, before=10.0).records == []
        assert journal.history("nobody", limit=5).records == []
    finally:
        journal.close()


def test_a_pending_cancel_and_a_goal_id_are_kept_when_they_are_set(path: Path) -> None:
    journal = open_journal(path)
    run = Journaled(journal).open("r1")
    navigating(run)
    run.attach_goal("goal-1")
    (before,) = journal.restore(ROBOT)
    assert (before.record.goal_id, before.cancel_reason) == ("goal-1", None)
    run.request_cancel("cancel requested")
    journal.close()

    again = open_journal(path)
    try:
        (after,) = again.restore(ROBOT)
    finally:
        again.close()
    assert (after.record.goal_id, after.cancel_reason) == ("goal-1", "cancel requested")
    assert not after.record.stage.terminal


def test_the_start_pose_is_kept_and_an_unreadable_one_is_left_out(
    path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    journal = open_journal(path)
    kept = Journaled(journal)
    start = Pose2D(x=3.1, y=1.0, yaw=1.57)
    kept.open("r1", start=start).succeed("done")
    kept.open("r2", start=start).succeed("done")
    kept.open("r3").succeed("done")
    journal.close()
    db = sqlite3.connect(path)
    with db:
        db.execute("UPDATE requests SET start = '{\"x\": \"far\"}' WHERE request_id = 'r2'")
    db.close()

    caplog.set_level(logging.WARNING)
    again = open_journal(path)
    try:
        restored = again.restore(ROBOT)
    finally:
        again.close()
    assert [r.start for r in restored] == [start, None, None]
    assert [r.record.request_id for r in restored] == ["r1", "r2", "r3"]
    assert any("start pose of bot1 request r2" in r.getMessage() for r in caplog.records)


# The requests table as journals were written before the start pose was kept.
_BEFORE_START = """
CREATE TABLE requests (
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
INSERT INTO requests (robot, request_id, text, created, navigate, goal_id)
VALUES ('bot1', 'old', 'to the mailbox', 1.0, 1, 'goal-old');
PRAGMA user_version = 1;
"""


def test_a_journal_from_before_the_start_pose_opens_with_its_requests(path: Path) -> None:
    path.parent.mkdir(parents=True)
    db = sqlite3.connect(path)
    db.executescript(_BEFORE_START)
    db.close()

    journal = open_journal(path)
    try:
        Journaled(journal).open("new", start=Pose2D(x=1.0, y=2.0))
        restored = journal.restore(ROBOT)
    finally:
        journal.close()
    assert [(r.record.request_id, r.record.goal_id, r.start) for r in restored] == [
        ("old", "goal-old", None),
        ("new", None, Pose2D(x=1.0, y=2.0)),
    ]
    assert not [p for p in path.parent.iterdir() if ".unreadable-" in p.name]


def test_count_retention_drops_the_oldest_finished_requests_per_robot(path: Path) -> None:
    journal = open_journal(path, max_per_robot=3)
    kept = Journaled(journal)
    running = kept.open("old-running")
    navigating(running)
    for i in range(5):
        kept.open(f"done-{i}", navigate=False).fail(ErrorInfo(code=ErrorCode.NO_FRAME, message="x"))
    other = Journaled(journal, "bot2")
    other.open("b2").fail(ErrorInfo(code=ErrorCode.NO_FRAME, message="x"))

    assert journal.prune() == 3
    ids = [r.record.request_id for r in journal.restore(ROBOT)]
    # A running request is never dropped, however old.
    assert ids == ["old-running", "done-3", "done-4"]
    assert [r.record.request_id for r in journal.restore("bot2")] == ["b2"]
    # Their events went with them.
    (count,) = journal._db.execute("SELECT COUNT(*) FROM events").fetchone()
    assert count == sum(len(r.record.events) for r in journal.restore(ROBOT)) + 2
    journal.close()


def test_age_retention_forgets_finished_requests_after_max_age(path: Path) -> None:
    clock = Clock()
    journal = open_journal(path, max_age_s=60.0, clock=clock)
    kept = Journaled(journal)
    kept.open("done").succeed("done")
    navigating(kept.open("running"))
    clock.now += 30
    kept.open("recent").succeed("done")
    clock.now += 31
    assert journal.prune() == 1
    assert [r.record.request_id for r in journal.restore(ROBOT)] == ["running", "recent"]
    journal.close()


def test_finished_requests_trigger_retention_in_the_background(path: Path) -> None:
    journal = open_journal(path, max_per_robot=2)
    kept = Journaled(journal)
    for i in range(PRUNE_EVERY):
        kept.open(f"r{i}", navigate=False).succeed("done")
    expected = [f"r{PRUNE_EVERY - 2}", f"r{PRUNE_EVERY - 1}"]
    wait_until(
        lambda: [r.record.request_id for r in journal.restore(ROBOT)] == expected,
        timeout=5.0,
        what="the housekeeping thread's retention pass",
    )
    journal.close()


def test_a_reused_request_id_replaces_the_old_request(path: Path) -> None:
    journal = open_journal(path)
    first = Journaled(journal)
    first.open("r1").succeed("first")
    second = Journaled(journal)  # a new book: the old r1 has left memory
    run = second.open("r1", created=5.0)
    (restored,) = journal.restore(ROBOT)
    assert restored.record == run.record()
    journal.close()


def test_unreadable_rows_are_skipped_with_a_warning(
    path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    journal = open_journal(path)
    kept = Journaled(journal)
    good = kept.open("good")
    navigating(good)
    for request_id in ("bad-text", "bad-created", "bad-navigate"):
        kept.open(request_id).succeed("done")
    journal.close()

    db = sqlite3.connect(path)
    with db:
        db.execute(
            "UPDATE events SET event = ? WHERE request_id = 'good' AND seq = 2", ("{not json",)
        )
        # An event filed under the wrong sequence number.
        db.execute(
            "UPDATE events SET seq = 9 WHERE request_id = 'good' AND seq = 3",
        )
        db.execute(
            "UPDATE requests SET text = CAST(x'ff00fe' AS TEXT) WHERE request_id = 'bad-text'"
        )
        db.execute("UPDATE requests SET created = 'yesterday' WHERE request_id = 'bad-created'")
        db.execute("UPDATE requests SET navigate = 'perhaps' WHERE request_id = 'bad-navigate'")
        db.execute(
            "INSERT INTO events VALUES ('bot1', 'good', 7, ?)",
            (b"\xff\xfe binary garbage",),
        )
    db.close()

    caplog.set_level(logging.WARNING)
    again = open_journal(path)
    try:
        restored = again.restore(ROBOT)
    finally:
        again.close()
    assert [r.record.request_id for r in restored] == ["good"]
    assert [e.seq for e in restored[0].record.events] == [0, 1, 4]
    warnings = [r.getMessage() for r in caplog.records if r.levelno == logging.WARNING]
    assert len(warnings) == 6, warnings
    assert sum("unreadable event" in w for w in warnings) == 3
    assert sum("unreadable request row" in w for w in warnings) == 3


def test_a_damaged_file_is_set_aside_and_a_new_journal_started(
    path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    path.parent.mkdir(parents=True)
    path.write_bytes(b"this is not an SQLite database" * 100)
    journal = open_journal(path)
    try:
        assert journal.restore(ROBOT) == []
        Journaled(journal).open("r1")
        assert len(journal.restore(ROBOT)) == 1
    finally:
        journal.close()
    aside = [p for p in path.parent.iterdir() if ".unreadable-" in p.name]
    assert len(aside) == 1 and aside[0].read_bytes().startswith(b"this is not")
    assert any("is unreadable" in r.getMessage() for r in caplog.records)


def test_a_journal_that_cannot_be_created_is_a_clear_error(tmp_path: Path) -> None:
    blocker = tmp_path / "a-file"
    blocker.write_text("")
    with pytest.raises(JournalError, match="cannot create the journal's directory"):
        open_journal(blocker / "journal.sqlite3")


def test_a_closed_journal_refuses_a_request_and_the_run_stays_unaccepted(path: Path) -> None:
    journal = open_journal(path)
    kept = Journaled(journal)
    journal.close()
    run = RequestRun(robot=ROBOT, request_id="r1", text="go", publish=kept.publish)
    with pytest.raises(JournalError, match="could not keep request r1"):
        kept.book.open(run)
    assert run.record().events == []
    assert kept.book.get("r1") is None and kept.published == []


# ---------------------------------------------------------------- restoring runs


def restored_run(
    path: Path, request_id: str, published: list[RequestEvent]
) -> tuple[RequestJournal, RequestRun]:
    journal = open_journal(path)
    kept = next(r for r in journal.restore(ROBOT) if r.record.request_id == request_id)
    run = RequestRun.restore(
        kept.record,
        navigate=kept.navigate,
        cancel_reason=kept.cancel_reason,
        publish=published.append,
    )
    return journal, run


def test_a_restored_run_continues_its_seq_and_keeps_its_state(path: Path) -> None:
    journal = open_journal(path)
    original = Journaled(journal).open("r1")
    navigating(original)
    original.attach_goal("goal-1")
    journal.close()

    published: list[RequestEvent] = []
    journal, run = restored_run(path, "r1", published)
    assert run.record() == original.record()
    assert (run.stage, run.goal_id, run.terminal, run.navigate) == (
        S.NAVIGATING,
        "goal-1",
        False,
        True,
    )
    assert after_restart(run) is None  # the robot has its goal: follow it
    journal.close()


def test_a_restored_run_ends_with_the_next_seq_and_its_label(path: Path) -> None:
    journal = open_journal(path)
    navigating(Journaled(journal).open("r1"))
    journal.close()
    published: list[RequestEvent] = []
    journal, run = restored_run(path, "r1", published)
    journal.close()
    assert run.finish_navigation(NavResult(request_id="r1", outcome=NavOutcome.SUCCEEDED))
    (event,) = published
    assert (event.seq, event.stage, event.message) == (5, S.SUCCEEDED, "Arrived at the mailbox")
    assert run.terminal


def test_a_restored_pending_cancel_stops_rather_than_follows(path: Path) -> None:
    journal = open_journal(path)
    original = Journaled(journal).open("r1")
    navigating(original)
    original.attach_goal("goal-1")
    original.request_cancel("cancel requested")
    journal.close()
    published: list[RequestEvent] = []
    journal, run = restored_run(path, "r1", published)
    journal.close()
    assert run.cancel_reason == "cancel requested"
    stops: list[str] = []
    run.on_stop(lambda: stops.append("stop"))
    assert stops == ["stop"]  # whoever follows it is told at once to stop the robot


def test_a_request_whose_events_were_lost_still_ends_and_that_end_is_kept(path: Path) -> None:
    journal = open_journal(path)
    Journaled(journal).open("r1")
    journal.close()
    db = sqlite3.connect(path)
    with db:
        db.execute("DELETE FROM events")
    db.close()

    journal = open_journal(path)
    (kept,) = journal.restore(ROBOT)
    assert kept.record.events == [] and kept.record.stage is S.ACCEPTED
    run = RequestRun.restore(
        kept.record, navigate=True, cancel_reason=None, publish=lambda e: journal.append([e])
    )
    error = after_restart(run)
    assert error is not None and run.fail(error)
    (again,) = journal.restore(ROBOT)
    assert [(e.seq, e.stage) for e in again.record.events] == [(0, S.FAILED)]
    journal.close()


@pytest.mark.parametrize(
    ("stage", "goal_id", "words"),
    [
        (S.ACCEPTED, None, "before the robot had a goal (while accepted)"),
        (S.LOCATING, None, "before the robot had a goal (while locating)"),
    ],
)
def test_unfinished_runs_without_a_goal_on_the_robot_are_interrupted(
    stage: RequestStage, goal_id: str | None, words: str
) -> None:
    run = RequestRun(robot=ROBOT, request_id="r1", text="go", publish=lambda e: None)
    run.accept()
    for next_stage in (S.CAPTURING, S.LOCATING, S.GROUNDING, S.NAVIGATING):
        if run.stage is stage:
            break
        run.advance(next_stage, str(next_stage))
    error = after_restart(run)
    assert error is not None
    assert error.code is ErrorCode.INTERRUPTED
    assert "The coordinator restarted" in error.message and words in error.message


def test_a_navigating_run_is_taken_on_even_without_its_goal_id() -> None:
    # Killed while the navigator was sending: the robot may have the goal.
    run = RequestRun(robot=ROBOT, request_id="r1", text="go", publish=lambda e: None)
    run.accept()
    for next_stage in (S.CAPTURING, S.LOCATING, S.GROUNDING, S.NAVIGATING):
        run.advance(next_stage, str(next_stage))
    assert after_restart(run) is None


def test_a_restored_book_refuses_journaled_ids_and_knows_its_active_request(
    path: Path,
) -> None:
    journal = open_journal(path)
    kept = Journaled(journal)
    kept.open("done").succeed("done")
    driving = kept.open("driving")
    navigating(driving)
    driving.attach_goal("goal-1")
    navigating(kept.open("sending"))  # its goal may be on the robot: it is taken on too
    kept.open("estimate", navigate=False)
    runs = [
        RequestRun.restore(r.record, navigate=r.navigate, cancel_reason=None, publish=kept.publish)
        for r in journal.restore(ROBOT)
    ]
    book = RequestBook(ROBOT, journal_size=10, policy=BusyPolicy.PREEMPT)
    book.restore(runs, journal)
    assert [r.request_id for r in book.runs()] == ["done", "driving", "sending", "estimate"]
    # The robot's active request is the newest it may still drive for.
    active = book.active()
    assert active is not None and active.request_id == "sending"
    with pytest.raises(DuplicateRequest):
        book.open(RequestRun(robot=ROBOT, request_id="done", text="go", publish=kept.publish))
    # New requests of the restored book are journaled too.
    book.open(RequestRun(robot=ROBOT, request_id="new", text="go", publish=kept.publish))
    assert journal.restore(ROBOT)[-1].record.request_id == "new"
    journal.close()


# ---------------------------------------------------------------- the event publisher


def test_the_publisher_journals_each_event_before_it_is_published(
    path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    bus = InMemoryBus()
    journal = open_journal(path)
    publisher = EventPublisher(bus)
    publisher.start(journal)
    key = keys.request_events(ROBOT, "r1")
    seen: list[tuple[int, list[int]]] = []

    def on_event(sample: Sample) -> None:
        event = decode(RequestEvent, sample.payload)
        kept = [r for r in journal.restore(ROBOT) if r.record.request_id == "r1"]
        seen.append((event.seq, [e.seq for k in kept for e in k.record.events]))

    handle = bus.subscribe(key, on_event)
    try:
        book = RequestBook(ROBOT, journal_size=10, policy=BusyPolicy.PREEMPT)
        book.restore([], journal)
        run = RequestRun(
            robot=ROBOT, request_id="r1", text="go", publish=lambda e: publisher.publish(key, e)
        )
        book.open(run)
        navigating(run)
        wait_until(lambda: len(seen) == 5, timeout=5.0, what="five published events")
        # Each event was in the journal by the time it was published.
        assert all(seq in journaled for seq, journaled in seen)

        # A journal that fails does not stop the events: one error says so, not one per batch.
        journal.close()
        caplog.set_level(logging.ERROR)
        assert run.notice("still going")
        wait_until(lambda: len(seen) == 6, timeout=5.0, what="the notice")
        assert run.end_canceled("Canceled: test")
        wait_until(lambda: len(seen) == 7, timeout=5.0, what="the terminal event")
        assert [seq for seq, _ in seen] == list(range(7))
        errors = [r for r in caplog.records if "publishing them anyway" in r.getMessage()]
        assert len(errors) == 1
    finally:
        publisher.close(2.0)
        handle.close()
        bus.close()


def test_remembered_objects_survive_a_reopen_and_forgotten_ones_do_not(path: Path) -> None:
    journal = open_journal(path)
    memory = ObjectMemory()
    sofa, _ = memory.observe(ROBOT, "sofa", Point3(x=-2.5, y=0.0), thumbnail_jpeg="/9j/")
    chair, _ = memory.observe(ROBOT, "chair", Point3(x=3.0, y=1.0))
    journal.keep_objects([sofa, chair], [])
    journal.keep_objects([], [chair.object_id])
    journal.close()

    again = open_journal(path)
    try:
        restored = ObjectMemory()
        restored.load(again.objects())
    finally:
        again.close()
    assert restored.objects(ROBOT) == [sofa]
