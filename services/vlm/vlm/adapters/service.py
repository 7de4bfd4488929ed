"""The vlm service on a bus: the VLM server client, the locate queryable, its liveliness token."""

from __future__ import annotations

import logging

from shared import keys
from shared.bus import Bus, Closeable
from shared.ros import RosCodec
from vlm.adapters.locate_service import serve_locate
from vlm.adapters.vlm_client import VlmClient
from vlm.config import VlmSettings

log = logging.getLogger(__name__)


class VlmService:
    """Serves ``keys.vlm_locate()`` with one VLM server client."""

    def __init__(self, bus: Bus, settings: VlmSettings) -> None:
        self._bus = bus
        self._settings = settings
        self._client = VlmClient(settings)
        self._handles: list[Closeable] = []

    def start(self) -> None:
        """Serve locate requests and announce the service."""
        settings = self._settings
        self._handles = [
            serve_locate(self._bus, self._client, RosCodec()),
            self._bus.declare_token(keys.alive("vlm", settings.instance)),
        ]
        log.info(
            "serving %s with %s (family %s, boxes %s) on %s at %s (%d in flight max)",
            keys.vlm_locate(),
            settings.model,
            settings.effective_family,
            settings.effective_convention,
            settings.backend,
            settings.chat_url,
            settings.max_in_flight,
        )

    def close(self) -> None:
        """Withdraw the token, stop serving and close the client's connections."""
        for handle in reversed(self._handles):
            handle.close()
        self._handles.clear()
        self._client.close()
