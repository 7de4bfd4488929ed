"""The ROS 2 codecs against bytes we did not produce: CycloneDDS golden vectors and pycdr2."""

# pycdr2's field notation (array[uint8, 16], sequence[uint8]) is read at run time; to mypy those
# are plain classes, which take no parameters and are not the lists the fields are given.
# mypy: disable-error-code="type-arg, valid-type, arg-type"

import io
import json
import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from PIL import Image as PilImage
from pycdr2 import IdlStruct
from pycdr2.types import (
    array,
    float32,
    float64,
    int8,
    int16,
    int32,
    sequence,
    uint8,
    uint16,
    uint32,
)

from shared.ros.cdr import crop_image, goal_status_array, read_goal_statuses, read_tf
from shared.ros.codec import (
    CAMERA_INFO,
    COMPRESSED_IMAGE,
    GOAL_STATUS_ARRAY,
    IMAGE,
    NTP_FEEDBACK_MESSAGE,
    NTP_GET_RESULT_REQUEST,
    NTP_GET_RESULT_RESPONSE,
    NTP_SEND_GOAL_REQUEST,
    NTP_SEND_GOAL_RESPONSE,
    SPIN,
    SPIN_FEEDBACK_MESSAGE,
    SPIN_GET_RESULT_RESPONSE,
    SPIN_SEND_GOAL_REQUEST,
    TF_MESSAGE,
    RosCodec,
)
from shared.ros.codes import SpinError, spin_error_text
from shared.ros.convert import (
    pose2d_from_pose_stamped,
    quaternion_to_yaw,
    seconds_to_stamp,
    stamp_to_seconds,
    tf_message,
    transforms_from_tf,
    yaw_to_quaternion,
)
from shared.ros.images import (
    check_colour_format,
    compressed_image,
    depth_image,
    encoded_size,
    image_to_array,
    rgb_image,
)
from shared.settings import RobotConfig, RosDistro

VECTORS = Path(__file__).resolve().parent / "data" / "ros2-cdr-vectors.json"
"""Golden payloads encoded by CycloneDDS's own serializer: the project's test data."""


def _vectors() -> dict[str, dict[str, Any]]:
    vectors: dict[str, dict[str, Any]] = json.loads(VECTORS.read_text())["vectors"]
    return vectors


def _vector_ids() -> list[str]:
    return sorted(_vectors())


@pytest.fixture(scope="module")
def codec() -> RosCodec:
    return RosCodec(RosDistro.JAZZY)


@pytest.mark.parametrize("name", _vector_ids())
def test_golden_vector_decodes_to_listed_values(codec: RosCodec, name: str) -> None:
    vector = _vectors()[name]
    typename = vector["type"].replace("action_msgs/srv/", "action_msgs/msg/")
    message = codec.decode(bytes.fromhex(vector["cdr_hex"]), typename)
    assert codec.to_plain(message) == vector["values"]


@pytest.mark.parametrize("name", _vector_ids())
def test_golden_vector_encodes_byte_identically(codec: RosCodec, name: str) -> None:
    vector = _vectors()[name]
    typename = vector["type"].replace("action_msgs/srv/", "action_msgs/msg/")
    assert codec.encode(codec.build(typename, vector["values"])).hex() == vector["cdr_hex"]


def test_vectors_cover_every_message_we_speak() -> None:
    types = {v["type"] for v in _vectors().values()}
    wanted = {
        IMAGE,
        CAMERA_INFO,
        TF_MESSAGE,
        GOAL_STATUS_ARRAY,
        NTP_SEND_GOAL_REQUEST,
        NTP_SEND_GOAL_RESPONSE,
        NTP_GET_RESULT_REQUEST,
        NTP_GET_RESULT_RESPONSE,
        NTP_FEEDBACK_MESSAGE,
    }
    assert wanted <= types


# ---- pycdr2: an independent CDR implementation defines the same types and serializes them.


@dataclass
class Time(IdlStruct, typename="builtin_interfaces/msg/Time"):
    sec: int32
    nanosec: uint32


@dataclass
class Duration(IdlStruct, typename="builtin_interfaces/msg/Duration"):
    sec: int32
    nanosec: uint32


@dataclass
class Header(IdlStruct, typename="std_msgs/msg/Header"):
    stamp: Time
    frame_id: str


@dataclass
class Point(IdlStruct, typename="geometry_msgs/msg/Point"):
    x: float64
    y: float64
    z: float64


@dataclass
class Quat(IdlStruct, typename="geometry_msgs/msg/Quaternion"):
    x: float64
    y: float64
    z: float64
    w: float64


@dataclass
class Pose(IdlStruct, typename="geometry_msgs/msg/Pose"):
    position: Point
    orientation: Quat


@dataclass
class PoseStamped(IdlStruct, typename="geometry_msgs/msg/PoseStamped"):
    header: Header
    pose: Pose


@dataclass
class UUID(IdlStruct, typename="unique_identifier_msgs/msg/UUID"):
    uuid: array[uint8, 16]


@dataclass
class Goal(IdlStruct, typename="nav2_msgs/action/NavigateToPose_Goal"):
    pose: PoseStamped
    behavior_tree: str


@dataclass
class SendGoalRequest(IdlStruct, typename="nav2_msgs/action/NavigateToPose_SendGoal_Request"):
    goal_id: UUID
    goal: Goal


@dataclass
class Feedback(IdlStruct, typename="nav2_msgs/action/NavigateToPose_Feedback"):
    current_pose: PoseStamped
    navigation_time: Duration
    estimated_time_remaining: Duration
    number_of_recoveries: int16
    distance_remaining: float32


@dataclass
class FeedbackMessage(IdlStruct, typename="nav2_msgs/action/NavigateToPose_FeedbackMessage"):
    goal_id: UUID
    feedback: Feedback


@dataclass
class Image(IdlStruct, typename="sensor_msgs/msg/Image"):
    header: Header
    height: uint32
    width: uint32
    encoding: str
    is_bigendian: uint8
    step: uint32
    data: sequence[uint8]


@dataclass
class Result(IdlStruct, typename="nav2_msgs/action/NavigateToPose_Result"):
    error_code: uint16
    error_msg: str


@dataclass
class GetResultResponse(IdlStruct, typename="nav2_msgs/action/NavigateToPose_GetResult_Response"):
    status: int8
    result: Result


def _pose(x: float, y: float, yaw: float) -> PoseStamped:
    return PoseStamped(
        header=Header(stamp=Time(sec=1797184471, nanosec=5), frame_id="map"),
        pose=Pose(
            position=Point(x=x, y=y, z=0.0),
            orientation=Quat(x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2)),
        ),
    )


def test_decodes_send_goal_serialized_by_pycdr2(codec: RosCodec) -> None:
    raw = SendGoalRequest(
        goal_id=UUID(uuid=list(range(100, 116))),
        goal=Goal(pose=_pose(4.7, -1.25, 0.5), behavior_tree="bt.xml"),
    ).serialize()
    msg = codec.decode(raw, NTP_SEND_GOAL_REQUEST)
    assert bytes(msg.goal_id.uuid) == bytes(range(100, 116))
    pose = pose2d_from_pose_stamped(msg.goal.pose)
    assert (pose.x, pose.y, pose.frame_id) == (4.7, -1.25, "map")
    assert pose.yaw == pytest.approx(0.5)
    assert msg.goal.behavior_tree == "bt.xml"
    assert codec.encode(msg) == raw


def test_decodes_feedback_serialized_by_pycdr2(codec: RosCodec) -> None:
    raw = FeedbackMessage(
        goal_id=UUID(uuid=[7] * 16),
        feedback=Feedback(
            current_pose=_pose(1.0, 2.0, -1.0),
            navigation_time=Duration(sec=3, nanosec=250_000_000),
            estimated_time_remaining=Duration(sec=9, nanosec=0),
            number_of_recoveries=2,
            distance_remaining=2.5,
        ),
    ).serialize()
    msg = codec.decode(raw, NTP_FEEDBACK_MESSAGE)
    assert stamp_to_seconds(msg.feedback.navigation_time) == pytest.approx(3.25)
    assert msg.feedback.number_of_recoveries == 2
    assert msg.feedback.distance_remaining == pytest.approx(2.5)
    assert codec.encode(msg) == raw


def test_decodes_depth_image_serialized_by_pycdr2(codec: RosCodec) -> None:
    depth_mm = np.array([[1000, 0, 2500], [65535, 1, 300]], dtype="<u2")
    raw = Image(
        header=Header(stamp=Time(sec=10, nanosec=20), frame_id="camera_color_optical_frame"),
        height=2,
        width=3,
        encoding="16UC1",
        is_bigendian=0,
        step=6,
        data=list(depth_mm.reshape(-1).view(np.uint8)),
    ).serialize()
    depth = image_to_array(codec.decode(raw, IMAGE))
    assert depth.shape == (2, 3)
    assert depth.reshape(-1).tolist() == pytest.approx([1.0, 0.0, 2.5, 65.535, 0.001, 0.3])


def test_decodes_jazzy_result_serialized_by_pycdr2(codec: RosCodec) -> None:
    raw = GetResultResponse(
        status=6, result=Result(error_code=9003, error_msg="timed out")
    ).serialize()
    msg = codec.decode(raw, NTP_GET_RESULT_RESPONSE)
    assert (msg.status, msg.result.error_code, msg.result.error_msg) == (6, 9003, "timed out")


def test_humble_result_is_empty() -> None:
    humble = RosCodec(RosDistro.HUMBLE)
    raw = humble.encode(humble.build(NTP_GET_RESULT_RESPONSE, {"status": 4}))
    assert humble.decode(raw, NTP_GET_RESULT_RESPONSE).status == 4
    with pytest.raises(ValueError):
        RosCodec(RosDistro.JAZZY).decode(raw, NTP_GET_RESULT_RESPONSE)


@dataclass
class SpinGoal(IdlStruct, typename="nav2_msgs/action/Spin_Goal"):
    target_yaw: float32
    time_allowance: Duration


@dataclass
class SpinSendGoalRequest(IdlStruct, typename="nav2_msgs/action/Spin_SendGoal_Request"):
    goal_id: UUID
    goal: SpinGoal


@dataclass
class SpinResult(IdlStruct, typename="nav2_msgs/action/Spin_Result"):
    total_elapsed_time: Duration
    error_code: uint16
    error_msg: str


@dataclass
class SpinGetResultResponse(IdlStruct, typename="nav2_msgs/action/Spin_GetResult_Response"):
    status: int8
    result: SpinResult


@dataclass
class SpinFeedback(IdlStruct, typename="nav2_msgs/action/Spin_Feedback"):
    angular_distance_traveled: float32


@dataclass
class SpinFeedbackMessage(IdlStruct, typename="nav2_msgs/action/Spin_FeedbackMessage"):
    goal_id: UUID
    feedback: SpinFeedback


def test_spin_messages_serialized_by_pycdr2(codec: RosCodec) -> None:
    goal = SpinSendGoalRequest(
        goal_id=UUID(uuid=list(range(16))),
        goal=SpinGoal(target_yaw=-1.5, time_allowance=Duration(sec=10, nanosec=5)),
    ).serialize()
    msg = codec.decode(goal, SPIN_SEND_GOAL_REQUEST)
    assert (msg.goal.target_yaw, stamp_to_seconds(msg.goal.time_allowance)) == (
        -1.5,
        pytest.approx(10.0, abs=1e-8),
    )
    assert codec.encode(msg) == goal
    result = SpinGetResultResponse(
        status=6,
        result=SpinResult(
            total_elapsed_time=Duration(sec=3, nanosec=0), error_code=701, error_msg="late"
        ),
    ).serialize()
    msg = codec.decode(result, SPIN_GET_RESULT_RESPONSE)
    assert (msg.status, msg.result.error_code, msg.result.error_msg) == (6, 701, "late")
    assert codec.encode(msg) == result
    feedback = SpinFeedbackMessage(
        goal_id=UUID(uuid=[9] * 16), feedback=SpinFeedback(angular_distance_traveled=0.75)
    ).serialize()
    msg = codec.decode(feedback, SPIN_FEEDBACK_MESSAGE)
    assert msg.feedback.angular_distance_traveled == 0.75
    assert codec.encode(msg) == feedback


def test_humble_spin_result_has_no_error_code() -> None:
    humble = RosCodec(RosDistro.HUMBLE)
    fields = [name for name, _ in humble.store.fielddefs[f"{SPIN}_Result"][1]]
    assert fields == ["total_elapsed_time"]
    assert spin_error_text(int(SpinError.TIMEOUT)) == (
        "the spin ran out of its time allowance (Nav2 Spin error 701 TIMEOUT)"
    )
    assert spin_error_text(0) is None


# ---- images, conversions, errors


def test_rgb_and_bgr_images_round_trip(codec: RosCodec) -> None:
    pixels = np.random.default_rng(1).integers(0, 255, (4, 5, 3), dtype=np.uint8)
    raw = codec.encode(rgb_image(codec, pixels, seconds_to_stamp(1.5), "cam"))
    assert np.array_equal(image_to_array(codec.decode(raw, IMAGE)), pixels)
    bgr = codec.build(
        IMAGE,
        {
            "height": 4,
            "width": 5,
            "encoding": "bgr8",
            "step": 16,  # padded rows, as some drivers send
            "data": np.pad(pixels[:, :, ::-1].reshape(4, 15), ((0, 0), (0, 1))).reshape(-1),
        },
    )
    assert np.array_equal(image_to_array(bgr), pixels)


@pytest.mark.parametrize("encoding", ["16UC1", "32FC1"])
def test_depth_images_round_trip(codec: RosCodec, encoding: str) -> None:
    depth = np.array([[0.0, 1.234], [5.5, 0.0]], dtype=np.float32)
    msg = depth_image(codec, depth, seconds_to_stamp(2.0), "cam", encoding)
    out = image_to_array(codec.decode(codec.encode(msg), IMAGE))
    assert out == pytest.approx(depth, abs=1e-3)


def test_crops_keep_the_bytes_header_and_encoding(codec: RosCodec) -> None:
    pixels = np.random.default_rng(2).integers(0, 255, (4, 5, 3), dtype=np.uint8)
    padded = codec.build(
        IMAGE,
        {
            "header": {"stamp": {"sec": 3, "nanosec": 4}, "frame_id": "cam"},
            "height": 4,
            "width": 5,
            "encoding": "bgr8",
            "step": 16,
            "data": np.pad(pixels[:, :, ::-1].reshape(4, 15), ((0, 0), (0, 1))).reshape(-1),
        },
    )
    crop = codec.decode(crop_image(codec.encode(padded), (1, 2, 4, 4)), IMAGE)
    assert (crop.width, crop.height, crop.step, crop.encoding) == (3, 2, 9, "bgr8")
    assert (crop.header.stamp.sec, crop.header.stamp.nanosec, crop.header.frame_id) == (3, 4, "cam")
    assert np.array_equal(image_to_array(crop), pixels[2:4, 1:4])
    depth = np.array([[0.0, 1.234, 2.0], [5.5, 0.0, 7.0]], dtype=np.float32)
    cdr = codec.encode(depth_image(codec, depth, seconds_to_stamp(2.0), "cam", "16UC1"))
    crop = codec.decode(crop_image(cdr, (1, 0, 3, 2)), IMAGE)
    assert image_to_array(crop) == pytest.approx(depth[:, 1:], abs=1e-3)
    for region in ((0, 0, 0, 1), (2, 0, 1, 2), (0, 0, 4, 2), (-1, 0, 2, 2)):
        with pytest.raises(ValueError, match="not inside the 3x2 image"):
            crop_image(cdr, region)
    # CycloneDDS's padding count in the encapsulation options does not carry over to a crop.
    padded_cdr = cdr[:2] + b"\x00\x02" + cdr[4:]
    assert crop_image(padded_cdr, (1, 0, 3, 2)) == crop_image(cdr, (1, 0, 3, 2))
    assert crop_image(padded_cdr, (1, 0, 3, 2))[:4] == b"\x00\x01\x00\x00"


@settings(max_examples=150, deadline=None)
@given(
    encoding=st.sampled_from(["rgb8", "bgr8", "rgba8", "mono8", "16UC1", "32FC1"]),
    frame_id=st.text(alphabet="abc_/0", max_size=9),  # every length mod 4: every alignment
    size=st.tuples(st.integers(1, 6), st.integers(1, 6)),
    padding=st.integers(0, 5),
    corners=st.tuples(*[st.floats(0, 1)] * 4),
    little_endian=st.booleans(),
    seed=st.integers(0, 2**16),
)
def test_a_crop_is_the_message_rosbags_would_build(
    encoding: str,
    frame_id: str,
    size: tuple[int, int],
    padding: int,
    corners: tuple[float, float, float, float],
    little_endian: bool,
    seed: int,
) -> None:
    codec = RosCodec()
    width, height = size
    pixel = {"rgb8": 3, "bgr8": 3, "rgba8": 4, "mono8": 1, "16UC1": 2, "32FC1": 4}[encoding]
    step = width * pixel + padding
    data = np.random.default_rng(seed).integers(0, 255, step * height, dtype=np.uint8)
    image = codec.build(
        IMAGE,
        {
            "header": {"stamp": {"sec": 7, "nanosec": 9}, "frame_id": frame_id},
            "height": height,
            "width": width,
            "encoding": encoding,
            "is_bigendian": int(not little_endian),
            "step": step,
            "data": data,
        },
    )
    cdr = bytes(codec.store.serialize_cdr(image, IMAGE, little_endian=little_endian))
    a, b, c, d = corners
    col0, col1 = sorted((int(a * width), int(b * width)))
    row0, row1 = sorted((int(c * height), int(d * height)))
    col1, row1 = max(col1, col0 + 1), max(row1, row0 + 1)
    if col1 > width or row1 > height:
        with pytest.raises(ValueError, match="not inside"):
            crop_image(cdr, (col0, row0, col1, row1))
        return
    rows = data.reshape(height, step)[row0:row1, col0 * pixel : col1 * pixel]
    expected = codec.build(
        IMAGE,
        {
            "header": {"stamp": {"sec": 7, "nanosec": 9}, "frame_id": frame_id},
            "height": row1 - row0,
            "width": col1 - col0,
            "encoding": encoding,
            "is_bigendian": int(not little_endian),
            "step": (col1 - col0) * pixel,
            "data": np.ascontiguousarray(rows).reshape(-1),
        },
    )
    wanted = bytes(codec.store.serialize_cdr(expected, IMAGE, little_endian=little_endian))
    assert crop_image(cdr, (col0, row0, col1, row1)) == wanted


@pytest.mark.parametrize(
    ("mangle", "message"),
    [
        (lambda cdr: b"\x00\x07" + cdr[2:], "not CDR"),
        (lambda cdr: cdr[:3], "not CDR"),
        (lambda cdr: cdr[:20], "cannot decode"),
        (lambda cdr: cdr[:-1], "data bytes announced"),
    ],
)
def test_crop_refuses_what_is_not_an_image(
    codec: RosCodec, mangle: Callable[[bytes], bytes], message: str
) -> None:
    depth = np.ones((2, 3), dtype=np.float32)
    cdr = codec.encode(depth_image(codec, depth, seconds_to_stamp(2.0), "cam", "16UC1"))
    with pytest.raises(ValueError, match=message):
        crop_image(mangle(cdr), (0, 0, 1, 1))


def test_short_image_data_is_a_clear_error(codec: RosCodec) -> None:
    msg = codec.build(
        IMAGE, {"height": 4, "width": 4, "encoding": "rgb8", "step": 12, "data": [0] * 10}
    )
    with pytest.raises(ValueError, match="does not fit"):
        image_to_array(msg)
    msg = codec.build(IMAGE, {"height": 1, "width": 1, "encoding": "yuv422", "step": 2})
    with pytest.raises(ValueError, match="unsupported image encoding"):
        image_to_array(msg)


def test_garbage_cdr_is_a_value_error(codec: RosCodec) -> None:
    with pytest.raises(ValueError, match="cannot decode"):
        codec.decode(b"\x00\x01\x00\x00\x05", IMAGE)


def test_build_rejects_unknown_fields(codec: RosCodec) -> None:
    with pytest.raises(ValueError, match="no fields"):
        codec.build(IMAGE, {"widht": 3})


def test_stamps_and_yaw() -> None:
    assert seconds_to_stamp(12.25) == {"sec": 12, "nanosec": 250_000_000}
    q = yaw_to_quaternion(2.0)
    assert quaternion_to_yaw(q) == pytest.approx(2.0)


def test_tf_message_round_trip(codec: RosCodec) -> None:
    from shared.messages import Point3, Transform

    t = Transform(
        parent_frame="odom",
        child_frame="base_link",
        translation=Point3(x=1.0, y=2.0, z=0.0),
        rotation=yaw_to_quaternion(0.3),
    )
    raw = codec.encode(tf_message(codec, [(seconds_to_stamp(5.5), t)]))
    [(stamp, back)] = transforms_from_tf(codec.decode(raw, TF_MESSAGE))
    assert stamp == 5.5
    assert back == t


def _encoded(fmt: str, width: int, height: int, **options: object) -> bytes:
    pixels = np.random.default_rng(width).integers(0, 255, (height, width, 3), dtype=np.uint8)
    buffer = io.BytesIO()
    PilImage.fromarray(pixels).save(buffer, format=fmt, **options)
    return buffer.getvalue()


@pytest.mark.parametrize(
    ("data", "expected"),
    [
        (_encoded("JPEG", 64, 48), ("jpeg", 64, 48)),
        (_encoded("JPEG", 33, 7, progressive=True), ("jpeg", 33, 7)),  # SOF2
        (_encoded("JPEG", 20, 10, exif=b"Exif\x00\x00" + b"\x00" * 64), ("jpeg", 20, 10)),
        (_encoded("PNG", 640, 480), ("png", 640, 480)),
    ],
)
def test_encoded_images_tell_their_size_from_the_header(
    data: bytes, expected: tuple[str, int, int]
) -> None:
    assert encoded_size(data) == expected
    assert encoded_size(memoryview(data)) == expected


@pytest.mark.parametrize(
    ("data", "message"),
    [
        (b"", "neither JPEG nor PNG"),
        (b"GIF89a....", "neither JPEG nor PNG"),
        (b"\xff\xd8\xff\xd9", "without a frame header"),
        (_encoded("JPEG", 8, 8)[:20], "without a frame header"),
        (b"\xff\xd8\x00\x00\x00\x00", "broken marker"),
        (b"\x89PNG\r\n\x1a\n\x00\x00\x00\rIHDX" + b"\x00" * 8, "IHDR"),
        (b"\x89PNG\r\n\x1a\n\x00\x00\x00\rIHDR" + b"\x00" * 8, "a PNG of 0x0"),
    ],
)
def test_what_is_not_an_encoded_image_is_refused(data: bytes, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        encoded_size(data)


@pytest.mark.parametrize(
    "fmt", ["rgb8; jpeg compressed bgr8", "bgr8; png compressed bgr8", "jpeg", "png", ""]
)
def test_colour_formats_pass(fmt: str) -> None:
    check_colour_format(fmt)


@pytest.mark.parametrize(
    "fmt",
    ["16UC1; compressedDepth png", "32FC1; compressedDepth rvl", "16UC1; png compressed mono16"],
)
def test_depth_formats_are_refused(fmt: str) -> None:
    with pytest.raises(ValueError, match="is a depth image"):
        check_colour_format(fmt)


def test_compressed_images_round_trip(codec: RosCodec) -> None:
    jpeg = _encoded("JPEG", 16, 8)
    msg = compressed_image(
        codec, jpeg, "rgb8; jpeg compressed bgr8", {"sec": 1, "nanosec": 2}, "cam"
    )
    back = codec.decode(codec.encode(msg), COMPRESSED_IMAGE)
    assert back.format == "rgb8; jpeg compressed bgr8" and back.header.frame_id == "cam"
    assert bytes(back.data) == jpeg


def test_the_compressed_colour_topic_is_image_transports_sibling() -> None:
    assert RobotConfig(name="b").color_topic == "/camera/color/image_raw"
    compressed = RobotConfig(name="b", color_compressed=True)
    assert compressed.color_topic == "/camera/color/image_raw/compressed"


_frames = st.text(alphabet="ab/_9", max_size=7)  # every length mod 4 and 8: every alignment
_finite = st.floats(allow_nan=False, allow_infinity=False, width=64)


@settings(max_examples=150, deadline=None)
@given(
    transforms=st.lists(
        st.tuples(
            st.integers(0, 2**31 - 1),
            st.integers(0, 999_999_999),
            _frames,
            _frames,
            st.tuples(_finite, _finite, _finite),
            st.tuples(_finite, _finite, _finite, _finite),
        ),
        max_size=4,
    ),
    little_endian=st.booleans(),
)
def test_read_tf_agrees_with_rosbags(
    transforms: list[
        tuple[int, int, str, str, tuple[float, float, float], tuple[float, float, float, float]]
    ],
    little_endian: bool,
) -> None:
    codec = RosCodec()
    message = codec.build(
        TF_MESSAGE,
        {
            "transforms": [
                {
                    "header": {"stamp": {"sec": sec, "nanosec": ns}, "frame_id": parent},
                    "child_frame_id": child,
                    "transform": {
                        "translation": dict(zip("xyz", t, strict=True)),
                        "rotation": dict(zip("xyzw", q, strict=True)),
                    },
                }
                for sec, ns, parent, child, t, q in transforms
            ]
        },
    )
    cdr = bytes(codec.store.serialize_cdr(message, TF_MESSAGE, little_endian=little_endian))
    expected = [
        (
            stamp,
            t.parent_frame,
            t.child_frame,
            (t.translation.x, t.translation.y, t.translation.z),
            (t.rotation.x, t.rotation.y, t.rotation.z, t.rotation.w),
        )
        for stamp, t in transforms_from_tf(codec.decode(cdr, TF_MESSAGE))
    ]
    assert read_tf(cdr) == expected
    # Every truncation that drops more than the final alignment is refused.
    for cut in range(4, len(cdr) - 3, 7):
        with pytest.raises(ValueError, match="TFMessage"):
            read_tf(cdr[:cut])


def test_read_tf_refuses_what_is_not_a_tf_message() -> None:
    for data in (b"", b"\x00\x07\x00\x00\x01\x00\x00\x00", b"\x00\x01\x00\x00\xff\xff\xff\x7f"):
        with pytest.raises(ValueError, match="TFMessage"):
            read_tf(data)


_goal_statuses = st.lists(
    st.tuples(
        st.binary(min_size=16, max_size=16),
        st.integers(-(2**31), 2**31 - 1),
        st.integers(0, 2**32 - 1),
        st.integers(-128, 127),
    ),
    max_size=6,
)


def _status_message(codec: RosCodec, statuses: list[tuple[bytes, int, int, int]]) -> object:
    return codec.build(
        GOAL_STATUS_ARRAY,
        {
            "status_list": [
                {
                    "goal_info": {
                        "goal_id": {"uuid": np.frombuffer(gid, dtype=np.uint8)},
                        "stamp": {"sec": sec, "nanosec": ns},
                    },
                    "status": status,
                }
                for gid, sec, ns, status in statuses
            ]
        },
    )


@settings(max_examples=150, deadline=None)
@given(statuses=_goal_statuses, little_endian=st.booleans())
def test_goal_status_array_cdr_agrees_with_rosbags(
    statuses: list[tuple[bytes, int, int, int]], little_endian: bool
) -> None:
    codec = RosCodec()
    message = _status_message(codec, statuses)
    # Written byte for byte as rosbags writes it (little-endian, as every ROS 2 host here).
    assert goal_status_array(statuses) == codec.encode(message)
    cdr = bytes(codec.store.serialize_cdr(message, GOAL_STATUS_ARRAY, little_endian=little_endian))
    assert read_goal_statuses(cdr) == statuses
    for cut in range(4, len(cdr) - 3, 5):
        with pytest.raises(ValueError, match="GoalStatusArray"):
            read_goal_statuses(cdr[:cut])


def test_goal_status_cdr_refuses_what_is_not_a_status_array() -> None:
    for data in (b"", b"\x00\x07\x00\x00\x01\x00\x00\x00", b"\x00\x01\x00\x00\xff\xff\xff\x7f"):
        with pytest.raises(ValueError, match="GoalStatusArray"):
            read_goal_statuses(data)
    with pytest.raises(ValueError, match="16 bytes"):
        goal_status_array([(b"short", 0, 0, 1)])
