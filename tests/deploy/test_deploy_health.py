"""The healthcheck probe (``python -m shared.health``) against a real router and service."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
from collections.abc import Iterator
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

import pytest

from shared.health import probe
from shared.settings import ZenohSettings
from tooling.procs import free_port, service_process, wait_until


def _probe_cli(router: str, *args: str) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "LANGNAV_ZENOH_CONNECT": json.dumps([router])}
    return subprocess.run(
        [sys.executable, "-m", "shared.health", *args],
        env=env,
        capture_output=True,
        text=True,
        timeout=30,
    )


@pytest.fixture(scope="module")
def grounding(router: str) -> Iterator[subprocess.Popen[bytes]]:
    """Run the grounding service (default instance name) as the compose container would."""
    with service_process(
        "grounding",
        router=router,
        env={"LANGNAV_GROUNDING_INSTANCE": None},
        stop_signal=signal.SIGINT,
    ) as proc:
        yield proc


class _Handler(BaseHTTPRequestHandler):
    def do_GET(self) -> None:  # noqa: N802 - http.server's name
        self.send_response(200 if self.path == "/health" else 503)
        self.end_headers()

    def log_message(self, format: str, *args: object) -> None:  # noqa: A002 - base signature
        pass


@pytest.fixture(scope="module")
def http_port() -> Iterator[int]:
    """Serve 200 on /health and 503 elsewhere on a loopback port."""
    server = ThreadingHTTPServer(("127.0.0.1", 0), _Handler)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    yield int(server.server_address[1])
    server.shutdown()
    server.server_close()
    thread.join(timeout=5)


def test_a_running_service_is_healthy_and_others_are_not(
    router: str, grounding: subprocess.Popen[bytes]
) -> None:
    zenoh = ZenohSettings(connect=[router])
    wait_until(
        lambda: not probe("grounding", zenoh_settings=zenoh, timeout=0.5),
        timeout=30,
        what="the grounding service's token",
    )
    assert _probe_cli(router, "grounding").returncode == 0
    [problem] = probe("vlm", zenoh_settings=zenoh, timeout=0.5)
    assert "langnav/v1/alive/vlm/" in problem
    # Another host's instance name does not count as this host's.
    assert probe("grounding", instance="elsewhere-1", zenoh_settings=zenoh, timeout=0.5)
    assert not probe("grounding", instance="*", zenoh_settings=zenoh, timeout=0.5)
    failed = _probe_cli(router, "vlm", "--timeout", "0.5")
    assert failed.returncode == 1 and "unhealthy: no liveliness token" in failed.stderr


def test_a_stopped_service_is_unhealthy(router: str, grounding: subprocess.Popen[bytes]) -> None:
    zenoh = ZenohSettings(connect=[router])
    wait_until(
        lambda: not probe("grounding", zenoh_settings=zenoh, timeout=0.5),
        timeout=30,
        what="the grounding service's token",
    )
    grounding.send_signal(signal.SIGINT)
    grounding.wait(timeout=15)
    wait_until(
        lambda: bool(probe("grounding", zenoh_settings=zenoh, timeout=0.5)),
        timeout=10,
        what="the token of the stopped service to go",
    )


def test_no_router_is_unhealthy() -> None:
    [problem] = probe("vlm", zenoh_settings=ZenohSettings(connect=[f"tcp/127.0.0.1:{free_port()}"]))
    assert problem.startswith("cannot reach the router")


def test_urls_must_answer_2xx(http_port: int) -> None:
    base = f"http://127.0.0.1:{http_port}"
    assert probe(None, urls=[f"{base}/health"]) == []
    [problem] = probe(None, urls=[f"{base}/other"])
    assert problem.endswith("HTTP 503")
    [problem] = probe(None, urls=[f"http://127.0.0.1:{free_port()}/health"], timeout=1)
    assert "refused" in problem.lower()


@pytest.mark.parametrize(
    "args",
    [[], ["--instance", "x"], ["vlm", "--timeout", "0"], ["no/such"], ["vlm", "--instance", "a$*"]],
)
def test_bad_command_lines_are_usage_errors(router: str, args: list[str]) -> None:
    done = _probe_cli(router, *args)
    assert done.returncode == 2
    assert "usage:" in done.stderr
