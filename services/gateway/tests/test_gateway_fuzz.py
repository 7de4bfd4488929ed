"""Fuzzing the gateway (issue 14, item 4): schemathesis against its OpenAPI for REST, and a
hypothesis fuzzer of the chat websocket. Every answer must be documented (status, the one error
shape, the response schema) and no input may cost a 500, a dropped socket or a stuck request.

The budget is small inside the normal test run (seconds); ``make fuzz`` raises it through
``LANGNAV_FUZZ_EXAMPLES`` (examples per REST operation and for the websocket fuzzer).
"""

from __future__ import annotations

import json
import os
import string
from collections.abc import Iterator
from typing import Any
from urllib.parse import quote

import pytest
import schemathesis
from fastapi import FastAPI
from fastapi.testclient import TestClient
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from starlette.websockets import WebSocketDisconnect

from gateway.app import create_app
from gateway.config import GatewaySettings
from shared.memory_bus import InMemoryBus
from shared.messages import ErrorCode

from .conftest import CoordinatorDouble, receive_frame

DEFAULT_EXAMPLES = 25
EXAMPLES = int(os.environ.get("LANGNAV_FUZZ_EXAMPLES", "") or DEFAULT_EXAMPLES)
FUZZ = settings(
    max_examples=EXAMPLES,
    deadline=None,  # two shared cores: a slow example is the machine; the timeout bounds hangs
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)
# The per-test timeout grows with the budget (as in tests/fuzz).
pytestmark = pytest.mark.timeout(120 * max(1.0, EXAMPLES / DEFAULT_EXAMPLES))
KEY = "fuzz-key"
ERROR_CODES = {code.value for code in ErrorCode}


def _fuzzed_app() -> tuple[FastAPI, InMemoryBus, CoordinatorDouble]:
    """The gateway with a key, generous limits (so the fuzzer reaches the coordinator) and a
    coordinator double on an in-memory bus."""
    bus = InMemoryBus()
    coordinator = CoordinatorDouble(bus, robots=("bot1", "bot2"))
    coordinator.busy_when_active = False
    settings = GatewaySettings(
        api_key=KEY, submit_rate_per_s=1000, submit_burst=1000, query_timeout_s=2
    )
    return create_app(bus, settings), bus, coordinator


# Built at import: schemathesis reads the schema while pytest collects the module.
APP, _BUS, _COORDINATOR = _fuzzed_app()
schema = schemathesis.openapi.from_asgi("/openapi.json", APP)


@pytest.fixture(scope="module", autouse=True)
def _close_the_fuzzed_app() -> Iterator[None]:
    yield
    _COORDINATOR.close()
    _BUS.close()


@schema.parametrize()
@FUZZ
def test_rest_api_answers_every_input_as_documented(case: Any) -> None:
    response = case.call_and_validate(headers={"Authorization": f"Bearer {KEY}"})
    assert response.status_code < 500 or response.status_code in (502, 503, 504)
    if response.status_code >= 400:
        body = response.json()
        assert set(body) == {"error"} and body["error"]["code"] in ERROR_CODES


# ---------------------------------------------------------------- websocket


def _json_values(depth: int = 3) -> st.SearchStrategy[Any]:
    scalars = st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=30)
    return st.recursive(
        scalars,
        lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=8), inner),
        max_leaves=depth * 4,
    )


_IDS = st.text(string.ascii_letters + string.digits + "_-./%*$", min_size=0, max_size=70)
_FIELDS = {
    "type": st.sampled_from(["submit", "cancel", "resume", "follow", "auth", "dance", ""])
    | _json_values(),
    "text": st.text(max_size=60) | _json_values(),
    "ref": st.text(max_size=70) | _json_values(),
    "navigate": st.booleans() | _json_values(),
    "request_id": _IDS | _json_values(),
    "seq": st.integers(-3, 2**40) | _json_values(),
    "api_key": st.just(KEY) | st.text(max_size=20),
}
frame_objects = st.fixed_dictionaries(
    {}, optional={name: strategy for name, strategy in _FIELDS.items()}
) | st.dictionaries(st.text(max_size=10), _json_values(), max_size=4)


def _raw_frames() -> st.SearchStrategy[str]:
    depth = st.integers(1, 3000)
    return st.one_of(
        frame_objects.map(json.dumps),
        st.text(max_size=200),  # not JSON, or lone surrogates among others
        depth.map(lambda n: "[" * n + "]" * n),
        depth.map(lambda n: '{"text":' * n + '"x"' + "}" * n),
        st.integers(1, 40_000).map(lambda n: json.dumps({"text": "x" * n})),
        st.sampled_from(['{"text": "\\ud800"}', '{"\\udfff": 1}', '{"text": 1e999}', "nul\x00"]),
    )


@pytest.fixture(scope="module")
def fuzz_client() -> Iterator[TestClient]:
    with TestClient(APP) as client:
        yield client


def _check_frame(frame: dict[str, Any]) -> None:
    kinds = {"accepted", "event", "cancel_reply", "resumed", "following", "followed", "error"}
    assert frame["type"] in kinds, frame
    if frame["type"] == "error":
        assert frame["error"]["code"] in ERROR_CODES, frame
        assert frame["error"]["code"] != "internal", frame
        assert isinstance(frame["error"]["message"], str) and frame["error"]["message"]


@FUZZ
@given(frames=st.lists(_raw_frames(), min_size=1, max_size=5))
def test_chat_socket_answers_every_frame_and_stays_open(
    fuzz_client: TestClient, frames: list[str]
) -> None:
    with fuzz_client.websocket_connect(
        "/api/v1/robots/bot1/chat", headers={"Authorization": f"Bearer {KEY}"}
    ) as ws:
        for n, frame in enumerate(frames):
            try:
                ws.send_text(frame)
            except UnicodeEncodeError:
                continue  # a lone surrogate cannot even leave the client as text
            # A sentinel after each frame: every frame is answered before it, none kills it.
            sentinel = f"sentinel-{n}"
            ws.send_json({"type": "cancel", "request_id": "sentinel", "ref": sentinel})
            while True:
                answer = receive_frame(ws, timeout=10)
                if answer.get("ref") == sentinel:
                    assert answer["error"]["code"] == "unknown_request", answer
                    break
                _check_frame(answer)


@FUZZ
@given(
    segment=st.text(max_size=300) | st.sampled_from(["..", "%2e%2e", "..%2F", "bot1", "bot9"]),
    tail=st.sampled_from(["/chat", "/chat/", "/chat/x", "", "/requests"]),
)
def test_chat_socket_explains_any_path(fuzz_client: TestClient, segment: str, tail: str) -> None:
    path = "/api/v1/robots/" + quote(segment, safe="%.") + tail
    with fuzz_client.websocket_connect(path, headers={"Authorization": f"Bearer {KEY}"}) as ws:
        if segment == "bot1" and tail == "/chat":
            ws.send_json({"type": "cancel", "request_id": "sentinel", "ref": "s"})
            assert receive_frame(ws)["ref"] == "s"
            return
        frame = receive_frame(ws)
        assert frame["type"] == "error", (path, frame)
        assert frame["error"]["code"] in {"not_found", "invalid_request", "unknown_robot"}, frame
        assert len(frame["error"]["message"]) < 300
        with pytest.raises(WebSocketDisconnect) as closed:
            receive_frame(ws)
        assert closed.value.code in (4404, 4422)
