"""Scale: 1, 5 and 10 robots with concurrent requests, overhead percentiles and errors.

For each robot count a fresh stack runs on the simulator with that many robots (one simulator
process renders every robot's camera) and the zero-latency VLM server of
``pipeline_overhead.py`` (a process of its own); the simulator runs at a lower CPU priority
than langnav's services (``_common.robot_side_priority``). The robots stand on an arc around
the mailbox, each facing it, so all of them see it at the same place in their image and the
one recorded answer fits every robot.
Each round sends one request to every robot at once over Zenoh and waits until all have ended
(each is canceled once navigating); then the next round starts.

Run: ``.venv/bin/python bench/scale.py [--robots 1 5 10] [--rounds 20]``.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from concurrent.futures import ThreadPoolExecutor

from _common import (
    MAILBOX,
    STILL_ROBOTS,
    TEXT,
    WORLD,
    LangnavClient,
    RequestTiming,
    free_port,
    header,
    instant_vlm,
    print_drift,
    print_overhead,
    robot_side_priority,
    run_main,
    running_stack,
)

TARGET_P95_MS = 50.0
DEFAULT_FRAME_RATE_HZ = 5.0
RENDER_BUDGET_FRAMES_PER_S = 10.0
"""About half a core of rendering: a 640x480 frame costs ~46 ms on this machine's cores, so
2 cores cannot render 10 robots at 5 Hz beside the rest of the stack."""
ARC_RADIUS_M = 3.0
ARC_SPACING_M = 0.6
"""Robots this far apart along the arc: more than the simulator's two robot radii."""


def start_poses(robots: list[str]) -> dict[str, dict[str, float]]:
    """Place the robots on an arc west of the mailbox, alternating sides, each facing it."""
    step = ARC_SPACING_M / ARC_RADIUS_M
    poses = {}
    for i, robot in enumerate(robots):
        side = (i + 1) // 2 * (1 if i % 2 else -1)  # 0, +1, -1, +2, -2, ...
        phi = math.pi + side * step
        poses[robot] = {
            "x": MAILBOX[0] + ARC_RADIUS_M * math.cos(phi),
            "y": MAILBOX[1] + ARC_RADIUS_M * math.sin(phi),
            "yaw": math.remainder(phi + math.pi, math.tau),
        }
    return poses


def frame_rate_for(robots: int) -> float:
    """Return the simulator frame rate for ``robots`` robots within the render budget."""
    return min(DEFAULT_FRAME_RATE_HZ, RENDER_BUDGET_FRAMES_PER_S / robots)


def run_config(count: int, rounds: int) -> None:
    """Run ``rounds`` rounds of concurrent requests on a stack of ``count`` robots."""
    robots = [f"bot{i + 1}" for i in range(count)]
    rate = frame_rate_for(count)
    sim_vlm_port = free_port()
    with instant_vlm(sim_vlm_port) as vlm:
        run_robots(robots, rounds, rate, vlm.base_url, sim_vlm_port)


def run_robots(
    robots: list[str], rounds: int, rate: float, vlm_url: str, sim_vlm_port: int
) -> None:
    """Time ``rounds`` rounds of one request per robot, on a stack with these robots."""
    count = len(robots)
    env = {
        "LANGNAV_VLM_BASE_URL": vlm_url,
        "LANGNAV_SIM_FRAME_RATE": f"{rate:g}",
        "LANGNAV_SIM_START_POSES": json.dumps(start_poses(robots)),
        **STILL_ROBOTS,
    }
    lowered = (
        f"; frame rate lowered from {DEFAULT_FRAME_RATE_HZ:g} Hz (one simulator process "
        f"renders all {count} cameras)"
        if rate < DEFAULT_FRAME_RATE_HZ
        else ""
    )
    print(f"-- {count} robot(s): camera {rate:g} Hz{lowered}")
    started = time.monotonic()
    with running_stack(robots=robots, env=env, vlm_server_port=sim_vlm_port) as stack:
        robot_side_priority(stack)
        print(f"   stack up in {time.monotonic() - started:.1f} s")
        # The client closes first: on Ctrl-C that wakes the workers the pool then waits for.
        with (
            ThreadPoolExecutor(max_workers=count, thread_name_prefix="robot") as pool,
            LangnavClient(stack.config.router_endpoint, robots) as client,
        ):
            warmup = list(pool.map(client.run_request, robots))
            failed = [t for t in warmup if t.error is not None]
            if failed:
                print(f"   warm-up: {len(failed)} of {count} failed, e.g. {failed[0].error}")
            before = {robot: client.pose(robot) for robot in robots}
            timings: list[RequestTiming] = []
            started = time.monotonic()
            for _ in range(rounds):
                timings.extend(pool.map(client.run_request, robots))
            elapsed = time.monotonic() - started
            after = {robot: client.pose(robot) for robot in robots}
    print(f"   {rounds} rounds, {len(timings)} requests in {elapsed:.1f} s")
    print_drift(before, after)
    print_overhead(timings, target_ms=TARGET_P95_MS, indent="   ")


def main() -> None:
    """Run every robot count in turn and print its figures."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--robots", type=int, nargs="+", default=[1, 5, 10])
    parser.add_argument("--rounds", type=int, default=20)
    args = parser.parse_args()
    header(
        "scale: concurrent requests to 1, 5 and 10 robots (zero-latency VLM server)",
        f"per robot count: a fresh stack (world {WORLD}), {args.rounds} rounds of one request",
        f"per robot at once ({TEXT!r}), each canceled once navigating.",
        "Overhead = accepted -> navigating / -> goal at the robot, as in pipeline_overhead.py.",
        f"Target: 10 robots with overhead p95 <= {TARGET_P95_MS:g} ms.",
    )
    for count in args.robots:
        run_config(count, args.rounds)


if __name__ == "__main__":
    run_main(main)
