"""Run the grounding service: serve ``keys.grounding_goal()`` until SIGINT/SIGTERM."""

from __future__ import annotations

from grounding.adapters.service import GroundingService
from grounding.config import GroundingSettings
from shared.runtime import run_service
from shared.settings import configure_logging, load_settings


def main() -> None:
    """Start the grounding service with settings from the environment."""
    settings = load_settings(GroundingSettings, "langnav-grounding")
    configure_logging(settings.log_level)
    run_service(settings.zenoh, lambda bus: GroundingService(bus, settings))


if __name__ == "__main__":
    main()
