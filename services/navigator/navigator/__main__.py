"""Run the navigator: ``python -m navigator`` or ``langnav-navigator``."""

from __future__ import annotations

from navigator.adapters.service import NavigatorService
from navigator.config import NavigatorSettings
from shared.runtime import run_service
from shared.settings import configure_logging, load_settings


def main() -> None:
    """Serve NavigateToPose for the configured robots until SIGINT or SIGTERM."""
    settings = load_settings(NavigatorSettings, "langnav-navigator")
    configure_logging(settings.log_level)
    run_service(settings.zenoh, lambda bus: NavigatorService(bus, settings))


if __name__ == "__main__":
    main()
