"""A stand-in for the VLM server (vLLM, llama.cpp, Ollama, a cloud API) in tests and benchmarks.

:class:`FakeVlmServer` is a real HTTP server on 127.0.0.1 that speaks the protocols the vlm
proxy talks: OpenAI's chat completions (``POST …/chat/completions``, ``GET /v1/models``) and
Ollama's chat (``POST /api/chat``, ``GET /api/tags``). It records every request and answers
each from a function of it, :meth:`FakeVlmServer.canned` unless told otherwise: scripted
replies first, then ``content`` in the route's own response shape (or ``raw_body`` as it is).
A benchmark gives its own function instead (forward to the simulated VLM server, record one
answer and replay it, work a GPU's time unless the client leaves).
"""

from __future__ import annotations

import json
import select
import socket
import threading
import time
import urllib.error
import urllib.request
from collections.abc import Callable
from dataclasses import dataclass, field
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from typing import Any

MODEL = "qwen2.5-vl-7b-instruct"
NOTHING_FOUND = '{"target": null, "found": false, "reply": "Nothing.", "objects": []}'
HOLD_LIMIT_S = 10.0
"""The longest a held request waits for ``release`` (a test that forgets it still ends)."""


@dataclass(frozen=True)
class Call:
    """One request as it arrived."""

    method: str
    path: str
    headers: dict[str, str]
    body: bytes
    connection: socket.socket

    @property
    def ollama(self) -> bool:
        """Whether the request is on Ollama's API (``/api/…``) rather than OpenAI's."""
        return self.path.startswith("/api/")

    def json(self) -> Any:
        """The body, parsed."""
        return json.loads(self.body)

    def client_gone(self, timeout: float) -> bool:
        """Wait up to ``timeout`` s; return True as soon as the client closes the connection
        (as vLLM notices a client that gave up, and stops working on its request)."""
        deadline = time.monotonic() + timeout
        while (left := deadline - time.monotonic()) > 0:
            readable, _, _ = select.select([self.connection], [], [], left)
            if readable:
                try:
                    return self.connection.recv(1, socket.MSG_PEEK) == b""
                except OSError:  # reset by the client
                    return True
        return False


@dataclass(frozen=True)
class Reply:
    """One response: status, raw body and extra headers; status 0 closes the connection
    without answering (a server that crashed mid-request)."""

    status: int
    body: bytes
    headers: dict[str, str] = field(default_factory=dict)


Answer = Callable[[Call], Reply]


def openai_completion(
    content: str, model: str = MODEL, finish_reason: str = "stop"
) -> dict[str, Any]:
    """Return an OpenAI ``chat.completion`` response carrying ``content``."""
    return {
        "id": "chatcmpl-fake",
        "object": "chat.completion",
        "created": 1700000000,
        "model": model,
        "choices": [
            {
                "index": 0,
                "message": {"role": "assistant", "content": content},
                "finish_reason": finish_reason,
            }
        ],
        "usage": {"prompt_tokens": 100, "completion_tokens": 20, "total_tokens": 120},
    }


def ollama_chat(content: str, model: str = MODEL) -> dict[str, Any]:
    """Return an Ollama ``/api/chat`` response (not streamed) carrying ``content``."""
    return {
        "model": model,
        "created_at": "2025-05-01T10:00:00Z",
        "message": {"role": "assistant", "content": content},
        "done": True,
        "done_reason": "stop",
    }


def error_reply(status: int, message: str) -> Reply:
    """Return an error in OpenAI's shape (which Ollama's ``{"error": …}`` readers accept)."""
    body = {"error": {"message": message, "type": "server_error", "code": None}}
    return Reply(status, json.dumps(body).encode())


def forward(upstream: str, call: Call, timeout: float = 60.0) -> Reply:
    """Pass ``call`` on to the server at ``upstream`` (an API root such as ``…/v1``)."""
    request = urllib.request.Request(  # noqa: S310 - loopback only
        upstream + call.path.removeprefix("/v1"),
        data=call.body if call.method == "POST" else None,
        headers={"Content-Type": "application/json"},
        method=call.method,
    )
    try:
        with urllib.request.urlopen(request, timeout=timeout) as resp:  # noqa: S310
            return Reply(int(resp.status), bytes(resp.read()))
    except urllib.error.HTTPError as exc:
        return Reply(int(exc.code), bytes(exc.read()))
    except OSError as exc:
        return error_reply(502, f"upstream VLM server unreachable: {exc}")


class FakeVlmServer:
    """A VLM server on 127.0.0.1 answering with ``answer`` (default :meth:`canned`).

    ``keep_alive``: HTTP/1.1 persistent connections, as real servers keep; without it every
    answer closes its connection, so each call opens its own and a scripted drop always
    reaches the client's retry rules rather than the pool's one silent retry of a stale
    connection. Use it as a context manager (or :meth:`start` / :meth:`close`).
    """

    def __init__(
        self,
        answer: Answer | None = None,
        *,
        keep_alive: bool = True,
        record: bool = True,
        model: str = MODEL,
    ) -> None:
        self.answer = answer or self.canned
        self.record = record
        """Keep each call in ``calls`` (tests read them; a long benchmark need not)."""
        self.model = model
        self.status = 200
        self.content = NOTHING_FOUND
        self.raw_body: bytes | None = None
        """Answered as it is (with ``status``) instead of a response carrying ``content``."""
        self.script: list[Reply] = []
        """Answered first, one per chat request, before ``status`` / ``content`` / ``raw_body``."""
        self.hold = False
        """Hold each chat request until ``release`` is set (at most ``HOLD_LIMIT_S``)."""
        self.release = threading.Event()
        self.calls: list[Call] = []
        self.in_flight = 0
        self.handler_s: list[float] = []
        """Each request's own time in the server, from its first byte read to its last sent."""
        self.changed = threading.Condition()
        self._http = ThreadingHTTPServer(("127.0.0.1", 0), _handler(self, keep_alive))
        self._http.daemon_threads = True
        self.port = int(self._http.server_address[1])
        self.root_url = f"http://127.0.0.1:{self.port}"
        self.base_url = f"{self.root_url}/v1"
        """OpenAI's API root (``LANGNAV_VLM_BASE_URL``); Ollama's is ``root_url``."""
        self._thread = threading.Thread(
            target=self._http.serve_forever, kwargs={"poll_interval": 0.02}, daemon=True
        )

    @property
    def requests(self) -> list[Any]:
        """The chat requests' bodies, parsed, in arrival order."""
        return [c.json() for c in self._chats()]

    @property
    def headers(self) -> list[dict[str, str]]:
        """The chat requests' headers, in arrival order."""
        return [c.headers for c in self._chats()]

    @property
    def paths(self) -> list[str]:
        """The chat requests' paths, in arrival order."""
        return [c.path for c in self._chats()]

    def _chats(self) -> list[Call]:
        with self.changed:
            return [c for c in self.calls if c.method == "POST"]

    def queue(self, status: int, body: bytes, headers: dict[str, str] | None = None) -> None:
        """Script the next unscripted reply (status 0: close without answering)."""
        with self.changed:
            self.script.append(Reply(status, body, headers or {}))

    def queue_completion(self, content: str, **fields: Any) -> None:
        """Script a 200 OpenAI chat completion carrying ``content``."""
        self.queue(200, json.dumps(openai_completion(content, **fields)).encode())

    def wait_requests(self, count: int, timeout: float = 5.0) -> bool:
        """Wait until ``count`` chat requests have arrived."""
        with self.changed:
            return self.changed.wait_for(lambda: len(self._chats()) >= count, timeout=timeout)

    def wait_in_flight(self, count: int, timeout: float = 5.0) -> bool:
        """Wait until ``count`` requests are being answered (held, say) at once."""
        with self.changed:
            return self.changed.wait_for(lambda: self.in_flight >= count, timeout=timeout)

    def canned(self, call: Call) -> Reply:
        """Answer from the script, ``raw_body`` or ``content``, after ``hold``; list ``model``."""
        if call.method == "GET":
            return self._listing(call.path)
        if not call.path.endswith(("/chat/completions", "/api/chat")):
            return error_reply(404, f"no route {call.path}")
        with self.changed:
            scripted = self.script.pop(0) if self.script else None
        if self.hold:
            self.release.wait(HOLD_LIMIT_S)
        if scripted is not None:
            return scripted
        if self.raw_body is not None:
            return Reply(self.status, self.raw_body)
        shape = ollama_chat if call.ollama else openai_completion
        return Reply(self.status, json.dumps(shape(self.content, model=self.model)).encode())

    def _listing(self, path: str) -> Reply:
        if path.rstrip("/") == "/v1/models":
            data = [{"id": self.model, "object": "model", "created": 0, "owned_by": "fake"}]
            return Reply(200, json.dumps({"object": "list", "data": data}).encode())
        if path.rstrip("/") == "/api/tags":
            return Reply(200, json.dumps({"models": [{"name": self.model}]}).encode())
        return error_reply(404, f"no route {path}")

    def start(self) -> FakeVlmServer:
        """Start serving (on a thread of its own)."""
        self._thread.start()
        return self

    def close(self) -> None:
        """Stop serving; held requests are released."""
        self.release.set()
        self._http.shutdown()
        self._http.server_close()
        self._thread.join(timeout=5)

    def __enter__(self) -> FakeVlmServer:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()


def _handler(server: FakeVlmServer, keep_alive: bool) -> type[BaseHTTPRequestHandler]:
    class Handler(BaseHTTPRequestHandler):
        protocol_version = "HTTP/1.1" if keep_alive else "HTTP/1.0"
        # Headers and body go out as separate writes: without this, Nagle's algorithm meets
        # the client's delayed ACK and every kept-alive response waits ~40 ms.
        disable_nagle_algorithm = True

        def do_GET(self) -> None:  # noqa: N802 - http.server's naming
            self._answer(time.perf_counter(), b"")

        def do_POST(self) -> None:  # noqa: N802
            start = time.perf_counter()
            self._answer(start, self.rfile.read(int(self.headers.get("Content-Length", "0"))))

        def _answer(self, start: float, body: bytes) -> None:
            call = Call(self.command, self.path, dict(self.headers.items()), body, self.connection)
            with server.changed:
                if server.record:
                    server.calls.append(call)
                server.in_flight += 1
                server.changed.notify_all()
            try:
                reply = server.answer(call)
                if reply.status == 0:
                    self.close_connection = True
                    return
                self.send_response(reply.status)
                self.send_header("Content-Type", "application/json")
                self.send_header("Content-Length", str(len(reply.body)))
                for name, value in reply.headers.items():
                    self.send_header(name, value)
                self.end_headers()
                self.wfile.write(reply.body)
            except OSError:
                self.close_connection = True  # the client gave up (timeout tests)
            finally:
                with server.changed:
                    server.in_flight -= 1
                    server.handler_s.append(time.perf_counter() - start)
                    server.changed.notify_all()

        def log_message(self, format: str, *args: Any) -> None:  # noqa: A002
            pass  # a line per request would cost more than the answer

    return Handler
