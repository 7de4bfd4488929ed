"""A NavigateToPose action server as a pure state machine with Nav2's semantics.

Goals carry client-made 16-byte UUIDs. An accepted goal goes straight to EXECUTING and behaves
like Nav2 Jazzy's default behaviour tree with the grid planner of :mod:`sim_robot.core.planner`:

- **Plan** from the robot to the goal on the inflated grid (other robots are obstacles). A
  goal off the map, inside an obstacle or within the robot radius of one, or a start inside an
  obstacle ends the goal ABORTED at once with ComputePathToPose's code (204, 206, 205 …): no
  recovery helps those (Nav2's ``WouldAPlannerRecoveryHelp``).
- **Follow** the path with regulated pure pursuit (TurtleBot3 Waffle limits; the steps are
  :mod:`sim_robot.core.motion`'s): rotate in place while the lookahead point is more than
  ``rotate_to_heading_min_angle`` off the heading, else drive an arc to it, slowing so the
  turn rate stays within ``max_angular``. The goal is
  reached within ``xy_tolerance``; a goal with an orientation (a quaternion other than identity
  or all-zero) then turns in place to it. A move that would bring the robot into contact is
  not made (it turns but does not advance). When another robot blocks the rest of the path the
  path is re-planned, at most every ``replan_period`` s.
- **Recover** like the default tree's ``RecoveryNode``: on NO_VALID_PATH, or when the robot
  moves less than ``progress_radius`` in ``progress_timeout`` s (FollowPath's
  FAILED_TO_MAKE_PROGRESS), run the next of clear-costmaps (re-plan), spin, wait, back up,
  count it in ``number_of_recoveries``, and try again; after ``max_recoveries`` the goal ends
  ABORTED with the last failure's code and message.

Only one goal executes at a time: a new goal (even one that then fails) preempts the current
one, which ends ABORTED with ``error_code`` 0 and a message naming the new goal (that is what
Nav2's ``SimpleActionServer`` does). A cancel moves a goal to CANCELING; the next
:meth:`NavCore.step` stops the robot and marks it CANCELED. Goals not in the ``map`` frame (an
empty frame id counts as map) or with non-finite values are accepted and aborted at once with
NavigateToPose's TF_ERROR / UNKNOWN and a message saying why; Nav2 too accepts every goal and
fails it in the behaviour tree.

Planning is inline by default: a plan is computed within the control step that needs it.
With ``defer_plans`` it runs elsewhere, as Nav2's planner server runs apart from its controller:
the step that needs a path makes a :class:`PlanRequest` (:attr:`NavCore.awaited_plan`) and the
robot holds still, its goal EXECUTING, until :meth:`NavCore.finish_plan` brings the path or
the :class:`PlanError`; a plan for a goal that was meanwhile canceled, preempted or ended is
discarded. Time spent waiting for a path does not count towards the progress checker's
timeout (Nav2's progress checker runs only while the controller follows a path).

The same core serves Nav2's ``Spin`` behaviour (the behavior server's action): turn in place by
``target_yaw`` (signed, relative) with Nav2's velocity profile (``sqrt(2 a remaining)`` within
``[spin_min_speed, spin_max_speed]``), feedback ``angular_distance_traveled``, ABORTED with
Spin's TIMEOUT past a non-zero ``time_allowance``. Each action has its own goal list (status
and cancel apply to one action's goals); the robot makes one motion at a time, so a goal of
either action preempts a running goal of the other as it does one of its own (on a real robot
the two servers' velocity commands would fight).

Time only advances through :meth:`NavCore.step`, so the whole thing is unit-testable.
"""

from __future__ import annotations

import math

from shared.messages import Pose2D
from shared.ros.codes import CancelReturn, GoalStatus, Nav2Error, SpinError
from sim_robot.core.goals import (
    RECOVERABLE,
    UUID_LENGTH,
    ZERO_UUID,
    Action,
    Behaviour,
    CancelResponse,
    Feedback,
    Goal,
    GoalRequest,
    NavParams,
    PlanOutcome,
    PlanRequest,
    Recovery,
    SpinRequest,
    goal_yaw,
    recovery,
)
from sim_robot.core.mapping import OccupancyMap
from sim_robot.core.motion import Arc, closest_index, pursue, spin_turn, turn_step, wrap
from sim_robot.core.planner import Circle, PlanError, Planner


class NavCore:
    """The action server's goals and the robot it drives on one world's grid."""

    def __init__(
        self,
        start: Pose2D,
        grid: OccupancyMap,
        params: NavParams | None = None,
        *,
        map_frame: str = "map",
        defer_plans: bool = False,
        planner: Planner | None = None,
    ) -> None:
        self.params = params or NavParams()
        self.map_frame = map_frame
        self.defer_plans = defer_plans
        self.planner = planner or Planner(grid, self.params.cost_params())
        """The global planner (default: one on ``grid`` with the parameters' costs)."""
        self.x, self.y, self.yaw = start.x, start.y, start.yaw
        self.clock = 0.0
        self.obstacles: list[Circle] = []
        """Other robots, as the adapter last saw them (obstacles for planning and motion)."""
        self.status_version = 0
        """Bumped on every status change, so adapters know when to publish the status list."""
        self._goals: dict[bytes, Goal] = {}
        self._active: Goal | None = None
        self._plan_seq = 0

    # ------------------------------------------------------------ queries

    @property
    def pose(self) -> Pose2D:
        """The robot's pose in the map frame."""
        return Pose2D(frame_id=self.map_frame, x=self.x, y=self.y, yaw=self.yaw)

    def goal(self, goal_id: bytes) -> Goal | None:
        """Return a known goal (ended ones until they expire)."""
        return self._goals.get(goal_id)

    def statuses(self, action: Action = Action.NAVIGATE) -> list[Goal]:
        """Return every listed goal of ``action``, oldest first."""
        return sorted(
            (g for g in self._goals.values() if g.action is action), key=lambda g: g.stamp
        )

    @property
    def active(self) -> Goal | None:
        """The goal the robot is working on."""
        return self._active

    @property
    def awaited_plan(self) -> PlanRequest | None:
        """The plan the robot waits for, while its goal still wants it (deferred planning)."""
        goal = self._active
        if goal is None or goal.status != GoalStatus.EXECUTING:
            return None
        return goal.pending_plan

    # ------------------------------------------------------------ commands

    def send_goal(self, goal_id: bytes, request: GoalRequest | SpinRequest, stamp: float) -> bool:
        """Accept a goal (preempting the current one); False if the id is malformed or taken."""
        if len(goal_id) != UUID_LENGTH or goal_id in self._goals:
            return False
        goal = Goal(goal_id, request, stamp, GoalStatus.EXECUTING, started_at=self.clock)
        self._goals[goal_id] = goal
        self._changed()
        if self._active is not None:
            what = "spin goal" if goal.action is Action.SPIN else "goal"
            self._end(
                self._active,
                GoalStatus.ABORTED,
                Nav2Error.NONE,
                f"preempted by {what} {goal_id.hex()}",
            )
        if isinstance(request, SpinRequest):
            if not all(math.isfinite(v) for v in (request.target_yaw, request.time_allowance)):
                self._end(goal, GoalStatus.ABORTED, SpinError.UNKNOWN, "non-finite spin goal")
            else:
                self._active = goal
            return True
        problem = self._problem(request)
        if problem is not None:
            code, message = problem
            self._end(goal, GoalStatus.ABORTED, code, message)
            return True
        goal.yaw = goal_yaw(request)
        goal.progress_at = (self.x, self.y, self.clock)
        self._active = goal
        return True

    def cancel(
        self, goal_id: bytes, stamp: float, action: Action = Action.NAVIGATE
    ) -> CancelResponse:
        """Handle ``action_msgs/srv/CancelGoal`` with rcl_action's rules (zero id / zero stamp)."""
        cancelable = (GoalStatus.ACCEPTED, GoalStatus.EXECUTING)
        if goal_id != ZERO_UUID and stamp == 0.0:
            goal = self._goals.get(goal_id)
            if goal is None or goal.action is not action:
                return CancelResponse(CancelReturn.ERROR_UNKNOWN_GOAL_ID)
            if goal.status not in cancelable:
                return CancelResponse(CancelReturn.ERROR_GOAL_TERMINATED)
            targets = [goal]
        else:
            limit = math.inf if goal_id == ZERO_UUID and stamp == 0.0 else stamp
            targets = [
                g
                for g in self.statuses(action)
                if g.status in cancelable and (g.stamp <= limit or g.goal_id == goal_id)
            ]
        for goal in targets:
            goal.status = GoalStatus.CANCELING
        if targets:
            self._changed()
        return CancelResponse(CancelReturn.ERROR_NONE, [(g.goal_id, g.stamp) for g in targets])

    def abort_all(self, message: str) -> None:
        """End every unfinished goal as ABORTED (e.g. on shutdown)."""
        for goal in self._goals.values():
            if not goal.status.terminal:
                self._end(goal, GoalStatus.ABORTED, Nav2Error.UNKNOWN, message)

    def place(self, pose: Pose2D) -> str | None:
        """Put the robot at ``pose``, aborting its goal; return why not (None when done)."""
        values = (pose.x, pose.y, pose.yaw)
        if not all(math.isfinite(v) for v in values):
            return "the pose has non-finite values"
        grid = self.planner.grid
        if grid.cell(pose.x, pose.y) is None:
            return f"({pose.x:.2f}, {pose.y:.2f}) is outside the map ({grid.describe_bounds()})"
        if self.planner.clearance_at(pose.x, pose.y, self.obstacles) <= grid.resolution / 2.0:
            what = self.planner.blocker(pose.x, pose.y, self.obstacles)
            return f"({pose.x:.2f}, {pose.y:.2f}) is inside {what}"
        if self._active is not None:
            self._end(
                self._active,
                GoalStatus.ABORTED,
                Nav2Error.NONE,
                f"the robot was placed at ({pose.x:.2f}, {pose.y:.2f})",
            )
        self.x, self.y, self.yaw = pose.x, pose.y, wrap(pose.yaw)
        return None

    def finish_plan(self, request: PlanRequest, outcome: PlanOutcome) -> bool:
        """Deliver the path (or error) planned for ``request``; False if it was discarded."""
        goal = self._active
        if goal is None or goal.pending_plan is not request:
            return False  # its goal ended or was preempted (or placed), or it was never asked
        if goal.status != GoalStatus.EXECUTING:
            return False  # canceling: the next step ends the goal
        goal.pending_plan = None
        goal.planned_at = self.clock  # re-plans are at most every replan_period from here
        # Waiting for the planner is not a failure to make progress.
        x0, y0, t0 = goal.progress_at
        goal.progress_at = (x0, y0, t0 + self.clock - request.asked_at)
        if isinstance(outcome, PlanError):
            # Nav2 gives up at once on an occupied goal; one that another robot crossed while
            # this one was on its way is worth waiting for (the recoveries include a wait).
            transient = outcome.by_robot and goal.path is not None
            self._fail(goal, outcome.code, outcome.message, recoverable=transient or None)
        else:
            goal.path, goal.path_index, goal.needs_plan = outcome, 0, False
        return True

    def step(self, dt: float) -> None:
        """Advance time by ``dt`` s in ``control_period`` steps."""
        if not dt >= 0.0 or math.isinf(dt):
            raise ValueError(f"step needs a finite dt >= 0, got {dt}")
        remaining = dt
        while remaining > 0.0:
            h = min(remaining, self.params.control_period)
            self._control(h)
            self.clock += h
            remaining -= h
        self._expire()

    def spin_feedback(self) -> tuple[bytes, float] | None:
        """Return the executing Spin goal's id and ``angular_distance_traveled``."""
        goal = self._active
        if goal is None or goal.action is not Action.SPIN:
            return None
        return goal.goal_id, goal.turned

    def feedback(self) -> Feedback | None:
        """Return the current feedback of the executing NavigateToPose goal."""
        goal = self._active
        if goal is None or not isinstance(goal.request, GoalRequest):
            return None
        distance = self._distance_remaining(goal)
        eta = max(distance - self.params.xy_tolerance, 0.0) / self.params.linear_speed
        return Feedback(
            goal_id=goal.goal_id,
            current_pose=self.pose,
            navigation_time=self.clock - goal.started_at,
            estimated_time_remaining=eta,
            number_of_recoveries=goal.recoveries,
            distance_remaining=distance,
        )

    # ------------------------------------------------------------ internals

    def _problem(self, r: GoalRequest) -> tuple[Nav2Error, str] | None:
        frame = r.frame_id.lstrip("/")
        if frame not in ("", self.map_frame):
            return (
                Nav2Error.TF_ERROR,
                f"goal frame {r.frame_id!r} is not {self.map_frame!r}; "
                "this simulator only takes goals in the map frame",
            )
        if not all(math.isfinite(v) for v in (r.x, r.y, r.qx, r.qy, r.qz, r.qw)):
            return Nav2Error.UNKNOWN, "goal pose has non-finite values"
        return None

    def _distance_remaining(self, goal: Goal) -> float:
        """Path length from the closest path point to the goal (Nav2's way), else straight."""
        if goal.path is None:
            return math.hypot(goal.target[0] - self.x, goal.target[1] - self.y)
        return goal.path.length - float(goal.path.arc[goal.path_index])

    def _control(self, h: float) -> None:
        goal = self._active
        if goal is None:
            return
        if goal.status == GoalStatus.CANCELING:
            self._end(goal, GoalStatus.CANCELED, Nav2Error.NONE, "canceled on request")
            return
        if isinstance(goal.request, SpinRequest):
            self._spin(goal, goal.request, h)
            return
        if goal.behaviour is not None:
            self._behave(goal, goal.behaviour, h)
            return
        if goal.pending_plan is None and (goal.needs_plan or self._blocked(goal)):
            self._plan(goal)
            if goal is not self._active or goal.behaviour is not None:
                return  # the plan failed: the goal ended, or a recovery starts next step
        if goal.pending_plan is not None:
            waited = self.clock - goal.pending_plan.asked_at
            if waited > self.params.plan_timeout:
                goal.pending_plan = None
                self._fail(
                    goal,
                    Nav2Error.PLANNER_TIMEOUT,
                    f"the planner did not return a path within {self.params.plan_timeout:g} s",
                )
            return  # holding still until the planner has a path
        p = self.params
        # Like Nav2's goal checker: arrival is judged at the path's end (a NavFn tolerance may
        # have moved it off an occupied goal).
        end_x, end_y = (
            goal.path.points[-1] if goal.path is not None else (goal.request.x, goal.request.y)
        )
        if math.hypot(end_x - self.x, end_y - self.y) <= p.xy_tolerance:
            if goal.yaw is None or self._turn_towards(goal.yaw, h):
                self._end(goal, GoalStatus.SUCCEEDED, Nav2Error.NONE, "")
            return
        self._follow(goal, h)
        self._check_progress(goal)

    def _spin(self, goal: Goal, r: SpinRequest, h: float) -> None:
        """One step of Nav2's Spin behaviour: time check, turn on the profile, done on the angle."""
        p = self.params
        if r.time_allowance > 0.0 and self.clock - goal.started_at > r.time_allowance:
            self._end(
                goal,
                GoalStatus.ABORTED,
                SpinError.TIMEOUT,
                "Exceeded time allowance before reaching the Spin goal - Exiting Spin",
            )
            return
        turn = spin_turn(abs(r.target_yaw) - goal.turned, p, h)
        self.yaw = wrap(self.yaw + math.copysign(turn, r.target_yaw))
        goal.turned += turn
        if abs(r.target_yaw) - goal.turned < 1e-6:
            self._end(goal, GoalStatus.SUCCEEDED, SpinError.NONE, "")

    def _blocked(self, goal: Goal) -> bool:
        if goal.path is None or not self.obstacles:
            return False
        if self.clock - goal.planned_at < self.params.replan_period:
            return False
        return self.planner.path_blocked(
            goal.path, goal.path_index, self.obstacles, self.params.robot_radius
        )

    def _plan(self, goal: Goal) -> None:
        """Ask for a path for ``goal``: computed now, or later by whoever takes the request."""
        self._plan_seq += 1
        request = PlanRequest(
            seq=self._plan_seq,
            goal_id=goal.goal_id,
            start=(self.x, self.y),
            goal=goal.target,
            obstacles=tuple(self.obstacles),
            asked_at=self.clock,
        )
        goal.pending_plan = request
        if self.defer_plans:
            return
        outcome: PlanOutcome
        try:
            outcome = self.planner.plan(request.start, request.goal, request.obstacles)
        except PlanError as exc:
            outcome = exc
        self.finish_plan(request, outcome)

    def _fail(
        self, goal: Goal, code: Nav2Error, message: str, *, recoverable: bool | None = None
    ) -> None:
        """A task failed: run the next recovery if one may help, else abort the goal."""
        if recoverable is None:
            recoverable = code in RECOVERABLE
        if not recoverable or goal.recoveries >= self.params.max_recoveries:
            self._end(goal, GoalStatus.ABORTED, code, message)
            return
        goal.behaviour = recovery(goal.recoveries, self.params)
        goal.recoveries += 1
        goal.needs_plan = True

    def _behave(self, goal: Goal, b: Behaviour, h: float) -> None:
        p = self.params
        if b.kind is Recovery.SPIN:
            turn = min(p.max_angular * h, b.remaining)
            self.yaw = wrap(self.yaw + turn)
            b.remaining -= turn
        elif b.kind is Recovery.WAIT:
            b.remaining -= h
        elif b.kind is Recovery.BACKUP:
            d = min(p.backup_speed * h, b.remaining)
            x, y = self.x - d * math.cos(self.yaw), self.y - d * math.sin(self.yaw)
            if self._can_move_to(x, y):
                self.x, self.y = x, y
                b.remaining -= d
            else:
                b.remaining = 0.0  # Nav2's BackUp stops short of a collision
        else:
            b.remaining = 0.0
        if b.remaining <= 1e-9:
            goal.behaviour = None
            goal.progress_at = (self.x, self.y, self.clock)

    def _follow(self, goal: Goal, h: float) -> None:
        """One regulated pure pursuit step along the goal's path."""
        path = goal.path
        assert path is not None
        goal.path_index = closest_index(
            path, goal.path_index, self.x, self.y, self.params.lookahead
        )
        to_goal = math.hypot(goal.target[0] - self.x, goal.target[1] - self.y)
        arc = pursue(
            self.x, self.y, self.yaw, path.points[goal.path_index :], to_goal, self.params, h
        )
        if not isinstance(arc, Arc):
            self._turn_towards(arc, h)  # the lookahead point is too far off the heading
            return
        if self._can_move_to(arc.x, arc.y):
            self.x, self.y = arc.x, arc.y
        self.yaw = arc.yaw

    def _can_move_to(self, x: float, y: float) -> bool:
        """Whether the robot may move to (x, y): no contact, or less deep in it than now."""
        radius = self.params.robot_radius
        new = self.planner.clearance_at(x, y, self.obstacles)
        if new >= radius:
            return True
        return new >= self.planner.clearance_at(self.x, self.y, self.obstacles)

    def _check_progress(self, goal: Goal) -> None:
        p = self.params
        x0, y0, t0 = goal.progress_at
        if math.hypot(self.x - x0, self.y - y0) >= p.progress_radius:
            goal.progress_at = (self.x, self.y, self.clock)
        elif self.clock - t0 > p.progress_timeout:
            goal.progress_at = (self.x, self.y, self.clock)
            self._fail(
                goal,
                Nav2Error.FAILED_TO_MAKE_PROGRESS,
                f"Failed to make progress: the robot moved less than {p.progress_radius:g} m "
                f"in {p.progress_timeout:g} s",
            )

    def _turn_towards(self, heading: float, h: float) -> bool:
        """Turn in place towards ``heading`` for ``h`` s; return True once facing it."""
        self.yaw, facing = turn_step(self.yaw, heading, self.params, h)
        return facing

    def _end(self, goal: Goal, status: GoalStatus, code: int, message: str) -> None:
        goal.status, goal.error_code, goal.error_msg = status, code, message
        goal.ended_at = self.clock
        goal.behaviour = None
        goal.pending_plan = None
        if self._active is goal:
            self._active = None
        self._changed()

    def _expire(self) -> None:
        old = [
            gid
            for gid, g in self._goals.items()
            if g.ended_at is not None and self.clock - g.ended_at > self.params.retention
        ]
        for gid in old:
            del self._goals[gid]
        if old:
            self._changed()

    def _changed(self) -> None:
        self.status_version += 1
