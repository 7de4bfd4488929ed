"""zenoh-bridge-ros2dds between langnav and a ROS 2 robot on plain DDS (no ROS installed).

Needs our bridge build: ``make test`` builds it when missing (``make bridge``) and passes it as
LANGNAV_BRIDGE; a bare ``pytest`` without it skips these tests. The robot side is made of ROS 2
nodes on DDS as rmw_cyclonedds_cpp makes them (``sim_robot.adapters.dds``: ``rt/`` topics,
``rq/``/``rr/`` services with the 16-byte request header, ``pkg::msg::dds_::Type_`` names, XCDR1,
the ``ros_discovery_info`` publication the bridge routes by): a bare node publishing two topics,
and the simulator in ``dds`` mode, whose NavigateToPose server the real navigator service drives
through the bridge. Every payload is real ROS 2 CDR.

The bridge runs with deploy/bridge/bridge.json5 (namespace ``/bot1``, a client of a Python
router) on a DDS domain of its own over loopback.
"""

from __future__ import annotations

import json
import math
import random
import signal
from collections.abc import Iterator
from pathlib import Path

import pytest

from shared import keys
from shared.bus import Sample, fetch_latched
from shared.messages import (
    NavGoal,
    NavigateAccepted,
    NavigateCommand,
    NavOutcome,
    NavResult,
    Point3,
    decode,
    encode,
)
from shared.ros.codec import TF_MESSAGE, RosCodec
from shared.settings import ZenohSettings
from shared.zenoh_bus import ZenohBus, open_session
from sim_robot.adapters.dds import LOOPBACK_CONFIG, RosNode
from sim_robot.adapters.simulator import Simulator
from sim_robot.config import SimSettings
from sim_robot.core.world import load_world
from tooling.procs import service_process, token_up, wait_until

BRIDGE_CONFIG = Path(__file__).resolve().parents[2] / "deploy" / "bridge" / "bridge.json5"
NAMESPACE = "bot1"
BRIDGE_PLUGINS = "@/*/@ros2_lv"
"""Liveliness token of each running zenoh-plugin-ros2dds."""
BRIDGE_ACTION_SERVERS = "@/*/@ros2_lv/AS/**"
"""Liveliness tokens of the action servers a bridge routes."""


# ------------------------------------------------------------------------------------ fixtures


@pytest.fixture(scope="module")
def loopback(bridge_binary: str) -> Iterator[None]:
    """DDS discovery over loopback only, for our nodes and the bridge (skip without a bridge)."""
    with pytest.MonkeyPatch.context() as patch:
        patch.setenv("CYCLONEDDS_URI", LOOPBACK_CONFIG)
        yield


@pytest.fixture(scope="module")
def domain() -> int:
    """A DDS domain of this test alone."""
    return random.randrange(100, 200)


@pytest.fixture(scope="module")
def robot(loopback: None, domain: int) -> Iterator[RosNode]:
    """A bare ROS 2 node on the robot's DDS domain."""
    node = RosNode(domain, "robot_standin")
    yield node
    node.close()


@pytest.fixture(scope="module")
def bridge(
    router: str, domain: int, loopback: None, bus: ZenohBus, bridge_binary: str
) -> Iterator[None]:
    """Run our zenoh-bridge-ros2dds with the compose config, as a client of ``router``."""
    command = [
        bridge_binary,
        "-c", str(BRIDGE_CONFIG),
        "--namespace", f"/{NAMESPACE}",
        "--domain", str(domain),
        "--connect", router,
        "--cfg", "plugins/ros2dds/ros_localhost_only:true",
    ]  # fmt: skip
    with service_process(
        command,
        env={"ROS_DISTRO": "jazzy", "RUST_LOG": "warn"},
        ready=lambda: bool(bus.alive(BRIDGE_PLUGINS, timeout=0.5)),
        what="the bridge's ros2dds plugin",
        stop_signal=signal.SIGINT,
    ):
        yield


@pytest.fixture(scope="module")
def bus(router: str) -> Iterator[ZenohBus]:
    """A langnav-side Zenoh session."""
    with open_session(ZenohSettings(connect=[router])) as session:
        bus = ZenohBus(session)
        yield bus
        bus.close()


# --------------------------------------------------------------------------------------- tests


def test_allowed_topics_cross_with_the_namespace_and_others_do_not(
    robot: RosNode, bridge: None, bus: ZenohBus
) -> None:
    codec = RosCodec()
    message = codec.build(
        TF_MESSAGE,
        {
            "transforms": [
                {
                    "header": {"stamp": {"sec": 7, "nanosec": 9}, "frame_id": "base_link"},
                    "child_frame_id": "camera_link",
                    "transform": {"translation": {"x": 0.07, "z": 0.2}, "rotation": {"w": 1.0}},
                }
            ]
        },
    )
    got: list[Sample] = []
    denied: list[Sample] = []
    sub = bus.subscribe(keys.ros_key(NAMESPACE, "/tf_static"), got.append)
    sub_denied = bus.subscribe(keys.ros_key(NAMESPACE, "/cmd_vel"), denied.append)
    try:
        # Published once, before the bridge knows the writer, as robot_state_publisher does:
        # the bridge gets it from the writer's DDS history and forwards it to the subscribers
        # already there (compose starts the bridge after langnav for this).
        robot.publisher("/tf_static", TF_MESSAGE, latched=True)(codec.encode(message))
        # Any type: the allow list stops it.
        robot.publisher("/cmd_vel", TF_MESSAGE)(codec.encode(message))
        wait_until(lambda: bool(got), timeout=30, what="/tf_static through the bridge")
        # Byte for byte the ROS 2 CDR langnav's codec writes for the same message.
        assert got[0].payload == codec.encode(message)
        # Latched: the bridge keeps the last samples of a TRANSIENT_LOCAL topic in the cache of
        # a zenoh-ext AdvancedPublisher. It answers queries on `<key>/@adv/pub/**` only, with
        # samples on `<key>` (so the query must accept replies on any key), as zenoh-ext's
        # AdvancedSubscriber asks; a plain query on the topic's own key gets nothing.
        # fetch_latched (the coordinator's and grounding's start-up fetch) finds it there.
        key = keys.ros_key(NAMESPACE, "/tf_static")
        assert not [r for r in bus.query(key, timeout=2) if r.ok]
        cached = fetch_latched(bus, key, timeout=5)
        assert [(r.key, r.payload) for r in cached][-1:] == [(key, codec.encode(message))]
        assert not denied
    finally:
        sub.close()
        sub_denied.close()


def test_the_navigator_drives_the_simulated_nav2_through_the_bridge(
    router: str, domain: int, bridge: None, bus: ZenohBus
) -> None:
    # The simulator in dds mode: its NavigateToPose server is on DDS only, so the navigator's
    # goal, result and feedback all go through the bridge.
    settings = SimSettings(
        ros_transport="dds",
        dds_domain=domain,
        speed=5.0,
        vlm_enabled=False,
        zenoh=ZenohSettings(connect=[router]),
    )
    sim = Simulator(bus, load_world(settings.world), settings)
    sim.start()
    results: list[NavResult] = []
    sub = bus.subscribe(
        keys.nav_result("bot1", "bridged-1"),
        lambda s: results.append(decode(NavResult, s.payload)),
    )
    robots = json.dumps([{"name": "bot1", "namespace": NAMESPACE}])
    try:
        with service_process(
            "navigator",
            router=router,
            env={"LANGNAV_NAVIGATOR_ROBOTS": robots},
            ready=token_up(bus, "navigator"),
            what="the navigator",
            stop_signal=signal.SIGINT,
        ):
            # Once the bridge has seen the whole action server (3 services, 2 topics) it routes it
            # and announces the route with a liveliness token (`/` written as `§` in its chunk).
            wait_until(
                lambda: any(
                    f"{NAMESPACE}§navigate_to_pose" in k
                    for k in bus.alive(BRIDGE_ACTION_SERVERS, timeout=0.5)
                ),
                timeout=30,
                what="the bridge's route to the NavigateToPose server",
            )
            command = NavigateCommand(
                request_id="bridged-1", goal=NavGoal(position=Point3(x=1.0, y=2.0))
            )
            [reply] = bus.query(keys.navigate("bot1"), encode(command), timeout=20)
            assert reply.ok, reply.payload
            assert decode(NavigateAccepted, reply.payload).accepted
            wait_until(lambda: bool(results), timeout=30, what="the navigation result")
            assert results[0].outcome == NavOutcome.SUCCEEDED, results[0]
            pose = sim.nodes[0].nav.pose
            assert math.hypot(pose.x - 1.0, pose.y - 2.0) <= settings.nav.xy_tolerance + 0.05
    finally:
        sub.close()
        sim.close()
