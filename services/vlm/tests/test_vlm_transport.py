"""The VLM client through a ``MockTransport``: its own rules (retries, errors) with no socket."""

from __future__ import annotations

import json
from typing import Any

import numpy as np
import pytest

from shared.messages import ErrorCode, LocateResult
from vlm.adapters.abort import Abort, AbortReason
from vlm.adapters.http_pool import ConnectFailed, HttpResponse, ReadTimeout
from vlm.adapters.transport import MockTransport, response
from vlm.adapters.vlm_client import VlmClient
from vlm.config import VlmSettings
from vlm.errors import VlmError

FRAME = np.full((480, 640, 3), 90, dtype=np.uint8)
ANSWER = json.dumps(
    {
        "target": "mailbox",
        "found": True,
        "reply": "The mailbox is ahead.",
        "objects": [{"bbox_2d": [322, 238, 644, 476], "label": "mailbox"}],
    }
)
SETTINGS = VlmSettings(retry_backoff_s=0.01, retry_backoff_max_s=0.05)


def completion(content: str) -> HttpResponse:
    """A 200 OpenAI chat.completion carrying ``content``."""
    body = {
        "model": "qwen2.5-vl-7b-instruct",
        "choices": [{"message": {"role": "assistant", "content": content}}],
    }
    return response(200, json.dumps(body).encode(), {"Content-Type": "application/json"})


def scripted(*steps: HttpResponse | Exception) -> tuple[MockTransport, list[dict[str, Any]]]:
    """A transport that answers (or raises) ``steps`` in turn, and the bodies it was sent."""
    bodies: list[dict[str, Any]] = []
    pending = list(steps)

    def handler(body: bytes) -> HttpResponse:
        bodies.append(json.loads(body))
        step = pending.pop(0)
        if isinstance(step, Exception):
            raise step
        return step

    return MockTransport(handler), bodies


def locate(transport: MockTransport, abort: Abort | None = None) -> LocateResult:
    with VlmClient(SETTINGS, transport) as client:
        return client.locate(FRAME, "I need to send a letter", abort=abort)


def test_a_locate_goes_through_the_transport() -> None:
    transport, bodies = scripted(completion(ANSWER))
    result = locate(transport)
    assert result.found and result.target == "mailbox"
    assert bodies[0]["messages"][1]["content"][1]["text"] == "Request: I need to send a letter"
    assert transport.closed  # closing the client closes its transport


def test_failures_worth_a_retry_are_retried() -> None:
    transport, bodies = scripted(
        ConnectFailed("connection refused"),
        response(503, b'{"error": "overloaded"}', {"Retry-After": "0"}),
        completion(ANSWER),
    )
    assert locate(transport).found
    assert len(bodies) == 3 and bodies[0] == bodies[2]


def test_the_last_failure_is_reported_with_the_attempts() -> None:
    transport, bodies = scripted(*[response(500, b'{"error": "CUDA out of memory"}')] * 3)
    with pytest.raises(VlmError) as info:
        locate(transport)
    assert info.value.code is ErrorCode.VLM_UNAVAILABLE
    assert info.value.message == (
        "VLM server answered HTTP 500: CUDA out of memory (after 3 attempts)"
    )
    assert len(bodies) == 3


def test_a_read_timeout_is_vlm_timeout_and_not_retried() -> None:
    transport, bodies = scripted(ReadTimeout("no answer"), completion(ANSWER))
    with pytest.raises(VlmError, match="did not answer within") as info:
        locate(transport)
    assert info.value.code is ErrorCode.VLM_TIMEOUT
    assert len(bodies) == 1


def test_a_non_json_answer_is_a_bad_answer() -> None:
    transport, _ = scripted(response(200, b"<html>gateway error</html>"))
    with pytest.raises(VlmError, match="non-JSON response") as info:
        locate(transport)
    assert info.value.code is ErrorCode.VLM_BAD_ANSWER


def test_a_call_cancelled_before_it_starts_posts_nothing() -> None:
    transport, bodies = scripted(completion(ANSWER))
    abort = Abort()
    abort.fire(AbortReason.CANCELED)
    with pytest.raises(VlmError) as info:
        locate(transport, abort)
    assert info.value.code is ErrorCode.INTERRUPTED
    assert bodies == []
