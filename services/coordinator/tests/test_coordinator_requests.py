"""The request state machine and journal, driven directly (no bus, no other services)."""

from __future__ import annotations

import pytest

from coordinator.core.book import BusyPolicy, DuplicateRequest, RequestBook, RobotBusy
from coordinator.core.lifecycle import CancelOutcome, RequestRun, new_request_id
from shared.messages import (
    BBox,
    Detection,
    ErrorCode,
    ErrorInfo,
    GoalEstimate,
    GroundingMethod,
    NavGoal,
    NavOutcome,
    NavProgress,
    NavResult,
    Point3,
    Pose2D,
    RequestEvent,
    RequestStage,
)

S = RequestStage
MAILBOX = Detection(label="mailbox", bbox=BBox(x_min=10, y_min=10, x_max=50, y_max=90))
ESTIMATE = GoalEstimate(
    target=Point3(x=5.0, y=-1.0),
    goal=NavGoal(position=Point3(x=4.7, y=-1.0)),
    depth_m=4.0,
    pixel=(30.0, 50.0),
    standoff_m=0.3,
    method=GroundingMethod.PAPER,
)


class Clock:
    def __init__(self) -> None:
        self.now = 0.0

    def __call__(self) -> float:
        return self.now


def make_run(
    published: list[RequestEvent], clock: Clock | None = None, request_id: str = "r1"
) -> RequestRun:
    return RequestRun(
        robot="bot1",
        request_id=request_id,
        text="I need to send a letter",
        publish=published.append,
        progress_interval_s=0.5,
        clock=clock or Clock(),
    )


def to_navigating(run: RequestRun) -> None:
    run.accept()
    assert run.advance(S.CAPTURING, "capturing")
    assert run.advance(S.LOCATING, "locating")
    assert run.advance(S.GROUNDING, "found", reply="I found a mailbox.", detection=MAILBOX)
    assert run.advance(S.NAVIGATING, "going", goal=ESTIMATE)


def progress(distance: float) -> NavProgress:
    return NavProgress(
        request_id="r1",
        current_pose=Pose2D(x=0.0, y=0.0),
        distance_remaining=distance,
        navigation_time_s=1.0,
        estimated_time_remaining_s=2.0,
        number_of_recoveries=0,
    )


def result(outcome: NavOutcome, error_msg: str = "", error_code: int = 0) -> NavResult:
    return NavResult(request_id="r1", outcome=outcome, error_msg=error_msg, error_code=error_code)


def assert_well_formed(events: list[RequestEvent]) -> None:
    assert [e.seq for e in events] == list(range(len(events)))
    assert events[0].stage is S.ACCEPTED
    assert [e.stage.terminal for e in events].count(True) == 1
    assert events[-1].stage.terminal


def test_success_emits_every_stage_once_in_order() -> None:
    published: list[RequestEvent] = []
    clock = Clock()
    run = make_run(published, clock)
    to_navigating(run)
    assert run.progress(progress(3.0))
    assert not run.progress(progress(2.9))  # throttled
    clock.now = 0.6
    assert run.progress(progress(2.0))
    assert run.finish_navigation(result(NavOutcome.SUCCEEDED))
    assert_well_formed(published)
    assert [e.stage for e in published] == [
        S.ACCEPTED,
        S.CAPTURING,
        S.LOCATING,
        S.GROUNDING,
        S.NAVIGATING,
        S.NAVIGATING,
        S.NAVIGATING,
        S.SUCCEEDED,
    ]
    assert published[3].reply == "I found a mailbox." and published[3].detection == MAILBOX
    assert published[4].goal == ESTIMATE
    assert [e.progress.distance_remaining for e in published[5:7] if e.progress] == [3.0, 2.0]
    assert published[-1].result is not None and "mailbox" in published[-1].message
    record = run.record()
    assert (record.stage, record.reply, record.text) == (
        S.SUCCEEDED,
        "I found a mailbox.",
        "I need to send a letter",
    )
    assert record.events == published
    assert run.terminal


def test_nothing_follows_the_terminal_event() -> None:
    published: list[RequestEvent] = []
    run = make_run(published)
    to_navigating(run)
    assert run.fail(ErrorInfo(code=ErrorCode.NAVIGATION_FAILED, message="stuck"))
    count = len(published)
    assert not run.succeed("late")
    assert not run.end_canceled("late")
    assert not run.fail(ErrorInfo(code=ErrorCode.INTERNAL, message="late"))
    assert not run.progress(progress(1.0))
    assert not run.finish_navigation(result(NavOutcome.SUCCEEDED))
    assert run.request_cancel("late") is CancelOutcome.ENDED
    assert len(published) == count
    assert published[-1].error == ErrorInfo(code=ErrorCode.NAVIGATION_FAILED, message="stuck")
    assert_well_formed(published)


def test_a_stage_cannot_be_skipped_or_repeated() -> None:
    run = make_run([])
    with pytest.raises(ValueError, match="never accepted"):
        run.advance(S.CAPTURING, "too early")
    run.accept()
    with pytest.raises(ValueError, match="already accepted"):
        run.accept()
    with pytest.raises(ValueError):
        run.advance(S.LOCATING, "skipping capture")
    assert run.advance(S.CAPTURING, "ok")
    with pytest.raises(ValueError):
        run.advance(S.CAPTURING, "again")
    with pytest.raises(ValueError):
        run.advance(S.SUCCEEDED, "terminal stages are not advanced to")


def test_progress_only_while_navigating() -> None:
    published: list[RequestEvent] = []
    run = make_run(published)
    run.accept()
    assert not run.progress(progress(1.0))
    assert len(published) == 1


def test_not_found_keeps_the_vlm_reply() -> None:
    published: list[RequestEvent] = []
    run = make_run(published)
    run.accept()
    run.advance(S.CAPTURING, "c")
    run.advance(S.LOCATING, "l")
    run.fail(
        ErrorInfo(code=ErrorCode.TARGET_NOT_FOUND, message="not found"),
        reply="I cannot see a mailbox.",
    )
    assert published[-1].reply == "I cannot see a mailbox."
    assert run.record().reply == "I cannot see a mailbox."
    assert_well_formed(published)


@pytest.mark.parametrize("stage", [S.ACCEPTED, S.CAPTURING, S.LOCATING, S.GROUNDING])
def test_cancel_before_navigating_ends_at_once(stage: RequestStage) -> None:
    published: list[RequestEvent] = []
    run = make_run(published)
    run.accept()
    working = [S.ACCEPTED, S.CAPTURING, S.LOCATING, S.GROUNDING, S.NAVIGATING]
    for step in working[1 : working.index(stage) + 1]:
        assert run.advance(step, "step")
    assert run.request_cancel("cancel requested") is CancelOutcome.CANCELED
    assert published[-1].stage is S.CANCELED
    assert published[-1].message == "Canceled: cancel requested"
    # The step that was in flight returns and finds the request over.
    assert not run.advance(working[working.index(stage) + 1], "dropped")
    assert_well_formed(published)


def test_cancel_while_navigating_waits_for_the_navigation() -> None:
    published: list[RequestEvent] = []
    run = make_run(published)
    to_navigating(run)
    calls: list[str] = []
    run.on_stop(lambda: calls.append("first"))
    assert calls == []
    assert run.request_cancel("superseded by request r2") is CancelOutcome.PENDING
    assert run.request_cancel("again") is CancelOutcome.PENDING
    assert calls == ["first"]
    assert not run.terminal
    run.on_stop(lambda: calls.append("late"))  # registered after the cancel: called at once
    assert calls == ["first", "late"]
    assert run.finish_navigation(result(NavOutcome.ABORTED, "preempted"))
    assert calls == ["first", "late", "first", "late"]  # and both again at the end
    run.on_stop(lambda: calls.append("after the end"))
    assert calls[-1] == "after the end"
    assert published[-1].stage is S.CANCELED
    assert published[-1].message == "Canceled: superseded by request r2"
    assert published[-1].result is not None
    assert_well_formed(published)


def test_arrival_beats_a_late_cancel() -> None:
    published: list[RequestEvent] = []
    run = make_run(published)
    to_navigating(run)
    run.request_cancel("cancel requested")
    run.finish_navigation(result(NavOutcome.SUCCEEDED))
    assert published[-1].stage is S.SUCCEEDED


@pytest.mark.parametrize(
    ("outcome", "stage", "code"),
    [
        (NavOutcome.ABORTED, S.FAILED, ErrorCode.NAVIGATION_FAILED),
        (NavOutcome.TIMEOUT, S.FAILED, ErrorCode.TIMEOUT),
        (NavOutcome.CANCELED, S.CANCELED, None),
    ],
)
def test_navigation_outcomes(outcome: NavOutcome, stage: RequestStage, code: ErrorCode) -> None:
    published: list[RequestEvent] = []
    run = make_run(published)
    to_navigating(run)
    run.finish_navigation(result(outcome, "no valid path", 9000))
    last = published[-1]
    assert last.stage is stage
    assert (last.error.code if last.error else None) is code
    assert "no valid path" in last.message
    assert last.result == result(outcome, "no valid path", 9000)


@pytest.mark.parametrize(
    ("error_code", "error_msg", "message"),
    [
        (
            206,
            "failed to plan from (0.00, 0.00) to (5.00, -1.00): the goal is inside the mailbox",
            "Could not reach the mailbox: the goal is inside an obstacle (Nav2 error 206 "
            "GOAL_OCCUPIED) — failed to plan from (0.00, 0.00) to (5.00, -1.00): the goal is "
            "inside the mailbox",
        ),
        # Jazzy's BT navigator passes the code but no message: the code alone explains it.
        (
            208,
            "",
            "Could not reach the mailbox: no path leads to the goal (Nav2 error 208 NO_VALID_PATH)",
        ),
        (
            105,
            "",
            "Could not reach the mailbox: the robot stopped making progress (Nav2 error 105 "
            "FAILED_TO_MAKE_PROGRESS)",
        ),
        (4242, "", "Could not reach the mailbox: error code 4242"),
        (0, "preempted by goal 12ab", "Could not reach the mailbox: preempted by goal 12ab"),
    ],
)
def test_nav2_error_codes_are_explained_to_the_user(
    error_code: int, error_msg: str, message: str
) -> None:
    published: list[RequestEvent] = []
    run = make_run(published)
    to_navigating(run)
    assert run.finish_navigation(result(NavOutcome.ABORTED, error_msg, error_code))
    last = published[-1]
    assert last.stage is S.FAILED and last.message == message
    assert last.error == ErrorInfo(code=ErrorCode.NAVIGATION_FAILED, message=message)
    assert last.result is not None and last.result.error_code == error_code


def test_request_ids_are_fresh_and_valid() -> None:
    first, second = new_request_id(), new_request_id()
    assert first != second and len(first) == 32 and first.isalnum()


def book_run(published: list[RequestEvent], request_id: str) -> RequestRun:
    return make_run(published, request_id=request_id)


def test_book_refuses_duplicate_ids() -> None:
    book = RequestBook("bot1", journal_size=10, policy=BusyPolicy.PREEMPT)
    published: list[RequestEvent] = []
    assert book.open(book_run(published, "r1")) is None
    with pytest.raises(DuplicateRequest):
        book.open(book_run(published, "r1"))
    assert len(published) == 1  # the duplicate was never accepted


def test_book_preempt_returns_the_displaced_request() -> None:
    book = RequestBook("bot1", journal_size=10, policy=BusyPolicy.PREEMPT)
    first, second = book_run([], "r1"), book_run([], "r2")
    book.open(first)
    assert book.active() is first
    assert book.open(second) is first
    assert book.active() is second
    assert second.record().events[0].stage is S.ACCEPTED


def test_book_reject_refuses_while_busy() -> None:
    book = RequestBook("bot1", journal_size=10, policy=BusyPolicy.REJECT)
    first = book_run([], "r1")
    book.open(first)
    with pytest.raises(RobotBusy) as info:
        book.open(book_run([], "r2"))
    assert info.value.active_request == "r1"
    assert book.get("r2") is None
    first.fail(ErrorInfo(code=ErrorCode.NO_FRAME, message="no frame"))
    assert book.active() is None
    assert book.open(book_run([], "r3")) is None


def test_journal_drops_the_oldest_finished_requests() -> None:
    book = RequestBook("bot1", journal_size=2, policy=BusyPolicy.PREEMPT)
    runs = [book_run([], f"r{i}") for i in range(4)]
    book.open(runs[0])
    book.open(runs[1])
    book.open(runs[2])  # nothing has ended: all three stay reachable
    assert [r.request_id for r in book.runs()] == ["r0", "r1", "r2"]
    runs[1].fail(ErrorInfo(code=ErrorCode.NO_FRAME, message="x"))
    runs[0].fail(ErrorInfo(code=ErrorCode.NO_FRAME, message="x"))
    book.open(runs[3])
    assert [r.request_id for r in book.runs()] == ["r2", "r3"]
    assert book.get("r0") is None and book.get("r3") is runs[3]
