"""Response bodies in each server's and family's documented format, served over real HTTP.

The target in every case is the box (160, 120)-(320, 360) of a 640×480 frame, plus for some a
second instance at (480, 240)-(560, 400), written the way each model family writes boxes.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from typing import Any

import numpy as np
import pytest

from tooling.fake_vlm import FakeVlmServer
from vlm.adapters.vlm_client import VlmClient
from vlm.config import VlmSettings

FRAME = np.random.default_rng(11).integers(0, 256, size=(480, 640, 3), dtype=np.uint8)
FIRST = (160.0, 120.0, 320.0, 360.0)
SECOND = (480.0, 240.0, 560.0, 400.0)


def openai_completion(content: str, model: str, **extra: Any) -> dict[str, Any]:
    message: dict[str, Any] = {"role": "assistant", "content": content}
    message.update(extra.pop("message_extra", {}))
    return {
        "id": "chatcmpl-9b1c",
        "object": "chat.completion",
        "created": 1746000000,
        "model": model,
        "choices": [{"index": 0, "message": message, "finish_reason": "stop", "logprobs": None}],
        "usage": {"prompt_tokens": 512, "completion_tokens": 48, "total_tokens": 560},
        **extra,
    }


@dataclass(frozen=True)
class Case:
    """One server and model: settings, the endpoint hit, the body it answers and the result."""

    settings: dict[str, Any]
    path: str
    response: dict[str, Any]
    target: str
    boxes: tuple[tuple[float, float, float, float], ...]
    reply: str | None = None


QWEN25_LIST = (
    '```json\n[\n\t{"bbox_2d": [161, 119, 322, 357], "label": "chair"},\n'
    '\t{"bbox_2d": [483, 238, 564, 397], "label": "chair"}\n]\n```'
)
QWEN3_OBJECT = json.dumps(
    {
        "target": "mailbox",
        "found": True,
        "reply": "You can send the letter by placing it in the mailbox.",
        "objects": [{"bbox_2d": [250, 250, 500, 750], "label": "mailbox"}],
    }
)

CASES = {
    # vLLM serving Qwen2.5-VL, answering in the model's raw grounding form (pixels of 644x476).
    "vllm-qwen2.5": Case(
        {"backend": "vllm", "model": "Qwen/Qwen2.5-VL-7B-Instruct"},
        "/v1/chat/completions",
        openai_completion(
            QWEN25_LIST,
            "Qwen/Qwen2.5-VL-7B-Instruct",
            prompt_logprobs=None,
            kv_transfer_params=None,
            message_extra={"reasoning_content": None, "tool_calls": []},
        ),
        "chair",
        (FIRST, (480.0, 240.0, 560.4, 400.3)),
    ),
    # vLLM serving Qwen3-VL Thinking with a reasoning parser: the thinking is set apart.
    "vllm-qwen3": Case(
        {"backend": "vllm", "model": "Qwen/Qwen3-VL-8B-Thinking"},
        "/v1/chat/completions",
        openai_completion(
            QWEN3_OBJECT,
            "Qwen/Qwen3-VL-8B-Thinking",
            message_extra={"reasoning_content": "A letter goes into a mailbox."},
        ),
        "mailbox",
        (FIRST,),
        "You can send the letter by placing it in the mailbox.",
    ),
    # llama.cpp's server, schema-constrained: bare JSON, plus its timings.
    "llamacpp-qwen3": Case(
        {"backend": "llamacpp", "model": "Qwen3-VL-8B-Instruct-Q4_K_M.gguf"},
        "/v1/chat/completions",
        openai_completion(
            QWEN3_OBJECT,
            "Qwen3-VL-8B-Instruct-Q4_K_M.gguf",
            system_fingerprint="b6500-3f0c2b7a",
            timings={"prompt_n": 512, "prompt_ms": 820.5, "predicted_n": 48, "predicted_ms": 960},
        ),
        "mailbox",
        (FIRST,),
        "You can send the letter by placing it in the mailbox.",
    ),
    # LM Studio with a Qwen2.5-VL GGUF, in a thinking-free ```json fence.
    "lmstudio-qwen2.5": Case(
        {"backend": "lmstudio", "model": "qwen2.5-vl-7b-instruct"},
        "/v1/chat/completions",
        openai_completion(
            "```json\n"
            '{"target": "person", "found": true, "reply": "I have located the person.", '
            '"objects": [{"bbox_2d": [161, 119, 322, 357], "label": "person"}]}\n```',
            "qwen2.5-vl-7b-instruct",
            stats={},
            system_fingerprint="qwen2.5-vl-7b-instruct",
        ),
        "person",
        (FIRST,),
        "I have located the person.",
    ),
    # Ollama's native /api/chat, format-constrained.
    "ollama-qwen2.5": Case(
        {"backend": "ollama", "model": "qwen2.5vl:7b"},
        "/api/chat",
        {
            "model": "qwen2.5vl:7b",
            "created_at": "2025-05-01T10:00:00.123456789Z",
            "message": {
                "role": "assistant",
                "content": '{"target": "chair", "found": true, "reply": "You can sit on the '
                'chair.", "objects": [{"bbox_2d": [161, 119, 322, 357], "label": "chair"}, '
                '{"bbox_2d": [483, 238, 564, 397], "label": "chair"}]}',
            },
            "done_reason": "stop",
            "done": True,
            "total_duration": 4883583458,
            "load_duration": 1334875,
            "prompt_eval_count": 520,
            "prompt_eval_duration": 342546000,
            "eval_count": 60,
            "eval_duration": 4535599000,
        },
        "chair",
        (FIRST, (480.0, 240.0, 560.4, 400.3)),
        "You can sit on the chair.",
    ),
    # Gemini's OpenAI-compatible endpoint, answering as its docs show: box_2d, y first.
    "gemini": Case(
        {"model": "gemini-2.5-flash"},
        "/v1/chat/completions",
        openai_completion(
            '```json\n[\n  {"box_2d": [250, 250, 750, 500], "label": "bus stop"},\n'
            '  {"box_2d": [500, 750, 833, 875], "label": "bus stop"}\n]\n```',
            "gemini-2.5-flash",
        ),
        "bus stop",
        (FIRST, (480.0, 240.0, 560.0, 399.84)),
    ),
    # InternVL3 (e.g. behind lmdeploy or vLLM): its <ref>/<box> notation, 0-1000.
    "internvl": Case(
        {"model": "OpenGVLab/InternVL3-8B"},
        "/v1/chat/completions",
        openai_completion(
            "Target: chair\nReply: You can sit on the chair.\n"
            "<ref>chair</ref><box>[[250, 250, 500, 750], [750, 500, 875, 833]]</box>",
            "OpenGVLab/InternVL3-8B",
        ),
        "chair",
        (FIRST, (480.0, 240.0, 560.0, 399.84)),
        "You can sit on the chair.",
    ),
    # OpenAI itself with a generic model: fractions of the image.
    "openai-generic": Case(
        {"model": "gpt-4o"},
        "/v1/chat/completions",
        openai_completion(
            '{"target": "microwave", "found": true, "reply": "You can heat up your food in the '
            'microwave.", "objects": [{"bbox_2d": [0.25, 0.25, 0.5, 0.75], "label": "microwave"}]}',
            "gpt-4o-2024-08-06",
            service_tier="default",
            system_fingerprint="fp_50cad350e4",
            message_extra={"refusal": None, "annotations": []},
        ),
        "microwave",
        (FIRST,),
        "You can heat up your food in the microwave.",
    ),
}


@pytest.mark.parametrize("case", CASES.values(), ids=CASES.keys())
def test_documented_responses(vlm_server: FakeVlmServer, case: Case) -> None:
    vlm_server.raw_body = json.dumps(case.response).encode()
    settings = VlmSettings(
        base_url=vlm_server.root_url if case.path == "/api/chat" else vlm_server.base_url,
        **case.settings,
    )
    with VlmClient(settings) as client:
        result = client.locate(FRAME, "Take me there")
    assert vlm_server.paths == [case.path]
    assert result.found and result.target == case.target
    assert result.model == case.response["model"]
    got = [(d.bbox.x_min, d.bbox.y_min, d.bbox.x_max, d.bbox.y_max) for d in result.detections]
    assert len(got) == len(case.boxes)
    for box, expected in zip(got, case.boxes, strict=True):
        assert box == pytest.approx(expected, abs=0.5)
    assert result.reply == (case.reply or f"I have located the {case.target}.")
