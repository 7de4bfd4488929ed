"""The whole system on the simulator, through the public HTTP and websocket API only.

Each case starts its own stack (router, six services, simulator) on free loopback ports with the
robot at the paper's initial pose, sends the paper's prompt, and checks the outcome against a
goal computed here, independently of the grounding service, from the simulator's ground truth:

- ``paper`` (the grounding service set to it): the target's true box and the noise-free depth,
  through the paper's formula;
- ``robust`` (the default, nothing configured): the ideal standoff goal — δ short of the
  target's visible surface centre (the mean of its exact 3-D surface points) on the floor line
  from the camera — facing the target, checked against the robot's map (the sim's) and clear
  of the world's obstacles by the robot's radius.
"""

from __future__ import annotations

import asyncio
import json
import math
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import httpx
import numpy as np
import pytest
import websockets

from shared.messages import GroundingMethod, Pose2D, RequestEvent, RequestRecord, RequestStage
from sim_robot.core.camera import camera_pose
from sim_robot.core.ground_truth import VisibleObject
from sim_robot.core.mapping import MapParams, footprints
from sim_robot.core.render import Frame, Renderer
from sim_robot.core.world import load_world
from tooling.procs import free_port
from tooling.stack import Stack
from tooling.wiring import StackConfig

pytestmark = [pytest.mark.e2e, pytest.mark.timeout(240)]

WINDOW_RADIUS = 2  # the grounding service's default r
SPEED = 4.0  # simulated seconds per wall second: the drive is real, just faster


@dataclass(frozen=True)
class Case:
    prompt: str
    target: str
    start: tuple[float, float]
    channel: str
    method: GroundingMethod
    world: str = "exp2_person_mailbox"
    standoff: float = 0.3  # the paper's δ for the person and the mailbox
    color_compressed: bool = False


CASES = {
    "letter": Case(
        "I need to send a letter. Can you give me a way to send it?",
        "mailbox",
        (-1.93, 1.95),
        "ws",
        GroundingMethod.ROBUST,
    ),
    "person": Case("Reach the person", "person", (0.07, -0.05), "http", GroundingMethod.PAPER),
    # Colour from the robot's image_transport JPEG: the VLM gets the robot's own bytes.
    "person_compressed": Case(
        "Reach the person",
        "person",
        (0.07, -0.05),
        "http",
        GroundingMethod.PAPER,
        color_compressed=True,
    ),
    # Experiment 1's world, driven all the way: 18.6 m to the bus stop's paper goal.
    "bus_stop": Case(
        "Can you go to the bus stop, please?",
        "bus stop",
        (0.06, -0.06),
        "ws",
        GroundingMethod.PAPER,
        world="exp1_bus_stop",
        standoff=0.6,
    ),
}


def ground_truth_view(case: Case) -> tuple[np.ndarray, Frame, VisibleObject]:
    """Render the start view noise-free: T_map←camera, the frame, the target's ground truth."""
    world = load_world(case.world)
    pose = Pose2D(x=case.start[0], y=case.start[1], yaw=0.0)
    t_map_cam = camera_pose(pose, world.camera.mount)
    frame = Renderer(world, seed=0).render(t_map_cam)
    [target] = [o for o in frame.visible if o.label == case.target]
    return t_map_cam, frame, target


def ideal_goal_from_ground_truth(case: Case) -> tuple[np.ndarray, np.ndarray]:
    """Return the target's visible surface centre S and the point δ short of it from the robot."""
    t_map_cam, frame, target = ground_truth_view(case)
    fx, fy, cx, cy = load_world(case.world).camera.intrinsics
    rows, cols = np.nonzero((frame.instances == target.instance_id) & (frame.true_depth > 0))
    z = frame.true_depth[rows, cols].astype(np.float64)
    points = t_map_cam @ np.stack([(cols - cx) * z / fx, (rows - cy) * z / fy, z, np.ones_like(z)])
    surface = points[:2].mean(axis=1)
    line = surface - t_map_cam[:2, 3]
    return surface, surface - case.standoff * line / np.linalg.norm(line)


def paper_goal_from_ground_truth(case: Case) -> np.ndarray:
    """Apply the paper's formula to the simulator's true box and noise-free depth."""
    t_map_cam, frame, target = ground_truth_view(case)
    u = (target.bbox.x_min + target.bbox.x_max) / 2
    v = (target.bbox.y_min + target.bbox.y_max) / 2
    col, row = math.floor(u + 0.5), math.floor(v + 0.5)
    r = WINDOW_RADIUS
    window = frame.depth[row - r : row + r + 1, col - r : col + r + 1]
    d = float(window[window > 0].min())
    fx, fy, cx, cy = load_world(case.world).camera.intrinsics
    z = d - case.standoff
    p_cam = np.array([(u - cx) * z / fx, (v - cy) * z / fy, z, 1.0])
    point: np.ndarray = (t_map_cam @ p_cam)[:2]
    return point


@pytest.fixture(scope="module", params=sorted(CASES))
def running(
    request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory
) -> Iterator[tuple[Case, Stack]]:
    case = CASES[request.param]
    log_dir: Path = tmp_path_factory.mktemp(f"logs-{request.param}")
    start = {"bot1": {"x": case.start[0], "y": case.start[1], "yaw": 0.0}}
    env = {
        "LANGNAV_SIM_START_POSES": json.dumps(start),
        "LANGNAV_SIM_SPEED": str(SPEED),
        "LANGNAV_SIM_WORLD": case.world,
    }
    if case.method is GroundingMethod.PAPER:
        env["LANGNAV_GROUNDING_METHOD"] = "paper"  # robust is the default: nothing to set
    stack = Stack(
        StackConfig(
            router_port=free_port(),
            gateway_port=free_port(),
            vlm_server_port=free_port(),
            log_dir=log_dir,
            env=env,
            color_compressed=case.color_compressed,
        )
    )
    try:
        stack.start(timeout=90)
    except Exception:
        print(stack.log_tails())  # noqa: T201 - test diagnostics
        raise
    yield case, stack
    stack.stop()


async def _chat(url: str, text: str, timeout: float) -> list[RequestEvent]:
    events: list[RequestEvent] = []
    async with websockets.connect(url, open_timeout=10) as ws:
        await ws.send(json.dumps({"text": text}))
        accepted = json.loads(await asyncio.wait_for(ws.recv(), timeout=10))
        assert accepted["type"] == "accepted", accepted
        deadline = time.monotonic() + timeout
        while not events or not events[-1].stage.terminal:
            frame = json.loads(
                await asyncio.wait_for(ws.recv(), timeout=max(0.1, deadline - time.monotonic()))
            )
            assert frame["type"] == "event", frame
            events.append(RequestEvent.model_validate(frame["event"]))
    return events


def _over_http(base_url: str, text: str, timeout: float) -> list[RequestEvent]:
    with httpx.Client(base_url=base_url, timeout=10) as client:
        # Exactly what the README's curl sends (a form content type is refused: 415).
        sent = client.post(
            "/api/v1/robots/bot1/requests",
            content=json.dumps({"text": text}),
            headers={"Content-Type": "application/json"},
        )
        assert sent.status_code == 202, sent.text
        url = f"/api/v1/robots/bot1/requests/{sent.json()['request_id']}"
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            record = RequestRecord.model_validate(client.get(url).json())
            if record.stage.terminal:
                assert record.reply == next((e.reply for e in record.events if e.reply), None)
                return record.events
            time.sleep(0.5)
    raise AssertionError(f"request did not end within {timeout} s: {record}")


def test_bad_requests_get_clear_4xx_errors(running: tuple[Case, Stack]) -> None:
    _, stack = running
    with httpx.Client(base_url=stack.config.gateway_url, timeout=10) as client:
        bad = [
            client.post("/api/v1/robots/bot1/requests", json={"text": "   "}),
            client.post(
                "/api/v1/robots/bot1/requests",
                content=b'{"text": "Reach',
                headers={"Content-Type": "application/json"},
            ),
            client.post("/api/v1/robots/bot1/requests", json={"txt": "Reach the person"}),
            client.post("/api/v1/robots/nobody/requests", json={"text": "Reach the person"}),
            client.get("/api/v1/robots/bot1/requests/unknown-id"),
        ]
        assert [r.status_code for r in bad] == [422, 400, 422, 404, 404]
        for r in bad:
            error = r.json()["error"]
            assert error["code"] and error["message"]
        assert [r.json()["error"]["code"] for r in bad[3:]] == ["unknown_robot", "unknown_request"]


def test_paper_request_succeeds_at_the_paper_goal(running: tuple[Case, Stack]) -> None:
    case, stack = running
    if case.channel == "ws":
        url = stack.config.gateway_url.replace("http", "ws") + "/api/v1/robots/bot1/chat"
        events = asyncio.run(_chat(url, case.prompt, timeout=120))
    else:
        events = _over_http(stack.config.gateway_url, case.prompt, timeout=120)

    assert [e.seq for e in events] == list(range(len(events)))
    assert [e.stage for e in events if e.stage.terminal] == [RequestStage.SUCCEEDED], events[-1]
    stages = [e.stage for e in events]
    for stage in ("capturing", "locating", "grounding", "navigating"):
        assert RequestStage(stage) in stages

    replies = [e.reply for e in events if e.reply]
    assert replies and case.target in replies[0].lower()
    [goal] = [e.goal for e in events if e.goal is not None]
    assert goal.method is case.method
    got = np.array([goal.goal.position.x, goal.goal.position.y])
    if case.method is GroundingMethod.PAPER:
        expected = paper_goal_from_ground_truth(case)
        assert goal.goal.yaw is None and goal.snapped_m is None
    else:
        surface, expected = ideal_goal_from_ground_truth(case)
        # Facing the target.
        facing = math.atan2(surface[1] - got[1], surface[0] - got[0])
        assert goal.goal.yaw is not None
        assert abs(math.remainder(goal.goal.yaw - facing, math.tau)) < 0.05, (goal, surface)
        # Checked against the sim's map: moved at most a couple of 5 cm cells out of the
        # inflated ring, and clear of every obstacle by the robot's radius (0.22 m) less the
        # grid's quantisation — measured on the world's exact footprints, not the grid.
        assert goal.snapped_m is not None and goal.snapped_m <= 0.1, goal
        clearance = min(
            float(f.distance(np.array([got[0]]), np.array([got[1]]))[0])
            for f in footprints(load_world(case.world), MapParams().max_obstacle_height)
        )
        assert clearance >= 0.18, (got, clearance)
    assert np.linalg.norm(got - expected) < 0.1, (got, expected)

    result = events[-1].result
    assert result is not None and result.final_pose is not None
    final = np.array([result.final_pose.x, result.final_pose.y])
    assert np.linalg.norm(final - got) < 0.5, (final, got)

    with httpx.Client(base_url=stack.config.gateway_url, timeout=10) as client:
        [status] = [r for r in client.get("/api/v1/robots").json() if r["robot"] == "bot1"]
        now = np.array([status["pose"]["x"], status["pose"]["y"]])
        assert np.linalg.norm(now - got) < 0.5
