"""A followed goal's one :class:`NavResult`: Nav2's ``get_result``, else the robot's status.

A worker thread per goal asks ``get_result`` (bounded, again after a failure) until the goal's
result or its deadline; the robot's status saying the goal ended starts a grace
(:class:`StatusEnds`), and one more thread reports from the status the ends whose result did
not come within it, freeing the stuck follower.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable

from navigator.adapters.action import ActionClient
from navigator.config import NavigatorSettings
from navigator.core.results import (
    failed_result,
    result_from_response,
    result_from_status,
    result_pending,
    timeout_result,
    unknown_goal_result,
)
from navigator.core.runs import GoalTracker, NavigationRun, StatusEnds
from navigator.core.status import status_in
from shared import keys
from shared.action import goal_id_text
from shared.bus import Bus, Cancellation, publish_model
from shared.messages import NavResult
from shared.ros.codes import GoalStatus

log = logging.getLogger(__name__)

WATCH_PERIOD_S = 1.0
"""Longest the status-ends thread sleeps without a due goal (it also wakes on each new end)."""


class Follower:
    """Follows each goal taken on a robot to its one result; ``stop``: the navigator closes."""

    def __init__(
        self,
        bus: Bus,
        settings: NavigatorSettings,
        robots: dict[str, ActionClient],
        tracker: GoalTracker,
        stop: threading.Event,
    ) -> None:
        self._bus = bus
        self._settings = settings
        self._robots = robots
        self._tracker = tracker
        self._stop = stop
        self._ends = StatusEnds(settings.status_grace_s)
        self._ends_wake = threading.Condition()
        self._result_waits: dict[NavigationRun, Cancellation] = {}
        self._result_waits_lock = threading.Lock()

    def wake(self) -> None:
        """Wake the status-ends thread (to see ``stop``)."""
        with self._ends_wake:
            self._ends_wake.notify_all()

    def status_ended(self, run: NavigationRun) -> None:
        """Give ``run``'s result its grace, the robot's status having said the goal ended."""
        with self._ends_wake:
            self._ends.add(run, time.monotonic())
            self._ends_wake.notify_all()

    def follow(
        self, robot: ActionClient, run: NavigationRun, previous: NavigationRun | None
    ) -> None:
        """Publish ``run``'s one result once it is known (a thread's work); ``previous``: the
        run it preempts, canceled first."""
        try:
            if previous is not None:
                # Nav2 preempts on its side too; the explicit cancel makes the old goal end.
                reply = robot.cancel(previous)
                log.info(
                    "%s: %s preempts %s: %s",
                    robot.name,
                    run.request_id,
                    previous.request_id,
                    reply.message,
                )
            result = self._await_result(robot, run)
        except Exception:
            log.exception("%s: waiting for the result of %s failed", robot.name, run.request_id)
            result = failed_result(
                run.request_id,
                "the navigator failed while waiting for the result",
                final_pose=run.final_pose,
            )
        if run.emit_result(result, self._publisher(keys.nav_result(robot.name, run.request_id))):
            log.info(
                "%s: navigation %s ended %s %s",
                robot.name,
                run.request_id,
                result.outcome,
                result.error_msg,
            )
        self._tracker.remove(run)

    def watch_status_ends(self) -> None:
        """Report the goals whose end the status told and whose result did not follow."""
        while not self._stop.is_set():
            with self._ends_wake:
                due_at = self._ends.next_due()
                wait = WATCH_PERIOD_S if due_at is None else due_at - time.monotonic()
                if wait > 0:
                    self._ends_wake.wait(min(wait, WATCH_PERIOD_S))
            for run in self._ends.pop_due(time.monotonic()):
                self._end_from_status(self._robots[run.robot], run)

    def _end_from_status(self, robot: ActionClient, run: NavigationRun) -> None:
        status = run.robot_status
        if status is None or not status.terminal:
            return
        result = result_from_status(
            run.request_id, status, final_pose=run.final_pose, preempted_by=run.preempted_by
        )
        published = run.emit_result(
            result, self._publisher(keys.nav_result(robot.name, run.request_id))
        )
        with self._result_waits_lock:
            waiting = self._result_waits.get(run)
        if waiting is not None:
            waiting.cancel()  # its result query may be stuck: free the follower's thread
        if published:
            log.warning(
                "%s: the robot's status says goal %s of %s ended %s, and Nav2 gave no result "
                "within %g s: ended %s from the status",
                robot.name,
                goal_id_text(run.goal_id),
                run.request_id,
                status.name,
                self._settings.status_grace_s,
                result.outcome,
            )
        self._tracker.remove(run)

    def _await_result(self, robot: ActionClient, run: NavigationRun) -> NavResult:
        stop_waiting = Cancellation()
        with self._result_waits_lock:
            self._result_waits[run] = stop_waiting
        try:
            return self._poll_result(robot, run, stop_waiting)
        finally:
            with self._result_waits_lock:
                del self._result_waits[run]

    def _poll_result(
        self, robot: ActionClient, run: NavigationRun, stop_waiting: Cancellation
    ) -> NavResult:
        settings = self._settings
        deadline = time.monotonic() + settings.result_timeout_s
        while not self._stop.is_set() and not run.finished:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                canceled = robot.cancel(run)
                log.warning(
                    "%s: %s timed out; cancel: %s", robot.name, run.request_id, canceled.message
                )
                return timeout_result(
                    run.request_id,
                    settings.result_timeout_s,
                    cancel=canceled,
                    final_pose=run.final_pose,
                )
            try:
                response, why = robot.ask_result(
                    run.goal_id, timeout=remaining, cancel=stop_waiting
                )
            except ValueError as exc:
                return failed_result(
                    run.request_id, f"unreadable result from Nav2: {exc}", final_pose=run.final_pose
                )
            if response is not None:
                if int(response.status) == GoalStatus.UNKNOWN:
                    # rclcpp answers a goal id it does not know (any more) at once with UNKNOWN:
                    # the robot's status may still say how the goal ended.
                    readable, status = self._status_now(robot, run)
                    if status is not None and status.terminal:
                        return self._from_status(
                            robot, run, status, "Nav2 no longer knows its result"
                        )
                    if status is None or not readable:
                        return unknown_goal_result(
                            run.request_id, goal_id_text(run.goal_id), final_pose=run.final_pose
                        )
                    why = f"Nav2 does not know its result, yet its status is {status.name}"
                elif not result_pending(response):
                    return result_from_response(
                        run.request_id,
                        response,
                        final_pose=run.final_pose,
                        preempted_by=run.preempted_by,
                    )
                else:
                    why = f"Nav2 says the goal is still running (status {int(response.status)})"
            else:
                # The bridge may be restarting, and the subscription may have missed the end:
                # read the status. An end there gets its grace (then the status answers).
                self._status_now(robot, run)
            # The bridge fails long action queries after its own `queries_timeout`, and a
            # restarting bridge has no queryable at all: the goal may still be running, so ask
            # again until our own deadline.
            log.warning(
                "%s: no result yet for %s (%s); asking again", robot.name, run.request_id, why
            )
            self._stop.wait(min(settings.result_retry_s, max(0.0, deadline - time.monotonic())))
        return failed_result(
            run.request_id,
            "the navigator stopped before Nav2 reported a result",
            final_pose=run.final_pose,
        )

    def _status_now(
        self, robot: ActionClient, run: NavigationRun
    ) -> tuple[bool, GoalStatus | None]:
        """Return whether the robot's status could be read, and the goal's status in it.

        An end already heard on the status subscription is final and needs no new read; an
        end read here first gets its grace like one heard there.
        """
        known = run.robot_status
        if known is not None and known.terminal:
            return True, known
        arrays, problem = robot.read_status()
        if arrays is None:
            log.debug("%s: status of %s unknown: %s", robot.name, run.request_id, problem)
            return False, known
        status = status_in(arrays, run.goal_id)
        if status is not None and run.note_status(status):
            self.status_ended(run)
        return True, status

    def _from_status(
        self, robot: ActionClient, run: NavigationRun, status: GoalStatus, why: str
    ) -> NavResult:
        log.warning(
            "%s: result of %s from the robot's status (%s): %s",
            robot.name,
            run.request_id,
            status.name,
            why,
        )
        return result_from_status(
            run.request_id, status, final_pose=run.final_pose, preempted_by=run.preempted_by
        )

    def _publisher(self, key: str) -> Callable[[NavResult], None]:
        return lambda message: publish_model(self._bus, key, message)
