"""The navigator on the simulator: killed mid-drive and adopted, and goals whose answer is lost.

The simulator (its Nav2-like action server and latched action status on the bridge keys) runs
in this process on a real router; a navigator killed with SIGKILL is a ``python -m navigator``
process, and the next one adopts its goal. A link that loses the goal's answer on its way back
(:class:`LossyLink`) must never make the navigator say a robot that drives was not given the
goal. The robot's own pose (the simulator's state) is checked against what the navigator said.
"""

from __future__ import annotations

import json
import math
import queue
import signal
import subprocess
import threading
from collections.abc import Iterator
from contextlib import ExitStack
from functools import partial
from pathlib import Path

import pytest

from navigator.adapters.service import NavigatorService
from navigator.config import NavigatorSettings
from shared import keys
from shared.action import goal_id_bytes, goal_id_text
from shared.bus import Query, Sample, fetch_latched, query_model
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
    SimRobotState,
    SpinCommand,
    decode,
    encode,
)
from shared.ros.cdr import read_goal_statuses
from shared.ros.codec import NTP_SEND_GOAL_REQUEST, SPIN_SEND_GOAL_REQUEST, RosCodec
from shared.ros.codes import GoalStatus
from shared.settings import RobotConfig, ZenohSettings
from shared.zenoh_bus import ZenohBus, open_session
from sim_robot.adapters.simulator import Simulator
from sim_robot.config import SimSettings
from sim_robot.core.world import load_world
from tooling.procs import service_process, token_up, wait_until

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

    def status(self, goal_id: str, action: keys.ActionKeys = ACTION) -> GoalStatus | None:
        (reply,) = fetch_latched(self.bus, action.status, timeout=WAIT_S)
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
        # Real time: a goal must outlast a navigator process's start on a loaded machine (at
        # twice the speed, one started in 6 s found the robot already arrived).
        settings = SimSettings(speed=1.0, frame_rate=1.0, vlm_enabled=False, zenoh=zenoh)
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

    def __init__(self, proc: subprocess.Popen[bytes], log: Path) -> None:
        self.proc = proc
        self.log = log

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
    running = ExitStack()

    def navigator(name: str) -> Navigator:
        log = tmp_path / f"{name}.log"
        with log.open("wb") as out:
            proc = running.enter_context(
                service_process(
                    "navigator",
                    router=router,
                    env={
                        "LANGNAV_NAVIGATOR_INSTANCE": name,
                        "LANGNAV_NAVIGATOR_ROBOTS": json.dumps([{"name": ROBOT}]),
                    },
                    ready=token_up(robot.bus, "navigator", name, alone=True),
                    what=f"navigator {name}'s liveliness token",
                    timeout=WAIT_S,
                    stop_signal=signal.SIGKILL,
                    stdout=out,
                    stderr=out,
                )
            )
        return Navigator(proc, log)

    with running:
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


LOSSY = "lossy"
"""The namespace under which :class:`LossyLink` shows the simulator's action keys."""
LINK_TOKEN = f"{LOSSY}/link"
"""The liveliness token :class:`LossyLink` declares once its keys are served."""
HOLD_S = 3.0
"""How long a lost answer's query is held (longer than the navigator waits for it)."""


class LossyLink:
    """The simulator's action keys under namespace ``lossy``, as over a link that drops.

    Queries are forwarded to the simulator's own keys and its feedback and status published
    back; the goals' answers never come back, the robot having got the goal all the same. With
    ``drop_cancels`` the cancels are lost on the way there.
    """

    def __init__(self, bus: ZenohBus) -> None:
        self.bus = bus
        self.drop_cancels = False
        self.goals: list[str] = []
        self._released = threading.Event()
        self._handles = [bus.serve(f"{LOSSY}/**", self._forward)]
        for action in ("navigate_to_pose", "spin"):
            for topic in ("feedback", "status"):
                source = f"{ROBOT}/{action}/_action/{topic}"
                target = f"{LOSSY}/{action}/_action/{topic}"
                self._handles.append(bus.subscribe(source, partial(self._republish, target)))
        # Declared last: once the router shows it, it routes to the keys declared before it.
        self._handles.append(bus.declare_token(LINK_TOKEN))

    def _republish(self, target: str, sample: Sample) -> None:
        self.bus.publish(target, sample.payload)

    def _forward(self, query: Query) -> None:
        key = ROBOT + query.key.removeprefix(LOSSY)
        if self.drop_cancels and key.endswith("/cancel_goal"):
            self._released.wait(HOLD_S)
            return
        replies = self.bus.query(key, query.payload, timeout=WAIT_S)
        if key.endswith("/send_goal"):
            typename = SPIN_SEND_GOAL_REQUEST if "/spin/" in key else NTP_SEND_GOAL_REQUEST
            request = RosCodec().decode(query.payload, typename)
            self.goals.append(goal_id_text(bytes(bytearray(request.goal_id.uuid))))
            self._released.wait(HOLD_S)  # the answer lost: the asker hears nothing in time
            return
        for reply in replies:
            if reply.ok:
                query.reply(reply.payload)
            else:
                query.reply_err(reply.payload)

    def close(self) -> None:
        self._released.set()
        for handle in reversed(self._handles):
            handle.close()


def test_a_goal_whose_answer_is_lost_is_never_called_not_given_while_the_robot_drives(
    router: str, robot: Robot
) -> None:
    zenoh = ZenohSettings(connect=[router])
    settings = NavigatorSettings(
        robots=[RobotConfig(name=ROBOT, namespace=LOSSY)],
        send_goal_timeout_s=1.0,
        cancel_timeout_s=2.0,
        status_timeout_s=1.0,
        instance="lossy",
        zenoh=zenoh,
    )
    with open_session(zenoh) as link_session, open_session(zenoh) as nav_session:
        link = LossyLink(ZenohBus(link_session))
        navigator = NavigatorService(ZenohBus(nav_session), settings)
        try:
            # Both reachable through the router before the first goal (a loaded machine is slow
            # to route a new declaration).
            wait_until(
                lambda: robot.bus.alive(LINK_TOKEN, timeout=1.0) == [LINK_TOKEN],
                timeout=WAIT_S,
                what="the lossy link's keys",
            )
            navigator.start()
            token = keys.alive("navigator", "lossy")
            wait_until(
                lambda: robot.bus.alive(token, timeout=1.0) == [token],
                timeout=WAIT_S,
                what="the navigator's liveliness token",
            )
            # The goal reached the robot, its answer did not come back: the navigator cancels
            # it, and says it was not taken only once the robot says the goal ended.
            accepted = robot.command("r1", 3.0, 0.0)
            assert not accepted.accepted and accepted.error is not None
            assert accepted.error.code is ErrorCode.NAVIGATION_UNAVAILABLE, accepted.error
            assert "within 1 s" in accepted.error.message
            assert "it has ended (CANCELED)" in accepted.error.message
            assert robot.status(link.goals[-1]) is GoalStatus.CANCELED
            stopped = robot.pose_after(1)
            later = robot.pose_after(5)
            assert distance(later, stopped.x, stopped.y) < 0.01  # and it stays stopped

            # A spin, alike.
            spin = query_model(
                robot.bus,
                keys.spin(ROBOT),
                NavigateAccepted,
                encode(SpinCommand(request_id="s1", angle=6.0)),
                timeout=WAIT_S,
                service="navigator",
            )
            assert not spin.accepted and spin.error is not None
            assert spin.error.code is ErrorCode.NAVIGATION_UNAVAILABLE, spin.error
            assert (
                "had taken the spin all the same, and it has ended (CANCELED)" in spin.error.message
            )
            spin_action = keys.action_keys(ROBOT, "/spin")
            assert robot.status(link.goals[-1], spin_action) is GoalStatus.CANCELED

            # The cancel lost too: the robot drives on, and the navigator says it may.
            link.drop_cancels = True
            before = robot.pose_after(1)
            accepted = robot.command("r2", 0.0, 3.0)
            assert not accepted.accepted and accepted.error is not None
            assert accepted.error.code is ErrorCode.STOP_UNCONFIRMED, accepted.error
            assert accepted.error.message.endswith("the robot may still be moving")
            assert robot.status(link.goals[-1]) is GoalStatus.EXECUTING
            assert distance(robot.pose_after(2), before.x, before.y) > 0.05  # it is moving
        finally:
            navigator.close()
            link.close()
