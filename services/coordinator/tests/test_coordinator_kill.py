"""``python -m coordinator`` killed with SIGKILL mid-request and started again on its journal.

Through a real router, the robot and the other services being the in-test doubles of
``conftest.py``: what the killed process committed is all the new one has.
"""

from __future__ import annotations

import json
import signal
import subprocess
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING

from shared import keys
from shared.bus import Bus, query_model
from shared.messages import ErrorCode, NavOutcome, RequestRecord, RequestStage
from shared.settings import ZenohSettings
from shared.zenoh_bus import ZenohBus, open_session
from tooling.procs import service_process, token_up, wait_until

if TYPE_CHECKING:
    from .conftest import World, WorldFactory

S = RequestStage
ROBOT = "bot1"


def record(bus: Bus, request_id: str) -> RequestRecord:
    return query_model(
        bus, keys.request(ROBOT, request_id), RequestRecord, timeout=5.0, service="coordinator"
    )


@contextmanager
def coordinator(bus: Bus, env: dict[str, str], world: World) -> Iterator[subprocess.Popen[bytes]]:
    """Run ``python -m coordinator`` until it serves and sees frames; kill it at the end."""
    with service_process(
        "coordinator",
        env=env,
        ready=token_up(bus, "coordinator", "ktest"),
        what="the coordinator's liveliness token",
        timeout=15,
        stop_signal=signal.SIGKILL,
    ) as proc:
        world.wait_frames_seen(timeout=30)
        yield proc


def test_a_killed_coordinator_comes_back_to_its_requests(
    router: str, make_world: WorldFactory, tmp_path: Path
) -> None:
    env = {
        "LANGNAV_COORDINATOR_JOURNAL_PATH": str(tmp_path / "journal.sqlite3"),
        "LANGNAV_ZENOH_CONNECT": json.dumps([router]),
        "LANGNAV_COORDINATOR_INSTANCE": "ktest",
        "LANGNAV_COORDINATOR_ROBOTS": json.dumps([{"name": ROBOT}]),
        "LANGNAV_COORDINATOR_PROGRESS_INTERVAL_S": "0",
    }
    with open_session(ZenohSettings(connect=[router])) as session:
        bus = ZenohBus(session)
        world = make_world(bus)
        try:
            with coordinator(bus, env, world) as first:
                world.ready()
                assert world.submit("I need to send a letter", "driving").accepted
                world.navigator.wait_command(0)
                world.events.wait_stage("driving", S.NAVIGATING)
                wait_until(
                    lambda: record(bus, "driving").goal_id is not None,
                    timeout=5,
                    what="the robot's goal id in the record",
                )
                # An estimate-only request, held at the vlm when the coordinator dies.
                world.vlm.hold = threading.Event()
                world.vlm.called.clear()
                assert world.submit("Where is the mailbox?", "asking", navigate=False).accepted
                assert world.vlm.called.wait(5.0)
                world.events.wait_stage("asking", S.LOCATING)
                first.send_signal(signal.SIGKILL)
                assert first.wait(timeout=10) == -signal.SIGKILL
            world.vlm.hold.set()  # its answer goes to nobody now
            world.vlm.hold = None
            goal_id = world.navigator.goal_ids["driving"]

            with coordinator(bus, env, world) as second:
                # The navigation still running on the robot is followed, through the navigator.
                adopt = world.navigator.wait_command(1)
                assert (adopt.request_id, adopt.adopt_goal_id) == ("driving", goal_id)
                world.navigator.finish("driving", NavOutcome.SUCCEEDED)
                driving = world.events.wait_terminal("driving")
                world.assert_well_formed(driving)
                assert driving[-1].stage is S.SUCCEEDED
                assert record(bus, "driving").events == driving

                # The request the robot had no goal for is ended, and says why.
                asking = world.events.wait_terminal("asking")
                world.assert_well_formed(asking)
                assert asking[-1].error is not None
                assert asking[-1].error.code is ErrorCode.INTERRUPTED
                assert "restarted before the robot had a goal" in asking[-1].message
                assert record(bus, "asking").events == asking

                listed = bus.query(keys.request(ROBOT, keys.ANY), timeout=5.0)
                ids = sorted(
                    RequestRecord.model_validate_json(r.payload).request_id for r in listed
                )
                assert ids == ["asking", "driving"]
                second.send_signal(signal.SIGINT)
                assert second.wait(timeout=15) == 0
        finally:
            world.close()
            bus.close()
