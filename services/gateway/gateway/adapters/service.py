"""The gateway on a bus: its liveliness token, and the app served by uvicorn on a thread of its own
(signals stay with the main thread, which ``shared.runtime.run_service`` waits in)."""

from __future__ import annotations

import logging
import signal
import socket
import threading
import uuid
from collections.abc import Callable

import uvicorn
from fastapi import FastAPI

from gateway.app import create_app
from gateway.config import GatewaySettings
from shared import keys
from shared.bus import Bus
from shared.runtime import Handles, Workers

log = logging.getLogger(__name__)

WS_MAX_MESSAGE_FACTOR = 64
"""uvicorn closes a socket (1009) on a message this many times ``max_body_bytes``; smaller
oversized frames get an error frame from the gateway and the socket lives on."""

START_TIMEOUT_S = 30.0
"""Bound on uvicorn's start (binding the port)."""
STOP_TIMEOUT_S = 10.0
"""Bound on uvicorn's graceful stop (open connections closed); then it is told to quit now."""


def _stop_process() -> None:
    # run_service waits in the main thread for SIGTERM; Python runs the handler there.
    signal.raise_signal(signal.SIGTERM)


def server_config(app: FastAPI, settings: GatewaySettings) -> uvicorn.Config:
    """The uvicorn configuration the gateway runs with (tests serve the app with it too)."""
    return uvicorn.Config(
        app,
        host=settings.host,
        port=settings.port,
        log_level=settings.log_level.lower(),
        # Our own logging config (configure_logging) stays in charge, and our access log
        # (gateway.access) leaves out query strings and headers.
        log_config=None,
        access_log=False,
        # wsproto: a handshake with a long path reaches the app (which explains the refusal)
        # instead of a bare 414 from the websockets parser.
        ws="wsproto",
        ws_max_size=settings.max_body_bytes * WS_MAX_MESSAGE_FACTOR,
        lifespan="off",
    )


class _Server(uvicorn.Server):
    """uvicorn's server, telling when its start is over, whether it succeeded or not."""

    def __init__(self, config: uvicorn.Config) -> None:
        super().__init__(config)
        self.start_over = threading.Event()

    async def startup(self, sockets: list[socket.socket] | None = None) -> None:
        try:
            await super().startup(sockets)
        finally:  # also when it gives up (sys.exit on a port in use)
            self.start_over.set()


class GatewayService:
    """Serves the REST API, the chat websocket and the page, and announces the gateway."""

    def __init__(
        self, bus: Bus, settings: GatewaySettings, *, on_lost: Callable[[], None] = _stop_process
    ) -> None:
        """``on_lost``: how to stop the process when uvicorn stops serving on its own."""
        self._bus = bus
        self._settings = settings
        self._handles = Handles()
        self._server: _Server | None = None
        self._workers = Workers(log)
        self._on_lost = on_lost
        self._closing = threading.Event()
        self._lost = False

    def start(self) -> None:
        """Announce the gateway and serve HTTP; stop with the reason if uvicorn cannot start."""
        settings = self._settings
        self._handles.add(self._bus.declare_token(keys.alive("gateway", uuid.uuid4().hex[:12])))
        self._server = _Server(server_config(create_app(self._bus, settings), settings))
        self._workers.spawn("uvicorn", self._serve, self._server)
        address = f"http://{settings.host}:{settings.port}"
        if not self._server.start_over.wait(START_TIMEOUT_S) or not self._server.started:
            # uvicorn has logged why (the port is in use, ...).
            raise SystemExit(f"langnav-gateway: could not serve on {address}")
        clients = ", ".join(sorted(settings.keys())) or "none: loopback only, no key"
        log.info("gateway on %s (API keys: %s)", address, clients)

    def _serve(self, server: _Server) -> None:
        try:
            server.run()
        finally:
            if server.started and not self._closing.is_set():
                # A process that serves nothing must not look alive: it exits (status 1) and
                # is restarted, as compose's restart policy and the launcher do for a crash.
                self._lost = True
                log.error("uvicorn stopped serving on its own: the gateway stops, to restart")
                self._on_lost()

    def close(self) -> None:
        """Stop serving (open connections closed, bounded), then withdraw the token.

        Raises ``SystemExit`` (status 1) after closing when uvicorn had stopped on its own.
        """
        self._closing.set()
        if self._server is not None:
            self._server.should_exit = True
            if not self._workers.close(STOP_TIMEOUT_S):
                log.warning(
                    "uvicorn did not stop within %.0f s; no longer waiting for its connections",
                    STOP_TIMEOUT_S,
                )
                self._server.force_exit = True
                self._workers.close(STOP_TIMEOUT_S)
        self._handles.close()
        if self._lost:
            raise SystemExit("langnav-gateway: uvicorn stopped serving on its own")
