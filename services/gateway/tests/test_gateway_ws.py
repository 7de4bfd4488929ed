"""Chat websocket of the gateway against a coordinator double on an in-memory bus."""

from __future__ import annotations

import pytest
from starlette.websockets import WebSocketDisconnect

from gateway.config import GatewaySettings
from shared.messages import RequestEvent, RequestStage

CHAT = "/api/v1/robots/bot1/chat"


def follow_to_terminal(ws, recv, request_id: str) -> list[RequestEvent]:
    """Collect the event frames of one request up to its terminal event."""
    events: list[RequestEvent] = []
    while not events or not events[-1].stage.terminal:
        frame = recv(ws)
        assert frame["type"] == "event", frame
        events.append(RequestEvent.model_validate(frame["event"]))
        assert events[-1].request_id == request_id
    return events


def test_submission_streams_events_in_seq_order_to_the_terminal_one(client, coordinator, recv):
    # Published newest first and each twice: the gateway must reorder and deduplicate.
    coordinator.publish_order = lambda events: [e for e in reversed(events) for _ in (0, 1)]
    with client.websocket_connect(CHAT) as ws:
        ws.send_json({"text": "  Reach the mailbox ", "ref": "m1"})
        accepted = recv(ws)
        assert accepted["type"] == "accepted"
        assert accepted["ref"] == "m1"
        assert accepted["robot"] == "bot1"
        assert accepted["text"] == "Reach the mailbox"
        request_id = accepted["request_id"]
        assert coordinator.submissions[0].request_id == request_id

        events = follow_to_terminal(ws, recv, request_id)
        assert [e.seq for e in events] == [0, 1, 2, 3, 4]
        assert [e.stage for e in events] == [
            RequestStage.ACCEPTED,
            RequestStage.LOCATING,
            RequestStage.NAVIGATING,
            RequestStage.NAVIGATING,
            RequestStage.SUCCEEDED,
        ]
        assert events[1].reply == "I'll take you to the mailbox."
        assert events[3].progress is not None and events[3].progress.distance_remaining == 1.0

        # The socket stays usable after a request ended.
        ws.send_json({"text": "Reach the door"})
        assert recv(ws)["type"] == "accepted"


def test_lost_event_is_filled_from_the_record(make_client, coordinator, recv):
    client = make_client(GatewaySettings(event_check_s=0.2))
    coordinator.drop_seqs = {2}
    with client.websocket_connect(CHAT) as ws:
        ws.send_json({"text": "Reach the mailbox"})
        request_id = recv(ws)["request_id"]
        events = follow_to_terminal(ws, recv, request_id)
        assert [e.seq for e in events] == [0, 1, 2, 3, 4]


def test_silent_request_is_followed_through_the_record(make_client, coordinator, recv):
    # Only seq 0 is published; the rest are recorded but never arrive as publications.
    client = make_client(GatewaySettings(event_check_s=0.2))
    coordinator.drop_seqs = {1, 2, 3, 4}
    with client.websocket_connect(CHAT) as ws:
        ws.send_json({"text": "Reach the mailbox"})
        request_id = recv(ws)["request_id"]
        assert [e.seq for e in follow_to_terminal(ws, recv, request_id)] == [0, 1, 2, 3, 4]


@pytest.mark.parametrize(
    ("frame", "fragment"),
    [
        ("not json", "not valid JSON"),
        ("[1, 2]", "JSON object"),
        ('{"text": ""}', "empty"),
        ('{"text": 3}', "string"),
        ('{"message": "hi"}', "unknown field"),
        ('{"type": "dance"}', "unknown frame type"),
        ('{"type": "cancel"}', "request_id"),
        ('{"type": "cancel", "request_id": "a/b"}', "request_id"),
        ('{"text": "go", "ref": 5}', "ref"),
    ],
)
def test_bad_frame_gets_an_error_frame_and_the_socket_stays_open(
    client, coordinator, recv, frame, fragment
):
    with client.websocket_connect(CHAT) as ws:
        ws.send_text(frame)
        error = recv(ws)
        assert error["type"] == "error"
        assert error["error"]["code"] == "invalid_request"
        assert fragment in error["error"]["message"]
        ws.send_json({"text": "Reach the mailbox"})
        assert recv(ws)["type"] == "accepted"
    assert coordinator.submissions[0].text == "Reach the mailbox"


def test_binary_and_oversized_frames_get_error_frames(make_client, coordinator, recv):
    client = make_client(GatewaySettings(max_body_bytes=100))
    with client.websocket_connect(CHAT) as ws:
        ws.send_bytes(b'{"text": "go"}')
        assert recv(ws)["error"]["code"] == "invalid_request"
        ws.send_json({"text": "x" * 200})
        assert recv(ws)["error"]["code"] == "payload_too_large"
        ws.send_json({"text": "go"})
        assert recv(ws)["type"] == "accepted"


def test_concurrent_requests_on_one_socket(client, coordinator, recv):
    coordinator.hold = True
    coordinator.busy_when_active = False
    with client.websocket_connect(CHAT) as ws:
        ws.send_json({"text": "Reach the mailbox", "ref": "a"})
        ws.send_json({"text": "Reach the door", "ref": "b"})
        ids: dict[str, str] = {}
        events: dict[str, list[RequestEvent]] = {}
        while len(ids) < 2 or any(len(v) < 1 for v in events.values()):
            frame = recv(ws)
            if frame["type"] == "accepted":
                ids[frame["ref"]] = frame["request_id"]
                events.setdefault(frame["request_id"], [])
            else:
                assert frame["type"] == "event"
                event = RequestEvent.model_validate(frame["event"])
                events.setdefault(event.request_id, []).append(event)
        assert set(ids) == {"a", "b"} and ids["a"] != ids["b"]

        coordinator.run_script(ids["b"])
        coordinator.run_script(ids["a"])
        while not all(v and v[-1].stage.terminal for v in events.values()):
            frame = recv(ws)
            assert frame["type"] == "event", frame
            event = RequestEvent.model_validate(frame["event"])
            events[event.request_id].append(event)
        for request_id in ids.values():
            assert [e.seq for e in events[request_id]] == [0, 1, 2, 3, 4]


def test_cancel_over_the_socket(client, coordinator, recv):
    coordinator.hold = True
    with client.websocket_connect(CHAT) as ws:
        ws.send_json({"text": "Reach the mailbox"})
        request_id = recv(ws)["request_id"]
        assert RequestEvent.model_validate(recv(ws)["event"]).stage is RequestStage.ACCEPTED
        ws.send_json({"type": "cancel", "request_id": request_id, "ref": "c1"})
        frames = [recv(ws), recv(ws)]
        [reply] = [f for f in frames if f["type"] == "cancel_reply"]
        [event] = [f for f in frames if f["type"] == "event"]
        assert reply["ref"] == "c1"
        assert reply["reply"]["accepted"] is True
        assert event["event"]["stage"] == "canceled" and event["event"]["seq"] == 1

        ws.send_json({"type": "cancel", "request_id": "unknown1"})
        error = recv(ws)
        assert error["type"] == "error"
        assert error["error"]["code"] == "unknown_request"
        assert error["request_id"] == "unknown1"


def test_refused_submission_gets_an_error_frame(client, coordinator, recv):
    coordinator.hold = True
    with client.websocket_connect(CHAT) as ws:
        ws.send_json({"text": "Reach the mailbox"})
        assert recv(ws)["type"] == "accepted"
        assert recv(ws)["type"] == "event"
        ws.send_json({"text": "Reach the door", "ref": "second"})
        error = recv(ws)
        assert error == {
            "type": "error",
            "error": {"code": "busy", "message": "bot1 is busy with another request"},
            "request_id": None,
            "ref": "second",
        }


def test_unknown_robot_gets_an_error_frame_then_4404(client, recv):
    with client.websocket_connect("/api/v1/robots/bot9/chat") as ws:
        assert recv(ws)["error"]["code"] == "unknown_robot"
        with pytest.raises(WebSocketDisconnect) as closed:
            recv(ws)
    assert closed.value.code == 4404


def test_no_coordinator_closes_with_4503(make_client, settings, recv):
    with make_client(settings).websocket_connect(CHAT) as ws:
        assert recv(ws)["error"]["code"] == "service_unavailable"
        with pytest.raises(WebSocketDisconnect) as closed:
            recv(ws)
    assert closed.value.code == 4503


def closed_with(ws, recv, code: str, close: int) -> str:
    """Receive the one error frame of a refused socket, then its close; return the message."""
    frame = recv(ws)
    assert frame["type"] == "error" and frame["error"]["code"] == code, frame
    with pytest.raises(WebSocketDisconnect) as closed:
        recv(ws)
    assert closed.value.code == close
    message: str = frame["error"]["message"]
    return message


def test_api_key_on_the_socket(make_client, coordinator, recv):
    client = make_client(GatewaySettings(api_key="s3cret", auth_timeout_s=0.3))
    with client.websocket_connect(CHAT) as ws:  # no header, no auth frame in time
        assert "within 0.3 s" in closed_with(ws, recv, "unauthorized", 4401)
    with client.websocket_connect(CHAT) as ws:  # a submission is not an auth frame
        ws.send_json({"text": "go"})
        closed_with(ws, recv, "unauthorized", 4401)
    with client.websocket_connect(CHAT) as ws:
        ws.send_json({"type": "auth", "api_key": "wrong"})
        assert "not valid" in closed_with(ws, recv, "unauthorized", 4401)
    # A key in the URL is refused, even the right one: logs and proxies would keep it.
    with client.websocket_connect(f"{CHAT}?api_key=s3cret") as ws:
        assert "URL" in closed_with(ws, recv, "unauthorized", 4401)

    # What the chat page does: the key as the first frame.
    with client.websocket_connect(CHAT) as ws:
        ws.send_json({"type": "auth", "api_key": "s3cret"})
        assert recv(ws) == {"type": "authenticated", "client": "default"}
        ws.send_json({"type": "auth", "api_key": "s3cret"})  # only taken first
        assert recv(ws)["error"]["code"] == "invalid_request"
        ws.send_json({"text": "go"})
        assert recv(ws)["type"] == "accepted"
    headers = {"Authorization": "Bearer s3cret"}
    with client.websocket_connect(CHAT, headers=headers) as ws:
        ws.send_json({"text": "go"})
        assert recv(ws)["type"] == "accepted"
    assert len(coordinator.submissions) == 2


def test_an_open_gateway_answers_an_auth_frame(client, coordinator, recv):
    # The page sends a key it still holds; a gateway without keys lets anyone in.
    with client.websocket_connect(CHAT) as ws:
        ws.send_json({"type": "auth", "api_key": "old"})
        assert recv(ws) == {"type": "authenticated", "client": "address testclient"}
        ws.send_json({"text": "go"})
        assert recv(ws)["type"] == "accepted"


def test_idle_socket_is_closed_with_4408(make_client, coordinator, recv):
    client = make_client(GatewaySettings(ws_idle_timeout_s=0.2))
    with client.websocket_connect(CHAT) as ws:
        with pytest.raises(WebSocketDisconnect) as closed:
            recv(ws)
    assert closed.value.code == 4408
