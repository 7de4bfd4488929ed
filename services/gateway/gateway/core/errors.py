"""API errors: an HTTP status and an ``ErrorInfo`` for every failure, in the one error shape."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from shared.messages import ErrorCode, ErrorInfo, ServiceError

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
