"""Camera frames and intrinsics: the TF the simulator publishes, as matrices and messages.

Frames: ``map`` → ``odom`` (identity) → ``base_link`` (the robot's planar pose) →
``camera_link`` (the mount: x forward, y left, z up) → ``camera_color_optical_frame``
(z forward, x right, y down). :func:`camera_pose` composes exactly the transforms that
:func:`robot_transform` and :func:`mount_transforms` publish, so the rendered images and TF agree.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from shared.geometry import quaternion_multiply, transform_matrix
from shared.messages import Point3, Pose2D, Quaternion, Transform
from sim_robot.core.world import CameraSpec, Mount

CAMERA_LINK = "camera_link"
OPTICAL_FRAME = "camera_color_optical_frame"
ODOM_FRAME = "odom"

# camera_link ← optical: optical z = link x, optical x = −link y, optical y = −link z.
OPTICAL_ROTATION = Quaternion(x=-0.5, y=0.5, z=-0.5, w=0.5)


def _yaw_pitch(yaw: float, pitch: float) -> Quaternion:
    qz = Quaternion(z=math.sin(yaw / 2.0), w=math.cos(yaw / 2.0))
    qy = Quaternion(y=math.sin(pitch / 2.0), w=math.cos(pitch / 2.0))
    return quaternion_multiply(qz, qy)


def odom_transform(map_frame: str) -> Transform:
    """Return ``map ← odom``: identity, the simulator's localisation is perfect."""
    return Transform(
        parent_frame=map_frame,
        child_frame=ODOM_FRAME,
        translation=Point3(x=0.0, y=0.0, z=0.0),
        rotation=Quaternion(),
    )


def robot_transform(pose: Pose2D, base_frame: str) -> Transform:
    """Return ``odom ← base_link`` for a planar robot pose."""
    return Transform(
        parent_frame=ODOM_FRAME,
        child_frame=base_frame,
        translation=Point3(x=pose.x, y=pose.y, z=0.0),
        rotation=_yaw_pitch(pose.yaw, 0.0),
    )


def mount_transforms(mount: Mount, base_frame: str) -> list[Transform]:
    """Return the static ``base_link ← camera_link`` and ``camera_link ← optical`` transforms."""
    return [
        Transform(
            parent_frame=base_frame,
            child_frame=CAMERA_LINK,
            translation=Point3(x=mount.x, y=mount.y, z=mount.z),
            rotation=_yaw_pitch(mount.yaw, mount.pitch),
        ),
        Transform(
            parent_frame=CAMERA_LINK,
            child_frame=OPTICAL_FRAME,
            translation=Point3(x=0.0, y=0.0, z=0.0),
            rotation=OPTICAL_ROTATION,
        ),
    ]


def camera_pose(pose: Pose2D, mount: Mount) -> np.ndarray:
    """Return T_map←camera_optical (4×4) for a robot pose in map and a camera mount."""
    chain = [odom_transform("map"), robot_transform(pose, "base_link")]
    chain += mount_transforms(mount, "base_link")
    m = np.eye(4)
    for t in chain:
        m = m @ transform_matrix(t)
    return m


def camera_info_values(camera: CameraSpec, stamp: dict[str, int]) -> dict[str, Any]:
    """Return plain ``sensor_msgs/CameraInfo`` values (no distortion) for the camera."""
    fx, fy, cx, cy = camera.intrinsics
    return {
        "header": {"stamp": stamp, "frame_id": OPTICAL_FRAME},
        "height": camera.height,
        "width": camera.width,
        "distortion_model": "plumb_bob",
        "d": [0.0, 0.0, 0.0, 0.0, 0.0],
        "k": [fx, 0.0, cx, 0.0, fy, cy, 0.0, 0.0, 1.0],
        "r": [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        "p": [fx, 0.0, cx, 0.0, 0.0, fy, cy, 0.0, 0.0, 0.0, 1.0, 0.0],
    }
