"""The goals the navigator follows.

- :class:`NavigationRun`, which guarantees one result per goal and no progress after it,
- :class:`GoalTracker`, the goals in flight, at most one active per robot,
- :class:`StatusEnds`, goals the status says ended, given a grace for ``GetResult``'s answer.
"""

from __future__ import annotations

import threading
from collections.abc import Callable

from shared.messages import NavProgress, NavResult, Pose2D
from shared.ros.codes import GoalStatus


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
