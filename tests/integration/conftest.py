"""Fixtures of the integration tests that need binaries built outside the repo."""

from __future__ import annotations

import os
from pathlib import Path

import pytest


def built_binary(variable: str, what: str, how: str) -> str:
    """Return the file the environment ``variable`` names, or skip saying how to build it."""
    value = os.environ.get(variable, "")
    if not value or not Path(value).is_file():
        pytest.skip(f"{what} not built ({variable}={value!r}): {how}")
    return value


@pytest.fixture(scope="session")
def bridge_binary() -> str:
    """Return our zenoh-bridge-ros2dds build (LANGNAV_BRIDGE), or skip."""
    return built_binary(
        "LANGNAV_BRIDGE",
        "zenoh-bridge-ros2dds",
        "`make bridge` builds deploy/bridge (~10 min, needs libclang-dev)",
    )


@pytest.fixture(scope="session")
def zenohd_binary() -> str:
    """Return the zenohd build (LANGNAV_ZENOHD), or skip."""
    return built_binary(
        "LANGNAV_ZENOHD",
        "zenohd",
        "`make zenohd` builds it from crates.io (~6 min); `make test` then runs these tests",
    )
