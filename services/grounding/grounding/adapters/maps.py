"""Each configured robot's latched ``nav_msgs/OccupancyGrid``, kept prepared for goal checks.

The robot side publishes the map periodically and serves the latest on the same key (a latched
topic), so the cache subscribes and also queries once at start. A grid is prepared (inflated,
regions labelled) when it first arrives and again only when its contents change: the periodic
republications of the same map cost a decode and a comparison. Preparation runs in the
subscriber's callback; it takes milliseconds for a building-sized map.
"""

from __future__ import annotations

import logging
import threading
from dataclasses import dataclass
from functools import partial
from typing import Any, Protocol

import numpy as np
import numpy.typing as npt

from grounding.core import FreeSpace
from shared import keys
from shared.bus import Bus, Closeable, Sample, fetch_latched
from shared.ros.codec import OCCUPANCY_GRID, RosCodec
from shared.ros.convert import quaternion_to_yaw
from shared.settings import RobotConfig

log = logging.getLogger(__name__)


class MapSource(Protocol):
    """Where the goal service finds a robot's prepared map."""

    def get(self, robot: str) -> FreeSpace | None: ...


@dataclass(frozen=True)
class _Grid:
    frame_id: str
    resolution: float
    origin: tuple[float, float, float]
    cells: npt.NDArray[np.int8]

    def same(self, other: _Grid) -> bool:
        return (
            (self.frame_id, self.resolution, self.origin)
            == (other.frame_id, other.resolution, other.origin)
            and self.cells.shape == other.cells.shape
            and bool(np.array_equal(self.cells, other.cells))
        )


def read_grid(message: Any) -> _Grid:
    """Return the geometry and cells of a decoded OccupancyGrid (``ValueError`` if malformed)."""
    info = message.info
    width, height = int(info.width), int(info.height)
    data = np.asarray(message.data, dtype=np.int8)
    if width <= 0 or height <= 0 or data.size != width * height:
        raise ValueError(f"map data has {data.size} cells for a {width}x{height} grid")
    position = info.origin.position
    return _Grid(
        frame_id=str(message.header.frame_id),
        resolution=float(info.resolution),
        origin=(float(position.x), float(position.y), quaternion_to_yaw(info.origin.orientation)),
        cells=data.reshape(height, width),
    )


class MapCache:
    """The newest prepared map of each robot, from its latched map key."""

    def __init__(
        self,
        bus: Bus,
        robots: list[RobotConfig],
        *,
        inflation_radius_m: float,
        query_timeout_s: float,
    ) -> None:
        self._bus = bus
        self._robots = {robot.name: robot for robot in robots}
        self._inflation_radius_m = inflation_radius_m
        self._query_timeout_s = query_timeout_s
        self._grids: dict[str, _Grid] = {}
        self._maps: dict[str, FreeSpace] = {}
        self._lock = threading.Lock()
        self._handles: list[Closeable] = []

    def key(self, robot: RobotConfig) -> str:
        """Return the bridge key of a robot's map topic."""
        return keys.ros_key(robot.bridge_namespace, robot.topics.map)

    def start(self) -> None:
        """Subscribe to every robot's map and fetch the latched one once."""
        for name, robot in self._robots.items():
            key = self.key(robot)
            codec = RosCodec(robot.ros_distro)
            self._handles.append(self._bus.subscribe(key, partial(self._on_map, name, codec)))
            replies = fetch_latched(self._bus, key, timeout=self._query_timeout_s)
            for reply in replies:
                self._on_map(name, codec, Sample(key=reply.key, payload=reply.payload))
            if not replies:
                log.info(
                    "%s: no latched map on %s yet; goals are unchecked until one comes", name, key
                )

    def get(self, robot: str) -> FreeSpace | None:
        """Return a robot's prepared map, or None if none has arrived (or it is not configured)."""
        with self._lock:
            return self._maps.get(robot)

    def close(self) -> None:
        """Undeclare the subscriptions."""
        for handle in self._handles:
            handle.close()
        self._handles.clear()

    def _on_map(self, robot: str, codec: RosCodec, sample: Sample) -> None:
        try:
            grid = read_grid(codec.decode(sample.payload, OCCUPANCY_GRID))
        except ValueError as exc:
            log.warning("%s: unreadable map on %s: %s", robot, sample.key, exc)
            return
        with self._lock:
            previous = self._grids.get(robot)
        if previous is not None and previous.same(grid):
            return
        try:
            prepared = FreeSpace(
                frame_id=grid.frame_id,
                resolution=grid.resolution,
                origin=grid.origin,
                cells=grid.cells,
                inflation_radius_m=self._inflation_radius_m,
            )
        except ValueError as exc:
            log.warning("%s: unusable map on %s: %s", robot, sample.key, exc)
            return
        with self._lock:
            self._grids[robot] = grid
            self._maps[robot] = prepared
        free = int(prepared.free.sum())
        log.info(
            "%s: map %dx%d at %.3f m in %r, %d free cells in %d regions",
            robot,
            prepared.width,
            prepared.height,
            prepared.resolution,
            prepared.frame_id,
            free,
            int(prepared.labels.max()),
        )
