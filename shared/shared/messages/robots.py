"""What is known of robots: their status, the objects they saw, and the simulator's controls."""

from __future__ import annotations

from pydantic import Field

from shared.messages.base import Model
from shared.messages.geometry import Point3, Pose2D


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
