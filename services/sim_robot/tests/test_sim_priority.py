"""The simulation's own threads run below the process's priority when asked to."""

from __future__ import annotations

import os
import threading
import time

from shared.memory_bus import InMemoryBus
from shared.settings import RobotConfig
from sim_robot.adapters.priority import MAX_NICE, lower_this_thread
from sim_robot.adapters.simulator import Simulator
from sim_robot.config import SimSettings
from sim_robot.core.world import load_world


def _nice_of(tid: int | None) -> int:
    assert tid is not None
    return os.getpriority(os.PRIO_PROCESS, tid)


def _in_a_thread(increment: int) -> tuple[int, int]:
    seen: list[int] = []

    def run() -> None:
        tid = threading.get_native_id()
        seen.append(_nice_of(tid))
        lower_this_thread(increment)
        seen.append(_nice_of(tid))

    thread = threading.Thread(target=run)
    thread.start()
    thread.join(5.0)
    return seen[0], seen[1]


def test_lower_this_thread_raises_only_the_callers_nice() -> None:
    own = _nice_of(threading.get_native_id())
    before, after = _in_a_thread(3)
    assert after == min(MAX_NICE, before + 3)
    assert _in_a_thread(0) == (before, before)
    assert _in_a_thread(40)[1] == MAX_NICE
    assert _nice_of(threading.get_native_id()) == own  # the other threads kept theirs


def test_the_robots_motion_camera_and_planner_threads_run_lower() -> None:
    settings = SimSettings(vlm_enabled=False, background_nice=5, robots=[RobotConfig(name="bot1")])
    sim = Simulator(InMemoryBus(), load_world(settings.world), settings)
    own = _nice_of(threading.get_native_id())
    sim.start()
    try:
        names = {f"sim-bot1-{part}" for part in ("motion", "camera", "planner")}
        deadline = time.monotonic() + 5.0
        while True:  # each thread lowers itself as it starts
            threads = [t for t in threading.enumerate() if t.name in names]
            nices = {t.name: _nice_of(t.native_id) for t in threads}
            if len(nices) == 3 and set(nices.values()) == {min(MAX_NICE, own + 5)}:
                break
            assert time.monotonic() < deadline, nices
            time.sleep(0.05)
    finally:
        sim.close()
    assert _nice_of(threading.get_native_id()) == own
