"""The base of every message, its JSON wire form, and the error every reply may carry."""

from __future__ import annotations

from enum import StrEnum
from typing import TypeVar

from pydantic import BaseModel, ConfigDict


class Model(BaseModel):
    """Base of every langnav message: strict about unknown fields, immutable."""

    model_config = ConfigDict(extra="forbid", frozen=True)


M = TypeVar("M", bound=BaseModel)


def encode(message: BaseModel) -> bytes:
    """Serialize a message to its JSON wire form."""
    return message.model_dump_json().encode()


def decode(model: type[M], data: bytes | str) -> M:
    """Validate JSON wire bytes as ``model`` (raises ``pydantic.ValidationError``)."""
    return model.model_validate_json(data)


def encoding_of(model: type[BaseModel]) -> str:
    """Return the Zenoh encoding string for a message type."""
    return f"application/json;{model.__name__}"


class ErrorCode(StrEnum):
    """Why something failed; stable strings that clients may switch on."""

    INVALID_REQUEST = "invalid_request"
    UNKNOWN_ROBOT = "unknown_robot"
    UNKNOWN_REQUEST = "unknown_request"
    BUSY = "busy"
    NO_FRAME = "no_frame"
    TF_UNAVAILABLE = "tf_unavailable"
    VLM_UNAVAILABLE = "vlm_unavailable"
    """No vlm service answered, or it (or its VLM server) went away mid-answer."""
    VLM_TIMEOUT = "vlm_timeout"
    """The VLM took longer than the bound."""
    VLM_BAD_ANSWER = "vlm_bad_answer"
    TARGET_NOT_FOUND = "target_not_found"
    INVALID_DEPTH = "invalid_depth"
    GROUNDING_FAILED = "grounding_failed"
    NAVIGATION_UNAVAILABLE = "navigation_unavailable"
    NAVIGATION_REJECTED = "navigation_rejected"
    NAVIGATION_FAILED = "navigation_failed"
    TIMEOUT = "timeout"
    SERVICE_UNAVAILABLE = "service_unavailable"
    STOP_UNCONFIRMED = "stop_unconfirmed"
    """A stop was asked, but nothing could confirm it: the robot may still be moving."""
    INTERRUPTED = "interrupted"
    """A service restarted mid-request before the robot was given a goal."""
    INTERNAL = "internal"
    # HTTP-level failures the gateway reports in the same error shape.
    UNAUTHORIZED = "unauthorized"
    NOT_FOUND = "not_found"
    METHOD_NOT_ALLOWED = "method_not_allowed"
    PAYLOAD_TOO_LARGE = "payload_too_large"
    RATE_LIMITED = "rate_limited"


class ErrorInfo(Model):
    """A failure: a stable code and a sentence for people."""

    code: ErrorCode
    message: str


class ServiceError(Model):
    """The error reply of any langnav queryable (sent with ``reply_err``)."""

    error: ErrorInfo
