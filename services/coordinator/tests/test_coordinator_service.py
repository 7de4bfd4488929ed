"""The coordinator's public keys: submit validation, records, cancel, status, start-up, shutdown."""

from __future__ import annotations

import logging
import math
import threading

import pytest

from coordinator.adapters.events import EventPublisher
from shared import keys
from shared.bus import BusError, Sample, query_model
from shared.memory_bus import InMemoryBus
from shared.messages import (
    CancelReply,
    ErrorCode,
    HistoryQuery,
    NavOutcome,
    RequestEvent,
    RequestPage,
    RequestRecord,
    RequestStage,
    RobotStatus,
    SubmitReply,
    decode,
    encode,
)
from shared.settings import RobotConfig

S = RequestStage
ROBOT = "bot1"


def submit_raw(world, payload: bytes) -> SubmitReply:
    return query_model(
        world.bus, keys.requests(ROBOT), SubmitReply, payload, timeout=5.0, service="coordinator"
    )


def record(world, request_id: str) -> RequestRecord:
    return query_model(
        world.bus,
        keys.request(ROBOT, request_id),
        RequestRecord,
        timeout=5.0,
        service="coordinator",
    )


def status(world, robot: str = ROBOT) -> RobotStatus:
    return query_model(
        world.bus, keys.robot_status(robot), RobotStatus, timeout=5.0, service="coordinator"
    )


def error_code(call) -> ErrorCode:
    with pytest.raises(BusError) as info:
        call()
    return info.value.error.code


@pytest.mark.parametrize(
    "payload",
    [
        b"",
        b"not json",
        b'{"text": ""}',
        b'{"text": "   "}',
        b'{"text": "go", "request_id": "has space"}',
        b'{"text": "go", "extra": 1}',
        b'{"text": "' + b"x" * 1001 + b'"}',
    ],
)
def test_invalid_submissions_are_refused(world, payload: bytes) -> None:
    world.start()
    assert error_code(lambda: submit_raw(world, payload)) is ErrorCode.INVALID_REQUEST
    assert world.service.links[ROBOT].book.runs() == []


def test_duplicate_request_id_is_refused(world) -> None:
    world.start()
    assert world.submit("go", "r1").accepted
    world.events.wait_terminal("r1")  # no frame: fails quickly
    assert error_code(lambda: world.submit("go again", "r1")) is ErrorCode.INVALID_REQUEST
    assert len(world.events.of("r1")) == 3


def test_a_request_id_is_made_when_none_is_given(world) -> None:
    world.start()
    reply = world.submit("go", None)
    assert reply.accepted and len(reply.request_id) == 32
    events = world.events.wait_terminal(reply.request_id)
    world.assert_well_formed(events)


def test_record_queries(world) -> None:
    world.start()
    world.submit("first", "r1")
    world.events.wait_terminal("r1")
    world.submit("second", "r2")
    world.events.wait_terminal("r2")
    one = record(world, "r1")
    assert (one.request_id, one.robot, one.text, one.stage) == ("r1", ROBOT, "first", S.FAILED)
    assert one.events == world.events.of("r1")
    assert error_code(lambda: record(world, "nope")) is ErrorCode.UNKNOWN_REQUEST
    # `requests/*` lists the journal, one reply per request on its own key.
    replies = world.bus.query(keys.request(ROBOT, keys.ANY), timeout=5.0)
    assert [r.key for r in replies] == [keys.request(ROBOT, "r1"), keys.request(ROBOT, "r2")]
    listed = [RequestRecord.model_validate_json(r.payload).text for r in replies]
    assert listed == ["first", "second"]


def history(world, payload: bytes | None = None) -> RequestPage:
    return query_model(
        world.bus,
        keys.request_history(ROBOT),
        RequestPage,
        payload,
        timeout=5.0,
        service="coordinator",
    )


def test_history_pages_the_journal_newest_first(world) -> None:
    world.start()
    for i in range(3):
        world.submit(f"request {i}", f"r{i}")
        world.events.wait_terminal(f"r{i}")
    everything = history(world)
    assert [r.text for r in everything.records] == ["request 2", "request 1", "request 0"]
    assert everything.records[0] == record(world, "r2")
    assert everything.next_before is None
    first = history(world, encode(HistoryQuery(limit=2)))
    assert [r.request_id for r in first.records] == ["r2", "r1"]
    assert first.next_before == first.records[-1].created
    rest = history(world, encode(HistoryQuery(limit=2, before=first.next_before)))
    assert [r.request_id for r in rest.records] == ["r0"]
    assert rest.next_before is None


@pytest.mark.parametrize(
    "payload", [b"not json", b'{"limit": 0}', b'{"limit": 101}', b'{"before": -1}', b'{"x": 1}']
)
def test_bad_history_queries_are_refused(world, payload: bytes) -> None:
    world.start()
    assert error_code(lambda: history(world, payload)) is ErrorCode.INVALID_REQUEST


def test_journal_is_bounded(world) -> None:
    world.start(journal_size=2)
    for i in range(3):
        world.submit("go", f"r{i}")
        world.events.wait_terminal(f"r{i}")
    assert error_code(lambda: record(world, "r0")) is ErrorCode.UNKNOWN_REQUEST
    assert record(world, "r2").stage is S.FAILED


def test_cancel_of_unknown_or_ended_requests(world) -> None:
    world.start()
    assert error_code(lambda: world.cancel("nope")) is ErrorCode.UNKNOWN_REQUEST
    world.submit("go", "r1")
    world.events.wait_terminal("r1")
    reply = world.cancel("r1")
    assert reply == CancelReply(
        request_id="r1", accepted=False, message="The request had already ended (failed)"
    )
    assert len(world.events.of("r1")) == 3


def test_status_reports_frames_pose_and_active_request(world) -> None:
    world.start()
    empty = status(world)
    assert empty == RobotStatus(robot=ROBOT, frames_ok=False)
    world.robot.publish_tf()
    world.robot.publish_frame(stamp=1000.0)
    now = status(world)
    assert now.frames_ok and now.last_frame_stamp == pytest.approx(1000.0)
    assert now.pose is not None and now.pose.frame_id == "map"
    # Newest /tf: odom -> base_link at (2.1, 1) facing +y, map -> odom (1, 0).
    assert (now.pose.x, now.pose.y, now.pose.yaw) == pytest.approx((3.1, 1.0, math.pi / 2))
    assert now.active_request is None
    world.ready()
    world.submit("go", "r1")
    world.navigator.wait_command()
    assert status(world).active_request == "r1"
    world.navigator.finish("r1", NavOutcome.SUCCEEDED)
    world.events.wait_terminal("r1")
    assert status(world).active_request is None


def test_status_of_every_robot(world) -> None:
    world.start(robots=[RobotConfig(name=ROBOT), RobotConfig(name="bot2")])
    replies = world.bus.query(keys.robot_status(), timeout=5.0)
    robots = sorted(RobotStatus.model_validate_json(r.payload).robot for r in replies)
    assert robots == [ROBOT, "bot2"]


def test_latched_topics_arriving_after_start_are_used(world) -> None:
    world.robot.close()  # no latched queryables: the robot comes up after the coordinator
    world.start()
    world.ready()
    world.submit("go", "r1")
    error = world.events.wait_terminal("r1")[-1].error
    assert error.code is ErrorCode.NO_FRAME and "camera_info" in error.message
    world.robot.publish_latched()
    world.ready()
    world.submit("go", "r2")
    world.navigator.wait_command()
    world.navigator.finish("r2", NavOutcome.SUCCEEDED)
    assert world.events.wait_terminal("r2")[-1].stage is S.SUCCEEDED


def test_unreadable_images_are_reported_in_no_frame(world) -> None:
    world.start()
    world.robot.publish_tf()
    world.bus.publish(world.robot.key(world.config.topics.color_image), b"\x00\x01\x00\x00junk")
    world.submit("go", "r1")
    error = world.events.wait_terminal("r1")[-1].error
    assert error is not None and error.code is ErrorCode.NO_FRAME
    assert "color: cannot decode" in error.message


def test_camera_info_of_another_size_is_reported(world) -> None:
    world.start()
    world.bus.publish(
        world.robot.key(world.config.topics.camera_info), world.robot.camera_info_cdr(width=32)
    )
    world.ready()
    world.submit("go", "r1")
    error = world.events.wait_terminal("r1")[-1].error
    assert error is not None and error.code is ErrorCode.NO_FRAME
    assert "camera_info is 32x48" in error.message


def test_liveliness_and_shutdown_ends_open_requests(world) -> None:
    service = world.start()
    assert world.bus.alive(keys.alive("coordinator"), timeout=1.0) == [
        keys.alive("coordinator", "test")
    ]
    world.ready()
    world.submit("go", "r1")
    world.navigator.wait_command()
    service.close()
    world.service = None
    events = world.events.of("r1")
    world.assert_well_formed(events)
    assert events[-1].stage is S.CANCELED
    assert "shutting down" in events[-1].message
    assert world.navigator.cancels == ["r1"]
    assert world.bus.alive(keys.alive("coordinator"), timeout=1.0) == []


def test_duplicate_robot_names_are_refused(world) -> None:
    with pytest.raises(ValueError, match="unique"):
        world.start(robots=[RobotConfig(name=ROBOT), RobotConfig(name=ROBOT)])


def test_shutdown_ends_requests_whose_cancel_is_never_confirmed(world) -> None:
    service = world.start(cancel_wait_s=60.0)
    world.navigator.confirm_cancel = False
    world.ready()
    world.submit("go", "r1")
    world.navigator.wait_command()
    service.close(join_timeout_s=0.3)
    world.service = None
    events = world.events.of("r1")
    world.assert_well_formed(events)
    # Nothing confirmed the stop: never "canceled" while the robot may drive.
    assert events[-1].stage is S.FAILED
    assert events[-1].error.code is ErrorCode.STOP_UNCONFIRMED
    assert "shut down" in events[-1].message and "may still be moving" in events[-1].message
    # The end wakes the pipeline: it does not sit out the 60 s cancel wait.
    assert service._workers.close(5.0), "the request's worker did not end within 5 s"


def test_submissions_during_shutdown_are_refused(world) -> None:
    service = world.start(cancel_wait_s=60.0)
    world.navigator.confirm_cancel = False
    world.ready()
    world.submit("go", "r1")
    world.navigator.wait_command()
    closing = threading.Thread(target=service.close, kwargs={"join_timeout_s": 2.0})
    closing.start()
    try:
        world.navigator.wait_cancel("r1")  # close() is waiting for r1's navigation to end
        reply = world.submit("go again", "r2")
        assert not reply.accepted
        assert reply.error is not None and reply.error.code is ErrorCode.SERVICE_UNAVAILABLE
    finally:
        closing.join(timeout=10.0)
        world.service = None
    assert world.events.of("r2") == []
    assert world.events.of("r1")[-1].error.code is ErrorCode.STOP_UNCONFIRMED


def test_nav_mailbox_hands_messages_to_the_request_that_waits(caplog) -> None:
    from coordinator.adapters.robot import NavMailbox
    from shared.bus import Sample
    from shared.messages import NavResult, encode

    mailbox = NavMailbox(ROBOT)
    result = NavResult(request_id="r1", outcome=NavOutcome.SUCCEEDED)
    with mailbox.inbox("r1") as inbox:
        mailbox.on_result(Sample(key=keys.nav_result(ROBOT, "r1"), payload=encode(result)))
        # Another request's, nobody's, and unreadable ones do not reach this inbox.
        mailbox.on_result(Sample(key=keys.nav_result(ROBOT, "r2"), payload=encode(result)))
        mailbox.on_progress(Sample(key=keys.nav_progress(ROBOT, "r1"), payload=b"{}"))
        mailbox.on_result(Sample(key=keys.navigate(ROBOT), payload=encode(result)))
        # r2's result published on r1's key.
        other = NavResult(request_id="r2", outcome=NavOutcome.SUCCEEDED)
        mailbox.on_result(Sample(key=keys.nav_result(ROBOT, "r1"), payload=encode(other)))
        assert inbox.get_nowait() == result
        assert inbox.empty()
    assert "unreadable NavProgress" in caplog.text
    assert "not a navigation key" in caplog.text
    assert "it is for request 'r2'" in caplog.text
    # Closed: later messages of r1 are for nobody.
    mailbox.on_result(Sample(key=keys.nav_result(ROBOT, "r1"), payload=encode(result)))
    assert inbox.empty()


def _event(request_id: str, seq: int, stage: RequestStage = S.CAPTURING) -> RequestEvent:
    return RequestEvent(request_id=request_id, robot=ROBOT, seq=seq, stage=stage, message="m")


def test_events_are_published_in_the_order_handed_over_and_drained_at_close() -> None:
    bus = InMemoryBus()
    got: list[tuple[str, int]] = []
    gate = threading.Event()

    def on_event(sample: Sample) -> None:
        gate.wait(5.0)  # hold the publisher while more events queue up behind it
        event = decode(RequestEvent, sample.payload)
        got.append((event.request_id, event.seq))

    bus.subscribe(keys.request_events(ROBOT, keys.ANY), on_event)
    publisher = EventPublisher(bus)
    publisher.start()
    handed = [(rid, seq) for seq in range(20) for rid in ("a", "b")]
    for rid, seq in handed:
        publisher.publish(keys.request_events(ROBOT, rid), _event(rid, seq))
    gate.set()
    publisher.close(5.0)
    assert got == handed


def test_an_event_after_close_is_refused_with_a_warning(caplog: pytest.LogCaptureFixture) -> None:
    bus = InMemoryBus()
    got: list[Sample] = []
    bus.subscribe(keys.request_events(ROBOT, keys.ANY), got.append)
    publisher = EventPublisher(bus)
    publisher.close(1.0)  # never started: nothing to join
    with caplog.at_level(logging.WARNING, logger="coordinator.adapters.events"):
        publisher.publish(keys.request_events(ROBOT, "late"), _event("late", 3, S.FAILED))
    assert got == []
    assert any("#3" in r.getMessage() and "late" in r.getMessage() for r in caplog.records)


def test_a_failing_publish_is_logged_and_the_next_events_still_go(
    caplog: pytest.LogCaptureFixture,
) -> None:
    bus = InMemoryBus()
    got: list[str] = []

    def on_event(sample: Sample) -> None:
        event = decode(RequestEvent, sample.payload)
        if event.request_id == "bad":
            raise RuntimeError("the link broke")
        got.append(event.request_id)

    bus.subscribe(keys.request_events(ROBOT, keys.ANY), on_event)
    publisher = EventPublisher(bus)
    publisher.start()
    with caplog.at_level(logging.ERROR):
        for rid in ("ok1", "bad", "ok2"):
            publisher.publish(keys.request_events(ROBOT, rid), _event(rid, 0))
        publisher.close(5.0)
    assert got == ["ok1", "ok2"]
    assert any("event #0 of request bad failed" in r.getMessage() for r in caplog.records)
