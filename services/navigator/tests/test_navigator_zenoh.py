"""``python -m navigator`` on a real Zenoh router, with the action server on its own session."""

from __future__ import annotations

import json
import os
import queue
import signal
import subprocess
import sys

from shared import keys
from shared.bus import query_model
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
from tooling.procs import wait_until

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


def test_navigator_process_over_a_real_router(router: str, fake_nav2) -> None:
    env = {
        **os.environ,
        "LANGNAV_ZENOH_CONNECT": json.dumps([router]),
        "LANGNAV_NAVIGATOR_INSTANCE": "itest",
        "LANGNAV_NAVIGATOR_ROBOTS": json.dumps([{"name": ROBOT}]),
    }
    settings = ZenohSettings(connect=[router])
    with open_session(settings) as robot_session, open_session(settings) as client_session:
        robot_bus, client = ZenohBus(robot_session), ZenohBus(client_session)
        nav2 = fake_nav2(robot_bus, RobotConfig(name=ROBOT))
        outputs: queue.Queue[NavProgress | NavResult] = queue.Queue()

        def collect(model: type[NavProgress] | type[NavResult]):
            return lambda sample: outputs.put(decode(model, sample.payload))

        handles = [
            client.subscribe(keys.nav_progress(ROBOT, keys.ANY), collect(NavProgress)),
            client.subscribe(keys.nav_result(ROBOT, keys.ANY), collect(NavResult)),
        ]
        proc = subprocess.Popen([sys.executable, "-m", "navigator"], env=env)
        try:
            wait_until(
                lambda: (
                    client.alive(keys.alive("navigator"), timeout=1.0)
                    == [keys.alive("navigator", "itest")]
                ),
                timeout=10,
                what="the navigator's liveliness token",
            )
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
            if proc.poll() is None:
                proc.kill()
                proc.wait(timeout=10)
            for handle in handles:
                handle.close()
            client.close()
            robot_bus.close()
