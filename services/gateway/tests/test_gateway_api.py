"""REST API of the gateway against a coordinator double on an in-memory bus."""

from __future__ import annotations

from collections.abc import Callable, Iterator

import pytest
from fastapi.testclient import TestClient

from gateway.config import GatewaySettings
from shared.messages import (
    MAX_TEXT_LENGTH,
    CancelReply,
    ErrorCode,
    ErrorInfo,
    RequestRecord,
    RequestStage,
    RobotStatus,
)

from .conftest import JSON, assert_error

SUBMIT = "/api/v1/robots/bot1/requests"


# ---------------------------------------------------------------- happy path


def test_submit_returns_202_with_links_and_gateway_made_id(client, coordinator):
    response = client.post(SUBMIT, json={"text": "  Reach the mailbox  "})
    assert response.status_code == 202, response.text
    body = response.json()
    request_id = body["request_id"]
    assert len(request_id) == 32 and int(request_id, 16) >= 0
    assert body["robot"] == "bot1"
    assert body["stage"] == "accepted"
    assert body["events"] == f"/api/v1/robots/bot1/requests/{request_id}"
    assert body["cancel"] == f"/api/v1/robots/bot1/requests/{request_id}/cancel"
    assert body["websocket"] == "/api/v1/robots/bot1/chat"
    assert response.headers["location"] == body["events"]
    [submission] = coordinator.submissions
    assert submission.request_id == request_id
    assert submission.text == "Reach the mailbox"


def test_submit_takes_json_with_a_charset(client, coordinator):
    response = client.post(
        SUBMIT,
        content=b'{"text": "Reach the mailbox"}',
        headers={"Content-Type": "Application/JSON; charset=utf-8"},
    )
    assert response.status_code == 202, response.text
    assert coordinator.submissions[0].text == "Reach the mailbox"


def test_submit_can_ask_for_the_goal_only(client, coordinator):
    assert client.post(SUBMIT, json={"text": "Reach the mailbox"}).status_code == 202
    response = client.post(SUBMIT, json={"text": "Reach the mailbox", "navigate": False})
    assert response.status_code == 202, response.text
    assert [s.navigate for s in coordinator.submissions] == [True, False]
    bad = client.post(SUBMIT, json={"text": "Reach the mailbox", "navigate": "no"})
    assert bad.status_code == 422
    assert "navigate" in bad.json()["error"]["message"]


def test_get_record_then_cancel(client, coordinator):
    coordinator.hold = True
    request_id = client.post(SUBMIT, json={"text": "Reach the mailbox"}).json()["request_id"]

    record = RequestRecord.model_validate(client.get(f"{SUBMIT}/{request_id}").json())
    assert record.request_id == request_id
    assert record.text == "Reach the mailbox"
    assert record.stage is RequestStage.ACCEPTED
    assert [e.seq for e in record.events] == [0]

    response = client.post(f"{SUBMIT}/{request_id}/cancel", headers=JSON)
    assert response.status_code == 200, response.text
    reply = CancelReply.model_validate(response.json())
    assert reply.accepted and reply.request_id == request_id

    record = RequestRecord.model_validate(client.get(f"{SUBMIT}/{request_id}").json())
    assert record.stage is RequestStage.CANCELED

    again = client.post(f"{SUBMIT}/{request_id}/cancel", headers=JSON)
    assert not CancelReply.model_validate(again.json()).accepted


def test_finished_record_holds_every_event(client):
    request_id = client.post(SUBMIT, json={"text": "Reach the mailbox"}).json()["request_id"]
    record = RequestRecord.model_validate(client.get(f"{SUBMIT}/{request_id}").json())
    assert record.stage is RequestStage.SUCCEEDED
    assert [e.seq for e in record.events] == [0, 1, 2, 3, 4]


def test_robots_lists_every_status_sorted(client):
    response = client.get("/api/v1/robots")
    assert response.status_code == 200
    statuses = [RobotStatus.model_validate(item) for item in response.json()]
    assert [s.robot for s in statuses] == ["bot1", "bot2"]


# ---------------------------------------------------------------- input errors


@pytest.mark.parametrize(
    "body",
    [b'{"text": "Reach the mailbox"', b"text=Reach+the+mailbox", b"", b"   ", b"\xff\xfe"],
)
def test_malformed_json_is_400(client, coordinator, body):
    response = client.post(SUBMIT, content=body, headers={"Content-Type": "application/json"})
    assert_error(response, 400, "invalid_request")
    assert coordinator.submissions == []


@pytest.mark.parametrize(
    ("body", "fragment"),
    [
        ({}, "missing"),
        ({"txt": "Reach the mailbox"}, "unknown field"),
        ({"text": ""}, "empty"),
        ({"text": "   \n\t "}, "empty"),
        ({"text": 42}, "string"),
        ({"text": None}, "string"),
        ({"text": "x" * (MAX_TEXT_LENGTH + 1)}, f"at most {MAX_TEXT_LENGTH}"),
        ({"text": "go", "request_id": "mine"}, "unknown field"),
        (["Reach the mailbox"], "JSON object"),
        ("Reach the mailbox", "JSON object"),
    ],
)
def test_invalid_submission_is_422_with_a_clear_message(client, coordinator, body, fragment):
    message = assert_error(client.post(SUBMIT, json=body), 422, "invalid_request")
    assert fragment in message
    assert coordinator.submissions == []


def test_text_limit_follows_settings(make_client, coordinator):
    client = make_client(GatewaySettings(max_text_length=10))
    assert client.post(SUBMIT, json={"text": "x" * 10}).status_code == 202
    message = assert_error(client.post(SUBMIT, json={"text": "x" * 11}), 422, "invalid_request")
    assert "at most 10" in message


def test_body_over_the_limit_is_413(make_client, coordinator):
    client = make_client(GatewaySettings(max_body_bytes=64))
    big = b'{"text": "' + b"x" * 100 + b'"}'
    assert_error(client.post(SUBMIT, content=big, headers=JSON), 413, "payload_too_large")

    def chunks() -> Iterator[bytes]:  # no Content-Length: the limit is enforced while reading
        yield big[:50]
        yield big[50:]

    assert_error(client.post(SUBMIT, content=chunks(), headers=JSON), 413, "payload_too_large")
    assert coordinator.submissions == []


def test_bad_robot_name_is_422(client):
    message = assert_error(
        client.post("/api/v1/robots/bad.name/requests", json={"text": "go"}), 422, "invalid_request"
    )
    assert "robot" in message


def test_unknown_path_and_method_use_the_error_shape(client):
    assert_error(client.get("/api/v1/nothing"), 404, "not_found")
    assert_error(client.get("/static/missing.js"), 404, "not_found")
    assert_error(client.delete(SUBMIT), 405, "method_not_allowed")
    # Every method of the path, though GET and POST are two routes.
    assert client.delete(SUBMIT).headers["allow"] == "GET, POST"


# ---------------------------------------------------------------- robot and coordinator errors


def test_unknown_robot_is_404(client, coordinator):
    response = client.post("/api/v1/robots/bot9/requests", json={"text": "Reach the mailbox"})
    assert "bot9" in assert_error(response, 404, "unknown_robot")
    assert coordinator.submissions == []


def test_no_coordinator_is_503(make_client, settings):
    client = make_client(settings)
    assert_error(client.post(SUBMIT, json={"text": "go"}), 503, "service_unavailable")
    assert_error(client.get("/api/v1/robots"), 503, "service_unavailable")
    assert_error(client.get(f"{SUBMIT}/abc"), 503, "service_unavailable")


def test_busy_robot_is_409(client, coordinator):
    coordinator.hold = True
    assert client.post(SUBMIT, json={"text": "Reach the mailbox"}).status_code == 202
    assert_error(client.post(SUBMIT, json={"text": "Reach the door"}), 409, "busy")


def test_coordinator_refusal_is_mapped(client, coordinator):
    coordinator.refuse_with = ErrorInfo(code=ErrorCode.INVALID_REQUEST, message="no verbs found")
    message = assert_error(client.post(SUBMIT, json={"text": "mailbox"}), 422, "invalid_request")
    assert message == "no verbs found"


def test_invalid_coordinator_reply_is_502(client, coordinator):
    coordinator.garbage_reply = True
    assert_error(client.post(SUBMIT, json={"text": "go"}), 502, "internal")


def test_silent_coordinator_is_504(make_client, coordinator):
    client = make_client(GatewaySettings(query_timeout_s=0.3))
    coordinator.stalling = True
    message = assert_error(client.post(SUBMIT, json={"text": "go"}), 504, "timeout")
    assert "0.3 s" in message


def test_unknown_request_is_404(client):
    assert_error(client.get(f"{SUBMIT}/nope"), 404, "unknown_request")
    assert_error(client.post(f"{SUBMIT}/nope/cancel", headers=JSON), 404, "unknown_request")


def test_request_of_unknown_robot_is_404(client):
    assert_error(client.get("/api/v1/robots/bot9/requests/abc"), 404, "unknown_robot")
    cancel = client.post("/api/v1/robots/bot9/requests/abc/cancel", headers=JSON)
    assert_error(cancel, 404, "unknown_robot")


def test_bad_request_id_is_422(client):
    assert_error(client.get(f"{SUBMIT}/a*b"), 422, "invalid_request")


# ---------------------------------------------------------------- API key


@pytest.fixture
def keyed(make_client: Callable[[GatewaySettings], TestClient], coordinator) -> TestClient:
    return make_client(GatewaySettings(api_key="s3cret"))


def test_api_key_is_required_when_configured(keyed):
    response = keyed.post(SUBMIT, json={"text": "go"})
    assert_error(response, 401, "unauthorized")
    assert response.headers["www-authenticate"] == "Bearer"
    wrong = {"Authorization": "Bearer nope"}
    assert_error(keyed.get("/api/v1/robots", headers=wrong), 401, "unauthorized")
    basic = {"Authorization": "Basic czNjcmV0"}
    assert_error(keyed.get("/api/v1/robots", headers=basic), 401, "unauthorized")
    assert_error(keyed.get(f"{SUBMIT}/abc"), 401, "unauthorized")


def test_api_key_opens_the_api(keyed):
    auth = {"Authorization": "Bearer s3cret"}
    assert keyed.post(SUBMIT, json={"text": "go"}, headers=auth).status_code == 202
    assert keyed.get("/api/v1/robots", headers=auth).status_code == 200


def test_health_and_page_need_no_key(keyed):
    assert keyed.get("/health").status_code == 200
    assert keyed.get("/").status_code == 200


# ---------------------------------------------------------------- page and OpenAPI


def test_page_serves_the_chat(client):
    response = client.get("/")
    assert response.status_code == 200
    assert response.headers["content-type"].startswith("text/html")
    assert '<form id="chat-form"' in response.text
    assert "default-src 'self'" in response.headers["content-security-policy"]
    for name in ("app.js", "requests.js"):
        script = client.get(f"/static/{name}")
        assert script.status_code == 200
        assert f'src="/static/{name}"' in response.text
        assert "innerHTML" not in script.text
    assert client.get("/static/style.css").status_code == 200


def test_openapi_documents_routes_and_the_error_shape(client):
    spec = client.get("/openapi.json").json()
    paths = spec["paths"]
    submit = paths["/api/v1/robots/{robot}/requests"]["post"]
    assert "text" in submit["requestBody"]["content"]["application/json"]["schema"]["properties"]
    assert set(submit["responses"]) >= {"202", "400", "404", "409", "413", "422", "503", "504"}
    error_ref = submit["responses"]["422"]["content"]["application/json"]["schema"]["$ref"]
    assert error_ref.endswith("/ServiceError")
    assert "/api/v1/robots/{robot}/requests/{request_id}" in paths
    assert "/api/v1/robots/{robot}/requests/{request_id}/cancel" in paths
    assert "/api/v1/robots" in paths and "/health" in paths
