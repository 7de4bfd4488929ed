"""The lifecycle of a request: stages, events, the question, cancel.

A request moves ``accepted -> capturing -> locating -> grounding -> navigating`` (``asking``
after ``locating`` while the user picks one of several; ``accepted -> navigating`` for a goal
known without looking, as going back) and ends in exactly one of ``succeeded``, ``failed`` or
``canceled``. Every change is a :class:`RequestEvent` (``seq`` from 0) handed to the publisher
in order, under one lock, so concurrent callers (the pipeline thread, a cancel, a preemption)
can never emit a second terminal event or anything after it.

Cancel before ``navigating`` ends the request at once (whatever is in flight is dropped when
it returns). Once navigating, the goal is already on the robot: cancel only *asks* the
pipeline — through :meth:`RequestRun.on_stop` — to cancel it through the navigator, and
the request ends when the navigation's result (or a bounded wait) says so. A robot's requests
together are :mod:`coordinator.core.book`'s.
"""

from __future__ import annotations

import threading
import time
import uuid
from collections.abc import Callable, Sequence
from enum import StrEnum
from typing import Protocol

from coordinator.core.intent import Choice
from coordinator.core.outcome import navigation_error
from shared.messages import (
    ArrivalCheck,
    Detection,
    ErrorInfo,
    GoalEstimate,
    NavOutcome,
    NavProgress,
    NavResult,
    Pose2D,
    Question,
    RequestEvent,
    RequestRecord,
    RequestStage,
)

_NEXT: dict[RequestStage, tuple[RequestStage, ...]] = {
    RequestStage.ACCEPTED: (RequestStage.CAPTURING, RequestStage.NAVIGATING),
    RequestStage.CAPTURING: (RequestStage.LOCATING,),
    RequestStage.LOCATING: (RequestStage.ASKING, RequestStage.GROUNDING),
    RequestStage.ASKING: (RequestStage.GROUNDING,),
    RequestStage.GROUNDING: (RequestStage.NAVIGATING,),
}
"""The working stages each stage may move on to."""


class CancelOutcome(StrEnum):
    """What a cancel request did."""

    CANCELED = "canceled"
    """The request ended canceled right away."""
    PENDING = "pending"
    """The request is navigating; the navigation is being canceled."""
    ENDED = "ended"
    """The request had already ended; nothing changed."""


def new_request_id() -> str:
    """Return a fresh request id."""
    return uuid.uuid4().hex


class RunJournal(Protocol):
    """Where requests are kept durably (the coordinator's journal file)."""

    def opened(self, run: RequestRun, event: RequestEvent) -> None:
        """Keep a new request and its ``accepted`` event before it is published; raise if not."""

    def updated(self, run: RequestRun) -> None:
        """Keep the run's goal id and pending cancel reason (never raises)."""


class RequestRun:
    """One request's state and event stream."""

    def __init__(
        self,
        *,
        robot: str,
        request_id: str,
        text: str,
        publish: Callable[[RequestEvent], None],
        progress_interval_s: float = 0.5,
        clock: Callable[[], float] = time.monotonic,
        created: float | None = None,
        navigate: bool = True,
        start: Pose2D | None = None,
        destination: str | None = None,
    ) -> None:
        self.robot = robot
        self.request_id = request_id
        self.text = text
        self.navigate = navigate
        """False: the request ends once its goal is estimated."""
        self.start = start
        """Where the robot was when the request came ("go back" returns there)."""
        self.created = time.time() if created is None else created
        self.progress_interval_s = progress_interval_s
        self._publish = publish
        self._clock = clock
        self._events: list[RequestEvent] = []
        self._stage = RequestStage.ACCEPTED
        self._reply: str | None = None
        self._label: str | None = destination
        self._question: Question | None = None
        self._choices: list[Choice] = []
        self._answer: int | None = None
        self._cancel_reason: str | None = None
        self._goal_id: str | None = None
        self._journal: RunJournal | None = None
        self._stop_listeners: list[Callable[[], None]] = []
        self._last_progress: float | None = None
        self._turning = False
        # Re-entrant: a publisher may read the run (record, stage) while an event is emitted.
        self._lock = threading.RLock()
        self._answered = threading.Condition(self._lock)
        self._ended = threading.Event()

    # ------------------------------------------------------------ state

    @property
    def stage(self) -> RequestStage:
        """The current stage."""
        with self._lock:
            return self._stage

    @property
    def terminal(self) -> bool:
        """Whether the request has ended."""
        return self._ended.is_set()

    def wait_end(self, timeout_s: float) -> bool:
        """Wait (bounded) for the request to end; whether it has."""
        return self._ended.wait(timeout_s)

    def last_event(self) -> RequestEvent | None:
        """The newest event (the terminal one once the request has ended)."""
        with self._lock:
            return self._events[-1] if self._events else None

    @property
    def cancel_reason(self) -> str | None:
        """Why the request is being (or was) canceled, if it is."""
        with self._lock:
            return self._cancel_reason

    @property
    def goal_id(self) -> str | None:
        """The robot's action goal id, once Nav2 accepted the request's goal."""
        with self._lock:
            return self._goal_id

    def attach_goal(self, goal_id: str) -> None:
        """Remember the robot's goal id: the robot can be asked about it, and stopped, by it."""
        with self._lock:
            self._goal_id = goal_id
            journal = self._journal
        if journal is not None:
            journal.updated(self)

    def keep_in(self, journal: RunJournal) -> None:
        """Journal the request: its acceptance before it is published, its goal id and a
        pending cancel as they change (its later events are the publisher's to journal)."""
        with self._lock:
            self._journal = journal

    @classmethod
    def restore(
        cls,
        record: RequestRecord,
        *,
        navigate: bool,
        cancel_reason: str | None,
        publish: Callable[[RequestEvent], None],
        progress_interval_s: float = 0.5,
        clock: Callable[[], float] = time.monotonic,
        start: Pose2D | None = None,
    ) -> RequestRun:
        """Rebuild a run from its journaled record: its next event follows the last one kept."""
        run = cls(
            robot=record.robot,
            request_id=record.request_id,
            text=record.text,
            publish=publish,
            progress_interval_s=progress_interval_s,
            clock=clock,
            created=record.created,
            navigate=navigate,
            start=start,
        )
        run._events = list(record.events)
        run._stage = record.stage
        run._reply = record.reply
        run._goal_id = record.goal_id
        run._cancel_reason = cancel_reason
        run._label = next(
            (e.detection.label for e in reversed(record.events) if e.detection is not None), None
        )
        if record.stage.terminal:
            run._ended.set()
        return run

    def record(self) -> RequestRecord:
        """Return everything known about the request."""
        with self._lock:
            return RequestRecord(
                request_id=self.request_id,
                robot=self.robot,
                text=self.text,
                created=self.created,
                stage=self._stage,
                reply=self._reply,
                events=list(self._events),
                goal_id=self._goal_id,
            )

    # ------------------------------------------------------------ transitions

    def accept(self) -> None:
        """Emit the ``accepted`` event (seq 0), journaled first when the run is kept in one.

        A journal's error propagates and the request stays unaccepted (no event).
        """
        with self._lock:
            if self._events:
                raise ValueError(f"request {self.request_id} was already accepted")
            self._emit(RequestStage.ACCEPTED, f"Request accepted: “{self.text}”", durable=True)

    def advance(
        self,
        stage: RequestStage,
        message: str,
        *,
        reply: str | None = None,
        detection: Detection | None = None,
        goal: GoalEstimate | None = None,
    ) -> bool:
        """Move to the next working stage; False if the request has already ended.

        Raises ``ValueError`` when ``stage`` is not the one after the current stage.
        """
        with self._lock:
            if self.terminal:
                return False
            if stage is RequestStage.ASKING or stage not in _NEXT.get(self._stage, ()):
                raise ValueError(f"cannot go from {self._stage} to {stage}")
            if not self._events:
                raise ValueError(f"request {self.request_id} was never accepted")
            if reply is not None:
                self._reply = reply
            if detection is not None:
                self._label = detection.label
            self._emit(stage, message, reply=reply, detection=detection, goal=goal)
            return True

    # ------------------------------------------------------------ the question

    @property
    def question(self) -> Question | None:
        """What the request asks the user, while it is ``asking``."""
        with self._lock:
            return self._question if self._stage is RequestStage.ASKING else None

    @property
    def choices(self) -> list[Choice]:
        """The answers the pending question offers (empty when none is pending)."""
        with self._lock:
            return list(self._choices) if self._stage is RequestStage.ASKING else []

    def ask(
        self, question: Question, choices: Sequence[Choice], *, reply: str | None = None
    ) -> bool:
        """Move from ``locating`` to ``asking`` with ``question``; False if already ended."""
        with self._lock:
            if self.terminal:
                return False
            if self._stage is not RequestStage.LOCATING:
                raise ValueError(f"cannot ask while {self._stage}")
            self._question = question
            self._choices = list(choices)
            self._answer = None
            if reply is not None:
                self._reply = reply
            self._emit(RequestStage.ASKING, question.text, reply=reply, question=question)
            return True

    def answer(self, option: int) -> bool:
        """Answer the pending question with the option of index ``option``; False if the
        request asks nothing now or offers no such option."""
        with self._lock:
            if self.terminal or self._stage is not RequestStage.ASKING or self._answer is not None:
                return False
            if option not in (c.index for c in self._choices):
                return False
            self._answer = option
            self._answered.notify_all()
            return True

    def wait_answer(self, timeout_s: float) -> int | None:
        """Wait (bounded) for the answer; None when the request ended or none came in time."""
        with self._answered:
            self._answered.wait_for(
                lambda: self._answer is not None or self.terminal, timeout=timeout_s
            )
            return None if self.terminal else self._answer

    # ------------------------------------------------------------ navigation

    def progress(self, progress: NavProgress) -> bool:
        """Emit a navigation progress event unless one was emitted too recently."""
        with self._lock:
            if self.terminal or self._stage is not RequestStage.NAVIGATING:
                return False
            now = self._clock()
            if (
                self._last_progress is not None
                and now - self._last_progress < self.progress_interval_s
            ):
                return False
            self._last_progress = now
            self._emit(
                RequestStage.NAVIGATING,
                f"On the way: {progress.distance_remaining:.1f} m to go",
                progress=progress,
            )
            return True

    def notice(self, message: str, *, progress: NavProgress | None = None) -> bool:
        """Tell the user something as it happens (a recovery, a stall, a look around).

        Not rate-limited like :meth:`progress`: each notice is worth an event of its own. Only
        while locating (looking around) or navigating.
        """
        with self._lock:
            if self.terminal or self._stage not in (RequestStage.LOCATING, RequestStage.NAVIGATING):
                return False
            self._emit(self._stage, message, progress=progress)
            return True

    def set_turning(self, turning: bool) -> None:
        """Say whether the robot is turning in place for this request (Nav2's Spin).

        While it turns, a cancel waits for the robot as a navigation's does (the pipeline stops
        the turn and ends the request): a robot that moves is never reported as stopped.
        """
        with self._lock:
            self._turning = turning

    def succeed(
        self,
        message: str,
        *,
        result: NavResult | None = None,
        goal: GoalEstimate | None = None,
        arrival: ArrivalCheck | None = None,
    ) -> bool:
        """End the request ``succeeded``; False if it had already ended."""
        return self._end(RequestStage.SUCCEEDED, message, result=result, goal=goal, arrival=arrival)

    def fail(
        self, error: ErrorInfo, *, reply: str | None = None, result: NavResult | None = None
    ) -> bool:
        """End the request ``failed`` with ``error``; False if it had already ended."""
        return self._end(
            RequestStage.FAILED, error.message, error=error, reply=reply, result=result
        )

    def end_canceled(self, message: str, *, result: NavResult | None = None) -> bool:
        """End the request ``canceled``; False if it had already ended."""
        return self._end(RequestStage.CANCELED, message, result=result)

    @property
    def label(self) -> str | None:
        """What the request is going to (the located object's label), once known."""
        with self._lock:
            return self._label

    def finish_navigation(self, result: NavResult, *, arrival: ArrivalCheck | None = None) -> bool:
        """End the request as its navigation's result says (``arrival``: what was seen there)."""
        with self._lock:
            reason = self._cancel_reason
            label = self._label or "target"
        if result.outcome is NavOutcome.SUCCEEDED:
            # Arrival beats a late cancel: the robot is where the user wanted it.
            message = arrival.reply if arrival is not None else f"Arrived at the {label}"
            return self.succeed(message, result=result, arrival=arrival)
        if reason is not None:
            return self.end_canceled(f"Canceled: {reason}", result=result)
        if result.outcome is NavOutcome.CANCELED:
            return self.end_canceled(f"Navigation was canceled: {result.error_msg}", result=result)
        return self.fail(navigation_error(result, label), result=result)

    # ------------------------------------------------------------ cancel

    def request_cancel(self, reason: str) -> CancelOutcome:
        """Cancel the request: at once before navigating, through the pipeline after."""
        with self._lock:
            if self.terminal:
                return CancelOutcome.ENDED
            if self._cancel_reason is not None:
                return CancelOutcome.PENDING
            self._cancel_reason = reason
            if self._stage is not RequestStage.NAVIGATING and not self._turning:
                self._end(RequestStage.CANCELED, f"Canceled: {reason}")
                return CancelOutcome.CANCELED
            if self._journal is not None:
                # A restarted coordinator must know the robot is to be stopped, not followed.
                self._journal.updated(self)
            self._wake()
            return CancelOutcome.PENDING

    def on_stop(self, listener: Callable[[], None]) -> None:
        """Call ``listener`` when a cancel is requested and when the request ends.

        If either has already happened it is also called at once. Listeners must not block:
        they run under the request's lock (waking a queue is what they are for).
        """
        with self._lock:
            if not self.terminal:
                self._stop_listeners.append(listener)
            stopping = self._cancel_reason is not None or self.terminal
        if stopping:
            listener()

    # ------------------------------------------------------------ internals

    def _end(
        self,
        stage: RequestStage,
        message: str,
        *,
        error: ErrorInfo | None = None,
        reply: str | None = None,
        result: NavResult | None = None,
        goal: GoalEstimate | None = None,
        arrival: ArrivalCheck | None = None,
    ) -> bool:
        with self._lock:
            if self.terminal:
                return False
            if reply is not None:
                self._reply = reply
            self._emit(
                stage, message, error=error, reply=reply, result=result, goal=goal, arrival=arrival
            )
            self._ended.set()
            self._answered.notify_all()
            self._wake()
            self._stop_listeners.clear()
            return True

    def _wake(self) -> None:
        for listener in self._stop_listeners:
            listener()

    def _emit(
        self,
        stage: RequestStage,
        message: str,
        *,
        reply: str | None = None,
        detection: Detection | None = None,
        goal: GoalEstimate | None = None,
        progress: NavProgress | None = None,
        result: NavResult | None = None,
        error: ErrorInfo | None = None,
        question: Question | None = None,
        arrival: ArrivalCheck | None = None,
        durable: bool = False,
    ) -> None:
        event = RequestEvent(
            request_id=self.request_id,
            robot=self.robot,
            # After the last event kept: a restored run's journal may have lost one.
            seq=self._events[-1].seq + 1 if self._events else 0,
            stage=stage,
            message=message,
            reply=reply,
            detection=detection,
            goal=goal,
            progress=progress,
            result=result,
            error=error,
            question=question,
            arrival=arrival,
        )
        if durable and self._journal is not None:
            self._journal.opened(self, event)
        self._events.append(event)
        self._stage = stage
        self._publish(event)
