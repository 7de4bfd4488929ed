"""Run the VLM proxy: serve ``keys.vlm_locate()`` until SIGINT/SIGTERM."""

from __future__ import annotations

from shared.runtime import run_service
from shared.settings import configure_logging, load_settings
from vlm.adapters.service import VlmService
from vlm.config import VlmSettings


def main() -> None:
    """Start the VLM proxy with settings from the environment."""
    settings = load_settings(VlmSettings, "langnav-vlm")
    configure_logging(settings.log_level)
    run_service(settings.zenoh, lambda bus: VlmService(bus, settings))


if __name__ == "__main__":
    main()
