"""Global planning on the inflated grid, with Nav2's costs and error codes.

Costs follow ``nav2_costmap_2d``'s inflation layer: 254 lethal (an occupied cell), 253
inscribed (clearance within the robot radius: the robot would touch something), then
``252 · exp(−cost_scaling_factor · (clearance − robot_radius))`` out to ``inflation_radius``,
0 beyond. Other robots are disks added to the static clearance before each plan.

The search is A* over 8-connected cells with the octile heuristic and Smac Planner 2D's
traversal cost (``step length · (1 + cost_travel_multiplier · cost / 252)``), so paths keep
away from obstacles where there is room. Then the path is shortened by line-of-sight
shortcuts that never pass closer to an obstacle than the grid path did, and resampled every
cell. Failures raise :class:`PlanError` with ComputePathToPose's codes: the start or goal off
the grid (START_OUTSIDE_MAP / GOAL_OUTSIDE_MAP), the start inside an obstacle
(START_OCCUPIED), the goal inside an obstacle or within the robot radius of one
(GOAL_OCCUPIED, Smac 2D's check), no path (NO_VALID_PATH). A start merely within the robot
radius of an obstacle is allowed, as NavFn does by clearing the robot's cell: the search may
leave it through inscribed cells whose clearance only grows.

A plan may be given a cancel checker (Nav2's ``cancel_checker`` of ``createPlan``): the search
asks it every :data:`CANCEL_CHECK_EVERY` expansions and stops with :class:`PlanCanceled` once it
says the path is no longer wanted.
"""

from __future__ import annotations

import heapq
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from shared.ros.codes import Nav2Error
from sim_robot.core.mapping import OccupancyMap

LETHAL = 254
INSCRIBED = 253
MAX_INFLATED = 252
SQRT2 = math.sqrt(2.0)
CANCEL_CHECK_EVERY = 1024
"""Expansions between two calls of a plan's cancel checker (~3 ms of search)."""


@dataclass(frozen=True)
class Circle:
    """A disk-shaped obstacle (another robot)."""

    label: str
    x: float
    y: float
    radius: float


@dataclass(frozen=True)
class CostParams:
    """Inflation and traversal-cost parameters (Nav2 Jazzy defaults for a TurtleBot3)."""

    robot_radius: float = 0.22
    inflation_radius: float = 0.70
    cost_scaling_factor: float = 3.0
    cost_travel_multiplier: float = 2.0
    goal_tolerance: float = 0.0
    """NavFn's ``tolerance``: plan to the nearest free cell this close to an occupied goal."""


class PlanError(Exception):
    """Planning failed; ``code`` is a ComputePathToPose error code.

    ``by_robot``: only another robot is in the way (the static map alone would have done).
    """

    def __init__(self, code: Nav2Error, message: str, *, by_robot: bool = False) -> None:
        super().__init__(message)
        self.code = code
        self.message = message
        self.by_robot = by_robot


class PlanCanceled(Exception):
    """The plan's cancel checker said the path is no longer wanted (Nav2's PlannerCancelled)."""


@dataclass(frozen=True, eq=False)
class Path:
    """A planned path: points every ~cell from the start to the goal, with arc lengths."""

    points: np.ndarray
    """float (n, 2) map coordinates; the first is the start, the last the goal."""
    arc: np.ndarray
    """float (n,): path length from the start to each point."""
    expansions: int = 0
    """Cells the search expanded (a cost measure)."""

    @property
    def length(self) -> float:
        """Total length (m)."""
        return float(self.arc[-1])


def inflate(clearance: np.ndarray, resolution: float, params: CostParams) -> np.ndarray:
    """Return the uint8 Nav2 costs of a clearance grid."""
    cost = np.zeros(clearance.shape, dtype=np.uint8)
    band = clearance <= params.inflation_radius
    d = clearance[band]
    decay = MAX_INFLATED * np.exp(-params.cost_scaling_factor * (d - params.robot_radius))
    cost[band] = np.clip(decay, 0, MAX_INFLATED).astype(np.uint8)
    cost[clearance <= params.robot_radius] = INSCRIBED
    cost[clearance <= resolution / 2.0] = LETHAL
    return cost


def _point(x: float, y: float) -> str:
    return f"({x:.2f}, {y:.2f})"


class Planner:
    """Plans paths on one world's grid, with other robots as extra obstacles."""

    def __init__(self, grid: OccupancyMap, params: CostParams | None = None) -> None:
        self.grid = grid
        self.params = params or CostParams()
        if grid.reach < self.params.inflation_radius:
            raise ValueError(
                f"the map's clearance reaches {grid.reach} m, less than the inflation radius "
                f"{self.params.inflation_radius} m"
            )
        self._cost = inflate(grid.clearance, grid.resolution, self.params)
        # The search reads costs from a flat list with a one-cell lethal border (no bounds
        # checks in its inner loop); building it is the costly part on a big grid, so the
        # static one is kept and only the windows around other robots are patched per plan.
        self._width = grid.cols + 2
        padded = np.full((grid.rows + 2, self._width), LETHAL, dtype=np.uint8)
        padded[1:-1, 1:-1] = self._cost
        self._costs: list[int] = padded.ravel().tolist()

    # ------------------------------------------------------------ clearance and cost

    def _windows(self, obstacles: Sequence[Circle]) -> list[tuple[Circle, int, int, int, int]]:
        """Return each obstacle with the cell window (r0, r1, c0, c1) its inflation reaches."""
        g = self.grid
        reach = self.params.inflation_radius + g.resolution
        out = []
        for c in obstacles:
            c0 = max(0, math.floor((c.x - c.radius - reach - g.origin_x) / g.resolution))
            c1 = min(g.cols, math.ceil((c.x + c.radius + reach - g.origin_x) / g.resolution) + 1)
            r0 = max(0, math.floor((c.y - c.radius - reach - g.origin_y) / g.resolution))
            r1 = min(g.rows, math.ceil((c.y + c.radius + reach - g.origin_y) / g.resolution) + 1)
            if c0 < c1 and r0 < r1:
                out.append((c, r0, r1, c0, c1))
        return out

    def clearance(self, obstacles: Sequence[Circle] = ()) -> np.ndarray:
        """Return the static clearance with ``obstacles`` added (a fresh array)."""
        g = self.grid
        out = g.clearance.copy()
        for c, r0, r1, c0, c1 in self._windows(obstacles):
            xs = g.origin_x + (np.arange(c0, c1) + 0.5) * g.resolution
            ys = g.origin_y + (np.arange(r0, r1) + 0.5) * g.resolution
            d = np.maximum(np.hypot(xs[None, :] - c.x, ys[:, None] - c.y) - c.radius, 0.0)
            window = out[r0:r1, c0:c1]
            np.minimum(window, d.astype(np.float32), out=window)
        return out

    def costs(self, obstacles: Sequence[Circle] = ()) -> tuple[np.ndarray, np.ndarray, list[int]]:
        """Return clearance, Nav2 costs and the search's padded cost list with ``obstacles``."""
        if not obstacles:
            return self.grid.clearance, self._cost, self._costs
        clearance = self.clearance(obstacles)
        cost = self._cost.copy()
        flat = list(self._costs)
        for _, r0, r1, c0, c1 in self._windows(obstacles):
            window = inflate(clearance[r0:r1, c0:c1], self.grid.resolution, self.params)
            cost[r0:r1, c0:c1] = window
            for k, row in enumerate(window.tolist()):
                start = (r0 + k + 1) * self._width + c0 + 1
                flat[start : start + len(row)] = row
        return clearance, cost, flat

    def clearance_at(self, x: float, y: float, obstacles: Sequence[Circle] = ()) -> float:
        """Return the clearance of a point (0 off the grid: nothing may go there)."""
        cell = self.grid.cell(x, y)
        if cell is None:
            return 0.0
        value = float(self.grid.clearance[cell])
        for c in obstacles:
            value = min(value, max(math.hypot(x - c.x, y - c.y) - c.radius, 0.0))
        return value

    def blocker(self, x: float, y: float, obstacles: Sequence[Circle] = ()) -> str:
        """Name what is nearest to (x, y), e.g. "the mailbox" or "the robot bot2"."""
        best = self.grid.label_at(x, y)
        cell = self.grid.cell(x, y)
        nearest = float(self.grid.clearance[cell]) if cell is not None else math.inf
        for c in obstacles:
            d = max(math.hypot(x - c.x, y - c.y) - c.radius, 0.0)
            if d < nearest:
                best, nearest = c.label, d
        return f"the {best}" if best else "an obstacle"

    # ------------------------------------------------------------ planning

    def plan(
        self,
        start: tuple[float, float],
        goal: tuple[float, float],
        obstacles: Sequence[Circle] = (),
        *,
        canceled: Callable[[], bool] | None = None,
    ) -> Path:
        """Plan from ``start`` to ``goal``; raise :class:`PlanError` with Nav2's code if not.

        ``canceled`` is polled during the search; once it returns True the plan stops with
        :class:`PlanCanceled`.
        """
        g, p = self.grid, self.params
        where = f"failed to plan from {_point(*start)} to {_point(*goal)}"
        start_cell, goal_cell = g.cell(*start), g.cell(*goal)
        if start_cell is None:
            raise PlanError(
                Nav2Error.START_OUTSIDE_MAP,
                f"{where}: the start is outside the map ({g.describe_bounds()})",
            )
        if goal_cell is None:
            raise PlanError(
                Nav2Error.GOAL_OUTSIDE_MAP,
                f"{where}: the goal is outside the map ({g.describe_bounds()})",
            )
        clearance, cost, flat = self.costs(obstacles)
        if cost[start_cell] == LETHAL:
            raise PlanError(
                Nav2Error.START_OCCUPIED,
                f"{where}: the start is inside {self.blocker(*start, obstacles)}",
            )
        if cost[goal_cell] >= INSCRIBED:
            free = self._free_near(cost, goal_cell) if p.goal_tolerance > 0.0 else None
            if free is not None:
                # NavFn's way: the path ends at the nearest free cell within the tolerance.
                goal_cell, goal = free, g.centre(*free)
        if cost[goal_cell] >= INSCRIBED:
            what = self.blocker(*goal, obstacles)
            if cost[goal_cell] == LETHAL:
                why = f"the goal is inside {what}"
            else:
                why = (
                    f"the goal is {float(clearance[goal_cell]):.2f} m from {what}, within the "
                    f"robot radius {p.robot_radius:.2f} m"
                )
            by_robot = bool(self._cost[goal_cell] < INSCRIBED)
            raise PlanError(Nav2Error.GOAL_OCCUPIED, f"{where}: {why}", by_robot=by_robot)
        if start_cell == goal_cell:
            points = np.array([start, goal], dtype=float)
            return Path(points, _arc(points))
        cells, expansions = self._search(flat, clearance, start_cell, goal_cell, canceled)
        if cells is None:
            raise PlanError(
                Nav2Error.NO_VALID_PATH,
                f"{where}: no valid path found ({expansions} cells searched)",
            )
        points = self._smooth(cells, cost, start, goal)
        return Path(points, _arc(points), expansions)

    def _free_near(self, cost: np.ndarray, cell: tuple[int, int]) -> tuple[int, int] | None:
        """Return the free cell nearest to ``cell`` within the goal tolerance, if any."""
        reach = int(self.params.goal_tolerance / self.grid.resolution)
        row, col = cell
        r0, c0 = max(0, row - reach), max(0, col - reach)
        window = cost[r0 : row + reach + 1, c0 : col + reach + 1]
        rows, cols = np.nonzero(window < INSCRIBED)
        if rows.size == 0:
            return None
        d2 = (rows + r0 - row) ** 2 + (cols + c0 - col) ** 2
        best = int(np.argmin(d2))
        if d2[best] > reach * reach:
            return None
        return int(rows[best] + r0), int(cols[best] + c0)

    def path_blocked(
        self, path: Path, from_index: int, obstacles: Sequence[Circle], margin: float
    ) -> bool:
        """Whether any obstacle disk comes within ``margin`` of the path after ``from_index``."""
        rest = path.points[from_index:]
        for c in obstacles:
            d = np.hypot(rest[:, 0] - c.x, rest[:, 1] - c.y) - c.radius
            if bool((d < margin).any()):
                return True
        return False

    def _search(
        self,
        costs: list[int],
        clearance: np.ndarray,
        start: tuple[int, int],
        goal: tuple[int, int],
        canceled: Callable[[], bool] | None = None,
    ) -> tuple[list[tuple[int, int]] | None, int]:
        """A* on 8-connected cells; returns the cell path (or None) and the expansion count."""
        width = self._width
        cols = self.grid.cols
        flat_clearance = clearance.reshape(-1)

        def clear(i: int) -> float:
            r, c = divmod(i, width)
            return float(flat_clearance[(r - 1) * cols + c - 1])

        factor = self.params.cost_travel_multiplier / MAX_INFLATED
        weight = [1.0 + factor * c for c in range(256)]
        moves = [
            (1, 1.0),
            (-1, 1.0),
            (width, 1.0),
            (-width, 1.0),
            (width + 1, SQRT2),
            (width - 1, SQRT2),
            (-width + 1, SQRT2),
            (-width - 1, SQRT2),
        ]
        s = (start[0] + 1) * width + start[1] + 1
        t = (goal[0] + 1) * width + goal[1] + 1
        t_row, t_col = divmod(t, width)
        diag = SQRT2 - 2.0
        # Dicts, not grid-sized lists: most searches touch a small part of a big grid.
        g_cost: dict[int, float] = {s: 0.0}
        parent: dict[int, int] = {s: s}
        closed = bytearray(len(costs))
        inf = math.inf
        heap: list[tuple[float, int]] = [(0.0, s)]
        push, pop = heapq.heappush, heapq.heappop
        expansions = 0
        while heap:
            _, i = pop(heap)
            if closed[i]:
                continue
            if i == t:
                return self._cells(parent, t, width), expansions
            closed[i] = 1
            expansions += 1
            if canceled is not None and expansions % CANCEL_CHECK_EVERY == 0 and canceled():
                raise PlanCanceled(f"canceled after {expansions} cells searched")
            gi = g_cost[i]
            escaping = costs[i] >= INSCRIBED
            for offset, length in moves:
                n = i + offset
                cn = costs[n]
                if cn >= INSCRIBED:
                    # Only on the way out of the inscribed zone the start may lie in.
                    if cn == LETHAL or not escaping or clear(n) <= clear(i):
                        continue
                if closed[n]:
                    continue
                ng = gi + length * weight[cn]
                if ng < g_cost.get(n, inf):
                    g_cost[n] = ng
                    parent[n] = i
                    r, c = divmod(n, width)
                    dr = r - t_row if r > t_row else t_row - r
                    dc = c - t_col if c > t_col else t_col - c
                    push(heap, (ng + dr + dc + diag * (dr if dr < dc else dc), n))
        return None, expansions

    @staticmethod
    def _cells(parent: dict[int, int], t: int, width: int) -> list[tuple[int, int]]:
        out: list[tuple[int, int]] = []
        i = t
        while True:
            r, c = divmod(i, width)
            out.append((r - 1, c - 1))
            if parent[i] == i:
                break
            i = parent[i]
        out.reverse()
        return out

    def _smooth(
        self,
        cells: list[tuple[int, int]],
        cost: np.ndarray,
        start: tuple[float, float],
        goal: tuple[float, float],
    ) -> np.ndarray:
        """Shortcut the cell path by lines no costlier than the stretch they replace.

        From each kept point the farthest reachable one is found by doubling the stride, then
        halving it back (a shortcut that fails is never taken: each kept line was checked).
        """
        g = self.grid
        points = np.array([g.centre(r, c) for r, c in cells], dtype=float)
        points[0], points[-1] = start, goal
        path_cost = [int(cost[r, c]) for r, c in cells]
        last = len(cells) - 1

        def ok(a: int, b: int) -> bool:
            return self._line_ok(points[a], points[b], cost, max(path_cost[a : b + 1]))

        kept = [0]
        anchor = 0
        while anchor < last:
            good, stride = anchor + 1, 1
            while good + stride <= last and ok(anchor, good + stride):
                good += stride
                stride *= 2
            while stride > 1:
                stride //= 2
                if good + stride <= last and ok(anchor, good + stride):
                    good += stride
            kept.append(good)
            anchor = good
        return _resample(points[kept], g.resolution)

    def _line_ok(self, a: np.ndarray, b: np.ndarray, cost: np.ndarray, limit: int) -> bool:
        """Whether no cell on the segment a-b costs more than ``limit``."""
        g = self.grid
        n = int(math.hypot(b[0] - a[0], b[1] - a[1]) / (g.resolution / 2.0)) + 2
        t = np.arange(n) / (n - 1)
        cols = ((a[0] - g.origin_x + (b[0] - a[0]) * t) / g.resolution).astype(np.intp)
        rows = ((a[1] - g.origin_y + (b[1] - a[1]) * t) / g.resolution).astype(np.intp)
        # Both ends are on the grid, so every sample between them is too.
        return int(cost[rows, cols].max()) <= limit


def _arc(points: np.ndarray) -> np.ndarray:
    steps = np.hypot(*np.diff(points, axis=0).T) if len(points) > 1 else np.zeros(0)
    return np.concatenate([[0.0], np.cumsum(steps)])


def _resample(vertices: np.ndarray, spacing: float) -> np.ndarray:
    """Return points along the polyline every ~``spacing``, keeping every vertex."""
    out = [vertices[:1]]
    for a, b in zip(vertices[:-1], vertices[1:], strict=True):
        n = max(1, math.ceil(float(np.hypot(*(b - a))) / spacing))
        t = np.arange(1, n + 1)[:, None] / n
        out.append(a + (b - a) * t)
    return np.concatenate(out)
