"""A request's whole lifecycle over the bus, with the other services as in-test queryables."""

from __future__ import annotations

import math
import threading

import numpy as np
import pytest

from shared import keys
from shared.bus import query_model
from shared.messages import (
    CameraIntrinsics,
    ErrorCode,
    ErrorInfo,
    LocateQuery,
    LocateResult,
    NavOutcome,
    RequestRecord,
    RequestStage,
    SubmitReply,
)
from shared.ros.codec import IMAGE, RosCodec
from shared.ros.images import image_to_array
from tooling.procs import wait_until

WAIT_S = 5.0

S = RequestStage
ROBOT = "bot1"
TEXT = "I need to send a letter"
S45 = math.sqrt(0.5)


def stages(events) -> list[RequestStage]:
    return [e.stage for e in events]


def navigating(world, request_id: str = "r1"):
    """Submit with a fresh frame and wait until the navigator has the goal."""
    sent = len(world.navigator.commands)
    world.ready()
    assert world.submit(TEXT, request_id).accepted
    command = world.navigator.wait_command(sent)
    assert command.request_id == request_id
    return command


def test_success_end_to_end(world) -> None:
    world.start()
    color, depth = world.ready()
    assert world.submit(TEXT, "r1") == SubmitReply(request_id="r1", accepted=True)

    command = world.navigator.wait_command()
    assert command.request_id == "r1"
    # The box centre is the principal point: 2 m straight ahead of the camera.
    assert command.goal.position.x == pytest.approx(3.0)
    assert command.goal.position.y == pytest.approx(3.1)
    world.events.wait_stage("r1", S.NAVIGATING)
    world.navigator.progress("r1", 2.0)
    world.navigator.progress("r1", 1.0)
    world.navigator.finish("r1", NavOutcome.SUCCEEDED)
    events = world.events.wait_terminal("r1")

    world.assert_well_formed(events)
    assert stages(events) == [
        S.ACCEPTED,
        S.CAPTURING,
        S.LOCATING,
        S.GROUNDING,
        S.NAVIGATING,
        S.NAVIGATING,
        S.NAVIGATING,
        S.SUCCEEDED,
    ]
    assert all(e.robot == ROBOT and e.request_id == "r1" for e in events)
    assert all(a.stamp <= b.stamp for a, b in zip(events, events[1:], strict=False))
    grounding_event = events[3]
    assert grounding_event.reply == world.vlm.result.reply
    assert grounding_event.detection == world.vlm.result.detections[1]  # the larger box
    assert events[4].goal is not None and events[4].goal.goal == command.goal
    assert [e.progress.distance_remaining for e in events[5:7] if e.progress] == [2.0, 1.0]
    assert events[-1].result is not None and events[-1].result.outcome is NavOutcome.SUCCEEDED
    assert "mailbox" in events[-1].message

    # The services got the robot's own bytes, untouched, and the right metadata.
    vlm_payload, locate = world.vlm.calls[0]
    assert vlm_payload == color
    assert locate == LocateQuery(request_id="r1", text=TEXT)
    depth_payload, goal_query = world.grounding.calls[0]
    # Grounding gets the box (22..42 x 14..34) widened by depth_margin_px (8), clipped.
    assert goal_query.depth_offset == (14, 6)
    codec = RosCodec()
    sent, full = (codec.decode(cdr, IMAGE) for cdr in (depth_payload, depth))
    assert (sent.encoding, sent.header.stamp, sent.header.frame_id) == (
        full.encoding,
        full.header.stamp,
        full.header.frame_id,
    )
    assert np.array_equal(image_to_array(sent), image_to_array(full)[6:43, 14:51])
    assert goal_query.label == "mailbox"
    # The robot names the map to check against; no method set: grounding's default applies.
    assert goal_query.robot == ROBOT and goal_query.method is None
    assert goal_query.bbox == world.vlm.result.detections[1].bbox
    assert goal_query.intrinsics == CameraIntrinsics(
        width=64, height=48, fx=50.0, fy=50.0, cx=32.0, cy=24.0
    )
    t = goal_query.camera_to_map
    assert (t.parent_frame, t.child_frame) == ("map", "camera_color_optical_frame")
    # The base at the image stamp (map -> odom adds 1 m in x), for robust's standoff.
    base = goal_query.robot_position
    assert base is not None and (base.x, base.y) == pytest.approx((3.0, 1.0))
    # At the image stamp the base is halfway between its two /tf samples (x 1.9 and 2.1).
    assert (t.translation.x, t.translation.y, t.translation.z) == pytest.approx((3.0, 1.1, 0.3))
    # Facing +y with z forward: a -90 deg turn about x.
    rotation = (t.rotation.x, t.rotation.y, t.rotation.z, t.rotation.w)
    assert rotation == pytest.approx((-S45, 0.0, 0.0, S45))

    record = query_model(
        world.bus, keys.request(ROBOT, "r1"), RequestRecord, timeout=5.0, service="coordinator"
    )
    assert (record.stage, record.text, record.reply) == (S.SUCCEEDED, TEXT, world.vlm.result.reply)
    assert record.events == events


def test_progress_events_are_throttled(world) -> None:
    world.start(progress_interval_s=60.0)
    navigating(world)
    for distance in (3.0, 2.0, 1.0):
        world.navigator.progress("r1", distance)
    world.navigator.finish("r1", NavOutcome.SUCCEEDED)
    events = world.events.wait_terminal("r1")
    relayed = [e.progress.distance_remaining for e in events if e.progress is not None]
    assert relayed == [3.0]


def failed(world, request_id: str = "r1"):
    events = world.events.wait_terminal(request_id)
    world.assert_well_formed(events)
    assert events[-1].stage is S.FAILED
    assert events[-1].error is not None
    return events


def test_no_frame(world) -> None:
    world.start()
    world.robot.publish_tf()
    assert world.submit(TEXT, "r1").accepted
    events = failed(world)
    assert stages(events) == [S.ACCEPTED, S.CAPTURING, S.FAILED]
    assert events[-1].error.code is ErrorCode.NO_FRAME
    assert world.vlm.calls == []


def test_no_tf_at_the_image_stamp(world) -> None:
    world.start()
    world.robot.publish_frame()
    assert world.submit(TEXT, "r1").accepted
    events = failed(world)
    assert events[-1].error.code is ErrorCode.TF_UNAVAILABLE
    assert world.vlm.calls == []


@pytest.mark.parametrize(
    ("error", "expected"),
    [
        # The query ends with no answer before its timeout: the vlm went away mid-answer.
        (None, ErrorCode.VLM_UNAVAILABLE),
        (
            ErrorInfo(code=ErrorCode.VLM_UNAVAILABLE, message="VLM server down"),
            ErrorCode.VLM_UNAVAILABLE,
        ),
    ],
)
def test_vlm_not_answering(world, error: ErrorInfo | None, expected: ErrorCode) -> None:
    world.start()
    world.vlm.silent = error is None
    world.vlm.error = error
    world.ready()
    assert world.submit(TEXT, "r1").accepted
    events = failed(world)
    assert stages(events)[-2:] == [S.LOCATING, S.FAILED]
    assert events[-1].error.code is expected
    assert world.grounding.calls == []


def test_a_vlm_slower_than_the_bound_is_a_timeout_not_an_absence(world) -> None:
    world.start(vlm_timeout_s=0.3)
    world.vlm.hold = threading.Event()
    world.ready()
    try:
        assert world.submit(TEXT, "r1").accepted
        events = failed(world)
    finally:
        world.vlm.hold.set()
    assert events[-1].error.code is ErrorCode.VLM_TIMEOUT
    assert "did not answer within 0.3 s" in events[-1].message


def test_a_preempted_request_abandons_its_vlm_call_at_once(world) -> None:
    world.start()
    world.vlm.hold = threading.Event()
    abandoned: list[str] = []
    world.bus.subscribe(keys.vlm_cancel(), lambda sample: abandoned.append(sample.key))
    world.ready()
    try:
        assert world.submit(TEXT, "r1").accepted
        assert world.vlm.called.wait(WAIT_S)
        assert world.submit(TEXT, "r2", navigate=False).accepted  # estimate-only: no preemption
        assert world.events.wait_stage("r1", S.LOCATING)[-1].stage is S.LOCATING
        assert world.cancel("r1").accepted
        events = world.events.wait_terminal("r1")
        assert events[-1].stage is S.CANCELED
        wait_until(lambda: abandoned == [keys.vlm_cancel("r1")], timeout=WAIT_S, what="abandon")
    finally:
        world.vlm.hold.set()


def test_a_request_before_the_first_frame_waits_for_it(world) -> None:
    world.start(first_frame_wait_s=WAIT_S)
    world.robot.publish_tf()
    assert world.submit(TEXT, "r1", navigate=False).accepted
    threading.Timer(0.3, world.ready).start()
    events = world.events.wait_terminal("r1")
    assert events[-1].stage is S.SUCCEEDED, events[-1]


def test_target_not_found_keeps_the_reply(world) -> None:
    world.start()
    world.vlm.result = LocateResult(
        found=False, reply="I cannot see any mailbox.", model="fake-vl", server_time_s=0.1
    )
    world.ready()
    assert world.submit(TEXT, "r1").accepted
    events = failed(world)
    assert events[-1].error.code is ErrorCode.TARGET_NOT_FOUND
    assert events[-1].reply == "I cannot see any mailbox."
    assert "I cannot see any mailbox." in events[-1].message
    assert world.grounding.calls == []


def test_grounding_error(world) -> None:
    world.start()
    world.grounding.error = ErrorInfo(code=ErrorCode.INVALID_DEPTH, message="no valid depth")
    world.ready()
    assert world.submit(TEXT, "r1").accepted
    events = failed(world)
    assert stages(events)[-2:] == [S.GROUNDING, S.FAILED]
    assert events[-1].error == ErrorInfo(code=ErrorCode.INVALID_DEPTH, message="no valid depth")
    assert world.navigator.commands == []


def test_navigation_rejected(world) -> None:
    world.start()
    world.navigator.accept = False
    world.ready()
    assert world.submit(TEXT, "r1").accepted
    events = failed(world)
    assert stages(events)[-2:] == [S.NAVIGATING, S.FAILED]
    assert events[-1].error.code is ErrorCode.NAVIGATION_REJECTED


def test_navigator_not_answering_fails_and_cancels(world) -> None:
    world.start()
    world.navigator.silent = True
    world.ready()
    assert world.submit(TEXT, "r1").accepted
    events = failed(world)
    # It was there and said nothing: it may have given the robot the goal.
    assert events[-1].error.code is ErrorCode.STOP_UNCONFIRMED
    assert "may be moving" in events[-1].message
    world.navigator.wait_cancel("r1")


def test_a_goal_the_navigator_could_not_confirm_ends_saying_the_robot_may_move(world) -> None:
    # The navigator's word when Nav2's answer to the goal was lost and nothing confirmed the
    # robot stopped: the user is told so, not that the robot stood still.
    world.start()
    world.navigator.accept = False
    world.navigator.refusal = ErrorInfo(
        code=ErrorCode.STOP_UNCONFIRMED,
        message="Nav2 did not answer the goal within 10 s; yet the robot lists the goal "
        "EXECUTING (…) and has not confirmed it stopped: the robot may still be moving",
    )
    world.ready()
    assert world.submit(TEXT, "r1").accepted
    events = failed(world)
    assert events[-1].error == world.navigator.refusal
    assert events[-1].message == world.navigator.refusal.message


def test_no_navigator_at_all_means_no_goal(world) -> None:
    world.start()
    world.navigator.close()
    world.ready()
    assert world.submit(TEXT, "r1").accepted
    events = failed(world)
    assert events[-1].error.code is ErrorCode.NAVIGATION_UNAVAILABLE
    assert "was not given the goal" in events[-1].message


@pytest.mark.parametrize(
    ("outcome", "code"),
    [(NavOutcome.ABORTED, ErrorCode.NAVIGATION_FAILED), (NavOutcome.TIMEOUT, ErrorCode.TIMEOUT)],
)
def test_navigation_fails(world, outcome: NavOutcome, code: ErrorCode) -> None:
    world.start()
    navigating(world)
    world.navigator.finish("r1", outcome, "no valid path found", 9000)
    events = failed(world)
    assert events[-1].error.code is code
    assert "no valid path found" in events[-1].message
    assert events[-1].result is not None and events[-1].result.error_code == 9000


def test_navigation_outlives_the_coordinators_limit(world) -> None:
    world.start(navigation_timeout_s=0.3)
    navigating(world)
    events = failed(world)
    assert events[-1].error.code is ErrorCode.TIMEOUT
    world.navigator.wait_cancel("r1")


def test_cancel_while_navigating(world) -> None:
    world.start()
    navigating(world)
    reply = world.cancel("r1")
    assert reply.request_id == "r1" and reply.accepted
    events = world.events.wait_terminal("r1")
    world.assert_well_formed(events)
    assert events[-1].stage is S.CANCELED
    assert events[-1].message == "Canceled: cancel requested"
    assert events[-1].result is not None and events[-1].result.outcome is NavOutcome.CANCELED
    assert world.navigator.cancels == ["r1"]
    assert world.cancel("r1").accepted is False


def test_cancel_ends_after_a_bounded_wait_without_confirmation(world) -> None:
    world.start(cancel_wait_s=0.3)
    world.navigator.confirm_cancel = False
    navigating(world)
    assert world.cancel("r1").accepted
    events = world.events.wait_terminal("r1")
    world.assert_well_formed(events)
    # Nothing said the robot stopped: never "canceled".
    assert events[-1].stage is S.FAILED
    assert events[-1].error.code is ErrorCode.STOP_UNCONFIRMED
    assert "may still be moving" in events[-1].message


def test_cancel_while_locating_ends_at_once(world) -> None:
    service = world.start()
    world.vlm.hold = threading.Event()
    world.ready()
    assert world.submit(TEXT, "r1").accepted
    assert world.vlm.called.wait(5.0)
    reply = world.cancel("r1")
    assert reply.accepted
    events = world.events.wait_terminal("r1")
    assert stages(events) == [S.ACCEPTED, S.CAPTURING, S.LOCATING, S.CANCELED]
    world.vlm.hold.set()
    assert world.vlm.answered.wait(5.0)
    service.close()  # joins the pipeline thread: the late VLM answer changed nothing
    world.service = None
    assert world.events.of("r1") == events
    assert world.grounding.calls == []


def test_new_request_preempts_the_active_one(world) -> None:
    world.start()
    navigating(world, "r1")
    world.ready()
    assert world.submit("Reach the person", "r2").accepted
    first = world.events.wait_terminal("r1")
    world.assert_well_formed(first)
    assert first[-1].stage is S.CANCELED
    assert "r2" in first[-1].message
    assert world.navigator.cancels[0] == "r1"

    world.events.wait_stage("r2", S.NAVIGATING)
    assert world.navigator.wait_command(1).request_id == "r2"
    world.navigator.finish("r2", NavOutcome.SUCCEEDED)
    second = world.events.wait_terminal("r2")
    world.assert_well_formed(second)
    assert second[-1].stage is S.SUCCEEDED


def test_reject_policy_refuses_while_busy(world) -> None:
    world.start(busy_policy="reject")
    navigating(world, "r1")
    reply = world.submit("Reach the person", "r2")
    assert not reply.accepted
    assert reply.error is not None and reply.error.code is ErrorCode.BUSY
    assert "r1" in reply.error.message
    assert world.events.of("r2") == []
    world.navigator.finish("r1", NavOutcome.SUCCEEDED)
    assert world.events.wait_terminal("r1")[-1].stage is S.SUCCEEDED
    world.ready()
    assert world.submit("Reach the person", "r3").accepted


def test_estimate_only_request_ends_with_the_goal_and_never_moves(world) -> None:
    world.start()
    world.ready()
    assert world.submit(TEXT, "r1", navigate=False).accepted
    events = world.events.wait_terminal("r1")
    world.assert_well_formed(events)
    assert stages(events) == [S.ACCEPTED, S.CAPTURING, S.LOCATING, S.GROUNDING, S.SUCCEEDED]
    final = events[-1]
    assert final.goal is not None and final.goal.goal.position.x == pytest.approx(3.0)
    assert "staying here" in final.message and final.result is None
    assert world.navigator.commands == []


def test_a_target_within_the_standoff_is_announced_as_reached(world) -> None:
    world.start()
    world.ready()
    world.grounding.reached = True
    world.submit(TEXT, "r1")
    world.navigator.wait_command()  # the robot still turns to face it
    [navigating] = [e for e in world.events.wait_stage("r1", S.NAVIGATING) if e.goal]
    assert navigating.message.startswith("The mailbox is right here")
    world.navigator.finish("r1", NavOutcome.SUCCEEDED)
    assert world.events.wait_terminal("r1")[-1].stage is S.SUCCEEDED
