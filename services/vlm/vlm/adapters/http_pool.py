"""A lean keep-alive HTTP/1.1 client for posting to one URL, on ``http.client``.

The proxy posts one JSON body per request to one URL. httpx did that for ~0.5 ms more CPU per
call than ``http.client`` (0.82 against 0.33 ms, server included, on the bench machine), and
the vlm proxy is the busiest Python process when many robots ask at once. What is kept from
httpx: a pool of persistent connections, a connect timeout apart from the per-operation
timeout, TLS with the system's trust store, ``HTTP(S)_PROXY`` / ``NO_PROXY`` from the
environment, and errors that tell a failed connect or a dropped connection (worth retrying)
from a server that is slow to answer (not worth it). A call can be abandoned from another
thread (``post(abort=…)``): its socket is shut down, which ends a blocked send or read at once
and tells the server the answer is no longer wanted.
"""

from __future__ import annotations

import base64
import http.client
import json
import select
import socket
import ssl
import threading
import time
import urllib.parse
import urllib.request
from collections.abc import Mapping
from dataclasses import dataclass
from functools import partial
from typing import Any

from vlm.adapters.abort import Abort, AbortReason


class HttpError(Exception):
    """The exchange failed before a complete response arrived."""


class ConnectFailed(HttpError):
    """No connection: refused, unreachable, unknown host, TLS refused or connect timeout."""


class Disconnected(HttpError):
    """The connection closed, or the server sent a malformed answer, before the response."""


class ProxyRefused(HttpError):
    """The proxy refused the CONNECT tunnel with a 4xx (forbidden, credentials wanted)."""


class ReadTimeout(HttpError):
    """Connected, but a send or a read did not complete within the timeout."""


class Aborted(HttpError):
    """The call was abandoned (``Abort.fire``) before its response was complete."""

    def __init__(self, reason: AbortReason) -> None:
        super().__init__(f"abandoned ({reason})")
        self.reason = reason


@dataclass(frozen=True)
class HttpResponse:
    """A complete response: status, headers (case-insensitive) and body."""

    status: int
    reason: str
    headers: http.client.HTTPMessage
    body: bytes

    @property
    def is_success(self) -> bool:
        """Return whether the status is 2xx."""
        return 200 <= self.status < 300

    @property
    def text(self) -> str:
        """Return the body as text (UTF-8 unless the response names a charset)."""
        charset = self.headers.get_content_charset() or "utf-8"
        try:
            return self.body.decode(charset, errors="replace")
        except (LookupError, UnicodeError):  # an unknown charset, or one without "replace"
            return self.body.decode("utf-8", errors="replace")

    def json(self) -> Any:
        """Decode the body as JSON; raise ``ValueError`` if it is not."""
        try:
            return json.loads(self.body)
        except RecursionError:  # "[" * 100000: nested deeper than the decoder recurses
            raise ValueError("JSON nested too deeply") from None


@dataclass(frozen=True)
class _Route:
    """Where connections go (the server or its proxy) and what the request line names."""

    host: str
    port: int
    tls: bool
    tunnel: tuple[str, int] | None
    """CONNECT through the proxy to this (host, port) before TLS (https via a proxy)."""
    target: str
    """The request target: a path, or the absolute URL for plain http via a proxy."""
    proxy_headers: dict[str, str]


def _route(url: str, proxies: Mapping[str, str] | None) -> _Route:
    parts = urllib.parse.urlsplit(url)
    if parts.scheme not in ("http", "https") or not parts.hostname:
        raise ValueError(f"not an http(s) URL: {url!r}")
    tls = parts.scheme == "https"
    host, port = parts.hostname, parts.port or (443 if tls else 80)
    path = urllib.parse.urlunsplit(("", "", parts.path or "/", parts.query, ""))
    env = urllib.request.getproxies() if proxies is None else dict(proxies)
    proxy = env.get(parts.scheme) or env.get("all")
    bypass = proxies is None and urllib.request.proxy_bypass(host)
    if not proxy or bypass:
        return _Route(host, port, tls, None, path, {})
    if "://" not in proxy:
        proxy = f"http://{proxy}"
    via = urllib.parse.urlsplit(proxy)
    if via.scheme != "http" or not via.hostname:
        raise ValueError(f"only http:// proxies are supported, got {proxy!r}")
    headers = {}
    if via.username is not None:
        credentials = (
            f"{urllib.parse.unquote(via.username)}:{urllib.parse.unquote(via.password or '')}"
        )
        headers["Proxy-Authorization"] = "Basic " + base64.b64encode(credentials.encode()).decode()
    if tls:
        return _Route(via.hostname, via.port or 80, True, (host, port), path, headers)
    return _Route(via.hostname, via.port or 80, False, None, url, headers)


class HttpPool:
    """POST to one URL over a pool of keep-alive connections; thread-safe.

    ``timeout_s`` bounds each send and each read once connected; ``connect_timeout_s`` the
    connect (and TLS handshake). ``proxies`` None means the environment's, as urllib reads
    them (``HTTP_PROXY``, ``HTTPS_PROXY``, ``ALL_PROXY``, ``NO_PROXY``); ``{}`` means none.
    """

    def __init__(
        self,
        url: str,
        *,
        headers: Mapping[str, str],
        timeout_s: float,
        connect_timeout_s: float,
        max_idle: int,
        proxies: Mapping[str, str] | None = None,
    ) -> None:
        self._route = _route(url, proxies)
        # Through a CONNECT tunnel the proxy's credentials go with the CONNECT, not the POST.
        proxy_headers = self._route.proxy_headers if self._route.tunnel is None else {}
        self._headers = {**proxy_headers, **headers}
        self._timeout_s = timeout_s
        self._connect_timeout_s = connect_timeout_s
        self._max_idle = max_idle
        self._tls = ssl.create_default_context() if self._route.tls else None
        self._lock = threading.Lock()
        self._idle: list[http.client.HTTPConnection] = []
        self._closed = False

    def post(self, body: bytes, *, abort: Abort | None = None) -> HttpResponse:
        """POST ``body``; return the whole response, or raise an ``HttpError``.

        When ``abort`` fires, the exchange under way ends at once with ``Aborted`` (a connect
        under way first runs to its own timeout).
        """
        abort = abort or Abort()
        conn, reused = self._checkout()
        try:
            response = self._abortable(conn, body, abort)
        except _Stale as exc:
            conn.close()
            if not reused:
                raise Disconnected(str(exc)) from exc
            # A kept-alive connection the server closed just before our request arrived
            # (its idle timeout): the server did no work, so one fresh connection is tried.
            # Anything later is left to the caller's retries, with their backoff and bounds.
            conn = self._connect()
            try:
                response = self._abortable(conn, body, abort)
            except _Stale as again:
                conn.close()
                raise Disconnected(str(again)) from again
            except BaseException:
                conn.close()
                raise
        except BaseException:
            conn.close()
            raise
        self._checkin(conn)
        return response

    def close(self) -> None:
        """Close the idle connections; those in use close when their call ends."""
        with self._lock:
            self._closed = True
            idle, self._idle = self._idle, []
        for conn in idle:
            conn.close()

    # ------------------------------------------------------------ internals

    def _checkout(self) -> tuple[http.client.HTTPConnection, bool]:
        while True:
            with self._lock:
                conn = self._idle.pop() if self._idle else None
            if conn is None:
                return self._connect(), False
            if _still_open(conn):
                return conn, True
            conn.close()

    def _checkin(self, conn: http.client.HTTPConnection) -> None:
        # http.client drops the socket of a response that closes the connection.
        with self._lock:
            if conn.sock is not None and not self._closed and len(self._idle) < self._max_idle:
                self._idle.append(conn)
                return
        conn.close()

    def _connect(self) -> http.client.HTTPConnection:
        route = self._route
        conn: http.client.HTTPConnection
        if route.tls:
            conn = http.client.HTTPSConnection(
                route.host, route.port, timeout=self._connect_timeout_s, context=self._tls
            )
            if route.tunnel is not None:
                conn.set_tunnel(*route.tunnel, headers=route.proxy_headers)
        else:
            conn = http.client.HTTPConnection(
                route.host, route.port, timeout=self._connect_timeout_s
            )
        try:
            conn.connect()
        except (OSError, http.client.HTTPException) as exc:  # incl. socket.timeout, ssl errors
            conn.close()
            # http.client says "Tunnel connection failed: <status> <reason>" for a CONNECT the
            # proxy answered with anything but 200; a 4xx will not change on a retry.
            status = str(exc).removeprefix("Tunnel connection failed: ").split(" ", 1)[0]
            if status.isdigit() and 400 <= int(status) < 500:
                raise ProxyRefused(_describe(exc)) from exc
            raise ConnectFailed(_describe(exc)) from exc
        assert conn.sock is not None
        conn.sock.settimeout(self._timeout_s)  # http.client has set TCP_NODELAY
        return conn

    def _abortable(
        self, conn: http.client.HTTPConnection, body: bytes, abort: Abort
    ) -> HttpResponse:
        """Run the exchange with ``abort`` shutting the socket down; raise ``Aborted`` if it did."""
        sock = conn.sock
        assert sock is not None  # checked out connections are connected
        try:
            with abort.hooked(partial(_shut_down, sock)):
                if abort.reason is not None:
                    raise Aborted(abort.reason)
                response = self._exchange(conn, body)
        except (HttpError, _Stale):
            # Whatever the shut-down socket made the exchange raise, abandonment is the cause.
            if abort.reason is not None:
                raise Aborted(abort.reason) from None
            raise
        if abort.reason is not None:  # fired as the answer completed: the socket is dead
            raise Aborted(abort.reason)
        return response

    def _exchange(self, conn: http.client.HTTPConnection, body: bytes) -> HttpResponse:
        try:
            conn.request("POST", self._route.target, body=body, headers=self._headers)
        except TimeoutError as exc:
            raise ReadTimeout(f"could not send within {self._timeout_s:g} s") from exc
        except OSError as exc:  # reset or broken pipe: nothing reached the server
            raise _Stale(_describe(exc)) from exc
        sent = time.monotonic()
        try:
            response = conn.getresponse()
        except TimeoutError as exc:
            raise ReadTimeout(f"no answer within {self._timeout_s:g} s") from exc
        except ConnectionResetError as exc:  # incl. RemoteDisconnected: closed, no status line
            if time.monotonic() - sent < _STALE_WINDOW_S:
                raise _Stale(_describe(exc)) from exc
            raise Disconnected(_describe(exc)) from exc
        except (OSError, http.client.HTTPException) as exc:  # e.g. a malformed status line
            raise Disconnected(_describe(exc)) from exc
        try:
            data = response.read()
        except TimeoutError as exc:
            raise ReadTimeout(f"the answer stalled for {self._timeout_s:g} s") from exc
        except (OSError, http.client.HTTPException) as exc:  # closed during the answer
            raise Disconnected(_describe(exc)) from exc
        return HttpResponse(response.status, response.reason, response.headers, data)


class _Stale(Exception):
    """The connection was closed as the request went out: the server did not work on it."""


_STALE_WINDOW_S = 0.05
"""A close without a status line this soon after sending is an idle connection's close, not
a server that read the request and then failed (that one is the caller's to retry)."""


def _still_open(conn: http.client.HTTPConnection) -> bool:
    """Return whether an idle connection can be reused: readable means closed (or garbage)."""
    sock = conn.sock
    if sock is None:
        return False
    poller = select.poll()  # not select(): that refuses descriptors above 1023
    try:
        poller.register(sock, select.POLLIN)
        return not poller.poll(0)
    except (OSError, ValueError):
        return False


def _shut_down(sock: socket.socket) -> None:
    """End a blocked send or read on ``sock`` from another thread (its owner closes it)."""
    try:
        sock.shutdown(socket.SHUT_RDWR)
    except OSError:
        pass  # already closed or never connected: nothing is blocked on it


def _describe(exc: BaseException) -> str:
    return str(exc) or type(exc).__name__
