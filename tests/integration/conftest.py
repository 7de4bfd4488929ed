"""Fixtures of the integration tests that need binaries built outside the repo."""

from __future__ import annotations

import os
from pathlib import Path

import pytest


@pytest.fixture(scope="session")
def bridge_binary() -> str:
    """Return our zenoh-bridge-ros2dds build (LANGNAV_BRIDGE), or skip saying how to build it."""
    value = os.environ.get("LANGNAV_BRIDGE", "")
    if not value or not Path(value).is_file():
        pytest.skip(
            f"zenoh-bridge-ros2dds not built (LANGNAV_BRIDGE={value!r}): `make bridge` builds "
            "deploy/bridge (~10 min, needs libclang-dev)"
        )
    return value
