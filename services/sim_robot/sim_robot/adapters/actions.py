"""NavigateToPose's and Spin's ROS action servers on a robot's :class:`NavCore`, through its link.

As rcl_action makes them: the ``send_goal``, ``get_result`` and ``cancel_goal`` services (CDR
in and out), feedback, and the status list (latched, published whenever a goal's status
changed). A goal or cancel is answered at once; a result waits for the goal's end (at most
``result_timeout_s``). The robot node steps the core on its motion thread, under ``cond``.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable
from typing import Any

import numpy as np

from shared.ros.cdr import goal_status_array
from shared.ros.codec import (
    CANCEL_GOAL_REQUEST,
    CANCEL_GOAL_RESPONSE,
    GOAL_STATUS_ARRAY,
    NTP,
    NTP_FEEDBACK_MESSAGE,
    NTP_GET_RESULT_REQUEST,
    NTP_GET_RESULT_RESPONSE,
    NTP_SEND_GOAL_REQUEST,
    NTP_SEND_GOAL_RESPONSE,
    SPIN,
    SPIN_FEEDBACK_MESSAGE,
    SPIN_GET_RESULT_REQUEST,
    SPIN_GET_RESULT_RESPONSE,
    SPIN_SEND_GOAL_REQUEST,
    SPIN_SEND_GOAL_RESPONSE,
    RosCodec,
)
from shared.ros.codes import GoalStatus
from shared.ros.convert import pose_stamped, seconds_to_stamp, stamp_to_seconds
from shared.settings import RobotConfig
from sim_robot.adapters.ros_link import BadRequest, RosLink
from sim_robot.core.clock import SimClock
from sim_robot.core.goals import Action, Feedback, Goal, GoalRequest, SpinRequest
from sim_robot.core.nav import NavCore

log = logging.getLogger(__name__)


def _uuid(goal_id: bytes) -> dict[str, Any]:
    return {"uuid": np.frombuffer(goal_id, dtype=np.uint8)}


class ActionServers:
    """The NavigateToPose and Spin action servers of one robot.

    ``cond`` guards ``nav`` and is notified whenever a goal may have ended.
    """

    def __init__(
        self,
        link: RosLink,
        codec: RosCodec,
        robot: RobotConfig,
        nav: NavCore,
        cond: threading.Condition,
        clock: SimClock,
        result_timeout_s: float,
    ) -> None:
        self._link = link
        self._codec = codec
        self._robot = robot
        self._nav = nav
        self._cond = cond
        self._clock = clock
        self._result_timeout = result_timeout_s
        self._closing = False
        self._status_lock = threading.Lock()
        self._published_status = -1
        topics = robot.topics
        # Humble's results carry no error code (and NavigateToPose's nothing at all).
        self._result_fields = {
            kind: {name for name, _ in codec.store.fielddefs[f"{ros}_Result"][1]}
            for kind, ros in ((Action.NAVIGATE, NTP), (Action.SPIN, SPIN))
        }
        action = f"{topics.navigate_to_pose}/_action"
        self._action_name = action
        self._spin_name = f"{topics.spin}/_action"
        publisher = link.publisher
        self._publish_feedback = publisher(f"{action}/feedback", NTP_FEEDBACK_MESSAGE)
        self._publish_spin_feedback = publisher(
            f"{self._spin_name}/feedback", SPIN_FEEDBACK_MESSAGE
        )
        # Transient local in ROS 2 (rcl_action's status QoS).
        self._status_publishers = {
            kind: publisher(f"{name}/status", GOAL_STATUS_ARRAY, latched=True)
            for kind, name in ((Action.NAVIGATE, action), (Action.SPIN, self._spin_name))
        }

    def serve(self) -> None:
        """Declare both actions' services on the link."""
        # A goal or cancel is answered at once (inline: no hand-over to a worker); a result
        # waits for the goal's end, on a worker. The two inline ones take only locks held for
        # a motion step or a status put, which never waits (a congested link drops it).
        nav, spin = self._action_name, self._spin_name
        services: list[tuple[str, str, str, Callable[[bytes], bytes], bool]] = [
            (
                f"{nav}/send_goal",
                NTP_SEND_GOAL_REQUEST,
                NTP_SEND_GOAL_RESPONSE,
                self._send_goal,
                True,
            ),
            (
                f"{nav}/get_result",
                NTP_GET_RESULT_REQUEST,
                NTP_GET_RESULT_RESPONSE,
                lambda payload: self._get_result(Action.NAVIGATE, payload),
                False,
            ),
            (
                f"{nav}/cancel_goal",
                CANCEL_GOAL_REQUEST,
                CANCEL_GOAL_RESPONSE,
                lambda payload: self._cancel_goal(Action.NAVIGATE, payload),
                True,
            ),
            (
                f"{spin}/send_goal",
                SPIN_SEND_GOAL_REQUEST,
                SPIN_SEND_GOAL_RESPONSE,
                self._send_spin,
                True,
            ),
            (
                f"{spin}/get_result",
                SPIN_GET_RESULT_REQUEST,
                SPIN_GET_RESULT_RESPONSE,
                lambda payload: self._get_result(Action.SPIN, payload),
                False,
            ),
            (
                f"{spin}/cancel_goal",
                CANCEL_GOAL_REQUEST,
                CANCEL_GOAL_RESPONSE,
                lambda payload: self._cancel_goal(Action.SPIN, payload),
                True,
            ),
        ]
        for name, request_type, reply_type, handler, inline in services:
            self._link.serve(name, request_type, reply_type, handler, inline=inline)

    def shutdown(self, message: str) -> None:
        """Refuse new goals and abort the unfinished ones (answering waiting get_result)."""
        with self._cond:
            self._closing = True
            self._nav.abort_all(message)
            self._cond.notify_all()

    def publish_feedback(self, feedback: Feedback, stamp: dict[str, int]) -> None:
        """Publish one NavigateToPose feedback sample, stamped ``stamp``."""
        message = self._codec.build(
            NTP_FEEDBACK_MESSAGE,
            {
                "goal_id": _uuid(feedback.goal_id),
                "feedback": {
                    "current_pose": pose_stamped(feedback.current_pose, stamp),
                    "navigation_time": seconds_to_stamp(feedback.navigation_time),
                    "estimated_time_remaining": seconds_to_stamp(feedback.estimated_time_remaining),
                    "number_of_recoveries": feedback.number_of_recoveries,
                    "distance_remaining": feedback.distance_remaining,
                },
            },
        )
        self._publish_feedback(self._codec.encode(message))

    def publish_spin_feedback(self, goal_id: bytes, turned: float) -> None:
        """Publish one Spin feedback sample (``angular_distance_traveled``)."""
        message = self._codec.build(
            SPIN_FEEDBACK_MESSAGE,
            {"goal_id": _uuid(goal_id), "feedback": {"angular_distance_traveled": turned}},
        )
        self._publish_spin_feedback(self._codec.encode(message))

    def publish_status(self) -> None:
        """Publish both actions' status lists if a goal's status changed since last time."""
        with self._status_lock:
            with self._cond:
                version = self._nav.status_version
                if version == self._published_status:
                    return
                lists = {kind: self._nav.statuses(kind) for kind in self._status_publishers}
            for kind, goals in lists.items():
                stamps = [seconds_to_stamp(g.stamp) for g in goals]
                self._status_publishers[kind](
                    goal_status_array(
                        (g.goal_id, t["sec"], t["nanosec"], int(g.status))
                        for g, t in zip(goals, stamps, strict=True)
                    )
                )
            self._published_status = version

    # Each handler maps request CDR to reply CDR; a BadRequest (undecodable request) is answered
    # by the link: an invalid_request error on Zenoh, no reply on DDS (as a ROS 2 service).

    def _request(self, payload: bytes, request_type: str) -> Any:
        try:
            return self._codec.decode(payload, request_type)
        except ValueError as exc:
            raise BadRequest(str(exc)) from exc

    def _send_goal(self, payload: bytes) -> bytes:
        request = self._request(payload, NTP_SEND_GOAL_REQUEST)
        goal_id = bytes(request.goal_id.uuid)
        pose = request.goal.pose
        goal = GoalRequest(
            frame_id=str(pose.header.frame_id),
            x=float(pose.pose.position.x),
            y=float(pose.pose.position.y),
            qx=float(pose.pose.orientation.x),
            qy=float(pose.pose.orientation.y),
            qz=float(pose.pose.orientation.z),
            qw=float(pose.pose.orientation.w),
            behavior_tree=str(request.goal.behavior_tree),
        )
        return self._accept(goal_id, goal, NTP_SEND_GOAL_RESPONSE)

    def _send_spin(self, payload: bytes) -> bytes:
        request = self._request(payload, SPIN_SEND_GOAL_REQUEST)
        spin = SpinRequest(
            target_yaw=float(request.goal.target_yaw),
            time_allowance=stamp_to_seconds(request.goal.time_allowance),
        )
        return self._accept(bytes(request.goal_id.uuid), spin, SPIN_SEND_GOAL_RESPONSE)

    def _accept(self, goal_id: bytes, goal: GoalRequest | SpinRequest, response_type: str) -> bytes:
        """Hand a goal of either action to the core; return the send_goal response's CDR."""
        with self._cond:
            stamp_s = self._clock.now()
            accepted = not self._closing and self._nav.send_goal(goal_id, goal, stamp_s)
            ended = self._nav.goal(goal_id) if accepted else None
            self._cond.notify_all()
        if accepted:
            # Debug: the navigator logs each goal it sends; this line per goal and the cancel's
            # are the stand-in's own CPU on the machine being measured.
            log.debug("robot %s: goal %s accepted: %s", self._robot.name, goal_id.hex(), goal)
            if ended is not None and ended.status.terminal:
                log.warning(
                    "robot %s: goal %s aborted: %s",
                    self._robot.name,
                    goal_id.hex(),
                    ended.error_msg,
                )
        else:
            log.warning(
                "robot %s: goal %s rejected (duplicate id or shutting down)",
                self._robot.name,
                goal_id.hex(),
            )
        self.publish_status()
        response = self._codec.build(
            response_type, {"accepted": accepted, "stamp": seconds_to_stamp(stamp_s)}
        )
        return self._codec.encode(response)

    def _get_result(self, action: Action, payload: bytes) -> bytes:
        spin = action is Action.SPIN
        request = self._request(
            payload, SPIN_GET_RESULT_REQUEST if spin else NTP_GET_RESULT_REQUEST
        )
        goal_id = bytes(request.goal_id.uuid)
        with self._cond:
            goal = self._nav.goal(goal_id)
            if goal is not None and goal.action is not action:
                goal = None  # another action server's goal: unknown to this one
            if goal is not None:
                self._cond.wait_for(lambda: goal.status.terminal, timeout=self._result_timeout)
            status, result = self._result_of(action, goal)
        if goal is not None and not goal.status.terminal:
            log.warning("robot %s: get_result for %s timed out", self._robot.name, goal_id.hex())
        elif goal is not None and goal.status == GoalStatus.ABORTED:
            log.info(
                "robot %s: goal %s aborted (%d): %s",
                self._robot.name,
                goal_id.hex(),
                goal.error_code,
                goal.error_msg,
            )
        response = self._codec.build(
            SPIN_GET_RESULT_RESPONSE if spin else NTP_GET_RESULT_RESPONSE,
            {"status": status, "result": result},
        )
        return self._codec.encode(response)

    def _result_of(self, action: Action, goal: Goal | None) -> tuple[int, dict[str, Any]]:
        if goal is None:
            # rclcpp answers an unknown goal id at once with STATUS_UNKNOWN and an empty result.
            return int(GoalStatus.UNKNOWN), {}
        ended = goal.ended_at if goal.ended_at is not None else goal.started_at
        values = {
            "error_code": int(goal.error_code),
            "error_msg": goal.error_msg,
            "total_elapsed_time": seconds_to_stamp(max(ended - goal.started_at, 0.0)),
        }
        fields = self._result_fields[action]
        return int(goal.status), {k: v for k, v in values.items() if k in fields}

    def _cancel_goal(self, action: Action, payload: bytes) -> bytes:
        request = self._request(payload, CANCEL_GOAL_REQUEST)
        goal_id = bytes(request.goal_info.goal_id.uuid)
        with self._cond:
            outcome = self._nav.cancel(goal_id, stamp_to_seconds(request.goal_info.stamp), action)
            self._cond.notify_all()
        log.debug(
            "robot %s: cancel %s -> %s (%d goals)",
            self._robot.name,
            goal_id.hex(),
            outcome.return_code.name,
            len(outcome.goals_canceling),
        )
        response = self._codec.build(
            CANCEL_GOAL_RESPONSE,
            {
                "return_code": int(outcome.return_code),
                "goals_canceling": [
                    {"goal_id": _uuid(gid), "stamp": seconds_to_stamp(stamp)}
                    for gid, stamp in outcome.goals_canceling
                ],
            },
        )
        self.publish_status()
        return self._codec.encode(response)
