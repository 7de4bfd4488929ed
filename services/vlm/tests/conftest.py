"""The VLM server for these tests: a real HTTP server on 127.0.0.1 answering canned bodies."""

from __future__ import annotations

import socket
from collections.abc import Iterator

import pytest

from tooling.fake_vlm import FakeVlmServer


@pytest.fixture
def vlm_server() -> Iterator[FakeVlmServer]:
    """Run the canned VLM server for one test; ``base_url`` ends in ``/v1``."""
    # One connection per call: a scripted drop then always reaches the client's retry rules.
    with FakeVlmServer(keep_alive=False) as server:
        yield server


@pytest.fixture
def closed_port() -> int:
    """Return a 127.0.0.1 port nothing listens on."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])
