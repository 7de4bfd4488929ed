"""Settings of the gateway service (``LANGNAV_GATEWAY_…``)."""

from __future__ import annotations

import re
from typing import Self

from pydantic import Field, SecretStr, model_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

from gateway.core.access import is_loopback
from gateway.core.inputs import ID_PATTERN
from shared.messages import MAX_TEXT_LENGTH
from shared.settings import RobotConfig, ZenohSettings, default_robots

DEFAULT_KEY_NAME = "default"
"""The client name of the single ``API_KEY``."""


class GatewaySettings(BaseSettings):
    """How the gateway listens, whom it lets in, what it accepts, how long it waits."""

    model_config = SettingsConfigDict(env_prefix="LANGNAV_GATEWAY_", extra="forbid")

    host: str = "127.0.0.1"
    """Interface uvicorn binds to; anything but a loopback address needs an API key."""
    port: int = Field(default=8000, ge=0, le=65535)
    """TCP port uvicorn binds to."""
    api_key: SecretStr | None = Field(default=None, min_length=1)
    """One API key (client name ``default``); clients send ``Authorization: Bearer <key>``."""
    api_keys: dict[str, SecretStr] = Field(default_factory=dict)
    """Named API keys, one per client (``{"ops": "<key>", "app": "<key>"}``): the name shows
    in the logs and keys the client's rate limit; removing an entry revokes that key."""
    allowed_origins: list[str] = Field(default_factory=list)
    """Web origins (``https://ops.example:8443``) besides the gateway's own that may open the
    chat websocket and call the API from a browser (CORS). Empty: same origin only."""
    submit_rate_per_s: float = Field(default=1.0, gt=0.0)
    """Sustained submissions a second allowed per client (key name, else address); 429 beyond."""
    submit_burst: int = Field(default=10, ge=1)
    """Submissions a client may send at once before ``submit_rate_per_s`` applies."""
    auth_timeout_s: float = Field(default=10.0, gt=0.0)
    """How long a chat websocket without an ``Authorization`` header has to send its auth
    frame when keys are configured."""
    query_timeout_s: float = Field(default=5.0, gt=0.0)
    """Bound on every query to the coordinator."""
    max_text_length: int = Field(default=MAX_TEXT_LENGTH, ge=1, le=MAX_TEXT_LENGTH)
    """Longest request text accepted (characters, after stripping whitespace)."""
    max_body_bytes: int = Field(default=16 * 1024, ge=1)
    """Largest HTTP request body and websocket frame accepted (413 / error frame beyond)."""
    ws_idle_timeout_s: float = Field(default=600.0, gt=0.0)
    """Close a chat websocket (code 4408) after this long without a client frame while none of
    its requests is in flight."""
    event_check_s: float = Field(default=5.0, gt=0.0)
    """While following a request on a websocket: when no next event arrives for this long, fetch
    the request record to fill gaps (a lost event) or notice that the request ended."""
    record_retry_s: float = Field(default=300.0, gt=0.0)
    """How long a followed request's record may stay out of reach (no coordinator, router down)
    before the socket gets an error frame for it; meanwhile it is asked every ``event_check_s``."""
    example_requests: list[str] = Field(default_factory=list, max_length=10)
    """Requests the chat page's welcome text suggests (the launcher sets the simulated world's
    case prompts, JSON list); empty: no example."""
    robots: list[RobotConfig] = Field(default_factory=default_robots)
    """The robots whose camera, map and path the chat page shows (their bridge keys)."""
    view_idle_s: float = Field(default=15.0, gt=0.0)
    """Drop the subscription to a robot's camera, map or path this long after a page last
    asked for it: a gateway nobody watches receives no frames."""
    plan_max_age_s: float = Field(default=5.0, gt=0.0)
    """Show a robot's planned path while it is at most this old (Nav2 re-plans every second
    while it drives)."""
    log_level: str = "INFO"
    zenoh: ZenohSettings = Field(default_factory=ZenohSettings)

    @model_validator(mode="after")
    def _closed_by_default(self) -> Self:
        for name in self.api_keys:
            if not re.fullmatch(ID_PATTERN, name):
                raise ValueError(f"API key name {name!r} does not match {ID_PATTERN}")
        if self.api_key is not None and DEFAULT_KEY_NAME in self.api_keys:
            raise ValueError(f"api_keys names {DEFAULT_KEY_NAME!r}, which api_key already is")
        secrets = [key.get_secret_value() for key in self.keys().values()]
        if any(not key.strip() for key in secrets):
            raise ValueError("an API key is empty")
        if len(set(secrets)) != len(secrets):
            raise ValueError("two API keys are the same: each client needs its own")
        if not secrets and not is_loopback(self.host):
            raise ValueError(
                f"refusing to listen on {self.host!r} without an API key: anyone who reaches "
                "it could drive the robots. Set LANGNAV_GATEWAY_API_KEY (or _API_KEYS), or "
                "bind a loopback address such as 127.0.0.1"
            )
        return self

    def keys(self) -> dict[str, SecretStr]:
        """Return every configured key by client name (empty: the API is open)."""
        named = dict(self.api_keys)
        if self.api_key is not None:
            named[DEFAULT_KEY_NAME] = self.api_key
        return named
