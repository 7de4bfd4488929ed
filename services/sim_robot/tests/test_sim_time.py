"""Simulated time: the clock, and every stamp the simulator publishes at speed 10."""

from __future__ import annotations

import threading
import time
import uuid

import pytest

from shared.bus import Sample
from shared.memory_bus import InMemoryBus
from shared.messages import Pose2D
from shared.ros.codec import (
    CAMERA_INFO,
    GOAL_STATUS_ARRAY,
    IMAGE,
    NTP_FEEDBACK_MESSAGE,
    NTP_SEND_GOAL_REQUEST,
    NTP_SEND_GOAL_RESPONSE,
    OCCUPANCY_GRID,
    TF_MESSAGE,
    RosCodec,
)
from shared.ros.convert import pose_stamped, stamp_to_seconds
from shared.settings import RobotConfig
from sim_robot.adapters.simulator import Simulator
from sim_robot.config import SimSettings
from sim_robot.core.clock import SimClock
from sim_robot.core.world import load_world

codec = RosCodec()
EPOCH = 1_000_000.0


class FakeMonotonic:
    def __init__(self) -> None:
        self.now = 50.0

    def __call__(self) -> float:
        return self.now


def test_clock_runs_speed_times_faster_from_its_epoch() -> None:
    mono = FakeMonotonic()
    clock = SimClock(10.0, monotonic=mono, wall=lambda: 1234.5)
    assert clock.epoch == 1234.5 and clock.now() == 1234.5
    mono.now += 0.5
    assert clock.now() == pytest.approx(1239.5)
    fixed = SimClock(2.0, epoch=EPOCH, monotonic=mono)
    mono.now += 3.0
    assert fixed.now() == pytest.approx(EPOCH + 6.0)
    with pytest.raises(ValueError):
        SimClock(0.0)


def test_every_stamp_is_simulated_time_at_speed_10() -> None:
    settings = SimSettings(speed=10.0, epoch=EPOCH, vlm_enabled=False, frame_rate=10.0)
    bus = InMemoryBus()
    sim = Simulator(bus, load_world(settings.world), settings)
    node = sim.nodes[0]
    got: dict[str, list[tuple[float, bytes]]] = {}
    lock = threading.Condition()

    def on(sample: Sample) -> None:
        with lock:
            got.setdefault(sample.key, []).append((time.monotonic(), sample.payload))
            lock.notify_all()

    handle = bus.subscribe("bot1/**", on)
    sim.start()
    try:
        # A goal 3 m ahead: at 0.26 m/s that is ~11 s simulated, ~1.1 s of wall time.
        gid = uuid.uuid4().bytes
        request = codec.build(
            NTP_SEND_GOAL_REQUEST,
            {
                "goal_id": {"uuid": list(gid)},
                "goal": {"pose": pose_stamped(Pose2D(x=3.0, y=0.0), {}), "behavior_tree": ""},
            },
        )
        (reply,) = bus.query(node.action.send_goal, codec.encode(request), timeout=5.0)
        response = codec.decode(reply.payload, NTP_SEND_GOAL_RESPONSE)
        assert response.accepted
        accepted_at = stamp_to_seconds(response.stamp)
        assert EPOCH < accepted_at < EPOCH + 20.0
        with lock:
            assert lock.wait_for(
                lambda: (
                    len(got.get(node.tf_key, [])) >= 30
                    and len(got.get(node.color_key, [])) >= 5
                    and node.nav.goal(gid).status.terminal
                ),
                timeout=10.0,
            )
        (map_reply,) = bus.query(node.map_key, timeout=5.0)
    finally:
        sim.close()
        handle.close()
        bus.close()

    tf = [(t, codec.decode(p, TF_MESSAGE)) for t, p in got[node.tf_key]]
    stamps = [stamp_to_seconds(m.transforms[1].header.stamp) for _, m in tf]
    assert all(EPOCH <= s < EPOCH + 60.0 for s in stamps)
    assert stamps == sorted(stamps)
    ratio = (stamps[-1] - stamps[0]) / (tf[-1][0] - tf[0][0])
    assert 8.0 < ratio < 11.0, ratio  # simulated seconds per wall second

    # Images carry the stamp of the transform of the pose they were rendered from.
    tf_stamps = set(stamps)
    for key in (node.color_key, node.depth_key):
        images = [codec.decode(p, IMAGE) for _, p in got[key]]
        assert {stamp_to_seconds(i.header.stamp) for i in images} <= tf_stamps

    info = codec.decode(got[node.info_key][0][1], CAMERA_INFO)
    assert EPOCH <= stamp_to_seconds(info.header.stamp) < EPOCH + 60.0
    grid = codec.decode(map_reply.payload, OCCUPANCY_GRID)
    assert stamp_to_seconds(grid.header.stamp) == pytest.approx(EPOCH, abs=1.0)
    assert stamp_to_seconds(grid.info.map_load_time) == stamp_to_seconds(grid.header.stamp)

    statuses = [codec.decode(p, GOAL_STATUS_ARRAY) for _, p in got[node.action.status]]
    listed = [s for a in statuses for s in a.status_list if bytes(s.goal_info.goal_id.uuid) == gid]
    assert {stamp_to_seconds(s.goal_info.stamp) for s in listed} == {accepted_at}
    assert listed[-1].status == 4  # SUCCEEDED

    feedback = [(t, codec.decode(p, NTP_FEEDBACK_MESSAGE)) for t, p in got[node.action.feedback]]
    assert len(feedback) >= 8
    for _, f in feedback:
        assert EPOCH <= stamp_to_seconds(f.feedback.current_pose.header.stamp) < EPOCH + 60.0
    (t0, first), (t1, last) = feedback[0], feedback[-1]
    elapsed = stamp_to_seconds(last.feedback.navigation_time) - stamp_to_seconds(
        first.feedback.navigation_time
    )
    assert 7.0 < elapsed / (t1 - t0) < 12.0
    # Feedback goes out at 10 Hz of wall time (the consumer's pace), whatever the speed.
    assert (t1 - t0) / (len(feedback) - 1) == pytest.approx(0.1, abs=0.03)


def test_speed_is_bounded_and_read_from_the_environment(monkeypatch: pytest.MonkeyPatch) -> None:
    with pytest.raises(ValueError):
        SimSettings(speed=0)
    with pytest.raises(ValueError):
        SimSettings(speed=50)
    monkeypatch.setenv("LANGNAV_SIM_SPEED", "7")
    assert SimSettings().speed == 7.0


def test_the_robots_cameras_take_turns() -> None:
    # Cameras in step would render all robots at once, a burst of CPU every period: robot i
    # of n renders i/n of a period after robot 0 (its first frame comes at once).
    settings = SimSettings(
        vlm_enabled=False,
        frame_rate=2.0,
        robots=[RobotConfig(name="bot1"), RobotConfig(name="bot2")],
        start_poses={"bot2": {"x": 0.0, "y": 1.0}},
    )
    bus = InMemoryBus()
    sim = Simulator(bus, load_world(settings.world), settings)
    arrivals: dict[str, list[float]] = {"bot1": [], "bot2": []}
    lock = threading.Condition()

    def on(sample: Sample) -> None:
        with lock:
            arrivals[sample.key.split("/")[0]].append(time.monotonic())
            lock.notify_all()

    handles = [bus.subscribe(f"{r}/camera/color/image_raw", on) for r in arrivals]
    sim.start()
    try:
        with lock:
            assert lock.wait_for(lambda: min(map(len, arrivals.values())) >= 4, timeout=10.0)
            one, two = (list(a) for a in arrivals.values())
    finally:
        for handle in handles:
            handle.close()
        sim.close()
    period = 1.0 / settings.frame_rate
    # bot2's frames after its first, against bot1's schedule: half a period behind.
    behind = sorted((t - one[0]) % period for t in two[1:3])
    assert behind[0] == pytest.approx(period / 2, abs=0.15), (one, two)
