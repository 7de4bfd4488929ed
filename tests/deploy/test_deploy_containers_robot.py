"""Profile ``robot-sim`` as containers: the robot profile's bridge in front of the simulator on DDS.

The simulator runs in ``dds`` mode in a container of its own in the host's network, standing in
for the robot's computer on a DDS domain of this test: its robot is a ROS 2 node on CycloneDDS.
The bridge container of profile ``robot`` (our zenoh-bridge-ros2dds build, or upstream's image)
finds that node by DDS discovery and routes camera, TF, map and NavigateToPose to the
containerized router: the only way between the robot and langnav (the simulator's own keys,
its token and true pose, go to the router directly). The stack is a Compose project of this
module's own (conftest.py). The checks, through the containerized gateway: the bridge routes
every interface langnav needs; a request ends ``succeeded`` with the robot at the mailbox; a
request canceled while the robot drives ends ``canceled``, and the robot, as the simulator
itself has it, then stands still.
"""

from __future__ import annotations

import json
import math
import random
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import AbstractContextManager
from pathlib import Path
from typing import TYPE_CHECKING

import pytest

from shared import keys
from shared.bus import Sample, query_model
from shared.messages import (
    Pose2D,
    RequestStage,
    RobotStatus,
    SimRobotState,
    SimSetPose,
    decode,
    encode,
)
from shared.settings import RobotConfig
from shared.zenoh_bus import ZenohBus, open_session
from sim_robot.core.world import Pose, load_world
from tooling import access
from tooling.procs import free_port, wait_until

if TYPE_CHECKING:
    from .conftest import ComposeProject

pytestmark = [pytest.mark.e2e, pytest.mark.timeout(240)]

ROBOT = "bot1"
PROMPT = "I need to send a letter. Can you give me a way to send it?"
START = Pose2D(x=-1.93, y=1.95, yaw=0.0)  # the paper's Exp. 2 start for the mailbox
CONFIG = RobotConfig(name=ROBOT)
TOPICS = keys.robot_keys(CONFIG)
ROUTES = {
    *(f"MP/{key}" for key in (*TOPICS.images, TOPICS.camera_info, TOPICS.tf, TOPICS.tf_static)),
    f"MP/{TOPICS.map}",
    f"AS/{keys.ros_key(CONFIG.bridge_namespace, CONFIG.topics.navigate_to_pose)}",
}
"""What the bridge must route from DDS to Zenoh: every topic langnav reads, and the action."""
MOVING_M = 0.3
"""How far the robot is on its way when the cancel is sent."""
STILL_S = 1.0
"""How long a stopped robot is watched (wall time: 4 simulated seconds at speed 4)."""
STILL_M = 0.01


@pytest.fixture(scope="module")
def project(
    compose_stack: Callable[..., AbstractContextManager[ComposeProject]],
    tmp_path_factory: pytest.TempPathFactory,
) -> Iterator[ComposeProject]:
    tmp: Path = tmp_path_factory.mktemp("robot-sim")
    vlm_port = free_port()
    settings = {
        # A domain no other test uses (test_e2e_bridge_dds.py: 100-199), so no other DDS
        # participant on this host meets the robot's.
        "ROS_DOMAIN_ID": str(random.randrange(200, 233)),
        "LANGNAV_EDGE_SIM_VLM_PORT": str(vlm_port),
        # The simulator is in the host's network: vlm reaches its VLM server through the host.
        "LANGNAV_VLM_BASE_URL": f"http://host.docker.internal:{vlm_port}/v1",
        "LANGNAV_SIM_START_POSES": json.dumps({ROBOT: START.model_dump(include={"x", "y", "yaw"})}),
        # The drive is real, just faster.
        "LANGNAV_SIM_SPEED": "4.0",
    }
    bases = ("python", "zenoh", "bridge")
    with compose_stack(tmp, "robot-sim", settings, bases=bases) as project:
        yield project


class Truth:
    """The robot as the simulator has it (its state, over Zenoh) and the bridge's routes."""

    def __init__(self, project: ComposeProject) -> None:
        # The tools' identity: the simulator's keys and the bridges' route tokens.
        self._session = open_session(project.session_settings(access.TOOLS))
        self.bus = ZenohBus(self._session)
        self._cond = threading.Condition()
        self._last: tuple[float, SimRobotState] | None = None
        self._handle = self.bus.subscribe(keys.sim_robot_state(ROBOT), self._on_state)

    def _on_state(self, sample: Sample) -> None:
        state = decode(SimRobotState, sample.payload)
        with self._cond:
            self._last = (time.monotonic(), state)
            self._cond.notify_all()

    def state(self, match: Callable[[SimRobotState], bool] = lambda s: True) -> SimRobotState:
        """Return the first fresh state (received within 1 s) that ``match`` accepts."""
        deadline = time.monotonic() + 20
        with self._cond:
            while True:
                if self._last is not None and time.monotonic() - self._last[0] < 1.0:
                    if match(self._last[1]):
                        return self._last[1]
                left = deadline - time.monotonic()
                if left <= 0:
                    raise AssertionError(f"no such simulator state within 20 s: {self._last}")
                self._cond.wait(min(left, 0.2))

    def routes(self) -> set[str]:
        """Return the bridge's routes as ``<kind>/<key>``, from its liveliness tokens
        ``@/<zid>/@ros2_lv/<kind>/<key, / written §>/<type>``."""
        tokens = self.bus.alive(access.BRIDGE_ROUTES, timeout=2.0)
        parts = [t.split("/") for t in tokens]
        return {f"{p[3]}/{p[4].replace('§', '/')}" for p in parts if len(p) >= 5}

    def place(self, pose: Pose2D) -> SimRobotState:
        """Put the robot at ``pose``; return the simulator's first state there."""
        payload = encode(SimSetPose(pose=pose))
        query_model(
            self.bus, keys.sim_pose(ROBOT), Pose2D, payload, timeout=10.0, service="sim_robot"
        )
        return self.state(lambda s: distance(s.pose, pose) < 1e-6)

    def close(self) -> None:
        self._handle.close()
        self.bus.close()
        self._session.close()  # type: ignore[no-untyped-call]  # zenoh's stub lacks the type


@pytest.fixture(scope="module")
def truth(project: ComposeProject) -> Iterator[Truth]:
    watcher = Truth(project)
    yield watcher
    watcher.close()


def distance(a: Pose2D, b: Pose2D | Pose) -> float:
    return math.hypot(a.x - b.x, a.y - b.y)


def robot_status(project: ComposeProject) -> RobotStatus:
    """Return what the coordinator knows of the robot now (through the gateway)."""
    with project.http() as client:
        got = client.get("/api/v1/robots")
    assert got.status_code == 200, got.text
    [status] = [RobotStatus.model_validate(r) for r in got.json() if r["robot"] == ROBOT]
    return status


def test_the_bridge_carries_the_robot_and_a_request_succeeds(
    project: ComposeProject, truth: Truth
) -> None:
    wait_until(lambda: ROUTES <= truth.routes(), timeout=15, what="the bridge's routes")
    record = project.request_ends(PROMPT, timeout=60)
    assert record.stage is RequestStage.SUCCEEDED, record
    assert record.reply and "mailbox" in record.reply.lower(), record.reply
    # Nav2's feedback crossed the bridge too: progress while driving.
    assert any(e.progress is not None for e in record.events), record.events
    [mailbox] = [o for o in load_world("exp2_person_mailbox").objects if o.label == "mailbox"]
    # δ = 0.3 m short of its near face (0.225 m from its centre), within Nav2's tolerance.
    at = truth.state().pose
    assert distance(at, mailbox.pose) < 0.9, at


def test_a_cancel_through_the_bridge_stops_the_robot(project: ComposeProject, truth: Truth) -> None:
    placed = truth.place(START)
    # A frame of the view from the start, not one from before the move.
    wait_until(
        lambda: (
            (s := robot_status(project)).frames_ok and (s.last_frame_stamp or 0.0) > placed.stamp
        ),
        timeout=20,
        what="a camera frame from the start pose",
    )
    request_id = project.submit(PROMPT)
    driving = project.until(
        request_id,
        lambda r: r.stage is RequestStage.NAVIGATING or r.stage.terminal,
        timeout=30,
        what="navigation",
    )
    assert driving.stage is RequestStage.NAVIGATING, driving
    truth.state(lambda s: distance(s.pose, START) >= MOVING_M)
    with project.http() as client:
        sent = client.post(f"/api/v1/robots/{ROBOT}/requests/{request_id}/cancel", json={})
    assert sent.status_code == 200 and sent.json()["accepted"], sent.text
    # Canceled is Nav2's word (through the bridge) that the goal ended: the robot stands.
    ended = project.until(request_id, lambda r: r.stage.terminal, timeout=30, what="the end")
    assert ended.stage is RequestStage.CANCELED, ended
    stopped = truth.state().pose
    time.sleep(STILL_S)
    still = truth.state().pose
    assert distance(stopped, still) < STILL_M, (stopped, still)
    assert abs(math.remainder(stopped.yaw - still.yaw, math.tau)) < STILL_M, (stopped, still)
    assert distance(still, START) >= MOVING_M, still
