"""The navigator's commands, progress and results (NavigateToPose and Spin, relayed)."""

from __future__ import annotations

import math
from enum import StrEnum

from pydantic import Field

from shared.messages.base import ErrorInfo, Model
from shared.messages.geometry import NavGoal, Pose2D


class NavigateCommand(Model):
    """Drive the robot to ``goal``; progress and result arrive on the request's nav keys."""

    request_id: str
    goal: NavGoal
    behavior_tree: str = ""
    adopt_goal_id: str | None = None
    """Follow this goal, already on the robot (sent by a navigator that has since restarted),
    instead of sending ``goal``: its progress and result arrive on the request's nav keys."""


class NavigateAccepted(Model):
    """The navigator's answer to a command: whether Nav2 took the goal, and its id."""

    request_id: str
    accepted: bool
    goal_id: str | None = None
    error: ErrorInfo | None = None


class NavProgress(Model):
    """Nav2 feedback, relayed."""

    request_id: str
    current_pose: Pose2D
    distance_remaining: float
    navigation_time_s: float
    estimated_time_remaining_s: float
    number_of_recoveries: int


class NavOutcome(StrEnum):
    """How a navigation ended."""

    SUCCEEDED = "succeeded"
    ABORTED = "aborted"
    CANCELED = "canceled"
    TIMEOUT = "timeout"


class NavResult(Model):
    """The final word on one navigation goal."""

    request_id: str
    outcome: NavOutcome
    error_code: int = 0
    error_msg: str = ""
    final_pose: Pose2D | None = None


class SpinCommand(Model):
    """Turn the robot in place by ``angle`` (rad, + counter-clockwise) with Nav2's Spin."""

    request_id: str
    angle: float = Field(allow_inf_nan=False, ge=-4 * math.pi, le=4 * math.pi)
    time_allowance_s: float = Field(default=0.0, ge=0.0, allow_inf_nan=False)
    """Nav2 aborts the spin past this (its TIMEOUT); 0: no limit of Nav2's own."""


class SpinProgress(Model):
    """Nav2 Spin feedback, relayed: how far the robot has turned so far (rad, unsigned)."""

    request_id: str
    angular_distance_traveled: float


class CancelReply(Model):
    """Answer to a cancel request."""

    request_id: str
    accepted: bool
    message: str
