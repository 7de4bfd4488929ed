"""Latency of one grounding request on a 640×480 frame: core, adapter decode path, Zenoh.

Run: ``.venv/bin/python bench/grounding_speed.py [iterations] [--no-zenoh]``.

The frame is the simulator's Exp. 2 view (person and mailbox 5 m ahead) with RealSense-like
depth noise. Boxes: the person's and the mailbox's ground-truth boxes, half the frame and the
whole frame (the robust method's worst case: every 4th pixel sampled). Three layers, each
printed as p50 / p95 / p99 in milliseconds, for ``paper``, ``robust`` and ``robust`` checked
against the world's occupancy grid (the sim's own rasterised map, 5 cm cells):

- core: ``estimate_goal`` on the decoded depth array;
- adapter: ``handle_goal`` on a query object in the process — CDR decode of the 16UC1 Image,
  conversion to metres, GoalQuery JSON validation, the estimate, the JSON reply — i.e. what the
  Zenoh queryable runs per request, minus the network;
- zenoh: a query through a local router to the service's queryable and back (the 600 KB
  payload included), from another session (wall time only: several threads take part).

The process is pinned to one CPU core where the OS allows it. Each row prints wall-clock and
thread CPU time: on a loaded machine the wall-clock tail is the wait for a core, not the work.
"""

from __future__ import annotations

import os
import statistics
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import partial

import numpy as np

from grounding.adapters.goal_service import handle_goal, serve_goal
from grounding.core import FreeSpace, GroundingParameters, estimate_goal
from shared import keys
from shared.bus import query_model
from shared.geometry import transform_from_matrix
from shared.messages import (
    BBox,
    CameraIntrinsics,
    GoalEstimate,
    GoalQuery,
    GroundingMethod,
    Pose2D,
    Transform,
    encode,
)
from shared.ros.codec import RosCodec
from shared.ros.convert import now_stamp
from shared.ros.images import depth_image
from shared.settings import ZenohSettings
from shared.zenoh_bus import ZenohBus, open_session
from sim_robot.core.camera import OPTICAL_FRAME, camera_pose
from sim_robot.core.mapping import MapParams, build_map
from sim_robot.core.render import Renderer
from sim_robot.core.world import DepthNoise, load_world
from tooling.procs import free_port, router_process

ROBOT = "bot1"


@dataclass
class FakeQuery:
    """A query object like the Zenoh adapter hands to the handler, kept in the process."""

    payload: bytes
    attachment: bytes | None
    key: str = keys.grounding_goal()
    replies: list[bytes] = field(default_factory=list)

    def reply(
        self,
        payload: bytes,
        *,
        key: str | None = None,
        attachment: bytes | None = None,
        encoding: str | None = None,
    ) -> None:
        self.replies.append(payload)

    def reply_err(self, payload: bytes) -> None:
        raise RuntimeError(f"grounding failed: {payload.decode()}")


class OneMap:
    """A MapSource holding one robot's map."""

    def __init__(self, free_space: FreeSpace | None) -> None:
        self.free_space = free_space

    def get(self, robot: str) -> FreeSpace | None:
        return self.free_space


def answer_once(
    payload: bytes, attachment: bytes, params: GroundingParameters, codec: RosCodec, maps: OneMap
) -> None:
    """Answer one goal query through the adapter, as the queryable would."""
    handle_goal(FakeQuery(payload, attachment), params=params, codec=codec, maps=maps)


def transform_of(matrix: np.ndarray) -> Transform:
    """Return T_map←optical (4×4) as a message transform."""
    return transform_from_matrix(matrix, "map", OPTICAL_FRAME)


def percentiles(samples_s: list[float]) -> str:
    """Format p50 / p95 / p99 of durations in seconds as milliseconds."""
    q = statistics.quantiles(samples_s, n=100, method="inclusive")
    return f"{q[49] * 1e3:6.3f} / {q[94] * 1e3:6.3f} / {q[98] * 1e3:6.3f}"


def timed(call: Callable[[], object], iterations: int) -> tuple[list[float], list[float]]:
    """Run ``call`` (after a warm-up); return each run's wall and thread CPU time in seconds.

    CPU time leaves out the time the thread waited for a core, which dominates the wall-clock
    tail on a shared machine.
    """
    for _ in range(min(50, iterations)):
        call()
    wall, cpu = [], []
    for _ in range(iterations):
        start, start_cpu = time.perf_counter(), time.thread_time()
        call()
        cpu.append(time.thread_time() - start_cpu)
        wall.append(time.perf_counter() - start)
    return wall, cpu


def main() -> None:
    """Print p50/p95/p99 latencies of both methods at the three layers."""
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})
    args = [a for a in sys.argv[1:] if not a.startswith("--")]
    iterations = int(args[0]) if args else 2000
    with_zenoh = "--no-zenoh" not in sys.argv

    world = load_world("exp2_person_mailbox")
    world = world.model_copy(
        update={"camera": world.camera.model_copy(update={"noise": DepthNoise()})}
    )
    fx, fy, cx, cy = world.camera.intrinsics
    k = CameraIntrinsics(width=640, height=480, fx=fx, fy=fy, cx=cx, cy=cy)
    t_map_cam = camera_pose(Pose2D(x=0.07, y=-0.05, yaw=0.0), world.camera.mount)
    frame = Renderer(world, seed=1).render(t_map_cam)
    codec = RosCodec()
    payload = codec.encode(depth_image(codec, frame.depth, now_stamp(), OPTICAL_FRAME, "16UC1"))
    depth = frame.depth.astype(np.float32)
    grid = build_map(world, MapParams(), reach=1.0)
    free_space = FreeSpace(
        frame_id="map",
        resolution=grid.resolution,
        origin=(grid.origin_x, grid.origin_y, 0.0),
        cells=grid.values(),
        inflation_radius_m=0.22,
    )
    boxes = {o.label: o.bbox for o in frame.visible if o.label in ("person", "mailbox")}
    boxes["half frame"] = BBox(x_min=160, y_min=120, x_max=480, y_max=360)
    boxes["whole frame"] = BBox(x_min=0, y_min=0, x_max=640, y_max=480)
    params = GroundingParameters()
    transform = transform_of(t_map_cam)
    methods: list[tuple[str, GroundingMethod, FreeSpace | None]] = [
        ("paper", GroundingMethod.PAPER, None),
        ("robust", GroundingMethod.ROBUST, None),
        ("robust+map", GroundingMethod.ROBUST, free_space),
    ]

    def query_for(name: str, box: BBox, method: GroundingMethod) -> GoalQuery:
        return GoalQuery(
            request_id="bench",
            label=name,
            bbox=box,
            intrinsics=k,
            camera_to_map=transform,
            method=method,
            robot=ROBOT,
        )

    print(
        f"{iterations} requests per row; 640x480 depth, payload {len(payload) / 1e3:.0f} KB; "
        f"map {grid.cols}x{grid.rows} cells; p50 / p95 / p99 in ms"
    )
    print(
        f"{'layer':<8} {'method':<11} {'box':<12} {'wall p50 / p95 / p99':>24}  "
        f"{'CPU p50 / p95 / p99':>24}"
    )
    for layer in ("core", "adapter"):
        for label, method, space in methods:
            for name, box in boxes.items():
                query = query_for(name, box, method)
                if layer == "core":
                    wall, cpu = timed(
                        partial(estimate_goal, depth, query, params, space), iterations
                    )
                else:
                    attachment = encode(query)
                    maps = OneMap(space)
                    wall, cpu = timed(
                        partial(answer_once, payload, attachment, params, codec, maps),
                        iterations,
                    )
                print(
                    f"{layer:<8} {label:<11} {name:<12} {percentiles(wall):>24}  "
                    f"{percentiles(cpu):>24}"
                )
    if not with_zenoh:
        return
    port = free_port()
    with router_process(port) as endpoint:
        settings = ZenohSettings(connect=[endpoint])
        with open_session(settings) as server_session, open_session(settings) as client_session:
            server, client = ZenohBus(server_session), ZenohBus(client_session)
            queryable = serve_goal(server, params, codec, OneMap(free_space))
            try:
                rounds = max(100, iterations // 5)
                for label, method, _ in methods[:2]:
                    query = query_for("person", boxes["person"], method)
                    attachment = encode(query)
                    wall, _ = timed(
                        partial(
                            query_model,
                            client,
                            keys.grounding_goal(),
                            GoalEstimate,
                            payload,
                            attachment=attachment,
                            timeout=5.0,
                            service="grounding",
                        ),
                        rounds,
                    )
                    shown = "robust+map" if method is GroundingMethod.ROBUST else label
                    print(f"{'zenoh':<8} {shown:<11} {'person':<12} {percentiles(wall):>24}")
            finally:
                queryable.close()
                server.close()
                client.close()


if __name__ == "__main__":
    main()
