"""The HTTP routes: OpenAI's ``/v1`` and Ollama's ``/api``, answered from ground truth."""

from __future__ import annotations

import json
import logging
import math
import time
import uuid
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from datetime import UTC, datetime
from typing import Any

import numpy as np
from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from starlette.exceptions import HTTPException as StarletteHTTPException

from shared.boxes import QWEN_FACTOR, BoxFrame, smart_resize
from sim_robot.core.embedder import get_embedder
from sim_robot.core.ground_truth import FrameHistory, GroundTruthFrame, thumbnail
from sim_robot.vlm_server.answers import answer_json, objects_json
from sim_robot.vlm_server.choice import TargetChooser
from sim_robot.vlm_server.noise import Imperfection
from sim_robot.vlm_server.pick import Pick, in_image_order
from sim_robot.vlm_server.replies import compose_reply, describe_scene
from sim_robot.vlm_server.settings import VlmServerSettings
from sim_robot.vlm_server.tasks import Task, seen, split_options, task_of
from sim_robot.vlm_server.wire import (
    ApiError,
    ChatCompletionRequest,
    OllamaChatRequest,
    TextPart,
    decode_base64_image,
    decode_data_url,
    split_ollama_message,
    split_user_message,
)

log = logging.getLogger(__name__)


def match_frame(histories: Sequence[FrameHistory], rgb: np.ndarray) -> GroundTruthFrame | None:
    """Return the recorded frame ``rgb`` came from, best match across every history."""
    if len(histories) == 1:
        return histories[0].match(rgb)
    thumb = thumbnail(rgb)
    best: GroundTruthFrame | None = None
    best_diff = math.inf
    for history in histories:
        frame = history.match(rgb)
        if frame is None:
            continue
        diff = float(np.abs(frame.thumbnail - thumb).mean())
        if diff < best_diff:
            best, best_diff = frame, diff
    return best


def _is_ollama(request: Request) -> bool:
    return request.url.path.startswith("/api/")


def _error(request: Request, status: int, code: str, message: str) -> JSONResponse:
    """Answer an error in the shape of the API the route belongs to (OpenAI or Ollama)."""
    if _is_ollama(request):
        return JSONResponse(status_code=status, content={"error": message})
    error_type = "not_found_error" if status == 404 else "invalid_request_error"
    return JSONResponse(
        status_code=status,
        content={"error": {"message": message, "type": error_type, "code": code}},
    )


def _image_tokens(height: int, width: int, settings: VlmServerSettings) -> int:
    """Count Qwen2.5-VL's one token per 28×28 patch of the resized image (an approximation)."""
    try:
        h_res, w_res = smart_resize(
            height, width, QWEN_FACTOR, settings.min_pixels, settings.max_pixels
        )
    except ValueError:
        h_res, w_res = height, width  # an aspect ratio only Qwen2.5-VL refuses
    return max(1, h_res // QWEN_FACTOR) * max(1, w_res // QWEN_FACTOR)


@dataclass(frozen=True)
class _Answered:
    content: str
    prompt_tokens: int
    completion_tokens: int


_SYSTEM = ("system", "developer")


def create_app(
    history_for: Callable[[], Sequence[FrameHistory]],
    settings: VlmServerSettings,
    chooser: TargetChooser | None = None,
) -> FastAPI:
    """Build the simulated VLM server answering from the frames ``history_for()`` returns.

    ``chooser`` defaults to one built from ``settings``; pass one to share its label
    embeddings between apps with the same descriptions.
    """
    app = FastAPI(title="langnav simulated VLM server", version="1")
    if chooser is None:
        chooser = TargetChooser(get_embedder, settings)
    imperfection = Imperfection(settings)
    model = settings.served_model
    created = int(time.time())

    @app.exception_handler(RequestValidationError)
    async def _invalid(request: Request, exc: RequestValidationError) -> JSONResponse:
        details = "; ".join(
            f"{'.'.join(str(p) for p in e.get('loc', ()))}: {e.get('msg', '')}"
            for e in exc.errors()
        )
        return _error(request, 400, "invalid_request", f"invalid chat request: {details}")

    @app.exception_handler(StarletteHTTPException)
    async def _http(request: Request, exc: StarletteHTTPException) -> JSONResponse:
        return _error(request, exc.status_code, "http_error", str(exc.detail))

    @app.exception_handler(ApiError)
    async def _api_error(request: Request, exc: ApiError) -> JSONResponse:
        return _error(request, exc.status, exc.code, exc.message)

    def answer(
        task: Task, rgb: np.ndarray | None, text: str, texts: Sequence[str], constrained: bool
    ) -> _Answered:
        """Answer ``text`` (about ``rgb``, unless choosing) from ground truth; ``texts`` are
        all message texts, counted as prompt tokens."""
        started = time.perf_counter()
        prompt_tokens = 0
        if task is Task.CHOOSE:
            request, options = split_options(text)
            index, score = chooser.choose_option(request, options)
            reply = (
                f"You mean the {options[index]}."
                if index is not None
                else "None of the objects listed fits your request."
            )
            result: dict[str, Any] = {"index": index, "reply": reply}
            summary = f"option={index} score={score:.3f}"
        else:
            assert rgb is not None
            frame, box_frame = frame_of(rgb)
            prompt_tokens = _image_tokens(box_frame.height, box_frame.width, settings)
            objects = seen(frame.visible, settings)
            if task is Task.DESCRIBE:
                result = {
                    "reply": describe_scene(in_image_order(objects), frame.width),
                    "objects": objects_json(
                        in_image_order(objects), frame, box_frame, imperfection.offsets
                    ),
                }
                summary = f"{len(objects)} objects"
            else:
                choice = chooser.choose(text, objects, width=frame.width)
                if choice.found and imperfection.missed():
                    choice = replace(choice, objects=(), pick=Pick(None))
                reply = compose_reply(text, choice, frame.width)
                result = answer_json(choice, reply, frame, box_frame, imperfection.offsets)
                summary = (
                    f"target={choice.target} found={choice.found} "
                    f"selected={choice.pick.selected} score={choice.score:.3f}"
                )
        payload = json.dumps(result)
        content = payload if constrained else f"```json\n{payload}\n```"
        embedder = get_embedder()
        prompt_tokens += sum(embedder.count_tokens(t) for t in texts)
        log.info(
            "%s %r -> %s in %.1f ms",
            task.value,
            text,
            summary,
            (time.perf_counter() - started) * 1000.0,
        )
        return _Answered(content, prompt_tokens, embedder.count_tokens(content))

    def frame_of(rgb: np.ndarray) -> tuple[GroundTruthFrame, BoxFrame]:
        """Find the frame ``rgb`` came from, and the box frame of ``rgb`` as received."""
        height, width = rgb.shape[:2]
        try:
            box_frame = BoxFrame(
                settings.convention,
                width,
                height,
                min_pixels=settings.min_pixels,
                max_pixels=settings.max_pixels,
            )
        except ValueError as exc:
            raise ApiError(400, "invalid_image", str(exc)) from exc
        frame = match_frame(history_for(), rgb)
        if frame is None:
            raise ApiError(
                422,
                "image_not_from_simulation",
                "the image is not from a recent simulated frame; this server can only "
                "answer about frames the simulator published",
            )
        return frame, box_frame

    def check_model(name: str, ollama: bool) -> None:
        if name != model:
            message = (
                f'model "{name}" not found, try pulling it first'
                if ollama
                else f"the model `{name}` does not exist"
            )
            raise ApiError(404, "model_not_found", message)

    @app.get("/health")
    def health() -> dict[str, str]:
        """Report that the server is up."""
        return {"status": "ok"}

    @app.get("/v1/models")
    def list_models() -> dict[str, Any]:
        """List the one served model in OpenAI's format."""
        return {
            "object": "list",
            "data": [{"id": model, "object": "model", "created": created, "owned_by": "langnav"}],
        }

    @app.get("/api/tags")
    def list_tags() -> dict[str, Any]:
        """List the one served model in Ollama's format."""
        modified = datetime.fromtimestamp(created, UTC).isoformat().replace("+00:00", "Z")
        return {
            "models": [
                {
                    "name": model,
                    "model": model,
                    "modified_at": modified,
                    "size": 0,
                    "digest": uuid.uuid5(uuid.NAMESPACE_URL, model).hex,
                    "details": {"format": "simulated", "family": settings.convention.value},
                }
            ]
        }

    # Sync endpoints: FastAPI runs them in its thread pool, so decoding and embedding never
    # block the event loop.
    @app.post("/v1/chat/completions")
    def chat_completions(body: ChatCompletionRequest) -> dict[str, Any]:
        """Answer a chat completion from the ground truth of the frame the image came from."""
        check_model(body.model, ollama=False)
        if body.stream:
            raise ApiError(400, "stream_unsupported", "streaming responses are not supported")
        texts = [
            m.content
            if isinstance(m.content, str)
            else " ".join(p.text for p in m.content or [] if isinstance(p, TextPart))
            for m in body.messages
        ]
        system = "\n".join(
            t for m, t in zip(body.messages, texts, strict=True) if m.role in _SYSTEM
        )
        task = task_of(system, body.answer_schema)
        url, text = split_user_message(body, needs_image=task is not Task.CHOOSE)
        rgb = (
            decode_data_url(url, settings.max_image_bytes)
            if url is not None and task is not Task.CHOOSE
            else None
        )
        answered = answer(task, rgb, text, texts, body.constrained)
        return {
            "id": f"chatcmpl-{uuid.uuid4().hex}",
            "object": "chat.completion",
            "created": int(time.time()),
            "model": model,
            "choices": [
                {
                    "index": 0,
                    "message": {"role": "assistant", "content": answered.content},
                    "finish_reason": "stop",
                }
            ],
            "usage": {
                "prompt_tokens": answered.prompt_tokens,
                "completion_tokens": answered.completion_tokens,
                "total_tokens": answered.prompt_tokens + answered.completion_tokens,
            },
        }

    @app.post("/api/chat")
    def ollama_chat(body: OllamaChatRequest) -> dict[str, Any]:
        """Answer an Ollama chat request (``stream: false``) from ground truth."""
        started = time.perf_counter_ns()
        check_model(body.model, ollama=True)
        if body.stream:
            raise ApiError(
                400,
                "stream_unsupported",
                'streaming responses are not supported; send "stream": false',
            )
        system = "\n".join(m.content for m in body.messages if m.role in _SYSTEM)
        task = task_of(system, body.format if isinstance(body.format, dict) else None)
        image, text = split_ollama_message(body, needs_image=task is not Task.CHOOSE)
        rgb = (
            decode_base64_image(image, settings.max_image_bytes)
            if image is not None and task is not Task.CHOOSE
            else None
        )
        answered = answer(task, rgb, text, [m.content for m in body.messages], bool(body.format))
        total_ns = time.perf_counter_ns() - started
        return {
            "model": model,
            "created_at": datetime.now(UTC).isoformat().replace("+00:00", "Z"),
            "message": {"role": "assistant", "content": answered.content},
            "done_reason": "stop",
            "done": True,
            "total_duration": total_ns,
            "load_duration": 0,
            "prompt_eval_count": answered.prompt_tokens,
            "prompt_eval_duration": total_ns // 2,
            "eval_count": answered.completion_tokens,
            "eval_duration": total_ns - total_ns // 2,
        }

    return app
