"""``python -m coordinator`` on a real Zenoh router, the robot and other services on one session."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys

import pytest

from shared import keys
from shared.bus import query_model
from shared.messages import NavOutcome, RequestRecord, RequestStage, RobotStatus
from shared.settings import ZenohSettings
from shared.zenoh_bus import ZenohBus, open_session
from tooling.procs import wait_until

ROBOT = "bot1"


def test_coordinator_process_over_a_real_router(router: str, make_world, tmp_path) -> None:
    env = {
        **os.environ,
        "LANGNAV_COORDINATOR_JOURNAL_PATH": str(tmp_path / "process-journal.sqlite3"),
        "LANGNAV_ZENOH_CONNECT": json.dumps([router]),
        "LANGNAV_COORDINATOR_INSTANCE": "itest",
        "LANGNAV_COORDINATOR_ROBOTS": json.dumps([{"name": ROBOT}]),
        "LANGNAV_COORDINATOR_PROGRESS_INTERVAL_S": "0",
    }
    with open_session(ZenohSettings(connect=[router])) as session:
        bus = ZenohBus(session)
        world = make_world(bus)
        proc = subprocess.Popen([sys.executable, "-m", "coordinator"], env=env)
        try:
            wait_until(
                lambda: (
                    bus.alive(keys.alive("coordinator"), timeout=1.0)
                    == [keys.alive("coordinator", "itest")]
                ),
                timeout=10,
                what="the coordinator's liveliness token",
            )

            def frames_ok() -> bool:
                world.ready()
                status = query_model(
                    bus, keys.robot_status(ROBOT), RobotStatus, timeout=5.0, service="coordinator"
                )
                return status.frames_ok

            wait_until(frames_ok, timeout=10, what="the coordinator to see camera frames")

            world.ready()
            assert world.submit("I need to send a letter", "r1").accepted
            command = world.navigator.wait_command(0)
            assert (command.goal.position.x, command.goal.position.y) == pytest.approx((3.0, 3.1))
            world.navigator.progress("r1", 1.0)
            # Progress and result ride different keys: let the progress land before the end.
            world.events.wait("r1", lambda e: e.progress is not None, "a progress event")
            world.navigator.finish("r1", NavOutcome.SUCCEEDED)
            events = world.events.wait_terminal("r1")
            world.assert_well_formed(events)
            assert events[-1].stage is RequestStage.SUCCEEDED

            world.ready()
            assert world.submit("Reach the mailbox", "r2").accepted
            world.navigator.wait_command(1)
            assert world.cancel("r2").accepted
            canceled = world.events.wait_terminal("r2")
            world.assert_well_formed(canceled)
            assert canceled[-1].stage is RequestStage.CANCELED

            listed = bus.query(keys.request(ROBOT, keys.ANY), timeout=5.0)
            ids = sorted(RequestRecord.model_validate_json(r.payload).request_id for r in listed)
            assert ids == ["r1", "r2"]

            proc.send_signal(signal.SIGINT)
            assert proc.wait(timeout=15) == 0
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait(timeout=10)
            world.close()
            bus.close()
