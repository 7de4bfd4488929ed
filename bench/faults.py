"""Faults and load: is every request told the truth about the robot, and does its end arrive?

One stack on the simulator (world exp2_person_mailbox; the robot drives ~7 m to the mailbox at
simulated speed 3, ~10 s). Each fault kind runs ``--rounds`` times on a fresh request, the robot
put back at its start pose first; the fault lands mid-drive (or while the VLM answers):

- ``navigator-kill-cancel``: kill -9 the navigator (kept down), then cancel the request;
- ``navigator-kill``: kill -9 the navigator, the stack restarts it, no cancel;
- ``unconfirmable-cancel``: kill -9 the navigator and pause the simulator, then cancel: nothing
  can confirm the stop (the truthful end is ``failed`` ``stop_unconfirmed``);
- ``coordinator-kill``: kill -9 the coordinator, the stack restarts it;
- ``coordinator-kill-cancel``: kill -9 the coordinator, start it again, then cancel;
- ``router-5s``: the router down for 5 s;
- ``vlm-kill``: kill -9 vlm (kept down) while ``locating``;
- ``vlm-kill-cancel``: kill -9 vlm while ``locating``, then cancel;
- ``sim-pause``: SIGSTOP the simulator for 8 s, then SIGCONT;
- ``estimate-only``: a ``navigate: false`` request while the robot drives;
- ``flood``: ``--flood`` submissions as fast as one client sends them (each preempts the last);
- ``fresh-stack``: ``--fresh`` stacks started back to back with every setting at its default,
  one request each as soon as it is up (and whether the simulator stopped with a thread or a
  VLM handler stuck).

The VLM server is the simulated one behind a proxy that speaks the same OpenAI-compatible
protocol and holds every answer back 3 s during the ``vlm-*`` kinds and 1 s during the flood
(a real VLM takes seconds), so a fault can land while a request is ``locating``.

Printed per kind and in total: requests, terminal events (on the bus, subscribed before each
submission), lost events (in the request's record but never published on the bus; a router
outage loses some by nature, the record keeps them), requests without exactly one terminal
event, wrong-truth endings (told ``canceled`` or ``failed`` — other than ``stop_unconfirmed``,
which says the robot may still move — while the robot moved, or ``succeeded`` while not at the
goal: must be 0), and the time from the fault to the terminal event (p50 / p95 / max; in a
flood, from each request's submission).

Run: ``.venv/bin/python bench/faults.py [--rounds 2] [--flood 200] [--kinds flood sim-pause]``.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import signal
import tempfile
import threading
import time
import uuid
from collections import defaultdict, deque
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from _common import WORLD, free_port, header, percentile, run_main

from shared import keys
from shared.bus import BusError, Sample, query_model
from shared.messages import (
    CancelReply,
    ErrorCode,
    Pose2D,
    RequestEvent,
    RequestRecord,
    RequestStage,
    RobotStatus,
    SimRobotState,
    SimSetPose,
    SubmitReply,
    SubmitRequest,
    decode,
    encode,
)
from shared.zenoh_bus import ZenohBus, open_session
from tooling import access
from tooling.fake_vlm import Call, FakeVlmServer, Reply, forward
from tooling.procs import wait_until
from tooling.stack import Stack
from tooling.wiring import RestartPolicy, StackConfig

ROBOT = "bot1"
START = Pose2D(x=-1.93, y=1.95, yaw=0.0)
TEXT = "I need to send a letter. Can you give me a way to send it?"
SPEED = 3.0
STALL_S = 3.0
"""The coordinator's stall bound in this stack (``stall_timeout_s``)."""
AT_GOAL_M = 0.4
STILL_M = 0.02
STILL_S = 1.5
MOVING_M = 0.3
END_TIMEOUT_S = 120.0
"""Longest wait for a request's terminal event after its fault; beyond, it counts as lost."""
VLM_HOLD_S = 3.0
FLOOD_HOLD_S = 1.0


# ---------------------------------------------------------------- a slow VLM server


class SlowVlm:
    """An OpenAI-compatible proxy to the simulated VLM server that holds answers ``delay`` s."""

    def __init__(self, upstream: str) -> None:
        self.upstream = upstream
        self.delay = 0.0
        self._server = FakeVlmServer(self.answer, record=False)

    @property
    def base_url(self) -> str:
        return self._server.base_url

    def answer(self, call: Call) -> Reply:
        """Pass ``call`` on upstream, a chat call after ``delay`` s (the VLM's time)."""
        if call.method == "POST":
            time.sleep(self.delay)
        return forward(self.upstream, call)

    def __enter__(self) -> SlowVlm:
        self._server.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._server.close()


# ---------------------------------------------------------------- what the bus says


class Watch:
    """Every event of the robot's requests (with its arrival time) and the robot's true pose."""

    def __init__(self, stack: Stack) -> None:
        self._session = open_session(stack.session_settings(access.TOOLS))
        self.bus = ZenohBus(self._session)
        self._cond = threading.Condition()
        self.events: dict[str, list[tuple[float, RequestEvent]]] = defaultdict(list)
        self.poses: deque[tuple[float, Pose2D]] = deque(maxlen=5000)
        self._handles = [
            self.bus.subscribe(keys.request_events(ROBOT), self._on_event),
            self.bus.subscribe(keys.sim_robot_state(ROBOT), self._on_state),
        ]

    def _on_event(self, sample: Sample) -> None:
        event = decode(RequestEvent, sample.payload)
        with self._cond:
            self.events[event.request_id].append((time.monotonic(), event))
            self._cond.notify_all()

    def _on_state(self, sample: Sample) -> None:
        state = decode(SimRobotState, sample.payload)
        with self._cond:
            self.poses.append((time.monotonic(), state.pose))
            self._cond.notify_all()

    def first(
        self, request_id: str, match: Callable[[RequestEvent], bool], timeout: float
    ) -> tuple[float, RequestEvent] | None:
        """Wait for the request's first event ``match`` accepts: (arrival, event), or None."""
        deadline = time.monotonic() + timeout
        with self._cond:
            while True:
                found = next(((t, e) for t, e in self.events[request_id] if match(e)), None)
                left = deadline - time.monotonic()
                if found is not None or left <= 0:
                    return found
                self._cond.wait(min(left, 0.2))

    def moved(self, distance: float, timeout: float) -> bool:
        """Wait until the robot is ``distance`` m from START."""
        deadline = time.monotonic() + timeout
        with self._cond:
            while not (self.poses and _dist(self.poses[-1][1], START) >= distance):
                left = deadline - time.monotonic()
                if left <= 0:
                    return False
                self._cond.wait(min(left, 0.2))
            return True

    def pose(self) -> Pose2D | None:
        with self._cond:
            if self.poses and time.monotonic() - self.poses[-1][0] < 1.0:
                return self.poses[-1][1]
            return None

    def movement(self, seconds: float = STILL_S) -> float | None:
        """How far the robot got in the next ``seconds`` (None: the simulator was silent)."""
        start = time.monotonic()
        time.sleep(seconds)
        with self._cond:
            window = [p for t, p in self.poses if t >= start]
        if len(window) < 5:
            return None
        return max(_dist(p, window[0]) for p in window)

    def close(self) -> None:
        for handle in self._handles:
            handle.close()
        self.bus.close()
        self._session.close()  # type: ignore[no-untyped-call]  # zenoh's stub lacks the type


def _dist(a: Any, b: Any) -> float:
    return math.hypot(a.x - b.x, a.y - b.y)


# ---------------------------------------------------------------- one request's outcome


@dataclass
class Outcome:
    """What happened to one request under one fault."""

    kind: str
    request_id: str
    terminals: int = 0
    """Terminal events seen on the bus."""
    record_terminals: int | None = None
    """Terminal events in its record (None: no record answered)."""
    lost: int = 0
    """Events in its record never seen on the bus."""
    to_end_s: float | None = None
    """From the fault to the terminal event's arrival."""
    end: str = "no terminal event"
    wrong: str | None = None
    """Why the ending does not match the robot (None: it does)."""


def judge(watch: Watch, end: RequestEvent, navigated: bool) -> str | None:
    """Return why ``end`` does not match the robot's real pose, or None."""
    if end.error is not None and end.error.code is ErrorCode.STOP_UNCONFIRMED:
        return None  # it says the robot may still be moving
    if end.stage is RequestStage.SUCCEEDED and not navigated:
        return None  # an estimate only: it never moved the robot, which may drive for another
    moved = watch.movement()
    if moved is None:
        return "the simulator said nothing for 1.5 s after the end"
    if moved >= STILL_M:
        return f"told {end.stage} but the robot moved {moved:.2f} m"
    if end.stage is RequestStage.SUCCEEDED and navigated:
        goal = next((e.goal.goal.position for _, e in watch.events[end.request_id] if e.goal), None)
        pose = watch.pose()
        if goal is None or pose is None or _dist(pose, goal) >= AT_GOAL_M:
            return f"told succeeded but the robot is at {pose}, the goal at {goal}"
    return None


def settle(
    watch: Watch, request_id: str, outcome: Outcome, fault_at: float, *, truth: bool = True
) -> None:
    """Wait for the request's end, check it against the robot (``truth``) and its record."""
    found = watch.first(request_id, lambda e: e.stage.terminal, END_TIMEOUT_S)
    if found is not None:
        arrival, end = found
        outcome.to_end_s = arrival - fault_at
        outcome.end = end.stage.value + (f" ({end.error.code})" if end.error else "")
        navigated = any(e.stage is RequestStage.NAVIGATING for _, e in watch.events[request_id])
        if truth:
            outcome.wrong = judge(watch, end, navigated)
    outcome.terminals = sum(e.stage.terminal for _, e in watch.events[request_id])
    record = _record(watch, request_id)
    if record is not None:
        outcome.record_terminals = sum(e.stage.terminal for e in record.events)
        seen = {e.seq for _, e in watch.events[request_id]}
        outcome.lost = sum(e.seq not in seen for e in record.events)


def _record(watch: Watch, request_id: str, timeout: float = 30.0) -> RequestRecord | None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        try:
            record = query_model(
                watch.bus,
                keys.request(ROBOT, request_id),
                RequestRecord,
                timeout=2.0,
                service="coordinator",
            )
            if record.stage.terminal:
                return record
        except BusError:
            pass  # a coordinator on its way back
        time.sleep(0.5)
    return None


# ---------------------------------------------------------------- the faults


@dataclass
class Bench:
    stack: Stack
    watch: Watch
    vlm: SlowVlm
    outcomes: list[Outcome] = field(default_factory=list)

    def reset(self) -> None:
        """Every process up, nothing running, the robot standing at START."""
        self.vlm.delay = 0.0
        for name in list(self.stack.processes):
            self.stack.restart(name)
        bus = self.watch.bus
        for service in ("vlm", "grounding", "navigator", "coordinator", "gateway"):
            wait_until(
                lambda s=service: bool(bus.alive(keys.alive(s), timeout=1.0)),  # type: ignore[misc]
                timeout=60,
                what=f"the {service} service",
            )
        status = self._status(timeout=30)
        if status.active_request is not None:
            self.cancel(status.active_request)
            self.watch.first(status.active_request, lambda e: e.stage.terminal, 30)
        query_model(
            bus,
            keys.sim_pose(ROBOT),
            Pose2D,
            encode(SimSetPose(pose=START)),
            timeout=10.0,
            service="sim_robot",
        )
        time.sleep(0.5)  # a frame of the new view
        wait_until(lambda: self._status(timeout=2).frames_ok, timeout=30, what="fresh frames")

    def _status(self, timeout: float) -> RobotStatus:
        deadline = time.monotonic() + timeout
        while True:
            try:
                return query_model(
                    self.watch.bus,
                    keys.robot_status(ROBOT),
                    RobotStatus,
                    timeout=2.0,
                    service="coordinator",
                )
            except BusError:
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.5)

    def submit(self, *, navigate: bool = True) -> str | None:
        """Submit over the bus; None if it was refused (an error code is the answer then)."""
        request_id = uuid.uuid4().hex
        reply = query_model(
            self.watch.bus,
            keys.requests(ROBOT),
            SubmitReply,
            encode(SubmitRequest(text=TEXT, request_id=request_id, navigate=navigate)),
            timeout=10.0,
            service="coordinator",
        )
        return request_id if reply.accepted else None

    def cancel(self, request_id: str) -> CancelReply | None:
        try:
            return query_model(
                self.watch.bus,
                keys.request_cancel(ROBOT, request_id),
                CancelReply,
                timeout=15.0,
                service="coordinator",
            )
        except BusError:
            return None

    def driving(self, request_id: str) -> bool:
        """Wait until the request is navigating and the robot on its way."""
        navigating = self.watch.first(
            request_id, lambda e: e.stage is RequestStage.NAVIGATING or e.stage.terminal, 60
        )
        return (
            navigating is not None
            and navigating[1].stage is RequestStage.NAVIGATING
            and self.watch.moved(MOVING_M, 20)
        )

    def locating(self, request_id: str) -> bool:
        found = self.watch.first(
            request_id, lambda e: e.stage is RequestStage.LOCATING or e.stage.terminal, 30
        )
        return found is not None and found[1].stage is RequestStage.LOCATING

    def one(self, kind: str, before: Callable[[str], bool], fault: Callable[[str], None]) -> None:
        """Run one request through one fault."""
        self.reset()
        request_id = self.submit()
        if request_id is None:
            self.outcomes.append(Outcome(kind, "-", end="refused at submission"))
            return
        outcome = Outcome(kind, request_id)
        if not before(request_id):
            outcome.end = "ended before its fault could land"
            settle(self.watch, request_id, outcome, time.monotonic())
            self.outcomes.append(outcome)
            return
        fault_at = time.monotonic()
        fault(request_id)
        settle(self.watch, request_id, outcome, fault_at)
        self.outcomes.append(outcome)


def kinds(bench: Bench, flood: int) -> dict[str, Callable[[], None]]:
    """Each fault kind as one round."""
    stack = bench.stack

    def kill_then(name: str, cancel: bool, restart: bool) -> Callable[[str], None]:
        def fault(request_id: str) -> None:
            stack.kill(name, restart=not cancel and restart)
            if cancel:
                if name == "coordinator":
                    stack.restart(name)
                    wait_until(
                        lambda: bench.cancel(request_id) is not None,
                        timeout=60,
                        what="the restarted coordinator answering the cancel",
                    )
                else:
                    bench.cancel(request_id)

        return fault

    def router_down(request_id: str) -> None:
        stack.kill("router", restart=False)
        time.sleep(5.0)
        stack.restart("router")

    def unconfirmable_cancel(request_id: str) -> None:
        stack.kill("navigator", restart=False)
        pid = stack.processes["sim_robot"].pid
        os.kill(pid, signal.SIGSTOP)
        try:
            bench.cancel(request_id)
            bench.watch.first(request_id, lambda e: e.stage.terminal, END_TIMEOUT_S)
        finally:
            os.kill(pid, signal.SIGCONT)

    def pause_sim(request_id: str) -> None:
        pid = stack.processes["sim_robot"].pid
        os.kill(pid, signal.SIGSTOP)
        try:
            time.sleep(8.0)
        finally:
            os.kill(pid, signal.SIGCONT)

    def held_vlm(request_id: str) -> bool:
        bench.vlm.delay = VLM_HOLD_S
        return bench.locating(request_id)

    def estimate_only() -> None:
        bench.reset()
        driving = bench.submit()
        if driving is None or not bench.driving(driving):
            bench.outcomes.append(Outcome("estimate-only", driving or "-", end="did not drive"))
            return
        fault_at = time.monotonic()
        estimate = bench.submit(navigate=False)
        for request_id in (estimate, driving):
            outcome = Outcome("estimate-only", request_id or "-")
            if request_id is not None:
                settle(bench.watch, request_id, outcome, fault_at)
            bench.outcomes.append(outcome)

    def flood_round() -> None:
        bench.reset()
        bench.vlm.delay = FLOOD_HOLD_S
        accepted: list[tuple[str, float]] = []
        refused = 0
        for _ in range(flood):
            sent = time.monotonic()
            try:
                request_id = bench.submit()
            except BusError:
                request_id = None
            if request_id is None:
                refused += 1
            else:
                accepted.append((request_id, sent))
        if refused:
            print(f"   flood: {refused} of {flood} submissions refused (with an error code)")
        for request_id, sent in accepted:
            outcome = Outcome("flood", request_id)
            # The robot drives for the last one only: the others' ends say nothing of it.
            last = request_id == accepted[-1][0]
            settle(bench.watch, request_id, outcome, sent, truth=last)
            bench.outcomes.append(outcome)

    drive = bench.driving
    return {
        "navigator-kill-cancel": lambda: bench.one(
            "navigator-kill-cancel", drive, kill_then("navigator", True, False)
        ),
        "navigator-kill": lambda: bench.one(
            "navigator-kill", drive, kill_then("navigator", False, True)
        ),
        "unconfirmable-cancel": lambda: bench.one(
            "unconfirmable-cancel", drive, unconfirmable_cancel
        ),
        "coordinator-kill": lambda: bench.one(
            "coordinator-kill", drive, kill_then("coordinator", False, True)
        ),
        "coordinator-kill-cancel": lambda: bench.one(
            "coordinator-kill-cancel", drive, kill_then("coordinator", True, False)
        ),
        "router-5s": lambda: bench.one("router-5s", drive, router_down),
        "vlm-kill": lambda: bench.one("vlm-kill", held_vlm, kill_then("vlm", False, False)),
        "vlm-kill-cancel": lambda: bench.one(
            "vlm-kill-cancel", held_vlm, kill_then("vlm", True, False)
        ),
        "sim-pause": lambda: bench.one("sim-pause", drive, pause_sim),
        "estimate-only": estimate_only,
        "flood": flood_round,
    }


# ---------------------------------------------------------------- figures


def report(outcomes: list[Outcome], order: list[str]) -> None:
    """Print the figures per fault kind and in total."""
    print(
        f"   {'fault':<24} {'requests':>8} {'terminal':>8} {'lost ev.':>8} {'not 1 end':>9} "
        f"{'wrong':>5}   time to the terminal event (s): p50 / p95 / max"
    )
    for kind in [*order, "total"]:
        mine = [o for o in outcomes if kind in ("total", o.kind)]
        if not mine:
            continue
        times = [o.to_end_s for o in mine if o.to_end_s is not None]
        not_one = sum(o.terminals != 1 or o.record_terminals != 1 for o in mine)
        spread = (
            f"{percentile(times, 50):6.1f} / {percentile(times, 95):6.1f} / {max(times):6.1f}"
            if times
            else "-"
        )
        terminals = sum(o.terminals for o in mine)
        wrongs = sum(o.wrong is not None for o in mine)
        print(
            f"   {kind:<24} {len(mine):>8} {terminals:>8} {sum(o.lost for o in mine):>8} "
            f"{not_one:>9} {wrongs:>5}   {spread}"
        )
    wrong = [o for o in outcomes if o.wrong is not None]
    print(f"   wrong-truth endings: {len(wrong)} (must be 0)")
    for o in wrong[:10]:
        print(f"     {o.kind} {o.request_id}: {o.wrong}")
    odd = [o for o in outcomes if o.terminals != 1 or o.record_terminals != 1]
    for o in odd[:10]:
        print(
            f"     {o.kind} {o.request_id}: {o.terminals} terminal event(s) on the bus, "
            f"{o.record_terminals} in the record; ended {o.end}"
        )
    ends: dict[str, dict[str, int]] = defaultdict(lambda: defaultdict(int))
    for o in outcomes:
        ends[o.kind][o.end] += 1
    print("   endings:")
    for kind in order:
        if kind in ends:
            told = ", ".join(f"{end} x{n}" for end, n in sorted(ends[kind].items()))
            print(f"     {kind:<24} {told}")


def stack_config(logs: Path, vlm_port: int, env: dict[str, str]) -> StackConfig:
    """A stack of ROBOT at START on free loopback ports, its logs and journal in ``logs``."""
    return StackConfig(
        router_port=free_port(),
        gateway_port=free_port(),
        vlm_server_port=vlm_port,
        log_dir=logs,
        env={
            "LANGNAV_SIM_WORLD": WORLD,
            "LANGNAV_SIM_START_POSES": json.dumps(
                {ROBOT: {"x": START.x, "y": START.y, "yaw": START.yaw}}
            ),
            "LANGNAV_SIM_SPEED": str(SPEED),
            # This stack's own: no request of another run restored into it.
            "LANGNAV_COORDINATOR_JOURNAL_PATH": str(logs / "journal.sqlite3"),
            **env,
        },
        # Every round kills something: the stack must not give up on it.
        restart=RestartPolicy(max_restarts=100, window_s=600.0, backoff_s=0.5),
    )


@contextmanager
def fault_stack() -> Iterator[tuple[Stack, SlowVlm]]:
    """The stack the faults run on, its VLM server behind a SlowVlm."""
    vlm_port = free_port()
    with (
        SlowVlm(f"http://127.0.0.1:{vlm_port}/v1") as vlm,
        tempfile.TemporaryDirectory(prefix="langnav-faults-") as logs,
    ):
        env = {
            "LANGNAV_VLM_BASE_URL": vlm.base_url,
            "LANGNAV_COORDINATOR_STALL_TIMEOUT_S": str(STALL_S),
        }
        stack = Stack(stack_config(Path(logs), vlm_port, env))
        try:
            stack.start(timeout=150)
            yield stack, vlm
        except Exception:
            print(stack.log_tails())
            raise
        finally:
            stack.stop()


def fresh_stacks(count: int) -> list[Outcome]:
    """Start ``count`` stacks back to back (every setting at its default) and send each one
    request as soon as it is up; say how many stopped with a thread or handler stuck."""
    outcomes: list[Outcome] = []
    stuck = 0
    for _ in range(count):
        with tempfile.TemporaryDirectory(prefix="langnav-fresh-") as logs:
            stack = Stack(stack_config(Path(logs), free_port(), {}))
            try:
                stack.start(timeout=150)
                watch = Watch(stack)
                try:
                    request_id = uuid.uuid4().hex
                    sent = time.monotonic()
                    query_model(
                        watch.bus,
                        keys.requests(ROBOT),
                        SubmitReply,
                        encode(SubmitRequest(text=TEXT, request_id=request_id)),
                        timeout=10.0,
                        service="coordinator",
                    )
                    outcome = Outcome("fresh-stack", request_id)
                    settle(watch, request_id, outcome, sent)
                    outcomes.append(outcome)
                finally:
                    watch.close()
            finally:
                stack.stop()
            sim_log = (Path(logs) / "sim_robot.log").read_text(errors="replace")
            stuck += "did not stop within" in sim_log
    print(
        f"   fresh stacks: {count}, stopped with a simulator thread or VLM handler stuck: {stuck}"
    )
    return outcomes


def main() -> None:
    """Run every fault kind ``--rounds`` times and print the figures."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=2)
    parser.add_argument("--flood", type=int, default=200, help="submissions in a flood")
    parser.add_argument("--kinds", nargs="+", help="fault kinds to run (default: all)")
    parser.add_argument(
        "--fresh", type=int, default=2, help="fresh stacks started back to back, one request each"
    )
    args = parser.parse_args()
    header(
        "faults: kill -9, a router outage, a paused simulator, a flood; truth and ends",
        f"world {WORLD}, the robot driving ~7 m at simulated speed {SPEED:g}; "
        f"{args.rounds} round(s) per fault kind, a flood of {args.flood}.",
        "wrong-truth endings must be 0; every request must have exactly one terminal event.",
    )
    started = time.monotonic()
    with fault_stack() as (stack, vlm):
        print(f"   stack up in {time.monotonic() - started:.1f} s")
        watch = Watch(stack)
        try:
            bench = Bench(stack, watch, vlm)
            rounds = kinds(bench, args.flood)
            order = [k for k in rounds if args.kinds is None or k in args.kinds]
            unknown = set(args.kinds or ()) - set(rounds)
            if unknown:
                raise SystemExit(f"unknown fault kinds {sorted(unknown)}; known: {list(rounds)}")
            # The first request of a fresh stack warms the VLM path; it is not a fault.
            bench.reset()
            warm = bench.submit()
            if warm is not None:
                watch.first(warm, lambda e: e.stage.terminal, END_TIMEOUT_S)
            for kind in order:
                for _ in range(args.rounds if kind != "flood" else 1):
                    rounds[kind]()
            restarts = ", ".join(f"{n} x{c}" for n, c in sorted(stack.restarts.items()))
        finally:
            watch.close()
    outcomes = bench.outcomes + fresh_stacks(args.fresh)
    report(outcomes, [*order, "fresh-stack"])
    print(f"   restarts by the stack: {restarts or 'none'}")


if __name__ == "__main__":
    run_main(main)
