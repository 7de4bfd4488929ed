"""Conversions between ROS messages and our models: stamps, camera info, TF, poses, paths."""

from __future__ import annotations

import math
import time
from collections.abc import Iterable
from typing import Any

from shared.messages import CameraIntrinsics, Point3, Pose2D, Quaternion, Transform
from shared.ros.codec import PATH, TF_MESSAGE, RosCodec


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
