"""Pipeline overhead: request accepted -> goal sent, with a zero-latency VLM server.

The whole system runs as processes (``tooling.stack.Stack``) on the simulator; the vlm service
talks to an instant OpenAI-compatible server (``_common.InstantVlmServer``, a process of its
own) that replays the simulated VLM server's answer for the scene, so what is left is
langnav's own cost: capture, the vlm proxy (JPEG encoding, HTTP, parsing), grounding, the
navigator and every Zenoh hop. The simulator stands in for the robot's own computer: its
robot's own work runs at a lower CPU priority (``_common.ROBOT_SIDE_NICE``).
Requests go over Zenoh, one at a time; each is canceled once it is navigating.

Run: ``.venv/bin/python bench/pipeline_overhead.py [--requests 100] [--warmup 5]``.
"""

from __future__ import annotations

import argparse
import time

from _common import (
    STILL_ROBOTS,
    TEXT,
    WORLD,
    LangnavClient,
    free_port,
    header,
    instant_vlm,
    print_cpu_per_request,
    print_drift,
    print_overhead,
    run_main,
    running_stack,
    stack_cpu,
)

from tooling import access

TARGET_P95_MS = 50.0


def main() -> None:
    """Start the system, time ``--requests`` requests and print the percentiles."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--requests", type=int, default=100)
    parser.add_argument("--warmup", type=int, default=5)
    args = parser.parse_args()
    header(
        "pipeline overhead: request accepted -> goal sent (zero-latency VLM server)",
        f"{args.requests} sequential requests ({TEXT!r}) over Zenoh, world {WORLD}, 1 robot;",
        "each canceled once navigating. Stamps: the coordinator's RequestEvents; the goal's",
        "arrival at the robot from its action status. Target: p95 <= 50 ms.",
    )
    sim_vlm_port = free_port()
    with instant_vlm(sim_vlm_port) as vlm:
        env = {"LANGNAV_VLM_BASE_URL": vlm.base_url, **STILL_ROBOTS}
        with running_stack(env=env, vlm_server_port=sim_vlm_port) as stack:
            with LangnavClient(stack.session_settings(access.TOOLS), stack.config.robots) as client:
                warmup = [client.run_request("bot1") for _ in range(args.warmup)]
                failed = [t for t in warmup if t.error is not None]
                if failed:
                    raise SystemExit(f"warm-up request failed: {failed[0].error}")
                print(f"   VLM answer (recorded once from the simulated server): {vlm.describe()}")
                before = {"bot1": client.pose("bot1")}
                start_cpu, started = stack_cpu(stack), time.monotonic()
                timings = [client.run_request("bot1") for _ in range(args.requests)]
                busy_cpu, elapsed = stack_cpu(stack), time.monotonic() - started
                after = {"bot1": client.pose("bot1")}
                time.sleep(elapsed)  # the same time at rest, to take the idle load out
                rest_cpu = stack_cpu(stack)
                client.match_goals(timings)
    print_drift(before, after)
    print_overhead(timings, target_ms=TARGET_P95_MS)
    print_cpu_per_request(
        {name: busy_cpu[name] - start_cpu[name] for name in busy_cpu},
        {name: rest_cpu[name] - busy_cpu[name] for name in busy_cpu},
        len(timings),
    )


if __name__ == "__main__":
    run_main(main)
