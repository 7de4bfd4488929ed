"""The grounding service on a bus: the robots' maps, the goal queryable, its liveliness token."""

from __future__ import annotations

import logging

from grounding.adapters.goal_service import serve_goal
from grounding.adapters.maps import MapCache
from grounding.config import GroundingSettings
from shared import keys
from shared.bus import Bus
from shared.ros.codec import RosCodec
from shared.runtime import Handles

log = logging.getLogger(__name__)


class GroundingService:
    """Serves ``keys.grounding_goal()`` with the configured method and the robots' maps."""

    def __init__(self, bus: Bus, settings: GroundingSettings) -> None:
        self._bus = bus
        self._settings = settings
        self._maps = MapCache(
            bus,
            settings.robots,
            inflation_radius_m=settings.inflation_radius_m,
            query_timeout_s=settings.map_query_timeout_s,
        )
        self._handles = Handles()

    def start(self) -> None:
        """Fetch the maps, serve goals and announce the service."""
        settings = self._settings
        self._maps.start()
        self._handles.add(
            serve_goal(self._bus, settings.parameters(), RosCodec(), self._maps),
            self._bus.declare_token(keys.alive("grounding", settings.instance)),
        )
        log.info(
            "serving %s (default method %s, default standoff %.2f m, maps of %s)",
            keys.grounding_goal(),
            settings.method,
            settings.default_standoff_m,
            ", ".join(robot.name for robot in settings.robots) or "no robots",
        )

    def close(self) -> None:
        """Withdraw the token, stop serving and drop the maps."""
        self._handles.close()
        self._maps.close()
