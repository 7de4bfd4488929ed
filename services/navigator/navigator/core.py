"""Nav2 ``NavigateToPose`` client logic, free of any transport.

The adapter moves CDR over the bridge keys; everything it needs to decide lives here:

- goal ids and the plain values of ``SendGoal`` / ``GetResult`` / ``CancelGoal`` requests,
- the mapping of Nav2's final status (and Jazzy's ``error_code`` / ``error_msg``) to a
  :class:`NavResult`, and of feedback to :class:`NavProgress`,
- the robot's own word on a goal (its ``GoalStatusArray``) when ``GetResult`` cannot answer:
  which status a goal has, the result a status-only end gives, an adopted goal's id,
- :class:`NavigationRun`, which guarantees one result per goal and no progress after it,
- :class:`GoalTracker`, the goals in flight, at most one active per robot,
- :class:`StatusEnds`, goals the status says ended, given a grace for ``GetResult``'s answer.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Callable
from typing import Any

from shared.action import RUNNING_STATUSES, ZERO_STAMP, goal_id_bytes, status_of, uuid_values
from shared.messages import (
    CancelReply,
    ErrorCode,
    ErrorInfo,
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
    GoalStatusRecord,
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
    (``unreachable``: no Nav2 there at all). Anything else is ``stop_unconfirmed``: the robot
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
            f"robot was not given the {what}",
        )
    return ErrorInfo(
        code=unconfirmed,
        message=f"{said}; its cancel was not answered ({cancel.message}) and the robot's "
        f"action status is unknown: the robot may have the {what}, and may still be moving",
    )


class NavigationRun:
    """One goal followed on a robot: its ids, last known pose and status, one result only.

    Feedback and the result travel separately through the bridge, so the last feedback can
    arrive after the result; :meth:`emit_progress` and :meth:`emit_result` publish under one
    lock and nothing is published once the result is out. ``adopted``: the goal was already on
    the robot (sent by a navigator since gone), not sent by this one. A sent goal is *taken*
    once Nav2 accepted it (an adopted one is from the start): only then is its end reported.
    """

    def __init__(
        self, robot: str, request_id: str, goal_id: bytes, *, adopted: bool = False
    ) -> None:
        self.robot = robot
        self.request_id = request_id
        self.goal_id = goal_id
        self.adopted = adopted
        self.preempted_by: str | None = None
        self.final_pose: Pose2D | None = None
        self._taken = adopted
        self._status: GoalStatus | None = None
        self._finished = False
        self._lock = threading.Lock()

    @property
    def finished(self) -> bool:
        """Whether the result has been published."""
        with self._lock:
            return self._finished

    @property
    def taken(self) -> bool:
        """Whether Nav2 accepted the goal (or it was adopted from the robot)."""
        with self._lock:
            return self._taken

    def take(self) -> bool:
        """Record that Nav2 accepted the goal; return whether the robot already said it ended."""
        with self._lock:
            self._taken = True
            return self._status is not None and self._status.terminal

    @property
    def robot_status(self) -> GoalStatus | None:
        """The goal's last status the robot's action server published (None: none heard)."""
        with self._lock:
            return self._status

    def note_status(self, status: GoalStatus) -> bool:
        """Record the robot's word on the goal; return whether it newly says the goal ended.

        An end is kept: a later sample cannot take it back (samples may arrive out of order).
        """
        with self._lock:
            if self._status is not None and self._status.terminal:
                return False
            self._status = status
            return status.terminal and self._taken and not self._finished

    def emit_progress(self, progress: NavProgress, publish: Callable[[NavProgress], None]) -> bool:
        """Publish ``progress`` unless the result is already out; return whether it was."""

        def send() -> None:
            self.final_pose = progress.current_pose
            publish(progress)

        return self.unless_ended(send)

    def unless_ended(self, publish: Callable[[], None]) -> bool:
        """Run ``publish`` unless the result is already out; return whether it ran."""
        with self._lock:
            if self._finished:
                return False
            publish()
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
    becomes the robot's *active* run once Nav2 accepts it (an adopted run only if the robot has
    no other), and is *removed* when it ends. A run whose result is out no longer counts.
    """

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._by_goal: dict[bytes, NavigationRun] = {}
        self._active: dict[str, NavigationRun] = {}

    def register(self, run: NavigationRun) -> NavigationRun | None:
        """Track ``run``, or return the unfinished run in its way (:meth:`conflict`)."""
        with self._lock:
            conflict = self._conflict(run)
            if conflict is None:
                self._by_goal[run.goal_id] = run
            return conflict

    def conflict(self, run: NavigationRun) -> NavigationRun | None:
        """Return the unfinished run of ``run``'s request on its robot, or of ``run``'s goal."""
        with self._lock:
            return self._conflict(run)

    def activate(self, run: NavigationRun) -> NavigationRun | None:
        """Make ``run`` its robot's active goal; return the run it preempts, if any."""
        with self._lock:
            previous = self._active.get(run.robot)
            self._active[run.robot] = run
            if previous is not None and previous is not run and not previous.finished:
                previous.preempted_by = run.request_id
                return previous
            return None

    def activate_if_idle(self, run: NavigationRun) -> bool:
        """Make ``run`` the robot's active goal unless another one is; preempt nothing."""
        with self._lock:
            current = self._active.get(run.robot)
            if current is not None and current is not run and not current.finished:
                return False
            self._active[run.robot] = run
            return True

    def remove(self, run: NavigationRun) -> None:
        """Stop tracking ``run`` (it ended, or Nav2 never took it)."""
        with self._lock:
            # The goal may be followed again by a newer run (adopted once more): keep that one.
            if self._by_goal.get(run.goal_id) is run:
                del self._by_goal[run.goal_id]
            if self._active.get(run.robot) is run:
                del self._active[run.robot]

    def by_goal(self, goal_id: bytes) -> NavigationRun | None:
        """Return the run of a goal id."""
        with self._lock:
            return self._by_goal.get(goal_id)

    def by_request(self, robot: str, request_id: str) -> NavigationRun | None:
        """Return the unfinished run of a request on a robot."""
        with self._lock:
            return self._find(robot, request_id)

    def active(self, robot: str) -> NavigationRun | None:
        """Return the goal a robot is pursuing now."""
        with self._lock:
            return self._active.get(robot)

    def runs(self, robot: str | None = None) -> list[NavigationRun]:
        """Return the unfinished runs (of one robot, or of all)."""
        with self._lock:
            return [
                run
                for run in self._by_goal.values()
                if not run.finished and (robot is None or run.robot == robot)
            ]

    def _conflict(self, run: NavigationRun) -> NavigationRun | None:
        same_request = self._find(run.robot, run.request_id)
        if same_request is not None:
            return same_request
        same_goal = self._by_goal.get(run.goal_id)
        return same_goal if same_goal is not None and not same_goal.finished else None

    def _find(self, robot: str, request_id: str) -> NavigationRun | None:
        for run in self._by_goal.values():
            if run.robot == robot and run.request_id == request_id and not run.finished:
                return run
        return None


class StatusEnds:
    """Goals the robot's status says ended, each given ``grace_s`` for ``GetResult`` to answer.

    ``GetResult`` carries Nav2's error code and message, so it is preferred; a goal still
    without a result when its grace is over (a bridge restarting, a result query stuck) is
    reported from the status alone.
    """

    def __init__(self, grace_s: float) -> None:
        self._grace_s = grace_s
        self._due: dict[NavigationRun, float] = {}
        self._lock = threading.Lock()

    def add(self, run: NavigationRun, now: float) -> None:
        """Start ``run``'s grace at ``now`` (monotonic seconds)."""
        with self._lock:
            self._due.setdefault(run, now + self._grace_s)

    def next_due(self) -> float | None:
        """Return when the next grace ends (None: nothing waits)."""
        with self._lock:
            return min(self._due.values(), default=None)

    def pop_due(self, now: float) -> list[NavigationRun]:
        """Remove and return the runs whose grace is over and that still have no result."""
        with self._lock:
            due = [run for run, at in self._due.items() if at <= now or run.finished]
            for run in due:
                del self._due[run]
        return [run for run in due if not run.finished]
