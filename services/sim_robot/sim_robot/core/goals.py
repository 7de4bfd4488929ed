"""What the Nav2-like action servers of :mod:`sim_robot.core.nav` work with.

Their parameters (:class:`NavParams`), the goals of both actions as asked (:class:`GoalRequest`,
:class:`SpinRequest`) and as tracked (:class:`Goal`), feedback and cancel answers, and the plan
requests a deferred planner takes (:class:`PlanRequest`, answered with a :data:`PlanOutcome`),
and the recoveries tried when a goal fails (:data:`RECOVERABLE`, :func:`recovery`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import Enum

from pydantic import BaseModel, ConfigDict, Field

from shared.messages import Pose2D
from shared.ros.codes import CancelReturn, GoalStatus, Nav2Error
from sim_robot.core.planner import Circle, CostParams, Path, PlanError

UUID_LENGTH = 16
ZERO_UUID = bytes(UUID_LENGTH)


class NavParams(BaseModel):
    """Motion limits, tolerances, costmap and behaviour parameters (TurtleBot3 Waffle, Nav2)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    linear_speed: float = Field(default=0.26, gt=0.0)
    max_angular: float = Field(default=1.82, gt=0.0)
    xy_tolerance: float = Field(default=0.25, gt=0.0)
    heading_tolerance: float = Field(default=1e-3, gt=0.0)
    """Turning to the goal heading stops this close (rad); below Nav2's 0.25 rad yaw check."""
    robot_radius: float = Field(default=0.22, gt=0.0)
    inflation_radius: float = Field(default=0.70, gt=0.0)
    goal_tolerance: float = Field(default=0.0, ge=0.0)
    """NavFn's planner ``tolerance`` (0.5 m in Nav2's TurtleBot3 configuration): an occupied
    goal is planned to the nearest free cell this close; 0 aborts it with GOAL_OCCUPIED."""
    cost_scaling_factor: float = Field(default=3.0, gt=0.0)
    cost_travel_multiplier: float = Field(default=2.0, ge=0.0)
    lookahead: float = Field(default=0.6, gt=0.0)
    """Pure pursuit lookahead distance (m), RPP's ``lookahead_dist``."""
    rotate_to_heading_min_angle: float = Field(default=0.785, gt=0.0)
    replan_period: float = Field(default=1.0, gt=0.0)
    """Least time between re-plans of a path another robot blocks (s)."""
    plan_timeout: float = Field(default=60.0, gt=0.0)
    """Longest wait for a deferred plan (s): then planning fails with PLANNER_TIMEOUT, like a
    ComputePathToPose that runs out of time, and whatever keeps the path from coming back
    cannot hold the goal forever."""
    progress_radius: float = Field(default=0.5, gt=0.0)
    progress_timeout: float = Field(default=10.0, gt=0.0)
    max_recoveries: int = Field(default=6, ge=0)
    spin_angle: float = Field(default=1.57, gt=0.0)
    wait_time: float = Field(default=5.0, gt=0.0)
    backup_distance: float = Field(default=0.3, gt=0.0)
    backup_speed: float = Field(default=0.15, gt=0.0)
    spin_max_speed: float = Field(default=1.0, gt=0.0)
    """The Spin behaviour's ``max_rotational_vel`` (rad/s, Nav2's default)."""
    spin_min_speed: float = Field(default=0.4, gt=0.0)
    """The Spin behaviour's ``min_rotational_vel`` (rad/s)."""
    spin_acceleration: float = Field(default=3.2, gt=0.0)
    """The Spin behaviour's ``rotational_acc_lim`` (rad/s²): it slows down to stop on the angle."""
    control_period: float = Field(default=0.05, gt=0.0, le=0.2)
    """Integration step (s): ``step`` sub-divides longer intervals, like a 20 Hz controller."""
    retention: float = Field(default=900.0, gt=0.0)
    """How long ended goals stay listed and answer get_result (rclcpp's default 15 min)."""

    def cost_params(self) -> CostParams:
        """Return the planner's share of the parameters."""
        return CostParams(
            robot_radius=self.robot_radius,
            inflation_radius=self.inflation_radius,
            cost_scaling_factor=self.cost_scaling_factor,
            cost_travel_multiplier=self.cost_travel_multiplier,
            goal_tolerance=self.goal_tolerance,
        )


@dataclass(frozen=True)
class GoalRequest:
    """What a NavigateToPose goal asks for: a pose in a frame."""

    frame_id: str
    x: float
    y: float
    qx: float = 0.0
    qy: float = 0.0
    qz: float = 0.0
    qw: float = 1.0
    behavior_tree: str = ""


@dataclass(frozen=True)
class SpinRequest:
    """What a Spin goal asks for: turn in place by ``target_yaw`` (rad, + counter-clockwise)."""

    target_yaw: float
    time_allowance: float = 0.0
    """Seconds; 0 means no limit (as in Nav2)."""


class Action(Enum):
    """The action servers the core stands for."""

    NAVIGATE = "navigate_to_pose"
    SPIN = "spin"


class Recovery(Enum):
    """The default tree's recovery actions, tried in turn (its ``RoundRobin``)."""

    CLEAR = "clear costmaps"
    SPIN = "spin"
    WAIT = "wait"
    BACKUP = "back up"


@dataclass
class Behaviour:
    kind: Recovery
    remaining: float
    """Radians, seconds or metres still to go."""


# Nav2's WouldAPlannerRecoveryHelp / WouldAControllerRecoveryHelp: the failures a recovery
# behaviour may cure. Anything else (a goal inside an obstacle, …) ends the goal at once.
RECOVERABLE = frozenset(
    {
        Nav2Error.PLANNER_UNKNOWN,
        Nav2Error.NO_VALID_PATH,
        Nav2Error.PLANNER_TIMEOUT,
        Nav2Error.CONTROLLER_UNKNOWN,
        Nav2Error.PATIENCE_EXCEEDED,
        Nav2Error.FAILED_TO_MAKE_PROGRESS,
        Nav2Error.NO_VALID_CONTROL,
    }
)


def recovery(count: int, params: NavParams) -> Behaviour:
    """Return the recovery to run after ``count`` of them: the round robin's next, in full."""
    kind = list(Recovery)[count % len(Recovery)]
    amount = {
        Recovery.CLEAR: 0.0,
        Recovery.SPIN: params.spin_angle,
        Recovery.WAIT: params.wait_time,
        Recovery.BACKUP: params.backup_distance,
    }[kind]
    return Behaviour(kind, amount)


@dataclass(frozen=True)
class PlanRequest:
    """A path the server waits for: from the robot to a goal, around the other robots."""

    seq: int
    """Unique per NavCore: a result is matched to the request it answers by it."""
    goal_id: bytes
    start: tuple[float, float]
    goal: tuple[float, float]
    obstacles: tuple[Circle, ...]
    asked_at: float
    """The NavCore's clock when it was made."""


PlanOutcome = Path | PlanError
"""What planning gives: a path, or the planner's error."""


@dataclass
class Goal:
    """One goal the server knows about."""

    goal_id: bytes
    request: GoalRequest | SpinRequest
    stamp: float
    """When it was accepted (the caller's clock, used for cancel-by-stamp and the status list)."""
    status: GoalStatus
    started_at: float
    yaw: float | None = None
    error_code: int = Nav2Error.NONE
    """Nav2Error for NavigateToPose, SpinError for Spin."""
    error_msg: str = ""
    ended_at: float | None = None
    path: Path | None = None
    """The path being followed (the last one planned)."""
    recoveries: int = 0
    path_index: int = 0
    needs_plan: bool = True
    planned_at: float = -math.inf
    pending_plan: PlanRequest | None = None
    """The plan asked for and not yet received (deferred planning only)."""
    behaviour: Behaviour | None = None
    progress_at: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """(x, y, time) where the progress checker last saw the robot make progress."""
    turned: float = 0.0
    """A Spin goal's ``angular_distance_traveled`` (rad)."""

    @property
    def action(self) -> Action:
        """Which action server the goal belongs to."""
        return Action.SPIN if isinstance(self.request, SpinRequest) else Action.NAVIGATE

    @property
    def target(self) -> tuple[float, float]:
        """A NavigateToPose goal's (x, y)."""
        assert isinstance(self.request, GoalRequest), "a Spin goal has no target position"
        return self.request.x, self.request.y


@dataclass(frozen=True)
class Feedback:
    """One NavigateToPose feedback sample."""

    goal_id: bytes
    current_pose: Pose2D
    navigation_time: float
    estimated_time_remaining: float
    number_of_recoveries: int
    distance_remaining: float


@dataclass(frozen=True)
class CancelResponse:
    """The answer to a cancel request: a return code and the goals now canceling."""

    return_code: CancelReturn
    goals_canceling: list[tuple[bytes, float]] = field(default_factory=list)


def goal_yaw(r: GoalRequest) -> float | None:
    """Return the goal heading, or None when the orientation says "any" (identity or zero)."""
    norm = math.sqrt(r.qx * r.qx + r.qy * r.qy + r.qz * r.qz + r.qw * r.qw)
    if norm < 1e-9:
        return None
    qx, qy, qz, qw = r.qx / norm, r.qy / norm, r.qz / norm, r.qw / norm
    if abs(abs(qw) - 1.0) < 1e-9:
        return None
    return math.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))
