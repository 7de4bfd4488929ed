"""Settings of the VLM proxy (environment prefix ``LANGNAV_VLM_``)."""

from __future__ import annotations

from typing import Any, Self

from pydantic import Field, SecretStr, model_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

from shared.boxes import QWEN_MAX_PIXELS, QWEN_MIN_PIXELS, BoxConvention
from shared.settings import ZenohSettings, default_instance
from vlm.backends import Backend
from vlm.core import CallConfig, ImageFormat
from vlm.prompts import ModelFamily, guess_family


class VlmSettings(BaseSettings):
    """Where the VLM server is, what it runs and how the proxy talks to it."""

    model_config = SettingsConfigDict(env_prefix="LANGNAV_VLM_", extra="forbid")

    backend: Backend = Backend.OPENAI
    """Kind of server: openai (any OpenAI-compatible one), vllm, llamacpp, lmstudio, ollama."""
    base_url: str = ""
    """API root; empty means the backend's default. For ollama, the server root (``/v1`` cut)."""
    model: str = "qwen2.5-vl-7b-instruct"
    """Model name sent in each request."""
    family: ModelFamily | None = None
    """Prompt and answer form; unset means guessed from ``model``."""
    convention: BoxConvention | None = None
    """How the model writes boxes; unset means the family's convention."""
    api_key: SecretStr | None = Field(default=None, min_length=1)
    """Sent as ``Authorization: Bearer <key>`` when set."""
    timeout_s: float = Field(default=30.0, gt=0)
    """HTTP timeout of each phase of a call: send, wait for the answer, each read."""
    connect_timeout_s: float = Field(default=5.0, gt=0)
    """HTTP connect timeout (a down server fails fast, then is retried)."""
    max_retries: int = Field(default=2, ge=0, le=10)
    """Further attempts after a connect error, an HTTP 5xx (but 501) or 429."""
    retry_backoff_s: float = Field(default=0.5, ge=0)
    """First retry delay; doubled per attempt, jittered down to half, capped."""
    retry_backoff_max_s: float = Field(default=8.0, ge=0)
    """Longest delay between attempts, also the cap on a server's ``Retry-After``."""
    retry_window_s: float = Field(default=20.0, ge=0)
    """No retry starts later than this after the locate began: a server that fails slowly is
    given up on with its own error, not at the deadline."""
    deadline_s: float = Field(default=50.0, gt=0)
    """Every locate is answered within this (waiting for a slot, every attempt and delay
    included): keep it below the coordinator's ``vlm_timeout_s`` (60 s by default), so its
    wait never ends before the answer."""
    max_in_flight: int = Field(default=4, ge=1)
    """How many VLM calls may be under way at once; further requests wait for a slot."""
    queue_timeout_s: float = Field(default=10.0, ge=0)
    """How long a request waits for a free slot before it is answered ``busy``."""
    image_format: ImageFormat = ImageFormat.JPEG
    jpeg_quality: int = Field(default=90, ge=1, le=100)
    min_pixels: int = Field(default=QWEN_MIN_PIXELS, gt=0)
    """smart_resize lower bound the server applies (``qwen2.5`` convention only)."""
    max_pixels: int = Field(default=QWEN_MAX_PIXELS, gt=0)
    """smart_resize upper bound the server applies (``qwen2.5`` convention only)."""
    max_tokens: int = Field(default=512, ge=16)
    structured_output: bool = True
    """Ask the server to hold the answer to its JSON schema; off for servers that reject it."""
    extra_body: dict[str, Any] = Field(default_factory=dict)
    """Merged into every request body (one level deep), e.g. ``{"options": {"num_ctx": 8192}}``."""
    instance: str = Field(default_factory=default_instance, pattern=r"^[A-Za-z0-9_.-]+$")
    """Liveliness token instance name."""
    log_level: str = "INFO"
    zenoh: ZenohSettings = Field(default_factory=ZenohSettings)

    @model_validator(mode="after")
    def _consistent(self) -> Self:
        url = (self.base_url or self.backend.default_base_url).rstrip("/")
        if not url.startswith(("http://", "https://")):
            raise ValueError(f"base_url must be an http(s) URL, got {self.base_url!r}")
        if self.backend is Backend.OLLAMA and url.endswith("/v1"):
            url = url.removesuffix("/v1")  # the OpenAI-compatible root; /api/chat is beside it
        self.base_url = url
        if self.min_pixels > self.max_pixels:
            raise ValueError(f"min_pixels {self.min_pixels} exceeds max_pixels {self.max_pixels}")
        if self.retry_backoff_s > self.retry_backoff_max_s:
            raise ValueError("retry_backoff_s must not exceed retry_backoff_max_s")
        return self

    @property
    def effective_family(self) -> ModelFamily:
        """Return the configured family, or the one guessed from the model name."""
        return self.family if self.family is not None else guess_family(self.model)

    @property
    def effective_convention(self) -> BoxConvention:
        """Return the configured convention, or the family's."""
        if self.convention is not None:
            return self.convention
        return self.effective_family.default_convention

    @property
    def chat_url(self) -> str:
        """Return the URL every locate call is posted to."""
        return f"{self.base_url}{self.backend.path}"

    def call_config(self) -> CallConfig:
        """Return the part of the settings that shapes each call."""
        return CallConfig(
            backend=self.backend,
            model=self.model,
            family=self.effective_family,
            convention=self.effective_convention,
            min_pixels=self.min_pixels,
            max_pixels=self.max_pixels,
            image_format=self.image_format,
            jpeg_quality=self.jpeg_quality,
            max_tokens=self.max_tokens,
            structured_output=self.structured_output,
            extra_body=dict(self.extra_body),
        )
