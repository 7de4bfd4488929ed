"""``python -m coordinator`` on a real Zenoh router, the robot and other services on one session."""

from __future__ import annotations

import json
import signal
from pathlib import Path
from typing import TYPE_CHECKING

import pytest

from shared import keys
from shared.messages import NavOutcome, RequestRecord, RequestStage
from shared.zenoh_bus import ZenohBus

if TYPE_CHECKING:
    from conftest import ServiceRunner

    from .conftest import WorldFactory

ROBOT = "bot1"


def test_coordinator_process_over_a_real_router(
    zenoh_bus: ZenohBus, zenoh_service: ServiceRunner, make_world: WorldFactory, tmp_path: Path
) -> None:
    env = {
        "LANGNAV_COORDINATOR_JOURNAL_PATH": str(tmp_path / "process-journal.sqlite3"),
        "LANGNAV_COORDINATOR_ROBOTS": json.dumps([{"name": ROBOT}]),
        "LANGNAV_COORDINATOR_PROGRESS_INTERVAL_S": "0",
    }
    bus = zenoh_bus
    world = make_world(bus)
    with zenoh_service("coordinator", env) as proc:
        world.wait_frames_seen(timeout=10)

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
