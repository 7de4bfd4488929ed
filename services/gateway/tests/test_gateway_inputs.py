"""Every bad input is a clear 4xx in the one error shape, never a 500, a bare status or a dropped
socket (issue 14, item 3): lone surrogates, deep nesting, huge numbers, oversized frames, odd
path segments — over REST, on the chat websocket, and on a real uvicorn server."""

from __future__ import annotations

import json
import socket
import threading
from collections.abc import Iterator

import httpx
import pytest
import uvicorn
from starlette.websockets import WebSocketDisconnect
from websockets.sync.client import connect

from gateway.adapters.service import server_config
from gateway.app import create_app
from gateway.config import GatewaySettings
from gateway.core.inputs import MAX_JSON_DEPTH, json_depth
from shared.memory_bus import InMemoryBus
from shared.messages import RequestEvent

from .conftest import JSON, assert_error

SUBMIT = "/api/v1/robots/bot1/requests"
CHAT = "/api/v1/robots/bot1/chat"

SURROGATE_TEXT = b'{"text": "go \\ud800 there"}'
SURROGATE_KEY = b'{"\\udfff": 1, "text": "go"}'
DEEP = b'{"text": ' + b"[" * 5000 + b"]" * 5000 + b"}"
DEEP_OBJECTS = b'{"a":' * 2500 + b"1" + b"}" * 2500  # within the 16 kB body limit
BIG_NUMBER = b'{"text": "go", "navigate": ' + b"9" * 5000 + b"}"
LONG_NAME = "r" * 10_000
ODD_PATHS = [
    "/api/v1/robots/..%2F/requests",
    "/api/v1/robots/..%2F..%2Fetc/requests",
    "/api/v1/robots/bot1/requests/..%2F..%2Fx",
    "/api/v1/robots/%2e%2e/requests/x",
    "/api/v1/robots/bot1%00/requests/x",
    "/api/v1/robots/%0A/requests",
    "/api/v1/robots/bot1/requests/x%0D%0A",
    "/static/..%2F..%2Fgateway%2Fapp.py",
    "/static/%2e%2e/%2e%2e/pyproject.toml",
]


def assert_clear_4xx(response) -> str:
    """The one error shape with a 4xx status (which one depends on where the path leads)."""
    assert 400 <= response.status_code < 500, response.text
    body = response.json()
    return assert_error(response, response.status_code, body["error"]["code"])


def test_json_depth_ignores_brackets_in_strings():
    assert json_depth('{"a": [1, {"b": "[[[[{{{"}]}') == 3
    assert json_depth('"\\"[[["') == 0
    assert json_depth("[" * 40) == 40


@pytest.mark.parametrize(
    ("body", "fragment"),
    [
        (SURROGATE_TEXT, "lone surrogate"),
        (SURROGATE_KEY, "lone surrogate"),
        (DEEP, f"deeper than {MAX_JSON_DEPTH}"),
        (DEEP_OBJECTS, f"deeper than {MAX_JSON_DEPTH}"),
        (BIG_NUMBER, "not valid JSON"),
        (b'{"text": "go"}\xed\xa0\x80', "not UTF-8"),
        (b"\xef\xbb\xbf{}", "not valid JSON"),
    ],
)
def test_bodies_that_are_no_json_text_are_400(client, coordinator, body, fragment):
    message = assert_error(client.post(SUBMIT, content=body, headers=JSON), 400, "invalid_request")
    assert fragment in message
    assert "\ud800" not in message
    assert coordinator.submissions == []


def test_a_surrogate_in_a_message_is_escaped_not_a_crash(client):
    # Quoted back in the message: it must be encodable.
    response = client.post(SUBMIT, json={"\\ud800": 1}, headers=JSON)
    assert "unknown field" in assert_error(response, 422, "invalid_request")


@pytest.mark.parametrize("path", ODD_PATHS)
def test_odd_paths_are_a_4xx_in_the_error_shape(client, coordinator, path):
    assert_clear_4xx(client.get(path))
    assert_clear_4xx(client.post(path, json={"text": "go"}))
    assert coordinator.submissions == []


def test_a_long_robot_name_is_422_and_not_echoed_in_full(client):
    response = client.post(f"/api/v1/robots/{LONG_NAME}/requests", json={"text": "go"})
    message = assert_error(response, 422, "invalid_request")
    assert len(response.content) < 1000, message
    response = client.get(f"/api/v1/robots/{LONG_NAME}/requests/{LONG_NAME}")
    assert_error(response, 422, "invalid_request")


# ---------------------------------------------------------------- websocket


BAD_FRAMES = [
    (SURROGATE_TEXT.decode(), "invalid_request", "lone surrogate"),
    (SURROGATE_KEY.decode(), "invalid_request", "lone surrogate"),
    ('{"text": "go", "ref": "\\ud800"}', "invalid_request", "lone surrogate"),
    (DEEP.decode(), "invalid_request", "deeper than"),
    (DEEP_OBJECTS.decode(), "invalid_request", "deeper than"),
    (BIG_NUMBER.decode(), "invalid_request", "not valid JSON"),
    ('{"type": "' + "x" * 5000 + '"}', "invalid_request", "unknown frame type"),
    ('{"type": "resume", "request_id": "' + "a" * 100 + '"}', "invalid_request", "request_id"),
    ('{"type": "resume", "request_id": "abc", "seq": "1"}', "invalid_request", "seq"),
    ('{"type": "resume", "request_id": "abc", "seq": true}', "invalid_request", "seq"),
    ('{"type": "cancel", "request_id": "..%2F"}', "invalid_request", "request_id"),
    ("x" * 20_000, "payload_too_large", "at most"),
]


def test_bad_frames_get_error_frames_and_the_request_stream_lives_on(client, coordinator, recv):
    coordinator.hold = True
    with client.websocket_connect(CHAT) as ws:
        ws.send_json({"text": "Reach the mailbox"})
        request_id = recv(ws)["request_id"]
        assert recv(ws)["event"]["seq"] == 0
        for text, code, fragment in BAD_FRAMES:
            ws.send_text(text)
            error = recv(ws)
            assert error["type"] == "error", text[:80]
            assert error["error"]["code"] == code, (text[:80], error)
            assert fragment in error["error"]["message"], (text[:80], error)
            assert len(json.dumps(error)) < 1000
        ws.send_bytes(b"\xff" * 100)
        assert recv(ws)["error"]["code"] == "invalid_request"
        # The request's events still reach this socket, to the terminal one.
        coordinator.run_script(request_id)
        seqs: list[int] = []
        while True:
            frame = recv(ws)
            seqs.append(frame["event"]["seq"])
            if RequestEvent.model_validate(frame["event"]).stage.terminal:
                break
        assert seqs == [1, 2, 3, 4]
    assert len(coordinator.submissions) == 1


@pytest.mark.parametrize(
    "path",
    [
        "/api/v1/robots/..%2F/chat",
        "/api/v1/nothing",
        "/",
        "/static/app.js",
        "/api/v1/robots/%0A/chat/",  # a newline: no route pattern matches it
        "/static/%0A",
    ],
)
def test_an_unknown_socket_path_is_explained(client, recv, path):
    with client.websocket_connect(path) as ws:
        error = recv(ws)
        assert error["error"]["code"] == "not_found"
        with pytest.raises(WebSocketDisconnect) as closed:
            recv(ws)
    assert closed.value.code == 4404


def test_a_long_robot_name_on_the_socket_is_explained(client, recv):
    with client.websocket_connect(f"/api/v1/robots/{LONG_NAME}/chat") as ws:
        error = recv(ws)
        assert error["error"]["code"] == "invalid_request"
        assert len(error["error"]["message"]) < 200
        with pytest.raises(WebSocketDisconnect) as closed:
            recv(ws)
    assert closed.value.code == 4422


# ---------------------------------------------------------------- on a real server


@pytest.fixture
def served(bus: InMemoryBus, coordinator) -> Iterator[str]:
    """The app on uvicorn with the gateway's own server configuration."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    sock.bind(("127.0.0.1", 0))
    sock.listen()
    settings = GatewaySettings(port=sock.getsockname()[1], log_level="WARNING")
    server = uvicorn.Server(server_config(create_app(bus, settings), settings))
    thread = threading.Thread(target=server.run, kwargs={"sockets": [sock]}, daemon=True)
    thread.start()
    try:
        yield f"127.0.0.1:{settings.port}"
    finally:
        server.should_exit = True
        thread.join(timeout=10)
        sock.close()
    assert not thread.is_alive()


def first_frame_and_close(url: str) -> tuple[dict[str, object], int | None]:
    with connect(url, open_timeout=10, max_size=None) as ws:
        frame = json.loads(ws.recv(timeout=5))
        try:
            ws.recv(timeout=5)
        except Exception:  # the close arrives as ConnectionClosed
            pass
        return frame, ws.close_code


@pytest.mark.parametrize(
    ("path", "code", "close"),
    [
        ("/api/v1/robots/..%2F/chat", "not_found", 4404),
        (f"/api/v1/robots/{LONG_NAME}/chat", "invalid_request", 4422),
        ("/api/v1/robots/" + "%2e" * 3000 + "/chat", "invalid_request", 4422),
        ("/api/v1/robots/bot1/chat/" + "x" * 10_000, "not_found", 4404),
    ],
)
def test_real_server_explains_odd_socket_paths(served, path, code, close):
    frame, close_code = first_frame_and_close(f"ws://{served}{path}")
    assert frame["type"] == "error"
    assert frame["error"]["code"] == code  # type: ignore[index]
    assert close_code == close


def test_real_server_answers_odd_rest_paths_in_the_error_shape(served):
    with httpx.Client(base_url=f"http://{served}", timeout=10) as http:
        for path in ODD_PATHS:
            assert_clear_4xx(http.get(path))
        assert_error(http.get(f"/api/v1/robots/{LONG_NAME}/requests/x"), 422, "invalid_request")
        response = http.post(SUBMIT, content=DEEP, headers=JSON)
        assert_error(response, 400, "invalid_request")
        response = http.post(SUBMIT, content=SURROGATE_TEXT, headers=JSON)
        assert_error(response, 400, "invalid_request")


def test_real_server_keeps_the_socket_through_oversized_and_deep_frames(served):
    with connect(f"ws://{served}{CHAT}", open_timeout=10) as ws:
        for frame in ["x" * 200_000, DEEP.decode(), SURROGATE_TEXT.decode()]:
            ws.send(frame)
            error = json.loads(ws.recv(timeout=5))
            assert error["type"] == "error", error
        ws.send(json.dumps({"text": "Reach the mailbox"}))
        assert json.loads(ws.recv(timeout=5))["type"] == "accepted"
