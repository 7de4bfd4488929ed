"""Nothing lost on the chat socket (issue 13, item 3): a client resumes a request from its last
seq and gets what it missed from the record; across an outage (coordinator out of reach, the
subscription lost) the gateway keeps asking for the record, subscribes anew, and every client
sees each event once and exactly one terminal event."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import pytest

from gateway.config import GatewaySettings
from shared import keys
from shared.bus import Closeable, Sample
from shared.memory_bus import InMemoryBus

from .conftest import CoordinatorDouble, receive_frame

CHAT = "/api/v1/robots/bot1/chat"
SUBMIT = "/api/v1/robots/bot1/requests"


def events_until_terminal(ws) -> list[int]:
    """Collect event seqs up to the terminal event (any other frame fails the test)."""
    seqs: list[int] = []
    while True:
        frame = receive_frame(ws)
        assert frame["type"] == "event", frame
        seqs.append(frame["event"]["seq"])
        if frame["event"]["stage"] in ("succeeded", "failed", "canceled"):
            return seqs


def assert_quiet(ws) -> None:
    """Nothing more arrives for this socket: a sentinel's answer is the next frame."""
    ws.send_json({"type": "cancel", "request_id": "sentinel", "ref": "sentinel"})
    frame = receive_frame(ws)
    assert frame["ref"] == "sentinel", frame


def test_resume_sends_only_what_the_client_missed(client, coordinator):
    request_id = client.post(SUBMIT, json={"text": "Reach the mailbox"}).json()["request_id"]
    with client.websocket_connect(CHAT) as ws:
        ws.send_json({"type": "resume", "request_id": request_id, "seq": 1, "ref": "r"})
        assert receive_frame(ws) == {
            "type": "resumed",
            "request_id": request_id,
            "robot": "bot1",
            "stage": "succeeded",
            "seq": 1,
            "ref": "r",
        }
        assert events_until_terminal(ws) == [2, 3, 4]
        assert_quiet(ws)
        ws.send_json({"type": "resume", "request_id": request_id})  # seq -1: everything
        assert receive_frame(ws)["type"] == "resumed"
        assert events_until_terminal(ws) == [0, 1, 2, 3, 4]
        # A client that has the terminal event gets nothing more, and the socket goes on.
        ws.send_json({"type": "resume", "request_id": request_id, "seq": 4})
        assert receive_frame(ws)["seq"] == 4
        assert_quiet(ws)


def test_resume_of_a_running_request_follows_it_live(client, coordinator):
    coordinator.hold = True
    with client.websocket_connect(CHAT) as first:
        first.send_json({"text": "Reach the mailbox"})
        request_id = receive_frame(first)["request_id"]
        assert receive_frame(first)["event"]["seq"] == 0
    # The first socket is gone (a reload, a lost link); a new one picks the request up.
    with client.websocket_connect(CHAT) as ws, client.websocket_connect(CHAT) as other:
        ws.send_json({"type": "resume", "request_id": request_id, "seq": 0})
        other.send_json({"type": "resume", "request_id": request_id, "seq": -1})
        assert receive_frame(ws)["stage"] == "accepted"
        assert receive_frame(other)["stage"] == "accepted"
        assert receive_frame(other)["event"]["seq"] == 0
        # The same request resumed twice on one socket would stream it twice: refused.
        ws.send_json({"type": "resume", "request_id": request_id, "ref": "again"})
        again = receive_frame(ws)
        assert again["type"] == "error" and again["ref"] == "again"
        assert "already" in again["error"]["message"]
        coordinator.run_script(request_id)
        assert events_until_terminal(ws) == [1, 2, 3, 4]
        assert events_until_terminal(other) == [1, 2, 3, 4]
        assert_quiet(ws)
        assert_quiet(other)


def test_resume_of_an_unknown_request_is_an_error_frame(client):
    with client.websocket_connect(CHAT) as ws:
        ws.send_json({"type": "resume", "request_id": "nope", "seq": 3})
        frame = receive_frame(ws)
        assert frame["type"] == "error"
        assert frame["error"]["code"] == "unknown_request"
        assert frame["request_id"] == "nope"


# ---------------------------------------------------------------- outages


@dataclass
class _Subscription:
    key: str
    deaf: bool = False
    closed: bool = False


class OutageBus(InMemoryBus):
    """An in-memory bus whose subscriptions an outage cuts: still declared, they hear nothing."""

    def __init__(self) -> None:
        super().__init__()
        self._subscriptions: list[_Subscription] = []

    def subscribe(self, key: str, callback: Callable[[Sample], None]) -> Closeable:
        state = _Subscription(key)
        self._subscriptions.append(state)
        handle = super().subscribe(key, lambda sample: None if state.deaf else callback(sample))

        class Handle:
            def close(self) -> None:
                state.closed = True
                handle.close()

        return Handle()

    def outage(self) -> None:
        """Cut every subscription declared so far (as a router restart may)."""
        for state in self._subscriptions:
            state.deaf = True

    def hearing(self, key: str) -> int:
        """Count the open subscriptions on ``key`` that still receive."""
        return sum(1 for s in self._subscriptions if s.key == key and not (s.deaf or s.closed))


@pytest.fixture
def outage_bus():
    bus = OutageBus()
    yield bus
    bus.close()


def test_an_outage_ends_with_one_terminal_event_from_the_record(outage_bus, recv):
    from fastapi.testclient import TestClient

    from gateway.app import create_app

    coordinator = CoordinatorDouble(outage_bus, robots=("bot1",))
    coordinator.hold = True
    coordinator.busy_when_active = False
    settings = GatewaySettings(event_check_s=0.1, record_retry_s=30)
    try:
        with TestClient(create_app(outage_bus, settings)) as client:
            with client.websocket_connect(CHAT) as ws:
                ws.send_json({"text": "Reach the mailbox", "ref": "a"})
                ws.send_json({"text": "Reach the door", "ref": "b"})
                ids: dict[str, str] = {}
                firsts = 0
                while len(ids) < 2 or firsts < 2:
                    frame = recv(ws)
                    if frame["type"] == "accepted":
                        ids[frame["ref"]] = frame["request_id"]
                    else:
                        assert frame["event"]["seq"] == 0, frame
                        firsts += 1
                # The router goes: the coordinator is out of reach and the subscription deaf.
                coordinator.go_away()
                outage_bus.outage()
                coordinator.run_script(ids["a"])  # published into the void, recorded
                # Nothing (no error frame: the gateway keeps asking) while it lasts.
                with pytest.raises(TimeoutError):
                    recv(ws, timeout=0.6)
                coordinator.come_back()
                seqs_a: list[int] = []
                while not seqs_a or seqs_a[-1] != 4:
                    frame = recv(ws)
                    assert frame["type"] == "event", frame
                    if frame["event"]["request_id"] == ids["a"] and frame["event"]["seq"]:
                        seqs_a.append(frame["event"]["seq"])
                assert seqs_a == [1, 2, 3, 4]
                # The robot's subscription was declared anew: it hears again.
                assert outage_bus.hearing(keys.request_events("bot1")) == 1
                coordinator.run_script(ids["b"])
                seqs_b: list[int] = []
                while not seqs_b or seqs_b[-1] != 4:
                    frame = recv(ws)
                    assert frame["type"] == "event", frame
                    assert frame["event"]["request_id"] == ids["b"], frame
                    if frame["event"]["seq"]:
                        seqs_b.append(frame["event"]["seq"])
                assert seqs_b == [1, 2, 3, 4]
                assert_quiet(ws)
    finally:
        coordinator.close()


def test_a_record_out_of_reach_too_long_is_an_error_frame(make_client, coordinator, recv):
    client = make_client(GatewaySettings(event_check_s=0.1, record_retry_s=0.3))
    coordinator.hold = True
    with client.websocket_connect(CHAT) as ws:
        ws.send_json({"text": "Reach the mailbox", "ref": "m"})
        request_id = recv(ws)["request_id"]
        assert recv(ws)["event"]["seq"] == 0
        coordinator.go_away()
        frame = recv(ws)
        assert frame["type"] == "error" and frame["request_id"] == request_id
        assert frame["error"]["code"] == "service_unavailable"
        assert "resume" in frame["error"]["message"]
        # Back again: the client resumes and gets the rest.
        coordinator.come_back()
        coordinator.run_script(request_id)
        ws.send_json({"type": "resume", "request_id": request_id, "seq": 0})
        assert recv(ws)["type"] == "resumed"
        assert events_until_terminal(ws) == [1, 2, 3, 4]
