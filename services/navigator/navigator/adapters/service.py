"""The navigator on a bus: langnav's navigate keys in, a robot's Nav2 action keys out.

Per robot it serves ``navigate`` and ``navigate/*/cancel`` and subscribes to the action's
feedback and status (and, through :class:`SpinClient`, ``spin`` for Nav2's Spin). Each followed
goal (sent, or adopted from the robot's status) gets a worker thread that waits (bounded) for
its result and publishes exactly one :class:`NavResult`;
feedback is relayed as :class:`NavProgress` until then. One more thread reports the goals the
robot's status says ended but whose result does not come (:class:`StatusEnds`), and one logs,
at start, the goals the robot is still running that nobody here follows.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from typing import Any

from navigator.adapters.action import NAVIGATE_TO_POSE, ActionClient
from navigator.adapters.answers import reason
from navigator.adapters.spin import SpinClient
from navigator.config import NavigatorSettings
from navigator.core import (
    GoalTracker,
    NavigationRun,
    StatusEnds,
    adopted_goal_id,
    failed_result,
    feedback_goal_id,
    progress_from_feedback,
    result_from_response,
    result_from_status,
    result_pending,
    running_goals,
    send_goal_values,
    status_in,
    timeout_result,
    unknown_goal_result,
)
from shared import keys
from shared.action import goal_id_text, new_goal_id, status_of
from shared.bus import (
    Bus,
    Cancellation,
    Closeable,
    Query,
    Sample,
    publish_model,
    reply_error,
    reply_model,
)
from shared.messages import (
    CancelReply,
    ErrorCode,
    ErrorInfo,
    NavigateAccepted,
    NavigateCommand,
    NavProgress,
    NavResult,
    decode,
)
from shared.ros import GoalStatus, read_goal_statuses

log = logging.getLogger(__name__)

SERVICE = "navigator"
WATCH_PERIOD_S = 1.0
"""Longest the status-ends thread sleeps without a due goal (it also wakes on each new end)."""


class NavigatorService:
    """Nav2 ``NavigateToPose`` client for every configured robot."""

    def __init__(self, bus: Bus, settings: NavigatorSettings) -> None:
        self._bus = bus
        self._settings = settings
        self._robots = [
            ActionClient(bus, robot, robot.topics.navigate_to_pose, NAVIGATE_TO_POSE, settings)
            for robot in settings.robots
        ]
        self._by_name = {robot.name: robot for robot in self._robots}
        self._tracker = GoalTracker()
        self._ends = StatusEnds(settings.status_grace_s)
        self._ends_wake = threading.Condition()
        self._result_waits: dict[NavigationRun, Cancellation] = {}
        self._result_waits_lock = threading.Lock()
        self._handles: list[Closeable] = []
        self._threads: set[threading.Thread] = set()
        self._threads_lock = threading.Lock()
        self._stop = threading.Event()
        self._spins = SpinClient(bus, settings, self._spawn)

    def start(self) -> None:
        """Declare the queryables and subscriptions, then the liveliness token."""
        for robot in self._robots:
            self._handles.append(
                self._bus.subscribe(robot.keys.feedback, self._bind(self._on_feedback, robot))
            )
            self._handles.append(
                self._bus.subscribe(robot.keys.status, self._bind(self._on_status, robot))
            )
            self._handles.append(
                self._bus.serve(keys.navigate(robot.name), self._bind(self._on_navigate, robot))
            )
            self._handles.append(
                self._bus.serve(
                    keys.nav_cancel(robot.name, keys.ANY), self._bind(self._on_cancel, robot)
                )
            )
        self._spins.start()
        self._spawn("status-ends", self._watch_status_ends)
        self._spawn("goals-at-start", self._log_goals_at_start)
        self._handles.append(self._bus.declare_token(keys.alive(SERVICE, self._settings.instance)))
        log.info("navigator serving robots %s", [r.name for r in self._robots])

    def close(self, join_timeout_s: float = 5.0) -> None:
        """Cancel the goals in flight (nobody would follow them), then undeclare everything.

        A process killed outright (SIGKILL) cancels nothing: its goals run on, and a restarted
        navigator adopts them when asked (``NavigateCommand.adopt_goal_id``).
        """
        self._stop.set()
        with self._ends_wake:
            self._ends_wake.notify_all()
        for run in self._tracker.runs():
            known = run.robot_status
            if known is not None and known.terminal:
                continue  # ended on the robot; its result is on its way
            reply = self._by_name[run.robot].cancel(run)
            log.info("shutting down: cancel of %s: %s", run.request_id, reply.message)
        self._spins.close()
        deadline = time.monotonic() + join_timeout_s
        with self._threads_lock:
            threads = list(self._threads)
        for thread in threads:
            thread.join(timeout=max(0.0, deadline - time.monotonic()))
        for handle in reversed(self._handles):
            handle.close()
        self._handles.clear()

    # ------------------------------------------------------------ handlers

    @staticmethod
    def _bind(
        method: Callable[[ActionClient, Any], None], robot: ActionClient
    ) -> Callable[[Any], None]:
        return lambda arg: method(robot, arg)

    def _on_navigate(self, robot: ActionClient, query: Query) -> None:
        try:
            command = decode(NavigateCommand, query.payload)
            adopt = adopted_goal_id(command)
            goal_id = adopt if adopt is not None else new_goal_id()
            request = (
                None
                if adopt is not None
                else robot.goal_request(send_goal_values(goal_id, command))
            )
        except ValueError as exc:
            reply_error(query, ErrorCode.INVALID_REQUEST, f"invalid NavigateCommand: {reason(exc)}")
            return
        if self._stop.is_set():
            stopping = ErrorInfo(
                code=ErrorCode.NAVIGATION_UNAVAILABLE, message="the navigator is shutting down"
            )
            reply_model(
                query,
                NavigateAccepted(request_id=command.request_id, accepted=False, error=stopping),
            )
            return
        run = NavigationRun(robot.name, command.request_id, goal_id, adopted=request is None)
        if request is None:
            self._adopt(robot, query, run)
            return
        conflict = self._tracker.register(run)
        if conflict is not None:
            self._reply_conflict(robot, query, run, conflict)
            return
        error = robot.send(run, request)
        if error is not None:
            self._tracker.remove(run)
            reply_model(
                query, NavigateAccepted(request_id=run.request_id, accepted=False, error=error)
            )
            return
        previous = self._tracker.activate(run)
        if run.take():  # the robot's status told the end before Nav2's answer came
            self._status_ended(run)
        log.info(
            "%s: goal %s of request %s accepted (%.2f, %.2f in %s)",
            robot.name,
            goal_id_text(goal_id),
            run.request_id,
            command.goal.position.x,
            command.goal.position.y,
            command.goal.frame_id,
        )
        reply_model(
            query,
            NavigateAccepted(
                request_id=run.request_id, accepted=True, goal_id=goal_id_text(goal_id)
            ),
        )
        self._spawn(f"follow-{run.request_id}", self._follow, robot, run, previous)

    def _adopt(self, robot: ActionClient, query: Query, run: NavigationRun) -> None:
        """Follow a goal already on the robot, as the robot's own status describes it."""
        text = goal_id_text(run.goal_id)
        conflict = self._tracker.conflict(run)
        if conflict is not None:  # answered without asking the robot again
            self._reply_conflict(robot, query, run, conflict)
            return

        def refuse(code: ErrorCode, message: str) -> None:
            log.warning(
                "%s: goal %s not adopted for %s: %s", robot.name, text, run.request_id, message
            )
            error = ErrorInfo(code=code, message=message)
            reply_model(
                query, NavigateAccepted(request_id=run.request_id, accepted=False, error=error)
            )

        arrays, problem = robot.read_status()
        if arrays is None:
            refuse(
                ErrorCode.NAVIGATION_UNAVAILABLE,
                f"cannot adopt goal {text}: the robot's action status is unknown ({problem})",
            )
            return
        status = status_in(arrays, run.goal_id)
        if status is None:
            refuse(
                ErrorCode.NAVIGATION_FAILED,
                f"the robot's action server does not list goal {text}: it never had it, it "
                "restarted, or the goal ended too long ago; there is nothing to follow",
            )
            return
        ended = run.note_status(status)
        conflict = self._tracker.register(run)
        if conflict is not None:  # adopted by a concurrent command meanwhile
            self._reply_conflict(robot, query, run, conflict)
            return
        if ended:
            self._status_ended(run)
        else:
            self._tracker.activate_if_idle(run)
        log.info(
            "%s: adopted goal %s (%s on the robot) for request %s",
            robot.name,
            text,
            status.name,
            run.request_id,
        )
        reply_model(query, NavigateAccepted(request_id=run.request_id, accepted=True, goal_id=text))
        self._spawn(f"follow-{run.request_id}", self._follow, robot, run, None)

    def _reply_conflict(
        self, robot: ActionClient, query: Query, run: NavigationRun, conflict: NavigationRun
    ) -> None:
        if run.adopted and (conflict.request_id, conflict.goal_id) == (run.request_id, run.goal_id):
            # The same adoption again (a retried command): the one in progress answers for it.
            log.info(
                "%s: goal %s is already followed for %s",
                robot.name,
                goal_id_text(run.goal_id),
                run.request_id,
            )
            reply_model(
                query,
                NavigateAccepted(
                    request_id=run.request_id, accepted=True, goal_id=goal_id_text(run.goal_id)
                ),
            )
            return
        if conflict.request_id == run.request_id:
            message = (
                f"request {run.request_id} is already navigating on {robot.name} "
                f"(goal {goal_id_text(conflict.goal_id)})"
            )
        else:
            message = (
                f"goal {goal_id_text(run.goal_id)} is already followed on {robot.name} "
                f"for request {conflict.request_id}"
            )
        reply_error(query, ErrorCode.INVALID_REQUEST, message)

    def _on_cancel(self, robot: ActionClient, query: Query) -> None:
        prefix, suffix = f"{keys.navigate(robot.name)}/", "/cancel"
        request_id = query.key.removeprefix(prefix).removesuffix(suffix)
        if "*" in request_id or "$" in request_id or "/" in request_id:
            reply_error(query, ErrorCode.INVALID_REQUEST, "cancel one request id, not a pattern")
            return
        run = self._tracker.by_request(robot.name, request_id)
        if run is None:
            reply_model(
                query,
                CancelReply(
                    request_id=request_id,
                    accepted=False,
                    message=f"no navigation in progress for request {request_id}",
                ),
            )
            return
        reply = robot.cancel(run)
        log.info("%s: cancel of %s: %s", robot.name, request_id, reply.message)
        reply_model(query, reply)

    def _on_feedback(self, robot: ActionClient, sample: Sample) -> None:
        try:
            message = robot.read_feedback(sample.payload)
            run = self._tracker.by_goal(feedback_goal_id(message))
            # Goals of other action clients share the feedback key; they are not ours to relay.
            if run is None or run.robot != robot.name:
                return
            progress = progress_from_feedback(run.request_id, message)
        except ValueError as exc:
            log.warning("%s: unreadable feedback on %s: %s", robot.name, sample.key, exc)
            return
        # On Zenoh's receiving thread: a progress message the next one supersedes must not make
        # it wait on a congested link.
        run.emit_progress(
            progress,
            self._publisher(keys.nav_progress(robot.name, run.request_id), reliable=False),
        )

    def _on_status(self, robot: ActionClient, sample: Sample) -> None:
        try:
            statuses = read_goal_statuses(sample.payload)
        except ValueError as exc:
            log.warning("%s: unreadable action status on %s: %s", robot.name, sample.key, exc)
            return
        for run in self._tracker.runs(robot.name):
            status = status_of(statuses, run.goal_id)
            if status is not None and run.note_status(status):
                self._status_ended(run)

    def _status_ended(self, run: NavigationRun) -> None:
        """Give ``run``'s result its grace, the robot's status having said the goal ended."""
        with self._ends_wake:
            self._ends.add(run, time.monotonic())
            self._ends_wake.notify_all()

    # ------------------------------------------------------------ the robot's status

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
            self._status_ended(run)
        return True, status

    def _log_goals_at_start(self) -> None:
        """Log the goals each robot still runs that this navigator does not follow; cancel none.

        They may be a navigator's that was killed (the coordinator asks to adopt langnav's) or
        another action client's: neither is this navigator's to stop.
        """
        for robot in self._robots:
            if self._stop.is_set():
                return
            arrays, problem = robot.read_status()
            if arrays is None:
                # A robot whose action server had no goal since it started has published none.
                log.info(
                    "%s: at start, the robot's action status is unknown: %s", robot.name, problem
                )
                continue
            running = {
                goal_id: status for array in arrays for goal_id, status in running_goals(array)
            }
            unfollowed = [(g, s) for g, s in running.items() if self._tracker.by_goal(g) is None]
            for goal_id, status in unfollowed:
                log.warning(
                    "%s: goal %s is %s on the robot and not followed by this navigator (a "
                    "navigator that stopped without canceling it, or another action client); "
                    "left running, to adopt with NavigateCommand.adopt_goal_id",
                    robot.name,
                    goal_id_text(goal_id),
                    status.name,
                )
            if not unfollowed:
                log.info("%s: no unfollowed goal is running on the robot", robot.name)

    def _watch_status_ends(self) -> None:
        """Report the goals whose end the status told and whose result did not follow."""
        while not self._stop.is_set():
            with self._ends_wake:
                due_at = self._ends.next_due()
                wait = WATCH_PERIOD_S if due_at is None else due_at - time.monotonic()
                if wait > 0:
                    self._ends_wake.wait(min(wait, WATCH_PERIOD_S))
            for run in self._ends.pop_due(time.monotonic()):
                self._end_from_status(self._by_name[run.robot], run)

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

    # ------------------------------------------------------------ Nav2 calls

    def _follow(
        self, robot: ActionClient, run: NavigationRun, previous: NavigationRun | None
    ) -> None:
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

    # ------------------------------------------------------------ plumbing

    def _publisher(
        self, key: str, *, reliable: bool = True
    ) -> Callable[[NavProgress | NavResult], None]:
        return lambda message: publish_model(self._bus, key, message, reliable=reliable)

    def _spawn(self, name: str, target: Callable[..., None], *args: Any) -> None:
        def run() -> None:
            try:
                target(*args)
            except Exception:
                log.exception("%s failed", name)
            finally:
                with self._threads_lock:
                    self._threads.discard(threading.current_thread())

        thread = threading.Thread(target=run, name=name, daemon=True)
        with self._threads_lock:
            self._threads.add(thread)
        thread.start()
