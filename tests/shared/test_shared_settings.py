"""Every service started with a bad setting stops at once, saying which, without a traceback."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

# Each service, its settings' prefix and one number setting of its own.
SERVICES = [
    ("coordinator", "LANGNAV_COORDINATOR_", "vlm_timeout_s"),
    ("gateway", "LANGNAV_GATEWAY_", "port"),
    ("grounding", "LANGNAV_GROUNDING_", "default_standoff_m"),
    ("navigator", "LANGNAV_NAVIGATOR_", "send_goal_timeout_s"),
    ("sim_robot", "LANGNAV_SIM_", "frame_rate"),
    ("vlm", "LANGNAV_VLM_", "timeout_s"),
]


def _start(service: str, **env: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", service],
        env={**os.environ, **env},
        capture_output=True,
        text=True,
        timeout=60,
    )


@pytest.mark.parametrize(("service", "prefix", "number"), SERVICES)
def test_a_service_with_a_bad_setting_says_which_and_exits_1(
    service: str, prefix: str, number: str
) -> None:
    done = _start(service, **{f"{prefix}{number.upper()}": "-abc"})
    assert done.returncode == 1, done.stderr
    assert f"invalid settings ({prefix}*): {number}: Input should be" in done.stderr
    assert "Traceback" not in done.stderr


@pytest.mark.parametrize("service", [service for service, _, _ in SERVICES])
def test_a_service_with_a_setting_that_is_not_json_says_which_and_exits_1(service: str) -> None:
    done = _start(service, LANGNAV_ZENOH_CONNECT="tcp/127.0.0.1:7447")  # a list, not its item
    assert done.returncode == 1, done.stderr
    assert 'invalid settings: error parsing value for field "connect"' in done.stderr
    assert "Traceback" not in done.stderr


def test_the_simulator_with_an_unknown_world_names_the_shipped_ones_and_exits_1() -> None:
    done = _start("sim_robot", LANGNAV_SIM_WORLD="no_such_world")
    assert done.returncode == 1, done.stderr
    assert "unknown world 'no_such_world'; shipped worlds: " in done.stderr
    assert "Traceback" not in done.stderr
