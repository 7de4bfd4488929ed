"""The real Zenoh router, zenohd 1.10 (the one compose runs), instead of the Python router.

``make test`` builds zenohd from crates.io into the cache folder when missing (``make zenohd``) and
passes its path as LANGNAV_ZENOHD; a bare ``pytest`` without the binary skips these tests. First
the bus primitives langnav relies on (an open zenohd on a loopback port), then the paper's letter
request end to end through the public API, exactly as tests/e2e does with the Python router: zenohd
runs the configuration ``tooling.access`` writes for the stack (authentication and access control,
as compose's), so every service works through its own identity's grants; before it, issue 14's
forged paths are tried on the running system and leave the robot where it is. The same again
with two zenohd meshed (issue 15): the edge box's, and a robot's own router serving the simulator
(standing in for the robot and its bridge: it publishes the bridge's keys) and the vlm beside its
VLM server, as a GPU host would; each router runs the access control ``tooling.access`` writes
for its side.
"""

from __future__ import annotations

import asyncio
import json
import math
import subprocess
import threading
import time
from collections.abc import Iterator
from functools import partial
from pathlib import Path

import pytest
import websockets

from shared import keys
from shared.bus import Query, Sample, query_model
from shared.health import probe
from shared.messages import (
    NavGoal,
    NavigateCommand,
    NavOutcome,
    NavResult,
    Point3,
    RequestEvent,
    RequestStage,
    RobotStatus,
    encode,
)
from shared.settings import RobotConfig, ZenohSettings
from shared.zenoh_bus import ZenohBus, open_session
from sim_robot.core.world import load_world
from tooling import access
from tooling.procs import free_port, port_open, service_process, wait_until
from tooling.stack import Stack
from tooling.wiring import MeshedRouterConfig, StackConfig

WORLD = "exp2_person_mailbox"
PROMPT = "I need to send a letter. Can you give me a way to send it?"
START = (-1.93, 1.95)  # the paper's initial pose of this case


@pytest.fixture(scope="module")
def zenohd_router(zenohd_binary: str) -> Iterator[str]:
    """Yield the endpoint of a running zenohd without access control."""
    port = free_port()
    command = [zenohd_binary, "-l", f"tcp/127.0.0.1:{port}", "--no-multicast-scouting"]
    with service_process(
        command,
        ready=partial(port_open, port),
        what="zenohd",
        timeout=15,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    ):
        yield f"tcp/127.0.0.1:{port}"


def test_zenohd_routes_publications_queries_and_tokens(zenohd_router: str) -> None:
    settings = ZenohSettings(connect=[zenohd_router])
    with open_session(settings) as s1, open_session(settings) as s2:
        a, b = ZenohBus(s1), ZenohBus(s2)
        got: list[Sample] = []
        seen = threading.Event()

        def on_sample(sample: Sample) -> None:
            got.append(sample)
            seen.set()

        def on_query(query: Query) -> None:
            query.reply(query.payload[::-1], attachment=query.attachment)

        sub = a.subscribe("test/zenohd/topic", on_sample)
        queryable = a.serve("test/zenohd/service", on_query)
        token = a.declare_token(keys.alive("grounding", "zenohd-test-1"))
        try:
            payload = bytes(range(256)) * 4096  # 1 MiB, fragmented like a camera frame
            wait_until(
                lambda: bool(b.alive(keys.alive("grounding", "*"), timeout=0.5)),
                timeout=10,
                what="the token through zenohd",
            )
            # A camera-sized put is dropped, not queued, when the link is congested (Zenoh's
            # default for puts), as a frame should be: resend it as a camera would, bounded.
            for _ in range(20):
                b.publish("test/zenohd/topic", payload, attachment=b"meta")
                if seen.wait(0.5):
                    break
            assert seen.is_set(), "no 1 MiB publication arrived through zenohd in 20 tries"
            assert got[0].payload == payload and got[0].attachment == b"meta"
            [reply] = b.query("test/zenohd/service", b"abc", attachment=b"x", timeout=5)
            assert reply.ok and reply.payload == b"cba" and reply.attachment == b"x"
            assert b.alive(keys.alive_prefixed("grounding", "zenohd-test-"), timeout=2)
            assert not probe(
                "grounding", instance="zenohd-test-1", zenoh_settings=settings, timeout=2
            )
        finally:
            token.close()
            queryable.close()
            sub.close()
            a.close()
            b.close()


async def _chat(url: str, text: str, timeout: float) -> list[RequestEvent]:
    events: list[RequestEvent] = []
    async with websockets.connect(url, open_timeout=10) as ws:
        await ws.send(json.dumps({"text": text}))
        accepted = json.loads(await asyncio.wait_for(ws.recv(), timeout=10))
        assert accepted["type"] == "accepted", accepted
        deadline = time.monotonic() + timeout
        while not events or not events[-1].stage.terminal:
            left = max(0.1, deadline - time.monotonic())
            frame = json.loads(await asyncio.wait_for(ws.recv(), timeout=left))
            assert frame["type"] == "event", frame
            events.append(RequestEvent.model_validate(frame["event"]))
    return events


def _forged_paths_are_refused(stack: Stack) -> None:
    """Issue 14's bus probes, as another app would try them on the running system."""
    heard: list[Sample] = []
    with (
        open_session(stack.session_settings(access.CLIENT)) as client_session,
        open_session(stack.session_settings(access.TOOLS)) as tools_session,
    ):
        client, tools = ZenohBus(client_session), ZenohBus(tools_session)
        try:
            sub = tools.subscribe(keys.request_events("bot1"), heard.append)
            time.sleep(0.3)
            before = query_model(
                client, keys.robot_status("bot1"), RobotStatus, timeout=5, service="coordinator"
            )
            assert before.pose is not None and before.active_request is None
            drive = NavigateCommand(
                request_id="forged-1", goal=NavGoal(position=Point3(x=0.0, y=0.0, z=0.0))
            )
            # An allowed query would get at least an error reply: these get nothing at all.
            assert client.query(keys.navigate("bot1"), encode(drive), timeout=2) == []
            send_goal = keys.robot_keys(RobotConfig(name="bot1")).action.send_goal
            assert client.query(send_goal, b"\x00\x01\x00\x00", timeout=2) == []
            result = NavResult(request_id="forged-1", outcome=NavOutcome.SUCCEEDED)
            client.publish(keys.nav_result("bot1", "forged-1"), encode(result), reliable=True)
            event = RequestEvent(
                request_id="forged-1",
                robot="bot1",
                seq=0,
                stage=RequestStage.SUCCEEDED,
                message="Arrived at the mailbox",
            )
            client.publish(keys.request_events("bot1", "forged-1"), encode(event), reliable=True)
            time.sleep(1.0)
            assert heard == []
            after = query_model(
                client, keys.robot_status("bot1"), RobotStatus, timeout=5, service="coordinator"
            )
            assert after.active_request is None
            assert after.pose is not None
            assert math.dist((after.pose.x, after.pose.y), (before.pose.x, before.pose.y)) < 0.01
            sub.close()
        finally:
            client.close()
            tools.close()


@pytest.mark.e2e
@pytest.mark.timeout(240)
@pytest.mark.parametrize("meshed", [False, True], ids=["one-zenohd", "two-zenohd-meshed"])
def test_letter_request_through_zenohd(tmp_path: Path, zenohd_binary: str, meshed: bool) -> None:
    secrets = tmp_path / "zenoh"
    start = {"bot1": {"x": START[0], "y": START[1], "yaw": 0.0}}
    # Meshed (docs/deploy.md, "A site with many robots"): the robot's side and the vlm log in to
    # a second zenohd, the robot's own, which logs in to the edge box's; so every frame, locate,
    # goal and status of the request crosses both routers and both access controls.
    robot_router = MeshedRouterConfig(
        name="robot",
        port=free_port(),
        identities=(access.SIMULATOR, access.VLM),
        command=[zenohd_binary, "-c", str(access.meshed_file(secrets, "robot"))],
    )
    stack = Stack(
        StackConfig(
            router_port=free_port(),
            gateway_port=free_port(),
            vlm_server_port=free_port(),
            log_dir=tmp_path,
            secrets_dir=secrets,
            router_command=[zenohd_binary, "-c", str(secrets / access.ROUTER_CONFIG)],
            env={"LANGNAV_SIM_START_POSES": json.dumps(start), "LANGNAV_SIM_SPEED": "4"},
            meshed=[robot_router] if meshed else [],
        )
    )
    try:
        stack.start(timeout=90)
    except Exception:
        print(stack.log_tails())  # noqa: T201 - test diagnostics
        raise
    try:
        _forged_paths_are_refused(stack)
        url = stack.config.gateway_url.replace("http", "ws") + "/api/v1/robots/bot1/chat"
        events = asyncio.run(_chat(url, PROMPT, timeout=150))
    finally:
        stack.stop()

    assert [e.seq for e in events] == list(range(len(events)))
    assert [e.stage for e in events if e.stage.terminal] == [RequestStage.SUCCEEDED], events[-1]
    for stage in ("capturing", "locating", "grounding", "navigating"):
        assert RequestStage(stage) in [e.stage for e in events]
    replies = [e.reply for e in events if e.reply]
    assert replies and "mailbox" in replies[0].lower()

    # The goal lies in front of the mailbox, on the robot's side, and the robot got there.
    [mailbox] = [o for o in load_world(WORLD).objects if o.label == "mailbox"]
    [goal] = [e.goal for e in events if e.goal is not None]
    gx, gy = goal.goal.position.x, goal.goal.position.y
    to_mailbox = math.dist((gx, gy), (mailbox.pose.x, mailbox.pose.y))
    assert 0.2 < to_mailbox < 1.0, (gx, gy)
    assert math.dist(START, (gx, gy)) < math.dist(START, (mailbox.pose.x, mailbox.pose.y))
    result = events[-1].result
    assert result is not None and result.final_pose is not None
    assert math.dist((result.final_pose.x, result.final_pose.y), (gx, gy)) < 0.5
