"""The goal queryable on an InMemoryBus: depth CDR payloads, GoalQuery attachments, errors.

The paper-method cases pin ``method: paper`` (hand-computed values); the robust cases below
leave it unset and check the default, with and without a robot's map.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Iterator

import numpy as np
import pytest

from grounding.adapters.goal_service import serve_goal
from grounding.adapters.maps import MapCache
from grounding.core import GroundingParameters
from shared import keys
from shared.bus import BusError, query_model
from shared.memory_bus import InMemoryBus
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
from shared.ros.images import depth_image, rgb_image
from shared.settings import default_robots

CODEC = RosCodec()
STAMP = {"sec": 1700000000, "nanosec": 0}
OPTICAL = "camera_color_optical_frame"
K = CameraIntrinsics(width=640, height=480, fx=500.0, fy=500.0, cx=320.0, cy=240.0)
FORWARD = Transform(
    parent_frame="map",
    child_frame=OPTICAL,
    translation=Point3(x=1.0, y=2.0, z=0.5),
    rotation=Quaternion(x=-0.5, y=0.5, z=-0.5, w=0.5),
)
QUERY = GoalQuery(
    request_id="r1",
    label="mailbox",
    bbox=BBox(x_min=400.0, y_min=220.0, x_max=440.0, y_max=260.0),
    intrinsics=K,
    camera_to_map=FORWARD,
    method=GroundingMethod.PAPER,
)


@pytest.fixture
def bus() -> Iterator[InMemoryBus]:
    memory = InMemoryBus()
    served = serve_goal(memory, GroundingParameters(), CODEC)
    yield memory
    served.close()
    memory.close()


def depth_payload(depth_m: np.ndarray, encoding: str) -> bytes:
    return CODEC.encode(depth_image(CODEC, depth_m, STAMP, OPTICAL, encoding))


def ask(bus: InMemoryBus, payload: bytes, attachment: bytes | None = None) -> GoalEstimate:
    return query_model(
        bus,
        keys.grounding_goal(),
        GoalEstimate,
        payload,
        attachment=encode(QUERY) if attachment is None else attachment,
        timeout=10.0,
        service="grounding",
    )


def error_of(bus: InMemoryBus, payload: bytes, attachment: bytes | None = None) -> BusError:
    with pytest.raises(BusError) as info:
        ask(bus, payload, attachment)
    return info.value


@pytest.mark.parametrize("encoding", ["16UC1", "32FC1"])
def test_goal_from_depth_payloads(bus: InMemoryBus, encoding: str) -> None:
    # 5.0 m is 5000 mm in 16UC1. d' = 4.7: optical (0.94, 0, 4.7) -> map (5.7, 1.06), z = 0.
    estimate = ask(bus, depth_payload(np.full((480, 640), 5.0, np.float32), encoding))
    assert estimate.depth_m == pytest.approx(5.0)
    assert estimate.standoff_m == 0.3
    p = estimate.goal.position
    assert (p.x, p.y, p.z) == pytest.approx((5.7, 1.06, 0.0))
    assert estimate.goal.frame_id == "map" and estimate.goal.yaw is None
    t = estimate.target
    assert (t.x, t.y, t.z) == pytest.approx((6.0, 1.0, 0.5))


def test_16uc1_millimetres_and_zero_holes(bus: InMemoryBus) -> None:
    depth = np.zeros((480, 640), np.float32)
    depth[241, 421] = 2.345  # 2345 mm; every other pixel is a hole (0)
    assert ask(bus, depth_payload(depth, "16UC1")).depth_m == pytest.approx(2.345)


def test_32fc1_nan_holes_are_skipped(bus: InMemoryBus) -> None:
    depth = np.full((480, 640), np.nan, np.float32)
    depth[239, 419] = 3.25
    assert ask(bus, depth_payload(depth, "32FC1")).depth_m == 3.25


def test_no_valid_depth_is_invalid_depth(bus: InMemoryBus) -> None:
    error = error_of(bus, depth_payload(np.zeros((480, 640), np.float32), "16UC1"))
    assert error.error.code is ErrorCode.INVALID_DEPTH
    assert "5x5 window around pixel (420, 240)" in error.error.message


def test_size_mismatch_is_invalid_depth(bus: InMemoryBus) -> None:
    error = error_of(bus, depth_payload(np.full((240, 320), 5.0, np.float32), "32FC1"))
    assert error.error.code is ErrorCode.INVALID_DEPTH


def test_too_close_is_grounding_failed(bus: InMemoryBus) -> None:
    error = error_of(bus, depth_payload(np.full((480, 640), 0.2, np.float32), "32FC1"))
    assert error.error.code is ErrorCode.GROUNDING_FAILED
    assert "closer than the standoff" in error.error.message


def test_query_overrides_reach_the_core(bus: InMemoryBus) -> None:
    depth = np.full((480, 640), 5.0, np.float32)
    depth[243, 423] = 1.5  # only inside a radius-3 window
    custom = QUERY.model_copy(update={"standoff_m": 1.0, "window_radius": 3})
    estimate = ask(bus, depth_payload(depth, "32FC1"), encode(custom))
    assert estimate.depth_m == 1.5 and estimate.standoff_m == 1.0


def test_colour_payload_is_invalid_request(bus: InMemoryBus) -> None:
    rgb = CODEC.encode(rgb_image(CODEC, np.zeros((480, 640, 3), np.uint8), STAMP, OPTICAL))
    error = error_of(bus, rgb)
    assert error.error.code is ErrorCode.INVALID_REQUEST
    assert "'rgb8' is not a depth encoding" in error.error.message


def test_garbage_payload_is_invalid_request(bus: InMemoryBus) -> None:
    error = error_of(bus, b"\x00\x01\x00\x00garbage")
    assert error.error.code is ErrorCode.INVALID_REQUEST
    assert "sensor_msgs/Image" in error.error.message


def test_truncated_depth_data_is_invalid_request(bus: InMemoryBus) -> None:
    image = depth_image(CODEC, np.full((480, 640), 5.0, np.float32), STAMP, OPTICAL, "16UC1")
    image.data = image.data[:1000]
    error = error_of(bus, CODEC.encode(image))
    assert error.error.code is ErrorCode.INVALID_REQUEST
    assert "does not fit" in error.error.message


@pytest.mark.parametrize(
    "attachment",
    [
        b"{not json",
        b'{"request_id": "r1"}',
        encode(QUERY)[:-1] + b', "extra": 1}',
        encode(QUERY).replace(b'"window_radius":null', b'"window_radius":-1'),
    ],
)
def test_bad_attachment_is_invalid_request(bus: InMemoryBus, attachment: bytes) -> None:
    payload = depth_payload(np.full((480, 640), 5.0, np.float32), "16UC1")
    error = error_of(bus, payload, attachment)
    assert error.error.code is ErrorCode.INVALID_REQUEST
    assert "not a GoalQuery" in error.error.message


def test_missing_attachment_is_invalid_request(bus: InMemoryBus) -> None:
    payload = depth_payload(np.full((480, 640), 5.0, np.float32), "16UC1")
    with pytest.raises(BusError) as info:
        query_model(
            bus, keys.grounding_goal(), GoalEstimate, payload, timeout=10.0, service="grounding"
        )
    assert info.value.error.code is ErrorCode.INVALID_REQUEST
    assert "missing GoalQuery" in info.value.error.message


# ---------------------------------------------------------------- robust (the default) and maps

ROBUST_QUERY = QUERY.model_copy(update={"method": None, "robot": "bot1"})
MAP_KEY = keys.ros_key("bot1", "/map")


def grid_payload(cells: np.ndarray, *, frame: str = "map", sec: int = 1) -> bytes:
    """An OccupancyGrid CDR: 0.1 m cells from the map origin."""
    height, width = cells.shape
    message = CODEC.build(
        OCCUPANCY_GRID,
        {
            "header": {"stamp": {"sec": sec, "nanosec": 0}, "frame_id": frame},
            "info": {
                "resolution": 0.1,
                "width": width,
                "height": height,
                "origin": {"position": {"x": 0.0, "y": 0.0, "z": 0.0}, "orientation": {"w": 1.0}},
            },
            "data": cells.astype(np.int8).reshape(-1),
        },
    )
    return CODEC.encode(message)


def blocked() -> np.ndarray:
    """Occupied columns 55..58 (x 5.5..5.9): the robust goal (~5.71, 1.06) lies in them."""
    cells = np.zeros((40, 80), np.int8)
    cells[:, 55:59] = 100
    return cells


@pytest.fixture
def mapped() -> Iterator[tuple[InMemoryBus, MapCache]]:
    memory = InMemoryBus()
    latched = memory.serve(
        MAP_KEY, lambda q: q.reply(grid_payload(np.zeros((40, 80), np.int8)), key=MAP_KEY)
    )
    maps = MapCache(memory, default_robots(), inflation_radius_m=0.25, query_timeout_s=2.0)
    maps.start()
    served = serve_goal(memory, GroundingParameters(), CODEC, maps)
    yield memory, maps
    served.close()
    maps.close()
    latched.close()
    memory.close()


def flat(value: float = 5.0) -> bytes:
    return depth_payload(np.full((480, 640), value, np.float32), "32FC1")


def test_robust_is_the_default_and_faces_the_target(bus: InMemoryBus) -> None:
    estimate = ask(bus, flat(), encode(ROBUST_QUERY))
    assert estimate.method is GroundingMethod.ROBUST
    # Target (6, 1) (see test_grounding_robust); the goal is 0.3 m short on the floor.
    t, g = estimate.target, estimate.goal
    assert (t.x, t.y) == pytest.approx((6.0, 1.0))
    assert math.hypot(t.x - g.position.x, t.y - g.position.y) == pytest.approx(0.3)
    assert g.yaw == pytest.approx(math.atan2(t.y - g.position.y, t.x - g.position.x))
    assert estimate.snapped_m is None  # this bus has no maps


def test_goal_checked_against_the_robots_latched_map(
    mapped: tuple[InMemoryBus, MapCache],
) -> None:
    bus, maps = mapped
    # The latched map from the start-up query is all free: the goal stays.
    assert ask(bus, flat(), encode(ROBUST_QUERY)).snapped_m == 0.0
    # A new map arrives with an obstacle where the goal is: it moves to column 52 (x 5.25).
    bus.publish(MAP_KEY, grid_payload(blocked()))
    estimate = ask(bus, flat(), encode(ROBUST_QUERY))
    assert (estimate.goal.position.x, estimate.goal.position.y) == pytest.approx((5.25, 1.05))
    assert estimate.snapped_m is not None and estimate.snapped_m > 0.4
    # The same map republished (a new stamp) is not prepared again.
    prepared = maps.get("bot1")
    bus.publish(MAP_KEY, grid_payload(blocked(), sec=2))
    assert maps.get("bot1") is prepared


def test_paper_other_robots_and_other_frames_skip_the_map(
    mapped: tuple[InMemoryBus, MapCache],
) -> None:
    bus, maps = mapped
    bus.publish(MAP_KEY, grid_payload(blocked()))
    paper = QUERY.model_copy(update={"robot": "bot1"})
    assert ask(bus, flat(), encode(paper)).snapped_m is None
    stranger = ROBUST_QUERY.model_copy(update={"robot": "bot7"})
    assert ask(bus, flat(), encode(stranger)).snapped_m is None
    assert (
        ask(bus, flat(), encode(ROBUST_QUERY.model_copy(update={"robot": None}))).snapped_m is None
    )
    bus.publish(MAP_KEY, grid_payload(blocked(), frame="odom"))
    odom = maps.get("bot1")
    assert odom is not None and odom.frame_id == "odom"
    assert ask(bus, flat(), encode(ROBUST_QUERY)).snapped_m is None


def test_unusable_maps_are_ignored_with_a_warning(
    mapped: tuple[InMemoryBus, MapCache], caplog: pytest.LogCaptureFixture
) -> None:
    bus, maps = mapped
    before = maps.get("bot1")
    bus.publish(MAP_KEY, b"\x00\x01\x00\x00junk")
    message = CODEC.decode(grid_payload(blocked()), OCCUPANCY_GRID)
    message.info.resolution = 0.0
    bus.publish(MAP_KEY, CODEC.encode(message))
    message.info.resolution = 0.1
    message.data = message.data[:10]
    bus.publish(MAP_KEY, CODEC.encode(message))
    assert maps.get("bot1") is before
    warnings = [r.getMessage() for r in caplog.records if r.levelname == "WARNING"]
    assert len(warnings) == 3
    assert "unusable map" in warnings[1] and "resolution" in warnings[1]
    assert "10 cells for a 80x40 grid" in warnings[2]


def test_robot_without_a_map_yet(caplog: pytest.LogCaptureFixture) -> None:
    memory = InMemoryBus()
    caplog.set_level(logging.INFO)
    maps = MapCache(memory, default_robots(), inflation_radius_m=0.2, query_timeout_s=1.0)
    maps.start()
    try:
        assert maps.get("bot1") is None
        assert any("no latched map on bot1/map yet" in r.getMessage() for r in caplog.records)
    finally:
        maps.close()
        memory.close()
