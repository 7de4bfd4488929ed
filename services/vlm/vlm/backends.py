"""Request bodies and response reading per VLM server (pure: dicts in, dicts out).

| backend    | endpoint                  | answer held to its JSON schema by                   |
| ---------- | ------------------------- | --------------------------------------------------- |
| `openai`   | `{base}/chat/completions` | `response_format: {type: json_schema, json_schema}` |
| `lmstudio` | `{base}/chat/completions` | `response_format: {type: json_schema, json_schema}` |
| `vllm`     | `{base}/chat/completions` | `structured_outputs: {json: schema}` (vLLM 0.10.2+) |
| `llamacpp` | `{base}/chat/completions` | `response_format: {type: json_object, schema}`      |
| `ollama`   | `{base}/api/chat`         | `format: schema` (and `images`, `stream`, `options`) |

The OpenAI-compatible servers get the image as an ``image_url`` content part holding a base64
data URL; Ollama's native API gets the bare base64 in the user message's ``images``.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from enum import StrEnum
from typing import Any

from shared.messages import ErrorCode
from vlm.errors import VlmError, quote


class Backend(StrEnum):
    """The kind of VLM server, which decides the endpoint and the structured-output field."""

    OPENAI = "openai"
    VLLM = "vllm"
    LLAMACPP = "llamacpp"
    LMSTUDIO = "lmstudio"
    OLLAMA = "ollama"

    @property
    def default_base_url(self) -> str:
        """Return the URL a default install of the server listens on."""
        return _DEFAULT_BASE_URLS[self]

    @property
    def path(self) -> str:
        """Return the chat endpoint, relative to the base URL."""
        return "/api/chat" if self is Backend.OLLAMA else "/chat/completions"


_DEFAULT_BASE_URLS = {
    # "openai" is any OpenAI-compatible server; the default one is the simulator's.
    Backend.OPENAI: "http://127.0.0.1:8001/v1",
    Backend.VLLM: "http://127.0.0.1:8000/v1",
    Backend.LLAMACPP: "http://127.0.0.1:8080/v1",
    Backend.LMSTUDIO: "http://127.0.0.1:1234/v1",
    Backend.OLLAMA: "http://127.0.0.1:11434",
}
SCHEMA_NAME = "locate_answer"


@dataclass(frozen=True)
class ChatRequest:
    """What to ask, independent of the server's wire format."""

    model: str
    system: str
    text: str
    image_b64: str | None
    """The image's base64 (None: a text-only call); ``core`` passes a random token, replaced
    after serializing."""
    image_mime: str
    max_tokens: int
    schema: dict[str, Any] | None
    """The answer's JSON schema when the server should enforce it, else None."""
    schema_name: str = SCHEMA_NAME


def build_body(
    backend: Backend, request: ChatRequest, extra: dict[str, Any] | None = None
) -> dict[str, Any]:
    """Build the request body ``backend`` expects, with ``extra`` merged in one level deep."""
    if backend is Backend.OLLAMA:
        body: dict[str, Any] = {
            "model": request.model,
            "messages": [
                {"role": "system", "content": request.system},
                {"role": "user", "content": request.text}
                | ({"images": [request.image_b64]} if request.image_b64 is not None else {}),
            ],
            "stream": False,
            "options": {"temperature": 0.0, "num_predict": request.max_tokens},
        }
        if request.schema is not None:
            body["format"] = request.schema
    else:
        parts: list[dict[str, Any]] = [{"type": "text", "text": request.text}]
        if request.image_b64 is not None:
            url = f"data:{request.image_mime};base64,{request.image_b64}"
            parts.insert(0, {"type": "image_url", "image_url": {"url": url}})
        body = {
            "model": request.model,
            "messages": [
                {"role": "system", "content": request.system},
                {"role": "user", "content": parts},
            ],
            "temperature": 0.0,
            "max_tokens": request.max_tokens,
        }
        if request.schema is not None:
            body.update(_structured_output(backend, request.schema, request.schema_name))
    for key, value in (extra or {}).items():
        if isinstance(value, dict) and isinstance(body.get(key), dict):
            body[key] = {**body[key], **value}
        else:
            body[key] = value
    return body


def _structured_output(backend: Backend, schema: dict[str, Any], name: str) -> dict[str, Any]:
    if backend is Backend.VLLM:
        return {"structured_outputs": {"json": schema}}
    if backend is Backend.LLAMACPP:
        # The form llama.cpp's server has accepted longest; it compiles the schema to a grammar.
        return {"response_format": {"type": "json_object", "schema": schema}}
    return {
        "response_format": {
            "type": "json_schema",
            "json_schema": {"name": name, "strict": True, "schema": schema},
        }
    }


@dataclass(frozen=True)
class Completion:
    """The answer text of a response, the model that wrote it and whether it was cut short."""

    content: str
    model: str | None
    truncated: bool


def read_completion(backend: Backend, data: Any) -> Completion:
    """Return the answer of a chat response; raise VLM_BAD_ANSWER when it has none."""
    try:
        return _read_completion(backend, data)
    except RecursionError:
        # json.loads takes nesting a little shallower than the recursion limit; quoting it
        # here (json.dumps, str) runs deeper in the stack and does not.
        raise VlmError(
            ErrorCode.VLM_BAD_ANSWER, "VLM server response is nested too deeply to read"
        ) from None


def _read_completion(backend: Backend, data: Any) -> Completion:
    if isinstance(data, dict) and "error" in data:
        error = data["error"]
        detail = error.get("message", error) if isinstance(error, dict) else error
        raise VlmError(ErrorCode.VLM_BAD_ANSWER, f"VLM server reported an error: {detail}")
    if backend is Backend.OLLAMA:
        where = "message.content"
        try:
            content = data["message"]["content"]
        except (KeyError, IndexError, TypeError):
            content = None
        truncated = isinstance(data, dict) and data.get("done_reason") == "length"
    else:
        where = "choices[0].message.content"
        try:
            choice = data["choices"][0]
            content = choice["message"]["content"]
        except (KeyError, IndexError, TypeError):
            content = None
            choice = {}
        truncated = isinstance(choice, dict) and choice.get("finish_reason") == "length"
        if isinstance(content, list):
            # Some servers return content parts even for plain text.
            content = "".join(
                str(part.get("text", "")) for part in content if isinstance(part, dict)
            )
    if content is None:
        raise VlmError(
            ErrorCode.VLM_BAD_ANSWER,
            f"VLM server response has no {where}: {quote(json.dumps(data))}",
        )
    if not isinstance(content, str) or not content.strip():
        raise VlmError(ErrorCode.VLM_BAD_ANSWER, "VLM answer is empty")
    model = data.get("model") if isinstance(data, dict) else None
    return Completion(
        content=content,
        model=model if isinstance(model, str) and model else None,
        truncated=truncated,
    )
