"""How the navigator answers a goal or spin command: one ``NavigateAccepted``.

``accepted=true`` with the goal's id once Nav2 took the goal (or an adopted one is followed),
else ``accepted=false`` and why; a goal and a spin are sent and answered alike.
"""

from __future__ import annotations

from dataclasses import dataclass

from navigator.adapters.action import ActionClient
from navigator.core.runs import GoalTracker, NavigationRun
from shared.action import goal_id_text
from shared.bus import Query, reply_model
from shared.messages import ErrorCode, ErrorInfo, NavigateAccepted

SHUTTING_DOWN = ErrorInfo(
    code=ErrorCode.NAVIGATION_UNAVAILABLE, message="the navigator is shutting down"
)
"""The refusal of a command that comes while the navigator closes."""


@dataclass(frozen=True)
class Taken:
    """Nav2 took a command's goal."""

    previous: NavigationRun | None
    """The robot's run it preempts (None: none)."""
    ended: bool
    """The robot's status already said the goal ended, before Nav2's answer came."""


def refuse(query: Query, request_id: str, error: ErrorInfo) -> None:
    """Answer a command with ``accepted=false`` and why."""
    reply_model(query, NavigateAccepted(request_id=request_id, accepted=False, error=error))


def accept(query: Query, run: NavigationRun) -> None:
    """Answer a command with ``accepted=true`` and its goal's id."""
    reply_model(
        query,
        NavigateAccepted(
            request_id=run.request_id, accepted=True, goal_id=goal_id_text(run.goal_id)
        ),
    )


def send_goal(
    robot: ActionClient, tracker: GoalTracker, query: Query, run: NavigationRun, request: bytes
) -> Taken | None:
    """Send ``run``'s goal (registered in ``tracker``); it is the robot's active run once taken.

    None: Nav2 did not take it, the command is refused with why, and ``run`` is forgotten.
    """
    error = robot.send(run, request)
    if error is not None:
        tracker.remove(run)
        refuse(query, run.request_id, error)
        return None
    previous = tracker.activate(run)
    return Taken(previous=previous, ended=run.take())
