"""The gateway on ZenohBus through a real router: bus threads, wildcard queries, liveliness."""

from __future__ import annotations

import threading
from collections.abc import Iterator

import pytest
from fastapi.testclient import TestClient

from gateway.app import create_app
from gateway.config import GatewaySettings
from shared import keys
from shared.messages import RequestEvent
from shared.settings import ZenohSettings
from shared.zenoh_bus import ZenohBus, open_session


@pytest.fixture
def buses(router: str) -> Iterator[tuple[ZenohBus, ZenohBus]]:
    settings = ZenohSettings(connect=[router])
    with open_session(settings) as gateway_session, open_session(settings) as robot_session:
        gateway_bus, coordinator_bus = ZenohBus(gateway_session), ZenohBus(robot_session)
        yield gateway_bus, coordinator_bus
        gateway_bus.close()
        coordinator_bus.close()


def test_gateway_over_a_real_router(buses, make_coordinator, recv):
    gateway_bus, coordinator_bus = buses
    coordinator = make_coordinator(coordinator_bus)
    # Scrambled and duplicated, and delivered on Zenoh's threads.
    coordinator.publish_order = lambda events: [e for e in reversed(events) for _ in (0, 1)]
    seen = threading.Event()
    watcher = gateway_bus.session.liveliness().declare_subscriber(
        keys.alive("coordinator"), lambda sample: seen.set(), history=True
    )
    assert seen.wait(5), "the coordinator's token never reached the gateway"
    watcher.undeclare()

    with TestClient(create_app(gateway_bus, GatewaySettings())) as client:
        assert client.get("/health").json()["status"] == "ok"
        assert [r["robot"] for r in client.get("/api/v1/robots").json()] == ["bot1", "bot2"]
        unknown = client.post("/api/v1/robots/bot9/requests", json={"text": "go"})
        assert unknown.status_code == 404 and unknown.json()["error"]["code"] == "unknown_robot"

        accepted = client.post("/api/v1/robots/bot1/requests", json={"text": "Reach the mailbox"})
        assert accepted.status_code == 202, accepted.text
        assert client.get(accepted.json()["events"]).json()["stage"] == "succeeded"

        with client.websocket_connect("/api/v1/robots/bot1/chat") as ws:
            ws.send_json({"text": "Reach the mailbox"})
            frame = recv(ws)
            assert frame["type"] == "accepted", frame
            events: list[RequestEvent] = []
            while not events or not events[-1].stage.terminal:
                events.append(RequestEvent.model_validate(recv(ws)["event"]))
            assert [e.seq for e in events] == [0, 1, 2, 3, 4]
