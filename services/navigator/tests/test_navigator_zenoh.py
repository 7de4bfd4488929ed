"""``python -m navigator`` on a real Zenoh router, with the action server on its own session."""

from __future__ import annotations

import json
import queue
import signal
from collections.abc import Callable
from typing import TYPE_CHECKING

from shared import keys
from shared.bus import Sample, query_model
from shared.messages import (
    CancelReply,
    NavGoal,
    NavigateAccepted,
    NavigateCommand,
    NavOutcome,
    NavProgress,
    NavResult,
    Point3,
    decode,
    encode,
)
from shared.ros.codes import GoalStatus
from shared.settings import RobotConfig, ZenohSettings
from shared.zenoh_bus import ZenohBus, open_session

if TYPE_CHECKING:
    from conftest import ServiceRunner

    from .conftest import Nav2Factory

ROBOT = "bot1"
WAIT_S = 5.0


def navigate(bus: ZenohBus, request_id: str) -> NavigateAccepted:
    command = NavigateCommand(request_id=request_id, goal=NavGoal(position=Point3(x=1.0, y=2.0)))
    return query_model(
        bus,
        keys.navigate(ROBOT),
        NavigateAccepted,
        encode(command),
        timeout=WAIT_S,
        service="navigator",
    )


def test_navigator_process_over_a_real_router(
    router: str, zenoh_bus: ZenohBus, zenoh_service: ServiceRunner, fake_nav2: Nav2Factory
) -> None:
    client = zenoh_bus
    with open_session(ZenohSettings(connect=[router])) as robot_session:
        robot_bus = ZenohBus(robot_session)
        nav2 = fake_nav2(robot_bus, RobotConfig(name=ROBOT))
        outputs: queue.Queue[NavProgress | NavResult] = queue.Queue()

        def collect(model: type[NavProgress] | type[NavResult]) -> Callable[[Sample], None]:
            return lambda sample: outputs.put(decode(model, sample.payload))

        handles = [
            client.subscribe(keys.nav_progress(ROBOT, keys.ANY), collect(NavProgress)),
            client.subscribe(keys.nav_result(ROBOT, keys.ANY), collect(NavResult)),
        ]
        env = {"LANGNAV_NAVIGATOR_ROBOTS": json.dumps([{"name": ROBOT}])}
        try:
            with zenoh_service("navigator", env) as proc:
                assert navigate(client, "r1").accepted
                goal_id = nav2.wait_goal(0)
                nav2.feedback(goal_id, 1.5)
                progress = outputs.get(timeout=WAIT_S)
                assert isinstance(progress, NavProgress) and progress.distance_remaining == 1.5
                nav2.finish(goal_id, GoalStatus.SUCCEEDED)
                result = outputs.get(timeout=WAIT_S)
                assert isinstance(result, NavResult)
                assert (result.request_id, result.outcome) == ("r1", NavOutcome.SUCCEEDED)

                # The cancel queryable is a wildcard: one request's key reaches it.
                assert navigate(client, "r2").accepted
                second = nav2.wait_goal(1)
                reply = query_model(
                    client,
                    keys.nav_cancel(ROBOT, "r2"),
                    CancelReply,
                    timeout=WAIT_S,
                    service="navigator",
                )
                assert reply.accepted and nav2.cancels == [second]
                result = outputs.get(timeout=WAIT_S)
                assert isinstance(result, NavResult)
                assert (result.request_id, result.outcome) == ("r2", NavOutcome.CANCELED)

                proc.send_signal(signal.SIGINT)
                assert proc.wait(timeout=10) == 0
        finally:
            for handle in handles:
                handle.close()
            robot_bus.close()
