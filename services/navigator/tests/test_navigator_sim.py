"""A navigator killed with SIGKILL mid-drive, on the simulator: the next one adopts its goal.

The simulator (its Nav2-like action server and latched action status on the bridge keys) runs
in this process on a real router; each navigator is a ``python -m navigator`` process. The
robot's own pose (the simulator's state) is checked against what the navigator reported.
"""

from __future__ import annotations

import json
import math
import os
import queue
import subprocess
import sys
import threading
from collections.abc import Iterator
from pathlib import Path

import pytest

from shared import keys
from shared.action import goal_id_bytes
from shared.bus import fetch_latched, query_model
from shared.messages import (
    CancelReply,
    NavGoal,
    NavigateAccepted,
    NavigateCommand,
    NavOutcome,
    NavProgress,
    NavResult,
    Point3,
    Pose2D,
    SimRobotState,
    decode,
    encode,
)
from shared.ros import GoalStatus, read_goal_statuses
from shared.settings import ZenohSettings
from shared.zenoh_bus import ZenohBus, open_session
from sim_robot.adapters.simulator import Simulator
from sim_robot.config import SimSettings
from sim_robot.core.world import load_world
from tooling.procs import wait_until

ROBOT = "bot1"
WAIT_S = 10.0
ACTION = keys.action_keys(ROBOT, "/navigate_to_pose")


class Robot:
    """The client side: commands in, progress, results and the robot's true pose out."""

    def __init__(self, bus: ZenohBus) -> None:
        self.bus = bus
        self.outputs: queue.Queue[NavProgress | NavResult] = queue.Queue()
        self._pose: Pose2D | None = None
        self._states = 0
        self._lock = threading.Condition()
        self._handles = [
            bus.subscribe(keys.nav_progress(ROBOT, keys.ANY), self._collect(NavProgress)),
            bus.subscribe(keys.nav_result(ROBOT, keys.ANY), self._collect(NavResult)),
            bus.subscribe(keys.sim_robot_state(ROBOT), self._on_state),
        ]

    def _collect(self, model: type[NavProgress] | type[NavResult]):
        return lambda sample: self.outputs.put(decode(model, sample.payload))

    def _on_state(self, sample) -> None:
        state = decode(SimRobotState, sample.payload)
        with self._lock:
            self._pose = state.pose
            self._states += 1
            self._lock.notify_all()

    def pose_after(self, states: int) -> Pose2D:
        """Return the pose once ``states`` more states have come from the simulator."""
        with self._lock:
            target = self._states + states
            assert self._lock.wait_for(lambda: self._states >= target, timeout=WAIT_S)
            assert self._pose is not None
            return self._pose

    @property
    def pose(self) -> Pose2D:
        with self._lock:
            assert self._pose is not None, "no state from the simulator"
            return self._pose

    def command(self, request_id: str, x: float, y: float, adopt: str | None = None):
        command = NavigateCommand(
            request_id=request_id, goal=NavGoal(position=Point3(x=x, y=y)), adopt_goal_id=adopt
        )
        return query_model(
            self.bus,
            keys.navigate(ROBOT),
            NavigateAccepted,
            encode(command),
            timeout=WAIT_S,
            service="navigator",
        )

    def next(self, request_id: str, model: type[NavProgress] | type[NavResult]):
        while True:
            item = self.outputs.get(timeout=WAIT_S)
            if item.request_id == request_id and isinstance(item, model):
                return item

    def status(self, goal_id: str) -> GoalStatus | None:
        (reply,) = fetch_latched(self.bus, ACTION.status, timeout=WAIT_S)
        for listed, _sec, _nanosec, status in read_goal_statuses(reply.payload):
            if listed == goal_id_bytes(goal_id):
                return GoalStatus(status)
        return None

    def close(self) -> None:
        for handle in self._handles:
            handle.close()


@pytest.fixture
def robot(router: str) -> Iterator[Robot]:
    zenoh = ZenohSettings(connect=[router])
    with open_session(zenoh) as sim_session, open_session(zenoh) as client_session:
        sim_bus, client_bus = ZenohBus(sim_session), ZenohBus(client_session)
        settings = SimSettings(speed=2.0, frame_rate=1.0, vlm_enabled=False, zenoh=zenoh)
        sim = Simulator(sim_bus, load_world(settings.world), settings)
        sim.start()
        client = Robot(client_bus)
        try:
            wait_until(lambda: client._pose is not None, timeout=WAIT_S, what="the robot's state")
            yield client
        finally:
            client.close()
            sim.close()
            client_bus.close()
            sim_bus.close()


class Navigator:
    """A ``python -m navigator`` process, its log in a file."""

    def __init__(self, router: str, instance: str, log: Path, bus: ZenohBus) -> None:
        env = {
            **os.environ,
            "LANGNAV_ZENOH_CONNECT": json.dumps([router]),
            "LANGNAV_NAVIGATOR_INSTANCE": instance,
            "LANGNAV_NAVIGATOR_ROBOTS": json.dumps([{"name": ROBOT}]),
        }
        self.log = log
        with log.open("wb") as out:
            self.proc = subprocess.Popen(
                [sys.executable, "-m", "navigator"], env=env, stderr=out, stdout=out
            )
        wait_until(
            lambda: (
                bus.alive(keys.alive("navigator"), timeout=1.0)
                == [keys.alive("navigator", instance)]
            ),
            timeout=WAIT_S,
            what=f"navigator {instance}'s liveliness token",
        )

    def text(self) -> str:
        return self.log.read_text(errors="replace")

    def kill(self) -> None:
        self.proc.kill()  # SIGKILL: no cancel, no goodbye
        self.proc.wait(timeout=WAIT_S)


def distance(a: Pose2D, x: float, y: float) -> float:
    return math.hypot(a.x - x, a.y - y)


def test_a_killed_navigators_goal_is_adopted_and_followed(
    router: str, robot: Robot, tmp_path: Path
) -> None:
    navigators: list[Navigator] = []

    def navigator(name: str) -> Navigator:
        navigators.append(Navigator(router, name, tmp_path / f"{name}.log", robot.bus))
        return navigators[-1]

    try:
        first = navigator("first")
        accepted = robot.command("r1", 3.0, 0.0)
        assert accepted.accepted and accepted.goal_id is not None
        robot.next("r1", NavProgress)
        first.kill()
        # Nobody follows the goal now; the robot drives on.
        assert robot.status(accepted.goal_id) is GoalStatus.EXECUTING

        second = navigator("second")
        wait_until(
            lambda: f"goal {accepted.goal_id} is EXECUTING on the robot" in second.text(),
            timeout=WAIT_S,
            what="the second navigator's log of the running goal",
        )
        assert robot.status(accepted.goal_id) is GoalStatus.EXECUTING  # it canceled nothing
        adopted = robot.command("r1", 3.0, 0.0, adopt=accepted.goal_id)
        assert adopted == NavigateAccepted(request_id="r1", accepted=True, goal_id=accepted.goal_id)
        assert robot.next("r1", NavProgress).distance_remaining > 0.0
        result = robot.next("r1", NavResult)
        assert result.outcome is NavOutcome.SUCCEEDED
        assert distance(robot.pose, 3.0, 0.0) < 0.3  # the robot really is there

        # Killed again mid-drive: the next navigator adopts, then stops the robot on request.
        accepted = robot.command("r2", 0.0, 3.0)
        assert accepted.accepted and accepted.goal_id is not None
        robot.next("r2", NavProgress)
        second.kill()
        third = navigator("third")
        assert robot.command("r2", 0.0, 3.0, adopt=accepted.goal_id).accepted
        reply = query_model(
            robot.bus,
            keys.nav_cancel(ROBOT, "r2"),
            CancelReply,
            timeout=WAIT_S,
            service="navigator",
        )
        assert reply.accepted and "CANCELING" in reply.message
        result = robot.next("r2", NavResult)
        assert result.outcome is NavOutcome.CANCELED
        assert robot.status(accepted.goal_id) is GoalStatus.CANCELED
        stopped = robot.pose_after(1)
        assert distance(stopped, 0.0, 3.0) > 0.3  # stopped on the way, not arrived
        later = robot.pose_after(10)
        assert distance(later, stopped.x, stopped.y) < 0.01  # and it stays stopped
        assert "Traceback" not in third.text()
    finally:
        for each in navigators:
            if each.proc.poll() is None:
                each.kill()
