"""A Zenoh router in a Python process, for ``make run`` and tests (compose runs ``zenohd``).

With ``LANGNAV_ROUTER_CONFIG`` (a file ``python -m tooling.access generate`` writes) it
authenticates every client against the file's user dictionary and enforces its access control:
the same Rust engine and the same file as zenohd. Without it the router is open, as the unit and
integration tests' router fixture wants; it says so at start.
"""

from __future__ import annotations

import logging
from pathlib import Path

import zenoh
from pydantic import Field
from pydantic_settings import SettingsConfigDict

from shared.runtime import wait_for_stop
from shared.settings import DEFAULT_ROUTER, ZenohSettings, configure_logging
from shared.zenoh_bus import zenoh_config

log = logging.getLogger("langnav.router")


class RouterSettings(ZenohSettings):
    """Router settings (``LANGNAV_ROUTER_…``): listens on loopback port 7447 by default."""

    model_config = SettingsConfigDict(env_prefix="LANGNAV_ROUTER_", extra="forbid")

    mode: str = "router"
    listen: list[str] = Field(default_factory=lambda: [DEFAULT_ROUTER])
    config: Path | None = None
    """Zenoh configuration file whose authentication and access control the router enforces;
    mode and endpoints come from these settings. Unset: an open router."""
    log_level: str = "INFO"


def router_config(settings: RouterSettings) -> zenoh.Config:
    """Return the router's Zenoh configuration: the file's, with these settings on top."""
    base = zenoh.Config.from_file(str(settings.config)) if settings.config is not None else None
    return zenoh_config(settings, base)


def main() -> None:
    """Run the router until SIGINT/SIGTERM."""
    settings = RouterSettings()
    configure_logging(settings.log_level)
    zenoh.init_log_from_env_or("error")
    try:
        conf = router_config(settings)
        session = zenoh.open(conf)
    except (zenoh.ZError, ValueError) as exc:
        raise SystemExit(f"cannot start the Zenoh router ({settings.config}): {exc}") from None
    with session:
        if settings.config is None:
            log.warning("no LANGNAV_ROUTER_CONFIG: no authentication, no access control")
        else:
            log.info("access control and authentication from %s", settings.config)
        log.info("zenoh router listening on %s", ", ".join(settings.listen))
        wait_for_stop()
    log.info("router stopped")


if __name__ == "__main__":
    main()
