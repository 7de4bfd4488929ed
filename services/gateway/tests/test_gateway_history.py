"""A robot's history over REST and the chat socket's ``follow``: requests of any client."""

from __future__ import annotations

from typing import Any

import pytest

from gateway.config import GatewaySettings
from shared import keys
from shared.bus import query_model
from shared.messages import RequestEvent, RequestRecord, RequestStage, SubmitReply, SubmitRequest
from shared.messages import encode as encode_message

from .conftest import JSON, assert_error

HISTORY = "/api/v1/robots/bot1/requests"
CHAT = "/api/v1/robots/bot1/chat"


def submit(client, text: str) -> str:
    response = client.post(HISTORY, json={"text": text}, headers=JSON)
    assert response.status_code == 202, response.text
    request_id: str = response.json()["request_id"]
    return request_id


def submit_over_zenoh(coordinator, text: str, request_id: str, robot: str = "bot1") -> None:
    """Submit as another app would, straight to the coordinator's queryable."""
    reply = query_model(
        coordinator.bus,
        keys.requests(robot),
        SubmitReply,
        encode_message(SubmitRequest(text=text, request_id=request_id)),
        timeout=5.0,
        service="coordinator",
    )
    assert reply.accepted


def test_history_pages_newest_first(client, coordinator):
    ids = []
    for i in range(3):
        ids.append(submit(client, f"request {i}"))
    first = client.get(HISTORY, params={"limit": 2})
    assert first.status_code == 200, first.text
    page = first.json()
    assert [r["request_id"] for r in page["records"]] == [ids[2], ids[1]]
    assert page["records"][0]["stage"] == "succeeded"
    assert len(page["records"][0]["events"]) == 5
    assert page["next_before"] == page["records"][-1]["created"]
    rest = client.get(HISTORY, params={"limit": 2, "before": page["next_before"]}).json()
    assert [r["request_id"] for r in rest["records"]] == [ids[0]]
    assert rest["next_before"] is None
    everything = client.get(HISTORY).json()
    assert len(everything["records"]) == 3 and everything["next_before"] is None
    # The other robot's requests are its own.
    assert client.get("/api/v1/robots/bot2/requests").json()["records"] == []


@pytest.mark.parametrize(
    ("params", "fragment"),
    [
        ({"limit": 0}, "limit"),
        ({"limit": 101}, "limit"),
        ({"limit": "ten"}, "limit"),
        ({"before": -1}, "before"),
        ({"before": "yesterday"}, "before"),
    ],
)
def test_bad_paging_is_422(client, params, fragment):
    assert fragment in assert_error(client.get(HISTORY, params=params), 422, "invalid_request")


def test_history_of_an_unknown_robot_is_404(client):
    assert "bot9" in assert_error(client.get("/api/v1/robots/bot9/requests"), 404, "unknown_robot")


def test_history_without_a_coordinator_is_503(make_client, settings):
    client = make_client(settings)
    assert_error(client.get(HISTORY), 503, "service_unavailable")


def test_openapi_documents_the_history(client):
    spec = client.get("/openapi.json").json()
    listing = spec["paths"]["/api/v1/robots/{robot}/requests"]["get"]
    params = {p["name"]: p for p in listing["parameters"]}
    assert set(params) == {"robot", "limit", "before"}
    assert params["limit"]["schema"]["maximum"] == 100
    assert listing["responses"]["200"]["content"]["application/json"]["schema"]["$ref"].endswith(
        "/RequestPage"
    )
    assert {"404", "422", "503"} <= set(listing["responses"])


def frames_until_terminal(ws, recv, request_id: str) -> list[dict[str, Any]]:
    frames = []
    while True:
        frame = recv(ws)
        frames.append(frame)
        if frame["type"] == "event" and frame["event"]["request_id"] == request_id:
            if RequestStage(frame["event"]["stage"]).terminal:
                return frames


def test_a_follower_sees_requests_of_other_clients_live(client, coordinator, recv):
    coordinator.hold = True
    with client.websocket_connect(CHAT) as ws:
        ws.send_json({"type": "follow", "ref": "f1"})
        assert recv(ws) == {"type": "following", "robot": "bot1", "ref": "f1"}
        submit_over_zenoh(coordinator, "Reach the door", "zenoh-1")
        followed = recv(ws)
        assert followed["type"] == "followed"
        record = RequestRecord.model_validate(followed["record"])
        assert (record.request_id, record.text) == ("zenoh-1", "Reach the door")
        assert [e.stage for e in record.events] == [RequestStage.ACCEPTED]
        coordinator.run_script("zenoh-1")
        frames = frames_until_terminal(ws, recv, "zenoh-1")
        seqs = [RequestEvent.model_validate(f["event"]).seq for f in frames]
        assert seqs == [1, 2, 3, 4]  # after the record's, each once

        # The socket's own request is not announced again as followed.
        ws.send_json({"text": "Reach the mailbox"})
        accepted = recv(ws)
        assert accepted["type"] == "accepted"
        coordinator.run_script(accepted["request_id"])
        own = frames_until_terminal(ws, recv, accepted["request_id"])
        assert [f["type"] for f in own] == ["event"] * 5
        # Nor is an ended request brought back by another follow.
        ws.send_json({"type": "follow"})
        assert recv(ws)["type"] == "following"
        submit_over_zenoh(coordinator, "Reach the chair", "zenoh-2")
        assert recv(ws)["record"]["request_id"] == "zenoh-2"


def test_follow_starts_with_the_active_request(client, coordinator, recv):
    coordinator.hold = True
    submit_over_zenoh(coordinator, "Reach the door", "running")
    with client.websocket_connect(CHAT) as ws:
        ws.send_json({"type": "follow"})
        assert recv(ws)["type"] == "following"
        followed = recv(ws)
        assert followed["record"]["request_id"] == "running"
        ws.send_json({"type": "cancel", "request_id": "running"})
        frames = [recv(ws), recv(ws)]
        assert {f["type"] for f in frames} == {"cancel_reply", "event"}
        [event] = [f["event"] for f in frames if f["type"] == "event"]
        assert (event["stage"], event["seq"]) == ("canceled", 1)


def test_a_resumed_request_is_not_followed_twice(client, coordinator, recv):
    coordinator.hold = True
    submit_over_zenoh(coordinator, "Reach the door", "running")
    with client.websocket_connect(CHAT) as ws:
        ws.send_json({"type": "resume", "request_id": "running", "seq": 0})
        assert recv(ws)["type"] == "resumed"
        ws.send_json({"type": "follow"})
        assert recv(ws)["type"] == "following"
        coordinator.run_script("running")
        frames = frames_until_terminal(ws, recv, "running")
        assert [f["type"] for f in frames] == ["event"] * 4


def test_a_follower_adopts_a_request_whose_events_were_lost(make_client, coordinator, recv):
    client = make_client(GatewaySettings(event_check_s=0.2))
    coordinator.hold = True
    coordinator.drop_seqs = {0}  # its accepted event never reaches the gateway
    with client.websocket_connect(CHAT) as ws:
        ws.send_json({"type": "follow"})
        assert recv(ws)["type"] == "following"
        submit_over_zenoh(coordinator, "Reach the door", "unheard")
        # Found through the robot's status, asked again while the events are silent.
        followed = recv(ws)
        assert followed["type"] == "followed"
        assert followed["record"]["request_id"] == "unheard"
