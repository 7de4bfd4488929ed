"""Request bodies: JSON read defensively (depth, Unicode), submissions and cancels checked."""

from __future__ import annotations

import json
import re
from typing import Literal, get_args

from pydantic import BaseModel, ConfigDict, Field, StringConstraints

from gateway.core.errors import ApiError, quoted
from shared.messages import ErrorCode, Intent, RequestId, RequestStage

# Robot names (RobotConfig.name) and request ids (messages.RequestId) share this pattern.
ID_PATTERN: str = next(
    str(meta.pattern) for meta in get_args(RequestId)[1:] if isinstance(meta, StringConstraints)
)

EXAMPLE_BODY = '{"text": "Reach the mailbox"}'


MAX_JSON_DEPTH = 32
"""Deepest nesting of arrays and objects accepted in a body or frame (ours have depth 1)."""

_JSON_STRING = re.compile(r'"(?:[^"\\]|\\.)*"', re.DOTALL)
_JSON_BRACKET = re.compile(r"[\[\]{}]")


def json_depth(text: str) -> int:
    """Return how deeply arrays and objects nest in ``text`` (brackets inside strings aside)."""
    depth = deepest = 0
    for match in _JSON_BRACKET.finditer(_JSON_STRING.sub('""', text)):
        if match.group() in "[{":
            depth += 1
            deepest = max(deepest, depth)
        else:
            depth -= 1
    return deepest


def _invalid_json(reason: str) -> ApiError:
    return ApiError(
        ErrorCode.INVALID_REQUEST, f"{reason}; send JSON like {EXAMPLE_BODY}", status=400
    )


def parse_json(raw: bytes | str) -> object:
    """Parse a body or frame as UTF-8 JSON (400 ``invalid_request`` when it is not).

    Nesting deeper than :data:`MAX_JSON_DEPTH`, numbers too long to convert and strings that
    are not Unicode text (a lone surrogate such as ``\\ud800``) are refused here, before
    anything else sees them.
    """
    try:
        text = raw.decode("utf-8") if isinstance(raw, bytes) else raw
    except UnicodeDecodeError as exc:
        raise _invalid_json(f"the body is not UTF-8 ({exc.reason} at byte {exc.start})") from None
    if not text.strip():
        raise ApiError(
            ErrorCode.INVALID_REQUEST,
            f"the body is empty; send JSON like {EXAMPLE_BODY}",
            status=400,
        )
    if json_depth(text) > MAX_JSON_DEPTH:
        raise _invalid_json(f"the JSON nests deeper than {MAX_JSON_DEPTH} levels")
    try:
        data = json.loads(text)
    except ValueError as exc:  # JSONDecodeError, or an integer beyond Python's digit limit
        raise _invalid_json(f"the body is not valid JSON ({exc})") from None
    except RecursionError:  # only if the depth check above missed a way to nest
        raise _invalid_json("the JSON nests too deeply") from None
    try:
        json.dumps(data, ensure_ascii=False).encode("utf-8")
    except UnicodeEncodeError as exc:
        bad = exc.object[exc.start : exc.end]
        raise _invalid_json(
            f"the JSON holds {quoted(bad)}, a lone surrogate that is not Unicode text"
        ) from None
    return data


def request_navigate(data: object) -> bool:
    """Return a submission's optional ``navigate`` flag (default true), or raise 422."""
    value = data.get("navigate", True) if isinstance(data, dict) else True
    if not isinstance(value, bool):
        raise ApiError(ErrorCode.INVALID_REQUEST, "the field 'navigate' must be true or false")
    return value


def request_answer(data: object) -> tuple[str, int] | None:
    """Return a submission's ``answer_to`` request id and ``option`` (a button's answer to a
    request's question), None when it has neither, or raise 422."""
    if not isinstance(data, dict) or ("answer_to" not in data and "option" not in data):
        return None
    answer_to, option = data.get("answer_to"), data.get("option")
    if not isinstance(answer_to, str) or not re.fullmatch(ID_PATTERN, answer_to):
        raise ApiError(
            ErrorCode.INVALID_REQUEST, f"'answer_to' must be a request id matching {ID_PATTERN}"
        )
    if isinstance(option, bool) or not isinstance(option, int) or not 0 <= option < 2**31:
        raise ApiError(
            ErrorCode.INVALID_REQUEST, "'option' must be the index of one of the question's options"
        )
    return answer_to, option


SUBMIT_FIELDS = frozenset({"text", "navigate", "answer_to", "option"})
"""The fields of a submission (REST body; the websocket adds ``type`` and ``ref``)."""


def request_text(data: object, max_length: int, *, allowed: frozenset[str] = SUBMIT_FIELDS) -> str:
    """Return the stripped ``text`` of a submission object, or raise 422 ``invalid_request``."""
    if not isinstance(data, dict):
        raise ApiError(ErrorCode.INVALID_REQUEST, f"expected a JSON object like {EXAMPLE_BODY}")
    unknown = sorted(str(k) for k in data if k not in allowed)
    if unknown:
        raise ApiError(
            ErrorCode.INVALID_REQUEST,
            f"unknown field(s) {', '.join(quoted(k) for k in unknown[:5])}; "
            f"allowed: {', '.join(sorted(allowed))}",
        )
    if "text" not in data:
        raise ApiError(
            ErrorCode.INVALID_REQUEST, f"the field 'text' is missing; send {EXAMPLE_BODY}"
        )
    text = data["text"]
    if not isinstance(text, str):
        raise ApiError(ErrorCode.INVALID_REQUEST, "the field 'text' must be a string")
    text = text.strip()
    if not text:
        raise ApiError(ErrorCode.INVALID_REQUEST, "the field 'text' must not be empty")
    if len(text) > max_length:
        raise ApiError(
            ErrorCode.INVALID_REQUEST,
            f"the field 'text' has {len(text)} characters; at most {max_length} are allowed",
        )
    return text


def check_cancel_body(raw: bytes) -> None:
    """A cancel takes no fields: its body is empty or ``{}`` (400/422 otherwise)."""
    if not raw.strip():
        return
    data = parse_json(raw)
    if data != {}:
        raise ApiError(
            ErrorCode.INVALID_REQUEST, "a cancel takes no fields: send an empty body or {}"
        )


class SubmissionBody(BaseModel):
    """What a client posts to submit a request (documents the raw-JSON body in OpenAPI)."""

    model_config = ConfigDict(extra="forbid")

    text: str = Field(
        min_length=1,
        description="The request in plain language; surrounding whitespace is stripped.",
        examples=["Reach the mailbox"],
    )
    navigate: bool = Field(
        default=True,
        description="false: only estimate the goal (reported in the last event); do not move.",
    )


class SubmissionAccepted(BaseModel):
    """The answer to an accepted submission: where to follow and cancel the request.

    A message that starts no request ("stop", "where are you?", an answer) has ``intent`` other
    than ``navigate`` / ``go_back`` and its answer in ``reply``; ``request_id`` then names the
    request it acted on (empty: none), and ``events`` / ``cancel`` point at that one.
    """

    request_id: str
    robot: str
    stage: Literal[RequestStage.ACCEPTED] = RequestStage.ACCEPTED
    events: str | None = Field(
        description="URL of the request record (stage and every event so far)."
    )
    cancel: str | None = Field(description="URL to POST to cancel the request.")
    websocket: str = Field(description="Chat websocket of the robot (streams events).")
    intent: Intent = Field(default=Intent.NAVIGATE, description="What the message was read as.")
    reply: str | None = Field(
        default=None, description="The answer, for a message that starts no request."
    )
