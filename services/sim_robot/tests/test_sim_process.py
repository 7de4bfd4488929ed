"""The simulator process wiring on the in-memory bus: several robots (one process or several
sharing a bus), start poses, placing a robot, settings."""

from __future__ import annotations

import math
import threading
import uuid
from functools import partial

import pytest
from pydantic import ValidationError

from shared import keys
from shared.bus import Sample
from shared.memory_bus import InMemoryBus
from shared.messages import (
    ErrorCode,
    Pose2D,
    ServiceError,
    SimRobotState,
    SimSetPose,
    decode,
    encode,
)
from shared.ros.codec import IMAGE, NTP_SEND_GOAL_REQUEST, TF_MESSAGE, RosCodec
from shared.ros.codes import GoalStatus
from shared.ros.convert import pose_stamped, transforms_from_tf
from shared.settings import RobotConfig
from sim_robot.adapters.robot_node import RobotNode
from sim_robot.adapters.simulator import Simulator, vlm_settings_for
from sim_robot.config import SimSettings
from sim_robot.core.clock import SimClock
from sim_robot.core.goals import Goal
from sim_robot.core.world import Pose, load_world
from sim_robot.vlm_server import VlmServerSettings

codec = RosCodec()


def test_two_robots_publish_on_their_own_namespaces_from_their_start_poses() -> None:
    settings = SimSettings(
        robots=[RobotConfig(name="bot1"), RobotConfig(name="bot2", namespace="ns2")],
        start_poses={"bot2": Pose(x=-1.93, y=-2.05, yaw=0.5)},
        vlm_enabled=False,
        frame_rate=10.0,
    )
    bus = InMemoryBus()
    sim = Simulator(bus, load_world(settings.world), settings)
    seen: dict[str, list[bytes]] = {}
    done = threading.Event()

    def on(sample: Sample) -> None:
        seen.setdefault(sample.key, []).append(sample.payload)
        wanted = ("bot1/tf", "ns2/tf", "bot1/camera/color/image_raw", "ns2/camera/color/image_raw")
        if all(k in seen for k in wanted):
            done.set()

    handle = bus.subscribe("**", on)
    sim.start()
    try:
        assert done.wait(5.0), sorted(seen)
        assert sorted(bus.alive("langnav/v1/alive/sim_robot/*", timeout=1.0)) == [
            "langnav/v1/alive/sim_robot/bot1",
            "langnav/v1/alive/sim_robot/bot2",
        ]
    finally:
        sim.close()
        handle.close()
        bus.close()
    assert bus.alive("langnav/v1/alive/sim_robot/*", timeout=1.0) == []
    (_, base2) = transforms_from_tf(codec.decode(seen["ns2/tf"][0], TF_MESSAGE))[1]
    assert (base2.translation.x, base2.translation.y) == (-1.93, -2.05)
    (_, base1) = transforms_from_tf(codec.decode(seen["bot1/tf"][0], TF_MESSAGE))[1]
    assert (base1.translation.x, base1.translation.y) == (0.0, 0.0)
    image = codec.decode(seen["ns2/camera/color/image_raw"][0], IMAGE)
    assert (image.width, image.height) == (640, 480)
    assert [n.history.latest() is not None for n in sim.nodes] == [True, True]


def test_settings_reject_inconsistent_robots() -> None:
    with pytest.raises(ValidationError, match="unknown robots"):
        SimSettings(start_poses={"nobody": Pose()})
    with pytest.raises(ValidationError, match="unique"):
        SimSettings(robots=[RobotConfig(name="a"), RobotConfig(name="b", namespace="a")])
    with pytest.raises(ValidationError):
        SimSettings(frame_rate=0)
    world = load_world("exp2_person_mailbox")
    two = [RobotConfig(name="bot1"), RobotConfig(name="bot2")]
    with pytest.raises(ValueError, match="bot1 and bot2 would start overlapping"):
        Simulator(InMemoryBus(), world, SimSettings(robots=two, vlm_enabled=False))
    inside = SimSettings(start_poses={"bot1": Pose(x=5.0, y=-1.0)}, vlm_enabled=False)
    with pytest.raises(ValueError, match="start pose of robot bot1: .* inside the mailbox"):
        Simulator(InMemoryBus(), world, inside)


def _goal(codec: RosCodec, x: float, y: float) -> tuple[bytes, bytes]:
    gid = uuid.uuid4().bytes
    request = codec.build(
        NTP_SEND_GOAL_REQUEST,
        {
            "goal_id": {"uuid": list(gid)},
            "goal": {"pose": pose_stamped(Pose2D(x=x, y=y), {}), "behavior_tree": ""},
        },
    )
    return gid, codec.encode(request)


def _ended(goal: Goal | None) -> bool:
    return goal is not None and goal.status.terminal


def _drive_crossing(bus: InMemoryBus, a: RobotNode, b: RobotNode) -> float:
    """Send a and b across each other's way; return their least distance (both must arrive)."""
    latest: dict[str, Pose2D] = {}
    closest = math.inf
    lock = threading.Lock()

    def on_state(sample: Sample) -> None:
        nonlocal closest
        state = decode(SimRobotState, sample.payload)
        with lock:
            latest[state.robot] = state.pose
            if len(latest) == 2:
                p, q = latest.values()
                closest = min(closest, math.hypot(p.x - q.x, p.y - q.y))

    handle = bus.subscribe(keys.sim_robot_state(), on_state)
    try:
        goals = []
        for node, (x, y) in ((a, (3.5, 2.0)), (b, (3.5, 0.0))):
            gid, payload = _goal(codec, x, y)
            (reply,) = bus.query(node.action.send_goal, payload, timeout=5.0)
            assert reply.ok
            goals.append((node, gid))
        for node, gid in goals:
            goal = node.nav.goal(gid)
            with node._cond:
                assert node._cond.wait_for(partial(_ended, goal), timeout=15.0)
            assert goal.status == GoalStatus.SUCCEEDED, (node.robot.name, goal.error_msg)
    finally:
        handle.close()
    return closest


def test_two_robots_in_one_process_navigate_concurrently_around_each_other() -> None:
    settings = SimSettings(
        robots=[RobotConfig(name="bot1"), RobotConfig(name="bot2", namespace="ns2")],
        start_poses={"bot1": Pose(x=0.0, y=0.0), "bot2": Pose(x=0.0, y=2.0)},
        vlm_enabled=False,
        speed=10.0,
        tf_rate=50.0,
        frame_rate=2.0,
    )
    bus = InMemoryBus()
    sim = Simulator(bus, load_world(settings.world), settings)
    sim.start()
    try:
        # Crossing diagonals of the same length: they would meet half-way.
        closest = _drive_crossing(bus, sim.nodes[0], sim.nodes[1])
        assert [s.robot for s in sim.nodes[0].others()] == ["bot2"]
    finally:
        sim.close()
        bus.close()
    assert closest > 2 * 0.22 - 0.05, closest


def test_robots_of_separate_simulators_see_each_other_through_the_bus() -> None:
    world = load_world("exp2_person_mailbox")
    bus = InMemoryBus()
    clock = SimClock(10.0)
    sims = [
        Simulator(
            bus,
            world,
            SimSettings(
                robots=[RobotConfig(name=name)],
                start_poses={name: Pose(x=0.0, y=y)},
                vlm_enabled=False,
                speed=10.0,
                tf_rate=50.0,
                frame_rate=2.0,
            ),
            clock=clock,
        )
        for name, y in (("bot1", 0.0), ("bot2", 2.0))
    ]
    for sim in sims:
        sim.start()
    try:
        a, b = sims[0].nodes[0], sims[1].nodes[0]
        closest = _drive_crossing(bus, a, b)
        # A goal on the other robot is occupied by it.
        gid, payload = _goal(codec, b.nav.pose.x, b.nav.pose.y)
        bus.query(a.action.send_goal, payload, timeout=5.0)
        with a._cond:
            assert a._cond.wait_for(lambda: a.nav.goal(gid).status.terminal, timeout=5.0)
        assert a.nav.goal(gid).error_code == 206
        assert "the robot bot2" in a.nav.goal(gid).error_msg
    finally:
        for sim in sims:
            sim.close()
        bus.close()
    assert closest > 2 * 0.22 - 0.05, closest


def test_placing_a_robot_over_the_bus() -> None:
    settings = SimSettings(vlm_enabled=False, speed=10.0)
    bus = InMemoryBus()
    sim = Simulator(bus, load_world(settings.world), settings)
    node = sim.nodes[0]
    sim.start()
    try:
        key = keys.sim_pose("bot1")
        (reply,) = bus.query(key, encode(SimSetPose(pose=Pose2D(x=2.0, y=1.0, yaw=0.5))), timeout=5)
        assert reply.ok and decode(Pose2D, reply.payload) == Pose2D(x=2.0, y=1.0, yaw=0.5)
        assert (node.nav.x, node.nav.y) == (2.0, 1.0)
        for payload, words in (
            (encode(SimSetPose(pose=Pose2D(x=5.0, y=-1.0))), "inside the mailbox"),
            (encode(SimSetPose(pose=Pose2D(frame_id="odom", x=1.0, y=1.0))), "must be in 'map'"),
            (b'{"pose": 3}', "not a SimSetPose"),
        ):
            (reply,) = bus.query(key, payload, timeout=5)
            assert not reply.ok
            error = decode(ServiceError, reply.payload).error
            assert error.code == ErrorCode.INVALID_REQUEST and words in error.message
        assert (node.nav.x, node.nav.y) == (2.0, 1.0)
    finally:
        sim.close()
        bus.close()


def test_world_descriptions_only_fill_gaps_in_vlm_settings() -> None:
    world = load_world("exp2_person_mailbox")
    merged = vlm_settings_for(world, VlmServerSettings(descriptions={"person": "a human"}))
    assert merged.descriptions["person"] == "a human"
    assert "mailbox" in merged.descriptions["mailbox"]
