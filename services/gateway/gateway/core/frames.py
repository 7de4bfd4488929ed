"""The chat websocket's frames: client frames validated, server frames, events put in order."""

from __future__ import annotations

import re
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Literal

from pydantic import BaseModel

from gateway.core.errors import ApiError, quoted
from gateway.core.inputs import (
    EXAMPLE_BODY,
    ID_PATTERN,
    SUBMIT_FIELDS,
    parse_json,
    request_answer,
    request_navigate,
    request_text,
)
from shared.messages import (
    CancelReply,
    ErrorCode,
    ErrorInfo,
    Intent,
    RequestEvent,
    RequestRecord,
    RequestStage,
)


@dataclass(frozen=True)
class SubmitFrame:
    """A client's submission on the chat socket."""

    text: str
    ref: str | None = None
    navigate: bool = True
    answer: tuple[str, int] | None = None
    """A button's answer: the asking request's id and the option's index."""


@dataclass(frozen=True)
class CancelFrame:
    """A client's cancel of one of its requests."""

    request_id: str
    ref: str | None = None


@dataclass(frozen=True)
class ResumeFrame:
    """A client's ask to follow a request again after the last event it received."""

    request_id: str
    seq: int = -1
    """The last ``seq`` the client has; -1: it has none."""
    ref: str | None = None


@dataclass(frozen=True)
class FollowFrame:
    """A client's ask to receive every request of the socket's robot, whoever made it."""

    ref: str | None = None


@dataclass(frozen=True)
class AuthFrame:
    """A client's API key, sent as the first frame (browsers cannot set headers)."""

    api_key: str


ClientFrame = SubmitFrame | CancelFrame | ResumeFrame | FollowFrame | AuthFrame

_REF_MAX = 64
_FIELDS = {
    "submit": frozenset({"type", "ref"}) | SUBMIT_FIELDS,
    "cancel": frozenset({"type", "request_id", "ref"}),
    "resume": frozenset({"type", "request_id", "seq", "ref"}),
    "follow": frozenset({"type", "ref"}),
    "auth": frozenset({"type", "api_key"}),
}


def _frame_request_id(data: Mapping[str, object], kind: str) -> str:
    request_id = data.get("request_id")
    if not isinstance(request_id, str) or not re.fullmatch(ID_PATTERN, request_id):
        raise ApiError(
            ErrorCode.INVALID_REQUEST, f"a {kind} needs a 'request_id' matching {ID_PATTERN}"
        )
    return request_id


def parse_client_frame(raw: str, max_text_length: int) -> ClientFrame:
    """Validate one client frame: submit (``{"text"}``), cancel, resume, follow or auth."""
    data = parse_json(raw)
    if not isinstance(data, dict):
        raise ApiError(ErrorCode.INVALID_REQUEST, f"expected a JSON object like {EXAMPLE_BODY}")
    kind = data.get("type", "submit")
    if not isinstance(kind, str) or kind not in _FIELDS:
        raise ApiError(
            ErrorCode.INVALID_REQUEST,
            f"unknown frame type {quoted(kind)}; expected one of {', '.join(_FIELDS)}",
        )
    ref = data.get("ref")
    if ref is not None and not (isinstance(ref, str) and len(ref) <= _REF_MAX):
        raise ApiError(
            ErrorCode.INVALID_REQUEST, f"'ref' must be a string of at most {_REF_MAX} characters"
        )
    if kind == "submit":
        return SubmitFrame(
            text=request_text(data, max_text_length, allowed=_FIELDS["submit"]),
            ref=ref,
            navigate=request_navigate(data),
            answer=request_answer(data),
        )
    unknown = sorted(str(k) for k in data if k not in _FIELDS[kind])
    if unknown:
        raise ApiError(
            ErrorCode.INVALID_REQUEST,
            f"unknown field(s) in {kind}: {', '.join(quoted(k) for k in unknown[:5])}",
        )
    if kind == "cancel":
        return CancelFrame(request_id=_frame_request_id(data, kind), ref=ref)
    if kind == "resume":
        seq = data.get("seq", -1)
        if isinstance(seq, bool) or not isinstance(seq, int) or not -1 <= seq < 2**31:
            raise ApiError(
                ErrorCode.INVALID_REQUEST,
                "'seq' must be the last event seq received (an integer, -1 for none)",
            )
        return ResumeFrame(request_id=_frame_request_id(data, kind), seq=seq, ref=ref)
    if kind == "follow":
        return FollowFrame(ref=ref)
    api_key = data.get("api_key")
    if not isinstance(api_key, str) or not api_key:
        raise ApiError(ErrorCode.INVALID_REQUEST, "an auth frame needs the 'api_key' string")
    return AuthFrame(api_key=api_key)


class AcceptedFrame(BaseModel):
    """Server frame: a submission was accepted; its events follow."""

    type: Literal["accepted"] = "accepted"
    request_id: str
    robot: str
    text: str
    ref: str | None = None


STARTS_REQUEST = frozenset({Intent.NAVIGATE, Intent.GO_BACK})
"""The intents whose submission opens a request of its own, followed by its events."""


class ReplyFrame(BaseModel):
    """Server frame: the answer to a message that starts no request (stop, where, an answer
    to a question); ``request_id``: the request it acted on, if any."""

    type: Literal["reply"] = "reply"
    intent: Intent
    text: str
    request_id: str | None = None
    ref: str | None = None


class EventFrame(BaseModel):
    """Server frame: one event of a request, in ``seq`` order."""

    type: Literal["event"] = "event"
    event: RequestEvent


class CancelReplyFrame(BaseModel):
    """Server frame: the coordinator's answer to a cancel frame."""

    type: Literal["cancel_reply"] = "cancel_reply"
    reply: CancelReply
    ref: str | None = None


class ResumedFrame(BaseModel):
    """Server frame: a resumed request is followed again; events after ``seq`` follow."""

    type: Literal["resumed"] = "resumed"
    request_id: str
    robot: str
    stage: RequestStage
    seq: int
    ref: str | None = None


class FollowingFrame(BaseModel):
    """Server frame: every request of ``robot`` is sent from now on (a ``followed`` frame each)."""

    type: Literal["following"] = "following"
    robot: str
    ref: str | None = None


class FollowedFrame(BaseModel):
    """Server frame: a request this socket did not make; its events after the record's follow."""

    type: Literal["followed"] = "followed"
    record: RequestRecord


class AuthenticatedFrame(BaseModel):
    """Server frame: the auth frame's key was accepted."""

    type: Literal["authenticated"] = "authenticated"
    client: str


class ErrorFrame(BaseModel):
    """Server frame: a bad frame, a refused submission or cancel, or a request lost track of."""

    type: Literal["error"] = "error"
    error: ErrorInfo
    request_id: str | None = None
    ref: str | None = None


# ---------------------------------------------------------------- event ordering


class EventSequencer:
    """Reorder one request's events by ``seq``, drop duplicates, and stop at the terminal one.

    ``after``: the last seq already delivered elsewhere (a resumed client's), -1 for none.
    """

    def __init__(self, request_id: str, *, after: int = -1) -> None:
        self.request_id = request_id
        self._next_seq = after + 1
        self._pending: dict[int, RequestEvent] = {}
        self.finished = False

    def push(self, event: RequestEvent) -> list[RequestEvent]:
        """Take one event; return the events now releasable, in order."""
        if (
            self.finished
            or event.request_id != self.request_id
            or event.seq < self._next_seq
            or event.seq in self._pending
        ):
            return []
        self._pending[event.seq] = event
        ready: list[RequestEvent] = []
        while self._next_seq in self._pending:
            current = self._pending.pop(self._next_seq)
            self._next_seq += 1
            ready.append(current)
            if current.stage.terminal:
                self.finished = True
                self._pending.clear()
                break
        return ready

    @property
    def last_seq(self) -> int:
        """The seq of the last event released (-1 before the first)."""
        return self._next_seq - 1
