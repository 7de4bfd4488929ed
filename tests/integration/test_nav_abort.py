"""A goal Nav2 cannot take ends aborted with its Nav2 error code, all the way to the user's words.

The simulator (its Nav2-like action server on the bridge keys) and the navigator service run in
this process on a real router; the command goes in on the navigator's public key and the
``NavResult`` comes out on its result key. The coordinator's request lifecycle then turns that
result into the message the user reads.
"""

from __future__ import annotations

import threading
from collections.abc import Iterator

import pytest

from coordinator.core.lifecycle import RequestRun
from navigator.adapters.service import NavigatorService
from navigator.config import NavigatorSettings
from shared import keys
from shared.bus import Sample, query_model
from shared.messages import (
    BBox,
    Detection,
    ErrorCode,
    NavGoal,
    NavigateAccepted,
    NavigateCommand,
    NavOutcome,
    NavResult,
    Point3,
    RequestEvent,
    RequestStage,
    decode,
    encode,
)
from shared.settings import ZenohSettings
from shared.zenoh_bus import ZenohBus, open_session
from sim_robot.adapters.simulator import Simulator
from sim_robot.config import SimSettings
from sim_robot.core.world import load_world

WAIT = 10.0


@pytest.fixture(scope="module")
def bus(router: str) -> Iterator[ZenohBus]:
    zenoh = ZenohSettings(connect=[router])
    with (
        open_session(zenoh) as sim_session,
        open_session(zenoh) as nav_session,
        open_session(zenoh) as client_session,
    ):
        sim_bus, nav_bus, client = (
            ZenohBus(sim_session),
            ZenohBus(nav_session),
            ZenohBus(client_session),
        )
        settings = SimSettings(speed=10.0, frame_rate=1.0, vlm_enabled=False, zenoh=zenoh)
        sim = Simulator(sim_bus, load_world(settings.world), settings)
        navigator = NavigatorService(nav_bus, NavigatorSettings(zenoh=zenoh))
        sim.start()
        navigator.start()
        try:
            yield client
        finally:
            navigator.close()
            sim.close()
            for b in (client, nav_bus, sim_bus):
                b.close()


def _navigate(bus: ZenohBus, request_id: str, x: float, y: float) -> NavResult:
    results: list[NavResult] = []
    done = threading.Event()

    def on_result(sample: Sample) -> None:
        results.append(decode(NavResult, sample.payload))
        done.set()

    handle = bus.subscribe(keys.nav_result("bot1", request_id), on_result)
    try:
        command = NavigateCommand(request_id=request_id, goal=NavGoal(position=Point3(x=x, y=y)))
        accepted = query_model(
            bus,
            keys.navigate("bot1"),
            NavigateAccepted,
            encode(command),
            timeout=WAIT,
            service="the navigator",
        )
        assert accepted.accepted, accepted  # Nav2 accepts every goal, then fails it
        assert done.wait(WAIT), "no NavResult"
    finally:
        handle.close()
    assert len(results) == 1
    return results[0]


def _user_sees(result: NavResult, label: str) -> RequestEvent:
    events: list[RequestEvent] = []
    run = RequestRun(robot="bot1", request_id=result.request_id, text="t", publish=events.append)
    run.accept()
    run.advance(RequestStage.CAPTURING, "capturing")
    run.advance(RequestStage.LOCATING, "locating")
    box = BBox(x_min=0, y_min=0, x_max=10, y_max=10)
    run.advance(RequestStage.GROUNDING, "found", detection=Detection(label=label, bbox=box))
    run.advance(RequestStage.NAVIGATING, "going")
    assert run.finish_navigation(result)
    return events[-1]


def test_a_goal_inside_an_object_is_aborted_with_goal_occupied(bus: ZenohBus) -> None:
    result = _navigate(bus, "inside-mailbox", 5.0, -1.0)  # the mailbox's post
    assert result.outcome is NavOutcome.ABORTED
    assert result.error_code == 206  # ComputePathToPose GOAL_OCCUPIED
    assert "the goal is inside the mailbox" in result.error_msg
    event = _user_sees(result, "mailbox")
    assert event.stage is RequestStage.FAILED
    assert event.error is not None and event.error.code is ErrorCode.NAVIGATION_FAILED
    assert event.message.startswith(
        "Could not reach the mailbox: the goal is inside an obstacle (Nav2 error 206 GOAL_OCCUPIED)"
    )
    assert event.message.endswith("the goal is inside the mailbox")


def test_a_goal_off_the_map_is_aborted_with_goal_outside_map(bus: ZenohBus) -> None:
    result = _navigate(bus, "off-the-map", 40.0, 0.0)
    assert (result.outcome, result.error_code) == (NavOutcome.ABORTED, 204)
    event = _user_sees(result, "person")
    assert event.message.startswith(
        "Could not reach the person: the goal is outside the map (Nav2 error 204 GOAL_OUTSIDE_MAP)"
    )
