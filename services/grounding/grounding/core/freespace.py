"""An occupancy grid prepared for goal checks: free cells, their connected regions, snapping.

Cells follow ``nav_msgs/OccupancyGrid``: row-major from the origin cell, values 0–100 the
occupancy probability in percent, -1 unknown. A cell is *occupied* at ≥ ``OCCUPIED_THRESHOLD``
(map_server's default ``occupied_thresh`` 0.65), *unknown* below 0, and *free* when it is
neither and no occupied cell centre lies within the inflation radius of its centre (with the
inflation radius = the robot's radius that is the space Nav2's planner refuses a goal in).
Unknown cells are not free: a goal there is not known to be reachable.

Free cells are grouped into 4-connected regions once per map (a union-find over the row runs of
free cells, so the cost grows with the number of runs, not cells). A goal is *reachable* when
its cell is in the region of the robot's cell. :meth:`FreeSpace.snap` leaves a free, reachable
goal where it is and otherwise moves it to the centre of a cell of the robot's region within
``max_snap_m`` of it: the one with the least distance to the goal plus however much farther from
the robot than the goal it lies. So the goal leaves an obstacle on the robot's side rather than
behind it, unless that side is much farther; exact ties go to the cell nearer the robot.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from grounding.core.common import GroundingError
from shared.messages import ErrorCode

OCCUPIED_THRESHOLD = 65

BoolArray = npt.NDArray[np.bool_]
IntArray = npt.NDArray[np.int32]


@dataclass(frozen=True)
class Snap:
    """Where the goal ends up and how far it was moved (0 when it already was free)."""

    x: float
    y: float
    moved_m: float


def inflate(occupied: BoolArray, radius_cells: float) -> BoolArray:
    """Return the cells whose centre lies within ``radius_cells`` of an occupied cell's centre."""
    h, w = occupied.shape
    reach = math.floor(radius_cells)
    # A disc is a stack of horizontal runs: for row offset dy, columns within
    # floor(sqrt(r² - dy²)). Each run is a horizontal dilation, one prefix-sum difference.
    prefix = np.zeros((h, w + 1), dtype=np.int32)
    np.cumsum(occupied, axis=1, out=prefix[:, 1:])
    columns = np.arange(w)
    out = occupied.copy()
    for dy in range(min(reach, h - 1) + 1):
        half = math.floor(math.sqrt(max(radius_cells * radius_cells - dy * dy, 0.0)) + 1e-9)
        lo = np.clip(columns - half, 0, w)
        hi = np.clip(columns + half + 1, 0, w)
        run = (prefix[:, hi] - prefix[:, lo]) > 0
        # out[r] |= run[r - dy] and run[r + dy], where those rows exist.
        out[dy:] |= run[: h - dy]
        out[: h - dy] |= run[dy:]
    return out


def label_regions(free: BoolArray) -> IntArray:
    """Label the 4-connected regions of ``free`` 1, 2, …; cells that are not free get 0."""
    h, w = free.shape
    padded = np.zeros((h, w + 2), dtype=np.int8)
    padded[:, 1:-1] = free
    step = np.diff(padded, axis=1)
    # Row-major order pairs every run's start with its end.
    run_row, run_start = np.nonzero(step == 1)
    _, run_end = np.nonzero(step == -1)
    runs = run_row.size
    labels = np.zeros((h, w), dtype=np.int32)
    if runs == 0:
        return labels
    parent = list(range(runs))

    def root(i: int) -> int:
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    first = np.searchsorted(run_row, np.arange(h + 1)).tolist()
    starts, ends = run_start.tolist(), run_end.tolist()
    for row in range(h - 1):
        i, i_end = first[row], first[row + 1]
        j, j_end = first[row + 1], first[row + 2]
        while i < i_end and j < j_end:
            if starts[i] < ends[j] and starts[j] < ends[i]:  # the column ranges overlap
                a, b = root(i), root(j)
                if a != b:
                    parent[max(a, b)] = min(a, b)
            if ends[i] < ends[j]:
                i += 1
            else:
                j += 1
    roots = np.array([root(i) for i in range(runs)])
    _, run_label = np.unique(roots, return_inverse=True)
    lengths = run_end - run_start
    offsets = np.arange(int(lengths.sum())) - np.repeat(np.cumsum(lengths) - lengths, lengths)
    flat = np.repeat(run_row * w + run_start, lengths) + offsets
    labels.reshape(-1)[flat] = np.repeat(run_label.astype(np.int32) + 1, lengths)
    return labels


class FreeSpace:
    """A map's free cells and their regions, in the map's frame."""

    def __init__(
        self,
        *,
        frame_id: str,
        resolution: float,
        origin: tuple[float, float, float],
        cells: npt.NDArray[np.integer[Any]],
        inflation_radius_m: float,
    ) -> None:
        """Prepare a grid: ``origin`` = (x, y, yaw) of cell (0, 0)'s corner, ``cells`` rows×cols.

        Raises ``ValueError`` for a grid that cannot be one.
        """
        if not (math.isfinite(resolution) and resolution > 0):
            raise ValueError(f"map resolution must be a positive number, got {resolution}")
        if not all(math.isfinite(v) for v in origin):
            raise ValueError(f"map origin {origin} is not finite")
        if cells.ndim != 2 or cells.size == 0:
            raise ValueError(f"map cells must be a non-empty 2-D grid, got shape {cells.shape}")
        if not (math.isfinite(inflation_radius_m) and inflation_radius_m >= 0):
            raise ValueError(f"inflation radius must be >= 0, got {inflation_radius_m}")
        self.frame_id = frame_id.lstrip("/")
        self.resolution = resolution
        self.origin = origin
        self.height, self.width = cells.shape
        occupied = cells >= OCCUPIED_THRESHOLD
        self.free: BoolArray = (cells >= 0) & ~inflate(occupied, inflation_radius_m / resolution)
        self.labels = label_regions(self.free)
        self._cos, self._sin = math.cos(origin[2]), math.sin(origin[2])

    def cell_of(self, x: float, y: float) -> tuple[int, int]:
        """Return the (col, row) containing map point (x, y); it may lie outside the grid."""
        dx, dy = x - self.origin[0], y - self.origin[1]
        lx = self._cos * dx + self._sin * dy
        ly = -self._sin * dx + self._cos * dy
        return math.floor(lx / self.resolution), math.floor(ly / self.resolution)

    def centre_of(self, col: int, row: int) -> tuple[float, float]:
        """Return the map point at the centre of cell (col, row)."""
        lx, ly = (col + 0.5) * self.resolution, (row + 0.5) * self.resolution
        return (
            self.origin[0] + self._cos * lx - self._sin * ly,
            self.origin[1] + self._sin * lx + self._cos * ly,
        )

    def region_at(self, x: float, y: float) -> int:
        """Return the region label of the cell at (x, y): 0 if not free or off the grid."""
        col, row = self.cell_of(x, y)
        if 0 <= col < self.width and 0 <= row < self.height:
            return int(self.labels[row, col])
        return 0

    def snap(
        self, goal: tuple[float, float], robot: tuple[float, float], max_snap_m: float
    ) -> Snap:
        """Return the goal, moved to the nearest free cell reachable from the robot if need be.

        Raises :class:`GroundingError` when the robot is not near free space or no reachable
        cell lies within ``max_snap_m`` of the goal.
        """
        region = self.region_at(*robot)
        if region == 0:
            near = self._nearest(robot, max_snap_m, None, robot)
            if near is None:
                raise GroundingError(
                    ErrorCode.GROUNDING_FAILED,
                    f"the robot at ({robot[0]:.2f}, {robot[1]:.2f}) is not in the map's free "
                    f"space (no free cell within {max_snap_m:g} m): cannot tell which goals "
                    "are reachable",
                )
            region = int(self.labels[near[1], near[0]])
        if self.region_at(*goal) == region:
            return Snap(goal[0], goal[1], 0.0)
        cell = self._nearest(goal, max_snap_m, region, robot)
        if cell is None:
            raise GroundingError(
                ErrorCode.GROUNDING_FAILED,
                f"the goal ({goal[0]:.2f}, {goal[1]:.2f}) is in occupied or unreachable space "
                f"and no free cell reachable from the robot lies within {max_snap_m:g} m of it",
            )
        x, y = self.centre_of(*cell)
        return Snap(x, y, math.hypot(x - goal[0], y - goal[1]))

    def _nearest(
        self,
        point: tuple[float, float],
        radius_m: float,
        region: int | None,
        towards: tuple[float, float],
    ) -> tuple[int, int] | None:
        """Return the best cell of ``region`` (None: any free cell) within ``radius_m`` of
        ``point``: the least distance to it plus any distance beyond it from ``towards``."""
        col, row = self.cell_of(*point)
        reach = math.ceil(radius_m / self.resolution) + 1
        c0, c1 = max(col - reach, 0), min(col + reach + 1, self.width)
        r0, r1 = max(row - reach, 0), min(row + reach + 1, self.height)
        if c0 >= c1 or r0 >= r1:
            return None
        window = self.labels[r0:r1, c0:c1]
        rows, cols = np.nonzero(window > 0 if region is None else window == region)
        if rows.size == 0:
            return None
        cols = cols + c0
        rows = rows + r0
        lx = (cols + 0.5) * self.resolution
        ly = (rows + 0.5) * self.resolution
        xs = self.origin[0] + self._cos * lx - self._sin * ly
        ys = self.origin[1] + self._sin * lx + self._cos * ly
        d_point = np.hypot(xs - point[0], ys - point[1])
        d_towards = np.hypot(xs - towards[0], ys - towards[1])
        inside = d_point <= radius_m
        if not inside.any():
            return None
        # Going past the point (away from ``towards``) costs that extra distance again.
        beyond = np.maximum(d_towards - math.hypot(point[0] - towards[0], point[1] - towards[1]), 0)
        # Costs rounded to a micrometre, so exact ties fall to the distance from ``towards``.
        cost = np.round(d_point + beyond, 6)
        candidates = np.flatnonzero(inside)
        best = int(candidates[first_cheapest(cost[candidates], d_towards[candidates])])
        return int(cols[best]), int(rows[best])


def first_cheapest(cost: np.ndarray, tie: np.ndarray) -> int:
    """Return the index of the least ``cost``, ties to the least ``tie``, then to the first.

    That is ``np.lexsort((tie, cost))[0]`` in one pass, without sorting every candidate (a
    snap's window holds thousands: 290 µs sorted, 5 µs this way).
    """
    cheapest = np.flatnonzero(cost == cost.min())
    return int(cheapest[np.argmin(tie[cheapest])])
