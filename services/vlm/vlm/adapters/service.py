"""The vlm service on a bus: the VLM server client, its queryables, its liveliness token."""

from __future__ import annotations

import logging

from shared import keys
from shared.bus import Bus
from shared.ros.codec import RosCodec
from shared.runtime import Handles
from vlm.adapters.queryables import serve_vlm
from vlm.adapters.vlm_client import VlmClient
from vlm.config import VlmSettings

log = logging.getLogger(__name__)


class VlmService:
    """Serves the locate, describe and choose queryables with one VLM server client."""

    def __init__(self, bus: Bus, settings: VlmSettings) -> None:
        self._bus = bus
        self._settings = settings
        self._client = VlmClient(settings)
        self._handles = Handles()

    def start(self) -> None:
        """Serve the queryables and announce the service."""
        settings = self._settings
        self._handles.add(
            serve_vlm(self._bus, self._client, RosCodec()),
            self._bus.declare_token(keys.alive("vlm", settings.instance)),
        )
        log.info(
            "serving %s, %s and %s with %s (family %s, boxes %s) on %s at %s (%d in flight max)",
            keys.vlm_locate(),
            keys.vlm_describe(),
            keys.vlm_choose(),
            settings.model,
            settings.effective_family,
            settings.effective_convention,
            settings.backend,
            settings.chat_url,
            settings.max_in_flight,
        )

    def close(self) -> None:
        """Withdraw the token, stop serving and close the client's connections."""
        self._handles.close()
        self._client.close()
