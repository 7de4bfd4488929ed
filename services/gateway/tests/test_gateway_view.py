"""The chat page's view of a robot over REST: camera JPEG, map, scene; subscriptions on demand.

The robot side is a double on the in-memory bus speaking the bridge's real keys and CDR (a
colour Image stream, the latched OccupancyGrid, Nav2's Path); the coordinator double gives
the robots' poses.
"""

from __future__ import annotations

import io
import threading
from collections.abc import Callable, Iterator

import numpy as np
import pytest
import simplejpeg
from fastapi.testclient import TestClient
from PIL import Image

from gateway.config import GatewaySettings
from gateway.view import downscale, thin_path
from shared import keys
from shared.bus import Closeable, Query, Sample, reply_model
from shared.keys import robot_keys
from shared.memory_bus import InMemoryBus
from shared.messages import MemoryQuery, MemorySnapshot, Point3, Pose2D, RememberedObject, decode
from shared.ros.codec import OCCUPANCY_GRID, RosCodec
from shared.ros.convert import path_message, seconds_to_stamp
from shared.ros.images import rgb_image
from shared.settings import RobotConfig

from .conftest import CoordinatorDouble, assert_error

BOT1 = robot_keys(RobotConfig(name="bot1"))
codec = RosCodec()


class WatchedBus(InMemoryBus):
    """An in-memory bus that tells which keys are subscribed to right now."""

    def __init__(self) -> None:
        super().__init__()
        self.live: list[str] = []

    def subscribe(self, key: str, callback: Callable[[Sample], None]) -> Closeable:
        handle = super().subscribe(key, callback)
        self.live.append(key)
        bus = self

        class Tracked:
            def close(self) -> None:
                if key in bus.live:
                    bus.live.remove(key)
                handle.close()

        return Tracked()


def frame_pixels() -> np.ndarray:
    """A 640×480 frame: red left half, blue right half."""
    pixels = np.zeros((480, 640, 3), dtype=np.uint8)
    pixels[:, :320, 0] = 220
    pixels[:, 320:, 2] = 220
    return pixels


class RobotSide:
    """The robot's bridge keys: a camera stream (20 Hz), a latched map, a path now and then."""

    def __init__(self, bus: InMemoryBus) -> None:
        self.bus = bus
        self.frame = codec.encode(rgb_image(codec, frame_pixels(), seconds_to_stamp(1.0), "cam"))
        # 4 cells wide, 3 high, 0.5 m each; the bottom-left cell (row 0) occupied.
        cells = np.zeros((3, 4), dtype=np.int8)
        cells[0, 0] = 100
        cells[2, 3] = -1
        self.map = codec.encode(
            codec.build(
                OCCUPANCY_GRID,
                {
                    "header": {"stamp": seconds_to_stamp(1.0), "frame_id": "map"},
                    "info": {
                        "resolution": 0.5,
                        "width": 4,
                        "height": 3,
                        "origin": {"position": {"x": -1.0, "y": -0.5}},
                    },
                    "data": cells.reshape(-1),
                },
            )
        )
        points = [(0.1 * i, 0.0) for i in range(1000)]
        self.plan = codec.encode(path_message(codec, points, seconds_to_stamp(1.0), "map"))
        self.camera_on = threading.Event()
        self._stop = threading.Event()
        self._handles = [bus.serve(BOT1.map, self._on_map), bus.serve(keys.memory(), self._memory)]
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _on_map(self, query: Query) -> None:
        query.reply(self.map)

    def _memory(self, query: Query) -> None:
        # The coordinator's object memory (its queryable), one object seen by bot1.
        assert decode(MemoryQuery, query.payload).robot == "bot1"
        seen = RememberedObject(
            object_id="o1",
            label="mailbox",
            position=Point3(x=5.0, y=-1.0),
            robot="bot1",
            seen_at=1.0,
        )
        reply_model(query, MemorySnapshot(objects=[seen]))

    def _run(self) -> None:
        while not self._stop.wait(0.05):
            if self.camera_on.is_set():
                self.bus.publish(BOT1.color, self.frame)
            self.bus.publish(BOT1.plan, self.plan)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(5)
        for handle in self._handles:
            handle.close()


@pytest.fixture
def bus() -> Iterator[WatchedBus]:
    memory = WatchedBus()
    yield memory
    memory.close()


@pytest.fixture
def robot(bus: WatchedBus) -> Iterator[RobotSide]:
    side = RobotSide(bus)
    yield side
    side.close()


@pytest.fixture
def view_client(
    make_client: Callable[[GatewaySettings], TestClient], coordinator: CoordinatorDouble
) -> TestClient:
    coordinator.poses = {"bot1": Pose2D(x=0.5, y=0.25, yaw=1.0), "bot2": Pose2D(x=-0.5, y=0.0)}
    settings = GatewaySettings(
        query_timeout_s=2.0,
        robots=[RobotConfig(name="bot1"), RobotConfig(name="bot2")],
        view_idle_s=1.0,
    )
    return make_client(settings)


def test_the_camera_frame_comes_shrunk_as_a_jpeg_once_per_frame(
    view_client: TestClient, robot: RobotSide, bus: WatchedBus
) -> None:
    assert BOT1.color not in bus.live  # nobody watches yet: no frames come to the gateway
    robot.camera_on.set()
    response = view_client.get("/api/v1/robots/bot1/camera.jpg", params={"width": 320})
    assert response.status_code == 200, response.text
    assert response.headers["content-type"] == "image/jpeg"
    assert (response.headers["x-source-width"], response.headers["x-source-height"]) == (
        "640",
        "480",
    )
    pixels = simplejpeg.decode_jpeg(response.content, colorspace="RGB")
    assert pixels.shape == (240, 320, 3)
    left, right = pixels[120, 40].astype(int), pixels[120, 280].astype(int)
    assert left[0] > 180 and left[2] < 50, left
    assert right[2] > 180 and right[0] < 50, right
    assert BOT1.color in bus.live

    # The same frame again: the page's cached copy is still good.
    again = view_client.get(
        "/api/v1/robots/bot1/camera.jpg",
        params={"width": 320},
        headers={"If-None-Match": response.headers["etag"]},
    )
    assert again.status_code == 304 and not again.content
    # Another size is another encoding.
    wide = view_client.get("/api/v1/robots/bot1/camera.jpg", params={"width": 1280})
    assert simplejpeg.decode_jpeg(wide.content).shape == (480, 640, 3)
    assert wide.headers["etag"] != response.headers["etag"]


def test_nobody_watching_drops_the_subscriptions(
    view_client: TestClient, robot: RobotSide, bus: WatchedBus
) -> None:
    robot.camera_on.set()
    assert view_client.get("/api/v1/robots/bot1/camera.jpg").status_code == 200
    assert view_client.get("/api/v1/robots/bot1/scene").status_code == 200
    assert {BOT1.color, BOT1.plan} <= set(bus.live)
    deadline = threading.Event()
    for _ in range(200):  # view_idle_s is 1 s: gone within 1.5 s (the reaper looks every 0.5 s)
        if not bus.live:
            break
        # The reaper runs on the app's event loop: a request keeps the loop turning.
        view_client.get("/health/live")
        deadline.wait(0.05)
    assert bus.live == []


def test_no_frame_or_bad_input_is_a_clear_error(view_client: TestClient, robot: RobotSide) -> None:
    assert_error(view_client.get("/api/v1/robots/bot2/camera.jpg"), 503, "no_frame")
    assert_error(view_client.get("/api/v1/robots/bot9/camera.jpg"), 404, "unknown_robot")
    assert_error(view_client.get("/api/v1/robots/bot9/map"), 404, "unknown_robot")
    assert_error(view_client.get("/api/v1/robots/bot9/scene"), 404, "unknown_robot")
    for params in ({"width": 8}, {"width": "wide"}, {"quality": 100}, {"width": 5000}):
        message = assert_error(
            view_client.get("/api/v1/robots/bot1/camera.jpg", params=params),
            422,
            "invalid_request",
        )
        assert "width" in message or "quality" in message
    assert_error(view_client.get("/api/v1/robots/b%20t/camera.jpg"), 422, "invalid_request")
    # bot2 publishes no map.
    message = assert_error(view_client.get("/api/v1/robots/bot2/map"), 503, "service_unavailable")
    assert "no map" in message


def test_the_map_comes_as_geometry_and_a_north_up_png(
    view_client: TestClient, robot: RobotSide
) -> None:
    response = view_client.get("/api/v1/robots/bot1/map")
    assert response.status_code == 200, response.text
    info = response.json()
    assert (info["width"], info["height"], info["resolution"]) == (4, 3, 0.5)
    assert (info["origin"]["x"], info["origin"]["y"], info["frame_id"]) == (-1.0, -0.5, "map")
    # The occupied cell and half a metre round it, inside the grid.
    assert info["extent"] == [0.0, 0.0, 1.0, 1.0]
    png = view_client.get(info["image"])
    assert png.status_code == 200 and png.headers["content-type"] == "image/png"
    assert png.headers["etag"] == f'"{info["version"]}"'
    grey = np.asarray(Image.open(io.BytesIO(png.content)))
    assert grey.shape == (3, 4)
    # Row 0 of the grid (the smallest y) is the picture's bottom row.
    assert grey[2, 0] < 100  # occupied: dark
    assert grey[0, 3] not in (grey[2, 1], grey[2, 0])  # unknown: neither free nor occupied
    assert grey[2, 1] > 230  # free: light
    # The same map again keeps its version.
    assert view_client.get("/api/v1/robots/bot1/map").json()["version"] == info["version"]


def test_the_scene_has_the_pose_the_others_and_the_thinned_plan(
    view_client: TestClient, robot: RobotSide
) -> None:
    first = view_client.get("/api/v1/robots/bot1/scene").json()
    assert first["pose"] == {"frame_id": "map", "x": 0.5, "y": 0.25, "yaw": 1.0}
    assert first["others"] == [
        {"robot": "bot2", "pose": {"frame_id": "map", "x": -0.5, "y": 0.0, "yaw": 0.0}}
    ]
    scene = first
    for _ in range(40):  # the first read subscribes; the path comes with the next publication
        if scene["plan"] is not None:
            break
        threading.Event().wait(0.05)
        scene = view_client.get("/api/v1/robots/bot1/scene").json()
    plan = scene["plan"]
    assert plan is not None and plan["frame_id"] == "map"
    assert 2 <= len(plan["points"]) <= 200
    assert plan["points"][0] == [0.0, 0.0]
    assert plan["points"][-1] == pytest.approx([99.9, 0.0])
    assert scene["objects"] == [{"label": "mailbox", "x": 5.0, "y": -1.0, "description": None}]


def test_downscale_and_thinning_keep_the_ends() -> None:
    pixels = np.arange(4 * 6 * 3, dtype=np.uint8).reshape(4, 6, 3)
    assert downscale(pixels, 6) is pixels
    assert downscale(pixels, 3).shape == (2, 3, 3)
    assert downscale(pixels, 2).shape == (1, 2, 3)
    points = [(float(i), 0.0) for i in range(11)]
    assert thin_path(points, 3) == [(0.0, 0.0), (5.0, 0.0), (10.0, 0.0)]
    assert thin_path(points[:2], 3) == points[:2]
