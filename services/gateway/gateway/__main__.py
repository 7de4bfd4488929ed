"""Run the gateway: FastAPI on uvicorn, talking to the coordinator over Zenoh."""

from __future__ import annotations

from pydantic import ValidationError

from gateway.adapters.service import GatewayService
from gateway.config import GatewaySettings
from shared.runtime import run_service
from shared.settings import configure_logging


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


def main() -> None:
    """Serve the gateway until SIGINT or SIGTERM."""
    settings = load_settings()
    configure_logging(settings.log_level)
    run_service(settings.zenoh, lambda bus: GatewayService(bus, settings))


if __name__ == "__main__":
    main()
