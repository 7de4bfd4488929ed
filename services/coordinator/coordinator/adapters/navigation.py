"""A request's goal on the robot, through the navigator: sent (or adopted after a restart),
followed to its end, stopped.

The robot's own word is the truth: a navigation ends as the navigator's ``NavResult`` or the
robot's action status says, and a stop counts only once one of them confirms it (else
``stop_unconfirmed``: the robot may still be moving).
"""

from __future__ import annotations

import logging
import queue
import time
from collections.abc import Callable
from contextlib import suppress

from coordinator.adapters.robot import NavigatorChange, NavMessage, RobotGoalStatus, RobotLink
from coordinator.config import CoordinatorSettings
from coordinator.core.lifecycle import RequestRun
from coordinator.core.outcome import result_from_status
from shared import keys
from shared.action import goal_id_bytes
from shared.bus import Bus, BusError, query_model
from shared.messages import (
    CancelReply,
    ErrorCode,
    ErrorInfo,
    NavGoal,
    NavigateAccepted,
    NavigateCommand,
    NavOutcome,
    NavProgress,
    NavResult,
    SpinCommand,
    encode,
)
from shared.ros.codes import GoalStatus

log = logging.getLogger(__name__)

Arrived = Callable[[RobotLink, RequestRun, NavResult], None]
"""Ends a request whose navigation ended, as its result says (the arrival check's work)."""


class Navigation:
    """Drives requests' goals on their robots."""

    def __init__(self, bus: Bus, settings: CoordinatorSettings, arrived: Arrived) -> None:
        self._bus = bus
        self._settings = settings
        self._arrived = arrived

    def navigate(self, link: RobotLink, run: RequestRun, goal: NavGoal) -> None:
        """Give the robot ``goal`` through the navigator and follow it to the request's end."""
        # Open the inbox before sending: the navigator may publish as soon as Nav2 accepts.
        with link.nav.inbox(run.request_id) as inbox:
            run.on_stop(lambda: inbox.put(None))
            command = NavigateCommand(request_id=run.request_id, goal=goal)
            try:
                accepted = self._command(link, command)
            except BusError as exc:
                error = navigator_error(self._bus, exc, what="the goal", motion="moving")
                if error.code is ErrorCode.STOP_UNCONFIRMED:
                    # No answer does not mean no goal: make sure the robot does not drive off.
                    self.cancel(link, run)
                self._not_navigating(run, error)
                return
            if not accepted.accepted:
                self._not_navigating(
                    run,
                    accepted.error
                    or ErrorInfo(
                        code=ErrorCode.NAVIGATION_REJECTED, message="The navigator refused the goal"
                    ),
                )
                return
            goal_id = self._goal_bytes(link, run, accepted.goal_id)
            self._follow(link, run, inbox, goal_id)

    def resume(self, link: RobotLink, run: RequestRun) -> None:
        """Follow a restored navigating request's goal on the robot to its end. A navigator is
        asked to adopt the goal; without one the robot's own action status says how it ends."""
        # The inbox first: the robot's status of the goal is handed over once it is open.
        with link.nav.inbox(run.request_id) as inbox:
            goal_id = self._goal_bytes(link, run, run.goal_id)
            if goal_id is None:
                # Killed while the navigator was sending the goal: the robot may have it,
                # and nothing here can follow it. Stop it (the navigator knows the request)
                # and say whether that was confirmed.
                run.request_cancel("the coordinator restarted while the goal was being sent")
                self._stop(link, run, inbox, None, why=run.cancel_reason or "restart")
                return
            run.on_stop(lambda: inbox.put(None))
            if not self._adopt(link, run):
                run.notice("Following the robot's own status: no navigator took over the goal")
            self._follow(link, run, inbox, goal_id)

    def abandon(self, link: RobotLink, run: RequestRun) -> None:
        """End a navigating request nobody can follow any more (an internal error): ask the
        robot to stop, but do not claim that it did."""
        goal = run.goal_id
        if not self.cancel(link, run) and goal is not None:
            with suppress(ValueError):
                link.cancel_at_robot(
                    goal_id_bytes(goal), timeout=self._settings.nav_cancel_timeout_s
                )
        run.fail(
            ErrorInfo(
                code=ErrorCode.STOP_UNCONFIRMED,
                message="The coordinator hit an internal error while the robot was on its "
                "way; it asked the robot to stop but cannot confirm it: it may still be moving",
            )
        )

    def _goal_bytes(self, link: RobotLink, run: RequestRun, goal_id: str | None) -> bytes | None:
        if goal_id is None:
            return None
        try:
            raw = goal_id_bytes(goal_id)
        except ValueError:
            log.warning(
                "%s: request %s has an unreadable goal id %r", link.name, run.request_id, goal_id
            )
            return None
        run.attach_goal(goal_id)
        link.nav.watch_goal(run.request_id, raw)
        return raw

    def _command(self, link: RobotLink, command: NavigateCommand) -> NavigateAccepted:
        """Send the navigator a command (a goal, or a goal to adopt); raises BusError."""
        return command_navigator(self._bus, self._settings, keys.navigate(link.name), command)

    def _adopt(self, link: RobotLink, run: RequestRun) -> bool:
        """Ask a navigator to take over following the request's goal; whether one did."""
        goal = next((e.goal.goal for e in reversed(run.record().events) if e.goal), None)
        if goal is None or run.goal_id is None:
            return False
        command = NavigateCommand(request_id=run.request_id, goal=goal, adopt_goal_id=run.goal_id)
        try:
            accepted = self._command(link, command)
        except BusError as exc:
            log.info(
                "%s: no navigator adopted %s: %s", link.name, run.request_id, exc.error.message
            )
            return False
        if not accepted.accepted:
            reason = accepted.error.message if accepted.error else "refused"
            log.info("%s: the navigator did not adopt %s: %s", link.name, run.request_id, reason)
        return accepted.accepted

    def _follow(
        self,
        link: RobotLink,
        run: RequestRun,
        inbox: queue.SimpleQueue[NavMessage],
        goal_id: bytes | None,
    ) -> None:
        """Wait for the navigation's end: the navigator's result, or the robot's own status."""
        settings = self._settings
        clock = time.monotonic
        deadline = clock() + settings.navigation_timeout_s
        heard = clock()
        stalled = False
        recoveries = 0
        navigator_lost = False
        ended_at: float | None = None
        """When the robot said the goal ended: its navigator's result gets a short grace."""
        ended: GoalStatus | None = None
        while True:
            wakes = [deadline]
            if not stalled and not navigator_lost:
                wakes.append(heard + settings.stall_timeout_s)
            if ended_at is not None:
                wakes.append(ended_at + settings.result_grace_s)
            try:
                item: NavMessage | _Nothing = inbox.get(timeout=max(0.0, min(wakes) - clock()))
            except queue.Empty:
                item = _Nothing()
            now = clock()
            if item is None:
                if run.terminal:
                    return  # ended elsewhere (shutdown): nothing left to wait for
                if run.cancel_reason is not None:
                    self._stop(link, run, inbox, goal_id, why=run.cancel_reason)
                    return
            elif isinstance(item, NavProgress):
                heard = now
                if stalled:
                    stalled = False
                    run.notice("The robot is reporting again", progress=item)
                if item.number_of_recoveries > recoveries:
                    recoveries = item.number_of_recoveries
                    run.notice(
                        f"The robot is stuck and trying to free itself (recovery {recoveries})",
                        progress=item,
                    )
                else:
                    run.progress(item)
            elif isinstance(item, NavResult):
                self._arrived(link, run, item)
                return
            elif isinstance(item, RobotGoalStatus):
                heard = now
                if item.status is not None and item.status.terminal and ended_at is None:
                    ended, ended_at = item.status, now
            elif isinstance(item, NavigatorChange):
                if not item.alive and not self._bus.alive(keys.alive("navigator"), timeout=0.5):
                    if not navigator_lost:
                        navigator_lost = True
                        run.notice(
                            "Lost contact with the navigator; watching the robot's own status"
                        )
                elif item.alive and navigator_lost and self._adopt(link, run):
                    navigator_lost = False
                    heard = now
                    run.notice("A navigator took over following the robot")
            if (
                ended is not None
                and ended_at is not None
                and now >= ended_at + settings.result_grace_s
            ):
                self._arrived(link, run, result_from_status(run.request_id, ended))
                return
            if not stalled and not navigator_lost and now - heard >= settings.stall_timeout_s:
                stalled = True
                run.notice(
                    f"The robot has not reported for {settings.stall_timeout_s:g} s: it may be "
                    "stuck, or its link may be down"
                )
            if now >= deadline:
                self._timed_out(link, run, inbox, goal_id)
                return

    def _stop(
        self,
        link: RobotLink,
        run: RequestRun,
        inbox: queue.SimpleQueue[NavMessage],
        goal_id: bytes | None,
        *,
        why: str,
    ) -> None:
        """Stop the robot for a cancel; the request ends once the robot confirms it stopped."""
        outcome = self._halt(link, run, inbox, goal_id)
        if outcome is not None:
            run.finish_navigation(outcome)
            return
        run.fail(
            ErrorInfo(
                code=ErrorCode.STOP_UNCONFIRMED,
                message=f"Tried to stop the robot ({why}), but nothing confirmed that it "
                f"stopped within {self._settings.cancel_wait_s:g} s: it may still be moving",
            )
        )

    def _timed_out(
        self,
        link: RobotLink,
        run: RequestRun,
        inbox: queue.SimpleQueue[NavMessage],
        goal_id: bytes | None,
    ) -> None:
        limit = f"{self._settings.navigation_timeout_s:g} s"
        outcome = self._halt(link, run, inbox, goal_id)
        if outcome is not None and outcome.outcome is NavOutcome.SUCCEEDED:
            run.finish_navigation(outcome)
        elif outcome is not None:
            run.fail(
                ErrorInfo(
                    code=ErrorCode.TIMEOUT,
                    message=f"The robot did not arrive within {limit}; it was stopped",
                ),
                result=outcome,
            )
        else:
            run.fail(
                ErrorInfo(
                    code=ErrorCode.STOP_UNCONFIRMED,
                    message=f"The robot did not arrive within {limit}, and nothing confirmed "
                    "that it stopped: it may still be moving",
                )
            )

    def _halt(
        self,
        link: RobotLink,
        run: RequestRun,
        inbox: queue.SimpleQueue[NavMessage],
        goal_id: bytes | None,
    ) -> NavResult | None:
        """Cancel the goal and wait (bounded) until the robot says it ended; its result, or
        None when nothing confirmed that the robot stopped."""
        settings = self._settings
        if not self.cancel(link, run) and goal_id is not None:
            # The navigator is gone or does not know the goal: ask the robot itself.
            said = link.cancel_at_robot(goal_id, timeout=settings.nav_cancel_timeout_s)
            log.info("%s: direct cancel of %s: %s", link.name, run.request_id, said)
        deadline = time.monotonic() + settings.cancel_wait_s
        while (remaining := deadline - time.monotonic()) > 0:
            try:
                item = inbox.get(timeout=remaining)
            except queue.Empty:
                break
            if item is None and run.terminal:
                return None  # ended elsewhere (shutdown): nobody waits for the answer
            if isinstance(item, NavResult):
                return item
            if (
                isinstance(item, RobotGoalStatus)
                and item.status is not None
                and item.status.terminal
            ):
                return result_from_status(run.request_id, item.status)
            if isinstance(item, NavProgress):
                run.progress(item)
        if goal_id is None:
            return None
        # Nothing came: ask the robot's action server for its status list once more.
        status = link.refresh_goal_status(goal_id, timeout=settings.nav_cancel_timeout_s)
        if status is not None and status.terminal:
            return result_from_status(run.request_id, status)
        return None

    def _not_navigating(self, run: RequestRun, error: ErrorInfo) -> None:
        reason = run.cancel_reason
        if reason is not None and error.code is not ErrorCode.STOP_UNCONFIRMED:
            run.end_canceled(f"Canceled: {reason}")
        else:
            run.fail(error)

    def cancel(self, link: RobotLink, run: RequestRun) -> bool:
        """Ask the navigator to cancel the request's goal; whether Nav2 took the cancel."""
        key = keys.nav_cancel(link.name, run.request_id)
        return cancel_at_navigator(self._bus, self._settings, link, run, key, "navigation").accepted


class _Nothing:
    """Nothing arrived before the follow loop's next deadline."""


def navigator_error(bus: Bus, exc: BusError, *, what: str, motion: str) -> ErrorInfo:
    """Say why the navigator did not take ``what`` (a goal, a turn), and whether the robot may
    have it: a navigator that is there but did not answer may have sent it before it stalled."""
    if exc.error.code is not ErrorCode.SERVICE_UNAVAILABLE:
        return exc.error
    if exc.timed_out or bus.alive(keys.alive("navigator"), timeout=0.5):
        return ErrorInfo(
            code=ErrorCode.STOP_UNCONFIRMED,
            message=f"The navigator did not answer: the robot may have been given {what} "
            f"and may be {motion}",
        )
    return ErrorInfo(
        code=ErrorCode.NAVIGATION_UNAVAILABLE,
        message=f"No navigator is running: the robot was not given {what}",
    )


def cancel_at_navigator(
    bus: Bus, settings: CoordinatorSettings, link: RobotLink, run: RequestRun, key: str, what: str
) -> CancelReply:
    """Ask the navigator to cancel the request's ``what`` (its navigation, a turn) at ``key``;
    a cancel that got no answer is a refused one, saying why."""
    timeout = settings.nav_cancel_timeout_s
    try:
        reply = query_model(bus, key, CancelReply, timeout=timeout, service="navigator")
    except BusError as exc:
        message = exc.error.message
        log.warning("%s: cancel of %s %s failed: %s", link.name, what, run.request_id, message)
        return CancelReply(request_id=run.request_id, accepted=False, message=message)
    log.info("%s: cancel of %s %s: %s", link.name, what, run.request_id, reply.message)
    return reply


def command_navigator(
    bus: Bus, settings: CoordinatorSettings, key: str, command: NavigateCommand | SpinCommand
) -> NavigateAccepted:
    """Give the navigator a goal or a turn at ``key``: whether it took it; raises BusError
    (see :func:`navigator_error`)."""
    return query_model(
        bus,
        key,
        NavigateAccepted,
        encode(command),
        timeout=settings.navigate_timeout_s,
        service="navigator",
    )
