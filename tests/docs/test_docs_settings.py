"""Each service README's settings table names every field of its Settings class, and no other."""

from __future__ import annotations

import importlib
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
SETTINGS = {
    "cli": "cli.config:ClientSettings",
    "coordinator": "coordinator.config:CoordinatorSettings",
    "gateway": "gateway.config:GatewaySettings",
    "grounding": "grounding.config:GroundingSettings",
    "navigator": "navigator.config:NavigatorSettings",
    "sim_robot": "sim_robot.config:SimSettings",
    "vlm": "vlm.config:VlmSettings",
}
SHARED_ROWS = {"zenoh", "langnav_zenoh_connect"}
"""The Zenoh connection: ``shared.settings.ZenohSettings``, documented once in the root README."""


def table_settings(readme: str) -> set[str]:
    """Return the setting names (first cell, lower case) of a README's ``## Settings`` table."""
    section = readme.split("\n## Settings", 1)[1].split("\n## ", 1)[0]
    return {name.lower() for name in re.findall(r"^\| `([A-Za-z0-9_]+)`", section, re.M)}


@pytest.mark.parametrize("service", sorted(SETTINGS))
def test_the_settings_table_matches_the_settings_class(service: str) -> None:
    module, name = SETTINGS[service].split(":")
    fields = set(getattr(importlib.import_module(module), name).model_fields) - SHARED_ROWS
    documented = (
        table_settings((ROOT / "services" / service / "README.md").read_text()) - SHARED_ROWS
    )
    assert sorted(fields - documented) == [], f"services/{service}/README.md lacks these"
    assert sorted(documented - fields) == [], f"services/{service}/README.md has no such settings"
