"""The ROS 2 action client pieces both the navigator and the coordinator use.

The navigator sends goals and follows them; the coordinator only ever *stops* one (a cancel
through the action's ``cancel_goal`` key) and reads the robot's own word on it (the latched
``GoalStatusArray`` on ``status``) when the navigator is gone: the robot's action server, not
a relay, says whether the robot still drives.
"""

from __future__ import annotations

import uuid
from typing import Any

from shared.ros.cdr import GoalStatusRecord
from shared.ros.codes import GoalStatus

ZERO_STAMP = {"sec": 0, "nanosec": 0}
"""A zero stamp: "now" to Nav2 for a goal's frame, "this goal only" in a CancelGoal request."""

RUNNING_STATUSES = frozenset({GoalStatus.ACCEPTED, GoalStatus.EXECUTING, GoalStatus.CANCELING})
"""Statuses of a goal the robot may still be pursuing."""


def new_goal_id() -> bytes:
    """Return a fresh action goal id (a random UUID, 16 bytes)."""
    return uuid.uuid4().bytes


def goal_id_text(goal_id: bytes) -> str:
    """Return the canonical text form of a goal id (``xxxxxxxx-xxxx-…``)."""
    return str(uuid.UUID(bytes=goal_id))


def goal_id_bytes(text: str) -> bytes:
    """Return the 16 bytes of a goal id's text form (``ValueError`` if it is not a UUID)."""
    return uuid.UUID(text).bytes


def uuid_values(goal_id: bytes) -> dict[str, Any]:
    """Return the plain ``unique_identifier_msgs/UUID`` values of a goal id."""
    if len(goal_id) != 16:
        raise ValueError(f"a goal id has 16 bytes, not {len(goal_id)}")
    return {"uuid": list(goal_id)}


def cancel_goal_values(goal_id: bytes) -> dict[str, Any]:
    """Return the plain ``CancelGoal_Request`` values that cancel exactly one goal."""
    # A zero stamp with a non-zero id cancels that goal only (see CancelGoal.srv).
    return {"goal_info": {"goal_id": uuid_values(goal_id), "stamp": ZERO_STAMP}}


def status_of(statuses: list[GoalStatusRecord], goal_id: bytes) -> GoalStatus | None:
    """Return a goal's status in a GoalStatusArray's entries (None: the server does not list it).

    An unknown status number reads as ``UNKNOWN``: it says nothing about the goal's end.
    """
    for listed, _sec, _nanosec, status in statuses:
        if listed == goal_id:
            try:
                return GoalStatus(status)
            except ValueError:
                return GoalStatus.UNKNOWN
    return None
