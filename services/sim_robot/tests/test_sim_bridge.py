"""The simulator on a real Zenoh router, seen by a client exactly as a robot behind the bridge.

A ``python -m tooling.router`` subprocess on a free loopback port; the simulator (with its VLM
server on a free port) on one session, a client speaking CDR on the bridge keys on another.
"""

from __future__ import annotations

import base64
import io
import json
import subprocess
import threading
import time
import uuid
from collections.abc import Iterator

import httpx
import numpy as np
import pytest
from PIL import Image

from shared import keys
from shared.bus import Sample
from shared.messages import Pose2D, ServiceError, SimSetPose, decode, encode
from shared.ros.codec import (
    CAMERA_INFO,
    CANCEL_GOAL_REQUEST,
    CANCEL_GOAL_RESPONSE,
    COMPRESSED_IMAGE,
    GOAL_STATUS_ARRAY,
    IMAGE,
    NTP_FEEDBACK_MESSAGE,
    NTP_GET_RESULT_REQUEST,
    NTP_GET_RESULT_RESPONSE,
    NTP_SEND_GOAL_REQUEST,
    NTP_SEND_GOAL_RESPONSE,
    OCCUPANCY_GRID,
    PATH,
    TF_MESSAGE,
    RosCodec,
)
from shared.ros.codes import GoalStatus
from shared.ros.convert import (
    intrinsics_from_camera_info,
    now_stamp,
    pose_stamped,
    read_path,
    stamp_to_seconds,
    transforms_from_tf,
)
from shared.ros.images import encoded_size, image_to_array
from shared.settings import RobotConfig, ZenohSettings
from shared.zenoh_bus import ZenohBus, open_session
from sim_robot.adapters.robot_node import RobotNode
from sim_robot.adapters.ros_link import BadRequest, ZenohRosLink
from sim_robot.adapters.simulator import Simulator
from sim_robot.config import SimSettings
from sim_robot.core.world import load_world
from tooling.procs import service_process, token_up, wait_until

WAIT = 10.0
codec = RosCodec()


@pytest.fixture(scope="module")
def sim(router: str) -> Iterator[Simulator]:
    settings = SimSettings(
        speed=5.0,
        frame_rate=10.0,
        vlm_port=0,
        robots=[RobotConfig(name="bot1", color_compressed=True)],
        zenoh=ZenohSettings(connect=[router]),
    )
    with open_session(settings.zenoh) as session:
        bus = ZenohBus(session)
        simulator = Simulator(bus, load_world(settings.world), settings)
        simulator.start()
        try:
            yield simulator
        finally:
            simulator.close()
            bus.close()


@pytest.fixture(scope="module")
def client(router: str, sim: Simulator) -> Iterator[ZenohBus]:
    with open_session(ZenohSettings(connect=[router])) as session:
        bus = ZenohBus(session)
        yield bus
        bus.close()


@pytest.fixture(scope="module")
def node(sim: Simulator) -> RobotNode:
    return sim.nodes[0]


class Collector:
    """Keep every sample of some keys; wait until a condition on them holds (bounded)."""

    def __init__(self, bus: ZenohBus, keys: list[str]) -> None:
        self.samples: dict[str, list[bytes]] = {k: [] for k in keys}
        self._cond = threading.Condition()
        self._handles = [bus.subscribe(k, self._on) for k in keys]

    def _on(self, sample: Sample) -> None:
        with self._cond:
            self.samples[sample.key].append(sample.payload)
            self._cond.notify_all()

    def wait(self, predicate, timeout: float = WAIT) -> None:
        with self._cond:
            assert self._cond.wait_for(lambda: predicate(self.samples), timeout), "timed out"

    def close(self) -> None:
        for h in self._handles:
            h.close()


def _send_goal(client: ZenohBus, node: RobotNode | keys.ActionKeys, x: float, y: float) -> bytes:
    action = node.action if isinstance(node, RobotNode) else node
    gid = uuid.uuid4().bytes
    request = codec.build(
        NTP_SEND_GOAL_REQUEST,
        {
            "goal_id": {"uuid": list(gid)},
            "goal": {"pose": pose_stamped(Pose2D(x=x, y=y), now_stamp()), "behavior_tree": ""},
        },
    )
    (reply,) = client.query(action.send_goal, codec.encode(request), timeout=WAIT)
    assert reply.ok
    response = codec.decode(reply.payload, NTP_SEND_GOAL_RESPONSE)
    assert response.accepted
    if isinstance(node, RobotNode):
        assert abs(stamp_to_seconds(response.stamp) - node.clock.now()) < 5.0
    return gid


def _get_result(client: ZenohBus, node: RobotNode | keys.ActionKeys, gid: bytes):
    action = node.action if isinstance(node, RobotNode) else node
    request = codec.build(NTP_GET_RESULT_REQUEST, {"goal_id": {"uuid": list(gid)}})
    (reply,) = client.query(action.get_result, codec.encode(request), timeout=30.0)
    assert reply.ok
    return codec.decode(reply.payload, NTP_GET_RESULT_RESPONSE)


def test_sensors_tf_and_latched_topics(client: ZenohBus, node: RobotNode, sim: Simulator) -> None:
    compressed_key = keys.ros_key(node.robot.bridge_namespace, node.robot.color_topic)
    streams = [node.color_key, node.depth_key, node.info_key, node.tf_key, node.tf_static_key]
    got = Collector(client, [*streams, compressed_key])
    try:
        got.wait(
            lambda s: (
                all(len(s[k]) >= 1 for k in streams)
                and len(s[node.color_key]) >= 2
                and len(s[compressed_key]) >= 2
            )
        )
        color = [codec.decode(p, IMAGE) for p in got.samples[node.color_key]]
        depth = [codec.decode(p, IMAGE) for p in got.samples[node.depth_key]]
        jpegs = [codec.decode(p, COMPRESSED_IMAGE) for p in got.samples[compressed_key]]
    finally:
        got.close()
    # The compressed sibling: image_transport's format, the raw frame's stamp, its pixels.
    assert compressed_key.endswith("/camera/color/image_raw/compressed")
    assert {str(j.format) for j in jpegs} == {"rgb8; jpeg compressed bgr8"}
    raw_by_stamp = {stamp_to_seconds(c.header.stamp): c for c in color}
    pairs = [
        (j, raw_by_stamp[t])
        for j in jpegs
        if (t := stamp_to_seconds(j.header.stamp)) in raw_by_stamp
    ]
    assert pairs, "compressed frames must carry their raw frame's stamp"
    jpeg, raw = pairs[0]
    assert encoded_size(bytes(jpeg.data)) == ("jpeg", 640, 480)
    decoded = np.asarray(Image.open(io.BytesIO(bytes(jpeg.data))).convert("RGB"), dtype=np.int16)
    assert np.abs(decoded - image_to_array(raw).astype(np.int16)).mean() < 4.0
    assert {str(c.encoding) for c in color} == {"rgb8"}
    assert {str(d.encoding) for d in depth} == {"16UC1"}
    assert {str(c.header.frame_id) for c in color + depth} == {"camera_color_optical_frame"}
    color_stamps = {stamp_to_seconds(c.header.stamp) for c in color}
    depth_stamps = {stamp_to_seconds(d.header.stamp) for d in depth}
    assert color_stamps & depth_stamps, "colour and depth must share stamps"
    rgb = image_to_array(color[0])
    assert rgb.shape == (480, 640, 3)
    metres = image_to_array(depth[0])
    assert metres.shape == (480, 640) and 8.5 < metres[240, 320] < 9.0  # the far wall

    # Latched topics: periodic publication and a queryable with the latest sample.
    (info_reply,) = client.query(node.info_key, timeout=WAIT)
    info = intrinsics_from_camera_info(codec.decode(info_reply.payload, CAMERA_INFO))
    assert (info.width, info.height, info.frame_id) == (640, 480, "camera_color_optical_frame")
    assert info.cx == 319.5
    (static_reply,) = client.query(node.tf_static_key, timeout=WAIT)
    static = [t for _, t in transforms_from_tf(codec.decode(static_reply.payload, TF_MESSAGE))]
    assert [(t.parent_frame, t.child_frame) for t in static] == [
        ("base_link", "camera_link"),
        ("camera_link", "camera_color_optical_frame"),
    ]
    assert static[0].translation.x == 0.07 and static[0].translation.z == 0.2
    tf = transforms_from_tf(codec.decode(got.samples[node.tf_key][0], TF_MESSAGE))
    assert [(t.parent_frame, t.child_frame) for _, t in tf] == [
        ("map", "odom"),
        ("odom", "base_link"),
    ]

    # The simulated VLM server answers about this very frame (as JPEG, like the vlm proxy).
    buf = io.BytesIO()
    Image.fromarray(rgb).save(buf, "JPEG", quality=85)
    url = "data:image/jpeg;base64," + base64.b64encode(buf.getvalue()).decode()
    body = {
        "model": "qwen2.5-vl-7b-instruct",
        "messages": [
            {"role": "system", "content": "Locate the object."},
            {
                "role": "user",
                "content": [
                    {"type": "image_url", "image_url": {"url": url}},
                    {"type": "text", "text": "Request: Reach the mailbox"},
                ],
            },
        ],
    }
    assert sim.http is not None
    # The first request loads the embedded language model: far slower on a busy machine.
    response = httpx.post(
        f"http://127.0.0.1:{sim.http.port}/v1/chat/completions", json=body, timeout=90.0
    )
    assert response.status_code == 200, response.text
    content = response.json()["choices"][0]["message"]["content"]
    answer = json.loads(content.strip().removeprefix("```json").removesuffix("```"))
    assert answer["target"] == "mailbox" and answer["found"] is True
    (box,) = answer["objects"]
    assert box["bbox_2d"][0] > 322  # right half of the 644-wide resized image


def test_send_goal_get_result_feedback_and_status(client: ZenohBus, node: RobotNode) -> None:
    plan_key = keys.ros_key(node.robot.bridge_namespace, node.robot.topics.plan)
    got = Collector(client, [node.action.feedback, node.action.status, plan_key])
    try:
        start = node.nav.pose
        gid = _send_goal(client, node, start.x + 1.0, start.y)
        result = _get_result(client, node, gid)
        assert result.status == GoalStatus.SUCCEEDED
        assert (result.result.error_code, result.result.error_msg) == (0, "")

        def finished(samples: dict[str, list[bytes]]) -> bool:
            for payload in samples[node.action.status]:
                status = codec.decode(payload, GOAL_STATUS_ARRAY)
                for s in status.status_list:
                    if bytes(s.goal_info.goal_id.uuid) == gid and s.status == 4:
                        return True
            return False

        got.wait(finished)
        payloads = got.samples[node.action.feedback]
        feedback = [codec.decode(p, NTP_FEEDBACK_MESSAGE) for p in payloads]
        plans = [read_path(codec.decode(p, PATH)) for p in got.samples[plan_key]]
    finally:
        got.close()
    # Nav2's global path, from the robot to the goal, as the planner server publishes it.
    assert plans, "no plan published"
    frame, points = plans[0]
    assert frame == "map"
    # It starts where the robot was then: on its way (a loaded machine ticks late).
    assert start.x - 0.1 <= points[0][0] <= start.x + 1.0
    assert points[0][1] == pytest.approx(start.y, abs=0.1)
    assert points[-1] == pytest.approx((start.x + 1.0, start.y), abs=0.1)
    mine = [f.feedback for f in feedback if bytes(f.goal_id.uuid) == gid]
    assert mine, "no feedback for the goal"
    assert all(f.number_of_recoveries == 0 for f in mine)
    assert mine[0].distance_remaining == pytest.approx(1.0, abs=0.1)
    assert str(mine[0].current_pose.header.frame_id) == "map"
    final = node.nav.pose
    assert abs(final.x - (start.x + 1.0)) <= 0.25


def test_cancel_goal_and_unknown_or_bad_requests(client: ZenohBus, node: RobotNode) -> None:
    got = Collector(client, [node.action.feedback])
    try:
        gid = _send_goal(client, node, 8.0, 0.0)
        got.wait(
            lambda s: any(
                bytes(codec.decode(p, NTP_FEEDBACK_MESSAGE).goal_id.uuid) == gid
                for p in s[node.action.feedback]
            )
        )
    finally:
        got.close()
    cancel = codec.build(
        CANCEL_GOAL_REQUEST, {"goal_info": {"goal_id": {"uuid": list(gid)}, "stamp": {}}}
    )
    (reply,) = client.query(node.action.cancel_goal, codec.encode(cancel), timeout=WAIT)
    response = codec.decode(reply.payload, CANCEL_GOAL_RESPONSE)
    assert response.return_code == 0
    assert [bytes(g.goal_id.uuid) for g in response.goals_canceling] == [gid]
    result = _get_result(client, node, gid)
    assert result.status == GoalStatus.CANCELED

    # Cancelling it again: already terminal.
    (reply,) = client.query(node.action.cancel_goal, codec.encode(cancel), timeout=WAIT)
    assert codec.decode(reply.payload, CANCEL_GOAL_RESPONSE).return_code == 3

    # get_result of a goal nobody sent: answered at once with STATUS_UNKNOWN.
    started = time.monotonic()
    assert _get_result(client, node, uuid.uuid4().bytes).status == GoalStatus.UNKNOWN
    assert time.monotonic() - started < 2.0

    # Garbage instead of CDR: a clear error reply.
    (reply,) = client.query(node.action.send_goal, b"\x00\x01junk", timeout=WAIT)
    assert not reply.ok
    error = decode(ServiceError, reply.payload).error
    assert error.code == "invalid_request" and "NavigateToPose_SendGoal_Request" in error.message


def test_robot_moves_in_tf_and_images(client: ZenohBus, node: RobotNode) -> None:
    # Sanity of the published pose against the simulator's own state (no drift between them).
    got = Collector(client, [node.tf_key])
    try:
        got.wait(lambda s: len(s[node.tf_key]) >= 3)
        tf = transforms_from_tf(codec.decode(got.samples[node.tf_key][-1], TF_MESSAGE))
    finally:
        got.close()
    base = tf[1][1]
    pose = node.nav.pose
    assert np.hypot(base.translation.x - pose.x, base.translation.y - pose.y) < 0.05


def test_map_is_latched_on_the_map_key(client: ZenohBus, node: RobotNode, sim: Simulator) -> None:
    got = Collector(client, [node.map_key])
    try:
        got.wait(lambda s: len(s[node.map_key]) >= 1, timeout=3.0)  # published every second
    finally:
        got.close()
    (reply,) = client.query(node.map_key, timeout=WAIT)
    assert reply.payload == got.samples[node.map_key][0]
    grid = codec.decode(reply.payload, OCCUPANCY_GRID)
    assert (grid.info.width, grid.info.height) == (sim.grid.cols, sim.grid.rows)
    assert grid.info.resolution == pytest.approx(0.05)
    data = np.asarray(grid.data, dtype=np.int8).reshape(grid.info.height, grid.info.width)
    assert set(np.unique(data)) == {0, 100}

    def at(x: float, y: float) -> int:
        col = int((x - grid.info.origin.position.x) / grid.info.resolution)
        row = int((y - grid.info.origin.position.y) / grid.info.resolution)
        return int(data[row, col])

    assert at(5.0, -1.0) == 100 and at(9.0, 0.0) == 100 and at(2.0, 0.0) == 0


def test_a_second_simulator_process_shares_the_world(
    router: str, client: ZenohBus, node: RobotNode
) -> None:
    # Put bot1 back at the origin (over the bus, like the evaluator does).
    (reply,) = client.query(
        keys.sim_pose("bot1"), encode(SimSetPose(pose=Pose2D(x=0.0, y=0.0))), timeout=WAIT
    )
    assert reply.ok and decode(Pose2D, reply.payload) == Pose2D(x=0.0, y=0.0)
    env = {
        "LANGNAV_SIM_ROBOTS": json.dumps([{"name": "bot2", "namespace": "ns2"}]),
        "LANGNAV_SIM_START_POSES": json.dumps({"bot2": {"x": 0.0, "y": 1.0}}),
        "LANGNAV_SIM_VLM_ENABLED": "false",
        "LANGNAV_SIM_SPEED": "5",
        "LANGNAV_SIM_FRAME_RATE": "1",
    }
    bot2 = keys.action_keys("ns2", "/navigate_to_pose")
    with service_process(
        "sim_robot",
        router=router,
        env=env,
        ready=token_up(client, "sim_robot", "bot2"),
        what="the second simulator",
        timeout=60.0,  # a process start: importing numpy and the world took 20+ s at load 12
        stdout=subprocess.DEVNULL,
    ) as proc:
        wait_until(
            lambda: [s.robot for s in node.others()] == ["bot2"],
            timeout=20.0,
            what="bot1 to hear of bot2",
        )
        # The other process knows where bot1 is: a goal on it is occupied.
        blocked = _send_goal(client, bot2, 0.0, 0.0)
        result = _get_result(client, bot2, blocked)
        assert result.status == GoalStatus.ABORTED and result.result.error_code == 206
        assert "the robot bot1" in str(result.result.error_msg)
        # Both at once, across each other's way; each avoids the other.
        one, two = _send_goal(client, node, 2.0, 1.0), _send_goal(client, bot2, 2.0, 0.0)
        assert _get_result(client, node, one).status == GoalStatus.SUCCEEDED
        r2 = _get_result(client, bot2, two)
        assert r2.status == GoalStatus.SUCCEEDED, (r2.result.error_code, str(r2.result.error_msg))
        proc.terminate()
        proc.wait(timeout=10)
    assert proc.returncode == 0


@pytest.mark.parametrize("inline", [False, True])
def test_a_handler_failure_is_internal_not_the_requests_fault(router: str, inline: bool) -> None:
    def broken(cdr: bytes) -> bytes:
        raise ValueError("the simulator's own mistake")

    def picky(cdr: bytes) -> bytes:
        raise BadRequest("cannot read it")

    with open_session(ZenohSettings(connect=[router])) as session:
        bus = ZenohBus(session)
        link = ZenohRosLink(bus, "robot")
        try:
            link.serve(
                "/broken", "std_msgs/msg/String", "std_msgs/msg/String", broken, inline=inline
            )
            link.serve("/picky", "std_msgs/msg/String", "std_msgs/msg/String", picky, inline=inline)
            (failed,) = bus.query(link.key("/broken"), b"\x00\x01\x00\x00", timeout=WAIT)
            (refused,) = bus.query(link.key("/picky"), b"\x00\x01\x00\x00", timeout=WAIT)
        finally:
            link.close()
            bus.close()
    assert not failed.ok and decode(ServiceError, failed.payload).error.code == "internal"
    assert not refused.ok
    error = decode(ServiceError, refused.payload).error
    assert error.code == "invalid_request" and "cannot read it" in error.message
