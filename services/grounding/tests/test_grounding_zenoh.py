"""``python -m grounding`` against a real Zenoh router on loopback: start, answer, stop.

The test side plays the robot's latched map (a queryable on ``bot1/map``, declared before the
service starts, so the service's start-up query finds it) and a client of the goal queryable.
"""

from __future__ import annotations

import signal
from typing import TYPE_CHECKING

import numpy as np
import pytest

from shared import keys
from shared.bus import BusError, Query, query_model
from shared.messages import (
    BBox,
    CameraIntrinsics,
    ErrorCode,
    GoalEstimate,
    GoalQuery,
    GroundingMethod,
    Point3,
    Quaternion,
    Transform,
    encode,
)
from shared.ros.codec import OCCUPANCY_GRID, RosCodec
from shared.ros.images import depth_image
from shared.zenoh_bus import ZenohBus
from tooling.procs import wait_until

if TYPE_CHECKING:
    from conftest import ServiceRunner

CODEC = RosCodec()
OPTICAL = "camera_color_optical_frame"
MAP_KEY = keys.ros_key("bot1", "/map")
K = CameraIntrinsics(width=640, height=480, fx=500, fy=500, cx=320, cy=240)
# Camera 0.5 m up at (1, 2), facing +x: the box's target is (6, 1) at 5 m (see the core tests).
FORWARD = Transform(
    parent_frame="map",
    child_frame=OPTICAL,
    translation=Point3(x=1.0, y=2.0, z=0.5),
    rotation=Quaternion(x=-0.5, y=0.5, z=-0.5, w=0.5),
)


def blocked_map() -> bytes:
    """0.1 m cells from the origin, columns 55..58 (x 5.5..5.9) occupied."""
    cells = np.zeros((40, 80), np.int8)
    cells[:, 55:59] = 100
    message = CODEC.build(
        OCCUPANCY_GRID,
        {
            "header": {"stamp": {"sec": 1, "nanosec": 0}, "frame_id": "map"},
            "info": {
                "resolution": 0.1,
                "width": 80,
                "height": 40,
                "origin": {"position": {"x": 0.0, "y": 0.0, "z": 0.0}, "orientation": {"w": 1.0}},
            },
            "data": cells.reshape(-1),
        },
    )
    return CODEC.encode(message)


def test_service_process_answers_and_stops_cleanly(
    zenoh_bus: ZenohBus, zenoh_service: ServiceRunner
) -> None:
    grid = blocked_map()
    bus = zenoh_bus

    def latched(query: Query) -> None:
        query.reply(grid, key=MAP_KEY)

    robot_map = bus.serve(MAP_KEY, latched)
    try:
        with zenoh_service(
            "grounding", {"LANGNAV_GROUNDING_STANDOFFS": '{"mailbox": 0.5}'}
        ) as proc:
            depth = CODEC.encode(
                depth_image(
                    CODEC,
                    np.full((480, 640), 5.0, np.float32),
                    {"sec": 1, "nanosec": 0},
                    OPTICAL,
                    "16UC1",
                )
            )
            paper = GoalQuery(
                request_id="r1",
                label="mailbox",
                bbox=BBox(x_min=400, y_min=220, x_max=440, y_max=260),
                intrinsics=K,
                camera_to_map=Transform(
                    parent_frame="map",
                    child_frame=OPTICAL,
                    translation=Point3(x=0, y=0, z=0),
                    rotation=Quaternion(),
                ),
                method=GroundingMethod.PAPER,
            )

            def ask(query: GoalQuery, payload: bytes = depth) -> GoalEstimate:
                return query_model(
                    bus,
                    keys.grounding_goal(),
                    GoalEstimate,
                    payload,
                    attachment=encode(query),
                    timeout=5.0,
                    service="grounding",
                )

            # δ from the environment: 0.5 -> d' = 4.5, X = 100 * 4.5 / 500 = 0.9
            estimate = ask(paper)
            assert estimate.standoff_m == 0.5 and estimate.method is GroundingMethod.PAPER
            assert estimate.goal.position.x == pytest.approx(0.9)
            # The default method, checked against bot1's latched map: the goal 0.5 m short
            # of the target (5.51, 1.10) is in the inflated obstacle; it moves to x = 5.25.
            robust = paper.model_copy(
                update={"method": None, "robot": "bot1", "camera_to_map": FORWARD}
            )
            wait_until(
                lambda: ask(robust).snapped_m is not None,
                timeout=5,
                what="grounding to have bot1's map",
            )
            estimate = ask(robust)
            assert estimate.method is GroundingMethod.ROBUST
            assert (estimate.target.x, estimate.target.y) == pytest.approx((6.0, 1.0))
            assert estimate.goal.position.x == pytest.approx(5.25)
            assert estimate.snapped_m is not None and estimate.snapped_m > 0.2
            with pytest.raises(BusError) as info:
                ask(paper, b"junk")
            assert info.value.error.code is ErrorCode.INVALID_REQUEST
            proc.send_signal(signal.SIGINT)
            assert proc.wait(timeout=10) == 0
    finally:
        robot_map.close()
