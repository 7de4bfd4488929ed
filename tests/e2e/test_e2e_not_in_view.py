"""Not in view (issue #16), on the simulator through the public API: one stack, world two_chairs.

The robot starts at the origin facing +x: two chairs and a mailbox ahead, a sofa behind it.
- asked for the sofa it turns in steps (Nav2's Spin), finds it and drives there;
- asked then for the mailbox, now behind it, it goes to where it remembers it, saying so, and
  "where are you?" names it;
- asked for what the world does not hold, it turns all the way round and says it found none.
What is remembered is read back from the coordinator's ``memory`` queryable.
"""

from __future__ import annotations

import json
import math
import re
import time
from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest

from shared import keys
from shared.bus import query_model
from shared.messages import (
    ErrorCode,
    MemorySnapshot,
    RequestEvent,
    RequestRecord,
    RequestStage,
)
from shared.zenoh_bus import ZenohBus, open_session
from tooling import access
from tooling.procs import free_port
from tooling.stack import Stack
from tooling.wiring import StackConfig

pytestmark = [pytest.mark.e2e, pytest.mark.timeout(420)]

SOFA, MAILBOX = (-2.5, 0.0), (4.8, -2.0)
LOOKING = "turning to look"


@pytest.fixture(scope="module")
def stack(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Stack]:
    log_dir: Path = tmp_path_factory.mktemp("logs-not-in-view")
    env = {
        "LANGNAV_SIM_WORLD": "two_chairs",
        "LANGNAV_SIM_START_POSES": json.dumps({"bot1": {"x": 0.0, "y": 0.0, "yaw": 0.0}}),
        "LANGNAV_SIM_SPEED": "4",
        # Only what the requests locate is remembered here: no idle looks in between.
        "LANGNAV_COORDINATOR_MEMORY_OBSERVE_PERIOD_S": "0",
    }
    stack = Stack(
        StackConfig(
            router_port=free_port(),
            gateway_port=free_port(),
            vlm_server_port=free_port(),
            log_dir=log_dir,
            env=env,
        )
    )
    try:
        stack.start(timeout=120)
    except Exception:
        print(stack.log_tails())  # noqa: T201 - test diagnostics
        raise
    yield stack
    stack.stop()


def _request(stack: Stack, text: str, *, navigate: bool = True) -> list[RequestEvent]:
    with httpx.Client(base_url=stack.config.gateway_url, timeout=10) as client:
        sent = client.post(
            "/api/v1/robots/bot1/requests", json={"text": text, "navigate": navigate}
        )
        assert sent.status_code == 202, sent.text
        url = f"/api/v1/robots/bot1/requests/{sent.json()['request_id']}"
        deadline = time.monotonic() + 240
        while time.monotonic() < deadline:
            record = RequestRecord.model_validate(client.get(url).json())
            if record.stage.terminal:
                return record.events
            time.sleep(0.5)
    raise AssertionError(f"{text!r} did not end within 240 s: {record}")


def _memory(stack: Stack) -> MemorySnapshot:
    with open_session(stack.session_settings(access.CLIENT)) as session:
        return query_model(
            ZenohBus(session), keys.memory(), MemorySnapshot, timeout=10, service="coordinator"
        )


def _near(x: float, y: float, place: tuple[float, float], within: float) -> bool:
    return math.hypot(x - place[0], y - place[1]) <= within


def test_behind_it_turns_and_finds_then_goes_where_it_remembers(stack: Stack) -> None:
    # Located but not driven to: the mailbox is remembered where grounding put it.
    events = _request(stack, "go to the mailbox", navigate=False)
    assert events[-1].stage is RequestStage.SUCCEEDED, events[-1]
    [mailbox] = [o for o in _memory(stack).objects if o.label == "mailbox"]
    assert _near(mailbox.position.x, mailbox.position.y, MAILBOX, 0.6), mailbox
    assert mailbox.robot == "bot1" and mailbox.thumbnail_jpeg

    events = _request(stack, "take me to the sofa")
    assert events[-1].stage is RequestStage.SUCCEEDED, [e.message for e in events]
    looks = [e for e in events if LOOKING in e.message]
    assert 1 <= len(looks) < 6, [e.message for e in events]
    assert next(e.detection for e in events if e.detection).label == "sofa"
    final = events[-1].result.final_pose if events[-1].result else None
    assert final is not None and _near(final.x, final.y, SOFA, 1.6), final

    # The mailbox is behind the robot now: from memory, said so, no look around.
    events = _request(stack, "go to the mailbox")
    assert events[-1].stage is RequestStage.SUCCEEDED, [e.message for e in events]
    reply = next(e.reply for e in events if e.reply)
    assert reply.startswith("I saw a mailbox") and reply.endswith("going there."), reply
    assert not [e for e in events if LOOKING in e.message]
    final = events[-1].result.final_pose if events[-1].result else None
    assert final is not None and _near(final.x, final.y, MAILBOX, 1.5), final

    # "Where are you?" names what the robot remembers nearby.
    with httpx.Client(base_url=stack.config.gateway_url, timeout=10) as client:
        sent = client.post("/api/v1/robots/bot1/requests", json={"text": "where are you?"})
    assert sent.status_code == 202 and sent.json()["intent"] == "where", sent.text
    # The green chair beside the mailbox is remembered too (the VLM describes all it sees).
    near = re.search(r"Near me: .*\bthe mailbox (\d+(?:\.\d+)?) m away", sent.json()["reply"])
    assert near is not None and float(near.group(1)) < 1.5, sent.json()["reply"]


def test_a_full_turn_without_it_says_it_found_none(stack: Stack) -> None:
    events = _request(stack, "go to the bicycle")
    last = events[-1]
    assert last.stage is RequestStage.FAILED and last.error is not None
    assert last.error.code is ErrorCode.TARGET_NOT_FOUND, last
    assert last.message.startswith("I turned all the way round and found no"), last.message
    assert last.reply == last.message
    assert len([e for e in events if LOOKING in e.message]) == 6
