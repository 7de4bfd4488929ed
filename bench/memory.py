"""Memory: resident size of each process of the stack, at rest and under load.

The whole system runs on the simulator with its simulated VLM server (as ``make run`` does).
RSS is VmRSS from ``/proc/<pid>/status`` of each process plus its children, sampled every
100 ms; PSS (``smaps_rollup``) is shown beside it because RSS counts shared library pages once
per process, so the stack's RSS sum overstates what the machine actually spends.

Run: ``.venv/bin/python bench/memory.py [--requests 20]``.
"""

from __future__ import annotations

import argparse
import threading
import time
from collections.abc import Mapping

from _common import (
    STILL_ROBOTS,
    TEXT,
    WORLD,
    LangnavClient,
    Memory,
    header,
    run_main,
    running_stack,
    tree_memory,
    verdict,
)

from tooling import access

SERVICE_TARGET_MIB = 150.0
STACK_TARGET_MIB = 1024.0
SAMPLE_PERIOD_S = 0.1
NOT_DEPLOYED = {
    "router": "compose runs zenohd instead",
    "sim_robot": "simulator: stands in for the robot, Nav2 and the VLM server",
}


class Sampler:
    """Sample every process's memory on a thread; keep the peak of each and of the total."""

    def __init__(self, pids: Mapping[str, int]) -> None:
        self._pids = dict(pids)
        self.peak: dict[str, Memory] = {}
        self.peak_total = Memory(0.0, 0.0)
        self.samples = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="memory-sampler", daemon=True)

    def snapshot(self) -> dict[str, Memory]:
        """Return the memory of every process now."""
        return {name: tree_memory(pid) for name, pid in self._pids.items()}

    def _run(self) -> None:
        while not self._stop.wait(SAMPLE_PERIOD_S):
            now = self.snapshot()
            self.samples += 1
            for name, memory in now.items():
                old = self.peak.get(name, Memory(0.0, 0.0))
                self.peak[name] = Memory(max(old.rss, memory.rss), max(old.pss, memory.pss))
            total = _total(now)
            self.peak_total = Memory(
                max(self.peak_total.rss, total.rss), max(self.peak_total.pss, total.pss)
            )

    def __enter__(self) -> Sampler:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join(timeout=5)


def _total(memories: Mapping[str, Memory]) -> Memory:
    return Memory(
        rss=sum(m.rss for m in memories.values()), pss=sum(m.pss for m in memories.values())
    )


def main() -> None:
    """Start the system, measure at rest, under ``--requests`` requests, and at rest again."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--requests", type=int, default=20)
    parser.add_argument("--settle", type=float, default=3.0, help="idle seconds before 'rest'")
    args = parser.parse_args()
    header(
        "memory: resident size of each process, at rest and under load",
        f"whole stack on the simulator (world {WORLD}, 1 robot, simulated VLM server);",
        f"load: {args.requests} sequential requests ({TEXT!r}) over Zenoh, each canceled",
        "once navigating. RSS = VmRSS of the process + children, MiB; PSS beside it.",
        f"Targets: each service <= {SERVICE_TARGET_MIB:g} MiB RSS, the stack <= 1 GiB.",
    )
    with running_stack(env=STILL_ROBOTS) as stack:
        pids = {name: proc.pid for name, proc in stack.processes.items()}
        time.sleep(args.settle)  # what is measured here is the idle state itself
        rest = Sampler(pids).snapshot()
        with LangnavClient(stack.session_settings(access.TOOLS), stack.config.robots) as client:
            with Sampler(pids) as load:
                timings = [client.run_request("bot1") for _ in range(args.requests)]
        time.sleep(args.settle)
        after = Sampler(pids).snapshot()
    errors = [t for t in timings if t.error is not None]
    print(
        f"   load: {len(timings)} requests, {len(errors)} errors, {load.samples} samples"
        + (f"; first error: {errors[0].error}" if errors else "")
    )
    print(
        f"{'process':<12} {'rest RSS':>9} {'load peak':>10} {'after':>9} {'peak PSS':>9}"
        f"  target {SERVICE_TARGET_MIB:g} MiB"
    )
    for name in pids:
        peak = load.peak.get(name, rest[name])
        worst = max(rest[name].rss, peak.rss, after[name].rss)
        note = f"  ({NOT_DEPLOYED[name]})" if name in NOT_DEPLOYED else ""
        print(
            f"{name:<12} {rest[name].rss:9.1f} {peak.rss:10.1f} {after[name].rss:9.1f} "
            f"{peak.pss:9.1f}  {verdict(worst <= SERVICE_TARGET_MIB)}{note}"
        )
    totals = (_total(rest), load.peak_total, _total(after))
    ok = max(t.rss for t in totals) <= STACK_TARGET_MIB
    print(
        f"{'stack':<12} {totals[0].rss:9.1f} {totals[1].rss:10.1f} {totals[2].rss:9.1f} "
        f"{totals[1].pss:9.1f}  stack <= 1 GiB (RSS sum): {verdict(ok)}"
    )


if __name__ == "__main__":
    run_main(main)
