"""Scale: 1, 5 and 10 robots with concurrent requests, overhead percentiles and errors.

For each robot count a fresh stack runs on the simulator with that many robots (one simulator
process renders every robot's camera) and the zero-latency VLM server of
``pipeline_overhead.py`` (a process of its own); the simulated robots' own work runs at a
lower CPU priority than langnav's services (``_common.ROBOT_SIDE_NICE``). The robots stand on
an arc around the mailbox, each facing it, so all of them see it at the same place in their
image and the one recorded answer fits every robot.
Each robot count runs with raw colour (``sensor_msgs/Image``) and with the robots' compressed
colour (``RobotConfig.color_compressed``: JPEG from ``…/compressed``, which vlm forwards as is).
Each round sends one request to every robot at once over Zenoh and waits until all have ended;
then the next round starts. The requests are canceled once all of the round's are navigating: a
cancel is the benchmark's own work (a real goal runs for seconds), and canceling the first ones
while the last are still on their way would add its cost to theirs.

Run: ``.venv/bin/python bench/scale.py [--robots 1 5 10] [--rounds 50] [--color raw compressed]``.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from functools import partial

from _common import (
    MAILBOX,
    STILL_ROBOTS,
    TEXT,
    WORLD,
    InstantVlm,
    LangnavClient,
    RequestTiming,
    cpu_seconds,
    free_port,
    header,
    instant_vlm,
    machine_cpu,
    print_drift,
    print_overhead,
    run_main,
    running_stack,
)

from tooling import access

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


def run_config(count: int, rounds: int, *, compressed: bool) -> None:
    """Run ``rounds`` rounds of concurrent requests on a stack of ``count`` robots."""
    robots = [f"bot{i + 1}" for i in range(count)]
    rate = frame_rate_for(count)
    sim_vlm_port = free_port()
    with instant_vlm(sim_vlm_port) as vlm:
        run_robots(robots, rounds, rate, vlm, sim_vlm_port, compressed=compressed)


class BurstCpu:
    """CPU used inside each round's burst: from the first submit until all are navigating.

    Per process (the stack's, the VLM double's and this client's) and for the whole machine,
    which shows whether the burst is bound by the CPUs and whose work fills them.
    """

    def __init__(self, pids: dict[str, int]) -> None:
        self._pids = pids
        self._start: tuple[float, tuple[float, float], dict[str, float]] | None = None
        self.rounds = 0
        self.wall = 0.0
        self.busy = 0.0
        self.total = 0.0
        self.used = dict.fromkeys(pids, 0.0)

    def _snapshot(self) -> tuple[float, tuple[float, float], dict[str, float]]:
        cpu = {name: cpu_seconds(pid) for name, pid in self._pids.items()}
        return time.monotonic(), machine_cpu(), cpu

    def start(self) -> None:
        """Mark the start of a round's burst."""
        self._start = self._snapshot()

    def all_navigating(self) -> None:
        """Mark its end (the round barrier's action: every request is navigating)."""
        if self._start is None:
            return
        (t0, (busy0, total0), cpu0), (t1, (busy1, total1), cpu1) = self._start, self._snapshot()
        self._start = None
        self.rounds += 1
        self.wall += t1 - t0
        self.busy += busy1 - busy0
        self.total += total1 - total0
        for name in self.used:
            self.used[name] += cpu1[name] - cpu0[name]

    def print(self, indent: str) -> None:
        """Print the means per round."""
        if not self.rounds or self.total <= 0:
            print(f"{indent}CPU inside the burst: no complete round")
            return
        cpus = self.total / self.wall
        print(
            f"{indent}inside the burst (first submit -> all navigating): "
            f"{1000 * self.wall / self.rounds:.1f} ms per round, the {cpus:.0f} CPUs "
            f"{100 * self.busy / self.total:.0f}% busy; CPU per round (ms):"
        )
        used = sorted(self.used.items(), key=lambda item: -item[1])
        print(indent + "  " + ", ".join(f"{name} {1000 * v / self.rounds:.1f}" for name, v in used))


def run_robots(
    robots: list[str],
    rounds: int,
    rate: float,
    vlm: InstantVlm,
    sim_vlm_port: int,
    *,
    compressed: bool,
) -> None:
    """Time ``rounds`` rounds of one request per robot, on a stack with these robots."""
    count = len(robots)
    env = {
        "LANGNAV_VLM_BASE_URL": vlm.base_url,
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
    colour = "compressed (JPEG on .../compressed)" if compressed else "raw"
    print(f"-- {count} robot(s), {colour} colour: camera {rate:g} Hz{lowered}")
    started = time.monotonic()
    with running_stack(
        robots=robots, env=env, vlm_server_port=sim_vlm_port, color_compressed=compressed
    ) as stack:
        print(f"   stack up in {time.monotonic() - started:.1f} s")
        # The client closes first: on Ctrl-C that wakes the workers the pool then waits for.
        with (
            ThreadPoolExecutor(max_workers=count, thread_name_prefix="robot") as pool,
            LangnavClient(stack.session_settings(access.TOOLS), robots) as client,
        ):
            warmup = list(pool.map(client.run_request, robots))
            failed = [t for t in warmup if t.error is not None]
            if failed:
                print(f"   warm-up: {len(failed)} of {count} failed, e.g. {failed[0].error}")
            before = {robot: client.pose(robot) for robot in robots}
            timings: list[RequestTiming] = []
            pids = {name: proc.pid for name, proc in stack.processes.items()}
            burst = BurstCpu({**pids, "vlm double": vlm.pid, "bench client": os.getpid()})
            started = time.monotonic()
            for _ in range(rounds):
                barrier = threading.Barrier(count, action=burst.all_navigating)
                burst.start()
                timings.extend(pool.map(partial(client.run_request, round_barrier=barrier), robots))
            elapsed = time.monotonic() - started
            after = {robot: client.pose(robot) for robot in robots}
            client.match_goals(timings)
    print(f"   {rounds} rounds, {len(timings)} requests in {elapsed:.1f} s")
    print_drift(before, after)
    print_overhead(timings, target_ms=TARGET_P95_MS, indent="   ")
    burst.print(indent="   ")


def main() -> None:
    """Run every robot count in turn and print its figures."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--robots", type=int, nargs="+", default=[1, 5, 10])
    parser.add_argument("--rounds", type=int, default=50)
    parser.add_argument(
        "--color",
        choices=["raw", "compressed"],
        nargs="+",
        default=["raw", "compressed"],
        help="colour transport(s) to run each robot count with",
    )
    args = parser.parse_args()
    header(
        "scale: concurrent requests to 1, 5 and 10 robots (zero-latency VLM server)",
        f"per robot count: a fresh stack (world {WORLD}), {args.rounds} rounds of one request",
        f"per robot at once ({TEXT!r}), canceled once all of the round's are navigating.",
        "Overhead = accepted -> navigating / -> goal at the robot, as in pipeline_overhead.py.",
        f"Target: 10 robots with overhead p95 <= {TARGET_P95_MS:g} ms.",
    )
    for count in args.robots:
        for color in args.color:
            run_config(count, args.rounds, compressed=color == "compressed")


if __name__ == "__main__":
    run_main(main)
