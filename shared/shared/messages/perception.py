"""What the VLM is asked and answers (boxes, detections, scenes), and grounding's goal query."""

from __future__ import annotations

import math
from enum import StrEnum
from typing import Annotated, Self

from pydantic import Field, model_validator

from shared.messages.base import Model
from shared.messages.geometry import CameraIntrinsics, NavGoal, Point3, Transform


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
