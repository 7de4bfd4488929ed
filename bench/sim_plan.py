"""Measure the simulator's map building and global planning on every shipped world (or those named).

Per world: the grid size and the time to rasterise it, then A* + smoothing from the world's
start pose to points spread over the free space (every reachable cell of a coarse lattice,
farthest first), and one search that fails (a free cell no path reaches, when the world has
one): the worst case, which explores everything reachable.

Run: ``.venv/bin/python bench/sim_plan.py [world ...] [--goals N]``.
"""

from __future__ import annotations

import argparse
import math
import statistics
import time

import numpy as np

from shared.ros.codes import Nav2Error
from sim_robot.core.goals import NavParams
from sim_robot.core.mapping import MapParams, build_map
from sim_robot.core.planner import INSCRIBED, PlanError, Planner, inflate
from sim_robot.core.world import available_worlds, load_world


def bench_world(name: str, goals: int) -> None:
    """Print map and planning timings for one world."""
    world = load_world(name)
    nav = NavParams()
    start = (world.robot.start.x, world.robot.start.y)
    began = time.perf_counter()
    grid = build_map(world, MapParams(), reach=nav.inflation_radius + 0.05, include=[start])
    build_ms = (time.perf_counter() - began) * 1000.0
    planner = Planner(grid, nav.cost_params())
    cost = inflate(grid.clearance, grid.resolution, planner.params)
    free = np.argwhere(cost < INSCRIBED)
    step = max(1, len(free) // (goals * 20))
    candidates = [grid.centre(int(r), int(c)) for r, c in free[::step]]
    candidates.sort(key=lambda p: -math.hypot(p[0] - start[0], p[1] - start[1]))
    times, expansions, lengths = [], [], []
    failed: tuple[float, int] | None = None
    for goal in candidates:
        began = time.perf_counter()
        try:
            path = planner.plan(start, goal)
        except PlanError as exc:
            if exc.code == Nav2Error.NO_VALID_PATH and failed is None:
                failed = (
                    (time.perf_counter() - began) * 1000.0,
                    int(exc.message.split("(")[-1].split()[0]),
                )
            continue
        times.append((time.perf_counter() - began) * 1000.0)
        expansions.append(path.expansions)
        lengths.append(path.length)
        if len(times) >= goals:
            break
    print(  # noqa: T201 - a benchmark prints its figures
        f"{name}: grid {grid.cols} x {grid.rows} = {grid.cols * grid.rows} cells at "
        f"{grid.resolution} m, built in {build_ms:.1f} ms"
    )
    if times:
        print(  # noqa: T201
            f"  {len(times)} plans from the start, {min(lengths):.1f}-{max(lengths):.1f} m: "
            f"median {statistics.median(times):.1f} ms, max {max(times):.1f} ms, "
            f"median {int(statistics.median(expansions))} cells expanded"
        )
    if failed is not None:
        print(  # noqa: T201
            f"  unreachable goal (NO_VALID_PATH): {failed[0]:.1f} ms, {failed[1]} cells searched"
        )


def main() -> None:
    """Benchmark the named worlds, or all shipped ones."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("worlds", nargs="*", help="world names (default: every shipped world)")
    parser.add_argument("--goals", type=int, default=20, help="plans per world")
    args = parser.parse_args()
    for name in args.worlds or available_worlds():
        bench_world(name, args.goals)


if __name__ == "__main__":
    main()
