"""The simulator as ROS 2 nodes on DDS (``ros_transport="dds"``), seen by a DDS client.

No bridge: a second participant in this process reads the robot's topics and calls its
NavigateToPose services as the bridge (or any rmw_cyclonedds node) would, with loopback-only
discovery. The generated DDS types are checked against the CycloneDDS golden vectors, so the raw
CDR a node writes is a valid sample of the type it announces.
"""

from __future__ import annotations

import json
import logging
import math
import random
import uuid
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from cyclonedds import pub, sub, topic

from shared.bus import Sample
from shared.memory_bus import InMemoryBus
from shared.messages import Pose2D
from shared.ros.codec import (
    CAMERA_INFO,
    CANCEL_GOAL_REQUEST,
    GOAL_STATUS_ARRAY,
    IMAGE,
    NTP_FEEDBACK_MESSAGE,
    NTP_GET_RESULT_REQUEST,
    NTP_GET_RESULT_RESPONSE,
    NTP_SEND_GOAL_REQUEST,
    NTP_SEND_GOAL_RESPONSE,
    OCCUPANCY_GRID,
    SPIN_FEEDBACK_MESSAGE,
    SPIN_GET_RESULT_REQUEST,
    SPIN_GET_RESULT_RESPONSE,
    SPIN_SEND_GOAL_REQUEST,
    SPIN_SEND_GOAL_RESPONSE,
    TF_MESSAGE,
    RosCodec,
)
from shared.ros.codes import GoalStatus
from shared.ros.convert import now_stamp, pose_stamped, stamp_to_seconds, transforms_from_tf
from shared.settings import RobotConfig
from sim_robot.adapters.dds import (
    LOOPBACK_CONFIG,
    RequestId,
    RosNode,
    RosTypes,
    join_header,
    split_header,
)
from sim_robot.adapters.ros_link import BadRequest
from sim_robot.adapters.simulator import Simulator
from sim_robot.config import SimSettings
from sim_robot.core.world import load_world
from tooling.procs import wait_until

VECTORS = (
    Path(__file__).resolve().parents[3] / "tests" / "shared" / "data" / "ros2-cdr-vectors.json"
)
WAIT = 10.0
STRING = "std_msgs/msg/String"
codec = RosCodec()


def _vectors() -> dict[str, dict[str, Any]]:
    vectors: dict[str, dict[str, Any]] = json.loads(VECTORS.read_text())["vectors"]
    return vectors


def _vector_ids() -> list[str]:
    return sorted(_vectors())


def _our_type(vector: dict[str, Any]) -> str:
    return str(vector["type"]).replace("action_msgs/srv/", "action_msgs/msg/")


# ---------------------------------------------------------------------------- types, framing


@pytest.mark.parametrize("name", _vector_ids())
def test_generated_dds_types_read_and_write_the_golden_cdr(name: str) -> None:
    vector = _vectors()[name]
    data = bytes.fromhex(vector["cdr_hex"])
    cls = RosTypes().struct(_our_type(vector))
    assert cls.deserialize(data).serialize(use_version_2=False) == data


def test_dds_type_names_follow_rmw() -> None:
    assert RosTypes.dds_name(IMAGE) == "sensor_msgs::msg::dds_::Image_"
    assert RosTypes.dds_name(CANCEL_GOAL_REQUEST) == "action_msgs::srv::dds_::CancelGoal_Request_"
    assert (
        RosTypes.dds_name(NTP_SEND_GOAL_REQUEST)
        == "nav2_msgs::action::dds_::NavigateToPose_SendGoal_Request_"
    )
    with pytest.raises(ValueError, match="unknown ROS type"):
        RosTypes().struct("nav2_msgs/msg/NoSuchThing")


def test_service_samples_are_the_request_header_then_the_cdr() -> None:
    [vector] = [v for v in _vectors().values() if _our_type(v) == NTP_GET_RESULT_REQUEST]
    cdr = bytes.fromhex(vector["cdr_hex"])
    request_id = RequestId(writer_guid=0x0102030405060708, sequence=7)
    framed = join_header(request_id, cdr)
    # Exactly what cyclonedds writes for rmw's header struct around the request.
    typed = RosTypes().with_header(NTP_GET_RESULT_REQUEST).deserialize(framed)
    assert (typed.writer_guid, typed.sequence) == (0x0102030405060708, 7)
    assert typed.serialize(use_version_2=False) == framed
    assert split_header(framed) == (request_id, cdr)
    # A big-endian client's header is read in its byte order.
    big = b"\x00\x00\x00\x00" + (5).to_bytes(8, "big") + (9).to_bytes(8, "big") + b"body"
    assert split_header(big) == (RequestId(5, 9), b"\x00\x00\x00\x00body")
    for bad in (b"\x00\x01\x00\x00short", b"\x07\x07" + bytes(30)):
        with pytest.raises(ValueError, match="not a ROS 2 service sample"):
            split_header(bad)
    with pytest.raises(ValueError, match="not CDR"):
        join_header(request_id, b"\x09\x09\x00\x00")


def test_bad_node_names_and_domains_are_refused() -> None:
    with pytest.raises(ValueError, match="not a ROS node name"):
        RosNode(0, "bad-name")
    with pytest.raises(ValueError, match="not a ROS namespace"):
        RosNode(0, "ok", namespace="bot1")
    robots = [RobotConfig(name="a"), RobotConfig(name="b")]
    with pytest.raises(ValueError, match="highest is 232"):
        SimSettings(ros_transport="dds", dds_domain=232, robots=robots)
    assert SimSettings(ros_transport="dds", dds_domain=231, robots=robots).dds_domain == 231


# ----------------------------------------------------------------------------------- on DDS


@pytest.fixture(scope="module")
def domain() -> Iterator[int]:
    """A DDS domain of this module alone, discovered over loopback only."""
    with pytest.MonkeyPatch.context() as patch:
        patch.setenv("CYCLONEDDS_URI", LOOPBACK_CONFIG)
        yield random.randrange(200, 233)


@pytest.fixture(scope="module")
def client(domain: int) -> Iterator[RosNode]:
    node = RosNode(domain, "test_client")
    yield node
    node.close()


@pytest.fixture(scope="module")
def running(domain: int) -> Iterator[tuple[Simulator, list[Sample]]]:
    """The simulator in dds mode on an in-memory bus; yields it and every sample on the bus."""
    bus = InMemoryBus()
    seen: list[Sample] = []
    handle = bus.subscribe("**", seen.append)
    settings = SimSettings(
        ros_transport="dds", dds_domain=domain, speed=5.0, frame_rate=10.0, vlm_enabled=False
    )
    sim = Simulator(bus, load_world(settings.world), settings)
    sim.start()
    try:
        yield sim, seen
    finally:
        sim.close()
        handle.close()


class Reader:
    """A typed DDS reader of one topic that keeps the CDR of every sample it takes."""

    def __init__(self, node: RosNode, name: str, cls: Any, *, latched: bool = False) -> None:
        self.cls = cls
        made = topic.Topic(node.participant, name, cls)
        self.reader: Any = sub.DataReader(node.participant, made, qos=node.qos(latched=latched))
        self.samples: list[bytes] = []

    def poll(self) -> list[bytes]:
        self.samples += [s.serialize(use_version_2=False) for s in self.reader.take(N=100)]
        return self.samples


class Client:
    """Call one ROS 2 service over DDS: request header in, the same header back."""

    def __init__(self, node: RosNode, service: str, request_type: str, reply_type: str) -> None:
        types = node.types
        request_topic = topic.Topic(
            node.participant, f"rq{service}Request", types.with_header(request_type)
        )
        self.writer: Any = pub.DataWriter(node.participant, request_topic, qos=node.qos())
        self.replies = Reader(node, f"rr{service}Reply", types.with_header(reply_type))
        self.request_cls = types.with_header(request_type)
        self.guid = random.getrandbits(63)
        wait_until(
            lambda: (
                bool(self.writer.get_matched_subscriptions())
                and bool(self.replies.reader.get_matched_publications())
            ),
            timeout=WAIT,
            what=f"the server of {service}",
        )

    def send(self, sequence: int, cdr: bytes) -> None:
        framed = join_header(RequestId(self.guid, sequence), cdr)
        self.writer.write(self.request_cls.deserialize(framed))

    def reply(self, sequence: int, timeout: float = WAIT) -> bytes:
        def answered() -> list[bytes]:
            mine = (split_header(r) for r in self.replies.poll())
            return [cdr for rid, cdr in mine if rid == RequestId(self.guid, sequence)]

        wait_until(lambda: bool(answered()), timeout=timeout, what=f"reply {sequence}")
        [cdr] = answered()
        return cdr


def test_the_robot_publishes_its_ros_topics_on_dds_and_nothing_ros_on_the_bus(
    running: tuple[Simulator, list[Sample]], client: RosNode
) -> None:
    sim, seen = running
    types = client.types
    readers = {
        "color": Reader(client, "rt/camera/color/image_raw", types.struct(IMAGE)),
        "depth": Reader(client, "rt/camera/aligned_depth_to_color/image_raw", types.struct(IMAGE)),
        "tf": Reader(client, "rt/tf", types.struct(TF_MESSAGE)),
        # Late joiners of the transient-local topics get the last sample from the writer.
        "tf_static": Reader(client, "rt/tf_static", types.struct(TF_MESSAGE), latched=True),
        "info": Reader(
            client, "rt/camera/color/camera_info", types.struct(CAMERA_INFO), latched=True
        ),
        "map": Reader(client, "rt/map", types.struct(OCCUPANCY_GRID), latched=True),
        "status": Reader(
            client,
            "rt/navigate_to_pose/_action/status",
            types.struct(GOAL_STATUS_ARRAY),
            latched=True,
        ),
    }
    wait_until(
        lambda: all(r.poll() for r in readers.values()) and len(readers["depth"].poll()) >= 2,
        timeout=WAIT,
        what="every topic of the simulated robot on DDS",
    )
    colour = {_stamp(m): m for m in _decode(readers["color"], IMAGE)}
    depth = _decode(readers["depth"], IMAGE)
    # Colour and depth of one frame share a stamp (a pair the coordinator can match).
    pairs = [(colour[_stamp(d)], d) for d in depth if _stamp(d) in colour]
    assert pairs, "no colour frame with the stamp of a depth frame"
    c, d = pairs[0]
    assert (c.encoding, c.width, c.height, d.encoding) == ("rgb8", 640, 480, "16UC1")
    assert c.header.frame_id == d.header.frame_id == "camera_color_optical_frame"
    [static] = _decode(readers["tf_static"], TF_MESSAGE)[-1:]
    children = {t.child_frame for _, t in transforms_from_tf(static)}
    assert children == {"camera_link", "camera_color_optical_frame"}
    [grid] = _decode(readers["map"], OCCUPANCY_GRID)[-1:]
    assert (grid.info.width, grid.info.height) == (sim.grid.cols, sim.grid.rows)
    assert _decode(readers["info"], CAMERA_INFO)[-1].k[0] > 0

    # The simulator-only keys stay on the bus; the ROS side is on DDS alone.
    assert {s.key.rsplit("/", 1)[-1] for s in seen} == {"state"}
    assert all(s.key.startswith("langnav/v1/sim/robots/") for s in seen)


def _decode(reader: Reader, typename: str) -> list[Any]:
    return [codec.decode(cdr, typename) for cdr in reader.poll()]


def _stamp(image: Any) -> tuple[int, int]:
    return int(image.header.stamp.sec), int(image.header.stamp.nanosec)


def test_navigate_to_pose_over_dds_services(
    running: tuple[Simulator, list[Sample]], client: RosNode
) -> None:
    sim, _ = running
    action = "/navigate_to_pose/_action"
    send_goal = Client(client, f"{action}/send_goal", NTP_SEND_GOAL_REQUEST, NTP_SEND_GOAL_RESPONSE)
    get_result = Client(
        client, f"{action}/get_result", NTP_GET_RESULT_REQUEST, NTP_GET_RESULT_RESPONSE
    )
    feedback = Reader(
        client, "rt/navigate_to_pose/_action/feedback", client.types.struct(NTP_FEEDBACK_MESSAGE)
    )
    start = sim.nodes[0].nav.pose
    target = Pose2D(x=start.x + 0.8, y=start.y)
    gid = uuid.uuid4().bytes
    goal = codec.build(
        NTP_SEND_GOAL_REQUEST,
        {
            "goal_id": {"uuid": list(gid)},
            "goal": {"pose": pose_stamped(target, now_stamp()), "behavior_tree": ""},
        },
    )
    send_goal.send(1, codec.encode(goal))
    assert codec.decode(send_goal.reply(1), NTP_SEND_GOAL_RESPONSE).accepted

    request = codec.build(NTP_GET_RESULT_REQUEST, {"goal_id": {"uuid": list(gid)}})
    get_result.send(1, codec.encode(request))
    result = codec.decode(get_result.reply(1, timeout=30.0), NTP_GET_RESULT_RESPONSE)
    assert result.status == GoalStatus.SUCCEEDED
    assert result.result.error_code == 0
    feedbacks = _decode(feedback, NTP_FEEDBACK_MESSAGE)
    assert feedbacks and all(bytes(f.goal_id.uuid) == gid for f in feedbacks)


def test_spin_over_dds_services(running: tuple[Simulator, list[Sample]], client: RosNode) -> None:
    sim, _ = running
    action = "/spin/_action"
    send_goal = Client(
        client, f"{action}/send_goal", SPIN_SEND_GOAL_REQUEST, SPIN_SEND_GOAL_RESPONSE
    )
    get_result = Client(
        client, f"{action}/get_result", SPIN_GET_RESULT_REQUEST, SPIN_GET_RESULT_RESPONSE
    )
    feedback = Reader(client, f"rt{action}/feedback", client.types.struct(SPIN_FEEDBACK_MESSAGE))
    before = sim.nodes[0].nav.pose.yaw
    gid = uuid.uuid4().bytes
    goal = codec.build(
        SPIN_SEND_GOAL_REQUEST,
        {"goal_id": {"uuid": list(gid)}, "goal": {"target_yaw": 1.0, "time_allowance": {}}},
    )
    send_goal.send(1, codec.encode(goal))
    assert codec.decode(send_goal.reply(1), SPIN_SEND_GOAL_RESPONSE).accepted
    request = codec.build(SPIN_GET_RESULT_REQUEST, {"goal_id": {"uuid": list(gid)}})
    get_result.send(1, codec.encode(request))
    result = codec.decode(get_result.reply(1, timeout=30.0), SPIN_GET_RESULT_RESPONSE)
    assert (result.status, result.result.error_code) == (GoalStatus.SUCCEEDED, 0)
    assert stamp_to_seconds(result.result.total_elapsed_time) > 0.0
    turned = sim.nodes[0].nav.pose.yaw - before
    assert math.atan2(math.sin(turned), math.cos(turned)) == pytest.approx(1.0, abs=1e-3)
    feedbacks = _decode(feedback, SPIN_FEEDBACK_MESSAGE)
    assert feedbacks and all(bytes(f.goal_id.uuid) == gid for f in feedbacks)


def test_a_request_the_handler_refuses_gets_no_reply(
    domain: int, client: RosNode, caplog: pytest.LogCaptureFixture
) -> None:
    def shout(cdr: bytes) -> bytes:
        text = codec.decode(cdr, STRING).data
        if text == "bad":
            raise BadRequest("refused")
        if text == "bug":
            raise ValueError("the server's own mistake")
        return codec.encode(codec.build(STRING, {"data": text.upper()}))

    server = RosNode(domain, "echo_server")
    server.serve("/echo", STRING, STRING, shout)
    echo = Client(client, "/echo", STRING, STRING)
    with caplog.at_level(logging.WARNING, logger="sim_robot.adapters.dds"):
        echo.send(1, codec.encode(codec.build(STRING, {"data": "bad"})))
        echo.send(3, codec.encode(codec.build(STRING, {"data": "bug"})))
        echo.send(2, codec.encode(codec.build(STRING, {"data": "ok"})))
        assert codec.decode(echo.reply(2), STRING).data == "OK"
        wait_until(
            lambda: (
                any("bad request dropped" in r.message for r in caplog.records)
                and any("failed" in r.message and r.exc_info for r in caplog.records)
            ),
            timeout=WAIT,
            what="the refused request's warning and the failure's traceback",
        )
    # The server's own error is not reported as a bad request.
    assert not any("bad request" in r.message and "mistake" in r.message for r in caplog.records)
    assert [split_header(r)[0].sequence for r in echo.replies.poll()] == [2]
    # Closing leaves the DDS network at once (not at garbage collection).
    server.close()
    wait_until(
        lambda: not echo.writer.get_matched_subscriptions(),
        timeout=WAIT,
        what="the closed server to leave",
    )
