"""The status and error codes ROS 2 actions carry: action_msgs' goal status and cancel return,
Nav2's NavigateToPose and Spin error codes, and the words for them."""

from __future__ import annotations

from enum import IntEnum


class GoalStatus(IntEnum):
    """``action_msgs/msg/GoalStatus`` status values."""

    UNKNOWN = 0
    ACCEPTED = 1
    EXECUTING = 2
    CANCELING = 3
    SUCCEEDED = 4
    CANCELED = 5
    ABORTED = 6

    @property
    def terminal(self) -> bool:
        """Whether the goal has ended."""
        return self in TERMINAL_STATUSES


TERMINAL_STATUSES = frozenset({GoalStatus.SUCCEEDED, GoalStatus.CANCELED, GoalStatus.ABORTED})


class CancelReturn(IntEnum):
    """``action_msgs/srv/CancelGoal`` return codes."""

    ERROR_NONE = 0
    ERROR_REJECTED = 1
    ERROR_UNKNOWN_GOAL_ID = 2
    ERROR_GOAL_TERMINATED = 3


class Nav2Error(IntEnum):
    """Error codes a Nav2 ``NavigateToPose`` result carries (Jazzy and Kilted).

    Nav2's BT navigator reports the lowest non-zero code of its failing tasks: FollowPath's
    1xx and ComputePathToPose's 2xx (``nav2_msgs/action/FollowPath.action`` and
    ``ComputePathToPose.action``, navigation2 branches ``jazzy`` and ``kilted``); Kilted adds
    NavigateToPose's own 9xxx. Prefixes keep names unique where the actions share one (their
    ``.action`` name is what :func:`nav2_error_text` prints).
    """

    NONE = 0
    CONTROLLER_UNKNOWN = 100
    INVALID_CONTROLLER = 101
    CONTROLLER_TF_ERROR = 102
    INVALID_PATH = 103
    PATIENCE_EXCEEDED = 104
    FAILED_TO_MAKE_PROGRESS = 105
    NO_VALID_CONTROL = 106
    CONTROLLER_TIMED_OUT = 107
    PLANNER_UNKNOWN = 200
    INVALID_PLANNER = 201
    PLANNER_TF_ERROR = 202
    START_OUTSIDE_MAP = 203
    GOAL_OUTSIDE_MAP = 204
    START_OCCUPIED = 205
    GOAL_OCCUPIED = 206
    PLANNER_TIMEOUT = 207
    NO_VALID_PATH = 208
    UNKNOWN = 9000
    FAILED_TO_LOAD_BEHAVIOR_TREE = 9001
    TF_ERROR = 9002
    TIMEOUT = 9003


_NAV2_ERROR_TEXT: dict[int, tuple[str, str]] = {
    Nav2Error.CONTROLLER_UNKNOWN: ("UNKNOWN", "the path follower failed"),
    Nav2Error.INVALID_CONTROLLER: ("INVALID_CONTROLLER", "the requested controller does not exist"),
    Nav2Error.CONTROLLER_TF_ERROR: ("TF_ERROR", "the path follower could not transform the path"),
    Nav2Error.INVALID_PATH: ("INVALID_PATH", "the planned path was invalid"),
    Nav2Error.PATIENCE_EXCEEDED: ("PATIENCE_EXCEEDED", "the path follower ran out of patience"),
    Nav2Error.FAILED_TO_MAKE_PROGRESS: (
        "FAILED_TO_MAKE_PROGRESS",
        "the robot stopped making progress",
    ),
    Nav2Error.NO_VALID_CONTROL: ("NO_VALID_CONTROL", "no safe motion was found"),
    Nav2Error.CONTROLLER_TIMED_OUT: ("CONTROLLER_TIMED_OUT", "the path follower timed out"),
    Nav2Error.PLANNER_UNKNOWN: ("UNKNOWN", "the planner failed"),
    Nav2Error.INVALID_PLANNER: ("INVALID_PLANNER", "the requested planner does not exist"),
    Nav2Error.PLANNER_TF_ERROR: ("TF_ERROR", "the planner could not place the robot or the goal"),
    Nav2Error.START_OUTSIDE_MAP: ("START_OUTSIDE_MAP", "the robot is outside the map"),
    Nav2Error.GOAL_OUTSIDE_MAP: ("GOAL_OUTSIDE_MAP", "the goal is outside the map"),
    Nav2Error.START_OCCUPIED: ("START_OCCUPIED", "the robot is inside an obstacle"),
    Nav2Error.GOAL_OCCUPIED: ("GOAL_OCCUPIED", "the goal is inside an obstacle"),
    Nav2Error.PLANNER_TIMEOUT: ("TIMEOUT", "planning took too long"),
    Nav2Error.NO_VALID_PATH: ("NO_VALID_PATH", "no path leads to the goal"),
    Nav2Error.UNKNOWN: ("UNKNOWN", "navigation failed"),
    Nav2Error.FAILED_TO_LOAD_BEHAVIOR_TREE: (
        "FAILED_TO_LOAD_BEHAVIOR_TREE",
        "the behavior tree could not be loaded",
    ),
    Nav2Error.TF_ERROR: ("TF_ERROR", "the goal could not be placed in the map"),
    Nav2Error.TIMEOUT: ("TIMEOUT", "navigation timed out"),
}


class SpinError(IntEnum):
    """Error codes a Nav2 ``Spin`` result carries (Jazzy; Humble's result has none)."""

    NONE = 0
    UNKNOWN = 700
    TIMEOUT = 701
    TF_ERROR = 702
    COLLISION_AHEAD = 703


_SPIN_ERROR_TEXT: dict[int, str] = {
    SpinError.UNKNOWN: "the spin failed",
    SpinError.TIMEOUT: "the spin ran out of its time allowance",
    SpinError.TF_ERROR: "the spin could not read the robot's heading",
    SpinError.COLLISION_AHEAD: "turning further would collide",
}


def spin_error_text(code: int) -> str | None:
    """Explain a Nav2 Spin error code in words, with its number and name (None: 0 or unknown)."""
    meaning = _SPIN_ERROR_TEXT.get(code)
    if meaning is None:
        return None
    return f"{meaning} (Nav2 Spin error {code} {SpinError(code).name})"


def nav2_error_text(code: int) -> str | None:
    """Explain a Nav2 error code in words, with its number and name (None: 0 or not Nav2's)."""
    known = _NAV2_ERROR_TEXT.get(code)
    if known is None:
        return None
    name, meaning = known
    return f"{meaning} (Nav2 error {code} {name})"
