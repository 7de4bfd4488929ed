"""Every control message model against arbitrary bytes: a valid message or a ValidationError.

Seeds are one valid message per model; hypothesis mutates their JSON (a value replaced by any
JSON, a key dropped or added, bytes flipped or cut) or sends bytes and JSON of its own.
"""

from __future__ import annotations

import inspect
import json
import math
from typing import Any

import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st
from pydantic import BaseModel, ValidationError

from shared import messages as m

FUZZ = settings.get_profile("langnav-fuzz")

_POSE = {"frame_id": "map", "x": 1.5, "y": -2.0, "yaw": 0.3}
_POINT = {"x": 1.0, "y": 2.0, "z": 0.5}
_TRANSFORM = {
    "parent_frame": "map",
    "child_frame": "camera",
    "translation": _POINT,
    "rotation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0},
}
_BBOX = {"x_min": 10.0, "y_min": 20.0, "x_max": 30.0, "y_max": 40.0}
_INTRINSICS = {"width": 640, "height": 480, "fx": 500.0, "fy": 500.0, "cx": 320.0, "cy": 240.0}
_ERROR = {"code": "no_frame", "message": "no camera frame"}
_GOAL = {"frame_id": "map", "position": _POINT, "yaw": 1.0}
_ESTIMATE = {
    "target": _POINT,
    "goal": _GOAL,
    "depth_m": 2.5,
    "pixel": [320.0, 240.0],
    "standoff_m": 0.5,
    "method": "robust",
    "snapped_m": 0.1,
    "reached": False,
}
_PROGRESS = {
    "request_id": "r1",
    "current_pose": _POSE,
    "distance_remaining": 1.0,
    "navigation_time_s": 2.0,
    "estimated_time_remaining_s": 3.0,
    "number_of_recoveries": 0,
}
_RESULT = {"request_id": "r1", "outcome": "aborted", "error_code": 104, "error_msg": "stuck"}
_EVENT = {
    "request_id": "r1",
    "robot": "bot1",
    "seq": 3,
    "stage": "navigating",
    "stamp": 1797184471.5,
    "message": "driving",
    "reply": "I have located the mailbox.",
    "detection": {"label": "mailbox", "bbox": _BBOX, "score": 0.9},
    "goal": _ESTIMATE,
    "progress": _PROGRESS,
    "result": _RESULT,
    "error": _ERROR,
}
_RECORD = {
    "request_id": "r1",
    "robot": "bot1",
    "text": "go to the chair",
    "created": 1797184470.0,
    "stage": "navigating",
    "events": [_EVENT],
    "goal_id": "cd" * 16,
}
_REMEMBERED = {
    "object_id": "o1",
    "label": "sofa",
    "description": "teal sofa",
    "position": _POINT,
    "robot": "bot1",
    "seen_at": 1797184400.0,
    "thumbnail_jpeg": None,
}
_QUESTION = {
    "text": "I see two chairs: the one on the left or the one on the right?",
    "options": [{"index": 0, "label": "left"}, {"index": 1, "label": "right"}],
    "timeout_s": 60.0,
}

SEEDS: dict[type[BaseModel], dict[str, Any]] = {
    m.Point3: _POINT,
    m.Quaternion: {"x": 0.0, "y": 0.0, "z": 0.6, "w": 0.8},
    m.Transform: _TRANSFORM,
    m.Pose2D: _POSE,
    m.NavGoal: _GOAL,
    m.CameraIntrinsics: _INTRINSICS,
    m.ErrorInfo: _ERROR,
    m.ServiceError: {"error": _ERROR},
    m.BBox: _BBOX,
    m.Detection: {"label": "chair", "bbox": _BBOX},
    m.LocateQuery: {"request_id": "r1", "text": "the chair", "compressed": True},
    m.LocateResult: {
        "found": True,
        "target": "chair",
        "detections": [{"label": "chair", "bbox": _BBOX}],
        "reply": "There.",
        "model": "qwen",
        "server_time_s": 0.4,
    },
    m.GoalQuery: {
        "request_id": "r1",
        "label": "chair",
        "bbox": _BBOX,
        "intrinsics": _INTRINSICS,
        "camera_to_map": _TRANSFORM,
        "method": "paper",
        "standoff_m": 0.3,
        "window_radius": 2,
        "robot": "bot1",
        "robot_position": _POINT,
        "depth_offset": [4, 8],
    },
    m.GoalEstimate: _ESTIMATE,
    m.NavigateCommand: {"request_id": "r1", "goal": _GOAL, "adopt_goal_id": "ab" * 16},
    m.NavigateAccepted: {"request_id": "r1", "accepted": False, "error": _ERROR},
    m.NavProgress: _PROGRESS,
    m.NavResult: {**_RESULT, "final_pose": _POSE},
    m.CancelReply: {"request_id": "r1", "accepted": True, "message": "canceled"},
    m.SubmitRequest: {"text": "go to the chair", "request_id": "abc-1", "navigate": False},
    m.SubmitReply: {"request_id": "r1", "accepted": False, "error": _ERROR},
    m.RequestEvent: _EVENT,
    m.RequestRecord: _RECORD,
    m.SimSetPose: {"pose": _POSE},
    m.SimRobotState: {"robot": "bot2", "pose": _POSE, "radius": 0.2, "stamp": 12.5},
    m.RobotStatus: {"robot": "bot1", "frames_ok": True, "pose": _POSE, "active_request": "r1"},
    m.DescribeQuery: {"request_id": "r1", "compressed": True},
    m.SceneDescription: {
        "objects": [{"label": "chair", "bbox": _BBOX, "description": "red chair"}],
        "reply": "I see a red chair.",
        "model": "qwen",
        "server_time_s": 0.4,
    },
    m.ChooseQuery: {"request_id": "r1", "text": "I want to sit", "options": ["sofa", "mailbox"]},
    m.ChooseResult: {"index": 0, "reply": "The sofa.", "model": "qwen", "server_time_s": 0.1},
    m.SpinCommand: {"request_id": "r1", "angle": 1.57, "time_allowance_s": 10.0},
    m.SpinProgress: {"request_id": "r1", "angular_distance_traveled": 0.5},
    m.RememberedObject: _REMEMBERED,
    m.MemoryQuery: {"robot": "bot1"},
    m.MemorySnapshot: {"objects": [_REMEMBERED]},
    m.QuestionOption: {"index": 1, "label": "the red chair on the left, 3.1 m away"},
    m.Question: _QUESTION,
    m.ArrivalCheck: {
        "verified": False,
        "reply": "I don't see the chair in front of me.",
        "detection": {"label": "chair", "bbox": _BBOX},
    },
    m.HistoryQuery: {"limit": 5, "before": 1797184470.0},
    m.RequestPage: {"records": [_RECORD], "next_before": 1797184460.0},
    m.SimHideObjects: {"label": "mailbox", "hidden": True, "labels": ["chair"]},
}
MODELS = sorted(SEEDS, key=lambda model: model.__name__)


def test_every_message_model_has_a_seed() -> None:
    models = {
        value
        for value in vars(m).values()
        if inspect.isclass(value) and issubclass(value, m.Model) and value is not m.Model
    }
    assert models == set(SEEDS)


@pytest.mark.parametrize("model", MODELS, ids=lambda model: model.__name__)
def test_seeds_are_valid_and_round_trip(model: type[BaseModel]) -> None:
    message = m.decode(model, json.dumps(SEEDS[model]))
    assert m.decode(model, m.encode(message)) == message


# Any JSON value, with what parsers trip on: huge and negative numbers, non-finite floats,
# surrogates and control characters in strings, nesting.
_scalars = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(),
    st.integers(min_value=2**63 - 2, max_value=2**64 + 2),
    st.floats(),
    st.text(max_size=12),
    st.sampled_from(["map", "r1", "", "navigating", "robust", "no_frame", "\ud800", "\x00\n"]),
)
_json = st.recursive(
    _scalars,
    lambda inner: (
        st.lists(inner, max_size=4)
        | st.dictionaries(
            st.sampled_from(["x", "y", "request_id", "pose", "bbox"]) | st.text(), inner
        )
    ),
    max_leaves=12,
)


def _replace(value: Any, path: list[int], new: Any) -> Any:
    """Return ``value`` with the node ``path`` picks (child indices, wrapping) set to ``new``."""
    if not path or not isinstance(value, dict | list) or not value:
        return new
    if isinstance(value, dict):
        key = sorted(value)[path[0] % len(value)]
        return {**value, key: _replace(value[key], path[1:], new)}
    index = path[0] % len(value)
    return [*value[:index], _replace(value[index], path[1:], new), *value[index + 1 :]]


def _drop(value: Any, path: list[int]) -> Any:
    """Return ``value`` without the dict key (or list item) that ``path`` picks."""
    if not isinstance(value, dict | list) or not value:
        return value
    if isinstance(value, dict):
        key = sorted(value)[path[0] % len(value)] if path else sorted(value)[0]
        if len(path) > 1 and isinstance(value[key], dict | list) and value[key]:
            return {**value, key: _drop(value[key], path[1:])}
        return {k: v for k, v in value.items() if k != key}
    index = (path[0] if path else 0) % len(value)
    if len(path) > 1 and isinstance(value[index], dict | list) and value[index]:
        return [*value[:index], _drop(value[index], path[1:]), *value[index + 1 :]]
    return [*value[:index], *value[index + 1 :]]


def _dumps(value: Any) -> bytes:
    # allow_nan: NaN and Infinity are what a sloppy sender writes; surrogatepass: a lone
    # surrogate reaches the wire as the three bytes a non-strict UTF-8 encoder writes.
    return json.dumps(value, allow_nan=True, ensure_ascii=False).encode("utf-8", "surrogatepass")


@st.composite
def _mutated(draw: st.DrawFn, model: type[BaseModel]) -> bytes:
    seed: Any = SEEDS[model]
    path = draw(st.lists(st.integers(0, 20), max_size=4))
    how = draw(st.sampled_from(["replace", "drop", "add", "flip", "cut", "nest", "raw"]))
    if how == "replace":
        return _dumps(_replace(seed, path, draw(_json)))
    if how == "drop":
        return _dumps(_drop(seed, path))
    if how == "add":
        return _dumps({**seed, draw(st.text(max_size=8)): draw(_json)})
    if how == "nest":
        depth = draw(st.integers(1, 3000))
        return _dumps(_replace(seed, path, "@")).replace(b'"@"', b"[" * depth + b"]" * depth)
    data = bytearray(_dumps(seed))
    if how == "flip":
        for at, bit in draw(st.lists(st.tuples(st.integers(0, len(data) - 1), st.integers(0, 7)))):
            data[at] ^= 1 << bit
        return bytes(data)
    if how == "cut":
        return bytes(data[: draw(st.integers(0, len(data)))])
    return draw(st.binary(max_size=300))


def _finite(value: Any) -> bool:
    if isinstance(value, float):
        return math.isfinite(value)
    if isinstance(value, dict):
        return all(_finite(v) for v in value.values())
    if isinstance(value, list | tuple):
        return all(_finite(v) for v in value)
    return True


@pytest.mark.parametrize("model", MODELS, ids=lambda model: model.__name__)
@FUZZ
@given(data=st.data())
def test_any_bytes_are_a_message_or_a_validation_error(
    model: type[BaseModel], data: st.DataObject
) -> None:
    payload = data.draw(_mutated(model), label="payload")
    try:
        message = m.decode(model, payload)
    except ValidationError as exc:
        assert exc.errors(), "a ValidationError names what is wrong"
        return
    assert isinstance(message, model)
    if _finite(message.model_dump()):
        assert m.decode(model, m.encode(message)) == message


@FUZZ
@given(text=st.text(max_size=200))
@example(text='{"text": "a\\ud800"}')
@example(text='{"text": "' + "x" * (m.MAX_TEXT_LENGTH + 1) + '"}')
def test_any_text_is_a_submit_request_or_a_validation_error(text: str) -> None:
    try:
        request = m.decode(m.SubmitRequest, text)
    except ValidationError:
        return
    assert 1 <= len(request.text) <= m.MAX_TEXT_LENGTH
    assert request.text == request.text.strip()


@pytest.mark.xfail(
    strict=True,
    raises=ValidationError,
    reason="open contract question: decode takes NaN, Infinity and 1e400, encode writes them as "
    "null, which decode refuses (allow_inf_nan=False on Model would refuse them at the source)",
)
@pytest.mark.parametrize("number", ["NaN", "Infinity", "1e400"])
def test_a_message_with_a_non_finite_number_survives_a_relay(number: str) -> None:
    message = m.decode(m.Point3, f'{{"x": {number}, "y": 0}}')
    assert m.decode(m.Point3, m.encode(message)).model_dump_json() == message.model_dump_json()
