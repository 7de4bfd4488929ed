"""The gateway on ZenohBus through a real router: bus threads, wildcard queries, liveliness."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import ExitStack

import httpx
import pytest
from fastapi.testclient import TestClient

from gateway.app import create_app
from gateway.config import GatewaySettings
from shared import keys
from shared.messages import RequestEvent
from shared.settings import ZenohSettings
from shared.zenoh_bus import ZenohBus, open_session
from tooling.procs import free_port, router_process, wait_until

from .conftest import CoordinatorDouble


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
    wait_for_coordinator(gateway_bus)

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


def wait_for_coordinator(bus: ZenohBus, timeout: float = 15.0) -> None:
    deadline = time.monotonic() + timeout
    while not bus.alive(keys.alive("coordinator"), timeout=1.0):
        assert time.monotonic() < deadline, "the coordinator's token never reached the gateway"
        time.sleep(0.1)


def test_a_router_restart_ends_in_one_terminal_event(recv):
    """Kill the router mid-request, finish the request while it is down (its events published
    into the void), bring it back: the socket gets the missing events from the record, once."""
    port = free_port()
    settings = ZenohSettings(connect=[f"tcp/127.0.0.1:{port}"])
    with ExitStack() as stack:
        first_router = ExitStack()
        first_router.enter_context(router_process(port))
        stack.callback(first_router.close)
        gateway_bus = ZenohBus(stack.enter_context(open_session(settings)))
        coordinator_bus = ZenohBus(stack.enter_context(open_session(settings)))
        stack.callback(gateway_bus.close)
        stack.callback(coordinator_bus.close)
        coordinator = CoordinatorDouble(coordinator_bus, robots=("bot1",))
        stack.callback(coordinator.close)
        coordinator.hold = True
        wait_for_coordinator(gateway_bus)
        app = create_app(gateway_bus, GatewaySettings(event_check_s=0.3, record_retry_s=60))
        client = stack.enter_context(TestClient(app))
        ws = stack.enter_context(client.websocket_connect("/api/v1/robots/bot1/chat"))
        ws.send_json({"text": "Reach the mailbox"})
        request_id = recv(ws)["request_id"]
        assert recv(ws)["event"]["seq"] == 0

        first_router.close()
        coordinator.run_script(request_id)
        stack.enter_context(router_process(port))

        seqs: list[int] = []
        while not seqs or seqs[-1] != 4:
            frame = recv(ws, timeout=60)
            assert frame["type"] == "event", frame
            seqs.append(frame["event"]["seq"])
        assert seqs == [1, 2, 3, 4]
        ws.send_json({"type": "cancel", "request_id": "sentinel", "ref": "s"})
        assert recv(ws, timeout=10)["ref"] == "s"  # no second terminal event before it


def _gateway_process(router: str, port: int) -> subprocess.Popen[str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("LANGNAV_GATEWAY_")}
    env |= {"LANGNAV_ZENOH_CONNECT": json.dumps([router]), "LANGNAV_GATEWAY_PORT": str(port)}
    return subprocess.Popen(
        [sys.executable, "-m", "gateway"], env=env, stderr=subprocess.PIPE, text=True
    )


@pytest.mark.parametrize("stop", [signal.SIGINT, signal.SIGTERM])
def test_the_gateway_process_serves_announces_itself_and_stops_cleanly(router, stop):
    port = free_port()
    proc = _gateway_process(router, port)
    try:
        with open_session(ZenohSettings(connect=[router])) as session:
            bus = ZenohBus(session)
            try:
                wait_until(
                    lambda: bool(bus.alive(keys.alive("gateway"), timeout=1.0)),
                    timeout=30,  # the start-up imports take 10+ s on a loaded machine
                    what="the gateway's liveliness token",
                )
                # Listening by the time the log says so, which it does after the token.
                wait_until(
                    lambda: _answers(f"http://127.0.0.1:{port}/health/live"),
                    timeout=30,
                    what="the gateway's HTTP port",
                )
                proc.send_signal(stop)
                assert proc.wait(timeout=20) == 0
                wait_until(
                    lambda: not bus.alive(keys.alive("gateway"), timeout=1.0),
                    timeout=10,
                    what="the gateway's token withdrawn",
                )
            finally:
                bus.close()
    finally:
        if proc.poll() is None:
            proc.kill()
        proc.communicate(timeout=5)


def _answers(url: str) -> bool:
    try:
        return bool(httpx.get(url, timeout=2).json() == {"status": "live"})
    except httpx.TransportError:
        return False


def test_a_gateway_whose_port_is_taken_stops_with_the_reason(router):
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        proc = _gateway_process(router, taken.getsockname()[1])
        try:
            _, stderr = proc.communicate(timeout=60)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.communicate(timeout=5)
    assert proc.returncode == 1
    assert "could not serve on http://127.0.0.1:" in stderr
    assert "Traceback" not in stderr
