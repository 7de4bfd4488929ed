"""The chat requests the server accepts (OpenAI's and Ollama's), their images and texts."""

from __future__ import annotations

import base64
import binascii
import io
import re
from collections.abc import Sequence
from typing import Any, Literal

import numpy as np
from PIL import Image, UnidentifiedImageError
from pydantic import BaseModel, ConfigDict, Field

_DATA_URL = re.compile(r"^data:(image/[a-z0-9.+-]+)?(;[^,]*)?;base64,(.*)$", re.IGNORECASE | re.S)
_REQUEST_PREFIX = re.compile(r"^\s*request\s*:\s*", re.IGNORECASE)


class _Open(BaseModel):
    model_config = ConfigDict(extra="allow")


class ImageUrl(_Open):
    """The ``image_url`` object of an image content part."""

    url: str
    detail: str | None = None


class TextPart(_Open):
    """A text content part."""

    type: Literal["text"]
    text: str


class ImagePart(_Open):
    """An image content part."""

    type: Literal["image_url"]
    image_url: ImageUrl


class ChatMessage(_Open):
    """One chat message; content is a string or a list of parts."""

    role: Literal["system", "developer", "user", "assistant", "tool"]
    content: str | list[TextPart | ImagePart] | None = None


class ResponseFormat(_Open):
    """The ``response_format`` field: text, json_object or json_schema."""

    type: Literal["text", "json_object", "json_schema"]
    json_schema: dict[str, Any] | None = None


class ChatCompletionRequest(_Open):
    """The accepted subset of an OpenAI chat-completions request."""

    model: str
    messages: list[ChatMessage] = Field(min_length=1)
    response_format: ResponseFormat | None = None
    temperature: float | None = Field(default=None, ge=0.0, le=2.0)
    top_p: float | None = Field(default=None, ge=0.0, le=1.0)
    max_tokens: int | None = Field(default=None, ge=1)
    max_completion_tokens: int | None = Field(default=None, ge=1)
    n: int | None = Field(default=None, ge=1, le=1)
    stream: bool | None = None
    seed: int | None = None

    @property
    def answer_schema(self) -> dict[str, Any] | None:
        """Return the answer's JSON schema, in whichever server's field it came."""
        extra = self.model_extra or {}
        structured = extra.get("structured_outputs")
        candidates = [
            structured.get("json") if isinstance(structured, dict) else None,
            extra.get("guided_json"),
        ]
        if self.response_format is not None:
            schema = self.response_format.json_schema
            candidates.append(schema.get("schema") if isinstance(schema, dict) else None)
            candidates.append((self.response_format.model_extra or {}).get("schema"))
        return next((c for c in candidates if isinstance(c, dict)), None)

    @property
    def constrained(self) -> bool:
        """Return whether the request holds the answer to JSON (any server's field for it)."""
        extra = self.model_extra or {}
        if extra.get("structured_outputs") or extra.get("guided_json"):
            return True
        return self.response_format is not None and self.response_format.type != "text"


class OllamaMessage(_Open):
    """One message of Ollama's ``/api/chat``: text content and base64 ``images``."""

    role: Literal["system", "user", "assistant", "tool"]
    content: str = ""
    images: list[str] | None = None


class OllamaChatRequest(_Open):
    """The accepted subset of an Ollama ``/api/chat`` request."""

    model: str
    messages: list[OllamaMessage] = Field(min_length=1)
    format: Literal["", "json"] | dict[str, Any] | None = None
    # Ollama streams unless told otherwise.
    stream: bool = True
    options: dict[str, Any] | None = None


class ApiError(Exception):
    """An error answered as an OpenAI-style error body."""

    def __init__(self, status: int, code: str, message: str) -> None:
        super().__init__(message)
        self.status = status
        self.code = code
        self.message = message


def decode_data_url(url: str, max_bytes: int) -> np.ndarray:
    """Decode a base64 JPEG/PNG data URL into an H×W×3 uint8 RGB array."""
    match = _DATA_URL.match(url.strip())
    if match is None:
        raise ApiError(
            400,
            "invalid_image_url",
            "image_url.url must be a data URL (data:image/jpeg;base64,... or image/png); "
            "this server does not fetch remote images",
        )
    return decode_base64_image(match.group(3), max_bytes)


def decode_base64_image(data: str, max_bytes: int) -> np.ndarray:
    """Decode base64 JPEG/PNG bytes (Ollama's ``images`` entry) into an H×W×3 uint8 array."""
    if data.lstrip().startswith("data:"):
        return decode_data_url(data, max_bytes)
    try:
        raw = base64.b64decode(re.sub(r"\s+", "", data), validate=True)
    except (binascii.Error, ValueError) as exc:
        raise ApiError(400, "invalid_image", f"image data is not valid base64: {exc}") from exc
    if len(raw) > max_bytes:
        raise ApiError(400, "image_too_large", f"image is {len(raw)} bytes, limit {max_bytes}")
    try:
        with Image.open(io.BytesIO(raw)) as img:
            if img.format not in ("JPEG", "PNG"):
                raise ApiError(400, "invalid_image", f"image must be JPEG or PNG, got {img.format}")
            rgb = np.asarray(img.convert("RGB"), dtype=np.uint8)
    except (UnidentifiedImageError, OSError, Image.DecompressionBombError) as exc:
        raise ApiError(400, "invalid_image", f"image could not be decoded: {exc}") from exc
    return rgb


def split_user_message(
    request: ChatCompletionRequest, *, needs_image: bool = True
) -> tuple[str | None, str]:
    """Return (image URL, request text) from the last user message (no image: None, unless
    ``needs_image``, which makes it an error)."""
    user = next((m for m in reversed(request.messages) if m.role == "user"), None)
    if user is None:
        raise ApiError(400, "missing_user_message", "messages contain no user message")
    content = user.content
    parts: list[TextPart | ImagePart] = (
        []
        if content is None
        else [TextPart(type="text", text=content)]
        if isinstance(content, str)
        else content
    )
    images = [p.image_url.url for p in parts if isinstance(p, ImagePart)]
    texts = [p.text for p in parts if isinstance(p, TextPart)]
    if not images and needs_image:
        raise ApiError(400, "missing_image", "the last user message has no image_url part")
    return _one_image(images), _request_text(texts)


def split_ollama_message(
    request: OllamaChatRequest, *, needs_image: bool = True
) -> tuple[str | None, str]:
    """Return (base64 image, request text) from the last user message of an Ollama chat
    (no image: as for :func:`split_user_message`)."""
    user = next((m for m in reversed(request.messages) if m.role == "user"), None)
    if user is None:
        raise ApiError(400, "missing_user_message", "messages contain no user message")
    images = user.images or []
    if not images and needs_image:
        raise ApiError(400, "missing_image", "the last user message has no images entry")
    return _one_image(images), _request_text([user.content])


def _one_image(images: Sequence[str]) -> str | None:
    if len(images) > 1:
        raise ApiError(400, "too_many_images", f"expected one image, got {len(images)}")
    return images[0] if images else None


def _request_text(texts: Sequence[str]) -> str:
    text = _REQUEST_PREFIX.sub("", " ".join(t.strip() for t in texts)).strip()
    if not text:
        raise ApiError(400, "missing_text", "the last user message has no request text")
    return text
