"""Nav2's Spin through the navigator, on the simulator's action server over a real router.

The simulator and the navigator run in this process, each on its own Zenoh session; the robot's
own heading (the simulator's state) is checked against what the navigator reported.
"""

from __future__ import annotations

import math
import queue
from collections.abc import Iterator

import pytest

from navigator.adapters.service import NavigatorService
from navigator.config import NavigatorSettings
from shared import keys
from shared.bus import query_model
from shared.messages import (
    CancelReply,
    NavigateAccepted,
    NavOutcome,
    NavResult,
    SimRobotState,
    SpinCommand,
    SpinProgress,
    decode,
    encode,
)
from shared.ros.codes import SpinError
from shared.settings import ZenohSettings
from shared.zenoh_bus import ZenohBus, open_session
from sim_robot.adapters.simulator import Simulator
from sim_robot.config import SimSettings
from sim_robot.core.world import load_world
from tooling.procs import wait_until

ROBOT = "bot1"
WAIT_S = 10.0


class Client:
    """Spin commands in; progress, results and the robot's true heading out."""

    def __init__(self, bus: ZenohBus) -> None:
        self.bus = bus
        self.outputs: queue.Queue[SpinProgress | NavResult] = queue.Queue()
        self.yaw: float | None = None
        self._handles = [
            bus.subscribe(keys.spin_progress(ROBOT, keys.ANY), self._put(SpinProgress)),
            bus.subscribe(keys.spin_result(ROBOT, keys.ANY), self._put(NavResult)),
            bus.subscribe(keys.sim_robot_state(ROBOT), self._on_state),
        ]

    def _put(self, model: type[SpinProgress] | type[NavResult]):
        return lambda sample: self.outputs.put(decode(model, sample.payload))

    def _on_state(self, sample) -> None:
        self.yaw = decode(SimRobotState, sample.payload).pose.yaw

    def spin(self, request_id: str, angle: float, allowance: float = 0.0) -> NavigateAccepted:
        command = SpinCommand(request_id=request_id, angle=angle, time_allowance_s=allowance)
        return query_model(
            self.bus,
            keys.spin(ROBOT),
            NavigateAccepted,
            encode(command),
            timeout=WAIT_S,
            service="navigator",
        )

    def next(self, request_id: str, model: type[SpinProgress] | type[NavResult]):
        while True:
            item = self.outputs.get(timeout=WAIT_S)
            if item.request_id == request_id and isinstance(item, model):
                return item

    def close(self) -> None:
        for handle in self._handles:
            handle.close()


@pytest.fixture(scope="module")
def client(router: str) -> Iterator[Client]:
    zenoh = ZenohSettings(connect=[router])
    with open_session(zenoh) as sim_session, open_session(zenoh) as nav_session:
        with open_session(zenoh) as client_session:
            sim_bus, nav_bus = ZenohBus(sim_session), ZenohBus(nav_session)
            settings = SimSettings(speed=2.0, frame_rate=1.0, vlm_enabled=False, zenoh=zenoh)
            sim = Simulator(sim_bus, load_world(settings.world), settings)
            sim.start()
            navigator = NavigatorService(nav_bus, NavigatorSettings(zenoh=zenoh))
            navigator.start()
            spin_client = Client(ZenohBus(client_session))
            try:
                wait_until(lambda: spin_client.yaw is not None, timeout=WAIT_S, what="a state")
                yield spin_client
            finally:
                spin_client.close()
                navigator.close()
                sim.close()


def _turned(before: float, after: float) -> float:
    return math.atan2(math.sin(after - before), math.cos(after - before))


def test_a_spin_turns_the_robot_with_progress_and_one_result(client: Client) -> None:
    before = client.yaw
    assert before is not None
    accepted = client.spin("quarter", -math.pi / 2)
    assert accepted.accepted and accepted.goal_id
    progress = client.next("quarter", SpinProgress)
    assert 0.0 <= progress.angular_distance_traveled < math.pi / 2
    result = client.next("quarter", NavResult)
    assert (result.outcome, result.error_code) == (NavOutcome.SUCCEEDED, 0)
    wait_until(
        lambda: abs(_turned(before, client.yaw or 0.0) + math.pi / 2) < 0.02,
        timeout=WAIT_S,
        what="the robot's heading a quarter turn clockwise",
    )


def test_a_spin_canceled_ends_canceled_once_the_robot_stopped(client: Client) -> None:
    assert client.spin("full", 2 * math.pi).accepted
    client.next("full", SpinProgress)
    reply = query_model(
        client.bus,
        keys.spin_cancel(ROBOT, "full"),
        CancelReply,
        b"",
        timeout=WAIT_S,
        service="navigator",
    )
    assert reply.accepted, reply.message
    result = client.next("full", NavResult)
    assert result.outcome == NavOutcome.CANCELED
    again = query_model(
        client.bus,
        keys.spin_cancel(ROBOT, "full"),
        CancelReply,
        b"",
        timeout=WAIT_S,
        service="navigator",
    )
    assert (again.accepted, again.message) == (False, "no spin in progress")


def test_a_spin_past_its_time_allowance_aborts_with_nav2s_timeout(client: Client) -> None:
    assert client.spin("late", 6.0, allowance=0.5).accepted
    result = client.next("late", NavResult)
    assert (result.outcome, result.error_code) == (NavOutcome.ABORTED, SpinError.TIMEOUT)
    assert result.error_msg.startswith("the spin ran out of its time allowance")


def test_a_bad_spin_command_is_refused(client: Client) -> None:
    replies = client.bus.query(
        keys.spin(ROBOT), b'{"request_id": "x", "angle": 99}', timeout=WAIT_S
    )
    assert len(replies) == 1 and not replies[0].ok
    assert b"invalid SpinCommand: angle" in replies[0].payload
