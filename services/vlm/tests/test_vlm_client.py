"""The HTTP client against a real HTTP server on 127.0.0.1: calls, errors, retries, limits."""

from __future__ import annotations

import json
import logging
import re
import threading
import time
from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor
from typing import Any

import numpy as np
import pytest

from shared.messages import ErrorCode, LocateResult
from tooling.fake_vlm import FakeVlmServer
from vlm.adapters.abort import Abort, AbortReason
from vlm.adapters.vlm_client import VlmClient
from vlm.config import VlmSettings
from vlm.errors import VlmError

FRAME = np.random.default_rng(7).integers(0, 256, size=(480, 640, 3), dtype=np.uint8)
MAILBOX_ANSWER = (
    "```json\n"
    + json.dumps(
        {
            "target": "mailbox",
            "found": True,
            "reply": "You can send the letter by placing it in the mailbox.",
            "objects": [{"bbox_2d": [322, 238, 644, 476], "label": "mailbox"}],
        }
    )
    + "\n```"
)
Failure = tuple[int, bytes, dict[str, str]]


def settings_for(base_url: str, **overrides: Any) -> VlmSettings:
    # Short backoff: the tests count attempts, they do not wait for them.
    values: dict[str, Any] = {"retry_backoff_s": 0.01, "retry_backoff_max_s": 0.05}
    return VlmSettings(base_url=base_url, **{**values, **overrides})


@pytest.fixture
def client(vlm_server: FakeVlmServer) -> Iterator[VlmClient]:
    with VlmClient(settings_for(vlm_server.base_url)) as c:
        yield c


def test_locate_posts_one_request_and_maps_the_box(
    vlm_server: FakeVlmServer, client: VlmClient
) -> None:
    vlm_server.content = MAILBOX_ANSWER
    result = client.locate(FRAME, "I need to send a letter")

    assert isinstance(result, LocateResult)
    assert result.found and result.target == "mailbox"
    assert result.reply == "You can send the letter by placing it in the mailbox."
    box = result.detections[0].bbox
    # 322 * 640/644 = 320, 238 * 480/476 = 240, and the far corner is the image corner.
    assert (box.x_min, box.y_min, box.x_max, box.y_max) == pytest.approx((320, 240, 640, 480))
    assert result.model == "qwen2.5-vl-7b-instruct"
    assert result.server_time_s > 0
    assert vlm_server.paths == ["/v1/chat/completions"]
    body = vlm_server.requests[0]
    assert body["messages"][1]["content"][1]["text"] == "Request: I need to send a letter"
    headers = {k.lower(): v for k, v in vlm_server.headers[0].items()}
    assert headers["content-type"] == "application/json"
    assert "authorization" not in headers


def test_api_key_is_sent_as_bearer(vlm_server: FakeVlmServer) -> None:
    settings = settings_for(vlm_server.base_url + "/", api_key="sk-test-123")
    with VlmClient(settings) as c:
        c.locate(FRAME, "Reach the person")
    headers = {k.lower(): v for k, v in vlm_server.headers[0].items()}
    assert headers["authorization"] == "Bearer sk-test-123"
    assert headers["user-agent"].startswith("langnav-vlm/")
    assert "sk-test-123" not in repr(settings)


def test_ollama_backend_posts_to_api_chat(vlm_server: FakeVlmServer) -> None:
    ollama = {
        "model": "qwen2.5vl:7b",
        "created_at": "2025-05-01T10:00:00.000000Z",
        "message": {"role": "assistant", "content": MAILBOX_ANSWER},
        "done": True,
        "done_reason": "stop",
    }
    vlm_server.raw_body = json.dumps(ollama).encode()
    settings = settings_for(vlm_server.base_url, backend="ollama", model="qwen2.5vl:7b")
    with VlmClient(settings) as c:
        result = c.locate(FRAME, "I need to send a letter")
    assert vlm_server.paths == ["/api/chat"]
    assert vlm_server.requests[0]["stream"] is False
    assert result.found and result.model == "qwen2.5vl:7b"
    assert result.detections[0].bbox.x_min == pytest.approx(320.0)


def test_not_found_answer(vlm_server: FakeVlmServer, client: VlmClient) -> None:
    vlm_server.content = (
        '{"target": "bus stop", "found": false, '
        '"reply": "The bus stop is not visible from here.", "objects": []}'
    )
    result = client.locate(FRAME, "Find a bus stop")
    assert result.found is False and result.detections == []
    assert result.reply == "The bus stop is not visible from here."


# ---------------------------------------------------------------- retries


def test_http_500_is_retried_then_reported_with_status_and_message(
    vlm_server: FakeVlmServer, client: VlmClient
) -> None:
    vlm_server.status = 500
    vlm_server.raw_body = b'{"error": "CUDA out of memory"}'
    with pytest.raises(VlmError) as info:
        client.locate(FRAME, "Reach the person")
    assert info.value.code is ErrorCode.VLM_UNAVAILABLE
    assert info.value.message == (
        "VLM server answered HTTP 500: CUDA out of memory (after 3 attempts)"
    )
    assert len(vlm_server.requests) == 3
    # The same body each time.
    assert vlm_server.requests[0] == vlm_server.requests[2]


@pytest.mark.parametrize(
    "failure",
    [
        (503, b'{"error": {"message": "overloaded", "type": "server_error"}}', {}),
        (502, b"<html>bad gateway</html>", {}),
        (429, b'{"object": "error", "message": "rate limited"}', {}),
        (0, b"", {}),  # connection closed without a response
    ],
    ids=["503", "502", "429", "dropped"],
)
def test_retryable_failures_are_retried(
    vlm_server: FakeVlmServer, client: VlmClient, failure: Failure
) -> None:
    vlm_server.queue(*failure)
    vlm_server.queue(*failure)
    vlm_server.queue_completion(MAILBOX_ANSWER)
    assert client.locate(FRAME, "I need to send a letter").found
    assert len(vlm_server.requests) == 3


@pytest.mark.parametrize(
    ("status", "body", "message"),
    [
        (400, b'{"error": {"message": "image too large", "code": 400}}', "image too large"),
        (404, b'{"error": "model not found"}', "model not found"),
        (401, b"", "Unauthorized"),
        (501, b"not here", "not here"),
    ],
)
def test_client_errors_are_not_retried(
    vlm_server: FakeVlmServer, client: VlmClient, status: int, body: bytes, message: str
) -> None:
    vlm_server.queue(status, body)
    vlm_server.queue_completion(MAILBOX_ANSWER)
    with pytest.raises(VlmError) as info:
        client.locate(FRAME, "Reach the person")
    assert info.value.code is ErrorCode.VLM_UNAVAILABLE
    assert info.value.message == f"VLM server answered HTTP {status}: {message}"
    assert len(vlm_server.requests) == 1


def test_retry_after_is_honoured_within_the_cap(vlm_server: FakeVlmServer) -> None:
    vlm_server.queue(429, b"slow down", {"Retry-After": "30"})
    vlm_server.queue_completion(MAILBOX_ANSWER)
    settings = settings_for(vlm_server.base_url, retry_backoff_max_s=0.3)
    with VlmClient(settings) as c:
        start = time.monotonic()
        assert c.locate(FRAME, "Reach the mailbox").found
        waited = time.monotonic() - start
    # The server asked for 30 s; the cap is 0.3 s.
    assert 0.3 <= waited < 5.0


def test_no_retry_starts_after_the_retry_window(vlm_server: FakeVlmServer) -> None:
    for _ in range(3):
        vlm_server.queue(503, b"overloaded")
    vlm_server.queue_completion(MAILBOX_ANSWER)
    # Delays are jittered to [half, full]: 0.15-0.3 s, then 0.3-0.6 s. The first retry starts
    # inside the 0.45 s window; the second would start after it (>= 0.15 + 0.3 s): two tries.
    settings = settings_for(
        vlm_server.base_url, retry_backoff_s=0.3, retry_backoff_max_s=1.0, retry_window_s=0.45
    )
    with VlmClient(settings) as c:
        with pytest.raises(VlmError) as info:
            c.locate(FRAME, "Reach the person")
    assert info.value.message == "VLM server answered HTTP 503: overloaded (after 2 attempts)"
    assert len(vlm_server.requests) == 2


def test_no_retries_when_switched_off(vlm_server: FakeVlmServer) -> None:
    vlm_server.queue(503, b"overloaded")
    vlm_server.queue_completion(MAILBOX_ANSWER)
    with VlmClient(settings_for(vlm_server.base_url, max_retries=0)) as c:
        with pytest.raises(VlmError) as info:
            c.locate(FRAME, "Reach the person")
    assert info.value.message == "VLM server answered HTTP 503: overloaded"
    assert len(vlm_server.requests) == 1


def test_unreachable_port_is_retried_then_vlm_unavailable(
    closed_port: int, caplog: pytest.LogCaptureFixture
) -> None:
    base = f"http://127.0.0.1:{closed_port}/v1"
    with VlmClient(settings_for(base, timeout_s=5.0)) as c:
        with caplog.at_level(logging.WARNING, logger="vlm.adapters.vlm_client"):
            with pytest.raises(VlmError) as info:
                c.locate(FRAME, "Reach the person")
    assert info.value.code is ErrorCode.VLM_UNAVAILABLE
    assert info.value.message.startswith(f"VLM server at {base} unreachable: ")
    assert info.value.message.endswith("(after 3 attempts)")
    retries = [r.message for r in caplog.records if "retrying in" in r.message]
    assert len(retries) == 2 and "attempt 1 of 3" in retries[0]


def test_timeout_is_vlm_timeout_and_not_retried(vlm_server: FakeVlmServer) -> None:
    vlm_server.hold = True
    with VlmClient(settings_for(vlm_server.base_url, timeout_s=0.3)) as c:
        with pytest.raises(VlmError) as info:
            c.locate(FRAME, "Reach the person")
    assert info.value.code is ErrorCode.VLM_TIMEOUT
    assert "did not answer within 0.3 s" in info.value.message
    assert len(vlm_server.requests) == 1


def test_close_interrupts_a_backoff(vlm_server: FakeVlmServer) -> None:
    vlm_server.status = 503
    vlm_server.raw_body = b"overloaded"
    settings = settings_for(
        vlm_server.base_url, retry_backoff_s=30.0, retry_backoff_max_s=30.0, retry_window_s=120.0
    )
    backing_off = threading.Event()

    class Spy(logging.Handler):
        def emit(self, record: logging.LogRecord) -> None:
            if "retrying in" in record.getMessage():
                backing_off.set()

    spy = Spy()
    logger = logging.getLogger("vlm.adapters.vlm_client")
    logger.addHandler(spy)
    c = VlmClient(settings)
    try:
        with ThreadPoolExecutor(max_workers=1) as pool:
            pending = pool.submit(c.locate, FRAME, "Reach the person")
            assert backing_off.wait(5)
            started = time.monotonic()
            c.close()
            with pytest.raises(VlmError, match="the VLM client was closed"):
                pending.result(timeout=5)
            assert time.monotonic() - started < 5
    finally:
        logger.removeHandler(spy)


# ---------------------------------------------------------------- malformed answers


@pytest.mark.parametrize(
    ("raw", "expected"),
    [
        (b"<html>gateway error</html>", "non-JSON response"),
        (b'{"object": "error"}', "choices[0].message.content"),
    ],
)
def test_malformed_responses_are_bad_answers(
    vlm_server: FakeVlmServer, client: VlmClient, raw: bytes, expected: str
) -> None:
    vlm_server.raw_body = raw
    with pytest.raises(VlmError, match=re.escape(expected)) as info:
        client.locate(FRAME, "Reach the person")
    assert info.value.code is ErrorCode.VLM_BAD_ANSWER
    assert len(vlm_server.requests) == 1


def test_unparseable_content_is_a_bad_answer(vlm_server: FakeVlmServer, client: VlmClient) -> None:
    vlm_server.content = "I am sorry, I cannot see well today."
    with pytest.raises(VlmError) as info:
        client.locate(FRAME, "Reach the person")
    assert info.value.code is ErrorCode.VLM_BAD_ANSWER
    assert "'I am sorry, I cannot see well today.'" in info.value.message


def test_extreme_aspect_frames_are_invalid_requests(client: VlmClient) -> None:
    with pytest.raises(VlmError, match="aspect ratio") as info:
        client.locate(np.zeros((2, 640, 3), dtype=np.uint8), "Reach the person")
    assert info.value.code is ErrorCode.INVALID_REQUEST


# ---------------------------------------------------------------- concurrency


def test_in_flight_limit_answers_busy(vlm_server: FakeVlmServer) -> None:
    vlm_server.hold = True
    vlm_server.content = MAILBOX_ANSWER
    settings = settings_for(vlm_server.base_url, max_in_flight=2, queue_timeout_s=0.2)
    with VlmClient(settings) as c, ThreadPoolExecutor(max_workers=2) as pool:
        held = [pool.submit(c.locate, FRAME, "Reach the mailbox") for _ in range(2)]
        assert vlm_server.wait_in_flight(2)
        with pytest.raises(VlmError) as info:
            c.locate(FRAME, "Reach the mailbox")
        assert info.value.code is ErrorCode.BUSY
        assert "2 calls in flight" in info.value.message
        assert len(vlm_server.requests) == 2  # the third never reached the server
        vlm_server.release.set()
        assert all(f.result(timeout=5).found for f in held)
        # Slots are free again.
        assert c.locate(FRAME, "Reach the mailbox").found
    assert len(vlm_server.requests) == 3


def test_concurrent_calls_share_the_client(vlm_server: FakeVlmServer) -> None:
    vlm_server.content = MAILBOX_ANSWER
    barrier = threading.Barrier(4)

    def call(_: int) -> bool:
        barrier.wait(timeout=5)
        return c.locate(FRAME, "Reach the mailbox").found

    with VlmClient(settings_for(vlm_server.base_url)) as c:
        with ThreadPoolExecutor(max_workers=4) as pool:
            assert all(pool.map(call, range(4), timeout=10))
    assert len(vlm_server.requests) == 4


# ---------------------------------------------------------------- abandoned calls, deadline


def test_a_cancelled_call_in_flight_frees_its_slot_at_once(vlm_server: FakeVlmServer) -> None:
    vlm_server.hold = True
    vlm_server.content = MAILBOX_ANSWER
    settings = settings_for(vlm_server.base_url, max_in_flight=1, queue_timeout_s=10.0)
    abort = Abort()
    with VlmClient(settings) as c, ThreadPoolExecutor(max_workers=1) as pool:
        first = pool.submit(c.locate, FRAME, "Reach the mailbox", abort=abort)
        assert vlm_server.wait_in_flight(1)
        started = time.monotonic()
        abort.fire(AbortReason.CANCELED)
        with pytest.raises(VlmError) as info:
            first.result(timeout=5)
        assert info.value.code is ErrorCode.INTERRUPTED
        # The next call gets the slot while the server still works on the abandoned one.
        vlm_server.hold = False
        assert c.locate(FRAME, "Reach the mailbox").found
        assert time.monotonic() - started < 5.0
        assert vlm_server.in_flight >= 1  # the abandoned one is still held


def test_a_cancelled_call_waiting_for_a_slot_never_reaches_the_server(
    vlm_server: FakeVlmServer,
) -> None:
    vlm_server.hold = True
    vlm_server.content = MAILBOX_ANSWER
    settings = settings_for(vlm_server.base_url, max_in_flight=1, queue_timeout_s=10.0)
    abort = Abort()
    with VlmClient(settings) as c, ThreadPoolExecutor(max_workers=2) as pool:
        holding = pool.submit(c.locate, FRAME, "Reach the mailbox")
        assert vlm_server.wait_in_flight(1)
        queued = pool.submit(c.locate, FRAME, "Reach the mailbox", abort=abort)
        started = time.monotonic()
        abort.fire(AbortReason.CANCELED)
        with pytest.raises(VlmError, match="its request was cancelled") as info:
            queued.result(timeout=5)
        assert info.value.code is ErrorCode.INTERRUPTED
        assert time.monotonic() - started < 5.0  # not the 10 s queue timeout
        vlm_server.release.set()
        assert holding.result(timeout=5).found
    assert len(vlm_server.requests) == 1


def test_a_call_cancelled_before_it_starts_sends_nothing(
    vlm_server: FakeVlmServer, client: VlmClient
) -> None:
    abort = Abort()
    abort.fire(AbortReason.CANCELED)
    with pytest.raises(VlmError) as info:
        client.locate(FRAME, "Reach the person", abort=abort)
    assert info.value.code is ErrorCode.INTERRUPTED
    assert vlm_server.requests == []


def test_a_slow_server_is_vlm_timeout_at_the_deadline(vlm_server: FakeVlmServer) -> None:
    vlm_server.hold = True
    settings = settings_for(vlm_server.base_url, timeout_s=30.0, deadline_s=0.5)
    with VlmClient(settings) as c:
        started = time.monotonic()
        with pytest.raises(VlmError) as info:
            c.locate(FRAME, "Reach the person")
        took = time.monotonic() - started
    assert info.value.code is ErrorCode.VLM_TIMEOUT
    assert info.value.message.endswith("did not answer within the locate deadline of 0.5 s")
    assert 0.5 <= took < 5.0


def test_no_retry_waits_past_the_deadline(vlm_server: FakeVlmServer) -> None:
    vlm_server.queue(429, b"slow down", {"Retry-After": "5"})
    vlm_server.queue_completion(MAILBOX_ANSWER)
    settings = settings_for(vlm_server.base_url, retry_backoff_max_s=5.0, deadline_s=1.0)
    with VlmClient(settings) as c:
        started = time.monotonic()
        with pytest.raises(VlmError) as info:
            c.locate(FRAME, "Reach the person")
        took = time.monotonic() - started
    # The server's own answer is the cause, not a timeout at the deadline.
    assert info.value.code is ErrorCode.VLM_UNAVAILABLE
    assert info.value.message == "VLM server answered HTTP 429: slow down"
    assert took < 1.0 and len(vlm_server.requests) == 1


def test_close_abandons_a_call_in_flight(vlm_server: FakeVlmServer) -> None:
    vlm_server.hold = True
    c = VlmClient(settings_for(vlm_server.base_url, timeout_s=30.0))
    with ThreadPoolExecutor(max_workers=1) as pool:
        pending = pool.submit(c.locate, FRAME, "Reach the person")
        assert vlm_server.wait_in_flight(1)
        started = time.monotonic()
        c.close()
        with pytest.raises(VlmError, match="the VLM client was closed") as info:
            pending.result(timeout=5)
    assert info.value.code is ErrorCode.VLM_UNAVAILABLE
    assert time.monotonic() - started < 5.0
    with pytest.raises(VlmError, match="the VLM client was closed"):
        c.locate(FRAME, "Reach the person")
