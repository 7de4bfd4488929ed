"""Control messages exchanged between langnav services and with other apps.

Every control message is JSON on the wire (``application/json;<ModelName>``). Bulk data — RGB
and depth frames — never travels inside JSON: it is the Zenoh payload (ROS 2 CDR) and the JSON
model rides alongside as the attachment.
"""

from __future__ import annotations

import math
import time
from enum import StrEnum
from typing import Annotated, Self, TypeVar

from pydantic import BaseModel, ConfigDict, Field, StringConstraints, model_validator

MAX_TEXT_LENGTH = 1000


class Model(BaseModel):
    """Base of every langnav message: strict about unknown fields, immutable."""

    model_config = ConfigDict(extra="forbid", frozen=True)


M = TypeVar("M", bound=BaseModel)


def encode(message: BaseModel) -> bytes:
    """Serialize a message to its JSON wire form."""
    return message.model_dump_json().encode()


def decode(model: type[M], data: bytes | str) -> M:
    """Validate JSON wire bytes as ``model`` (raises ``pydantic.ValidationError``)."""
    return model.model_validate_json(data)


def encoding_of(model: type[BaseModel]) -> str:
    """Return the Zenoh encoding string for a message type."""
    return f"application/json;{model.__name__}"


# ---------------------------------------------------------------- geometry


class Point3(Model):
    """A point or vector in metres."""

    x: float
    y: float
    z: float = 0.0


class Quaternion(Model):
    """A rotation as a unit quaternion."""

    x: float = 0.0
    y: float = 0.0
    z: float = 0.0
    w: float = 1.0


class Transform(Model):
    """A rigid transform ``parent ← child``: p_parent = R · p_child + t."""

    parent_frame: str
    child_frame: str
    translation: Point3
    rotation: Quaternion


class Pose2D(Model):
    """A planar pose in a named frame (yaw in radians, counter-clockwise from +x)."""

    frame_id: str = "map"
    x: float
    y: float
    yaw: float = 0.0


class NavGoal(Model):
    """A navigation goal: a position in ``frame_id`` and an optional heading."""

    frame_id: str = "map"
    position: Point3
    yaw: float | None = None


class CameraIntrinsics(Model):
    """Pinhole intrinsics of the image the box was drawn on."""

    width: int = Field(gt=0)
    height: int = Field(gt=0)
    fx: float = Field(gt=0)
    fy: float = Field(gt=0)
    cx: float
    cy: float
    frame_id: str = "camera_color_optical_frame"


# ---------------------------------------------------------------- errors


class ErrorCode(StrEnum):
    """Why something failed; stable strings that clients may switch on."""

    INVALID_REQUEST = "invalid_request"
    UNKNOWN_ROBOT = "unknown_robot"
    UNKNOWN_REQUEST = "unknown_request"
    BUSY = "busy"
    NO_FRAME = "no_frame"
    TF_UNAVAILABLE = "tf_unavailable"
    VLM_UNAVAILABLE = "vlm_unavailable"
    """No vlm service answered, or it (or its VLM server) went away mid-answer."""
    VLM_TIMEOUT = "vlm_timeout"
    """The VLM took longer than the bound."""
    VLM_BAD_ANSWER = "vlm_bad_answer"
    TARGET_NOT_FOUND = "target_not_found"
    INVALID_DEPTH = "invalid_depth"
    GROUNDING_FAILED = "grounding_failed"
    NAVIGATION_UNAVAILABLE = "navigation_unavailable"
    NAVIGATION_REJECTED = "navigation_rejected"
    NAVIGATION_FAILED = "navigation_failed"
    TIMEOUT = "timeout"
    SERVICE_UNAVAILABLE = "service_unavailable"
    STOP_UNCONFIRMED = "stop_unconfirmed"
    """A stop was asked, but nothing could confirm it: the robot may still be moving."""
    INTERRUPTED = "interrupted"
    """A service restarted mid-request before the robot was given a goal."""
    INTERNAL = "internal"
    # HTTP-level failures the gateway reports in the same error shape.
    UNAUTHORIZED = "unauthorized"
    NOT_FOUND = "not_found"
    METHOD_NOT_ALLOWED = "method_not_allowed"
    PAYLOAD_TOO_LARGE = "payload_too_large"
    RATE_LIMITED = "rate_limited"


class ErrorInfo(Model):
    """A failure: a stable code and a sentence for people."""

    code: ErrorCode
    message: str


class ServiceError(Model):
    """The error reply of any langnav queryable (sent with ``reply_err``)."""

    error: ErrorInfo


# ---------------------------------------------------------------- perception


class BBox(Model):
    """An axis-aligned box in source-image pixels, ``x_min < x_max`` and ``y_min < y_max``."""

    x_min: float
    y_min: float
    x_max: float
    y_max: float

    @model_validator(mode="after")
    def _ordered(self) -> Self:
        values = (self.x_min, self.y_min, self.x_max, self.y_max)
        if not all(math.isfinite(v) for v in values):
            raise ValueError("box coordinates must be finite")
        if not (self.x_min < self.x_max and self.y_min < self.y_max):
            raise ValueError("box must have x_min < x_max and y_min < y_max")
        return self

    @property
    def center(self) -> tuple[float, float]:
        """The box centre (u, v) in pixels."""
        return ((self.x_min + self.x_max) / 2.0, (self.y_min + self.y_max) / 2.0)


class Detection(Model):
    """One object the VLM pointed at."""

    label: str
    bbox: BBox
    score: float | None = None
    description: str | None = None
    """The VLM's short visual words for this instance ("blue mailbox", "small wooden chair")."""


class LocateQuery(Model):
    """Ask the VLM proxy which object ``text`` refers to (payload: ``sensor_msgs/Image`` CDR).

    ``compressed``: the payload is a ``sensor_msgs/CompressedImage`` (JPEG or PNG) instead, as a
    robot's image_transport publishes on ``…/compressed``.
    """

    request_id: str
    text: str
    compressed: bool = False


class LocateResult(Model):
    """The VLM's answer: the target's boxes (all visible instances) and a reply for the user.

    The VLM sees the RGB image only: ``detections`` come in no depth order, and distance words
    (nearest, farthest) are for the caller to judge from depth.
    """

    found: bool
    target: str | None = None
    detections: list[Detection] = Field(default_factory=list)
    reply: str
    model: str
    server_time_s: float = Field(ge=0.0)
    selected: int | None = Field(default=None, ge=0)
    """Index into ``detections`` of the instance the request's words pick by what the image
    shows (left/right, colour, size, "next to X"); 0 when there is one; None when several are
    visible and nothing in the words picks one."""
    unmet: str | None = None
    """An attribute the request asks for that no visible instance has, in words for the user
    ("the mailbox I can see is blue, not red"); ``found`` stays True, ``selected`` is None."""

    @model_validator(mode="after")
    def _selected_in_range(self) -> Self:
        if self.selected is not None and self.selected >= len(self.detections):
            raise ValueError(
                f"selected is {self.selected} but there are {len(self.detections)} detections"
            )
        return self


class DescribeQuery(Model):
    """Ask the VLM proxy what a frame shows (payload: ``sensor_msgs/Image`` CDR).

    ``compressed``: the payload is a ``sensor_msgs/CompressedImage``, as for ``LocateQuery``.
    """

    request_id: str
    compressed: bool = False


class SceneDescription(Model):
    """What the VLM sees in a frame: every object it can name, and a reply for the user."""

    objects: list[Detection] = Field(default_factory=list)
    reply: str
    """One or two sentences for the user."""
    model: str
    server_time_s: float = Field(ge=0.0)


class ChooseQuery(Model):
    """Ask the VLM (text only) which of ``options`` (e.g. remembered objects) ``text`` means."""

    request_id: str
    text: str
    options: list[str] = Field(min_length=1)


class ChooseResult(Model):
    """Which option the request refers to (None: none of them), and a reply for the user."""

    index: int | None = Field(default=None, ge=0)
    reply: str
    model: str
    server_time_s: float = Field(ge=0.0)


class GroundingMethod(StrEnum):
    """Goal estimators offered by the grounding service."""

    PAPER = "paper"
    ROBUST = "robust"


class GoalQuery(Model):
    """Turn a box into a map goal (payload: the aligned depth ``sensor_msgs/Image`` CDR).

    The payload may be a crop of the depth image (``depth_offset``): the coordinator sends the
    box's region only (``shared.geometry.box_region``), a few kB instead of 600 kB.
    """

    request_id: str
    label: str
    bbox: BBox
    intrinsics: CameraIntrinsics
    camera_to_map: Transform
    method: GroundingMethod | None = None
    """None: the grounding service's configured default (``robust`` unless configured)."""
    standoff_m: float | None = Field(default=None, ge=0.0)
    window_radius: int | None = Field(default=None, ge=0)
    robot: str | None = None
    """The robot the image is from: grounding checks the goal against that robot's map."""
    robot_position: Point3 | None = None
    """Where the robot's base is at the image stamp, in ``camera_to_map``'s parent frame:
    robust measures the standoff from it. None: from the camera's floor point."""
    depth_offset: tuple[Annotated[int, Field(ge=0)], Annotated[int, Field(ge=0)]] | None = None
    """The payload is a crop of the depth image: the (column, row) of its first pixel in the
    image ``intrinsics`` and ``bbox`` describe. None: the payload is that whole image."""


class GoalEstimate(Model):
    """Where the target is and where the robot should go, both in the map frame."""

    target: Point3
    goal: NavGoal
    depth_m: float
    pixel: tuple[float, float]
    standoff_m: float
    method: GroundingMethod
    snapped_m: float | None = None
    """How far the goal was moved to a free, reachable map cell; None: no map was used."""
    reached: bool = False
    """The target is within the standoff already: the goal is where the robot stands, facing
    the target (``robust``; ``paper`` refuses such a target)."""


# ---------------------------------------------------------------- navigation


class NavigateCommand(Model):
    """Drive the robot to ``goal``; progress and result arrive on the request's nav keys."""

    request_id: str
    goal: NavGoal
    behavior_tree: str = ""
    adopt_goal_id: str | None = None
    """Follow this goal, already on the robot (sent by a navigator that has since restarted),
    instead of sending ``goal``: its progress and result arrive on the request's nav keys."""


class NavigateAccepted(Model):
    """The navigator's answer to a command: whether Nav2 took the goal, and its id."""

    request_id: str
    accepted: bool
    goal_id: str | None = None
    error: ErrorInfo | None = None


class NavProgress(Model):
    """Nav2 feedback, relayed."""

    request_id: str
    current_pose: Pose2D
    distance_remaining: float
    navigation_time_s: float
    estimated_time_remaining_s: float
    number_of_recoveries: int


class NavOutcome(StrEnum):
    """How a navigation ended."""

    SUCCEEDED = "succeeded"
    ABORTED = "aborted"
    CANCELED = "canceled"
    TIMEOUT = "timeout"


class NavResult(Model):
    """The final word on one navigation goal."""

    request_id: str
    outcome: NavOutcome
    error_code: int = 0
    error_msg: str = ""
    final_pose: Pose2D | None = None


class SpinCommand(Model):
    """Turn the robot in place by ``angle`` (rad, + counter-clockwise) with Nav2's Spin."""

    request_id: str
    angle: float = Field(allow_inf_nan=False, ge=-4 * math.pi, le=4 * math.pi)
    time_allowance_s: float = Field(default=0.0, ge=0.0, allow_inf_nan=False)
    """Nav2 aborts the spin past this (its TIMEOUT); 0: no limit of Nav2's own."""


class SpinProgress(Model):
    """Nav2 Spin feedback, relayed: how far the robot has turned so far (rad, unsigned)."""

    request_id: str
    angular_distance_traveled: float


class CancelReply(Model):
    """Answer to a cancel request."""

    request_id: str
    accepted: bool
    message: str


# ---------------------------------------------------------------- object memory


class RememberedObject(Model):
    """An object a robot's VLM saw, where it is in the map, and when."""

    object_id: str
    label: str
    description: str | None = None
    position: Point3
    """Where the object is, in the robot's map frame (from grounding)."""
    robot: str
    seen_at: float
    """Wall-clock seconds of the frame it was seen in."""
    thumbnail_jpeg: str | None = None
    """A small JPEG of the object, base64."""


class MemoryQuery(Model):
    """Which robot's memory ``keys.memory()`` returns (its site's); none or null: every site's."""

    robot: str | None = None


class MemorySnapshot(Model):
    """What the coordinator remembers (``keys.memory()``), newest first."""

    objects: list[RememberedObject] = Field(default_factory=list)


# ---------------------------------------------------------------- requests

RequestText = Annotated[
    str, StringConstraints(strip_whitespace=True, min_length=1, max_length=MAX_TEXT_LENGTH)
]
RequestId = Annotated[str, StringConstraints(pattern=r"^[A-Za-z0-9_-]{1,64}$")]


class RequestStage(StrEnum):
    """Stages of a request; the last three are terminal."""

    ACCEPTED = "accepted"
    CAPTURING = "capturing"
    LOCATING = "locating"
    ASKING = "asking"
    """Waiting for the user to answer the request's question (which of several, or whether)."""
    GROUNDING = "grounding"
    NAVIGATING = "navigating"
    SUCCEEDED = "succeeded"
    FAILED = "failed"
    CANCELED = "canceled"

    @property
    def terminal(self) -> bool:
        """Whether no event follows this one."""
        return self in (RequestStage.SUCCEEDED, RequestStage.FAILED, RequestStage.CANCELED)


class Intent(StrEnum):
    """What a submitted message asks for, as the coordinator's intent step reads it."""

    NAVIGATE = "navigate"
    """A destination: a new request goes to the VLM."""
    STOP = "stop"
    """Stop (cancel, wait): the robot's running request is stopped."""
    WHERE = "where"
    """Where the robot is."""
    DESCRIBE = "describe"
    """What the robot sees now."""
    GO_BACK = "go_back"
    """Return to where the last request started: a new request with that goal."""
    CHAT = "chat"
    """A greeting or words that are no destination: a short helpful reply."""
    ANSWER = "answer"
    """The answer to the question a request is asking: that request goes on."""


class SubmitRequest(Model):
    """A user's natural-language request to one robot.

    ``answer_to`` + ``option``: a button's answer to request ``answer_to``'s question (the
    option's index); ``text`` then carries the option's words, as if typed.
    """

    text: RequestText
    request_id: RequestId | None = None
    navigate: bool = True
    """False: stop once the goal is estimated (the terminal event carries it); no motion."""
    answer_to: RequestId | None = None
    option: int | None = Field(default=None, ge=0)

    @model_validator(mode="after")
    def _answer_complete(self) -> Self:
        if (self.answer_to is None) != (self.option is None):
            raise ValueError("answer_to and option go together")
        return self


class SubmitReply(Model):
    """The coordinator's answer to a submission.

    ``intent`` says what the message was read as. ``reply``: the answer itself for an intent
    that starts no request (stop, where, describe, chat, answer); ``request_id`` then names
    the request it acted on, or is empty.
    """

    request_id: str
    accepted: bool
    error: ErrorInfo | None = None
    intent: Intent = Intent.NAVIGATE
    reply: str | None = None


class QuestionOption(Model):
    """One answer a question offers (a button)."""

    index: int = Field(ge=0)
    label: str


class Question(Model):
    """What a request in stage ``asking`` asks the user; answered by the next message to the
    robot or by ``SubmitRequest.answer_to`` + ``option``."""

    text: str
    options: list[QuestionOption]
    timeout_s: float = Field(gt=0.0)
    """Unanswered this long, the request ends."""


class ArrivalCheck(Model):
    """Whether the target was seen in front of the robot once the navigation succeeded."""

    verified: bool
    reply: str
    """For the user: "I'm at the mailbox.", or what the robot sees instead."""
    detection: Detection | None = None
    """The target as seen in the frame taken on arrival."""


class RequestEvent(Model):
    """One state change of a request; ``seq`` counts from 0 per request."""

    request_id: str
    robot: str
    seq: int = Field(ge=0)
    stage: RequestStage
    stamp: float = Field(default_factory=time.time)
    message: str
    reply: str | None = None
    detection: Detection | None = None
    goal: GoalEstimate | None = None
    progress: NavProgress | None = None
    result: NavResult | None = None
    error: ErrorInfo | None = None
    question: Question | None = None
    """Stage ``asking``: what the user is asked."""
    arrival: ArrivalCheck | None = None
    """The terminal event of a navigation that arrived: what the robot saw there."""


class RequestRecord(Model):
    """Everything known about one request."""

    request_id: str
    robot: str
    text: str
    created: float
    stage: RequestStage
    reply: str | None = None
    events: list[RequestEvent]
    goal_id: str | None = None
    """The robot's action goal id, once Nav2 accepted the request's goal."""


HISTORY_LIMIT_MAX = 100
"""Most records one history page holds."""


class HistoryQuery(Model):
    """Which page of a robot's request history to return (the query's payload; none: defaults)."""

    limit: int = Field(default=20, ge=1, le=HISTORY_LIMIT_MAX)
    before: float | None = Field(default=None, gt=0)
    """Only requests created before this time (the previous page's ``next_before``)."""


class RequestPage(Model):
    """A page of a robot's requests from the coordinator's journal, newest first."""

    records: list[RequestRecord]
    next_before: float | None = None
    """Pass as ``before`` for the next (older) page; None when this page is the last."""


class SimSetPose(Model):
    """Place a simulated robot at ``pose`` (its current goal, if any, is aborted)."""

    pose: Pose2D


class SimHideObjects(Model):
    """Take every object labelled ``label`` out of a simulated robot's camera view (``hidden``
    false: back in), as if moved away; the map keeps them. The reply lists what is hidden now."""

    label: str = ""
    hidden: bool = True
    labels: list[str] = Field(default_factory=list)
    """In the reply: every label hidden from the robot's camera now."""


class SimRobotState(Model):
    """Where a simulated robot is, so simulators of other robots can avoid and show it."""

    robot: str
    pose: Pose2D
    radius: float = Field(gt=0.0)
    """Radius of the circle the robot occupies on the floor (m)."""
    stamp: float
    """Simulated time of the pose (s)."""


class RobotStatus(Model):
    """What the coordinator knows of a robot right now."""

    robot: str
    frames_ok: bool
    last_frame_stamp: float | None = None
    pose: Pose2D | None = None
    active_request: str | None = None
