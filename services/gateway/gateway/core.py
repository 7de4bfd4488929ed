"""The gateway's pure logic: API errors, input validation, websocket frames, event ordering.

Nothing here touches HTTP or the bus; ``gateway.app`` and ``gateway.adapters`` translate between
the wire and these functions.
"""

from __future__ import annotations

import hashlib
import hmac
import html
import ipaddress
import json
import math
import re
from collections import OrderedDict
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Literal, get_args
from urllib.parse import urlsplit

from pydantic import BaseModel, ConfigDict, Field, StringConstraints

from shared.messages import (
    CancelReply,
    ErrorCode,
    ErrorInfo,
    Intent,
    RequestEvent,
    RequestId,
    RequestRecord,
    RequestStage,
    RobotStatus,
    ServiceError,
)

# Robot names (RobotConfig.name) and request ids (messages.RequestId) share this pattern.
ID_PATTERN: str = next(
    str(meta.pattern) for meta in get_args(RequestId)[1:] if isinstance(meta, StringConstraints)
)

# ---------------------------------------------------------------- errors

_STATUS_OF_CODE: Mapping[ErrorCode, int] = {
    ErrorCode.INVALID_REQUEST: 422,
    ErrorCode.UNAUTHORIZED: 401,
    ErrorCode.UNKNOWN_ROBOT: 404,
    ErrorCode.UNKNOWN_REQUEST: 404,
    ErrorCode.NOT_FOUND: 404,
    ErrorCode.METHOD_NOT_ALLOWED: 405,
    ErrorCode.BUSY: 409,
    ErrorCode.PAYLOAD_TOO_LARGE: 413,
    ErrorCode.SERVICE_UNAVAILABLE: 503,
    ErrorCode.VLM_UNAVAILABLE: 503,
    ErrorCode.NAVIGATION_UNAVAILABLE: 503,
    ErrorCode.TIMEOUT: 504,
    ErrorCode.VLM_TIMEOUT: 504,
    ErrorCode.RATE_LIMITED: 429,
}
# Any other code a coordinator reports is a failure behind the gateway.
_UPSTREAM_FAILURE = 502

_CODE_OF_STATUS: Mapping[int, ErrorCode] = {
    401: ErrorCode.UNAUTHORIZED,
    404: ErrorCode.NOT_FOUND,
    405: ErrorCode.METHOD_NOT_ALLOWED,
    413: ErrorCode.PAYLOAD_TOO_LARGE,
    429: ErrorCode.RATE_LIMITED,
    503: ErrorCode.SERVICE_UNAVAILABLE,
    504: ErrorCode.TIMEOUT,
}


def status_for(code: ErrorCode) -> int:
    """Return the HTTP status that reports an error code."""
    return _STATUS_OF_CODE.get(code, _UPSTREAM_FAILURE)


def code_for_status(status: int) -> ErrorCode:
    """Return the error code that describes a bare HTTP status."""
    if status in _CODE_OF_STATUS:
        return _CODE_OF_STATUS[status]
    return ErrorCode.INVALID_REQUEST if status < 500 else ErrorCode.INTERNAL


class ApiError(Exception):
    """A failure to report to the client: an HTTP status and an :class:`ErrorInfo`."""

    def __init__(
        self,
        code: ErrorCode,
        message: str,
        *,
        status: int | None = None,
        headers: Mapping[str, str] | None = None,
    ) -> None:
        super().__init__(message)
        # A message may quote client input: keep it encodable (no lone surrogates).
        message = message.encode("utf-8", "backslashreplace").decode("utf-8")
        self.info = ErrorInfo(code=code, message=message)
        self.headers = dict(headers or {})
        self.status = status if status is not None else status_for(code)

    @classmethod
    def from_info(cls, info: ErrorInfo) -> ApiError:
        """Wrap an error some service reported."""
        return cls(info.code, info.message)

    @property
    def body(self) -> ServiceError:
        """The response body, the one error shape of the API."""
        return ServiceError(error=self.info)


def quoted(value: object, limit: int = 64) -> str:
    """Quote a client-supplied value for a message: escaped, and cut to ``limit`` characters."""
    text = repr(value)
    return text if len(text) <= limit else f"{text[: limit - 1]}…"


def describe_validation_errors(errors: Sequence[Mapping[str, Any]]) -> str:
    """Summarize pydantic/FastAPI validation errors as one sentence."""
    parts = []
    for error in errors:
        where = ".".join(str(p) for p in error.get("loc", ()) if p not in ("path", "query", "body"))
        message = str(error.get("msg", "invalid value"))
        parts.append(f"{where}: {message}" if where else message)
    return "; ".join(parts) or "invalid request"


# ---------------------------------------------------------------- request bodies

_EXAMPLE = '{"text": "Reach the mailbox"}'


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
    return ApiError(ErrorCode.INVALID_REQUEST, f"{reason}; send JSON like {_EXAMPLE}", status=400)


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
            ErrorCode.INVALID_REQUEST, f"the body is empty; send JSON like {_EXAMPLE}", status=400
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
        raise ApiError(ErrorCode.INVALID_REQUEST, f"expected a JSON object like {_EXAMPLE}")
    unknown = sorted(str(k) for k in data if k not in allowed)
    if unknown:
        raise ApiError(
            ErrorCode.INVALID_REQUEST,
            f"unknown field(s) {', '.join(quoted(k) for k in unknown[:5])}; "
            f"allowed: {', '.join(sorted(allowed))}",
        )
    if "text" not in data:
        raise ApiError(ErrorCode.INVALID_REQUEST, f"the field 'text' is missing; send {_EXAMPLE}")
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


HEALTH_SERVICES: tuple[str, ...] = ("coordinator", "vlm", "grounding", "navigator")
"""The services a request needs, each followed by its liveliness tokens."""


class ServiceHealth(BaseModel):
    """One service as its liveliness tokens show it."""

    alive: bool
    instances: int = Field(ge=0, description="Live liveliness tokens of the service.")


class RobotHealth(BaseModel):
    """One robot as its coordinator reports it."""

    frames_ok: bool = Field(description="The coordinator holds a recent RGB-D frame.")
    active_request: str | None = None


class Health(BaseModel):
    """The system as the gateway sees it: ``ok`` only when a request could be served now."""

    status: Literal["ok", "degraded"]
    coordinators: int = Field(ge=0, description="Live coordinator liveliness tokens.")
    services: dict[str, ServiceHealth]
    robots: dict[str, RobotHealth]
    problems: list[str] = Field(description="What keeps the status from ok, one per line.")


def assess_health(tokens: Sequence[str], statuses: Sequence[RobotStatus]) -> Health:
    """Judge the system from live liveliness token keys and the robots' statuses."""
    counts = dict.fromkeys(HEALTH_SERVICES, 0)
    for key in set(tokens):
        service = key.split("/")[-2] if key.count("/") >= 2 else ""
        if service in counts:
            counts[service] += 1
    services = {name: ServiceHealth(alive=n > 0, instances=n) for name, n in counts.items()}
    robots = {
        s.robot: RobotHealth(frames_ok=s.frames_ok, active_request=s.active_request)
        for s in sorted(statuses, key=lambda s: s.robot)
    }
    problems = [f"no {name} service is alive" for name, n in counts.items() if not n]
    if counts["coordinator"] and not robots:
        problems.append("no robot status answered")
    problems += [f"{n} has no camera frames yet" for n, r in robots.items() if not r.frames_ok]
    return Health(
        status="degraded" if problems else "ok",
        coordinators=counts["coordinator"],
        services=services,
        robots=robots,
        problems=problems,
    )


# ---------------------------------------------------------------- access control


def is_loopback(host: str) -> bool:
    """Whether binding ``host`` keeps the gateway on this machine."""
    if host.lower() == "localhost":
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False  # a host name, or "" (every interface)


def _digest(key: str) -> bytes:
    # Equal-length digests: comparing them tells nothing about a key's length.
    return hashlib.sha256(key.encode("utf-8", "surrogatepass")).digest()


class KeyRing:
    """The API keys by client name, checked in constant time."""

    def __init__(self, keys: Mapping[str, str]) -> None:
        self._digests = {name: _digest(key) for name, key in keys.items()}

    @property
    def open(self) -> bool:
        """Whether no key is configured (every client is let in)."""
        return not self._digests

    def identify(self, presented: str | None) -> str | None:
        """Return the name of the client whose key is ``presented``, or None.

        Every key is compared, whichever matches, so the time taken does not tell which
        (or whether any) key begins like the one presented.
        """
        if presented is None:
            return None
        digest = _digest(presented)
        found = None
        for name, expected in self._digests.items():
            if hmac.compare_digest(digest, expected):
                found = name
        return found


def bearer_token(authorization: str | None) -> str | None:
    """Return the token of an ``Authorization: Bearer <token>`` header, if it is one."""
    if authorization is None:
        return None
    scheme, _, token = authorization.strip().partition(" ")
    return token.strip() or None if scheme.lower() == "bearer" else None


def origin_allowed(origin: str | None, host: str | None, allowed: Sequence[str]) -> bool:
    """Whether a browser page of ``origin`` may talk to the gateway reached as ``host``.

    No ``Origin`` header: not a browser (browsers always send it on websockets). Otherwise the
    page must come from the gateway itself (same host and port) or be listed in ``allowed``.
    """
    if origin is None:
        return True
    origin = origin.strip().rstrip("/").lower()
    if origin in (a.strip().rstrip("/").lower() for a in allowed):
        return True
    try:
        parts = urlsplit(origin)
    except ValueError:
        return False
    return (
        parts.scheme in ("http", "https")
        and host is not None
        and parts.netloc == host.strip().lower()
        and not parts.path
    )


def is_json_media_type(content_type: str | None) -> bool:
    """Whether a ``Content-Type`` header says ``application/json`` (parameters aside)."""
    if content_type is None:
        return False
    return content_type.split(";", 1)[0].strip().lower() == "application/json"


class RateLimiter:
    """A token bucket per client: ``rate`` submissions a second, bursts of ``burst``.

    Pure: the caller passes the clock. At most ``max_clients`` buckets are kept; the least
    recently seen client is forgotten first (it starts again with a full bucket).
    """

    def __init__(self, rate: float, burst: int, *, max_clients: int = 10_000) -> None:
        self.rate = rate
        self.burst = burst
        self._max_clients = max_clients
        self._buckets: OrderedDict[str, tuple[float, float]] = OrderedDict()

    def take(self, client: str, now: float) -> float:
        """Take one submission for ``client``: 0 when allowed, else seconds until it would be."""
        tokens, stamp = self._buckets.pop(client, (float(self.burst), now))
        tokens = min(float(self.burst), tokens + max(0.0, now - stamp) * self.rate)
        wait = 0.0
        if tokens >= 1.0:
            tokens -= 1.0
        else:
            wait = (1.0 - tokens) / self.rate
        self._buckets[client] = (tokens, now)
        while len(self._buckets) > self._max_clients:
            self._buckets.popitem(last=False)
        return wait

    def refusal(self, wait: float) -> ApiError:
        """The 429 for a client that has to wait ``wait`` seconds."""
        return ApiError(
            ErrorCode.RATE_LIMITED,
            f"too many submissions: at most {self.rate:g} a second (bursts of {self.burst}); "
            f"retry in {wait:.1f} s",
            headers={"Retry-After": str(max(1, math.ceil(wait)))},
        )


# ---------------------------------------------------------------- chat page

EXAMPLES_MARKER = "<!-- examples -->"
"""Where the chat page's welcome sentence takes its example requests."""


def welcome_page(page: str, examples: Sequence[str]) -> str:
    """Return the chat page with ``examples`` suggested in its welcome sentence (escaped)."""
    quoted_examples = [f"<q>{html.escape(e)}</q>" for e in examples]
    if not quoted_examples:
        return page
    listed = ", ".join(quoted_examples[:-1])
    listed = f"{listed} or {quoted_examples[-1]}" if listed else quoted_examples[-1]
    return page.replace(EXAMPLES_MARKER, f", for example {listed}", 1)


# ---------------------------------------------------------------- websocket frames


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
        raise ApiError(ErrorCode.INVALID_REQUEST, f"expected a JSON object like {_EXAMPLE}")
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
