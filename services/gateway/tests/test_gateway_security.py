"""The gateway is closed by default: bind check, named keys, origins, JSON-only posts, CORS,
redacted access logs, per-client submit rate limit (issues 13 and 14, gateway probes)."""

from __future__ import annotations

import logging
import os
import subprocess
import sys

import pydantic
import pytest
from starlette.websockets import WebSocketDisconnect

from gateway.config import GatewaySettings
from gateway.core.access import KeyRing, RateLimiter, is_loopback, origin_allowed
from shared.settings import load_settings

from .conftest import JSON, assert_error

SUBMIT = "/api/v1/robots/bot1/requests"
CHAT = "/api/v1/robots/bot1/chat"
GO = {"text": "Reach the mailbox"}

# ---------------------------------------------------------------- binding without a key


@pytest.mark.parametrize("host", ["0.0.0.0", "::", "", "192.168.1.20", "gateway.example"])
def test_an_exposed_address_without_a_key_is_refused(host):
    with pytest.raises(pydantic.ValidationError, match="without an API key"):
        GatewaySettings(host=host)
    assert GatewaySettings(host=host, api_key="k").keys()["default"].get_secret_value() == "k"
    assert GatewaySettings(host=host, api_keys={"ops": "k"}).keys().keys() == {"ops"}


@pytest.mark.parametrize("host", ["127.0.0.1", "127.0.0.2", "::1", "[::1]", "localhost"])
def test_loopback_needs_no_key(host):
    assert is_loopback(host)
    assert GatewaySettings(host=host).keys() == {}


def test_the_gateway_process_will_not_start_exposed_without_a_key():
    env = {k: v for k, v in os.environ.items() if not k.startswith("LANGNAV_GATEWAY_")}
    env["LANGNAV_GATEWAY_HOST"] = "0.0.0.0"
    done = subprocess.run(
        [sys.executable, "-m", "gateway"], env=env, capture_output=True, text=True, timeout=60
    )
    assert done.returncode != 0
    assert "refusing to listen on '0.0.0.0' without an API key" in done.stderr
    assert "Traceback" not in done.stderr


def test_load_settings_names_each_bad_setting(monkeypatch):
    monkeypatch.setenv("LANGNAV_GATEWAY_API_KEYS", '{"bad name": "k"}')
    with pytest.raises(SystemExit, match="does not match"):
        load_settings(GatewaySettings, "langnav-gateway")


@pytest.mark.parametrize(
    ("keys", "fragment"),
    [
        ({"api_keys": {"ops": "same", "app": "same"}}, "the same"),
        ({"api_keys": {"a/b": "k"}}, "does not match"),
        ({"api_keys": {"ops": " "}}, "empty"),
        ({"api_key": "k", "api_keys": {"default": "j"}}, "already"),
    ],
)
def test_bad_key_sets_are_refused(keys, fragment):
    with pytest.raises(pydantic.ValidationError, match=fragment):
        GatewaySettings(**keys)


# ---------------------------------------------------------------- named keys


def test_key_ring_names_the_client_of_a_key_and_nobody_else():
    ring = KeyRing({"ops": "k-ops-0001", "app": "k-app-0002"})
    assert ring.identify("k-ops-0001") == "ops"
    assert ring.identify("k-app-0002") == "app"
    for wrong in [None, "", "k-ops-000", "k-ops-00011", "K-OPS-0001", "k-app-0002 "]:
        assert ring.identify(wrong) is None
    assert ring.identify("\ud800") is None  # not encodable as UTF-8: no crash
    assert not ring.open and KeyRing({}).open


@pytest.fixture
def keyed(make_client, coordinator):
    return make_client(
        GatewaySettings(api_key="k-default", api_keys={"ops": "k-ops", "app": "k-app"})
    )


def test_every_named_key_opens_the_api_and_a_revoked_one_does_not(
    keyed, make_client, coordinator, caplog
):
    caplog.set_level(logging.INFO, logger="gateway")
    for key, name in [("k-default", "default"), ("k-ops", "ops"), ("k-app", "app")]:
        headers = {"Authorization": f"Bearer {key}", **JSON}
        assert keyed.post(SUBMIT, json=GO, headers=headers).status_code == 202
        assert f"by {name}" in caplog.text
    # Revoked: the same configuration without "app".
    revoked = make_client(GatewaySettings(api_keys={"ops": "k-ops"}))
    denied = revoked.get("/api/v1/robots", headers={"Authorization": "Bearer k-app"})
    assert_error(denied, 401, "unauthorized")
    assert revoked.get("/api/v1/robots", headers={"Authorization": "Bearer k-ops"}).is_success


def test_a_named_key_opens_the_socket(keyed, recv):
    with keyed.websocket_connect(CHAT) as ws:
        ws.send_json({"type": "auth", "api_key": "k-ops"})
        assert recv(ws) == {"type": "authenticated", "client": "ops"}


# ---------------------------------------------------------------- origins and CORS


@pytest.mark.parametrize("key", [None, "k"])
def test_a_foreign_origin_cannot_open_the_socket(make_client, coordinator, recv, key):
    client = make_client(GatewaySettings(api_key=key))
    headers = {"Origin": "http://evil.example"}
    if key:
        headers["Authorization"] = f"Bearer {key}"
    with client.websocket_connect(CHAT, headers=headers) as ws:
        frame = recv(ws)
        assert frame["error"]["code"] == "unauthorized"
        assert "evil.example" in frame["error"]["message"]
        with pytest.raises(WebSocketDisconnect) as closed:
            recv(ws)
    assert closed.value.code == 4403
    assert coordinator.submissions == []


def test_the_gateways_own_page_and_listed_origins_may_open_the_socket(
    make_client, coordinator, recv
):
    client = make_client(GatewaySettings(allowed_origins=["https://ops.example:8443"]))
    # TestClient's Host is "testserver": the page served from it is the same origin.
    for origin in ["http://testserver", "https://ops.example:8443", "HTTPS://OPS.example:8443/"]:
        with client.websocket_connect(CHAT, headers={"Origin": origin}) as ws:
            ws.send_json({"text": "go"})
            assert recv(ws)["type"] == "accepted", origin
    for origin in ["http://testserver.evil", "null", "http://testserver:81", "https://ops.example"]:
        with client.websocket_connect(CHAT, headers={"Origin": origin}) as ws:
            assert recv(ws)["error"]["code"] == "unauthorized", origin


def test_origin_rule():
    assert origin_allowed(None, "gw:8000", [])  # not a browser
    assert origin_allowed("http://gw:8000", "gw:8000", [])
    assert not origin_allowed("http://gw:8000", None, [])
    assert not origin_allowed("http://gw:8000/x", "gw:8000", [])
    assert not origin_allowed("file://", "gw:8000", [])


def test_cors_is_closed_unless_configured(client, make_client):
    preflight = {
        "Origin": "http://evil.example",
        "Access-Control-Request-Method": "POST",
        "Access-Control-Request-Headers": "content-type",
    }
    response = client.options(SUBMIT, headers=preflight)
    assert "access-control-allow-origin" not in response.headers
    assert_error(response, 405, "method_not_allowed")
    plain = client.get("/api/v1/robots", headers={"Origin": "http://evil.example"})
    assert "access-control-allow-origin" not in plain.headers

    opened = make_client(GatewaySettings(allowed_origins=["https://ops.example"]))
    ok = opened.options(SUBMIT, headers={**preflight, "Origin": "https://ops.example"})
    assert ok.status_code == 200
    assert ok.headers["access-control-allow-origin"] == "https://ops.example"
    other = opened.options(SUBMIT, headers=preflight)
    assert "access-control-allow-origin" not in other.headers


# ---------------------------------------------------------------- JSON only


@pytest.mark.parametrize(
    "content_type",
    [None, "text/plain", "application/x-www-form-urlencoded", "multipart/form-data; boundary=x"],
)
def test_state_changing_routes_take_only_json(client, coordinator, content_type):
    coordinator.hold = True
    accepted = client.post(SUBMIT, json=GO).json()["request_id"]
    headers = {"Content-Type": content_type} if content_type else {}
    body = b'{"text": "Reach the mailbox"}'
    # What a cross-site form or no-cors fetch can send without a preflight.
    response = client.post(SUBMIT, content=body, headers=headers)
    assert "application/json" in assert_error(response, 415, "invalid_request")
    cancel = client.post(f"{SUBMIT}/{accepted}/cancel", headers=headers)
    assert_error(cancel, 415, "invalid_request")
    assert len(coordinator.submissions) == 1
    assert coordinator.requests[accepted].active


# ---------------------------------------------------------------- access log


def test_access_log_leaves_out_queries_and_credentials(make_client, coordinator, recv, caplog):
    caplog.set_level(logging.INFO, logger="gateway.access")
    client = make_client(GatewaySettings(api_key="k-secret-1"))
    headers = {"Authorization": "Bearer k-secret-1"}
    assert client.get("/api/v1/robots?api_key=k-secret-2&x=y", headers=headers).is_success
    client.get("/api/v1/robots/bot%0A1/requests/x%0D%0AFAKE", headers=headers)
    with client.websocket_connect(f"{CHAT}?api_key=k-secret-3", headers=headers) as ws:
        recv(ws)
    lines = [r.getMessage() for r in caplog.records if r.name == "gateway.access"]
    assert len(lines) == 3, lines
    assert lines[0].startswith("testclient GET /api/v1/robots?… 200 ")
    assert "/api/v1/robots/bot%0A1/requests/x%0D%0AFAKE?" not in lines[1]
    assert "bot%0A1" in lines[1] and " 422 " in lines[1]
    assert lines[2].startswith("testclient WS /api/v1/robots/bot1/chat?… 4401 ")
    text = caplog.text
    for secret in ("k-secret-1", "k-secret-2", "k-secret-3", "x=y", "\nFAKE"):
        assert secret not in text


# ---------------------------------------------------------------- rate limit


def test_rate_limiter_refills_at_its_rate():
    limiter = RateLimiter(rate=2.0, burst=3)
    assert [limiter.take("a", 0.0) for _ in range(3)] == [0.0, 0.0, 0.0]
    assert limiter.take("a", 0.0) == pytest.approx(0.5)
    assert limiter.take("b", 0.0) == 0.0  # its own bucket
    assert limiter.take("a", 0.5) == 0.0  # one token back after 1/rate
    assert limiter.take("a", 0.5) > 0.0
    assert limiter.take("a", 100.0) == 0.0  # full again, never beyond the burst
    assert [limiter.take("a", 100.0) for _ in range(3)][-1] > 0.0


def test_rate_limiter_forgets_the_oldest_clients_first():
    limiter = RateLimiter(rate=1.0, burst=1, max_clients=2)
    for client in ("a", "b", "c"):
        assert limiter.take(client, 0.0) == 0.0
    assert limiter.take("a", 0.0) == 0.0  # forgotten: a full bucket again
    assert limiter.take("c", 0.0) > 0.0


def test_submissions_beyond_the_rate_get_429_per_client(make_client, coordinator, recv):
    client = make_client(GatewaySettings(api_keys={"ops": "k-ops", "app": "k-app"}, submit_burst=2))
    ops = {"Authorization": "Bearer k-ops", **JSON}
    assert [client.post(SUBMIT, json=GO, headers=ops).status_code for _ in range(2)] == [202] * 2
    refused = client.post(SUBMIT, json=GO, headers=ops)
    assert "at most 1 a second" in assert_error(refused, 429, "rate_limited")
    assert int(refused.headers["retry-after"]) >= 1
    # Another client has its own allowance; the websocket shares the client's.
    app = {"Authorization": "Bearer k-app"}
    assert client.post(SUBMIT, json=GO, headers={**app, **JSON}).status_code == 202
    with client.websocket_connect(CHAT, headers=app) as ws:
        ws.send_json({"text": "go", "ref": "one"})
        assert recv(ws)["type"] == "accepted"
        while not recv(ws)["event"]["stage"] == "succeeded":
            pass
        ws.send_json({"text": "go", "ref": "two"})
        frame = recv(ws)
        assert frame["type"] == "error" and frame["ref"] == "two"
        assert frame["error"]["code"] == "rate_limited"
    assert len(coordinator.submissions) == 4


def test_invalid_submissions_cost_no_allowance(make_client, coordinator):
    client = make_client(GatewaySettings(submit_burst=1))
    for _ in range(5):
        assert client.post(SUBMIT, json={"text": ""}).status_code == 422
    assert client.post(SUBMIT, json=GO).status_code == 202
    assert client.post(SUBMIT, json=GO).status_code == 429


def test_a_socket_that_leaves_before_its_key_is_no_error(make_client, coordinator, caplog):
    client = make_client(GatewaySettings(api_key="k"))
    with client.websocket_connect(CHAT) as ws:
        ws.close(1001)
    with client.websocket_connect(CHAT, headers={"Origin": "http://evil.example"}) as ws:
        ws.close(1001)
    assert not [r for r in caplog.records if r.levelno >= logging.ERROR]
