"""ROS 2 type names, each distro's typestore, and the ``rosbags`` codec built on it.

``nav2_msgs/action/NavigateToPose``, ``nav2_msgs/action/Spin`` and ``action_msgs/srv/CancelGoal``
are registered from the ``.action`` / ``.srv`` text kept in ``defs/``; everything else comes
from rosbags' own store for the distro.
"""

from __future__ import annotations

from functools import cache
from importlib import resources
from typing import Any

import numpy as np
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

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


def _definition(path: str) -> str:
    return resources.files("shared.ros").joinpath("defs", path).read_text()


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
