"""The HTTP layers around every route: the access log (nothing secret), the body limit, CORS."""

from __future__ import annotations

import logging
import time

from fastapi import FastAPI
from fastapi.middleware.cors import CORSMiddleware
from starlette.datastructures import Headers
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from gateway.config import GatewaySettings
from gateway.core.errors import ApiError
from gateway.handlers import error_response, safe_path
from shared.messages import ErrorCode

access_log = logging.getLogger("gateway.access")


class AccessLogMiddleware:
    """Log each HTTP request and websocket: client, method, path, status — nothing secret.

    Query strings are left out (a client may have put a key there) and no header is logged.
    Takes the place of uvicorn's access log, which prints both.
    """

    def __init__(self, app: ASGIApp) -> None:
        self.app = app

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] not in ("http", "websocket"):
            await self.app(scope, receive, send)
            return
        started = time.monotonic()
        outcome = {"status": 0}

        async def logged_send(message: Message) -> None:
            kind = message["type"]
            if kind == "http.response.start":
                outcome["status"] = int(message["status"])
            elif kind == "websocket.accept":
                outcome["status"] = 101
            elif kind == "websocket.close" and outcome["status"] in (0, 101):
                outcome["status"] = int(message.get("code", 1000))
            await send(message)

        try:
            await self.app(scope, receive, logged_send)
        finally:
            client = scope.get("client")
            method = scope.get("method", "WS")
            query = "?…" if scope.get("query_string") else ""
            access_log.info(
                "%s %s %s%s %d %.0f ms",
                client[0] if client else "-",
                method,
                safe_path(scope),
                query,
                outcome["status"],
                (time.monotonic() - started) * 1000,
            )


class BodyLimitMiddleware:
    """Refuse request bodies larger than ``max_bytes`` with 413 ``payload_too_large``."""

    def __init__(self, app: ASGIApp, max_bytes: int) -> None:
        self.app = app
        self.max_bytes = max_bytes

    def _too_large(self) -> ApiError:
        return ApiError(
            ErrorCode.PAYLOAD_TOO_LARGE, f"request bodies may have at most {self.max_bytes} bytes"
        )

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        declared = Headers(scope=scope).get("content-length")
        if declared is not None and declared.isdigit() and int(declared) > self.max_bytes:
            await error_response(self._too_large())(scope, receive, send)
            return
        received = 0

        async def limited_receive() -> Message:
            nonlocal received
            message = await receive()
            if message["type"] == "http.request":
                received += len(message.get("body", b""))
                if received > self.max_bytes:
                    # Raised inside the route's body read, so the ApiError handler answers.
                    raise self._too_large()
            return message

        await self.app(scope, limited_receive, send)


def add_middleware(app: FastAPI, settings: GatewaySettings) -> None:
    """Wrap ``app`` in the body limit, CORS (for ``allowed_origins`` only) and the access log."""
    app.add_middleware(BodyLimitMiddleware, max_bytes=settings.max_body_bytes)
    if settings.allowed_origins:
        app.add_middleware(
            CORSMiddleware,
            allow_origins=settings.allowed_origins,
            allow_methods=["GET", "POST"],
            allow_headers=["Authorization", "Content-Type"],
        )
    app.add_middleware(AccessLogMiddleware)
