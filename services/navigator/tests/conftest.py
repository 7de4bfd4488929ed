"""A NavigateToPose action server on the bridge keys, speaking CDR: the robot-side test double.

``FakeNav2`` serves ``send_goal`` / ``get_result`` / ``cancel_goal``, publishes feedback and its
``GoalStatusArray`` on ``status`` on every change (latched: a query on the key answers the last
one, as the simulator's does) exactly as zenoh-bridge-ros2dds exposes a Nav2 server, with the
real message types encoded by ``RosCodec``; the test decides when goals finish. It works on any
``Bus`` (in-memory or Zenoh).
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Any

import pytest

from shared import keys
from shared.bus import Bus, Query
from shared.messages import Pose2D
from shared.ros.cdr import goal_status_array
from shared.ros.codec import (
    CANCEL_GOAL_REQUEST,
    CANCEL_GOAL_RESPONSE,
    NTP_FEEDBACK_MESSAGE,
    NTP_GET_RESULT_REQUEST,
    NTP_GET_RESULT_RESPONSE,
    NTP_SEND_GOAL_REQUEST,
    NTP_SEND_GOAL_RESPONSE,
    RosCodec,
)
from shared.ros.codes import TERMINAL_STATUSES, CancelReturn, GoalStatus
from shared.ros.convert import now_stamp, pose_stamped
from shared.settings import RobotConfig, RosDistro

WAIT_S = 5.0


@dataclass
class _Goal:
    request: object
    stamp: dict[str, int]
    status: int = GoalStatus.EXECUTING
    error_code: int = 0
    error_msg: str = ""
    result_forgotten: bool = False


class FakeNav2:
    """A NavigateToPose action server on one robot's bridge keys."""

    def __init__(
        self,
        bus: Bus,
        robot: RobotConfig,
        *,
        accept: bool = True,
        failed_result_queries: int = 0,
        running_result_queries: int = 0,
        hold_cancels: threading.Event | None = None,
        hold_results: threading.Event | None = None,
        linger_canceling: bool = False,
        serve_status: bool = True,
        lose_goal_answers: bool = False,
    ) -> None:
        self.bus = bus
        self.codec = RosCodec(robot.ros_distro)
        self.distro = robot.ros_distro
        self.keys = keys.action_keys(robot.bridge_namespace, robot.topics.navigate_to_pose)
        self.accept = accept
        self.failed_result_queries = failed_result_queries
        self.running_result_queries = running_result_queries
        self.hold_cancels = hold_cancels
        self.hold_results = hold_results
        self.linger_canceling = linger_canceling
        self.lose_goal_answers = lose_goal_answers
        self._closed = threading.Event()
        self.goals: dict[bytes, _Goal] = {}
        self.cancels: list[bytes] = []
        self.result_queries = 0
        self.status_queries = 0
        self._cond = threading.Condition()
        self._latest_status: bytes | None = None
        self._generation = 0
        self._status_lock = threading.Lock()
        self._handles = [
            bus.serve(self.keys.send_goal, self._on_send_goal),
            bus.serve(self.keys.cancel_goal, self._on_cancel_goal),
        ]
        self._result_handle = bus.serve(self.keys.get_result, self._on_get_result)
        if serve_status:
            self._handles.append(bus.serve(self.keys.status, self._on_status_query))

    def close(self) -> None:
        self._closed.set()
        for handle in [*self._handles, self._result_handle]:
            handle.close()
        with self._cond:
            for goal in self.goals.values():
                if goal.status not in TERMINAL_STATUSES:
                    goal.status = GoalStatus.ABORTED
            self._cond.notify_all()

    def restart(self) -> None:
        """Forget every goal, as a restarted action server does; pending results never come."""
        with self._cond:
            self.goals.clear()
            self._generation += 1
            self._cond.notify_all()
        self._publish_status()

    def stop_results(self) -> None:
        """Stop answering get_result (a restarting bridge has no queryable for it)."""
        self._result_handle.close()

    def start_results(self) -> None:
        """Answer get_result again (the bridge is back)."""
        self._result_handle = self.bus.serve(self.keys.get_result, self._on_get_result)

    def _publish_status(self) -> None:
        # Outside the goal lock, like an action server publishing after a transition.
        with self._status_lock:
            with self._cond:
                entries = [
                    (goal_id, g.stamp["sec"], g.stamp["nanosec"], int(g.status))
                    for goal_id, g in self.goals.items()
                ]
            payload = goal_status_array(entries)
            self._latest_status = payload
            self.bus.publish(self.keys.status, payload)

    def _on_status_query(self, query: Query) -> None:
        with self._status_lock:
            latest = self._latest_status
        with self._cond:
            self.status_queries += 1
            self._cond.notify_all()
        if latest is not None:  # nothing published yet: no reply, like an empty cache
            query.reply(latest)

    def _reply(self, query: Query, typename: str, values: dict[str, Any]) -> None:
        query.reply(self.codec.encode(self.codec.build(typename, values)))

    def _on_send_goal(self, query: Query) -> None:
        request = self.codec.decode(query.payload, NTP_SEND_GOAL_REQUEST)
        stamp = now_stamp()
        with self._cond:
            if self.accept:
                self.goals[bytes(bytearray(request.goal_id.uuid))] = _Goal(request, stamp)
            self._cond.notify_all()
        if not self.lose_goal_answers:
            self._reply(query, NTP_SEND_GOAL_RESPONSE, {"accepted": self.accept, "stamp": stamp})
        if self.accept:
            self._publish_status()
        if self.lose_goal_answers:
            # The answer lost on its way back (a link dropping): the asker hears nothing.
            self._closed.wait(3 * WAIT_S)

    def _on_get_result(self, query: Query) -> None:
        goal_id = bytes(
            bytearray(self.codec.decode(query.payload, NTP_GET_RESULT_REQUEST).goal_id.uuid)
        )
        with self._cond:
            self.result_queries += 1
            self._cond.notify_all()
        if self.hold_results is not None:
            # A result query stuck somewhere between the robot and the navigator (for longer
            # than a test waits for anything).
            assert self.hold_results.wait(3 * WAIT_S)
        with self._cond:
            if self.failed_result_queries > 0:
                # What the bridge answers once its own queries_timeout expires.
                self.failed_result_queries -= 1
                query.reply_err(b"Timeout on get_result")
                return
            goal = self.goals.get(goal_id)
            if goal is None or goal.result_forgotten:
                self._reply(query, NTP_GET_RESULT_RESPONSE, {"status": GoalStatus.UNKNOWN})
                return
            if self.running_result_queries > 0:
                # What a server answers when its own wait for the result runs out.
                self.running_result_queries -= 1
                self._reply(query, NTP_GET_RESULT_RESPONSE, {"status": goal.status})
                return
            generation = self._generation
            self._cond.wait_for(
                lambda: goal.status in TERMINAL_STATUSES or self._generation != generation,
                timeout=WAIT_S,
            )
            if goal.status not in TERMINAL_STATUSES or self._generation != generation:
                return
        result = (
            {"error_code": goal.error_code, "error_msg": goal.error_msg}
            if self.distro is RosDistro.JAZZY
            else {}
        )
        self._reply(query, NTP_GET_RESULT_RESPONSE, {"status": goal.status, "result": result})

    def _on_cancel_goal(self, query: Query) -> None:
        request = self.codec.decode(query.payload, CANCEL_GOAL_REQUEST)
        goal_id = bytes(bytearray(request.goal_info.goal_id.uuid))
        canceling = []
        with self._cond:
            self.cancels.append(goal_id)
            self._cond.notify_all()
        if self.hold_cancels is not None:
            assert self.hold_cancels.wait(WAIT_S)
        with self._cond:
            goal = self.goals.get(goal_id)
            if goal is None:
                code = CancelReturn.ERROR_UNKNOWN_GOAL_ID
            elif goal.status not in (GoalStatus.ACCEPTED, GoalStatus.EXECUTING):
                # rcl_action's answer for a goal that is not cancelable: ended, or canceling.
                code = CancelReturn.ERROR_GOAL_TERMINATED
            else:
                code = CancelReturn.ERROR_NONE
                goal.status = GoalStatus.CANCELING
                canceling.append({"goal_id": {"uuid": list(goal_id)}, "stamp": goal.stamp})
            self._cond.notify_all()
        self._reply(
            query, CANCEL_GOAL_RESPONSE, {"return_code": code, "goals_canceling": canceling}
        )
        if canceling:
            self._publish_status()
            if not self.linger_canceling:
                self.finish(goal_id, GoalStatus.CANCELED)

    def wait_goal(self, index: int = 0) -> bytes:
        with self._cond:
            assert self._cond.wait_for(lambda: len(self.goals) > index, timeout=WAIT_S)
            return list(self.goals)[index]

    def wait_result_queries(self, count: int) -> None:
        with self._cond:
            assert self._cond.wait_for(lambda: self.result_queries >= count, timeout=WAIT_S)

    def wait_status_queries(self, count: int) -> None:
        with self._cond:
            assert self._cond.wait_for(lambda: self.status_queries >= count, timeout=WAIT_S)

    def wait_cancel(self, goal_id: bytes) -> None:
        with self._cond:
            assert self._cond.wait_for(lambda: goal_id in self.cancels, timeout=WAIT_S)

    def feedback(self, goal_id: bytes, distance: float) -> None:
        values = {
            "goal_id": {"uuid": list(goal_id)},
            "feedback": {
                "current_pose": pose_stamped(Pose2D(x=5.0 - distance, y=0.5), now_stamp()),
                "navigation_time": {"sec": 3, "nanosec": 0},
                "estimated_time_remaining": {"sec": int(distance * 4), "nanosec": 0},
                "number_of_recoveries": 0,
                "distance_remaining": distance,
            },
        }
        message = self.codec.encode(self.codec.build(NTP_FEEDBACK_MESSAGE, values))
        self.bus.publish(self.keys.feedback, message)

    def finish(self, goal_id: bytes, status: int, error_code: int = 0, error_msg: str = "") -> None:
        with self._cond:
            goal = self.goals[goal_id]
            goal.status, goal.error_code, goal.error_msg = status, error_code, error_msg
            self._cond.notify_all()
        self._publish_status()

    def forget_result(self, goal_id: bytes) -> None:
        """Answer get_result for the goal with UNKNOWN, its status still listed."""
        with self._cond:
            self.goals[goal_id].result_forgotten = True

    def status_of(self, goal_id: bytes) -> int:
        with self._cond:
            return self.goals[goal_id].status


Nav2Factory = Callable[..., FakeNav2]
"""``make(bus, robot, **options)``: a FakeNav2, closed at the end of the test."""


@pytest.fixture
def fake_nav2() -> Iterator[Nav2Factory]:
    """Return a factory of action servers, closed at the end of the test."""
    servers: list[FakeNav2] = []

    def make(bus: Bus, robot: RobotConfig, **options: Any) -> FakeNav2:
        server = FakeNav2(bus, robot, **options)
        servers.append(server)
        return server

    yield make
    for server in servers:
        server.close()
