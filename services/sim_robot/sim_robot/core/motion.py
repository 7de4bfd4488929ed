"""How the simulated robot moves in one control step, as pure functions of its pose.

Regulated pure pursuit along a path (:func:`pursue`, :func:`closest_index`), turning in place
(:func:`turn_step`) and Nav2's Spin velocity profile (:func:`spin_turn`). Whether a move is
allowed (contact with the map or another robot) is for :class:`sim_robot.core.nav.NavCore`
to say: these only propose.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sim_robot.core.goals import NavParams
from sim_robot.core.planner import Path


def wrap(angle: float) -> float:
    """Return ``angle`` in (-pi, pi]."""
    return math.atan2(math.sin(angle), math.cos(angle))


@dataclass(frozen=True)
class Arc:
    """One pure pursuit step: where the arc takes the robot, and its heading at the end."""

    x: float
    y: float
    yaw: float


def closest_index(path: Path, start: int, x: float, y: float, lookahead: float) -> int:
    """Index of the path point nearest (x, y), searched a little ahead of ``start``."""
    spacing = path.length / max(len(path.points) - 1, 1)
    window = int(3.0 * lookahead / max(spacing, 1e-6)) + 2
    part = path.points[start : start + window]
    d = np.hypot(part[:, 0] - x, part[:, 1] - y)
    return start + int(np.argmin(d))


def pursue(
    x: float,
    y: float,
    yaw: float,
    rest: np.ndarray,
    to_goal: float,
    params: NavParams,
    h: float,
) -> Arc | float:
    """Return the arc to drive for ``h`` s towards the lookahead point on ``rest`` (the path
    from the robot on), or the heading to turn to in place first when that point is too far
    off; ``to_goal`` (m) caps the distance driven."""
    ahead = np.hypot(rest[:, 0] - x, rest[:, 1] - y) >= params.lookahead
    carrot = rest[int(np.argmax(ahead))] if bool(ahead.any()) else rest[-1]
    dx, dy = float(carrot[0]) - x, float(carrot[1]) - y
    c, s = math.cos(yaw), math.sin(yaw)
    lx, ly = c * dx + s * dy, -s * dx + c * dy
    if abs(math.atan2(ly, lx)) > params.rotate_to_heading_min_angle:
        return math.atan2(dy, dx)
    square = lx * lx + ly * ly
    curvature = 2.0 * ly / square if square > 1e-12 else 0.0
    v = params.linear_speed
    if abs(v * curvature) > params.max_angular:
        v = params.max_angular / abs(curvature)
    w = v * curvature
    v = min(v, to_goal / h)
    heading = yaw + w * h / 2.0
    return Arc(x + v * h * math.cos(heading), y + v * h * math.sin(heading), wrap(yaw + w * h))


def turn_step(yaw: float, heading: float, params: NavParams, h: float) -> tuple[float, bool]:
    """Turn in place from ``yaw`` towards ``heading`` for ``h`` s: the new yaw, and whether
    the robot faces ``heading`` (within ``heading_tolerance``)."""
    error = wrap(heading - yaw)
    if abs(error) <= params.heading_tolerance:
        return wrap(heading), True
    turn = max(-params.max_angular * h, min(params.max_angular * h, error))
    return wrap(yaw + turn), False


def spin_turn(remaining: float, params: NavParams, h: float) -> float:
    """How far (rad) Nav2's Spin turns in ``h`` s with ``remaining`` rad to go: at
    ``sqrt(2 a remaining)`` within ``[spin_min_speed, spin_max_speed]``, never past the end."""
    speed = math.sqrt(2.0 * params.spin_acceleration * remaining)
    speed = min(max(speed, params.spin_min_speed), params.spin_max_speed)
    return min(speed * h, remaining)
