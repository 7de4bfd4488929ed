"""Nav2 ``Spin`` client logic, free of any transport: goal values, feedback, the result.

The result maps as NavigateToPose's (:func:`navigator.core.result_from_response`), with Spin's
own error codes (7xx) explained in words.
"""

from __future__ import annotations

from typing import Any

from navigator.core import result_from_response
from shared.action import uuid_values
from shared.messages import NavResult, SpinCommand, SpinProgress
from shared.ros import seconds_to_stamp, spin_error_text

SPIN_SLACK_S = 10.0
"""How much longer than a spin's time allowance its result is waited for (Nav2 ends it then)."""


def spin_goal_values(goal_id: bytes, command: SpinCommand) -> dict[str, Any]:
    """Return the plain ``Spin_SendGoal_Request`` values of a command."""
    return {
        "goal_id": uuid_values(goal_id),
        "goal": {
            "target_yaw": command.angle,
            "time_allowance": seconds_to_stamp(command.time_allowance_s),
        },
    }


def spin_deadline_s(command: SpinCommand, result_timeout_s: float) -> float:
    """Return how long to wait for a spin's result before canceling it."""
    if command.time_allowance_s <= 0.0:
        return result_timeout_s
    return min(result_timeout_s, command.time_allowance_s + SPIN_SLACK_S)


def spin_progress(request_id: str, message: Any) -> SpinProgress:
    """Convert a ``Spin_FeedbackMessage`` to :class:`SpinProgress`."""
    return SpinProgress(
        request_id=request_id,
        angular_distance_traveled=float(message.feedback.angular_distance_traveled),
    )


def spin_result(request_id: str, response: Any, *, preempted_by: str | None = None) -> NavResult:
    """Convert a ``Spin_GetResult_Response`` to :class:`NavResult` (Spin's codes in words)."""
    result = result_from_response(request_id, response, preempted_by=preempted_by)
    text = spin_error_text(result.error_code)
    if text is not None and preempted_by is None:
        detail = f": {result.error_msg}" if result.error_msg else ""
        result = result.model_copy(update={"error_msg": f"{text}{detail}"})
    return result
