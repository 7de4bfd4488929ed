"""The navigator on a bus: langnav's navigate keys in, a robot's Nav2 action keys out.

Per robot it serves ``navigate`` and ``navigate/*/cancel`` and subscribes to the action's
feedback and status (and, through :class:`SpinClient`, ``spin`` for Nav2's Spin). A command
sends a goal, or adopts one from the robot's status; each followed goal's one
:class:`NavResult` is the :class:`Follower`'s, feedback relayed as :class:`NavProgress` until
then. One more thread logs, at start, the goals the robot is still running that nobody here
follows.
"""

from __future__ import annotations

import logging
import threading
from functools import partial

from navigator.adapters.action import NAVIGATE_TO_POSE, ActionClient
from navigator.adapters.answers import reason
from navigator.adapters.commands import SHUTTING_DOWN, accept, refuse, send_goal
from navigator.adapters.follow import Follower
from navigator.adapters.spin import SpinClient
from navigator.config import NavigatorSettings
from navigator.core.goals import (
    adopted_goal_id,
    feedback_goal_id,
    progress_from_feedback,
    send_goal_values,
)
from navigator.core.runs import GoalTracker, NavigationRun
from navigator.core.status import running_goals, status_in
from shared import keys
from shared.action import goal_id_text, new_goal_id, status_of
from shared.bus import Bus, Query, Sample, publish_model, reply_error, reply_model
from shared.messages import CancelReply, ErrorCode, ErrorInfo, NavigateCommand, decode
from shared.ros.cdr import read_goal_statuses
from shared.runtime import Handles, Workers

log = logging.getLogger(__name__)

SERVICE = "navigator"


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
        self._handles = Handles()
        self._workers = Workers(log)
        self._stop = threading.Event()
        self._follower = Follower(bus, settings, self._by_name, self._tracker, self._stop)
        self._spins = SpinClient(bus, settings, self._workers)

    def start(self) -> None:
        """Declare the queryables and subscriptions, then the liveliness token."""
        for robot in self._robots:
            self._handles.add(
                self._bus.subscribe(robot.keys.feedback, partial(self._on_feedback, robot)),
                self._bus.subscribe(robot.keys.status, partial(self._on_status, robot)),
                self._bus.serve(keys.navigate(robot.name), partial(self._on_navigate, robot)),
                self._bus.serve(
                    keys.nav_cancel(robot.name, keys.ANY), partial(self._on_cancel, robot)
                ),
            )
        self._spins.start()
        self._workers.spawn("status-ends", self._follower.watch_status_ends)
        self._workers.spawn("goals-at-start", self._log_goals_at_start)
        self._handles.add(self._bus.declare_token(keys.alive(SERVICE, self._settings.instance)))
        log.info("navigator serving robots %s", [r.name for r in self._robots])

    def close(self, join_timeout_s: float = 5.0) -> None:
        """Cancel the goals in flight (nobody would follow them), then undeclare everything.

        A process killed outright (SIGKILL) cancels nothing: its goals run on, and a restarted
        navigator adopts them when asked (``NavigateCommand.adopt_goal_id``).
        """
        self._stop.set()
        self._follower.wake()
        for run in self._tracker.runs():
            known = run.robot_status
            if known is not None and known.terminal:
                continue  # ended on the robot; its result is on its way
            reply = self._by_name[run.robot].cancel(run)
            log.info("shutting down: cancel of %s: %s", run.request_id, reply.message)
        self._spins.close()
        self._workers.close(join_timeout_s)
        self._handles.close()

    # ------------------------------------------------------------ handlers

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
            refuse(query, command.request_id, SHUTTING_DOWN)
            return
        run = NavigationRun(robot.name, command.request_id, goal_id, adopted=request is None)
        if request is None:
            self._adopt(robot, query, run)
            return
        conflict = self._tracker.register(run)
        if conflict is not None:
            self._reply_conflict(robot, query, run, conflict)
            return
        taken = send_goal(robot, self._tracker, query, run, request)
        if taken is None:
            return
        if taken.ended:
            self._follower.status_ended(run)
        log.info(
            "%s: goal %s of request %s accepted (%.2f, %.2f in %s)",
            robot.name,
            goal_id_text(goal_id),
            run.request_id,
            command.goal.position.x,
            command.goal.position.y,
            command.goal.frame_id,
        )
        accept(query, run)
        self._workers.spawn(
            f"follow-{run.request_id}", self._follower.follow, robot, run, taken.previous
        )

    def _adopt(self, robot: ActionClient, query: Query, run: NavigationRun) -> None:
        """Follow a goal already on the robot, as the robot's own status describes it."""
        text = goal_id_text(run.goal_id)
        conflict = self._tracker.conflict(run)
        if conflict is not None:  # answered without asking the robot again
            self._reply_conflict(robot, query, run, conflict)
            return

        def not_adopted(code: ErrorCode, message: str) -> None:
            log.warning(
                "%s: goal %s not adopted for %s: %s", robot.name, text, run.request_id, message
            )
            refuse(query, run.request_id, ErrorInfo(code=code, message=message))

        arrays, problem = robot.read_status()
        if arrays is None:
            not_adopted(
                ErrorCode.NAVIGATION_UNAVAILABLE,
                f"cannot adopt goal {text}: the robot's action status is unknown ({problem})",
            )
            return
        status = status_in(arrays, run.goal_id)
        if status is None:
            not_adopted(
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
            self._follower.status_ended(run)
        else:
            self._tracker.activate_if_idle(run)
        log.info(
            "%s: adopted goal %s (%s on the robot) for request %s",
            robot.name,
            text,
            status.name,
            run.request_id,
        )
        accept(query, run)
        self._workers.spawn(f"follow-{run.request_id}", self._follower.follow, robot, run, None)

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
            accept(query, run)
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
        key = keys.nav_progress(robot.name, run.request_id)
        run.emit_progress(
            progress, lambda message: publish_model(self._bus, key, message, reliable=False)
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
                self._follower.status_ended(run)

    # ------------------------------------------------------------ the robot's status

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
