"""A user request end to end over ROS 2 DDS and zenoh-bridge-ros2dds, on the simulator.

Like test_bridge_ros2dds.py, needs our bridge build (LANGNAV_BRIDGE; ``make test`` builds it).
The whole system runs as in tests/e2e (``tooling.stack``: router, simulator, vlm, grounding,
navigator, coordinator, gateway), except that the simulator is in ``dds`` mode: its robot is a
ROS 2 node on a DDS domain of this test (loopback discovery only), and the bridge, run as on a
robot (deploy/bridge/bridge.json5, ``--namespace /bot1``), is the only way between that node and
Zenoh. So the camera frames, camera_info, TF, the map and every NavigateToPose call and
publication of the request below cross DDS and the bridge; only the simulator's own keys (its
liveliness, pose, the VLM server) do not.

Then beyond one box (issue 15): the same request with two zenohd routers meshed as a site is
(docs/deploy.md, "A site with many robots"). The edge box's zenohd serves the gateway,
coordinator, grounding and navigator; a second zenohd, standing in for the robot's own router,
serves the bridge, the simulator and the vlm (beside its VLM server, as on a GPU host) and logs
in to the edge's. Each runs the deny-by-default access control ``tooling.access`` writes for its
side, so every frame, goal and locate of the request crosses the routers' link and both ACLs.
"""

from __future__ import annotations

import json
import math
import random
import time
from pathlib import Path

import httpx
import pytest

from shared.messages import RequestEvent, RequestRecord, RequestStage
from shared.zenoh_bus import ZenohBus, open_session
from sim_robot.adapters.dds import LOOPBACK_CONFIG
from sim_robot.core.world import load_world
from tooling import access
from tooling.procs import free_port, wait_until
from tooling.stack import Stack
from tooling.wiring import MeshedRouterConfig, StackConfig

pytestmark = [pytest.mark.e2e, pytest.mark.timeout(120)]

BRIDGE_CONFIG = Path(__file__).resolve().parents[2] / "deploy" / "bridge" / "bridge.json5"
PROMPT = "I need to send a letter. Can you give me a way to send it?"
START = {"x": -1.93, "y": 1.95, "yaw": 0.0}  # the paper's Exp. 2 start for the mailbox
ROUTES = {
    "MP/bot1§camera§color§image_raw",
    "MP/bot1§camera§aligned_depth_to_color§image_raw",
    "MP/bot1§camera§color§camera_info",
    "MP/bot1§tf",
    "MP/bot1§tf_static",
    "MP/bot1§map",
    "AS/bot1§navigate_to_pose",
    "AS/bot1§spin",
}
"""What the bridge must route from DDS to Zenoh (its liveliness tokens, `/` written `§`)."""


def _routes(bus: ZenohBus) -> set[str]:
    """Return the bridge's routes as ``<kind>/<key>`` (from ``@/<zid>/@ros2_lv/<kind>/<key>/…``)."""
    tokens = bus.alive("@/*/@ros2_lv/**", timeout=2.0)
    return {"/".join(t.split("/")[3:5]) for t in tokens if t.count("/") >= 4}


def _request_over_http(base_url: str, text: str, timeout: float) -> list[RequestEvent]:
    with httpx.Client(base_url=base_url, timeout=10) as client:
        sent = client.post("/api/v1/robots/bot1/requests", json={"text": text})
        assert sent.status_code == 202, sent.text
        url = f"/api/v1/robots/bot1/requests/{sent.json()['request_id']}"
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            record = RequestRecord.model_validate(client.get(url).json())
            if record.stage.terminal:
                return record.events
            time.sleep(0.5)
    raise AssertionError(f"request did not end within {timeout} s: {record}")


@pytest.mark.parametrize("meshed", [False, True], ids=["one-router", "two-zenohd-routers"])
def test_a_chat_request_runs_over_dds_and_the_bridge(
    tmp_path: Path, bridge_binary: str, request: pytest.FixtureRequest, meshed: bool
) -> None:
    bridge = bridge_binary
    domain = random.randrange(100, 200)
    router_port = free_port()
    router = f"tcp/127.0.0.1:{router_port}"
    # The bridge joins the router's access control as bot1's bridge: its password is made
    # before the stack starts (the stack keeps the passwords it finds in its folder).
    secrets = tmp_path / "zenoh"
    identity = access.bridge_identity("bot1")
    access.write_credentials(secrets, [identity])
    password = access.password_file(secrets, identity).read_text().strip()
    router_command: list[str] | None = None  # None: the Python router
    meshed_routers: list[MeshedRouterConfig] = []
    if meshed:
        zenohd = request.getfixturevalue("zenohd_binary")
        robot_router = MeshedRouterConfig(
            name="robot",
            port=free_port(),
            identities=(identity, access.SIMULATOR, access.VLM),
            command=[zenohd, "-c", str(access.meshed_file(secrets, "robot"))],
        )
        router = robot_router.endpoint  # where the bridge connects
        router_command = [zenohd, "-c", str(secrets / access.ROUTER_CONFIG)]
        meshed_routers = [robot_router]
    stack = Stack(
        StackConfig(
            router_port=router_port,
            gateway_port=free_port(),
            vlm_server_port=free_port(),
            log_dir=tmp_path,
            secrets_dir=secrets,
            env={
                # For the simulator's DDS participant and the bridge alike.
                "CYCLONEDDS_URI": LOOPBACK_CONFIG,
                "ROS_DISTRO": "jazzy",
                "RUST_LOG": "warn",
                "LANGNAV_SIM_ROS_TRANSPORT": "dds",
                "LANGNAV_SIM_DDS_DOMAIN": str(domain),
                "LANGNAV_SIM_START_POSES": json.dumps({"bot1": START}),
                "LANGNAV_SIM_SPEED": "4",
            },
            extra_processes={
                "bridge": [
                    bridge,
                    "-c",
                    str(BRIDGE_CONFIG),
                    "--namespace",
                    "/bot1",
                    "--domain",
                    str(domain),
                    "--connect",
                    router,
                    "--cfg",
                    "plugins/ros2dds/ros_localhost_only:true",
                    "--cfg",
                    f"transport/auth/usrpwd/user:{json.dumps(identity)}",
                    "--cfg",
                    f"transport/auth/usrpwd/password:{json.dumps(password)}",
                ]  # fmt: skip
            },
            router_command=router_command,
            meshed=meshed_routers,
        )
    )
    try:
        # Returns once the coordinator has RGB-D frames of bot1: they came through the bridge.
        stack.start(timeout=45)
    except Exception:
        print(stack.log_tails())  # noqa: T201 - test diagnostics
        raise
    try:
        with open_session(stack.session_settings(access.TOOLS)) as session:
            bus = ZenohBus(session)
            try:
                wait_until(lambda: ROUTES <= _routes(bus), timeout=10, what="the bridge's routes")
            finally:
                bus.close()
        events = _request_over_http(stack.config.gateway_url, PROMPT, timeout=45)
        assert [e.stage for e in events if e.stage.terminal] == [RequestStage.SUCCEEDED], events
        stages = {e.stage for e in events}
        for stage in ("capturing", "locating", "grounding", "navigating"):
            assert RequestStage(stage) in stages
        replies = [e.reply for e in events if e.reply]
        assert replies and "mailbox" in replies[0].lower()
        # Feedback crossed the bridge too: progress while driving.
        assert any(e.progress is not None for e in events)
        result = events[-1].result
        assert result is not None and result.final_pose is not None
        [mailbox] = [o for o in load_world("exp2_person_mailbox").objects if o.label == "mailbox"]
        # δ = 0.3 m short of its near face (0.225 m from its centre), within Nav2's tolerance.
        gap = math.hypot(result.final_pose.x - mailbox.pose.x, result.final_pose.y - mailbox.pose.y)
        assert gap < 0.9, (result.final_pose, gap)
    finally:
        stack.stop()
