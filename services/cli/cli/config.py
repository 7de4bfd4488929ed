"""Where the command line finds the gateway: ``LANGNAV_GATEWAY_URL`` and ``…_API_KEY``."""

from __future__ import annotations

from pydantic import Field, SecretStr
from pydantic_settings import BaseSettings, SettingsConfigDict


class ClientSettings(BaseSettings):
    """The gateway to talk to; flags override the environment.

    The prefix is the gateway's own: on the gateway's host ``LANGNAV_GATEWAY_API_KEY`` is the
    key it expects, and the gateway's other settings are ignored here.
    """

    model_config = SettingsConfigDict(env_prefix="LANGNAV_GATEWAY_", extra="ignore")

    url: str = Field(default="http://127.0.0.1:8000", pattern=r"^https?://")
    """The gateway's base URL."""
    api_key: SecretStr | None = None
    """An API key of the gateway (``Authorization: Bearer``); none for an open gateway."""
    timeout_s: float = Field(default=10.0, gt=0.0)
    """Bound on each REST call and on opening the websocket."""
