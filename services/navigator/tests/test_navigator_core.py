"""Unit tests of the navigator core: wire values, status mapping, one result per goal."""

from __future__ import annotations

import math
from typing import Any

import pytest

from navigator.core.goals import (
    adopted_goal_id,
    feedback_goal_id,
    get_result_values,
    progress_from_feedback,
    send_goal_values,
)
from navigator.core.results import (
    failed_result,
    result_from_response,
    result_from_status,
    result_pending,
    timeout_result,
    unknown_goal_result,
)
from navigator.core.runs import GoalTracker, NavigationRun, StatusEnds
from navigator.core.status import (
    cancel_reply_from_response,
    running_goals,
    status_in,
    unanswered_goal_error,
)
from shared.action import cancel_goal_values, goal_id_text, new_goal_id
from shared.messages import (
    CancelReply,
    ErrorCode,
    NavGoal,
    NavigateCommand,
    NavOutcome,
    NavProgress,
    Point3,
    Pose2D,
)
from shared.ros.codec import (
    CANCEL_GOAL_REQUEST,
    CANCEL_GOAL_RESPONSE,
    NTP_FEEDBACK_MESSAGE,
    NTP_GET_RESULT_REQUEST,
    NTP_GET_RESULT_RESPONSE,
    NTP_SEND_GOAL_REQUEST,
    RosCodec,
)
from shared.ros.codes import CancelReturn, GoalStatus
from shared.ros.convert import pose_stamped
from shared.settings import RosDistro

JAZZY = RosCodec(RosDistro.JAZZY)
HUMBLE = RosCodec(RosDistro.HUMBLE)
GOAL_ID = bytes(range(16, 32))


def roundtrip(codec: RosCodec, typename: str, values: dict[str, Any]) -> Any:
    return codec.decode(codec.encode(codec.build(typename, values)), typename)


def command(yaw: float | None = None, **position: float) -> NavigateCommand:
    return NavigateCommand(
        request_id="r1",
        goal=NavGoal(position=Point3(x=position.get("x", 4.7), y=position.get("y", -1.0)), yaw=yaw),
    )


def test_goal_ids_are_random_uuids() -> None:
    first, second = new_goal_id(), new_goal_id()
    assert len(first) == 16 and first != second
    assert goal_id_text(GOAL_ID) == "10111213-1415-1617-1819-1a1b1c1d1e1f"


def test_send_goal_without_yaw_keeps_identity_orientation() -> None:
    message = roundtrip(JAZZY, NTP_SEND_GOAL_REQUEST, send_goal_values(GOAL_ID, command()))
    assert bytes(bytearray(message.goal_id.uuid)) == GOAL_ID
    pose = message.goal.pose
    assert pose.header.frame_id == "map"
    assert (pose.header.stamp.sec, pose.header.stamp.nanosec) == (0, 0)
    assert (pose.pose.position.x, pose.pose.position.y, pose.pose.position.z) == (4.7, -1.0, 0.0)
    q = pose.pose.orientation
    assert (q.x, q.y, q.z, q.w) == (0.0, 0.0, 0.0, 1.0)
    assert message.goal.behavior_tree == ""


def test_send_goal_with_yaw_sets_the_heading() -> None:
    message = roundtrip(
        JAZZY, NTP_SEND_GOAL_REQUEST, send_goal_values(GOAL_ID, command(yaw=math.pi / 2))
    )
    q = message.goal.pose.pose.orientation
    assert q.z == pytest.approx(math.sqrt(0.5))
    assert q.w == pytest.approx(math.sqrt(0.5))


@pytest.mark.parametrize(
    "bad", [command(x=math.nan), command(y=math.inf), command(yaw=math.nan)], ids=str
)
def test_send_goal_rejects_non_finite_goals(bad: NavigateCommand) -> None:
    with pytest.raises(ValueError, match="finite"):
        send_goal_values(GOAL_ID, bad)


def test_send_goal_rejects_an_empty_frame() -> None:
    bad = NavigateCommand(request_id="r1", goal=NavGoal(frame_id=" ", position=Point3(x=1, y=2)))
    with pytest.raises(ValueError, match="frame_id"):
        send_goal_values(GOAL_ID, bad)


def test_result_and_cancel_requests_name_the_goal() -> None:
    result_request = roundtrip(JAZZY, NTP_GET_RESULT_REQUEST, get_result_values(GOAL_ID))
    assert bytes(bytearray(result_request.goal_id.uuid)) == GOAL_ID
    cancel = roundtrip(JAZZY, CANCEL_GOAL_REQUEST, cancel_goal_values(GOAL_ID))
    assert bytes(bytearray(cancel.goal_info.goal_id.uuid)) == GOAL_ID
    assert (cancel.goal_info.stamp.sec, cancel.goal_info.stamp.nanosec) == (0, 0)
    with pytest.raises(ValueError, match="16 bytes"):
        get_result_values(b"short")


def feedback_message(goal_id: bytes = GOAL_ID) -> object:
    return roundtrip(
        JAZZY,
        NTP_FEEDBACK_MESSAGE,
        {
            "goal_id": {"uuid": list(goal_id)},
            "feedback": {
                "current_pose": pose_stamped(
                    Pose2D(x=1.5, y=-0.25, yaw=math.pi / 2), {"sec": 7, "nanosec": 0}
                ),
                "navigation_time": {"sec": 5, "nanosec": 500_000_000},
                "estimated_time_remaining": {"sec": 12, "nanosec": 0},
                "number_of_recoveries": 1,
                "distance_remaining": 3.25,
            },
        },
    )


def test_feedback_becomes_progress() -> None:
    message = feedback_message()
    assert feedback_goal_id(message) == GOAL_ID
    progress = progress_from_feedback("r1", message)
    assert progress.request_id == "r1"
    assert progress.current_pose.frame_id == "map"
    assert (progress.current_pose.x, progress.current_pose.y) == (1.5, -0.25)
    assert progress.current_pose.yaw == pytest.approx(math.pi / 2)
    assert progress.navigation_time_s == pytest.approx(5.5)
    assert progress.estimated_time_remaining_s == 12.0
    assert progress.number_of_recoveries == 1
    assert progress.distance_remaining == 3.25


def result_response(codec: RosCodec, status: int, **result: object) -> object:
    return roundtrip(codec, NTP_GET_RESULT_RESPONSE, {"status": status, "result": result})


def test_succeeded_status_maps_to_succeeded() -> None:
    pose = Pose2D(x=1.0, y=2.0)
    result = result_from_response(
        "r1", result_response(JAZZY, GoalStatus.SUCCEEDED), final_pose=pose
    )
    assert result.outcome is NavOutcome.SUCCEEDED
    assert (result.error_code, result.error_msg, result.final_pose) == (0, "", pose)


def test_aborted_status_keeps_nav2_error() -> None:
    response = result_response(
        JAZZY, GoalStatus.ABORTED, error_code=9000, error_msg="no valid path found"
    )
    result = result_from_response("r1", response)
    assert result.outcome is NavOutcome.ABORTED
    assert (result.error_code, result.error_msg) == (9000, "no valid path found")


def test_aborted_without_message_gets_one() -> None:
    result = result_from_response("r1", result_response(JAZZY, GoalStatus.ABORTED, error_code=9003))
    assert result.outcome is NavOutcome.ABORTED
    assert "9003" in result.error_msg


def test_canceled_status_maps_to_canceled() -> None:
    result = result_from_response("r1", result_response(JAZZY, GoalStatus.CANCELED))
    assert result.outcome is NavOutcome.CANCELED
    assert result.error_msg


@pytest.mark.parametrize("status", [GoalStatus.UNKNOWN, 42])
def test_unknown_status_is_an_abort_with_a_message(status: int) -> None:
    response = result_response(JAZZY, status)
    assert not result_pending(response)
    result = result_from_response("r1", response)
    assert result.outcome is NavOutcome.ABORTED
    assert "not a final status" in result.error_msg


@pytest.mark.parametrize(
    ("status", "pending"),
    [
        (GoalStatus.ACCEPTED, True),
        (GoalStatus.EXECUTING, True),
        (GoalStatus.CANCELING, True),
        (GoalStatus.SUCCEEDED, False),
        (GoalStatus.CANCELED, False),
        (GoalStatus.ABORTED, False),
    ],
)
def test_running_status_means_ask_again(status: int, pending: bool) -> None:
    assert result_pending(result_response(JAZZY, status)) is pending


def test_humble_empty_result_maps_the_status() -> None:
    succeeded = result_from_response("r1", result_response(HUMBLE, GoalStatus.SUCCEEDED))
    assert succeeded.outcome is NavOutcome.SUCCEEDED
    assert (succeeded.error_code, succeeded.error_msg) == (0, "")
    aborted = result_from_response("r1", result_response(HUMBLE, GoalStatus.ABORTED))
    assert aborted.outcome is NavOutcome.ABORTED and aborted.error_code == 0


def test_preempted_goal_ends_canceled_naming_the_new_request() -> None:
    aborted = result_from_response(
        "r1", result_response(JAZZY, GoalStatus.ABORTED), preempted_by="r2"
    )
    assert aborted.outcome is NavOutcome.CANCELED
    assert "r2" in aborted.error_msg
    # A goal that arrived before the preemption took effect still succeeded.
    done = result_from_response(
        "r1", result_response(JAZZY, GoalStatus.SUCCEEDED), preempted_by="r2"
    )
    assert done.outcome is NavOutcome.SUCCEEDED


def test_timeout_and_failed_results() -> None:
    timeout = timeout_result("r1", 30.0)
    assert timeout.outcome is NavOutcome.TIMEOUT and "30 s" in timeout.error_msg
    canceling = CancelReply(request_id="r1", accepted=True, message="ok")
    assert "accepted a cancel" in timeout_result("r1", 30.0, cancel=canceling).error_msg
    refused = CancelReply(request_id="r1", accepted=False, message="Nav2 did not answer")
    text = timeout_result("r1", 30.0, cancel=refused).error_msg
    assert "(Nav2 did not answer): the robot may still be moving" in text
    failed = failed_result("r1", "garbled")
    assert failed.outcome is NavOutcome.ABORTED and failed.error_msg == "garbled"


def cancel_response(code: int, canceling: list[bytes]) -> object:
    listed = [{"goal_id": {"uuid": list(g)}, "stamp": {"sec": 1, "nanosec": 0}} for g in canceling]
    return roundtrip(JAZZY, CANCEL_GOAL_RESPONSE, {"return_code": code, "goals_canceling": listed})


@pytest.mark.parametrize(
    ("code", "canceling", "known", "accepted", "text"),
    [
        (CancelReturn.ERROR_NONE, [GOAL_ID], None, True, "the goal is CANCELING"),
        (CancelReturn.ERROR_NONE, [], None, False, "without listing the goal"),
        (CancelReturn.ERROR_NONE, [bytes(16)], None, False, "without listing the goal"),
        (CancelReturn.ERROR_REJECTED, [], None, False, "rejected"),
        (CancelReturn.ERROR_UNKNOWN_GOAL_ID, [], None, False, "does not know"),
        (CancelReturn.ERROR_GOAL_TERMINATED, [], None, False, "canceling or has ended"),
        (
            CancelReturn.ERROR_GOAL_TERMINATED,
            [],
            GoalStatus.CANCELING,
            False,
            "already canceling",
        ),
        (CancelReturn.ERROR_GOAL_TERMINATED, [], GoalStatus.SUCCEEDED, False, "(SUCCEEDED)"),
        (9, [], None, False, "code 9"),
    ],
)
def test_cancel_response_maps_return_codes(
    code: int, canceling: list[bytes], known: GoalStatus | None, accepted: bool, text: str
) -> None:
    response = cancel_response(code, canceling)
    reply = cancel_reply_from_response("r1", GOAL_ID, response, known=known)
    assert reply.accepted is accepted
    assert text in reply.message


def test_an_accepted_cancel_does_not_claim_the_robot_stopped() -> None:
    reply = cancel_reply_from_response("r1", GOAL_ID, cancel_response(0, [GOAL_ID]))
    assert "stopped only once the goal's result says CANCELED" in reply.message


def test_adopted_goal_id_is_read_from_its_text() -> None:
    assert adopted_goal_id(command()) is None
    adopt = command().model_copy(update={"adopt_goal_id": goal_id_text(GOAL_ID)})
    assert adopted_goal_id(adopt) == GOAL_ID
    with pytest.raises(ValueError, match="adopt_goal_id: 'nope' is not a goal id"):
        adopted_goal_id(command().model_copy(update={"adopt_goal_id": "nope"}))


@pytest.mark.parametrize(
    ("status", "outcome", "text"),
    [
        (GoalStatus.SUCCEEDED, NavOutcome.SUCCEEDED, ""),
        (GoalStatus.CANCELED, NavOutcome.CANCELED, "status says the goal was CANCELED"),
        (GoalStatus.ABORTED, NavOutcome.ABORTED, "status says Nav2 ABORTED the goal"),
    ],
)
def test_a_status_only_end_says_what_the_robot_said(
    status: GoalStatus, outcome: NavOutcome, text: str
) -> None:
    result = result_from_status("r1", status, final_pose=Pose2D(x=1.0, y=2.0))
    assert (result.outcome, result.error_code) == (outcome, 0)
    assert text in result.error_msg if text else result.error_msg == ""
    assert result.final_pose == Pose2D(x=1.0, y=2.0)


def test_a_status_only_end_of_a_preempted_goal_is_canceled() -> None:
    result = result_from_status("r1", GoalStatus.ABORTED, preempted_by="r2")
    assert result.outcome is NavOutcome.CANCELED and "r2" in result.error_msg
    succeeded = result_from_status("r1", GoalStatus.SUCCEEDED, preempted_by="r2")
    assert succeeded.outcome is NavOutcome.SUCCEEDED


@pytest.mark.parametrize("status", [GoalStatus.EXECUTING, GoalStatus.CANCELING, GoalStatus.UNKNOWN])
def test_a_running_status_is_no_end(status: GoalStatus) -> None:
    with pytest.raises(ValueError, match="not a final status"):
        result_from_status("r1", status)


def test_a_goal_the_server_forgot_is_an_abort_saying_the_end_is_unknown() -> None:
    result = unknown_goal_result("r1", goal_id_text(GOAL_ID))
    assert result.outcome is NavOutcome.ABORTED
    assert goal_id_text(GOAL_ID) in result.error_msg and "unknown" in result.error_msg


def test_status_in_takes_the_furthest_status_and_running_goals_lists_running_ones() -> None:
    other = bytes(16)
    old = [(GOAL_ID, 1, 0, int(GoalStatus.EXECUTING)), (other, 1, 0, int(GoalStatus.ABORTED))]
    new = [(GOAL_ID, 1, 0, int(GoalStatus.SUCCEEDED))]
    assert status_in([old, new], GOAL_ID) is GoalStatus.SUCCEEDED
    assert status_in([new, old], GOAL_ID) is GoalStatus.SUCCEEDED
    assert status_in([new], other) is None
    assert status_in([], GOAL_ID) is None
    assert running_goals(old) == [(GOAL_ID, GoalStatus.EXECUTING)]
    assert running_goals([(GOAL_ID, 1, 0, 3), (other, 1, 0, 1), (bytes(15) + b"x", 1, 0, 9)]) == [
        (GOAL_ID, GoalStatus.CANCELING),
        (other, GoalStatus.ACCEPTED),
    ]


def test_a_run_keeps_the_first_end_the_status_told() -> None:
    run = NavigationRun("bot1", "r1", GOAL_ID, adopted=True)
    assert run.robot_status is None
    assert not run.note_status(GoalStatus.EXECUTING)
    assert run.robot_status is GoalStatus.EXECUTING
    assert run.note_status(GoalStatus.CANCELED)
    assert not run.note_status(GoalStatus.CANCELED)
    assert not run.note_status(GoalStatus.EXECUTING)  # a late sample takes nothing back
    assert run.robot_status is GoalStatus.CANCELED
    done = NavigationRun("bot1", "r2", GOAL_ID)
    done.emit_result(timeout_result("r2", 1.0), lambda result: None)
    assert not done.note_status(GoalStatus.SUCCEEDED)  # its result is out already


def test_a_sent_goal_has_its_end_reported_only_once_nav2_took_it() -> None:
    run = NavigationRun("bot1", "r1", GOAL_ID)
    assert not run.taken
    assert not run.note_status(GoalStatus.CANCELED)  # its send unanswered: not the caller's
    assert run.take()  # taken after all: the end the robot told is now one to report
    assert run.taken and NavigationRun("bot1", "r2", GOAL_ID, adopted=True).taken


REFUSED = CancelReply(request_id="r1", accepted=False, message="no answer")
CANCELING = CancelReply(request_id="r1", accepted=True, message="CANCELING")


@pytest.mark.parametrize(
    ("cancel", "code", "status", "read", "unreachable", "expected", "says"),
    [
        # The robot's word that the goal ended, or that it has none: not given, not moving.
        (CANCELING, 0, GoalStatus.CANCELED, True, False, "navigation_unavailable", "CANCELED"),
        (REFUSED, None, GoalStatus.SUCCEEDED, False, False, "navigation_unavailable", "ended"),
        (REFUSED, 2, None, False, False, "navigation_unavailable", "no such goal"),
        (REFUSED, None, None, True, False, "navigation_unavailable", "does not list"),
        (REFUSED, None, None, False, True, "navigation_unavailable", "no Nav2 reachable"),
        # Anything less: the robot may have the goal.
        (CANCELING, 0, GoalStatus.CANCELING, True, False, "stop_unconfirmed", "CANCELING"),
        (REFUSED, None, GoalStatus.EXECUTING, True, True, "stop_unconfirmed", "EXECUTING"),
        (CANCELING, 0, None, False, False, "stop_unconfirmed", "had taken the goal"),
        (REFUSED, 3, None, True, False, "stop_unconfirmed", "had taken the goal"),
        (REFUSED, 1, None, True, True, "stop_unconfirmed", "had taken the goal"),
        (REFUSED, None, None, False, False, "stop_unconfirmed", "status is unknown"),
    ],
)
def test_a_goal_whose_send_got_no_answer_is_not_given_only_on_the_robots_word(
    cancel: CancelReply,
    code: int | None,
    status: GoalStatus | None,
    read: bool,
    unreachable: bool,
    expected: str,
    says: str,
) -> None:
    error = unanswered_goal_error(
        "Nav2 did not answer the goal within 3 s",
        "goal",
        cancel=cancel,
        cancel_code=code,
        status=status,
        status_read=read,
        unreachable=unreachable,
    )
    assert error.code is ErrorCode(expected)
    assert error.message.startswith("Nav2 did not answer the goal within 3 s; ")
    assert says in error.message
    if error.code is ErrorCode.STOP_UNCONFIRMED:
        assert error.message.endswith("may still be moving")
    else:
        assert "may" not in error.message


def test_status_ends_are_due_after_their_grace_unless_the_result_came() -> None:
    ends = StatusEnds(grace_s=2.0)
    first, second = NavigationRun("bot1", "r1", GOAL_ID), NavigationRun("bot1", "r2", bytes(16))
    assert ends.next_due() is None
    ends.add(first, now=10.0)
    ends.add(second, now=11.0)
    ends.add(first, now=11.5)  # a repeated end keeps its first grace
    assert ends.next_due() == 12.0
    assert ends.pop_due(11.9) == []
    assert ends.pop_due(12.0) == [first]
    second.emit_result(timeout_result("r2", 1.0), lambda result: None)
    assert ends.pop_due(12.5) == []  # its result came: dropped, not due
    assert ends.next_due() is None


def progress(distance: float) -> NavProgress:
    return NavProgress(
        request_id="r1",
        current_pose=Pose2D(x=distance, y=0.0),
        distance_remaining=distance,
        navigation_time_s=0.0,
        estimated_time_remaining_s=0.0,
        number_of_recoveries=0,
    )


def test_run_publishes_one_result_and_no_progress_after_it() -> None:
    run = NavigationRun("bot1", "r1", GOAL_ID)
    published: list[object] = []
    assert run.emit_progress(progress(2.0), published.append)
    assert run.final_pose == Pose2D(x=2.0, y=0.0)
    first = timeout_result("r1", 1.0)
    assert run.emit_result(first, published.append)
    assert run.finished
    assert not run.emit_result(failed_result("r1", "late"), published.append)
    assert not run.emit_progress(progress(1.0), published.append)
    assert published == [progress(2.0), first]


def test_tracker_keeps_one_active_goal_per_robot() -> None:
    tracker = GoalTracker()
    first = NavigationRun("bot1", "r1", new_goal_id())
    second = NavigationRun("bot1", "r2", new_goal_id())
    other_robot = NavigationRun("bot2", "r1", new_goal_id())
    assert tracker.register(first) is None
    assert tracker.register(NavigationRun("bot1", "r1", new_goal_id())) is first
    assert tracker.register(second) is None and tracker.register(other_robot) is None
    assert tracker.activate(first) is None
    assert tracker.activate(other_robot) is None
    assert tracker.activate(second) is first
    assert first.preempted_by == "r2"
    assert tracker.active("bot1") is second and tracker.active("bot2") is other_robot
    assert tracker.by_goal(first.goal_id) is first
    assert tracker.by_request("bot2", "r1") is other_robot
    tracker.remove(first)
    assert tracker.by_goal(first.goal_id) is None
    assert tracker.active("bot1") is second
    tracker.remove(second)
    assert tracker.active("bot1") is None
    assert tracker.by_request("bot1", "r2") is None


def test_a_finished_run_is_not_preempted() -> None:
    tracker = GoalTracker()
    first = NavigationRun("bot1", "r1", new_goal_id())
    tracker.register(first)
    tracker.activate(first)
    first.emit_result(timeout_result("r1", 1.0), lambda result: None)
    second = NavigationRun("bot1", "r2", new_goal_id())
    tracker.register(second)
    assert tracker.activate(second) is None
    assert first.preempted_by is None


def test_tracker_finds_a_conflict_by_request_or_goal() -> None:
    tracker = GoalTracker()
    first = NavigationRun("bot1", "r1", GOAL_ID)
    assert tracker.register(first) is None
    same_goal = NavigationRun("bot1", "r9", GOAL_ID, adopted=True)
    assert tracker.conflict(same_goal) is first
    assert tracker.register(same_goal) is first
    assert tracker.by_goal(GOAL_ID) is first
    first.emit_result(timeout_result("r1", 1.0), lambda result: None)
    # A finished run is in nobody's way; the goal may be followed again (re-adopted).
    assert tracker.by_request("bot1", "r1") is None
    again = NavigationRun("bot1", "r1", GOAL_ID, adopted=True)
    assert tracker.register(again) is None
    tracker.remove(first)  # the old run's thread ends late: the new run stays
    assert tracker.by_goal(GOAL_ID) is again
    assert tracker.runs() == [again] and tracker.runs("bot2") == []


def test_an_adopted_run_becomes_active_only_if_the_robot_has_none() -> None:
    tracker = GoalTracker()
    sent = NavigationRun("bot1", "r1", new_goal_id())
    adopted = NavigationRun("bot1", "r2", new_goal_id(), adopted=True)
    tracker.register(sent)
    tracker.register(adopted)
    tracker.activate(sent)
    assert not tracker.activate_if_idle(adopted)
    assert tracker.active("bot1") is sent and sent.preempted_by is None
    sent.emit_result(timeout_result("r1", 1.0), lambda result: None)
    assert tracker.activate_if_idle(adopted)
    assert tracker.active("bot1") is adopted
