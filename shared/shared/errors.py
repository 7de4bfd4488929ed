"""Failures in words: pydantic's complaint about a message, another service's error reply.

The error contract itself (``ErrorCode``, ``ErrorInfo``, ``ServiceError``) is in
:mod:`shared.messages`; these are the two ways every service reads and quotes failures.
"""

from __future__ import annotations

from pydantic import ValidationError

from shared.messages import ErrorCode, ErrorInfo, ServiceError, decode

QUOTE_CHARS = 200
"""How much of a reply that is not a ``ServiceError`` an error message quotes."""


def first_error(exc: ValidationError, whole: str = "message") -> str:
    """Say pydantic's first complaint as ``loc: msg`` (``whole`` when it is about the whole)."""
    first = exc.errors()[0]
    where = ".".join(str(part) for part in first["loc"]) or whole
    return f"{where}: {first['msg']}"


def error_of(payload: bytes, service: str) -> ErrorInfo:
    """Read an error reply: its ``ServiceError``, else ``internal`` quoting what came."""
    try:
        return decode(ServiceError, payload).error
    except ValidationError:
        text = payload.decode(errors="replace")[:QUOTE_CHARS]
        return ErrorInfo(code=ErrorCode.INTERNAL, message=f"{service} failed: {text}")
