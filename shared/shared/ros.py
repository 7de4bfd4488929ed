"""ROS 2 CDR codecs through ``rosbags``, and conversions between ROS messages and our models.

Payloads are plain CDR with the 4-byte encapsulation header, exactly what zenoh-bridge-ros2dds
puts on its keys. ``nav2_msgs/action/NavigateToPose``, ``nav2_msgs/action/Spin`` and
``action_msgs/srv/CancelGoal`` are registered from the ``.action`` / ``.srv`` text kept in
``ros_defs/``; everything else comes from rosbags' own store for the distro.
"""

from __future__ import annotations

import math
import struct
import time
from collections.abc import Iterable
from enum import IntEnum
from functools import cache
from importlib import resources
from typing import Any

import numpy as np
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

from shared.messages import CameraIntrinsics, Point3, Pose2D, Quaternion, Transform
from shared.settings import RosDistro

IMAGE = "sensor_msgs/msg/Image"
COMPRESSED_IMAGE = "sensor_msgs/msg/CompressedImage"
CAMERA_INFO = "sensor_msgs/msg/CameraInfo"
TF_MESSAGE = "tf2_msgs/msg/TFMessage"
OCCUPANCY_GRID = "nav_msgs/msg/OccupancyGrid"
PATH = "nav_msgs/msg/Path"
GOAL_STATUS_ARRAY = "action_msgs/msg/GoalStatusArray"
NTP = "nav2_msgs/action/NavigateToPose"
NTP_SEND_GOAL_REQUEST = f"{NTP}_SendGoal_Request"
NTP_SEND_GOAL_RESPONSE = f"{NTP}_SendGoal_Response"
NTP_GET_RESULT_REQUEST = f"{NTP}_GetResult_Request"
NTP_GET_RESULT_RESPONSE = f"{NTP}_GetResult_Response"
NTP_FEEDBACK_MESSAGE = f"{NTP}_FeedbackMessage"
SPIN = "nav2_msgs/action/Spin"
SPIN_SEND_GOAL_REQUEST = f"{SPIN}_SendGoal_Request"
SPIN_SEND_GOAL_RESPONSE = f"{SPIN}_SendGoal_Response"
SPIN_GET_RESULT_REQUEST = f"{SPIN}_GetResult_Request"
SPIN_GET_RESULT_RESPONSE = f"{SPIN}_GetResult_Response"
SPIN_FEEDBACK_MESSAGE = f"{SPIN}_FeedbackMessage"
# rosbags files `…/srv/…` names oddly; the wire bytes do not carry the name, so `msg` is safe.
CANCEL_GOAL_REQUEST = "action_msgs/msg/CancelGoal_Request"
CANCEL_GOAL_RESPONSE = "action_msgs/msg/CancelGoal_Response"

_STORES = {RosDistro.HUMBLE: Stores.ROS2_HUMBLE, RosDistro.JAZZY: Stores.ROS2_JAZZY}


class GoalStatus(IntEnum):
    """``action_msgs/msg/GoalStatus`` status values."""

    UNKNOWN = 0
    ACCEPTED = 1
    EXECUTING = 2
    CANCELING = 3
    SUCCEEDED = 4
    CANCELED = 5
    ABORTED = 6

    @property
    def terminal(self) -> bool:
        """Whether the goal has ended."""
        return self in TERMINAL_STATUSES


TERMINAL_STATUSES = frozenset({GoalStatus.SUCCEEDED, GoalStatus.CANCELED, GoalStatus.ABORTED})


class CancelReturn(IntEnum):
    """``action_msgs/srv/CancelGoal`` return codes."""

    ERROR_NONE = 0
    ERROR_REJECTED = 1
    ERROR_UNKNOWN_GOAL_ID = 2
    ERROR_GOAL_TERMINATED = 3


class Nav2Error(IntEnum):
    """Error codes a Nav2 ``NavigateToPose`` result carries (Jazzy and Kilted).

    Nav2's BT navigator reports the lowest non-zero code of its failing tasks: FollowPath's
    1xx and ComputePathToPose's 2xx (``nav2_msgs/action/FollowPath.action`` and
    ``ComputePathToPose.action``, navigation2 branches ``jazzy`` and ``kilted``); Kilted adds
    NavigateToPose's own 9xxx. Prefixes keep names unique where the actions share one (their
    ``.action`` name is what :func:`nav2_error_text` prints).
    """

    NONE = 0
    CONTROLLER_UNKNOWN = 100
    INVALID_CONTROLLER = 101
    CONTROLLER_TF_ERROR = 102
    INVALID_PATH = 103
    PATIENCE_EXCEEDED = 104
    FAILED_TO_MAKE_PROGRESS = 105
    NO_VALID_CONTROL = 106
    CONTROLLER_TIMED_OUT = 107
    PLANNER_UNKNOWN = 200
    INVALID_PLANNER = 201
    PLANNER_TF_ERROR = 202
    START_OUTSIDE_MAP = 203
    GOAL_OUTSIDE_MAP = 204
    START_OCCUPIED = 205
    GOAL_OCCUPIED = 206
    PLANNER_TIMEOUT = 207
    NO_VALID_PATH = 208
    UNKNOWN = 9000
    FAILED_TO_LOAD_BEHAVIOR_TREE = 9001
    TF_ERROR = 9002
    TIMEOUT = 9003


_NAV2_ERROR_TEXT: dict[int, tuple[str, str]] = {
    Nav2Error.CONTROLLER_UNKNOWN: ("UNKNOWN", "the path follower failed"),
    Nav2Error.INVALID_CONTROLLER: ("INVALID_CONTROLLER", "the requested controller does not exist"),
    Nav2Error.CONTROLLER_TF_ERROR: ("TF_ERROR", "the path follower could not transform the path"),
    Nav2Error.INVALID_PATH: ("INVALID_PATH", "the planned path was invalid"),
    Nav2Error.PATIENCE_EXCEEDED: ("PATIENCE_EXCEEDED", "the path follower ran out of patience"),
    Nav2Error.FAILED_TO_MAKE_PROGRESS: (
        "FAILED_TO_MAKE_PROGRESS",
        "the robot stopped making progress",
    ),
    Nav2Error.NO_VALID_CONTROL: ("NO_VALID_CONTROL", "no safe motion was found"),
    Nav2Error.CONTROLLER_TIMED_OUT: ("CONTROLLER_TIMED_OUT", "the path follower timed out"),
    Nav2Error.PLANNER_UNKNOWN: ("UNKNOWN", "the planner failed"),
    Nav2Error.INVALID_PLANNER: ("INVALID_PLANNER", "the requested planner does not exist"),
    Nav2Error.PLANNER_TF_ERROR: ("TF_ERROR", "the planner could not place the robot or the goal"),
    Nav2Error.START_OUTSIDE_MAP: ("START_OUTSIDE_MAP", "the robot is outside the map"),
    Nav2Error.GOAL_OUTSIDE_MAP: ("GOAL_OUTSIDE_MAP", "the goal is outside the map"),
    Nav2Error.START_OCCUPIED: ("START_OCCUPIED", "the robot is inside an obstacle"),
    Nav2Error.GOAL_OCCUPIED: ("GOAL_OCCUPIED", "the goal is inside an obstacle"),
    Nav2Error.PLANNER_TIMEOUT: ("TIMEOUT", "planning took too long"),
    Nav2Error.NO_VALID_PATH: ("NO_VALID_PATH", "no path leads to the goal"),
    Nav2Error.UNKNOWN: ("UNKNOWN", "navigation failed"),
    Nav2Error.FAILED_TO_LOAD_BEHAVIOR_TREE: (
        "FAILED_TO_LOAD_BEHAVIOR_TREE",
        "the behavior tree could not be loaded",
    ),
    Nav2Error.TF_ERROR: ("TF_ERROR", "the goal could not be placed in the map"),
    Nav2Error.TIMEOUT: ("TIMEOUT", "navigation timed out"),
}


class SpinError(IntEnum):
    """Error codes a Nav2 ``Spin`` result carries (Jazzy; Humble's result has none)."""

    NONE = 0
    UNKNOWN = 700
    TIMEOUT = 701
    TF_ERROR = 702
    COLLISION_AHEAD = 703


_SPIN_ERROR_TEXT: dict[int, str] = {
    SpinError.UNKNOWN: "the spin failed",
    SpinError.TIMEOUT: "the spin ran out of its time allowance",
    SpinError.TF_ERROR: "the spin could not read the robot's heading",
    SpinError.COLLISION_AHEAD: "turning further would collide",
}


def spin_error_text(code: int) -> str | None:
    """Explain a Nav2 Spin error code in words, with its number and name (None: 0 or unknown)."""
    meaning = _SPIN_ERROR_TEXT.get(code)
    if meaning is None:
        return None
    return f"{meaning} (Nav2 Spin error {code} {SpinError(code).name})"


def nav2_error_text(code: int) -> str | None:
    """Explain a Nav2 error code in words, with its number and name (None: 0 or not Nav2's)."""
    known = _NAV2_ERROR_TEXT.get(code)
    if known is None:
        return None
    name, meaning = known
    return f"{meaning} (Nav2 error {code} {name})"


def _definition(path: str) -> str:
    return resources.files("shared").joinpath("ros_defs", path).read_text()


def _split(text: str) -> list[str]:
    return [part.strip("\n") for part in text.split("\n---")]


def _action_types(name: str, text: str) -> dict[str, Any]:
    """Expand an ``.action`` into the messages ROS 2 generates for it."""
    goal, result, feedback = _split(text)
    msgs = {
        f"{name}_Goal": goal,
        f"{name}_Result": result,
        f"{name}_Feedback": feedback,
        f"{name}_SendGoal_Request": f"unique_identifier_msgs/UUID goal_id\n{name}_Goal goal",
        f"{name}_SendGoal_Response": "bool accepted\nbuiltin_interfaces/Time stamp",
        f"{name}_GetResult_Request": "unique_identifier_msgs/UUID goal_id",
        f"{name}_GetResult_Response": f"int8 status\n{name}_Result result",
        f"{name}_FeedbackMessage": f"unique_identifier_msgs/UUID goal_id\n{name}_Feedback feedback",
    }
    types: dict[str, Any] = {}
    for msg_name, msg_text in msgs.items():
        types.update(get_types_from_msg(msg_text, msg_name))
    return types


def _service_types(name: str, text: str) -> dict[str, Any]:
    request, response = _split(text)
    types: dict[str, Any] = {}
    types.update(get_types_from_msg(request, f"{name}_Request"))
    types.update(get_types_from_msg(response, f"{name}_Response"))
    return types


@cache
def typestore(distro: RosDistro = RosDistro.JAZZY) -> Typestore:
    """Return the typestore of ``distro`` with our action and service types registered."""
    store = get_typestore(_STORES[distro])
    types = _action_types(NTP, _definition(f"nav2_msgs/action/NavigateToPose.{distro}.action"))
    types.update(_action_types(SPIN, _definition(f"nav2_msgs/action/Spin.{distro}.action")))
    types.update(
        _service_types("action_msgs/msg/CancelGoal", _definition("action_msgs/srv/CancelGoal.srv"))
    )
    store.register(types)
    return store


class RosCodec:
    """Encode, decode and build ROS 2 messages of one distro."""

    def __init__(self, distro: RosDistro = RosDistro.JAZZY) -> None:
        self.distro = distro
        self.store = typestore(distro)

    def encode(self, message: Any) -> bytes:
        """Serialize a rosbags message to CDR (little endian, with encapsulation header)."""
        return bytes(self.store.serialize_cdr(message, message.__msgtype__))

    def decode(self, data: bytes | memoryview, typename: str) -> Any:
        """Deserialize CDR bytes as ``typename``; raise ``ValueError`` when they do not fit.

        Arrays in the message are read-only views of ``data``, not copies.
        """
        try:
            # rosbags slices off the encapsulation header: on bytes that copies the whole
            # message (an image's pixels, at 30 Hz), on a memoryview it is free.
            return self.store.deserialize_cdr(memoryview(data), typename)
        except Exception as exc:  # rosbags raises assorted errors on short or garbled data
            raise ValueError(f"cannot decode {typename}: {exc}") from exc

    def build(self, typename: str, values: dict[str, Any]) -> Any:
        """Build a message from nested plain values (dicts, lists, numbers, strings)."""
        unknown = set(values) - {name for name, _ in self.store.fielddefs[typename][1]}
        if unknown:
            raise ValueError(f"{typename} has no fields {sorted(unknown)}")
        kwargs = {
            name: self._value(kind, detail, values.get(name))
            for name, (kind, detail) in self.store.fielddefs[typename][1]
        }
        return self.store.types[typename](**kwargs)

    def _value(self, kind: int, detail: Any, value: Any) -> Any:
        # rosbags Nodetype: 1 BASE, 2 NAME, 3 ARRAY, 4 SEQUENCE
        if kind == 2:
            return self.build(detail, value or {})
        if kind in (3, 4):
            (inner_kind, inner), size = detail
            if value is None:
                value = [] if kind == 4 else [None] * size
            if inner_kind == 2:
                return [self.build(inner, v or {}) for v in value]
            dtype = _NUMPY.get(inner[0])
            if dtype is not None and isinstance(value, np.ndarray) and value.dtype != object:
                # Image data: a per-element loop would cost ~100 ms per 640x480 frame.
                return np.ascontiguousarray(value, dtype=dtype).reshape(-1)
            if dtype is not None:
                return np.asarray([_default(inner) if v is None else v for v in value], dtype=dtype)
            return [_default(inner) if v is None else v for v in value]
        return value if value is not None else _default(detail)

    def to_plain(self, message: Any) -> Any:
        """Convert a message to nested plain values (the inverse of :meth:`build`)."""
        if hasattr(message, "__msgtype__"):
            return {
                name: self.to_plain(getattr(message, name))
                for name, _ in self.store.fielddefs[message.__msgtype__][1]
            }
        if isinstance(message, np.ndarray):
            return message.tolist()
        if isinstance(message, list):
            return [self.to_plain(v) for v in message]
        return message


_NUMPY = {
    "bool": np.bool_,
    "int8": np.int8,
    "uint8": np.uint8,
    "byte": np.uint8,
    "char": np.uint8,
    "int16": np.int16,
    "uint16": np.uint16,
    "int32": np.int32,
    "uint32": np.uint32,
    "int64": np.int64,
    "uint64": np.uint64,
    "float32": np.float32,
    "float64": np.float64,
}


def _default(detail: Any) -> Any:
    base = detail[0]
    if base == "string":
        return ""
    if base == "bool":
        return False
    if base in ("float32", "float64"):
        return 0.0
    return 0


# ---------------------------------------------------------------- time


def stamp_to_seconds(stamp: Any) -> float:
    """Convert a ``builtin_interfaces/Time`` (or Duration) to float seconds."""
    return float(stamp.sec) + float(stamp.nanosec) * 1e-9


def seconds_to_stamp(seconds: float) -> dict[str, int]:
    """Convert float seconds to plain ``{sec, nanosec}`` values."""
    sec = math.floor(seconds)
    nanosec = min(int(round((seconds - sec) * 1e9)), 999_999_999)
    return {"sec": int(sec), "nanosec": nanosec}


def now_stamp() -> dict[str, int]:
    """Return wall-clock time as plain ``{sec, nanosec}`` values."""
    return seconds_to_stamp(time.time())


# ---------------------------------------------------------------- images

_CHANNELS = {"rgb8": 3, "bgr8": 3, "rgba8": 4, "bgra8": 4, "mono8": 1, "16UC1": 1, "32FC1": 1}
_DTYPES: dict[str, np.dtype[Any]] = {"16UC1": np.dtype("<u2"), "32FC1": np.dtype("<f4")}


def image_to_array(image: Any) -> np.ndarray:
    """Return an Image's pixels: H×W×3 uint8 RGB for colour, H×W metres (float32) for depth.

    Depth in 16UC1 is millimetres; 0 stays 0 (invalid). Raises ``ValueError`` on an encoding we
    do not read or on data that does not fit its declared size.
    """
    encoding = str(image.encoding)
    if encoding not in _CHANNELS:
        raise ValueError(f"unsupported image encoding {encoding!r}")
    height, width, step = int(image.height), int(image.width), int(image.step)
    dtype: np.dtype[Any] = _DTYPES.get(encoding, np.dtype(np.uint8))
    if image.is_bigendian:
        dtype = dtype.newbyteorder(">")
    channels = _CHANNELS[encoding]
    row_bytes = width * channels * dtype.itemsize
    data = np.asarray(image.data, dtype=np.uint8)
    if height <= 0 or width <= 0 or step < row_bytes or data.size < step * height:
        raise ValueError(
            f"image data of {data.size} bytes does not fit {width}x{height} {encoding} step {step}"
        )
    rows = data[: step * height].reshape(height, step)[:, :row_bytes]
    pixels = np.ascontiguousarray(rows).view(dtype).reshape(height, width, channels)
    if encoding == "16UC1":
        return np.asarray(pixels[:, :, 0], dtype=np.float32) / np.float32(1000.0)
    if encoding == "32FC1":
        return np.asarray(pixels[:, :, 0], dtype=np.float32)
    if encoding == "mono8":
        return np.repeat(pixels, 3, axis=2)
    if encoding.startswith("bgr"):
        pixels = pixels[:, :, 2::-1]
    return np.ascontiguousarray(pixels[:, :, :3])


def crop_image(cdr: bytes | memoryview, region: tuple[int, int, int, int]) -> bytes:
    """Return the pixels ``[col0, col1) x [row0, row1)`` of an Image (CDR in, CDR out).

    Same header, encoding and byte order; ``step`` becomes the crop's row size. The message is
    read and written directly (no message objects: the coordinator crops every request's depth
    image, and rosbags' decode and build took most of that time). Raises ``ValueError`` on bytes
    that are not an Image, an encoding we do not read, data shorter than its size, or a region
    that is empty or not inside the image.
    """
    view = memoryview(cdr).cast("B")
    body, endian = _cdr_body(view, IMAGE, min_size=4)
    try:
        frame_end = _cdr_string_end(body, 8, endian)  # after stamp (sec, nanosec)
        size_at = _align4(frame_end)
        height, width = struct.unpack_from(endian + "II", body, size_at)
        encoding_end = _cdr_string_end(body, size_at + 8, endian)
        encoding = bytes(body[size_at + 12 : encoding_end]).rstrip(b"\0").decode()
        is_bigendian = body[encoding_end]
        step_at = _align4(encoding_end + 1)
        step, size = struct.unpack_from(endian + "II", body, step_at)
    except (struct.error, IndexError, UnicodeDecodeError) as exc:
        raise ValueError(f"cannot decode sensor_msgs/msg/Image: {exc}") from exc
    data = body[step_at + 8 : step_at + 8 + size]
    if len(data) < size:
        raise ValueError(f"cannot decode sensor_msgs/msg/Image: {size} data bytes announced")
    _check_end(body, step_at + 8 + size, IMAGE)
    col0, row0, col1, row1 = region
    if encoding not in _CHANNELS:
        raise ValueError(f"unsupported image encoding {encoding!r}")
    if not (0 <= col0 < col1 <= width and 0 <= row0 < row1 <= height):
        raise ValueError(f"region {region} is empty or not inside the {width}x{height} image")
    pixel = _CHANNELS[encoding] * _DTYPES.get(encoding, np.dtype(np.uint8)).itemsize
    if step < width * pixel or size < step * height:
        raise ValueError(
            f"image data of {size} bytes does not fit {width}x{height} {encoding} step {step}"
        )
    rows = np.frombuffer(data, dtype=np.uint8, count=step * height).reshape(height, step)
    crop = rows[row0:row1, col0 * pixel : col1 * pixel]
    crop_step = (col1 - col0) * pixel
    # The options half of the encapsulation header is zeroed, as rosbags writes it: CycloneDDS
    # keeps its trailing padding count there, which the crop's new length would make wrong.
    head = bytearray(view[:2]) + b"\x00\x00" + body[:frame_end]
    head += bytes(_align4(len(head) - 4) - (len(head) - 4))
    head += struct.pack(endian + "II", row1 - row0, col1 - col0)
    head += body[size_at + 8 : encoding_end]  # the encoding string, as it was
    head.append(is_bigendian)
    head += bytes(_align4(len(head) - 4) - (len(head) - 4))
    head += struct.pack(endian + "II", crop_step, crop.size)
    return bytes(head) + np.ascontiguousarray(crop).tobytes()


def _cdr_body(view: memoryview, typename: str, min_size: int = 8) -> tuple[memoryview, str]:
    """Return the CDR body after its encapsulation header and its struct byte order."""
    if len(view) < min_size or bytes(view[:2]) not in (b"\x00\x00", b"\x00\x01"):
        raise ValueError(f"cannot decode {typename}: not CDR")
    # CDR aligns relative to the end of the encapsulation header.
    return view[4:], "<" if view[1] else ">"


def _check_end(body: memoryview, at: int, typename: str) -> None:
    if at + 3 < len(body):  # as rosbags: at most the final alignment may follow
        raise ValueError(f"cannot decode {typename}: bytes after the message")


def _align4(offset: int) -> int:
    return (offset + 3) & ~3


def _cdr_string_end(body: memoryview, at: int, endian: str) -> int:
    """Return the offset just past the CDR string at ``at`` (uint32 length, then the bytes).

    The length counts a final NUL, as rosbags requires: without it a name lost its last
    character unnoticed.
    """
    length: int = struct.unpack_from(endian + "I", body, at)[0]
    end = at + 4 + length
    if end > len(body):
        raise IndexError(f"a string of {length} bytes runs past the message")
    if length == 0 or body[end - 1] != 0:
        raise IndexError(f"the string at byte {at} has no terminating NUL")
    return end


def compressed_image(
    codec: RosCodec, data: bytes, fmt: str, stamp: dict[str, int], frame_id: str
) -> Any:
    """Build a CompressedImage (``fmt`` as image_transport writes it, e.g. ``rgb8; jpeg …``)."""
    return codec.build(
        COMPRESSED_IMAGE,
        {
            "header": {"stamp": stamp, "frame_id": frame_id},
            "format": fmt,
            "data": np.frombuffer(data, dtype=np.uint8),
        },
    )


def check_colour_format(fmt: str) -> None:
    """Raise ``ValueError`` if a CompressedImage ``format`` says it holds depth, not colour.

    image_transport writes ``"<source encoding>; <codec> compressed <encoding>"`` (plugin
    ``compressed``) or ``"<source encoding>; compressedDepth <codec>"``; a bare ``jpeg`` or
    ``png`` names no source and passes.
    """
    source = fmt.split(";", 1)[0].strip() if ";" in fmt else ""
    if "compresseddepth" in fmt.lower() or source in _DEPTH_SOURCES:
        raise ValueError(f"format {fmt!r} is a depth image; the VLM needs the colour image")


_DEPTH_SOURCES = frozenset({"16UC1", "32FC1", "mono16", "16SC1", "32SC1", "64FC1"})
_JPEG_FRAME_MARKERS = frozenset(range(0xC0, 0xD0)) - {0xC4, 0xC8, 0xCC}
"""SOF0–SOF15: the markers whose segment gives the image size (not DHT, JPG or DAC)."""


def encoded_size(data: bytes | memoryview) -> tuple[str, int, int]:
    """Return ``("jpeg" | "png", width, height)`` of an encoded image, from its header only.

    Raises ``ValueError`` on anything else, or on a header that names no size.
    """
    view = memoryview(data).cast("B")
    if bytes(view[:8]) == b"\x89PNG\r\n\x1a\n":
        if len(view) < 24 or bytes(view[12:16]) != b"IHDR":
            raise ValueError("a PNG without its IHDR header")
        width, height = struct.unpack_from(">II", view, 16)
        if width == 0 or height == 0:
            raise ValueError(f"a PNG of {width}x{height} pixels")
        return "png", width, height
    if bytes(view[:2]) != b"\xff\xd8":
        raise ValueError(f"neither JPEG nor PNG (starts {bytes(view[:4]).hex()})")
    at = 2
    while at + 4 <= len(view):
        if view[at] != 0xFF:
            raise ValueError(f"a JPEG with a broken marker at byte {at}")
        marker = view[at + 1]
        if marker == 0xFF:  # fill byte
            at += 1
            continue
        if marker in (0x01, *range(0xD0, 0xD8)):  # TEM and RSTn stand alone
            at += 2
            continue
        (length,) = struct.unpack_from(">H", view, at + 2)
        if marker in _JPEG_FRAME_MARKERS:
            if at + 9 > len(view):
                break
            height, width = struct.unpack_from(">HH", view, at + 5)
            if width == 0 or height == 0:
                raise ValueError(f"a JPEG of {width}x{height} pixels")
            return "jpeg", width, height
        if marker in (0xD9, 0xDA):  # end of image, or scan data before any frame header
            break
        at += 2 + length
    raise ValueError("a JPEG without a frame header")


def rgb_image(codec: RosCodec, pixels: np.ndarray, stamp: dict[str, int], frame_id: str) -> Any:
    """Build an ``rgb8`` Image from an H×W×3 uint8 array."""
    height, width, _ = pixels.shape
    return codec.build(
        IMAGE,
        {
            "header": {"stamp": stamp, "frame_id": frame_id},
            "height": height,
            "width": width,
            "encoding": "rgb8",
            "is_bigendian": 0,
            "step": width * 3,
            "data": np.ascontiguousarray(pixels, dtype=np.uint8).reshape(-1),
        },
    )


def depth_image(
    codec: RosCodec, depth_m: np.ndarray, stamp: dict[str, int], frame_id: str, encoding: str
) -> Any:
    """Build a depth Image (``16UC1`` mm or ``32FC1`` m) from an H×W array of metres (0 = none)."""
    height, width = depth_m.shape
    if encoding == "16UC1":
        mm = np.clip(np.nan_to_num(depth_m, nan=0.0, posinf=0.0) * 1000.0, 0, 65535)
        raw = np.round(mm).astype("<u2")
    elif encoding == "32FC1":
        raw = depth_m.astype("<f4")
    else:
        raise ValueError(f"unsupported depth encoding {encoding!r}")
    return codec.build(
        IMAGE,
        {
            "header": {"stamp": stamp, "frame_id": frame_id},
            "height": height,
            "width": width,
            "encoding": encoding,
            "is_bigendian": 0,
            "step": width * raw.itemsize,
            "data": raw.reshape(-1).view(np.uint8),
        },
    )


# ---------------------------------------------------------------- camera info, TF, poses


def intrinsics_from_camera_info(info: Any) -> CameraIntrinsics:
    """Read fx, fy, cx, cy from a CameraInfo's K matrix (``ValueError`` if not finite)."""
    k = [float(v) for v in info.k]
    if not all(math.isfinite(k[i]) for i in (0, 2, 4, 5)):
        # JSON has no NaN: the intrinsics would reach grounding as null.
        raise ValueError(f"camera_info K {k} has non-finite focal lengths or centre")
    return CameraIntrinsics(
        width=int(info.width),
        height=int(info.height),
        fx=k[0],
        fy=k[4],
        cx=k[2],
        cy=k[5],
        frame_id=str(info.header.frame_id),
    )


def transforms_from_tf(message: Any) -> list[tuple[float, Transform]]:
    """Return the (stamp, transform) pairs of a TFMessage."""
    out = []
    for t in message.transforms:
        tr, rot = t.transform.translation, t.transform.rotation
        out.append(
            (
                stamp_to_seconds(t.header.stamp),
                Transform(
                    parent_frame=str(t.header.frame_id).lstrip("/"),
                    child_frame=str(t.child_frame_id).lstrip("/"),
                    translation=Point3(x=tr.x, y=tr.y, z=tr.z),
                    rotation=Quaternion(x=rot.x, y=rot.y, z=rot.z, w=rot.w),
                ),
            )
        )
    return out


TfRecord = tuple[float, str, str, tuple[float, float, float], tuple[float, float, float, float]]
"""One transform of a TFMessage: stamp (s), parent frame, child frame, translation, rotation."""


def read_tf(cdr: bytes | memoryview) -> list[TfRecord]:
    """Return a TFMessage's transforms, read from the CDR directly (``ValueError`` if unreadable).

    Frame names lose a leading "/", as in :func:`transforms_from_tf`. The coordinator reads every
    robot's /tf at its full rate, where rosbags' decode and the message models cost 2/3 of the
    time a sample took.
    """
    body, endian = _cdr_body(memoryview(cdr).cast("B"), TF_MESSAGE)
    out: list[TfRecord] = []
    try:
        count: int = struct.unpack_from(endian + "I", body, 0)[0]
        if count > len(body) // _TF_MIN_BYTES:
            raise IndexError(f"{count} transforms announced in {len(body)} bytes")
        at = 4
        for _ in range(count):
            at = _align4(at)
            sec, nanosec = struct.unpack_from(endian + "iI", body, at)
            parent, at = _cdr_string(body, at + 8, endian)
            child, at = _cdr_string(body, _align4(at), endian)
            at = (at + 7) & ~7  # float64s align to 8
            tx, ty, tz, qx, qy, qz, qw = struct.unpack_from(endian + "7d", body, at)
            at += 56
            out.append(
                (
                    sec + nanosec * 1e-9,
                    parent.lstrip("/"),
                    child.lstrip("/"),
                    (tx, ty, tz),
                    (qx, qy, qz, qw),
                )
            )
    except (struct.error, IndexError, UnicodeDecodeError) as exc:
        raise ValueError(f"cannot decode tf2_msgs/msg/TFMessage: {exc}") from exc
    _check_end(body, at, TF_MESSAGE)
    return out


_TF_MIN_BYTES = 72
"""The least a TransformStamped takes: stamp, two string lengths, seven float64s."""


def _cdr_string(body: memoryview, at: int, endian: str) -> tuple[str, int]:
    """Return the CDR string at ``at`` (its length counts the final NUL) and the offset after."""
    end = _cdr_string_end(body, at, endian)
    return bytes(body[at + 4 : end - 1]).decode(), end


GoalStatusRecord = tuple[bytes, int, int, int]
"""One entry of a GoalStatusArray: goal id (16 bytes), stamp sec, stamp nanosec, status."""


def goal_status_array(statuses: Iterable[GoalStatusRecord]) -> bytes:
    """Return the little-endian CDR of an ``action_msgs/msg/GoalStatusArray``.

    An action server lists every goal of its last 15 minutes (rcl's result timeout) and
    publishes the whole list on each change; building it through rosbags cost a simulated
    robot ~0.1 ms per listed goal.
    """
    entries = list(statuses)
    out = bytearray(b"\x00\x01\x00\x00")
    out += struct.pack("<I", len(entries))
    for goal_id, sec, nanosec, status in entries:
        if len(goal_id) != 16:
            raise ValueError(f"a goal id has 16 bytes, not {len(goal_id)}")
        out += goal_id
        out += bytes(_align4(len(out) - 4) - (len(out) - 4))  # offsets count from the body
        out += struct.pack("<iIb", sec, nanosec, status)
    return bytes(out)


def read_goal_statuses(cdr: bytes | memoryview) -> list[GoalStatusRecord]:
    """Return a GoalStatusArray's entries, read from the CDR (``ValueError`` if unreadable)."""
    body, endian = _cdr_body(memoryview(cdr).cast("B"), GOAL_STATUS_ARRAY)
    out: list[GoalStatusRecord] = []
    try:
        count: int = struct.unpack_from(endian + "I", body, 0)[0]
        if count > len(body) // _GOAL_STATUS_MIN_BYTES:
            raise IndexError(f"{count} statuses announced in {len(body)} bytes")
        at = 4
        for _ in range(count):
            goal_id = bytes(body[at : at + 16])
            at = _align4(at + 16)
            # A truncated id leaves ``at`` past the end: unpack_from raises.
            sec, nanosec, status = struct.unpack_from(endian + "iIb", body, at)
            at += 9
            out.append((goal_id, sec, nanosec, status))
    except (struct.error, IndexError) as exc:
        raise ValueError(f"cannot decode action_msgs/msg/GoalStatusArray: {exc}") from exc
    _check_end(body, at, GOAL_STATUS_ARRAY)
    return out


_GOAL_STATUS_MIN_BYTES = 25
"""The least a GoalStatus takes: a 16-byte id, a stamp, the status byte."""


def tf_message(codec: RosCodec, items: list[tuple[dict[str, int], Transform]]) -> Any:
    """Build a TFMessage from (stamp, transform) pairs."""
    return codec.build(
        TF_MESSAGE,
        {
            "transforms": [
                {
                    "header": {"stamp": stamp, "frame_id": t.parent_frame},
                    "child_frame_id": t.child_frame,
                    "transform": {
                        "translation": t.translation.model_dump(),
                        "rotation": t.rotation.model_dump(),
                    },
                }
                for stamp, t in items
            ]
        },
    )


def yaw_to_quaternion(yaw: float) -> Quaternion:
    """Return the quaternion of a rotation by ``yaw`` about +z."""
    return Quaternion(z=math.sin(yaw / 2.0), w=math.cos(yaw / 2.0))


def quaternion_to_yaw(q: Any) -> float:
    """Return the heading (rotation about +z) of a quaternion."""
    return math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))


def pose2d_from_pose_stamped(pose: Any) -> Pose2D:
    """Flatten a ``geometry_msgs/PoseStamped`` to a planar pose."""
    return Pose2D(
        frame_id=str(pose.header.frame_id),
        x=float(pose.pose.position.x),
        y=float(pose.pose.position.y),
        yaw=quaternion_to_yaw(pose.pose.orientation),
    )


def pose_stamped(pose: Pose2D, stamp: dict[str, int]) -> dict[str, Any]:
    """Return plain ``geometry_msgs/PoseStamped`` values for a planar pose."""
    return {
        "header": {"stamp": stamp, "frame_id": pose.frame_id},
        "pose": {
            "position": {"x": pose.x, "y": pose.y, "z": 0.0},
            "orientation": yaw_to_quaternion(pose.yaw).model_dump(),
        },
    }


def path_message(
    codec: RosCodec, points: Iterable[tuple[float, float]], stamp: dict[str, int], frame_id: str
) -> Any:
    """Build a ``nav_msgs/Path`` through ``points`` (x, y), each pose facing the next one."""
    xy = list(points)
    poses = []
    for i, (x, y) in enumerate(xy):
        # Towards the next point; the last one keeps the heading it arrived with.
        (ax, ay), (bx, by) = (
            (xy[i], xy[i + 1]) if i + 1 < len(xy) else (xy[i - 1 if i else 0], xy[i])
        )
        yaw = math.atan2(by - ay, bx - ax) if (ax, ay) != (bx, by) else 0.0
        poses.append(pose_stamped(Pose2D(frame_id=frame_id, x=x, y=y, yaw=yaw), stamp))
    return codec.build(PATH, {"header": {"stamp": stamp, "frame_id": frame_id}, "poses": poses})


def read_path(message: Any) -> tuple[str, list[tuple[float, float]]]:
    """Return a decoded ``nav_msgs/Path``'s frame and its points (x, y)."""
    return str(message.header.frame_id), [
        (float(p.pose.position.x), float(p.pose.position.y)) for p in message.poses
    ]
