"""Run the gateway: FastAPI on uvicorn, talking to the coordinator over Zenoh."""

from __future__ import annotations

import logging
import uuid

import uvicorn
from fastapi import FastAPI
from pydantic import ValidationError

from gateway.app import create_app
from gateway.config import GatewaySettings
from shared import keys
from shared.settings import configure_logging
from shared.zenoh_bus import ZenohBus, open_session

log = logging.getLogger("gateway")

WS_MAX_MESSAGE_FACTOR = 64
"""uvicorn closes a socket (1009) on a message this many times ``max_body_bytes``; smaller
oversized frames get an error frame from the gateway and the socket lives on."""


def load_settings() -> GatewaySettings:
    """Read the settings, or stop with the reason (an exposed gateway without a key, …)."""
    try:
        return GatewaySettings()
    except ValidationError as exc:
        reasons = "; ".join(
            f"{'.'.join(str(p) for p in e['loc']) or 'settings'}: {e['msg']}" for e in exc.errors()
        )
        raise SystemExit(
            f"langnav-gateway: invalid settings (LANGNAV_GATEWAY_*): {reasons}"
        ) from None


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


def main() -> None:
    """Serve the gateway until SIGINT or SIGTERM (uvicorn handles both)."""
    settings = load_settings()
    configure_logging(settings.log_level)
    with open_session(settings.zenoh) as session:
        bus = ZenohBus(session)
        token = bus.declare_token(keys.alive("gateway", uuid.uuid4().hex[:12]))
        try:
            app = create_app(bus, settings)
            clients = ", ".join(sorted(settings.keys())) or "none: loopback only, no key"
            log.info(
                "gateway on http://%s:%d (API keys: %s)", settings.host, settings.port, clients
            )
            uvicorn.Server(server_config(app, settings)).run()
        finally:
            token.close()
            bus.close()


if __name__ == "__main__":
    main()
