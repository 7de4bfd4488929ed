"""Fixtures for every test folder: a real Zenoh router on a free loopback port, and where
browser tests keep their screenshots."""

from __future__ import annotations

import os
import re
from collections.abc import Iterator
from pathlib import Path

import pytest

from tooling.procs import free_port, router_process


@pytest.fixture(scope="module")
def router() -> Iterator[str]:
    """Yield the endpoint of a ``python -m tooling.router`` on 127.0.0.1, one per test module."""
    with router_process(free_port()) as endpoint:
        yield endpoint


ARTIFACTS = Path(
    os.environ.get("LANGNAV_TEST_ARTIFACTS") or Path(__file__).parent / "test-artifacts"
)
"""Where tests leave what a person looks at after a run (gitignored; CI may upload it)."""


@pytest.fixture
def screenshots(request: pytest.FixtureRequest) -> Path:
    """Return an emptied folder for this test's screenshots under ``test-artifacts/``."""
    folder = ARTIFACTS / "screenshots" / re.sub(r"[^A-Za-z0-9_.-]+", "-", request.node.name)
    folder.mkdir(parents=True, exist_ok=True)
    for old in folder.glob("*.png"):
        old.unlink()
    return folder
