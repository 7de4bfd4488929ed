"""A user's requests: submission, stages, questions, events, records and history pages."""

from __future__ import annotations

import time
from enum import StrEnum
from typing import Annotated, Self

from pydantic import Field, StringConstraints, model_validator

from shared.messages.base import ErrorInfo, Model
from shared.messages.navigation import NavProgress, NavResult
from shared.messages.perception import Detection, GoalEstimate

MAX_TEXT_LENGTH = 1000

RequestText = Annotated[
    str, StringConstraints(strip_whitespace=True, min_length=1, max_length=MAX_TEXT_LENGTH)
]
RequestId = Annotated[str, StringConstraints(pattern=r"^[A-Za-z0-9_-]{1,64}$")]


class RequestStage(StrEnum):
    """Stages of a request; the last three are terminal."""

    ACCEPTED = "accepted"
    CAPTURING = "capturing"
    LOCATING = "locating"
    ASKING = "asking"
    """Waiting for the user to answer the request's question (which of several, or whether)."""
    GROUNDING = "grounding"
    NAVIGATING = "navigating"
    SUCCEEDED = "succeeded"
    FAILED = "failed"
    CANCELED = "canceled"

    @property
    def terminal(self) -> bool:
        """Whether no event follows this one."""
        return self in (RequestStage.SUCCEEDED, RequestStage.FAILED, RequestStage.CANCELED)


class Intent(StrEnum):
    """What a submitted message asks for, as the coordinator's intent step reads it."""

    NAVIGATE = "navigate"
    """A destination: a new request goes to the VLM."""
    STOP = "stop"
    """Stop (cancel, wait): the robot's running request is stopped."""
    WHERE = "where"
    """Where the robot is."""
    DESCRIBE = "describe"
    """What the robot sees now."""
    GO_BACK = "go_back"
    """Return to where the last request started: a new request with that goal."""
    CHAT = "chat"
    """A greeting or words that are no destination: a short helpful reply."""
    ANSWER = "answer"
    """The answer to the question a request is asking: that request goes on."""


class SubmitRequest(Model):
    """A user's natural-language request to one robot.

    ``answer_to`` + ``option``: a button's answer to request ``answer_to``'s question (the
    option's index); ``text`` then carries the option's words, as if typed.
    """

    text: RequestText
    request_id: RequestId | None = None
    navigate: bool = True
    """False: stop once the goal is estimated (the terminal event carries it); no motion."""
    answer_to: RequestId | None = None
    option: int | None = Field(default=None, ge=0)

    @model_validator(mode="after")
    def _answer_complete(self) -> Self:
        if (self.answer_to is None) != (self.option is None):
            raise ValueError("answer_to and option go together")
        return self


class SubmitReply(Model):
    """The coordinator's answer to a submission.

    ``intent`` says what the message was read as. ``reply``: the answer itself for an intent
    that starts no request (stop, where, describe, chat, answer); ``request_id`` then names
    the request it acted on, or is empty.
    """

    request_id: str
    accepted: bool
    error: ErrorInfo | None = None
    intent: Intent = Intent.NAVIGATE
    reply: str | None = None


class QuestionOption(Model):
    """One answer a question offers (a button)."""

    index: int = Field(ge=0)
    label: str


class Question(Model):
    """What a request in stage ``asking`` asks the user; answered by the next message to the
    robot or by ``SubmitRequest.answer_to`` + ``option``."""

    text: str
    options: list[QuestionOption]
    timeout_s: float = Field(gt=0.0)
    """Unanswered this long, the request ends."""


class ArrivalCheck(Model):
    """Whether the target was seen in front of the robot once the navigation succeeded."""

    verified: bool
    reply: str
    """For the user: "I'm at the mailbox.", or what the robot sees instead."""
    detection: Detection | None = None
    """The target as seen in the frame taken on arrival."""


class RequestEvent(Model):
    """One state change of a request; ``seq`` counts from 0 per request."""

    request_id: str
    robot: str
    seq: int = Field(ge=0)
    stage: RequestStage
    stamp: float = Field(default_factory=time.time)
    message: str
    reply: str | None = None
    detection: Detection | None = None
    goal: GoalEstimate | None = None
    progress: NavProgress | None = None
    result: NavResult | None = None
    error: ErrorInfo | None = None
    question: Question | None = None
    """Stage ``asking``: what the user is asked."""
    arrival: ArrivalCheck | None = None
    """The terminal event of a navigation that arrived: what the robot saw there."""


class RequestRecord(Model):
    """Everything known about one request."""

    request_id: str
    robot: str
    text: str
    created: float
    stage: RequestStage
    reply: str | None = None
    events: list[RequestEvent]
    goal_id: str | None = None
    """The robot's action goal id, once Nav2 accepted the request's goal."""


HISTORY_LIMIT_MAX = 100
"""Most records one history page holds."""


class HistoryQuery(Model):
    """Which page of a robot's request history to return (the query's payload; none: defaults)."""

    limit: int = Field(default=20, ge=1, le=HISTORY_LIMIT_MAX)
    before: float | None = Field(default=None, gt=0)
    """Only requests created before this time (the previous page's ``next_before``)."""


class RequestPage(Model):
    """A page of a robot's requests from the coordinator's journal, newest first."""

    records: list[RequestRecord]
    next_before: float | None = None
    """Pass as ``before`` for the next (older) page; None when this page is the last."""
