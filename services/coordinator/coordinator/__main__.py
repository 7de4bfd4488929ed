"""Run the coordinator: ``python -m coordinator`` or ``langnav-coordinator``."""

from __future__ import annotations

from coordinator.adapters.service import CoordinatorService
from coordinator.config import CoordinatorSettings
from shared.runtime import run_service
from shared.settings import configure_logging, load_settings


def main() -> None:
    """Serve requests for the configured robots until SIGINT or SIGTERM."""
    settings = load_settings(CoordinatorSettings, "langnav-coordinator")
    configure_logging(settings.log_level)
    run_service(settings.zenoh, lambda bus: CoordinatorService(bus, settings))


if __name__ == "__main__":
    main()
