"""Nav2 ``NavigateToPose`` client logic, free of any transport.

The adapter moves CDR over the bridge keys; everything it needs to decide lives here:

- goal ids and the plain values of ``SendGoal`` / ``GetResult`` / ``CancelGoal`` requests,
- the mapping of Nav2's final status (and Jazzy's ``error_code`` / ``error_msg``) to a
  :class:`NavResult`, and of feedback to :class:`NavProgress`,
- :class:`NavigationRun`, which guarantees one result per goal and no progress after it,
- :class:`GoalTracker`, the goals in flight, at most one active per robot.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Callable
from typing import Any

from shared.action import RUNNING_STATUSES, ZERO_STAMP, uuid_values
from shared.messages import (
    CancelReply,
    NavigateCommand,
    NavOutcome,
    NavProgress,
    NavResult,
    Pose2D,
    Quaternion,
)
from shared.ros import (
    CancelReturn,
    GoalStatus,
    pose2d_from_pose_stamped,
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
    return {
        "goal_id": uuid_values(goal_id),
        "goal": {
            "pose": {
                "header": {"stamp": ZERO_STAMP, "frame_id": goal.frame_id},
                "pose": {
                    "position": position.model_dump(),
                    "orientation": orientation.model_dump(),
                },
            },
            "behavior_tree": command.behavior_tree,
        },
    }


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


def timeout_result(
    request_id: str, timeout_s: float, *, final_pose: Pose2D | None = None
) -> NavResult:
    """Return the result of a navigation that outlived ``timeout_s`` (and was canceled)."""
    return NavResult(
        request_id=request_id,
        outcome=NavOutcome.TIMEOUT,
        error_msg=f"Nav2 gave no result within {timeout_s:g} s; the goal was canceled",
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


_CANCEL_MESSAGES: dict[int, str] = {
    CancelReturn.ERROR_REJECTED: "Nav2 rejected the cancel request",
    CancelReturn.ERROR_UNKNOWN_GOAL_ID: "Nav2 does not know the goal",
    CancelReturn.ERROR_GOAL_TERMINATED: "the goal has already finished",
}


def cancel_reply_from_response(request_id: str, response: Any) -> CancelReply:
    """Convert a ``CancelGoal_Response`` to :class:`CancelReply`."""
    code = int(response.return_code)
    if code == CancelReturn.ERROR_NONE:
        return CancelReply(request_id=request_id, accepted=True, message="Nav2 is canceling")
    message = _CANCEL_MESSAGES.get(code, f"Nav2 answered the cancel with code {code}")
    return CancelReply(request_id=request_id, accepted=False, message=message)


class NavigationRun:
    """One goal sent to Nav2: its ids, last known pose, and the one-result guarantee.

    Feedback and the result travel separately through the bridge, so the last feedback can
    arrive after the result; :meth:`emit_progress` and :meth:`emit_result` publish under one
    lock and nothing is published once the result is out.
    """

    def __init__(self, robot: str, request_id: str, goal_id: bytes) -> None:
        self.robot = robot
        self.request_id = request_id
        self.goal_id = goal_id
        self.preempted_by: str | None = None
        self.final_pose: Pose2D | None = None
        self._finished = False
        self._lock = threading.Lock()

    @property
    def finished(self) -> bool:
        """Whether the result has been published."""
        with self._lock:
            return self._finished

    def emit_progress(self, progress: NavProgress, publish: Callable[[NavProgress], None]) -> bool:
        """Publish ``progress`` unless the result is already out; return whether it was."""
        with self._lock:
            if self._finished:
                return False
            self.final_pose = progress.current_pose
            publish(progress)
            return True

    def emit_result(self, result: NavResult, publish: Callable[[NavResult], None]) -> bool:
        """Publish ``result`` if it is the first one; return whether it was."""
        with self._lock:
            if self._finished:
                return False
            self._finished = True
            publish(result)
            return True


class GoalTracker:
    """Goals in flight: found by goal id (feedback) or request id (cancel); one active per robot.

    A run is *registered* before its goal is sent (feedback may beat the ``SendGoal`` answer),
    becomes the robot's *active* run once Nav2 accepts it, and is *removed* when it ends.
    """

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._by_goal: dict[bytes, NavigationRun] = {}
        self._active: dict[str, NavigationRun] = {}

    def register(self, run: NavigationRun) -> bool:
        """Track ``run``; refuse (False) if its request is already navigating on that robot."""
        with self._lock:
            if self._find(run.robot, run.request_id) is not None:
                return False
            self._by_goal[run.goal_id] = run
            return True

    def activate(self, run: NavigationRun) -> NavigationRun | None:
        """Make ``run`` its robot's active goal; return the run it preempts, if any."""
        with self._lock:
            previous = self._active.get(run.robot)
            self._active[run.robot] = run
            # A run whose result is out is over, even if its thread has not removed it yet.
            if previous is not None and previous is not run and not previous.finished:
                previous.preempted_by = run.request_id
                return previous
            return None

    def remove(self, run: NavigationRun) -> None:
        """Stop tracking ``run`` (it ended, or Nav2 never took it)."""
        with self._lock:
            self._by_goal.pop(run.goal_id, None)
            if self._active.get(run.robot) is run:
                del self._active[run.robot]

    def by_goal(self, goal_id: bytes) -> NavigationRun | None:
        """Return the run of a goal id."""
        with self._lock:
            return self._by_goal.get(goal_id)

    def by_request(self, robot: str, request_id: str) -> NavigationRun | None:
        """Return the run of a request on a robot."""
        with self._lock:
            return self._find(robot, request_id)

    def active(self, robot: str) -> NavigationRun | None:
        """Return the goal a robot is pursuing now."""
        with self._lock:
            return self._active.get(robot)

    def _find(self, robot: str, request_id: str) -> NavigationRun | None:
        for run in self._by_goal.values():
            if run.robot == robot and run.request_id == request_id:
                return run
        return None
