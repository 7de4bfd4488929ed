"""The gateway on a real uvicorn server (HTTP and websocket over TCP on 127.0.0.1)."""

from __future__ import annotations

import json
import socket
import threading
from collections.abc import Iterator

import httpx
import pytest
import uvicorn
from websockets.sync.client import connect

from gateway.adapters.service import GatewayService
from gateway.app import create_app
from gateway.config import GatewaySettings
from shared.memory_bus import InMemoryBus
from shared.messages import RequestEvent
from tooling.procs import free_port


@pytest.fixture
def server_url(bus: InMemoryBus, coordinator) -> Iterator[str]:
    sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    sock.bind(("127.0.0.1", 0))
    # Listening before uvicorn starts: early clients wait in the backlog, no start-up polling.
    sock.listen()
    port = sock.getsockname()[1]
    config = uvicorn.Config(
        create_app(bus, GatewaySettings(port=port)), log_level="warning", lifespan="off"
    )
    server = uvicorn.Server(config)
    thread = threading.Thread(target=server.run, kwargs={"sockets": [sock]}, daemon=True)
    thread.start()
    try:
        yield f"127.0.0.1:{port}"
    finally:
        server.should_exit = True
        thread.join(timeout=10)
        sock.close()
    assert not thread.is_alive()


def test_real_server_serves_http_and_the_chat_socket(server_url, coordinator):
    with httpx.Client(base_url=f"http://{server_url}", timeout=10) as http:
        assert http.get("/health").json()["status"] == "ok"
        assert '<form id="chat-form"' in http.get("/").text
        # Exactly what the README's curl example sends.
        response = http.post(
            "/api/v1/robots/bot1/requests",
            content=b'{"text": "Reach the mailbox"}',
            headers={"Content-Type": "application/json"},
        )
        assert response.status_code == 202, response.text
        record = http.get(response.json()["events"]).json()
        assert record["stage"] == "succeeded"

    with connect(f"ws://{server_url}/api/v1/robots/bot1/chat", open_timeout=10) as ws:
        ws.send(json.dumps({"text": "Reach the mailbox", "ref": "r1"}))
        accepted = json.loads(ws.recv(timeout=5))
        assert accepted["type"] == "accepted" and accepted["ref"] == "r1"
        seqs = []
        while True:
            frame = json.loads(ws.recv(timeout=5))
            event = RequestEvent.model_validate(frame["event"])
            seqs.append(event.seq)
            if event.stage.terminal:
                break
        assert seqs == [0, 1, 2, 3, 4]


def _service(bus: InMemoryBus, lost: threading.Event) -> GatewayService:
    settings = GatewaySettings(port=free_port(), query_timeout_s=2.0)
    service = GatewayService(bus, settings, on_lost=lost.set)
    service.start()
    assert httpx.get(f"http://127.0.0.1:{settings.port}/health/live", timeout=5).status_code == 200
    return service


def test_a_gateway_whose_server_stops_on_its_own_stops_its_process(bus):
    lost = threading.Event()
    service = _service(bus, lost)
    server = service._server
    assert server is not None
    server.should_exit = True  # uvicorn leaves its loop as if it had failed
    assert lost.wait(10), "the process was not told to stop"
    with pytest.raises(SystemExit, match="stopped serving on its own"):
        service.close()  # so the process exits 1 and is restarted


def test_a_gateway_closed_on_purpose_stops_quietly(bus):
    lost = threading.Event()
    service = _service(bus, lost)
    service.close()
    assert not lost.is_set()
