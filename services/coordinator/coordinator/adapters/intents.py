"""Answers to messages that start no request: stop, where are you, what do you see, chat, and
the answer to a pending question. Each is one :class:`SubmitReply` with ``reply`` set.

A stop waits (bounded by ``reply_wait_s``) for the robot to confirm that the request's
navigation ended, and says "Stopped." only then; otherwise it says the robot may still move.
"""

from __future__ import annotations

import logging
import math
import uuid

from coordinator.adapters.robot import RobotLink
from coordinator.adapters.vision import Vision
from coordinator.config import CoordinatorSettings
from coordinator.core.frames import CaptureError
from coordinator.core.intent import CHAT_REPLIES, Reading, Talk
from coordinator.core.lifecycle import CancelOutcome, RequestRun
from coordinator.core.memory import ObjectMemory
from shared import keys
from shared.bus import BusError
from shared.messages import (
    DescribeQuery,
    ErrorCode,
    ErrorInfo,
    Intent,
    Point3,
    RequestStage,
    SceneDescription,
    SubmitReply,
)

log = logging.getLogger(__name__)

STOP_REASON = "stopped at the user's request"
NEAR_COUNT, NEAR_M = 3, 5.0
""""Where are you?" names at most this many remembered objects, this close."""


def open_run(link: RobotLink) -> RequestRun | None:
    """The robot's newest unfinished request (the one a stop or an answer is for)."""
    return next((run for run in reversed(link.book.runs()) if not run.terminal), None)


def asking_run(link: RobotLink) -> RequestRun | None:
    """The robot's request that waits for the user's answer, if one does."""
    run = open_run(link)
    return run if run is not None and run.stage is RequestStage.ASKING else None


class IntentAnswers:
    """Answers the intents that make no navigation request."""

    def __init__(self, vision: Vision, settings: CoordinatorSettings, memory: ObjectMemory) -> None:
        self._vision = vision
        self._settings = settings
        self._memory = memory

    def answer(self, link: RobotLink, reading: Reading) -> SubmitReply:
        """The reply to a message read as ``reading`` (not ``navigate`` nor ``go_back``)."""
        if reading.intent is Intent.STOP:
            return self.stop(link)
        if reading.intent is Intent.ANSWER:
            return self._answer(link, reading.choice)
        if reading.intent is Intent.WHERE:
            return _reply(Intent.WHERE, self.where(link))
        if reading.intent is Intent.DESCRIBE:
            return _reply(Intent.DESCRIBE, self.describe(link))
        return _reply(Intent.CHAT, CHAT_REPLIES[reading.talk or Talk.UNCLEAR])

    def stop(self, link: RobotLink) -> SubmitReply:
        """Stop the robot's running request; say "Stopped." only once the robot confirmed it."""
        run = open_run(link)
        if run is None:
            return _reply(Intent.STOP, "I have nothing running to stop.")
        outcome = run.request_cancel(STOP_REASON)
        if outcome is CancelOutcome.ENDED:
            return _reply(Intent.STOP, "Nothing to stop: that request had already ended.", run)
        if outcome is CancelOutcome.CANCELED:
            return _reply(Intent.STOP, "Stopped. I had not started moving yet.", run)
        if not run.wait_end(self._settings.reply_wait_s):
            return _reply(
                Intent.STOP,
                "Stopping: the robot has not confirmed it yet, so it may still be moving.",
                run,
            )
        last = run.last_event()
        assert last is not None  # an ended request has its terminal event
        if last.stage is RequestStage.CANCELED:
            return _reply(Intent.STOP, "Stopped.", run)
        if last.stage is RequestStage.SUCCEEDED:
            return _reply(Intent.STOP, f"I had just arrived. {last.message}", run)
        if last.error is not None and last.error.code is ErrorCode.STOP_UNCONFIRMED:
            return _reply(
                Intent.STOP,
                "I asked the robot to stop, but nothing confirmed that it did: it may still "
                "be moving.",
                run,
            )
        return _reply(Intent.STOP, f"It had already ended: {last.message}", run)

    def _answer(self, link: RobotLink, choice: int | None) -> SubmitReply:
        run = asking_run(link)
        if run is None:
            return _reply(Intent.ANSWER, "I have no question waiting for an answer.")
        if choice is None:
            run.request_cancel("you said not to go")
            return _reply(Intent.ANSWER, "All right, I'm not going anywhere.", run)
        return self.choose(run, choice)

    def choose(self, run: RequestRun, option: int) -> SubmitReply:
        """Answer ``run``'s question with ``option`` (a typed answer, or a button's)."""
        question = run.question
        label = (
            next((o.label for o in question.options if o.index == option), None)
            if question is not None
            else None
        )
        if label is None or not run.answer(option):
            return SubmitReply(
                request_id=run.request_id,
                accepted=False,
                intent=Intent.ANSWER,
                error=_invalid(f"request {run.request_id} asks no question with option {option}"),
            )
        return _reply(Intent.ANSWER, f"Going to {label}.", run)

    def where(self, link: RobotLink) -> str:
        """Where the robot is, from its pose, and what it is doing."""
        status = link.status()
        pose = status.pose
        if pose is None:
            said = "I don't know where I am: my position on the map is not available."
        else:
            heading = math.degrees(pose.yaw) % 360
            said = f"I'm at x {pose.x:.1f} m, y {pose.y:.1f} m on the map, heading {heading:.0f}°."
            here = Point3(x=pose.x, y=pose.y)
            near = [
                (o.label, math.hypot(o.position.x - pose.x, o.position.y - pose.y))
                for o in self._memory.nearest(link.name, here, NEAR_COUNT)
            ]
            named = [f"the {label} {d:.1f} m away" for label, d in near if d <= NEAR_M]
            if named:
                said += f" Near me: {', '.join(named)}."
        run = open_run(link)
        if run is not None and run.stage is RequestStage.NAVIGATING:
            said += f" I'm on my way to the {run.label or 'goal'}."
        elif run is not None and run.stage is RequestStage.ASKING and run.question is not None:
            said += f" I'm waiting for your answer: {run.question.text}"
        return said

    def describe(self, link: RobotLink) -> str:
        """What the robot's camera shows now, in the VLM's words."""
        vision = self._vision
        try:
            view = vision.look(link)
            scene = vision.ask_vlm(
                link,
                None,
                keys.vlm_describe(),
                SceneDescription,
                view,
                DescribeQuery(
                    request_id=f"describe-{uuid.uuid4().hex}",
                    compressed=link.config.color_compressed,
                ),
                timeout=self._settings.reply_wait_s,
            )
        except CaptureError as exc:
            return f"I cannot see right now: {exc.error.message}"
        except BusError as exc:
            # Bounded by reply_wait_s here, not the locate's vlm_timeout_s.
            why = (
                f"the vision model did not answer within {self._settings.reply_wait_s:g} s"
                if exc.timed_out
                else vision.vlm_error(exc).message
            )
            return f"I cannot say what I see right now: {why}"
        if scene is None or not scene.reply.strip():
            return "I cannot make out anything in view."
        return scene.reply.strip()


def _reply(intent: Intent, text: str, run: RequestRun | None = None) -> SubmitReply:
    return SubmitReply(
        request_id=run.request_id if run is not None else "",
        accepted=True,
        intent=intent,
        reply=text,
    )


def _invalid(message: str) -> ErrorInfo:
    return ErrorInfo(code=ErrorCode.INVALID_REQUEST, message=message)
