"""HttpPool against scripted TCP servers on 127.0.0.1: reuse, stale connections, errors, proxies."""

from __future__ import annotations

import http.client
import socket
import threading
import time
from collections.abc import Callable, Iterator

import numpy as np
import pytest

from shared.messages import ErrorCode
from vlm.adapters.abort import Abort, AbortReason
from vlm.adapters.http_pool import (
    Aborted,
    ConnectFailed,
    Disconnected,
    HttpPool,
    ProxyRefused,
    ReadTimeout,
    _still_open,
)
from vlm.adapters.vlm_client import VlmClient
from vlm.config import VlmSettings
from vlm.errors import VlmError

OK = b'HTTP/1.1 200 OK\r\nContent-Type: application/json\r\nContent-Length: 11\r\n\r\n{"ok": 1}\r\n'
WAIT_S = 5.0

Script = Callable[["ScriptedServer", socket.socket, int], None]
"""Serves one accepted connection; gets the server and the connection's index (0 first)."""


class ScriptedServer:
    """A loopback TCP server running ``script`` on each connection in a thread of its own."""

    def __init__(self, script: Script) -> None:
        self._script = script
        self._listener = socket.create_server(("127.0.0.1", 0))
        self._listener.settimeout(WAIT_S)
        self.port = self._listener.getsockname()[1]
        self.connections = 0
        self.requests: list[bytes] = []
        self.release = threading.Event()
        self._threads: list[threading.Thread] = []
        self._stop = threading.Event()
        self._acceptor = threading.Thread(target=self._accept, daemon=True)
        self._acceptor.start()

    def _accept(self) -> None:
        while not self._stop.is_set():
            try:
                conn, _ = self._listener.accept()
            except OSError:
                continue
            if self._stop.is_set():
                conn.close()
                return
            index = self.connections
            self.connections += 1
            thread = threading.Thread(target=self._serve, args=(conn, index), daemon=True)
            self._threads.append(thread)
            thread.start()

    def _serve(self, conn: socket.socket, index: int) -> None:
        conn.settimeout(WAIT_S)
        with conn:
            try:
                self._script(self, conn, index)
            except OSError:
                pass

    def read_request(self, conn: socket.socket) -> bytes | None:
        """Read one request (headers and Content-Length body); None if the client closed."""
        data = b""
        while b"\r\n\r\n" not in data:
            chunk = conn.recv(65536)
            if not chunk:
                return None
            data += chunk
        head, _, body = data.partition(b"\r\n\r\n")
        length = 0
        for line in head.split(b"\r\n")[1:]:
            name, _, value = line.partition(b":")
            if name.strip().lower() == b"content-length":
                length = int(value)
        while len(body) < length:
            body += conn.recv(65536)
        self.requests.append(head)
        return head

    def close(self) -> None:
        self._stop.set()
        self.release.set()
        with socket.create_connection(("127.0.0.1", self.port), timeout=WAIT_S):
            pass  # wakes the acceptor, which then sees the stop
        self._acceptor.join(WAIT_S)
        self._listener.close()
        for thread in self._threads:
            thread.join(WAIT_S)


@pytest.fixture
def serve() -> Iterator[Callable[[Script], ScriptedServer]]:
    servers: list[ScriptedServer] = []

    def start(script: Script) -> ScriptedServer:
        server = ScriptedServer(script)
        servers.append(server)
        return server

    yield start
    for server in servers:
        server.close()


def pool_for(port: int, *, timeout_s: float = WAIT_S, **kwargs: object) -> HttpPool:
    return HttpPool(
        f"http://127.0.0.1:{port}/v1/chat/completions",
        headers={"Content-Type": "application/json"},
        timeout_s=timeout_s,
        connect_timeout_s=WAIT_S,
        max_idle=2,
        **kwargs,  # type: ignore[arg-type]
    )


def answer_every_request(server: ScriptedServer, conn: socket.socket, index: int) -> None:
    while server.read_request(conn) is not None:
        conn.sendall(OK)


def post_twice(server: ScriptedServer) -> None:
    """Post two requests through a fresh pool; both must be answered 200."""
    pool = pool_for(server.port, proxies={})
    try:
        assert pool.post(b"{}").status == 200
        assert pool.post(b"{}").status == 200
    finally:
        pool.close()


def test_sequential_posts_share_one_connection(serve: Callable[[Script], ScriptedServer]) -> None:
    server = serve(answer_every_request)
    pool = pool_for(server.port, proxies={})
    try:
        for _ in range(3):
            response = pool.post(b'{"q": 1}')
            assert response.status == 200 and response.json() == {"ok": 1}
    finally:
        pool.close()
    assert server.connections == 1
    assert server.requests[0].startswith(b"POST /v1/chat/completions HTTP/1.1\r\n")


def test_a_connection_the_server_closed_while_idle_is_replaced(
    serve: Callable[[Script], ScriptedServer],
) -> None:
    def script(server: ScriptedServer, conn: socket.socket, index: int) -> None:
        if server.read_request(conn) is not None:
            conn.sendall(OK)  # keep-alive by HTTP/1.1 default, then closed (an idle timeout)

    server = serve(script)
    post_twice(server)
    assert server.connections == 2


def test_a_reused_connection_dropped_on_the_request_is_retried_once_fresh(
    serve: Callable[[Script], ScriptedServer],
) -> None:
    def script(server: ScriptedServer, conn: socket.socket, index: int) -> None:
        if server.read_request(conn) is None:
            return
        conn.sendall(OK)
        if index == 0:
            server.read_request(conn)  # the second request: dropped without an answer

    server = serve(script)
    post_twice(server)
    assert server.connections == 2 and len(server.requests) == 3


def test_a_fresh_connection_dropped_without_an_answer_is_disconnected(
    serve: Callable[[Script], ScriptedServer],
) -> None:
    def read_and_close(server: ScriptedServer, conn: socket.socket, index: int) -> None:
        server.read_request(conn)

    server = serve(read_and_close)
    pool = pool_for(server.port, proxies={})
    with pytest.raises(Disconnected):
        pool.post(b"{}")
    pool.close()
    assert server.connections == 1


def test_connection_close_responses_are_not_reused(
    serve: Callable[[Script], ScriptedServer],
) -> None:
    closing = b"HTTP/1.1 503 Busy\r\nConnection: close\r\nContent-Length: 4\r\n\r\nbusy"

    def script(server: ScriptedServer, conn: socket.socket, index: int) -> None:
        if server.read_request(conn) is not None:
            conn.sendall(closing)
            server.release.wait(WAIT_S)  # keep the socket open: only the header says close

    server = serve(script)
    pool = pool_for(server.port, proxies={})
    try:
        first = pool.post(b"{}")
        assert (first.status, first.reason, first.text) == (503, "Busy", "busy")
        assert not first.is_success
        pool.post(b"{}")
    finally:
        pool.close()
    assert server.connections == 2


def test_refused_connect_is_connect_failed() -> None:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    pool = pool_for(port, proxies={})
    with pytest.raises(ConnectFailed):
        pool.post(b"{}")


def test_a_slow_answer_is_a_read_timeout(serve: Callable[[Script], ScriptedServer]) -> None:
    def script(server: ScriptedServer, conn: socket.socket, index: int) -> None:
        server.read_request(conn)
        server.release.wait(WAIT_S)

    server = serve(script)
    pool = pool_for(server.port, timeout_s=0.2, proxies={})
    with pytest.raises(ReadTimeout, match=r"no answer within 0\.2 s"):
        pool.post(b"{}")
    pool.close()


def test_a_malformed_status_line_is_disconnected(serve: Callable[[Script], ScriptedServer]) -> None:
    def script(server: ScriptedServer, conn: socket.socket, index: int) -> None:
        if server.read_request(conn) is not None:
            conn.sendall(b"SPDY/9 what\r\n\r\n")

    server = serve(script)
    pool = pool_for(server.port, proxies={})
    with pytest.raises(Disconnected):
        pool.post(b"{}")
    pool.close()


def test_plain_http_goes_through_the_proxy_with_its_credentials(
    serve: Callable[[Script], ScriptedServer],
) -> None:
    proxy = serve(answer_every_request)
    pool = HttpPool(
        "http://vlm.example:8001/v1/chat/completions",
        headers={},
        timeout_s=WAIT_S,
        connect_timeout_s=WAIT_S,
        max_idle=1,
        proxies={"http": f"http://user:p%40ss@127.0.0.1:{proxy.port}"},
    )
    try:
        assert pool.post(b"{}").status == 200
    finally:
        pool.close()
    head = proxy.requests[0]
    assert head.startswith(b"POST http://vlm.example:8001/v1/chat/completions HTTP/1.1\r\n")
    assert b"Proxy-Authorization: Basic dXNlcjpwQHNz" in head  # user:p@ss


def test_https_goes_through_a_connect_tunnel(serve: Callable[[Script], ScriptedServer]) -> None:
    def script(server: ScriptedServer, conn: socket.socket, index: int) -> None:
        if server.read_request(conn) is not None:
            conn.sendall(b"HTTP/1.1 403 Forbidden\r\nContent-Length: 0\r\n\r\n")

    proxy = serve(script)
    pool = HttpPool(
        "https://api.example/v1/chat/completions",
        headers={},
        timeout_s=WAIT_S,
        connect_timeout_s=WAIT_S,
        max_idle=1,
        proxies={"https": f"http://u:pw@127.0.0.1:{proxy.port}"},
    )
    with pytest.raises(ProxyRefused, match="403"):  # not a ConnectFailed: no use retrying
        pool.post(b"{}")
    head = proxy.requests[0]
    assert head.startswith(b"CONNECT api.example:443 HTTP/1.")
    assert b"Proxy-Authorization: Basic dTpwdw==" in head  # u:pw


def test_no_proxy_from_the_environment_is_honoured(
    serve: Callable[[Script], ScriptedServer], monkeypatch: pytest.MonkeyPatch
) -> None:
    server = serve(answer_every_request)
    monkeypatch.setenv("HTTP_PROXY", "http://127.0.0.1:9")  # discard port: must not be used
    monkeypatch.setenv("NO_PROXY", "127.0.0.1")
    pool = pool_for(server.port)
    try:
        assert pool.post(b"{}").status == 200
    finally:
        pool.close()
    assert server.requests[0].startswith(b"POST /v1/chat/completions ")


@pytest.mark.parametrize(
    ("url", "proxies", "message"),
    [
        ("ftp://host/x", {}, "not an http"),
        ("http:///x", {}, "not an http"),
        ("http://host/x", {"http": "socks5://127.0.0.1:1080"}, "only http:// proxies"),
    ],
)
def test_unusable_urls_are_refused(url: str, proxies: dict[str, str], message: str) -> None:
    with pytest.raises(ValueError, match=message):
        HttpPool(url, headers={}, timeout_s=1, connect_timeout_s=1, max_idle=1, proxies=proxies)


def test_a_reused_connection_dropped_after_the_server_worked_is_not_resent(
    serve: Callable[[Script], ScriptedServer],
) -> None:
    def script(server: ScriptedServer, conn: socket.socket, index: int) -> None:
        if server.read_request(conn) is None:
            return
        conn.sendall(OK)
        if server.read_request(conn) is not None:
            server.release.wait(0.2)  # works on it a while, then fails without an answer

    server = serve(script)
    pool = pool_for(server.port, proxies={})
    try:
        assert pool.post(b"{}").status == 200
        with pytest.raises(Disconnected):
            pool.post(b"{}")  # the caller's retries decide, with their backoff and bounds
    finally:
        pool.close()
    assert server.connections == 1 and len(server.requests) == 2


def test_an_idle_connection_the_peer_closed_is_not_reused() -> None:
    ours, theirs = socket.socketpair()
    conn = http.client.HTTPConnection("127.0.0.1")
    conn.sock = ours
    try:
        assert _still_open(conn)
        theirs.close()
        assert not _still_open(conn)
    finally:
        conn.close()
    conn.sock = None
    assert not _still_open(conn)


def test_a_proxy_refusal_is_not_retried_by_the_client(
    serve: Callable[[Script], ScriptedServer], monkeypatch: pytest.MonkeyPatch
) -> None:
    def script(server: ScriptedServer, conn: socket.socket, index: int) -> None:
        if server.read_request(conn) is not None:
            conn.sendall(b"HTTP/1.1 407 Proxy Authentication Required\r\nContent-Length: 0\r\n\r\n")

    proxy = serve(script)
    monkeypatch.setenv("HTTPS_PROXY", f"http://127.0.0.1:{proxy.port}")
    monkeypatch.delenv("NO_PROXY", raising=False)
    settings = VlmSettings(base_url="https://api.example/v1", max_retries=2, retry_backoff_s=0.01)
    with VlmClient(settings) as client, pytest.raises(VlmError) as info:
        client.locate(np.zeros((48, 64, 3), dtype=np.uint8), "Reach the person")
    assert info.value.code is ErrorCode.VLM_UNAVAILABLE and "407" in info.value.message
    assert proxy.connections == 1


# ---------------------------------------------------------------- abandoning a call


def test_an_abort_closes_the_connection_of_a_call_in_flight(
    serve: Callable[[Script], ScriptedServer],
) -> None:
    closed = threading.Event()

    def script(server: ScriptedServer, conn: socket.socket, index: int) -> None:
        if server.read_request(conn) is not None:
            # The server is working on it; the client's close is what it sees next.
            if conn.recv(1) == b"":
                closed.set()

    server = serve(script)
    pool = pool_for(server.port, proxies={})
    abort = Abort()
    try:
        timer = threading.Timer(0.2, abort.fire, args=(AbortReason.CANCELED,))
        timer.start()
        started = time.monotonic()
        with pytest.raises(Aborted) as info:
            pool.post(b"{}", abort=abort)
        assert time.monotonic() - started < WAIT_S - 1.0  # not the read timeout
        assert info.value.reason is AbortReason.CANCELED
        assert closed.wait(WAIT_S)
        timer.join()
    finally:
        pool.close()


def test_an_aborted_call_sends_nothing(serve: Callable[[Script], ScriptedServer]) -> None:
    server = serve(answer_every_request)
    pool = pool_for(server.port, proxies={})
    abort = Abort()
    abort.fire(AbortReason.DEADLINE)
    try:
        with pytest.raises(Aborted):
            pool.post(b"{}", abort=abort)
        assert pool.post(b"{}").status == 200  # the pool is unharmed
    finally:
        pool.close()
    assert len(server.requests) == 1
