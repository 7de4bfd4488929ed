"""Points, rotations, transforms, planar poses, navigation goals and camera intrinsics."""

from __future__ import annotations

from pydantic import Field

from shared.messages.base import Model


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
