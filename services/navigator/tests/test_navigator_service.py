"""The navigator adapter against a NavigateToPose action server speaking CDR on the bridge keys.

The server (``fake_nav2`` in conftest.py) stands at the robot boundary: the real action
protocol and message types, with the test deciding when goals finish.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable, Iterator
from typing import Any

import pytest

from navigator.adapters.service import NavigatorService
from navigator.config import NavigatorSettings
from navigator.core.goals import send_goal_values
from shared import keys
from shared.action import goal_id_text, new_goal_id
from shared.bus import BusError, Sample, query_model
from shared.memory_bus import InMemoryBus
from shared.messages import (
    CancelReply,
    ErrorCode,
    NavGoal,
    NavigateAccepted,
    NavigateCommand,
    NavOutcome,
    NavProgress,
    NavResult,
    Point3,
    Pose2D,
    decode,
    encode,
)
from shared.ros.codec import NTP_SEND_GOAL_REQUEST, NTP_SEND_GOAL_RESPONSE, RosCodec
from shared.ros.codes import GoalStatus
from shared.settings import RobotConfig, RosDistro
from tooling.procs import wait_until

WAIT_S = 5.0
ROBOT = "bot1"


class Outputs:
    """Every NavProgress and NavResult the navigator publishes, in order."""

    def __init__(self, bus: InMemoryBus) -> None:
        self.items: list[NavProgress | NavResult] = []
        self._cond = threading.Condition()
        self._handles = [
            bus.subscribe(keys.nav_progress(ROBOT, keys.ANY), self._add(NavProgress)),
            bus.subscribe(keys.nav_result(ROBOT, keys.ANY), self._add(NavResult)),
        ]

    def _add(self, model: type[NavProgress] | type[NavResult]) -> Callable[[Sample], None]:
        def on_sample(sample: Sample) -> None:
            message = decode(model, sample.payload)
            assert sample.key.split("/")[-2] == message.request_id
            with self._cond:
                self.items.append(message)
                self._cond.notify_all()

        return on_sample

    def progress(self, request_id: str) -> list[NavProgress]:
        with self._cond:
            return [
                m for m in self.items if isinstance(m, NavProgress) and m.request_id == request_id
            ]

    def results(self, request_id: str) -> list[NavResult]:
        with self._cond:
            return [
                m for m in self.items if isinstance(m, NavResult) and m.request_id == request_id
            ]

    def wait_result(self, request_id: str) -> NavResult:
        with self._cond:
            assert self._cond.wait_for(lambda: self.results(request_id), timeout=WAIT_S)
        return self.results(request_id)[0]

    def close(self) -> None:
        for handle in self._handles:
            handle.close()


def settings(distro: RosDistro = RosDistro.JAZZY, **overrides: float) -> NavigatorSettings:
    values: dict[str, Any] = {
        "send_goal_timeout_s": 2.0,
        "result_timeout_s": 10.0,
        "result_retry_s": 0.05,
        "cancel_timeout_s": 2.0,
        "status_timeout_s": 1.0,
        "status_grace_s": 0.2,
    } | overrides
    return NavigatorSettings(
        robots=[RobotConfig(name=ROBOT, ros_distro=distro)], instance="test", **values
    )


@pytest.fixture
def bus() -> Iterator[InMemoryBus]:
    bus = InMemoryBus()
    yield bus
    bus.close()


@pytest.fixture
def outputs(bus: InMemoryBus) -> Iterator[Outputs]:
    out = Outputs(bus)
    yield out
    out.close()


def start(bus: InMemoryBus, config: NavigatorSettings) -> NavigatorService:
    service = NavigatorService(bus, config)
    service.start()
    return service


@pytest.fixture
def navigator(bus: InMemoryBus) -> Iterator[NavigatorService]:
    service = start(bus, settings())
    yield service
    service.close()


@pytest.fixture
def nav2(bus: InMemoryBus, fake_nav2):
    return fake_nav2(bus, RobotConfig(name=ROBOT))


def navigate(
    bus: InMemoryBus, request_id: str, x: float = 4.7, y: float = -1.0
) -> NavigateAccepted:
    command = NavigateCommand(request_id=request_id, goal=NavGoal(position=Point3(x=x, y=y)))
    return query_model(
        bus,
        keys.navigate(ROBOT),
        NavigateAccepted,
        encode(command),
        timeout=WAIT_S,
        service="navigator",
    )


def adopt(bus: InMemoryBus, request_id: str, goal_id: bytes | str) -> NavigateAccepted:
    text = goal_id if isinstance(goal_id, str) else goal_id_text(goal_id)
    command = NavigateCommand(
        request_id=request_id, goal=NavGoal(position=Point3(x=4.7, y=-1.0)), adopt_goal_id=text
    )
    return query_model(
        bus,
        keys.navigate(ROBOT),
        NavigateAccepted,
        encode(command),
        timeout=WAIT_S,
        service="navigator",
    )


def goal_of_a_gone_navigator(bus: InMemoryBus) -> bytes:
    """Send a goal the way a navigator since killed did: the real SendGoal on the action key."""
    codec, goal_id = RosCodec(), new_goal_id()
    command = NavigateCommand(request_id="old", goal=NavGoal(position=Point3(x=4.7, y=-1.0)))
    request = codec.encode(codec.build(NTP_SEND_GOAL_REQUEST, send_goal_values(goal_id, command)))
    action = keys.action_keys(ROBOT, "/navigate_to_pose")
    (reply,) = bus.query(action.send_goal, request, timeout=WAIT_S)
    assert codec.decode(reply.payload, NTP_SEND_GOAL_RESPONSE).accepted
    return goal_id


def cancel(bus: InMemoryBus, request_id: str) -> CancelReply:
    return query_model(
        bus, keys.nav_cancel(ROBOT, request_id), CancelReply, timeout=WAIT_S, service="navigator"
    )


@pytest.mark.parametrize("distro", list(RosDistro))
def test_success_relays_feedback_then_one_result(
    bus: InMemoryBus, outputs: Outputs, fake_nav2, distro: RosDistro
) -> None:
    nav2 = fake_nav2(bus, RobotConfig(name=ROBOT, ros_distro=distro))
    service = start(bus, settings(distro))
    try:
        accepted = navigate(bus, "r1")
        goal_id = nav2.wait_goal()
        assert accepted == NavigateAccepted(
            request_id="r1", accepted=True, goal_id=goal_id_text(goal_id)
        )
        sent = nav2.goals[goal_id].request.goal.pose
        assert (sent.header.frame_id, sent.pose.position.x, sent.pose.position.y) == (
            "map",
            4.7,
            -1.0,
        )

        nav2.feedback(goal_id, 2.0)
        nav2.feedback(bytes(16), 9.0)  # another client's goal on the same action
        nav2.feedback(goal_id, 1.0)
        relayed = outputs.progress("r1")
        assert [p.distance_remaining for p in relayed] == [2.0, 1.0]
        assert relayed[-1].current_pose == Pose2D(x=4.0, y=0.5)
        assert relayed[-1].estimated_time_remaining_s == 4.0

        nav2.finish(goal_id, GoalStatus.SUCCEEDED)
        result = outputs.wait_result("r1")
        assert result.outcome is NavOutcome.SUCCEEDED
        assert result.final_pose == Pose2D(x=4.0, y=0.5)

        # Through the bridge the last feedback can arrive after the result: never relay it.
        nav2.feedback(goal_id, 0.1)
        assert outputs.items == [*relayed, result]
        assert cancel(bus, "r1").accepted is False
    finally:
        service.close()


def test_abort_carries_nav2_error(
    bus: InMemoryBus, navigator: NavigatorService, nav2, outputs: Outputs
) -> None:
    assert navigate(bus, "r1").accepted
    goal_id = nav2.wait_goal()
    nav2.finish(goal_id, GoalStatus.ABORTED, 9000, "no valid path found")
    result = outputs.wait_result("r1")
    assert (result.outcome, result.error_code, result.error_msg) == (
        NavOutcome.ABORTED,
        9000,
        "no valid path found",
    )


def test_cancel_ends_the_goal_canceled(
    bus: InMemoryBus, navigator: NavigatorService, nav2, outputs: Outputs
) -> None:
    assert navigate(bus, "r1").accepted
    goal_id = nav2.wait_goal()
    reply = cancel(bus, "r1")
    assert reply.request_id == "r1" and reply.accepted
    assert "CANCELING" in reply.message  # accepted: Nav2 took the cancel, no more
    assert nav2.cancels == [goal_id]
    result = outputs.wait_result("r1")
    assert result.outcome is NavOutcome.CANCELED
    assert outputs.results("r1") == [result]


def test_a_second_cancel_of_a_canceling_goal_says_so(
    bus: InMemoryBus, navigator: NavigatorService, outputs: Outputs, fake_nav2
) -> None:
    nav2 = fake_nav2(bus, RobotConfig(name=ROBOT), linger_canceling=True)
    assert navigate(bus, "r1").accepted
    goal_id = nav2.wait_goal()
    first = cancel(bus, "r1")
    assert first.accepted and "the robot has stopped only once" in first.message
    second = cancel(bus, "r1")
    assert not second.accepted
    assert "already canceling" in second.message  # heard on the status, not "finished"
    assert outputs.results("r1") == []  # CANCELING is no end
    nav2.finish(goal_id, GoalStatus.CANCELED)
    assert outputs.wait_result("r1").outcome is NavOutcome.CANCELED


def test_cancel_of_unknown_request_is_refused(
    bus: InMemoryBus, navigator: NavigatorService, nav2
) -> None:
    reply = cancel(bus, "nope")
    assert (reply.request_id, reply.accepted) == ("nope", False)
    assert nav2.cancels == []


def test_send_goal_without_nav2_is_unavailable(
    bus: InMemoryBus, navigator: NavigatorService, outputs: Outputs
) -> None:
    for _ in range(2):  # the failed goal is not left behind as "already navigating"
        accepted = navigate(bus, "r1")
        assert not accepted.accepted and accepted.goal_id is None
        assert accepted.error is not None
        assert accepted.error.code is ErrorCode.NAVIGATION_UNAVAILABLE
        # Nothing serves the goal nor its cancel: that, and only that, says no Nav2 took it.
        assert accepted.error.message.startswith("nothing answered the goal (after ")
        assert (
            "most likely never got the goal, but nothing on its side can confirm it"
            in accepted.error.message
        )
    assert outputs.items == []


def lost_answer(bus: InMemoryBus, **overrides: Any) -> tuple[NavigateAccepted, NavigatorService]:
    """Navigate once with a short send bound (Nav2's answer is lost); return its answer."""
    service = start(bus, settings(send_goal_timeout_s=0.3, **overrides))
    return navigate(bus, "r1"), service


def test_a_goal_whose_answer_is_lost_is_canceled_and_the_robots_end_told(
    bus: InMemoryBus, outputs: Outputs, fake_nav2
) -> None:
    # Nav2 took the goal (the robot drives) but its answer never came back: canceled at once,
    # and only once the robot says the goal ended is the caller told it was not taken.
    nav2 = fake_nav2(bus, RobotConfig(name=ROBOT), lose_goal_answers=True)
    accepted, service = lost_answer(bus)
    try:
        goal_id = nav2.wait_goal()
        assert nav2.cancels == [goal_id]
        assert nav2.status_of(goal_id) == GoalStatus.CANCELED
        assert not accepted.accepted and accepted.error is not None
        assert accepted.error.code is ErrorCode.NAVIGATION_UNAVAILABLE
        message = accepted.error.message
        assert message.startswith("Nav2 did not answer the goal within 0.3 s; ")
        assert "had taken the goal all the same, and it has ended (CANCELED)" in message
    finally:
        service.close()
    assert outputs.results("r1") == []  # a goal not taken has no result


def test_a_goal_whose_answer_is_lost_and_whose_stop_nothing_confirms_may_be_moving(
    bus: InMemoryBus, outputs: Outputs, fake_nav2
) -> None:
    nav2 = fake_nav2(bus, RobotConfig(name=ROBOT), lose_goal_answers=True, linger_canceling=True)
    accepted, service = lost_answer(bus, cancel_timeout_s=0.5)
    try:
        assert nav2.status_of(nav2.wait_goal()) == GoalStatus.CANCELING
        assert not accepted.accepted and accepted.error is not None
        assert accepted.error.code is ErrorCode.STOP_UNCONFIRMED
        assert "lists the goal CANCELING" in accepted.error.message
        assert accepted.error.message.endswith("the robot may still be moving")
    finally:
        service.close()


def test_a_goal_whose_answer_is_lost_and_canceling_already_is_waited_for_to_end(
    bus: InMemoryBus, outputs: Outputs, fake_nav2
) -> None:
    # Nav2 refuses the cancel as the goal is canceling already (ERROR_GOAL_TERMINATED, as
    # rcl_action answers): the goal's end is waited for, as after a cancel Nav2 accepted.
    held = threading.Event()
    nav2 = fake_nav2(bus, RobotConfig(name=ROBOT), lose_goal_answers=True, hold_cancels=held)
    service = start(bus, settings(send_goal_timeout_s=0.3))
    answers: list[NavigateAccepted] = []
    asker = threading.Thread(target=lambda: answers.append(navigate(bus, "r1")))
    asker.start()
    try:
        goal_id = nav2.wait_goal()
        nav2.wait_cancel(goal_id)
        nav2.finish(goal_id, GoalStatus.CANCELING)  # another client's cancel came first
        read = nav2.status_queries
        held.set()
        nav2.wait_status_queries(read + 1)  # the navigator looked: the goal is CANCELING
        nav2.finish(goal_id, GoalStatus.CANCELED)
        asker.join(WAIT_S)
        (accepted,) = answers
        assert not accepted.accepted and accepted.error is not None
        assert accepted.error.code is ErrorCode.NAVIGATION_UNAVAILABLE, accepted.error
        assert "it has ended (CANCELED)" in accepted.error.message
    finally:
        held.set()
        asker.join(WAIT_S)
        service.close()


def test_a_goal_lost_before_nav2_is_not_given_on_nav2s_word(
    bus: InMemoryBus, outputs: Outputs, fake_nav2
) -> None:
    nav2 = fake_nav2(bus, RobotConfig(name=ROBOT), accept=False, lose_goal_answers=True)
    accepted, service = lost_answer(bus)
    try:
        assert not accepted.accepted and accepted.error is not None
        assert accepted.error.code is ErrorCode.NAVIGATION_UNAVAILABLE
        assert "Nav2 has no such goal (its cancel found none)" in accepted.error.message
        assert len(nav2.cancels) == 1 and nav2.goals == {}
    finally:
        service.close()


def test_a_goal_whose_answer_and_cancel_are_lost_may_be_moving(
    bus: InMemoryBus, outputs: Outputs, fake_nav2
) -> None:
    # Nothing answers the cancel and the latched status is not served: the status the robot
    # published when it took the goal, heard on the subscription, says it may be driving.
    held = threading.Event()
    fake_nav2(
        bus,
        RobotConfig(name=ROBOT),
        lose_goal_answers=True,
        hold_cancels=held,
        serve_status=False,
    )
    try:
        accepted, service = lost_answer(bus, cancel_timeout_s=0.3)
        try:
            assert not accepted.accepted and accepted.error is not None
            assert accepted.error.code is ErrorCode.STOP_UNCONFIRMED
            message = accepted.error.message
            assert "lists the goal EXECUTING (Nav2 did not answer the cancel of the goal" in message
        finally:
            service.close()
    finally:
        held.set()


def test_rejected_goal(
    bus: InMemoryBus, navigator: NavigatorService, outputs: Outputs, fake_nav2
) -> None:
    fake_nav2(bus, RobotConfig(name=ROBOT), accept=False)
    accepted = navigate(bus, "r1")
    assert not accepted.accepted
    assert accepted.error is not None and accepted.error.code is ErrorCode.NAVIGATION_REJECTED
    assert outputs.items == []


@pytest.mark.parametrize(
    "payload",
    [
        b"not json",
        b'{"request_id": "r1"}',
        b'{"request_id":"r1","goal":{"position":{"x":NaN,"y":0}}}',
    ],
)
def test_invalid_command_is_refused(
    bus: InMemoryBus, navigator: NavigatorService, nav2, payload: bytes
) -> None:
    with pytest.raises(BusError) as info:
        query_model(
            bus,
            keys.navigate(ROBOT),
            NavigateAccepted,
            payload,
            timeout=WAIT_S,
            service="navigator",
        )
    assert info.value.error.code is ErrorCode.INVALID_REQUEST
    assert nav2.goals == {}


def test_same_request_twice_in_flight_is_refused(
    bus: InMemoryBus, navigator: NavigatorService, nav2
) -> None:
    assert navigate(bus, "r1").accepted
    with pytest.raises(BusError) as info:
        navigate(bus, "r1")
    assert info.value.error.code is ErrorCode.INVALID_REQUEST


def test_result_timeout_cancels_the_goal(bus: InMemoryBus, nav2, outputs: Outputs) -> None:
    service = start(bus, settings(result_timeout_s=0.3))
    try:
        assert navigate(bus, "r1").accepted
        goal_id = nav2.wait_goal()
        result = outputs.wait_result("r1")
        assert result.outcome is NavOutcome.TIMEOUT
        assert "Nav2 accepted a cancel of the goal" in result.error_msg
        assert nav2.cancels == [goal_id]
        assert nav2.goals[goal_id].status == GoalStatus.CANCELED
    finally:
        service.close()


@pytest.mark.parametrize("option", ["failed_result_queries", "running_result_queries"])
def test_result_is_asked_again_until_it_is_final(
    bus: InMemoryBus, outputs: Outputs, fake_nav2, option: str
) -> None:
    nav2 = fake_nav2(bus, RobotConfig(name=ROBOT), **{option: 2})
    service = start(bus, settings())
    try:
        assert navigate(bus, "r1").accepted
        goal_id = nav2.wait_goal()
        nav2.wait_result_queries(2)  # both answered "not yet"
        assert outputs.results("r1") == []
        nav2.finish(goal_id, GoalStatus.SUCCEEDED)
        assert outputs.wait_result("r1").outcome is NavOutcome.SUCCEEDED
        assert nav2.result_queries == 3
    finally:
        service.close()


def test_new_command_preempts_the_active_goal(
    bus: InMemoryBus, navigator: NavigatorService, nav2, outputs: Outputs
) -> None:
    assert navigate(bus, "r1").accepted
    first = nav2.wait_goal(0)
    assert navigate(bus, "r2", x=1.0, y=1.0).accepted
    second = nav2.wait_goal(1)
    nav2.wait_cancel(first)
    old = outputs.wait_result("r1")
    assert old.outcome is NavOutcome.CANCELED and "r2" in old.error_msg

    nav2.feedback(first, 3.0)  # a straggler of the preempted goal
    nav2.feedback(second, 0.5)
    assert [p.request_id for p in outputs.progress("r1") + outputs.progress("r2")] == ["r2"]
    nav2.finish(second, GoalStatus.SUCCEEDED)
    assert outputs.wait_result("r2").outcome is NavOutcome.SUCCEEDED
    assert second not in nav2.cancels


def test_liveliness_token_and_close_cancels_goals(bus: InMemoryBus, nav2, outputs: Outputs) -> None:
    service = start(bus, settings())
    assert bus.alive(keys.alive("navigator"), timeout=1.0) == [keys.alive("navigator", "test")]
    assert navigate(bus, "r1").accepted
    goal_id = nav2.wait_goal()
    service.close()
    assert nav2.cancels == [goal_id]
    assert outputs.results("r1")[0].outcome is NavOutcome.CANCELED
    assert bus.alive(keys.alive("navigator"), timeout=1.0) == []


def test_commands_during_shutdown_are_refused(
    bus: InMemoryBus, outputs: Outputs, fake_nav2
) -> None:
    release = threading.Event()
    nav2 = fake_nav2(bus, RobotConfig(name=ROBOT), hold_cancels=release)
    service = start(bus, settings())
    assert navigate(bus, "r1").accepted
    goal_id = nav2.wait_goal()
    closing = threading.Thread(target=service.close)
    closing.start()
    try:
        nav2.wait_cancel(goal_id)  # close() is canceling the active goal
        refused = navigate(bus, "r2")
        assert not refused.accepted
        assert refused.error is not None and "shutting down" in refused.error.message
    finally:
        release.set()
        closing.join(timeout=WAIT_S)
    assert outputs.results("r1")[0].outcome is NavOutcome.CANCELED
    assert len(nav2.goals) == 1


# ---------------------------------------------------------------- the robot's status


def test_adopts_a_running_goal_and_follows_it_to_its_result(
    bus: InMemoryBus, navigator: NavigatorService, nav2, outputs: Outputs
) -> None:
    goal_id = goal_of_a_gone_navigator(bus)
    accepted = adopt(bus, "r1", goal_id)
    assert accepted == NavigateAccepted(
        request_id="r1", accepted=True, goal_id=goal_id_text(goal_id)
    )
    assert len(nav2.goals) == 1  # no new goal sent
    nav2.feedback(goal_id, 2.0)
    assert [p.distance_remaining for p in outputs.progress("r1")] == [2.0]
    nav2.finish(goal_id, GoalStatus.SUCCEEDED)
    result = outputs.wait_result("r1")
    assert result.outcome is NavOutcome.SUCCEEDED and result.final_pose == Pose2D(x=3.0, y=0.5)
    assert outputs.results("r1") == [result]
    assert nav2.cancels == []


def test_adopting_the_same_goal_again_follows_it_once(
    bus: InMemoryBus, navigator: NavigatorService, nav2, outputs: Outputs
) -> None:
    goal_id = goal_of_a_gone_navigator(bus)
    assert adopt(bus, "r1", goal_id).accepted
    nav2.wait_result_queries(1)
    again = adopt(bus, "r1", goal_id)
    assert again.accepted and again.goal_id == goal_id_text(goal_id)
    nav2.finish(goal_id, GoalStatus.ABORTED, 9000, "no valid path found")
    assert outputs.wait_result("r1").error_msg == "no valid path found"
    navigator.close()  # every follower done: a second one would have published by now
    assert len(outputs.results("r1")) == 1
    assert nav2.result_queries == 1


def test_adopting_an_ended_goal_publishes_its_result(
    bus: InMemoryBus, navigator: NavigatorService, nav2, outputs: Outputs
) -> None:
    goal_id = goal_of_a_gone_navigator(bus)
    nav2.finish(goal_id, GoalStatus.ABORTED, 9000, "no valid path found")
    assert adopt(bus, "r1", goal_id).accepted
    result = outputs.wait_result("r1")
    assert (result.outcome, result.error_code, result.error_msg) == (
        NavOutcome.ABORTED,
        9000,
        "no valid path found",
    )


@pytest.mark.parametrize(
    ("status", "outcome"),
    [
        (GoalStatus.SUCCEEDED, NavOutcome.SUCCEEDED),
        (GoalStatus.CANCELED, NavOutcome.CANCELED),
        (GoalStatus.ABORTED, NavOutcome.ABORTED),
    ],
)
def test_an_ended_goal_whose_result_nav2_forgot_is_told_by_its_status(
    bus: InMemoryBus,
    navigator: NavigatorService,
    nav2,
    outputs: Outputs,
    status: GoalStatus,
    outcome: NavOutcome,
) -> None:
    goal_id = goal_of_a_gone_navigator(bus)
    nav2.finish(goal_id, status)
    nav2.forget_result(goal_id)
    assert adopt(bus, "r1", goal_id).accepted
    result = outputs.wait_result("r1")
    assert result.outcome is outcome
    assert outcome is NavOutcome.SUCCEEDED or "action status says" in result.error_msg


def test_a_goal_neither_result_nor_status_knows_ends_aborted_saying_so(
    bus: InMemoryBus, navigator: NavigatorService, nav2, outputs: Outputs
) -> None:
    assert navigate(bus, "r1").accepted
    nav2.wait_goal()
    nav2.wait_result_queries(1)
    nav2.restart()
    result = outputs.wait_result("r1")
    assert result.outcome is NavOutcome.ABORTED and "no longer knows goal" in result.error_msg


def test_adopting_a_goal_the_robot_does_not_list_is_refused(
    bus: InMemoryBus, navigator: NavigatorService, nav2, outputs: Outputs
) -> None:
    goal_of_a_gone_navigator(bus)
    refused = adopt(bus, "r1", new_goal_id())
    assert not refused.accepted and refused.goal_id is None
    assert refused.error is not None and refused.error.code is ErrorCode.NAVIGATION_FAILED
    assert "does not list goal" in refused.error.message
    with pytest.raises(BusError) as info:
        adopt(bus, "r1", "not-a-uuid")
    assert info.value.error.code is ErrorCode.INVALID_REQUEST
    assert "adopt_goal_id" in info.value.error.message
    assert outputs.items == []


def test_adopting_without_the_robot_status_is_unavailable(
    bus: InMemoryBus, navigator: NavigatorService, fake_nav2, outputs: Outputs
) -> None:
    fake_nav2(bus, RobotConfig(name=ROBOT), serve_status=False)
    goal_id = goal_of_a_gone_navigator(bus)
    refused = adopt(bus, "r1", goal_id)
    assert not refused.accepted
    assert refused.error is not None and refused.error.code is ErrorCode.NAVIGATION_UNAVAILABLE
    assert "action status is unknown" in refused.error.message
    assert outputs.items == []


def test_a_goal_followed_for_one_request_is_not_adopted_for_another(
    bus: InMemoryBus, navigator: NavigatorService, nav2, outputs: Outputs
) -> None:
    assert navigate(bus, "r1").accepted
    goal_id = nav2.wait_goal()
    with pytest.raises(BusError) as info:
        adopt(bus, "r2", goal_id)
    assert info.value.error.code is ErrorCode.INVALID_REQUEST
    assert "already followed" in info.value.error.message and "r1" in info.value.error.message
    # Its own request may name it (a coordinator that restarted): nothing changes.
    assert adopt(bus, "r1", goal_id).goal_id == goal_id_text(goal_id)
    nav2.finish(goal_id, GoalStatus.SUCCEEDED)
    assert outputs.wait_result("r1").outcome is NavOutcome.SUCCEEDED
    assert outputs.results("r2") == []


def test_start_logs_the_goals_still_running_and_cancels_none(
    bus: InMemoryBus, nav2, outputs: Outputs, caplog: pytest.LogCaptureFixture
) -> None:
    running, ended = goal_of_a_gone_navigator(bus), goal_of_a_gone_navigator(bus)
    nav2.finish(ended, GoalStatus.SUCCEEDED)
    caplog.set_level(logging.INFO, logger="navigator")
    service = start(bus, settings())
    try:
        wait_until(
            lambda: goal_id_text(running) in caplog.text, timeout=WAIT_S, what="the start log"
        )
        assert "EXECUTING on the robot and not followed" in caplog.text
        assert goal_id_text(ended) not in caplog.text
        assert nav2.cancels == [] and nav2.status_of(running) == GoalStatus.EXECUTING
    finally:
        service.close()
    assert nav2.cancels == []  # shutting down cancels only what it follows


@pytest.mark.parametrize("bridge", ["failing", "restarting"])
@pytest.mark.parametrize(
    ("status", "outcome"),
    [
        (GoalStatus.SUCCEEDED, NavOutcome.SUCCEEDED),
        (GoalStatus.CANCELED, NavOutcome.CANCELED),
        (GoalStatus.ABORTED, NavOutcome.ABORTED),
    ],
)
def test_an_end_get_result_cannot_report_is_told_by_the_status(
    bus: InMemoryBus,
    outputs: Outputs,
    fake_nav2,
    bridge: str,
    status: GoalStatus,
    outcome: NavOutcome,
    caplog: pytest.LogCaptureFixture,
) -> None:
    # "failing": every get_result fails (the bridge's own query timeout); "restarting": there
    # is no get_result queryable at all.
    nav2 = fake_nav2(bus, RobotConfig(name=ROBOT), failed_result_queries=1_000_000)
    service = start(bus, settings())
    try:
        assert navigate(bus, "r1").accepted
        goal_id = nav2.wait_goal()
        if bridge == "restarting":
            nav2.stop_results()
            wait_until(
                lambda: "nothing answered the result request" in caplog.text,
                timeout=WAIT_S,
                what="the log of a result request nobody answers",
            )
            assert "the robot's side is unreachable" in caplog.text
        nav2.feedback(goal_id, 1.0)
        nav2.finish(goal_id, status, 9000, "not read: get_result never answers")
        result = outputs.wait_result("r1")
        assert result.outcome is outcome
        assert result.final_pose == Pose2D(x=4.0, y=0.5)
        if outcome is not NavOutcome.SUCCEEDED:
            assert "the robot's action status says" in result.error_msg
            assert result.error_code == 0  # not known: not made up
    finally:
        service.close()
    assert len(outputs.results("r1")) == 1


def test_a_stuck_result_query_is_overtaken_by_the_status_once(
    bus: InMemoryBus, outputs: Outputs, fake_nav2
) -> None:
    release = threading.Event()
    nav2 = fake_nav2(bus, RobotConfig(name=ROBOT), hold_results=release)
    service = start(bus, settings())
    try:
        assert navigate(bus, "r1").accepted
        goal_id = nav2.wait_goal()
        nav2.wait_result_queries(1)
        nav2.finish(goal_id, GoalStatus.CANCELED, 0, "canceled by the operator")
        result = outputs.wait_result("r1")  # after the grace, from the status
        assert result.outcome is NavOutcome.CANCELED and "action status" in result.error_msg
        # The follower stops waiting on its stuck query at once.
        wait_until(
            lambda: not any(t.name == "follow-r1" for t in threading.enumerate()),
            timeout=WAIT_S,
            what="the follower's thread to end",
        )
    finally:
        release.set()  # the stuck query answers late: nothing more is published
        service.close()
    assert outputs.results("r1") == [result]


def test_close_cancels_adopted_goals_too(bus: InMemoryBus, nav2, outputs: Outputs) -> None:
    service = start(bus, settings())
    goal_id = goal_of_a_gone_navigator(bus)
    assert adopt(bus, "r1", goal_id).accepted
    service.close()
    assert nav2.cancels == [goal_id]
    assert outputs.results("r1")[0].outcome is NavOutcome.CANCELED


def test_a_new_command_preempts_an_adopted_goal(
    bus: InMemoryBus, navigator: NavigatorService, nav2, outputs: Outputs
) -> None:
    adopted = goal_of_a_gone_navigator(bus)
    assert adopt(bus, "r1", adopted).accepted
    assert navigate(bus, "r2").accepted
    nav2.wait_cancel(adopted)
    old = outputs.wait_result("r1")
    assert old.outcome is NavOutcome.CANCELED and "r2" in old.error_msg
