"""How a goal or a spin ended, as one :class:`NavResult`.

From Nav2's ``GetResult`` answer (Jazzy's ``error_code`` / ``error_msg``, Spin's 7xx codes in
words), from the robot's status alone when that answer cannot come, or after a timeout.
"""

from __future__ import annotations

from typing import Any

from shared.action import RUNNING_STATUSES
from shared.messages import CancelReply, NavOutcome, NavResult, Pose2D, SpinCommand
from shared.ros.codes import GoalStatus, spin_error_text


def result_pending(response: Any) -> bool:
    """Whether a ``GetResult`` answer only says the goal is still running (ask again)."""
    # A server whose own wait ran out answers with the goal's current, non-final status.
    return int(response.status) in RUNNING_STATUSES


def _status_name(status: int) -> str:
    try:
        return GoalStatus(status).name
    except ValueError:  # a status outside action_msgs' enum: show the number
        return str(status)


def result_from_response(
    request_id: str,
    response: Any,
    *,
    final_pose: Pose2D | None = None,
    preempted_by: str | None = None,
) -> NavResult:
    """Convert a ``NavigateToPose_GetResult_Response`` to :class:`NavResult`.

    Jazzy's result carries ``error_code`` / ``error_msg``; Humble's is empty, so both default.
    A goal this navigator preempted ends ``canceled`` whatever Nav2 called it (Nav2 aborts the
    goal it preempts), unless it had already succeeded.
    """
    status = int(response.status)
    error_code = int(getattr(response.result, "error_code", 0))
    error_msg = str(getattr(response.result, "error_msg", ""))
    name = _status_name(status)
    if status == GoalStatus.SUCCEEDED:
        outcome = NavOutcome.SUCCEEDED
    elif preempted_by is not None:
        outcome = NavOutcome.CANCELED
        error_msg = f"preempted by navigation request {preempted_by}"
    elif status == GoalStatus.CANCELED:
        outcome = NavOutcome.CANCELED
        error_msg = error_msg or "Nav2 canceled the goal"
    elif status == GoalStatus.ABORTED:
        outcome = NavOutcome.ABORTED
        error_msg = error_msg or f"Nav2 aborted the goal (error code {error_code})"
    else:
        outcome = NavOutcome.ABORTED
        error_msg = f"Nav2 answered the result request with status {name}, not a final status"
    return NavResult(
        request_id=request_id,
        outcome=outcome,
        error_code=error_code,
        error_msg=error_msg,
        final_pose=final_pose,
    )


def spin_result(request_id: str, response: Any, *, preempted_by: str | None = None) -> NavResult:
    """Convert a ``Spin_GetResult_Response`` to :class:`NavResult` (Spin's codes in words)."""
    result = result_from_response(request_id, response, preempted_by=preempted_by)
    text = spin_error_text(result.error_code)
    if text is not None and preempted_by is None:
        detail = f": {result.error_msg}" if result.error_msg else ""
        result = result.model_copy(update={"error_msg": f"{text}{detail}"})
    return result


SPIN_SLACK_S = 10.0
"""How much longer than a spin's time allowance its result is waited for (Nav2 ends it then)."""


def spin_deadline_s(command: SpinCommand, result_timeout_s: float) -> float:
    """Return how long to wait for a spin's result before canceling it."""
    if command.time_allowance_s <= 0.0:
        return result_timeout_s
    return min(result_timeout_s, command.time_allowance_s + SPIN_SLACK_S)


def timeout_result(
    request_id: str,
    timeout_s: float,
    *,
    cancel: CancelReply | None = None,
    final_pose: Pose2D | None = None,
) -> NavResult:
    """Return the result of a navigation that outlived ``timeout_s``; ``cancel``: its cancel's.

    Only a cancel Nav2 accepted is called one; otherwise the robot may still be moving.
    """
    said = f"Nav2 gave no result within {timeout_s:g} s"
    if cancel is not None and cancel.accepted:
        error_msg = f"{said}; Nav2 accepted a cancel of the goal (CANCELING)"
    elif cancel is not None:
        error_msg = (
            f"{said}; the goal's cancel was not accepted ({cancel.message}): the robot may "
            "still be moving"
        )
    else:
        error_msg = said
    return NavResult(
        request_id=request_id,
        outcome=NavOutcome.TIMEOUT,
        error_msg=error_msg,
        final_pose=final_pose,
    )


def failed_result(request_id: str, message: str, *, final_pose: Pose2D | None = None) -> NavResult:
    """Return an aborted result for a navigation whose outcome Nav2 did not report legibly."""
    return NavResult(
        request_id=request_id,
        outcome=NavOutcome.ABORTED,
        error_msg=message,
        final_pose=final_pose,
    )


def result_from_status(
    request_id: str,
    status: GoalStatus,
    *,
    final_pose: Pose2D | None = None,
    preempted_by: str | None = None,
) -> NavResult:
    """Return the result of a goal whose end only the robot's status told (no ``GetResult``).

    The status says how the goal ended but not Nav2's ``error_code`` / ``error_msg``: the
    message says so. Raises ``ValueError`` for a status that is not an end.
    """
    if not status.terminal:
        raise ValueError(f"{status.name} is not a final status")
    if status == GoalStatus.SUCCEEDED:
        outcome, error_msg = NavOutcome.SUCCEEDED, ""
    elif preempted_by is not None:
        outcome, error_msg = NavOutcome.CANCELED, f"preempted by navigation request {preempted_by}"
    elif status == GoalStatus.CANCELED:
        outcome = NavOutcome.CANCELED
        error_msg = (
            "the robot's action status says the goal was CANCELED (Nav2's result was not read)"
        )
    else:
        outcome = NavOutcome.ABORTED
        error_msg = (
            "the robot's action status says Nav2 ABORTED the goal (its error code was not read)"
        )
    return NavResult(
        request_id=request_id, outcome=outcome, error_msg=error_msg, final_pose=final_pose
    )


def unknown_goal_result(
    request_id: str, goal_id: str, *, final_pose: Pose2D | None = None
) -> NavResult:
    """Return the result of a goal the robot's action server no longer knows at all."""
    return failed_result(
        request_id,
        f"the robot's action server no longer knows goal {goal_id} (it restarted, or the goal "
        "ended so long ago that it forgot it): how the goal ended is unknown",
        final_pose=final_pose,
    )
