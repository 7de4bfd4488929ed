"""Unit tests of the navigator core: wire values, status mapping, one result per goal."""

from __future__ import annotations

import math

import pytest

from navigator.core import (
    GoalTracker,
    NavigationRun,
    cancel_reply_from_response,
    failed_result,
    feedback_goal_id,
    get_result_values,
    progress_from_feedback,
    result_from_response,
    result_pending,
    send_goal_values,
    timeout_result,
)
from shared.action import cancel_goal_values, goal_id_text, new_goal_id
from shared.messages import NavGoal, NavigateCommand, NavOutcome, NavProgress, Point3, Pose2D
from shared.ros import (
    CANCEL_GOAL_REQUEST,
    CANCEL_GOAL_RESPONSE,
    NTP_FEEDBACK_MESSAGE,
    NTP_GET_RESULT_REQUEST,
    NTP_GET_RESULT_RESPONSE,
    NTP_SEND_GOAL_REQUEST,
    CancelReturn,
    GoalStatus,
    RosCodec,
    pose_stamped,
)
from shared.settings import RosDistro

JAZZY = RosCodec(RosDistro.JAZZY)
HUMBLE = RosCodec(RosDistro.HUMBLE)
GOAL_ID = bytes(range(16, 32))


def roundtrip(codec: RosCodec, typename: str, values: dict) -> object:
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
    failed = failed_result("r1", "garbled")
    assert failed.outcome is NavOutcome.ABORTED and failed.error_msg == "garbled"


@pytest.mark.parametrize(
    ("code", "accepted", "text"),
    [
        (CancelReturn.ERROR_NONE, True, "canceling"),
        (CancelReturn.ERROR_REJECTED, False, "rejected"),
        (CancelReturn.ERROR_UNKNOWN_GOAL_ID, False, "does not know"),
        (CancelReturn.ERROR_GOAL_TERMINATED, False, "already finished"),
        (9, False, "code 9"),
    ],
)
def test_cancel_response_maps_return_codes(code: int, accepted: bool, text: str) -> None:
    response = roundtrip(JAZZY, CANCEL_GOAL_RESPONSE, {"return_code": code})
    reply = cancel_reply_from_response("r1", response)
    assert reply.accepted is accepted
    assert text in reply.message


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
    assert tracker.register(first)
    assert not tracker.register(NavigationRun("bot1", "r1", new_goal_id()))
    assert tracker.register(second) and tracker.register(other_robot)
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
