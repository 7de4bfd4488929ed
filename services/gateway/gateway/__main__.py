"""Run the gateway: FastAPI on uvicorn, talking to the coordinator over Zenoh."""

from __future__ import annotations

from gateway.adapters.service import GatewayService
from gateway.config import GatewaySettings
from shared.runtime import run_service
from shared.settings import configure_logging, load_settings


def main() -> None:
    """Serve the gateway until SIGINT or SIGTERM."""
    settings = load_settings(GatewaySettings, "langnav-gateway")
    configure_logging(settings.log_level)
    run_service(settings.zenoh, lambda bus: GatewayService(bus, settings))


if __name__ == "__main__":
    main()
