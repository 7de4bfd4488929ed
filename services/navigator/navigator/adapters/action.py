"""One Nav2 action of one robot over the bridge keys: send a goal, ask its result, cancel it.

``NavigateToPose`` and ``Spin`` are asked alike: the same three queries (each bounded by the
navigator's settings) and the same latched ``GoalStatusArray``, with their own message types.
A goal whose send gets no usable answer may still have reached Nav2 (the answer lost on the
way back): it is canceled at once, and the robot's own word decides what the caller is told
(:func:`navigator.core.status.unanswered_goal_error`).
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass
from typing import Any

from navigator.adapters.answers import EARLY_END_S, first_ok, why_no_answer
from navigator.config import NavigatorSettings
from navigator.core.goals import get_result_values
from navigator.core.runs import NavigationRun
from navigator.core.status import cancel_reply_from_response, status_in, unanswered_goal_error
from shared import keys
from shared.action import cancel_goal_values
from shared.bus import Bus, Cancellation, Reply, fetch_latched
from shared.messages import CancelReply, ErrorCode, ErrorInfo
from shared.ros.cdr import GoalStatusRecord, read_goal_statuses
from shared.ros.codec import (
    CANCEL_GOAL_REQUEST,
    CANCEL_GOAL_RESPONSE,
    NTP_FEEDBACK_MESSAGE,
    NTP_GET_RESULT_REQUEST,
    NTP_GET_RESULT_RESPONSE,
    NTP_SEND_GOAL_REQUEST,
    NTP_SEND_GOAL_RESPONSE,
    SPIN_FEEDBACK_MESSAGE,
    SPIN_GET_RESULT_REQUEST,
    SPIN_GET_RESULT_RESPONSE,
    SPIN_SEND_GOAL_REQUEST,
    SPIN_SEND_GOAL_RESPONSE,
    RosCodec,
)
from shared.ros.codes import CancelReturn, GoalStatus
from shared.settings import RobotConfig

log = logging.getLogger(__name__)

STOP_POLL_S = 0.2
"""Pause between reads of the robot's status while waiting for a canceled goal's end."""


@dataclass(frozen=True)
class ActionTypes:
    """One action's message types, and what the goal is called in messages."""

    send_goal_request: str
    send_goal_response: str
    get_result_request: str
    get_result_response: str
    feedback: str
    what: str
    """The goal in words: "goal", "spin"."""


NAVIGATE_TO_POSE = ActionTypes(
    NTP_SEND_GOAL_REQUEST,
    NTP_SEND_GOAL_RESPONSE,
    NTP_GET_RESULT_REQUEST,
    NTP_GET_RESULT_RESPONSE,
    NTP_FEEDBACK_MESSAGE,
    what="goal",
)
SPIN = ActionTypes(
    SPIN_SEND_GOAL_REQUEST,
    SPIN_SEND_GOAL_RESPONSE,
    SPIN_GET_RESULT_REQUEST,
    SPIN_GET_RESULT_RESPONSE,
    SPIN_FEEDBACK_MESSAGE,
    what="spin",
)


@dataclass(frozen=True)
class _CancelAnswer:
    reply: CancelReply
    code: int | None
    """Nav2's return code (None: no readable answer)."""
    unreachable: bool
    """Nothing on the robot's side answered (no queryable, or it went away)."""


class ActionClient:
    """One robot's Nav2 action (``types``) on the bridge keys of ``topic``."""

    def __init__(
        self,
        bus: Bus,
        robot: RobotConfig,
        topic: str,
        types: ActionTypes,
        settings: NavigatorSettings,
    ) -> None:
        self.robot = robot
        self.codec = RosCodec(robot.ros_distro)
        self.keys = keys.action_keys(robot.bridge_namespace, topic)
        self.types = types
        self._bus = bus
        self._settings = settings

    @property
    def name(self) -> str:
        """The robot's langnav name."""
        return self.robot.name

    def goal_request(self, values: dict[str, Any]) -> bytes:
        """Encode a ``SendGoal`` request; raises ``ValueError`` for values the type rejects."""
        return self.codec.encode(self.codec.build(self.types.send_goal_request, values))

    def read_feedback(self, payload: bytes) -> Any:
        """Decode a feedback message; raises ``ValueError`` when it is unreadable."""
        return self.codec.decode(payload, self.types.feedback)

    def send(self, run: NavigationRun, request: bytes) -> ErrorInfo | None:
        """Send ``run``'s goal; return None once Nav2 accepted it, else why it was not taken.

        No usable answer does not mean no goal: the goal is canceled at once and the robot
        asked, and the error is ``stop_unconfirmed`` unless the robot says it does not have
        the goal (or nothing answers for it at all).
        """
        what = self.types.what
        timeout = self._settings.send_goal_timeout_s
        asked = time.monotonic()
        replies = self._bus.query(self.keys.send_goal, request, timeout=timeout)
        waited = time.monotonic() - asked
        reply = first_ok(replies)
        if reply is None:
            said = why_no_answer(replies, what, timeout, waited)
            return self._unanswered(
                run, said, unreachable=_nothing_answered(replies, timeout, waited)
            )
        try:
            response = self.codec.decode(reply.payload, self.types.send_goal_response)
        except ValueError as exc:
            return self._unanswered(run, f"unreadable {what} answer: {exc}", unreachable=False)
        if not response.accepted:
            return ErrorInfo(
                code=ErrorCode.NAVIGATION_REJECTED, message=f"Nav2 rejected the {what}"
            )
        return None

    def ask_result(
        self, goal_id: bytes, *, timeout: float, cancel: Cancellation | None = None
    ) -> tuple[Any | None, str]:
        """Ask for a goal's result: Nav2's answer, or None and why none came.

        Raises ``ValueError`` when the answer is unreadable.
        """
        request = self.codec.encode(
            self.codec.build(self.types.get_result_request, get_result_values(goal_id))
        )
        asked = time.monotonic()
        replies = self._bus.query(self.keys.get_result, request, timeout=timeout, cancel=cancel)
        reply = first_ok(replies)
        if reply is None:
            return None, why_no_answer(replies, "result request", timeout, time.monotonic() - asked)
        return self.codec.decode(reply.payload, self.types.get_result_response), ""

    def cancel(self, run: NavigationRun) -> CancelReply:
        """Ask Nav2 to cancel ``run``'s goal; ``accepted``: Nav2 took the cancel (CANCELING)."""
        return self._cancel(run).reply

    def read_status(self) -> tuple[list[list[GoalStatusRecord]] | None, str]:
        """Return the robot's latched GoalStatusArray(s), or None and why they are unknown."""
        return self._read_status(self._settings.status_timeout_s)

    # ------------------------------------------------------------ internals

    def _cancel(self, run: NavigationRun) -> _CancelAnswer:
        timeout = self._settings.cancel_timeout_s
        request = self.codec.encode(
            self.codec.build(CANCEL_GOAL_REQUEST, cancel_goal_values(run.goal_id))
        )
        asked = time.monotonic()
        replies = self._bus.query(self.keys.cancel_goal, request, timeout=timeout)
        waited = time.monotonic() - asked
        reply = first_ok(replies)
        if reply is None:
            message = why_no_answer(replies, f"cancel of the {self.types.what}", timeout, waited)
            return _CancelAnswer(
                CancelReply(request_id=run.request_id, accepted=False, message=message),
                None,
                _nothing_answered(replies, timeout, waited),
            )
        try:
            response = self.codec.decode(reply.payload, CANCEL_GOAL_RESPONSE)
        except ValueError as exc:
            message = f"unreadable answer: {exc}"
            return _CancelAnswer(
                CancelReply(request_id=run.request_id, accepted=False, message=message),
                None,
                False,
            )
        answer = cancel_reply_from_response(
            run.request_id, run.goal_id, response, known=run.robot_status
        )
        return _CancelAnswer(answer, int(response.return_code), False)

    def _read_status(self, timeout: float) -> tuple[list[list[GoalStatusRecord]] | None, str]:
        replies = fetch_latched(self._bus, self.keys.status, timeout=timeout)
        if not replies:
            return None, (
                f"no GoalStatusArray on {self.keys.status} (none published yet, or no answer "
                f"within {timeout:g} s)"
            )
        arrays, problems = [], []
        for reply in replies:
            try:
                arrays.append(read_goal_statuses(reply.payload))
            except ValueError as exc:
                problems.append(str(exc))
        if not arrays:
            return None, f"unreadable status on {self.keys.status}: {problems[0]}"
        return arrays, ""

    def _unanswered(self, run: NavigationRun, said: str, *, unreachable: bool) -> ErrorInfo:
        """Cancel a goal whose send got no usable answer, and say what the robot has of it."""
        deadline = time.monotonic() + self._settings.cancel_timeout_s
        canceled = self._cancel(run)
        status, status_read = run.robot_status, False
        if canceled.code != CancelReturn.ERROR_UNKNOWN_GOAL_ID:
            # A cancel Nav2 accepted (or one it refused as the goal is canceling or ended) ends
            # the goal shortly: wait (bounded) for the robot to say so; else one look at it.
            ending = canceled.reply.accepted or canceled.code == CancelReturn.ERROR_GOAL_TERMINATED
            until = deadline if ending else None
            status, status_read = self._goal_status(run, until)
        error = unanswered_goal_error(
            said,
            self.types.what,
            cancel=canceled.reply,
            cancel_code=canceled.code,
            status=status,
            status_read=status_read,
            unreachable=unreachable and canceled.unreachable,
        )
        log.warning(
            "%s: %s of %s not taken (%s): %s",
            self.name,
            self.types.what,
            run.request_id,
            error.code,
            error.message,
        )
        return error

    def _goal_status(
        self, run: NavigationRun, until: float | None
    ) -> tuple[GoalStatus | None, bool]:
        """Return the goal's status on the robot (heard or read) and whether a read succeeded.

        With ``until``, read again until the goal has ended or that moment has passed.
        """
        read = False
        while True:
            status = run.robot_status  # the status subscription's word, if it has one
            if status is None or not status.terminal:
                timeout = self._settings.status_timeout_s
                if until is not None:
                    timeout = min(timeout, max(STOP_POLL_S, until - time.monotonic()))
                arrays, _problem = self._read_status(timeout)
                if arrays is not None:
                    read = True
                    listed = status_in(arrays, run.goal_id)
                    # A goal only moves forward: the further along of the two is the newer.
                    known = [s for s in (status, listed) if s is not None]
                    status = max(known, default=None)
            if status is not None and status.terminal:
                return status, read
            if until is None or time.monotonic() + STOP_POLL_S > until:
                return status, read
            time.sleep(STOP_POLL_S)


def _nothing_answered(replies: list[Reply], timeout_s: float, waited_s: float) -> bool:
    """Whether a query ended well before its timeout with no reply: nothing serves its key."""
    return not replies and waited_s < timeout_s - EARLY_END_S
