"""What the robot's word on a navigation means for its request: the result the robot's action
status gives a goal, and the error a failed navigation ends its request with."""

from __future__ import annotations

from shared.messages import ErrorCode, ErrorInfo, NavOutcome, NavResult
from shared.ros.codes import GoalStatus, nav2_error_text


def result_from_status(request_id: str, status: GoalStatus) -> NavResult:
    """The result the robot's own status list gives a goal (it carries no error code)."""
    outcomes = {
        GoalStatus.SUCCEEDED: NavOutcome.SUCCEEDED,
        GoalStatus.CANCELED: NavOutcome.CANCELED,
    }
    return NavResult(
        request_id=request_id,
        outcome=outcomes.get(status, NavOutcome.ABORTED),
        error_msg=""
        if status is GoalStatus.SUCCEEDED
        else f"the robot's action server reports the goal {status.name}",
    )


def navigation_error(result: NavResult, label: str) -> ErrorInfo:
    """The error a navigation that neither succeeded nor was canceled ends its request with."""
    code = (
        ErrorCode.TIMEOUT if result.outcome is NavOutcome.TIMEOUT else ErrorCode.NAVIGATION_FAILED
    )
    # Nav2's code says what went wrong in words; its message (often empty) adds detail.
    explained = nav2_error_text(result.error_code)
    if explained is None:
        detail = result.error_msg or f"error code {result.error_code}"
    else:
        detail = explained + (f" — {result.error_msg}" if result.error_msg else "")
    return ErrorInfo(code=code, message=f"Could not reach the {label}: {detail}")
