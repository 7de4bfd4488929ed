"""Start poses for several robots in one world: a row across the world's start heading."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from sim_robot.core.mapping import Footprint, MapParams, footprints
from sim_robot.core.world import Pose, World

SPACING_M = 0.6
"""Between neighbours' centres: more than two robot radii (0.22 m each) and a margin."""
CLEARANCE_M = 0.3
"""Least distance from a start's centre to any wall or object (the robot's radius and more)."""
MAX_ROWS = 20
"""Rows tried behind the world's start before giving up (a crowded or walled-in start)."""


def spread_starts(world: World, robots: Sequence[str]) -> dict[str, Pose]:
    """Place ``robots`` beside the world's start pose, each on free floor, all facing its way.

    The first robot gets the world's start; the others go left and right of it in turn across
    its heading, then in rows behind it, skipping places too close to a wall or an object or
    behind one (the straight line from the world's start must be free: the same room).
    Raises ``ValueError`` when the free places run out.
    """
    start = world.robot.start
    shapes = footprints(world, MapParams().max_obstacle_height)
    forward = (math.cos(start.yaw), math.sin(start.yaw))
    left = (-forward[1], forward[0])
    places: list[Pose] = []
    for row in range(MAX_ROWS):
        for slot in range(2 * len(robots) + 1):
            side = (slot + 1) // 2 * (1 if slot % 2 else -1)  # 0, +1, -1, +2, -2, ...
            x = start.x + side * SPACING_M * left[0] - row * SPACING_M * forward[0]
            y = start.y + side * SPACING_M * left[1] - row * SPACING_M * forward[1]
            if _clear(shapes, x, y) and _reachable(shapes, (start.x, start.y), (x, y)):
                places.append(Pose(x=x, y=y, yaw=start.yaw))
                if len(places) == len(robots):
                    return dict(zip(robots, places, strict=True))
    raise ValueError(
        f"world {world.name}: no free start for {len(robots)} robots near "
        f"({start.x:.2f}, {start.y:.2f}); give them start poses (LANGNAV_SIM_START_POSES)"
    )


def _distance(shapes: Sequence[Footprint], xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
    """Return each point's distance to the nearest outline (inf without any)."""
    nearest = np.full(xs.shape, np.inf)
    for shape in shapes:
        nearest = np.minimum(nearest, shape.distance(xs, ys))
    return nearest


def _clear(shapes: Sequence[Footprint], x: float, y: float) -> bool:
    return bool(_distance(shapes, np.array([x]), np.array([y]))[0] >= CLEARANCE_M)


def _reachable(shapes: Sequence[Footprint], a: tuple[float, float], b: tuple[float, float]) -> bool:
    steps = max(2, math.ceil(math.dist(a, b) / 0.05) + 1)
    t = np.linspace(0.0, 1.0, steps)
    xs, ys = a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1])
    return bool(np.all(_distance(shapes, xs, ys) > 0.0))
