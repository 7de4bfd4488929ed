"""The world's occupancy grid: walls and object footprints rasterised on a regular grid.

Every wall and every object part that reaches below ``max_obstacle_height`` (Nav2's costmap
parameter, default 2 m) projects a footprint on the floor: a rotated rectangle (walls, boxes)
or a disk (cylinders, spheres). For each cell centre the grid keeps its *clearance*, the exact
distance to the nearest footprint (0 inside one), and which footprint that is; a cell is
occupied when a footprint comes within half a cell of its centre. The grid spans the world's
content (and the given extra points, e.g. robot start poses) plus ``margin``; every cell of it
is known, so the published map has no -1 cells.

Rows run along +y from the origin (the grid's lower-left corner), columns along +x, the layout
of ``nav_msgs/OccupancyGrid``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from sim_robot.core.world import BoxPart, CylinderPart, World, WorldObject

FREE = 0
OCCUPIED = 100
MAX_CELLS = 4_000_000
"""Bound on the grid size (a 100 m × 100 m world at 5 cm): beyond it the world is an error."""


class MapParams(BaseModel):
    """How the world is rasterised into the occupancy grid."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    resolution: float = Field(default=0.05, ge=0.01, le=1.0)
    """Cell size (m); Nav2's costmaps default to 0.05."""
    margin: float = Field(default=1.0, ge=0.0, le=50.0)
    """Free border around the world's content (m)."""
    max_obstacle_height: float = Field(default=2.0, gt=0.0)
    """Parts whose lowest point is at or above this height (m) are not obstacles."""


@dataclass(frozen=True)
class Footprint:
    """An obstacle's outline on the floor: a rotated rectangle, or a disk when ``radius`` is set."""

    label: str
    x: float
    y: float
    yaw: float = 0.0
    half_x: float = 0.0
    half_y: float = 0.0
    radius: float | None = None

    def bounds(self) -> tuple[float, float, float, float]:
        """Return (x_min, y_min, x_max, y_max) of the outline."""
        if self.radius is not None:
            r = self.radius
            return self.x - r, self.y - r, self.x + r, self.y + r
        c, s = abs(math.cos(self.yaw)), abs(math.sin(self.yaw))
        ex = self.half_x * c + self.half_y * s
        ey = self.half_x * s + self.half_y * c
        return self.x - ex, self.y - ey, self.x + ex, self.y + ey

    def distance(self, xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
        """Return the distance from each point to the outline (0 inside), broadcasting."""
        dx, dy = xs - self.x, ys - self.y
        if self.radius is not None:
            out: np.ndarray = np.maximum(np.hypot(dx, dy) - self.radius, 0.0)
            return out
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        u = np.maximum(np.abs(dx * c + dy * s) - self.half_x, 0.0)
        v = np.maximum(np.abs(-dx * s + dy * c) - self.half_y, 0.0)
        return np.hypot(u, v)


def _part_footprint(obj: WorldObject, part: Any) -> Footprint:
    c, s = math.cos(obj.pose.yaw), math.sin(obj.pose.yaw)
    x = obj.pose.x + c * part.x - s * part.y
    y = obj.pose.y + s * part.x + c * part.y
    if isinstance(part, BoxPart):
        return Footprint(
            obj.label, x, y, obj.pose.yaw + part.yaw, part.size[0] / 2.0, part.size[1] / 2.0
        )
    return Footprint(obj.label, x, y, radius=part.radius)


def _part_heights(part: Any) -> tuple[float, float]:
    if isinstance(part, BoxPart):
        return part.z, part.z + part.size[2]
    if isinstance(part, CylinderPart):
        return part.z, part.z + part.height
    return part.z, part.z + 2.0 * part.radius


def footprints(world: World, max_obstacle_height: float) -> list[Footprint]:
    """Return the floor outlines of every wall and every object part below the height limit."""
    out: list[Footprint] = []
    for wall in world.walls:
        (x0, y0), (x1, y1) = wall.start, wall.end
        out.append(
            Footprint(
                "wall",
                (x0 + x1) / 2.0,
                (y0 + y1) / 2.0,
                math.atan2(y1 - y0, x1 - x0),
                wall.length / 2.0,
                wall.thickness / 2.0,
            )
        )
    for obj in world.objects:
        for part in obj.parts:
            bottom, top = _part_heights(part)
            if bottom < max_obstacle_height and top > 0.0:
                out.append(_part_footprint(obj, part))
    return out


@dataclass(frozen=True, eq=False)
class OccupancyMap:
    """The rasterised world: per-cell clearance to the nearest footprint and its label."""

    resolution: float
    origin_x: float
    origin_y: float
    clearance: np.ndarray
    """float32 (rows, cols): distance from the cell centre to the nearest footprint (m); inf
    where none is within ``reach``."""
    owner: np.ndarray
    """int32 (rows, cols): index in ``labels`` of that footprint, -1 for none."""
    labels: tuple[str, ...]
    reach: float

    @property
    def rows(self) -> int:
        """Cells along y."""
        return int(self.clearance.shape[0])

    @property
    def cols(self) -> int:
        """Cells along x."""
        return int(self.clearance.shape[1])

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        """Return (x_min, y_min, x_max, y_max) of the grid."""
        return (
            self.origin_x,
            self.origin_y,
            self.origin_x + self.cols * self.resolution,
            self.origin_y + self.rows * self.resolution,
        )

    @property
    def occupied(self) -> np.ndarray:
        """Boolean (rows, cols): a footprint comes within half a cell of the centre."""
        out: np.ndarray = self.clearance <= self.resolution / 2.0
        return out

    def cell(self, x: float, y: float) -> tuple[int, int] | None:
        """Return the (row, col) holding point (x, y), or None outside the grid."""
        if not (math.isfinite(x) and math.isfinite(y)):
            return None
        col = math.floor((x - self.origin_x) / self.resolution)
        row = math.floor((y - self.origin_y) / self.resolution)
        if 0 <= row < self.rows and 0 <= col < self.cols:
            return row, col
        return None

    def centre(self, row: int, col: int) -> tuple[float, float]:
        """Return the map coordinates of a cell's centre."""
        return (
            self.origin_x + (col + 0.5) * self.resolution,
            self.origin_y + (row + 0.5) * self.resolution,
        )

    def label_at(self, x: float, y: float) -> str | None:
        """Return the label of the footprint nearest to (x, y) within ``reach``, if any."""
        cell = self.cell(x, y)
        if cell is None:
            return None
        index = int(self.owner[cell])
        return self.labels[index] if index >= 0 else None

    def values(self) -> np.ndarray:
        """Return the int8 (rows, cols) occupancy: 0 free, 100 occupied."""
        return np.where(self.occupied, OCCUPIED, FREE).astype(np.int8)

    def describe_bounds(self) -> str:
        """Return the grid's extent as text for error messages."""
        x0, y0, x1, y1 = self.bounds
        return f"x {x0:.2f}..{x1:.2f}, y {y0:.2f}..{y1:.2f}"


def build_map(
    world: World,
    params: MapParams,
    *,
    reach: float,
    include: Sequence[tuple[float, float]] = (),
) -> OccupancyMap:
    """Rasterise ``world``; clearance is exact up to ``reach`` metres from each footprint.

    ``include`` lists points the grid must cover (robot start poses). Raises ``ValueError``
    when the grid would exceed :data:`MAX_CELLS`.
    """
    shapes = footprints(world, params.max_obstacle_height)
    boxes = [f.bounds() for f in shapes] + [(x, y, x, y) for x, y in include]
    if not boxes:
        boxes = [(world.robot.start.x, world.robot.start.y) * 2]
    res = params.resolution
    x_min = min(b[0] for b in boxes) - params.margin
    y_min = min(b[1] for b in boxes) - params.margin
    x_max = max(b[2] for b in boxes) + params.margin
    y_max = max(b[3] for b in boxes) + params.margin
    # The epsilon keeps float noise (-0.55 / 0.05 = -11.000000000000002) from adding a cell;
    # the last cell is the one holding x_max, so a point on the far edge is still covered.
    origin_x = math.floor(x_min / res + 1e-9) * res
    origin_y = math.floor(y_min / res + 1e-9) * res
    cols = math.floor((x_max - origin_x) / res) + 1
    rows = math.floor((y_max - origin_y) / res) + 1
    if rows * cols > MAX_CELLS:
        raise ValueError(
            f"world {world.name}: a {cols} x {rows} grid at {res} m exceeds {MAX_CELLS} cells; "
            "use a coarser map.resolution or a smaller world"
        )
    clearance = np.full((rows, cols), np.inf, dtype=np.float32)
    owner = np.full((rows, cols), -1, dtype=np.int32)
    labels = sorted({f.label for f in shapes})
    for shape in shapes:
        bx0, by0, bx1, by1 = shape.bounds()
        c0 = max(0, math.floor((bx0 - reach - origin_x) / res))
        c1 = min(cols, math.ceil((bx1 + reach - origin_x) / res) + 1)
        r0 = max(0, math.floor((by0 - reach - origin_y) / res))
        r1 = min(rows, math.ceil((by1 + reach - origin_y) / res) + 1)
        if c0 >= c1 or r0 >= r1:
            continue
        xs = origin_x + (np.arange(c0, c1) + 0.5) * res
        ys = origin_y + (np.arange(r0, r1) + 0.5) * res
        d = shape.distance(xs[None, :], ys[:, None]).astype(np.float32)
        d[d > reach] = np.inf
        window = clearance[r0:r1, c0:c1]
        closer = d < window
        window[closer] = d[closer]
        owner[r0:r1, c0:c1][closer] = labels.index(shape.label)
    return OccupancyMap(res, origin_x, origin_y, clearance, owner, tuple(labels), reach)


def occupancy_grid_values(
    grid: OccupancyMap, frame_id: str, stamp: dict[str, int]
) -> dict[str, Any]:
    """Return plain ``nav_msgs/OccupancyGrid`` values of the grid (loaded at ``stamp``)."""
    return {
        "header": {"stamp": stamp, "frame_id": frame_id},
        "info": {
            "map_load_time": stamp,
            "resolution": grid.resolution,
            "width": grid.cols,
            "height": grid.rows,
            "origin": {
                "position": {"x": grid.origin_x, "y": grid.origin_y, "z": 0.0},
                "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0},
            },
        },
        "data": grid.values().reshape(-1),
    }
