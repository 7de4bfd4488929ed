"""The robot's own word on its goals: its ``GoalStatusArray`` and Nav2's cancel answers.

Which goals run, a goal's status, a cancel answer in words, and what a goal whose send got no
usable answer means for the robot (:func:`unanswered_goal_error`).
"""

from __future__ import annotations

from typing import Any

from shared.action import RUNNING_STATUSES, status_of
from shared.messages import CancelReply, ErrorCode, ErrorInfo
from shared.ros.cdr import GoalStatusRecord
from shared.ros.codes import CancelReturn, GoalStatus


def running_goals(statuses: list[GoalStatusRecord]) -> list[tuple[bytes, GoalStatus]]:
    """Return the goals a GoalStatusArray lists as still running, with their status."""
    running = []
    for goal_id, _sec, _nanosec, number in statuses:
        if number in RUNNING_STATUSES:
            running.append((goal_id, GoalStatus(number)))
    return running


def status_in(arrays: list[list[GoalStatusRecord]], goal_id: bytes) -> GoalStatus | None:
    """Return a goal's status in one or more GoalStatusArrays: the furthest along wins.

    A goal only moves forward (accepted, executing, canceling, ended), so where two samples
    disagree the later one has the higher number. None: no array lists the goal.
    """
    found = [s for s in (status_of(statuses, goal_id) for statuses in arrays) if s is not None]
    return max(found, default=None)


_CANCEL_MESSAGES: dict[int, str] = {
    CancelReturn.ERROR_REJECTED: "Nav2 rejected the cancel request",
    CancelReturn.ERROR_UNKNOWN_GOAL_ID: "Nav2 does not know the goal",
}


def cancel_reply_from_response(
    request_id: str, goal_id: bytes, response: Any, *, known: GoalStatus | None = None
) -> CancelReply:
    """Convert a ``CancelGoal_Response`` to :class:`CancelReply`.

    ``accepted`` says only that Nav2 took the cancel (the goal is CANCELING), not that the
    robot stopped: the goal's result says how it ended. ``known`` is the goal's last status
    heard from the robot, to explain a refusal.
    """
    code = int(response.return_code)
    if code == CancelReturn.ERROR_NONE:
        listed = any(bytes(bytearray(g.goal_id.uuid)) == goal_id for g in response.goals_canceling)
        if listed:
            message = (
                "Nav2 accepted the cancel: the goal is CANCELING; the robot has stopped only "
                "once the goal's result says CANCELED"
            )
            return CancelReply(request_id=request_id, accepted=True, message=message)
        message = "Nav2 answered the cancel without listing the goal among those canceling"
    elif code == CancelReturn.ERROR_GOAL_TERMINATED:
        # rcl_action answers this for a goal already CANCELING too, not only for a finished one.
        if known == GoalStatus.CANCELING:
            message = "Nav2 is already canceling the goal (an earlier cancel was accepted)"
        elif known is not None and known.terminal:
            message = f"the goal has already ended ({known.name})"
        else:
            message = "Nav2 says the goal is no longer cancelable: it is canceling or has ended"
    else:
        message = _CANCEL_MESSAGES.get(code, f"Nav2 answered the cancel with code {code}")
    return CancelReply(request_id=request_id, accepted=False, message=message)


def unanswered_goal_error(
    said: str,
    what: str,
    *,
    cancel: CancelReply,
    cancel_code: int | None,
    status: GoalStatus | None,
    status_read: bool,
    unreachable: bool,
) -> ErrorInfo:
    """Say what a goal whose send got no usable answer (``said``: why) means for the robot.

    Nav2 may have taken the goal all the same (its answer lost on the way back), so the goal
    was canceled and the robot asked. It was not given the goal, or is not pursuing it, only
    when the robot says so: the goal's status shows an end, Nav2's cancel answer does not know
    it (``cancel_code`` ERROR_UNKNOWN_GOAL_ID), the robot's action status (``status_read``)
    lists it nowhere, or nothing on the robot's side answered the send nor the cancel
    (``unreachable``: most likely no Nav2 there at all, the one verdict not on the robot's
    word, and its message says so). Anything else is ``stop_unconfirmed``: the robot
    may be moving. ``status``: the goal's last status heard from the robot (None: not listed).
    """
    unavailable, unconfirmed = ErrorCode.NAVIGATION_UNAVAILABLE, ErrorCode.STOP_UNCONFIRMED
    if status is not None and status.terminal:
        return ErrorInfo(
            code=unavailable,
            message=f"{said}; Nav2 had taken the {what} all the same, and it has ended "
            f"({status.name}): the robot is not pursuing it",
        )
    if status is not None:
        cancel_said = "Nav2 accepted its cancel" if cancel.accepted else cancel.message
        return ErrorInfo(
            code=unconfirmed,
            message=f"{said}; yet the robot lists the {what} {status.name} ({cancel_said}) "
            "and has not confirmed it stopped: the robot may still be moving",
        )
    if cancel_code == CancelReturn.ERROR_UNKNOWN_GOAL_ID:
        return ErrorInfo(
            code=unavailable,
            message=f"{said}; Nav2 has no such {what} (its cancel found none): the robot was "
            f"not given the {what}",
        )
    if cancel_code is not None:  # Nav2 knows the goal: it took it
        return ErrorInfo(
            code=unconfirmed,
            message=f"{said}; Nav2 had taken the {what} all the same ({cancel.message}), and "
            "nothing confirmed the robot stopped: the robot may still be moving",
        )
    if status_read:
        return ErrorInfo(
            code=unavailable,
            message=f"{said}; the robot's action status does not list the {what}: the robot "
            f"was not given the {what}",
        )
    if unreachable:
        return ErrorInfo(
            code=unavailable,
            message=f"{said}; nothing answered its cancel either (no Nav2 reachable): the "
            f"robot most likely never got the {what}, but nothing on its side can confirm it "
            "(had a link dropped after handing it over, the robot would be moving)",
        )
    return ErrorInfo(
        code=unconfirmed,
        message=f"{said}; its cancel was not answered ({cancel.message}) and the robot's "
        f"action status is unknown: the robot may have the {what}, and may still be moving",
    )
