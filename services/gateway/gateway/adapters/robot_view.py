"""The robots' camera, map and path for the chat page, read from their bridge keys on demand.

The gateway subscribes to a robot's colour image, map and ``plan`` only while a page asks for
them: the first request subscribes (and fetches the latched map), every request keeps the
subscription, and one left unasked for ``idle_s`` is undeclared, so a gateway nobody watches
receives no frames. Of each key only the latest sample is kept; a frame is decoded and encoded
as a small JPEG when a page asks, once per frame and size whatever the number of pages.
"""

from __future__ import annotations

import asyncio
import logging
import threading
import time
import zlib
from dataclasses import dataclass
from typing import Any

from gateway.adapters.coordinator import CoordinatorClient
from gateway.core.errors import ApiError
from gateway.view import (
    MapView,
    OtherRobot,
    PathView,
    SceneObject,
    SceneView,
    camera_jpeg,
    colour_pixels,
    grid_cells,
    grid_png,
    map_view,
    thin_path,
)
from shared.bus import Bus, Closeable, Sample, fetch_latched
from shared.keys import robot_keys
from shared.messages import ErrorCode
from shared.ros.codec import COMPRESSED_IMAGE, IMAGE, OCCUPANCY_GRID, PATH, RosCodec
from shared.ros.convert import read_path
from shared.settings import RobotConfig

log = logging.getLogger(__name__)

FIRST_FRAME_WAIT_S = 2.0
"""How long a request that starts the camera subscription waits for its first frame."""
MEMORY_PERIOD_S = 5.0
"""The remembered objects are asked of the coordinator at most this often per robot (their
answer carries thumbnails; a page asks for the scene twice a second)."""


class Watched:
    """The latest sample of one key, subscribed to only while it is read."""

    def __init__(self, bus: Bus, key: str) -> None:
        self._bus = bus
        self.key = key
        self._lock = threading.Lock()
        self._handle: Closeable | None = None
        self._latest: tuple[Sample, float] | None = None
        self._arrived = threading.Event()
        self.read_at = 0.0
        """When it was last read (monotonic s)."""

    def read(self) -> tuple[Sample, float] | None:
        """Return the latest sample and when it came (monotonic s); subscribe if not yet."""
        with self._lock:
            self.read_at = time.monotonic()
            if self._handle is None:
                self._handle = self._bus.subscribe(self.key, self._on_sample)
            return self._latest

    def wait(self, timeout: float) -> tuple[Sample, float] | None:
        """Read, waiting up to ``timeout`` for a first sample."""
        self.read()
        self._arrived.wait(timeout)
        return self.read()

    def put(self, sample: Sample) -> None:
        """Keep ``sample`` as the latest (a subscription's, or a latched one fetched)."""
        with self._lock:
            if self._handle is None:
                return  # dropped meanwhile
            self._latest = (sample, time.monotonic())
        self._arrived.set()

    _on_sample = put

    @property
    def subscribed(self) -> bool:
        """Whether the subscription is declared."""
        with self._lock:
            return self._handle is not None

    def drop(self) -> None:
        """Undeclare the subscription and forget the sample."""
        with self._lock:
            handle, self._handle = self._handle, None
            self._latest = None
            self._arrived.clear()
        if handle is not None:
            handle.close()


@dataclass(frozen=True)
class CameraFrame:
    """A camera frame as the page gets it."""

    jpeg: bytes
    tag: str
    """Names the frame and its encoding (an HTTP ETag)."""
    source_width: int
    source_height: int
    """The size of the robot's frame, in whose pixels detections are given."""
    age_s: float


@dataclass(frozen=True)
class MapPicture:
    """A robot's map: its description and its PNG."""

    view: MapView
    png: bytes


class RobotFeeds:
    """One robot's watched keys and what was made of them (JPEGs, the map's picture)."""

    def __init__(self, bus: Bus, robot: RobotConfig) -> None:
        self.robot = robot
        self.codec = RosCodec(robot.ros_distro)
        rk = robot_keys(robot)
        self.color = Watched(bus, rk.color)
        self.map = Watched(bus, rk.map)
        self.plan = Watched(bus, rk.plan)
        self.lock = threading.Lock()
        self.jpeg: tuple[Sample, int, int, CameraFrame] | None = None
        self.picture: tuple[Sample, MapPicture] | None = None

    @property
    def watched(self) -> tuple[Watched, ...]:
        """Every key it may subscribe to."""
        return (self.color, self.map, self.plan)


class RobotViews:
    """The camera, map and scene of every configured robot, for the page's REST routes."""

    def __init__(
        self,
        bus: Bus,
        robots: list[RobotConfig],
        coordinator: CoordinatorClient,
        *,
        idle_s: float,
        plan_max_age_s: float,
        query_timeout_s: float,
    ) -> None:
        self._bus = bus
        self._feeds = {robot.name: RobotFeeds(bus, robot) for robot in robots}
        self._coordinator = coordinator
        self._idle_s = idle_s
        self._plan_max_age_s = plan_max_age_s
        self._query_timeout_s = query_timeout_s
        self._reaper: asyncio.TimerHandle | None = None
        self._remembered: dict[str, tuple[float, list[SceneObject]]] = {}

    def feeds(self, robot: str) -> RobotFeeds:
        """Return a configured robot's feeds (404 ``unknown_robot`` otherwise)."""
        feeds = self._feeds.get(robot)
        if feeds is None:
            raise ApiError(
                ErrorCode.UNKNOWN_ROBOT,
                f"no robot named {robot!r} is configured at the gateway (LANGNAV_GATEWAY_ROBOTS)",
            )
        self._keep_reaping()
        return feeds

    # ------------------------------------------------------------ camera

    async def camera(self, robot: str, max_width: int, quality: int) -> CameraFrame:
        """Return the robot's latest frame as a JPEG at most ``max_width`` wide."""
        feeds = self.feeds(robot)
        return await asyncio.to_thread(self._camera, feeds, max_width, quality)

    def _camera(self, feeds: RobotFeeds, max_width: int, quality: int) -> CameraFrame:
        latest = feeds.color.wait(FIRST_FRAME_WAIT_S)
        if latest is None:
            raise ApiError(
                ErrorCode.NO_FRAME,
                f"no camera frame from {feeds.robot.name} within {FIRST_FRAME_WAIT_S:g} s",
                status=503,
            )
        sample, received = latest
        with feeds.lock:
            cached = feeds.jpeg
            if cached is not None and cached[:3] == (sample, max_width, quality):
                return _aged(cached[3], received)
            compressed = feeds.robot.color_compressed
            try:
                message = feeds.codec.decode(
                    sample.payload, COMPRESSED_IMAGE if compressed else IMAGE
                )
                pixels = colour_pixels(message, compressed)
            except ValueError as exc:
                raise ApiError(
                    ErrorCode.NO_FRAME,
                    f"the camera frame of {feeds.robot.name} is unreadable: {exc}",
                    status=502,
                ) from None
            height, width = pixels.shape[:2]
            frame = CameraFrame(
                jpeg=camera_jpeg(pixels, max_width, quality),
                tag=f"{zlib.crc32(sample.payload):08x}-{max_width}-{quality}",
                source_width=width,
                source_height=height,
                age_s=0.0,
            )
            feeds.jpeg = (sample, max_width, quality, frame)
        return _aged(frame, received)

    # ------------------------------------------------------------ map

    async def map(self, robot: str, image_url: str) -> MapPicture:
        """Return the robot's occupancy grid (503 when it has published none)."""
        feeds = self.feeds(robot)
        return await asyncio.to_thread(self._map, feeds, image_url)

    def _map(self, feeds: RobotFeeds, image_url: str) -> MapPicture:
        latest = feeds.map.read()
        if latest is None:
            # A latched topic: its last map is asked for, not waited for.
            replies = fetch_latched(self._bus, feeds.map.key, timeout=self._query_timeout_s)
            for reply in replies[:1]:
                feeds.map.put(Sample(key=reply.key, payload=reply.payload))
            latest = feeds.map.read()
        if latest is None:
            raise ApiError(
                ErrorCode.SERVICE_UNAVAILABLE,
                f"{feeds.robot.name} has published no map ({feeds.map.key})",
            )
        sample = latest[0]
        with feeds.lock:
            if feeds.picture is not None and feeds.picture[0] is sample:
                return feeds.picture[1]
            try:
                message = feeds.codec.decode(sample.payload, OCCUPANCY_GRID)
                cells = grid_cells(message)
            except ValueError as exc:
                raise ApiError(
                    ErrorCode.SERVICE_UNAVAILABLE,
                    f"the map of {feeds.robot.name} is unreadable: {exc}",
                    status=502,
                ) from None
            # The same map published again (with a new stamp) keeps its version.
            info = message.info
            version = (
                f"{zlib.crc32(cells.tobytes(), zlib.crc32(repr(_geometry(info)).encode())):08x}"
            )
            if feeds.picture is not None and feeds.picture[1].view.version == version:
                picture = feeds.picture[1]
            else:
                view = map_view(
                    feeds.robot.name, message, cells, version, f"{image_url}?v={version}"
                )
                picture = MapPicture(view=view, png=grid_png(cells))
            feeds.picture = (sample, picture)
        return picture

    # ------------------------------------------------------------ scene

    async def scene(self, robot: str) -> SceneView:
        """Return where the robot and the others are, and its latest path."""
        feeds = self.feeds(robot)
        latest = feeds.plan.read()
        plan = None
        if latest is not None and time.monotonic() - latest[1] <= self._plan_max_age_s:
            try:
                frame, points = read_path(feeds.codec.decode(latest[0].payload, PATH))
            except (ValueError, AttributeError) as exc:
                log.warning("%s: unreadable plan on %s: %s", robot, feeds.plan.key, exc)
            else:
                plan = PathView(
                    frame_id=frame.lstrip("/"),
                    age_s=time.monotonic() - latest[1],
                    points=thin_path(points),
                )
        try:
            statuses = await self._coordinator.robots()
        except ApiError as exc:
            log.info("scene of %s without poses: %s", robot, exc.info.message)
            statuses = []
        pose = next((s.pose for s in statuses if s.robot == robot), None)
        frame_id = pose.frame_id if pose is not None else feeds.robot.map_frame
        others = [
            OtherRobot(robot=s.robot, pose=s.pose)
            for s in statuses
            if s.robot != robot and s.pose is not None and s.pose.frame_id == frame_id
        ]
        return SceneView(
            robot=robot,
            pose=pose,
            others=others,
            plan=plan,
            objects=await self._objects(robot),
        )

    async def _objects(self, robot: str) -> list[SceneObject]:
        """Return the objects remembered on the robot's map, asked at most every few seconds."""
        asked = self._remembered.get(robot)
        now = time.monotonic()
        if asked is not None and now - asked[0] < MEMORY_PERIOD_S:
            return asked[1]
        try:
            remembered = await self._coordinator.remembered(robot)
        except ApiError as exc:
            log.info("scene of %s without remembered objects: %s", robot, exc.info.message)
            remembered = []
        # The coordinator answers with the objects of the robot's site (its map).
        objects = [
            SceneObject(label=o.label, x=o.position.x, y=o.position.y, description=o.description)
            for o in remembered
        ]
        self._remembered[robot] = (now, objects)
        return objects

    # ------------------------------------------------------------ idle subscriptions

    def _keep_reaping(self) -> None:
        """Make sure a timer will drop what nobody reads (called from the event loop)."""
        if self._reaper is None:
            loop = asyncio.get_running_loop()
            self._reaper = loop.call_later(self._idle_s / 2, self._reap)

    def _reap(self) -> None:
        self._reaper = None
        now = time.monotonic()
        active = False
        for feeds in self._feeds.values():
            for watched in feeds.watched:
                if not watched.subscribed:
                    continue
                if now - watched.read_at > self._idle_s:
                    log.info("%s: nobody watches %s; unsubscribed", feeds.robot.name, watched.key)
                    watched.drop()
                else:
                    active = True
        if active:
            self._keep_reaping()


def _aged(frame: CameraFrame, received: float) -> CameraFrame:
    return CameraFrame(
        jpeg=frame.jpeg,
        tag=frame.tag,
        source_width=frame.source_width,
        source_height=frame.source_height,
        age_s=max(0.0, time.monotonic() - received),
    )


def _geometry(info: Any) -> tuple[Any, ...]:
    o = info.origin
    return (
        info.width,
        info.height,
        info.resolution,
        o.position.x,
        o.position.y,
        o.orientation.z,
        o.orientation.w,
    )
