"""How the VLM client's calls reach the server: a ``Transport``, as httpx's client has one.

The client asks its transport only to POST one body to the chat URL and hand back the whole
response, or raise one of the ``HttpError`` kinds (a failed connect, a dropped connection, a
read timeout, an abandoned call) its retry rules tell apart. ``HttpPool`` is the transport it
builds by default; ``MockTransport`` answers with a function and opens no socket, for tests of
the client's own rules (retries, errors, deadlines) as httpx's ``MockTransport`` serves.
"""

from __future__ import annotations

import http.client
from collections.abc import Callable, Mapping
from http import HTTPStatus
from typing import Protocol

from vlm.adapters.abort import Abort
from vlm.adapters.http_pool import Aborted, HttpResponse


class Transport(Protocol):
    """POSTs the client's bodies to the VLM server; thread-safe."""

    def post(self, body: bytes, *, abort: Abort | None = None) -> HttpResponse:
        """POST ``body``; return the whole response, or raise an ``HttpError`` (``Aborted``
        when ``abort`` fires first)."""
        ...

    def close(self) -> None:
        """Let go of the connections; a call under way ends on its own."""
        ...


def response(
    status: int, body: bytes = b"", headers: Mapping[str, str] | None = None
) -> HttpResponse:
    """Build a complete response, its reason phrase the status's own."""
    message = http.client.HTTPMessage()
    for name, value in (headers or {}).items():
        message[name] = value
    try:
        reason = HTTPStatus(status).phrase
    except ValueError:
        reason = ""
    return HttpResponse(status, reason, message, body)


class MockTransport:
    """Answers each POST with ``handler(body)``, which may also raise an ``HttpError``.

    An abandoned call raises ``Aborted`` as the pool's does, before or after the handler.
    """

    def __init__(self, handler: Callable[[bytes], HttpResponse]) -> None:
        self._handler = handler
        self.closed = False

    def post(self, body: bytes, *, abort: Abort | None = None) -> HttpResponse:
        """Answer ``body`` with the handler's response."""
        if abort is not None and abort.reason is not None:
            raise Aborted(abort.reason)
        answer = self._handler(body)
        if abort is not None and abort.reason is not None:
            raise Aborted(abort.reason)
        return answer

    def close(self) -> None:
        """Remember that the client closed it."""
        self.closed = True
