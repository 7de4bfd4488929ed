"""Nav2's ``Spin`` behaviour for the coordinator: ``spin`` keys in, the robot's action keys out.

Per robot it serves ``spin`` and ``spin/*/cancel`` and subscribes to the action's feedback. A
spin is sent with a fresh goal id; a worker waits (bounded) for its result and publishes exactly
one :class:`NavResult` on ``spin/<id>/result``, feedback going out as :class:`SpinProgress`
until then. A cancel is Nav2's to confirm: the result says ``canceled`` once the robot stopped.
A new spin preempts the robot's current one (Nav2 does the same on its side). Unlike a
navigation, a spin lasts seconds: there is no adoption after a restart and no status watch.
"""

from __future__ import annotations

import logging
import threading
import time
from functools import partial

from navigator.adapters.action import SPIN, ActionClient
from navigator.adapters.answers import reason
from navigator.adapters.commands import SHUTTING_DOWN, accept, refuse, send_goal
from navigator.config import NavigatorSettings
from navigator.core.goals import feedback_goal_id, spin_goal_values, spin_progress
from navigator.core.results import (
    failed_result,
    result_pending,
    spin_deadline_s,
    spin_result,
    timeout_result,
)
from navigator.core.runs import GoalTracker, NavigationRun
from shared import keys
from shared.action import goal_id_text, new_goal_id
from shared.bus import Bus, Query, Sample, publish_model, reply_error, reply_model
from shared.messages import (
    CancelReply,
    ErrorCode,
    ErrorInfo,
    NavResult,
    SpinCommand,
    decode,
)
from shared.runtime import Handles, Workers

log = logging.getLogger(__name__)


class SpinClient:
    """Nav2 ``Spin`` client for every configured robot (one spin at a time per robot)."""

    def __init__(self, bus: Bus, settings: NavigatorSettings, workers: Workers) -> None:
        self._bus = bus
        self._settings = settings
        self._workers = workers
        self._robots = {
            r.name: ActionClient(bus, r, r.topics.spin, SPIN, settings) for r in settings.robots
        }
        self._tracker = GoalTracker()
        self._stop = threading.Event()
        self._handles = Handles()

    def start(self) -> None:
        """Declare the queryables and the feedback subscriptions."""
        for robot in self._robots.values():
            name = robot.name
            self._handles.add(
                self._bus.subscribe(robot.keys.feedback, partial(self._on_feedback, robot)),
                self._bus.serve(keys.spin(name), partial(self._on_spin, robot)),
                self._bus.serve(keys.spin_cancel(name, keys.ANY), partial(self._on_cancel, robot)),
            )

    def close(self) -> None:
        """Cancel the spins in flight (their results follow as Nav2 confirms), then undeclare."""
        self._stop.set()
        for run in self._tracker.runs():
            reply = self._robots[run.robot].cancel(run)
            log.info("shutting down: cancel of spin %s: %s", run.request_id, reply.message)
        self._handles.close()

    # ------------------------------------------------------------ handlers

    def _on_spin(self, robot: ActionClient, query: Query) -> None:
        goal_id = new_goal_id()
        try:
            command = decode(SpinCommand, query.payload)
            request = robot.goal_request(spin_goal_values(goal_id, command))
        except ValueError as exc:
            reply_error(query, ErrorCode.INVALID_REQUEST, f"invalid SpinCommand: {reason(exc)}")
            return
        run = NavigationRun(robot.name, command.request_id, goal_id)
        if self._stop.is_set():
            refuse(query, command.request_id, SHUTTING_DOWN)
            return
        if self._tracker.register(run) is not None:
            message = f"request {command.request_id} is already spinning"
            refuse(
                query,
                command.request_id,
                ErrorInfo(code=ErrorCode.INVALID_REQUEST, message=message),
            )
            return
        taken = send_goal(robot, self._tracker, query, run, request)
        if taken is None:
            return
        log.info(
            "%s: spin %s of request %s accepted (%.2f rad)",
            robot.name,
            goal_id_text(goal_id),
            run.request_id,
            command.angle,
        )
        accept(query, run)
        wait_s = spin_deadline_s(command, self._settings.result_timeout_s)
        self._workers.spawn(
            f"spin-{run.request_id}", self._follow, robot, run, taken.previous, wait_s
        )

    def _on_feedback(self, robot: ActionClient, sample: Sample) -> None:
        try:
            message = robot.read_feedback(sample.payload)
        except ValueError as exc:
            log.warning("%s: unreadable spin feedback: %s", robot.name, exc)
            return
        run = self._tracker.by_goal(feedback_goal_id(message))
        if run is None:
            return  # another client's spin, or one that ended
        key = keys.spin_progress(robot.name, run.request_id)
        progress = spin_progress(run.request_id, message)
        run.unless_ended(lambda: publish_model(self._bus, key, progress, reliable=False))

    def _on_cancel(self, robot: ActionClient, query: Query) -> None:
        request_id = query.key.rsplit("/", 2)[-2]
        run = self._tracker.by_request(robot.name, request_id)
        if run is None:
            reply_model(
                query,
                CancelReply(request_id=request_id, accepted=False, message="no spin in progress"),
            )
            return
        reply_model(query, robot.cancel(run))

    # ------------------------------------------------------------ Nav2 calls

    def _follow(
        self,
        robot: ActionClient,
        run: NavigationRun,
        previous: NavigationRun | None,
        wait_s: float,
    ) -> None:
        try:
            if previous is not None:
                robot.cancel(previous)
            result = self._await_result(robot, run, wait_s)
        except Exception:
            log.exception(
                "%s: waiting for the result of spin %s failed", robot.name, run.request_id
            )
            result = failed_result(
                run.request_id, "the navigator failed while waiting for the spin"
            )
        key = keys.spin_result(robot.name, run.request_id)
        if run.emit_result(result, lambda r: publish_model(self._bus, key, r)):
            log.info(
                "%s: spin %s ended %s %s",
                robot.name,
                run.request_id,
                result.outcome,
                result.error_msg,
            )
        self._tracker.remove(run)

    def _await_result(self, robot: ActionClient, run: NavigationRun, wait_s: float) -> NavResult:
        deadline = time.monotonic() + wait_s
        while not self._stop.is_set():
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                return timeout_result(run.request_id, wait_s, cancel=robot.cancel(run))
            try:
                response, _why = robot.ask_result(run.goal_id, timeout=remaining)
            except ValueError as exc:
                return failed_result(run.request_id, f"unreadable spin result: {exc}")
            if response is not None and not result_pending(response):
                return spin_result(run.request_id, response, preempted_by=run.preempted_by)
            # No answer yet (the bridge's own query timeout, a restart): ask again, bounded.
            self._stop.wait(
                min(self._settings.result_retry_s, max(0.0, deadline - time.monotonic()))
            )
        return failed_result(run.request_id, "the navigator stopped before Nav2 ended the spin")
