"""A request ends as the robot's own action server says: not as a relay or a wait assumes.

The fake action server speaks the bridge's real wire: CancelGoal CDR on ``cancel_goal`` and a
GoalStatusArray on ``status`` (published on each change and served as the latched sample).
"""

from __future__ import annotations

import threading
from typing import TYPE_CHECKING

import pytest

from shared import keys
from shared.action import goal_id_bytes
from shared.bus import Bus, Query
from shared.messages import ErrorCode, NavOutcome, NavProgress, Pose2D, RequestStage
from shared.ros.cdr import goal_status_array
from shared.ros.codec import CANCEL_GOAL_REQUEST, CANCEL_GOAL_RESPONSE, RosCodec
from shared.ros.codes import GoalStatus
from tooling.procs import wait_until

if TYPE_CHECKING:
    from .conftest import World

TEXT = "I need to send a letter"
WAIT_S = 5.0
S = RequestStage


class FakeActionServer:
    """The robot's NavigateToPose action server: status list and cancel_goal, nothing else."""

    def __init__(self, bus: Bus, namespace: str = "bot1", *, honour_cancel: bool = True) -> None:
        self.bus = bus
        self.codec = RosCodec()
        self.action = keys.action_keys(namespace, "/navigate_to_pose")
        self.honour_cancel = honour_cancel
        self.statuses: dict[bytes, GoalStatus] = {}
        self.cancels: list[bytes] = []
        self._lock = threading.Lock()
        self._handles = [
            bus.serve(self.action.cancel_goal, self._on_cancel),
            bus.serve(self.action.status, lambda q: q.reply(self.status_cdr())),
        ]

    def status_cdr(self) -> bytes:
        with self._lock:
            entries = [(g, 0, 0, int(s)) for g, s in self.statuses.items()]
        return goal_status_array(entries)

    def set(self, goal_id: str, status: GoalStatus) -> None:
        with self._lock:
            self.statuses[goal_id_bytes(goal_id)] = status
        self.bus.publish(self.action.status, self.status_cdr())

    def _on_cancel(self, query: Query) -> None:
        request = self.codec.decode(query.payload, CANCEL_GOAL_REQUEST)
        goal = bytes(bytearray(request.goal_info.goal_id.uuid))
        self.cancels.append(goal)
        response = {"return_code": 0, "goals_canceling": []}
        query.reply(self.codec.encode(self.codec.build(CANCEL_GOAL_RESPONSE, response)))
        if self.honour_cancel:
            with self._lock:
                self.statuses[goal] = GoalStatus.CANCELED
            self.bus.publish(self.action.status, self.status_cdr())

    def close(self) -> None:
        for handle in self._handles:
            handle.close()


@pytest.fixture
def robot_action(world):
    server = FakeActionServer(world.bus)
    yield server
    server.close()


def navigating(world: World, **settings: object) -> str:
    """Start the coordinator, submit, and return the goal id the navigator gave the request."""
    world.start(**settings)
    world.ready()
    assert world.submit(TEXT, "r1").accepted
    world.navigator.wait_command()
    world.events.wait("r1", lambda e: e.stage is S.NAVIGATING, "navigating")
    wait_until(lambda: "r1" in world.navigator.goal_ids, timeout=WAIT_S, what="the goal id")
    return world.navigator.goal_ids["r1"]


def kill_navigator(world) -> None:
    world.navigator.close()  # its queryables and its liveliness token go, as on kill -9


def test_a_vanished_navigator_leaves_the_robot_status_to_say_how_it_ended(
    world, robot_action
) -> None:
    goal = navigating(world, result_grace_s=0.1, arrival_check=False)
    robot_action.set(goal, GoalStatus.EXECUTING)
    kill_navigator(world)
    world.events.wait("r1", lambda e: "Lost contact with the navigator" in e.message, "notice")
    robot_action.set(goal, GoalStatus.SUCCEEDED)
    events = world.events.wait_terminal("r1")
    assert events[-1].stage is S.SUCCEEDED
    assert events[-1].message == "Arrived at the mailbox"


def test_cancel_without_a_navigator_stops_the_robot_itself(world, robot_action) -> None:
    goal = navigating(world)
    robot_action.set(goal, GoalStatus.EXECUTING)
    kill_navigator(world)
    assert world.cancel("r1").accepted
    events = world.events.wait_terminal("r1")
    assert robot_action.cancels == [goal_id_bytes(goal)]
    assert events[-1].stage is S.CANCELED
    assert robot_action.statuses[goal_id_bytes(goal)] is GoalStatus.CANCELED


def test_a_stop_nothing_confirms_is_never_reported_as_canceled(world) -> None:
    server = FakeActionServer(world.bus, honour_cancel=False)
    try:
        goal = navigating(world, cancel_wait_s=0.3)
        server.set(goal, GoalStatus.EXECUTING)
        world.navigator.confirm_cancel = False
        assert world.cancel("r1").accepted
        events = world.events.wait_terminal("r1")
    finally:
        server.close()
    assert events[-1].stage is S.FAILED
    assert events[-1].error.code is ErrorCode.STOP_UNCONFIRMED
    assert "may still be moving" in events[-1].message


def test_a_silent_robot_is_reported_and_recoveries_are_shown(world, robot_action) -> None:
    goal = navigating(world, stall_timeout_s=0.3)
    robot_action.set(goal, GoalStatus.EXECUTING)
    world.events.wait("r1", lambda e: "has not reported for 0.3 s" in e.message, "stall")
    world.bus.publish(
        keys.nav_progress("bot1", "r1"),
        NavProgress(
            request_id="r1",
            current_pose=Pose2D(x=1.0, y=1.0),
            distance_remaining=2.0,
            navigation_time_s=3.0,
            estimated_time_remaining_s=8.0,
            number_of_recoveries=1,
        )
        .model_dump_json()
        .encode(),
    )
    world.events.wait("r1", lambda e: "reporting again" in e.message, "back")
    world.events.wait("r1", lambda e: "recovery 1" in e.message, "recovery")
    world.navigator.finish("r1", NavOutcome.SUCCEEDED)
    assert world.events.wait_terminal("r1")[-1].stage is S.SUCCEEDED


def test_an_estimate_only_request_leaves_the_navigation_alone(world, robot_action) -> None:
    navigating(world)
    assert world.submit(TEXT, "r2", navigate=False).accepted
    assert world.events.wait_terminal("r2")[-1].stage is S.SUCCEEDED
    assert world.events.of("r1")[-1].stage is S.NAVIGATING
    assert world.navigator.cancels == []


def test_a_goal_that_ended_while_the_coordinator_was_down_ends_as_the_robot_says(
    world, robot_action
) -> None:
    # The first coordinator navigates, then dies without a word (its journal stays as it was).
    goal = navigating(world)
    robot_action.set(goal, GoalStatus.EXECUTING)
    first = world.service
    run = first.links["bot1"].book.get("r1")
    wait_until(lambda: run.goal_id == goal, timeout=WAIT_S, what="the goal kept")
    first._events.close(1.0)  # everything it emitted is journaled, nothing more will be
    first._journal.close()
    world.service = None
    kill_navigator(world)
    robot_action.set(goal, GoalStatus.SUCCEEDED)  # the robot arrives, nobody watching

    world.start(result_grace_s=0.1)
    events = world.events.wait_terminal("r1")
    first._workers.close(0.0)  # the first service's pool: drop what it queues, wait for nothing
    first.links["bot1"].close()
    assert events[-1].stage is S.SUCCEEDED
    assert events[-1].message == "Arrived at the mailbox"


def test_an_internal_error_while_driving_is_never_reported_as_stopped(
    world, robot_action, monkeypatch: pytest.MonkeyPatch
) -> None:
    from coordinator.adapters.navigation import Navigation

    def broken(*args: object) -> None:
        raise RuntimeError("a bug while following")

    monkeypatch.setattr(Navigation, "_follow", broken)
    navigating(world)
    events = world.events.wait_terminal("r1")
    assert events[-1].stage is S.FAILED
    assert events[-1].error.code is ErrorCode.STOP_UNCONFIRMED
    assert "may still be moving" in events[-1].message
    world.navigator.wait_cancel("r1")  # it was asked to stop all the same
