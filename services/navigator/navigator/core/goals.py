"""What the navigator sends Nav2 for a goal or a spin, and reads of them while they run.

The plain values of ``SendGoal`` (one shape for both actions) and ``GetResult`` requests, the
id of a goal to adopt, and feedback as :class:`NavProgress` / :class:`SpinProgress`.
"""

from __future__ import annotations

import math
from typing import Any

from shared.action import ZERO_STAMP, goal_id_bytes, uuid_values
from shared.messages import NavigateCommand, NavProgress, Quaternion, SpinCommand, SpinProgress
from shared.ros.convert import (
    pose2d_from_pose_stamped,
    seconds_to_stamp,
    stamp_to_seconds,
    yaw_to_quaternion,
)


def send_goal_values(goal_id: bytes, command: NavigateCommand) -> dict[str, Any]:
    """Return the plain ``NavigateToPose_SendGoal_Request`` values of a command.

    Raises ``ValueError`` when the goal is not a finite pose in a named frame.
    """
    goal = command.goal
    position = goal.position
    numbers = [position.x, position.y, position.z] + ([] if goal.yaw is None else [goal.yaw])
    if not all(math.isfinite(v) for v in numbers):
        raise ValueError("the goal position and yaw must be finite numbers")
    if not goal.frame_id.strip():
        raise ValueError("the goal needs a frame_id")
    # A zero stamp asks Nav2 for the latest transform when it moves the goal into its global
    # frame; a wall-clock stamp would break on robots running on simulated time.
    # Without a requested heading the goal keeps the frame's own orientation (identity).
    orientation = Quaternion() if goal.yaw is None else yaw_to_quaternion(goal.yaw)
    pose = {"position": position.model_dump(), "orientation": orientation.model_dump()}
    return _send_goal_request(
        goal_id,
        {
            "pose": {"header": {"stamp": ZERO_STAMP, "frame_id": goal.frame_id}, "pose": pose},
            "behavior_tree": command.behavior_tree,
        },
    )


def spin_goal_values(goal_id: bytes, command: SpinCommand) -> dict[str, Any]:
    """Return the plain ``Spin_SendGoal_Request`` values of a command."""
    return _send_goal_request(
        goal_id,
        {"target_yaw": command.angle, "time_allowance": seconds_to_stamp(command.time_allowance_s)},
    )


def _send_goal_request(goal_id: bytes, goal: dict[str, Any]) -> dict[str, Any]:
    # The one shape of every action's SendGoal request: the goal's id, then the action's goal.
    return {"goal_id": uuid_values(goal_id), "goal": goal}


def adopted_goal_id(command: NavigateCommand) -> bytes | None:
    """Return the id of the goal a command asks to adopt (None: send ``goal`` instead).

    Raises ``ValueError`` when ``adopt_goal_id`` is not a goal id's text form (a UUID).
    """
    if command.adopt_goal_id is None:
        return None
    try:
        return goal_id_bytes(command.adopt_goal_id)
    except ValueError:
        raise ValueError(
            f"adopt_goal_id: {command.adopt_goal_id[:64]!r} is not a goal id (a UUID)"
        ) from None


def get_result_values(goal_id: bytes) -> dict[str, Any]:
    """Return the plain ``NavigateToPose_GetResult_Request`` values for a goal."""
    return {"goal_id": uuid_values(goal_id)}


def feedback_goal_id(message: Any) -> bytes:
    """Return the goal id a ``NavigateToPose_FeedbackMessage`` belongs to."""
    return bytes(bytearray(message.goal_id.uuid))


def progress_from_feedback(request_id: str, message: Any) -> NavProgress:
    """Convert a ``NavigateToPose_FeedbackMessage`` to :class:`NavProgress`."""
    feedback = message.feedback
    return NavProgress(
        request_id=request_id,
        current_pose=pose2d_from_pose_stamped(feedback.current_pose),
        distance_remaining=float(feedback.distance_remaining),
        navigation_time_s=stamp_to_seconds(feedback.navigation_time),
        estimated_time_remaining_s=stamp_to_seconds(feedback.estimated_time_remaining),
        number_of_recoveries=int(feedback.number_of_recoveries),
    )


def spin_progress(request_id: str, message: Any) -> SpinProgress:
    """Convert a ``Spin_FeedbackMessage`` to :class:`SpinProgress`."""
    return SpinProgress(
        request_id=request_id,
        angular_distance_traveled=float(message.feedback.angular_distance_traveled),
    )
