"""Every failure in the one error body: ``ApiError``, FastAPI's validation, Starlette's 404/405,
and anything unexpected (logged, answered 500)."""

from __future__ import annotations

import logging

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from starlette.exceptions import HTTPException as StarletteHTTPException
from starlette.routing import Match
from starlette.types import Scope

from gateway.core.errors import ApiError, code_for_status, describe_validation_errors
from shared.messages import ErrorCode

log = logging.getLogger(__name__)


def safe_path(scope: Scope, limit: int = 120) -> str:
    """The request's path as sent (percent-escapes kept: no control characters), cut short."""
    raw = scope.get("raw_path")
    path = raw.decode("ascii", "backslashreplace") if raw else str(scope.get("path", ""))
    return path if len(path) <= limit else f"{path[:limit]}…"


def error_response(error: ApiError, headers: dict[str, str] | None = None) -> JSONResponse:
    """Answer ``error`` in the one error body, with its headers and ``headers``."""
    return JSONResponse(
        error.body.model_dump(mode="json"),
        error.status,
        headers={**error.headers, **(headers or {})},
    )


async def on_api_error(request: Request, exc: ApiError) -> JSONResponse:
    """An ``ApiError`` as the one error body (5xx logged, 401 with its challenge)."""
    if exc.status >= 500:
        log.warning(
            "%s %s -> %d %s: %s",
            request.method,
            safe_path(request.scope),
            exc.status,
            exc.info.code.value,
            exc.info.message,
        )
    headers = {"WWW-Authenticate": "Bearer"} if exc.status == 401 else None
    return error_response(exc, headers)


async def on_validation_error(request: Request, exc: RequestValidationError) -> JSONResponse:
    """FastAPI's validation failure as ``invalid_request`` with the first problems in words."""
    message = describe_validation_errors(exc.errors())
    return error_response(ApiError(ErrorCode.INVALID_REQUEST, message))


async def on_http_error(request: Request, exc: StarletteHTTPException) -> JSONResponse:
    """Starlette's own 404/405/... in the one error body, naming the path."""
    message = str(exc.detail)
    if exc.status_code == 404:
        message = f"no such resource: {safe_path(request.scope)}"
    headers = dict(exc.headers) if exc.headers else {}
    if exc.status_code == 405:
        message = f"{request.method} is not allowed on {safe_path(request.scope)}"
        # Starlette names the methods of the first route on the path only (GET and POST of
        # `/requests` are two routes).
        allowed = _methods_on(request)
        if allowed:
            headers["Allow"] = ", ".join(allowed)
    error = ApiError(code_for_status(exc.status_code), message, status=exc.status_code)
    return error_response(error, headers or None)


def _methods_on(request: Request) -> list[str]:
    """Every method some route serves at the request's path."""
    return [
        method
        for method in ("GET", "HEAD", "POST", "PUT", "PATCH", "DELETE")
        if any(
            route.matches({**request.scope, "type": "http", "method": method})[0] is Match.FULL
            for route in request.app.router.routes
        )
    ]


async def on_crash(request: Request, exc: Exception) -> JSONResponse:
    """Anything unexpected: logged with its trace, answered 500 without details."""
    log.error("%s %s failed", request.method, safe_path(request.scope), exc_info=exc)
    return error_response(
        ApiError(ErrorCode.INTERNAL, "the gateway failed; see its log", status=500)
    )


def add_error_handlers(app: FastAPI) -> None:
    """Answer every failure of ``app`` in the one error body."""
    # The decorator form: it takes handlers typed with their own exception class.
    app.exception_handler(ApiError)(on_api_error)
    app.exception_handler(RequestValidationError)(on_validation_error)
    app.exception_handler(StarletteHTTPException)(on_http_error)
    app.exception_handler(Exception)(on_crash)
