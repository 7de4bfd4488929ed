"""Failures in words: pydantic's complaint about a message, another service's error reply.

The error contract itself (``ErrorCode``, ``ErrorInfo``, ``ServiceError``) is in
:mod:`shared.messages`; these are the ways every service reads and quotes failures.
"""

from __future__ import annotations

from pydantic import ValidationError
from pydantic_core import ErrorDetails

from shared.messages import ErrorCode, ErrorInfo, ServiceError, decode

QUOTE_CHARS = 200
"""How much of a reply that is not a ``ServiceError`` an error message quotes."""


def first_error(exc: ValidationError, whole: str = "message") -> str:
    """Say pydantic's first complaint as ``loc: msg`` (``whole`` when it is about the whole)."""
    return _said(exc.errors(include_url=False, include_input=False)[0], whole)


def all_errors(exc: ValidationError, whole: str = "message", limit: int | None = None) -> str:
    """Say each of pydantic's complaints as ``loc: msg``, joined by "; " (past ``limit``, how
    many more)."""
    errors = exc.errors(include_url=False, include_input=False)
    said = "; ".join(_said(error, whole) for error in errors[:limit])
    if limit is not None and len(errors) > limit:
        said += f"; and {len(errors) - limit} more"
    return said


def _said(error: ErrorDetails, whole: str) -> str:
    where = ".".join(str(part) for part in error["loc"]) or whole
    return f"{where}: {error['msg']}"


def error_of(payload: bytes, service: str) -> ErrorInfo:
    """Read an error reply: its ``ServiceError``, else ``internal`` quoting what came."""
    try:
        return decode(ServiceError, payload).error
    except ValidationError:
        text = payload.decode(errors="replace")[:QUOTE_CHARS]
        return ErrorInfo(code=ErrorCode.INTERNAL, message=f"{service} failed: {text}")
