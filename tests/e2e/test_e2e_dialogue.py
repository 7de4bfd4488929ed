"""Words that are not destinations, several alike, and the look on arrival (issue 16), on the
simulator through the public API.

One stack on the ``two_chairs`` world (a red chair on the left, a green one on the right, a blue
mailbox) serves every case; the robot is put back at its start between them. The robot's true
pose comes from the simulator's own state; the "moved away" target is the simulator's
``sim/robots/<robot>/hide`` (the object leaves the camera's view, as if carried off).
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable, Iterator

import httpx
import pytest
from websockets.sync.client import ClientConnection, connect

from shared import keys
from shared.bus import query_model
from shared.messages import (
    Intent,
    Pose2D,
    RequestEvent,
    RequestRecord,
    RequestStage,
    SimHideObjects,
    SimSetPose,
    encode,
)
from shared.zenoh_bus import ZenohBus, open_session
from tooling import access
from tooling.procs import free_port, wait_until
from tooling.stack import Stack
from tooling.wiring import StackConfig

pytestmark = [pytest.mark.e2e, pytest.mark.timeout(240)]

ROBOT = "bot1"
START = Pose2D(x=0.0, y=0.0, yaw=0.0)
RED_CHAIR = (3.0, 1.0)
GREEN_CHAIR = (4.0, -1.0)
MAILBOX = (4.8, -2.0)
DRIVE_S = 150.0
"""Bound on one request's end (the VLM's first answer waits for its embeddings)."""


@pytest.fixture(scope="module")
def stack(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Stack]:
    up = Stack(
        StackConfig(
            router_port=free_port(),
            gateway_port=free_port(),
            vlm_server_port=free_port(),
            log_dir=tmp_path_factory.mktemp("dialogue-logs"),
            env={
                "LANGNAV_SIM_WORLD": "two_chairs",
                "LANGNAV_SIM_START_POSES": json.dumps(
                    {ROBOT: {"x": START.x, "y": START.y, "yaw": 0.0}}
                ),
                "LANGNAV_SIM_SPEED": "3.0",
                "LANGNAV_COORDINATOR_JOURNAL_PATH": str(
                    tmp_path_factory.mktemp("journal") / "journal.db"
                ),
                # The simulated VLM's first answer waits for its embeddings on a loaded machine.
                "LANGNAV_VLM_TIMEOUT_S": "100",
                "LANGNAV_VLM_DEADLINE_S": "110",
                "LANGNAV_COORDINATOR_VLM_TIMEOUT_S": "120",
            },
        )
    )
    try:
        up.start(timeout=120)
    except Exception:
        print(up.log_tails())  # noqa: T201 - test diagnostics
        raise
    yield up
    up.stop()


@pytest.fixture(scope="module")
def tools(stack: Stack) -> Iterator[ZenohBus]:
    session = open_session(stack.session_settings(access.TOOLS))
    bus = ZenohBus(session)
    yield bus
    bus.close()
    session.close()  # type: ignore[no-untyped-call]  # zenoh's stub lacks the type


@pytest.fixture
def http(stack: Stack, tools: ZenohBus) -> Iterator[httpx.Client]:
    """A client of the gateway, the robot at its start pose, every object in view."""
    query_model(
        tools,
        keys.sim_pose(ROBOT),
        Pose2D,
        encode(SimSetPose(pose=START)),
        timeout=10,
        service="sim_robot",
    )
    query_model(
        tools,
        keys.sim_hide(ROBOT),
        SimHideObjects,
        encode(SimHideObjects(label="mailbox", hidden=False)),
        timeout=10,
        service="sim_robot",
    )
    with httpx.Client(base_url=stack.config.gateway_url, timeout=10) as client:
        wait_until(lambda: _at(client, START, 0.05), timeout=10, what="the robot at its start")
        # The next request must see from the start: a frame taken after the robot got there.
        settled = _frame_stamp(client)
        wait_until(
            lambda: _frame_stamp(client) > settled + 0.3, timeout=10, what="a frame from there"
        )
        yield client


def _frame_stamp(client: httpx.Client) -> float:
    [status] = [r for r in client.get("/api/v1/robots").json() if r["robot"] == ROBOT]
    return float(status["last_frame_stamp"] or 0.0)


def _pose(client: httpx.Client) -> Pose2D | None:
    [status] = [r for r in client.get("/api/v1/robots").json() if r["robot"] == ROBOT]
    return Pose2D.model_validate(status["pose"]) if status["pose"] else None


def _at(client: httpx.Client, where: Pose2D, within: float) -> bool:
    pose = _pose(client)
    return pose is not None and math.hypot(pose.x - where.x, pose.y - where.y) <= within


def _submit(client: httpx.Client, text: str) -> dict[str, object]:
    sent = client.post(f"/api/v1/robots/{ROBOT}/requests", json={"text": text})
    assert sent.status_code == 202, sent.text
    body: dict[str, object] = sent.json()
    return body


def _record(client: httpx.Client, request_id: str) -> RequestRecord:
    return RequestRecord.model_validate(
        client.get(f"/api/v1/robots/{ROBOT}/requests/{request_id}").json()
    )


def _wait(
    client: httpx.Client, request_id: str, done: Callable[[RequestRecord], bool], what: str
) -> RequestRecord:
    found: list[RequestRecord] = []

    def probe() -> bool:
        found[:] = [_record(client, request_id)]
        return bool(done(found[0]))

    wait_until(probe, timeout=DRIVE_S, what=what)
    return found[0]


def _history(client: httpx.Client) -> list[str]:
    page = client.get(f"/api/v1/robots/{ROBOT}/requests", params={"limit": 100}).json()
    return [r["request_id"] for r in page["records"]]


def _still(client: httpx.Client) -> float:
    """How far the robot moves in 1.5 s."""
    before = _pose(client)
    time.sleep(1.5)
    after = _pose(client)
    assert before is not None and after is not None
    return math.hypot(after.x - before.x, after.y - before.y)


def test_where_are_you_answers_from_the_pose(http: httpx.Client) -> None:
    before = _history(http)
    answer = _submit(http, "Where are you?")
    assert answer["intent"] == Intent.WHERE
    assert answer["reply"] and "x 0.0 m, y 0.0 m" in str(answer["reply"])
    hello = _submit(http, "hello")
    assert hello["intent"] == Intent.CHAT and str(hello["reply"]).startswith("Hello")
    assert _history(http) == before  # no request was made


def test_stop_mid_drive_stops_the_robot_and_makes_no_request(http: httpx.Client) -> None:
    before = _history(http)
    drive = _submit(http, "go to the mailbox")
    request_id = str(drive["request_id"])
    _wait(
        http,
        request_id,
        lambda r: r.stage is RequestStage.NAVIGATING and not _at(http, START, 0.3),
        "the robot on its way",
    )
    stop = _submit(http, "stop")
    assert stop["intent"] == Intent.STOP and stop["request_id"] == request_id
    end = _wait(http, request_id, lambda r: r.stage.terminal, "the drive's end").events[-1]
    # "Stopped." once the robot confirmed; a confirmation later than the reply's bound is said.
    assert stop["reply"] == "Stopped." or "may still be moving" in str(stop["reply"]), stop
    assert end.stage is RequestStage.CANCELED, end
    assert _still(http) < 0.02
    assert _history(http) == [request_id, *before]  # the stop made none of its own


def test_two_alike_ask_and_the_answer_drives_to_the_chosen_one(
    stack: Stack, http: httpx.Client
) -> None:
    url = stack.config.gateway_url.replace("http", "ws") + f"/api/v1/robots/{ROBOT}/chat"
    with connect(url, open_timeout=10) as ws:
        ws.send(json.dumps({"text": "take me to the chair", "ref": "q"}))
        accepted = _frame(ws, lambda f: f["type"] in ("accepted", "error"))
        assert accepted["type"] == "accepted", accepted
        asking = _event(ws, lambda e: e.stage is RequestStage.ASKING or e.stage.terminal)
        assert asking.stage is RequestStage.ASKING, asking
        assert asking.question is not None and len(asking.question.options) == 2
        assert asking.question.text.startswith("I see two chairs: ")
        assert "on the left" in asking.question.text and "on the right" in asking.question.text
        ws.send(json.dumps({"text": "the left one", "ref": "a"}))
        end = _event(ws, lambda e: e.stage.terminal, reply=True)
    assert end.stage is RequestStage.SUCCEEDED, end
    assert end.result is not None and end.result.final_pose is not None
    final = end.result.final_pose
    to_red = math.hypot(final.x - RED_CHAIR[0], final.y - RED_CHAIR[1])
    to_green = math.hypot(final.x - GREEN_CHAIR[0], final.y - GREEN_CHAIR[1])
    # Before the red chair: its half depth, the standoff and Nav2's tolerance from its centre.
    assert to_red < 1.3 and to_green > to_red + 1.0, final
    assert end.arrival is not None and end.arrival.verified, end.arrival
    assert end.message == "I'm at the chair."


def test_a_target_gone_on_arrival_fails_the_check(http: httpx.Client, tools: ZenohBus) -> None:
    drive = _submit(http, "go to the mailbox")
    request_id = str(drive["request_id"])
    _wait(http, request_id, lambda r: r.stage is RequestStage.NAVIGATING, "the drive")
    query_model(
        tools,
        keys.sim_hide(ROBOT),
        SimHideObjects,
        encode(SimHideObjects(label="mailbox")),
        timeout=10,
        service="sim_robot",
    )
    end = _wait(http, request_id, lambda r: r.stage.terminal, "the drive's end").events[-1]
    assert end.stage is RequestStage.SUCCEEDED, end  # Nav2 reached the goal ...
    assert end.arrival is not None and not end.arrival.verified, end  # ... the mailbox is gone
    assert "I don't see it in front of me" in end.message


def _frame(ws: ClientConnection, match: Callable[[dict[str, object]], bool]) -> dict[str, object]:
    deadline = time.monotonic() + DRIVE_S
    while (left := deadline - time.monotonic()) > 0:
        frame: dict[str, object] = json.loads(ws.recv(timeout=left))
        if match(frame):
            return frame
    raise AssertionError("no such frame in time")


def _event(
    ws: ClientConnection, match: Callable[[RequestEvent], bool], *, reply: bool = False
) -> RequestEvent:
    """The first event ``match`` accepts; with ``reply``, an answer's reply frame must come."""
    replied = False
    while True:
        frame = _frame(ws, lambda f: f["type"] in ("event", "reply", "error"))
        assert frame["type"] != "error", frame
        if frame["type"] == "reply":
            assert frame["intent"] == Intent.ANSWER, frame
            replied = True
            continue
        event = RequestEvent.model_validate(frame["event"])
        if match(event):
            assert replied or not reply, "the answer got no reply frame"
            return event
