"""Helpers shared by the benchmark scripts: figures, the stack, an instant VLM server, a client.

- :func:`summary` / :func:`verdict`: percentile lines with PASS/FAIL against a target.
- :func:`running_stack`: the whole system (``tooling.stack.Stack``) on free loopback ports, its
  logs in a temporary directory (their tails are printed when something goes wrong).
- :class:`InstantVlmServer`: a boundary double of the VLM server that speaks the real OpenAI
  chat-completions protocol (``tooling.fake_vlm``). It forwards the first request to the
  simulated VLM server, records its answer (correct for the scene: the robot stays at its start
  pose) and from then on replies with that answer at once, so the VLM's own latency drops out
  of the figures.
  :func:`instant_vlm` runs it in a process of its own, as a VLM server is on a host of its own
  (at normal priority: a lower one would let langnav's own load delay its answers).
- ``ROBOT_SIDE_NICE``: the simulator stands in for the robots' own computers; on this one
  machine its robots' own work (motion, cameras, path planning) runs at a lower CPU priority
  (``SimSettings.background_nice``), so a burst of requests measures langnav's overhead, not
  how the kernel shares two cores between langnav and the robots' rendering and planning. Its
  action servers answer at langnav's priority, as a robot's own computer answers at once.
- :class:`LangnavClient`: submits requests over Zenoh exactly as another app would, and records
  each request's event stamps plus the moment the robot received its goal (the stamp of the
  goal in the robot's ``navigate_to_pose`` action status).
- :func:`tree_memory`: resident size of a process and its children, from ``/proc``.
"""

from __future__ import annotations

import bisect
import json
import math
import os
import queue
import select
import signal
import subprocess
import sys
import tempfile
import threading
import time
import urllib.request
import uuid
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from shared import keys
from shared.bus import BusError, Closeable, Sample, query_model
from shared.messages import (
    CancelReply,
    Point3,
    Pose2D,
    RequestEvent,
    RequestStage,
    RobotStatus,
    SubmitReply,
    SubmitRequest,
    decode,
    encode,
)
from shared.ros.cdr import read_goal_statuses
from shared.runtime import interrupt_on_signals
from shared.settings import RobotConfig, ZenohSettings
from shared.zenoh_bus import ZenohBus, open_session
from tooling.fake_vlm import MODEL, Call, FakeVlmServer, Reply, error_reply, forward
from tooling.procs import free_port as free_port  # the scripts take it from here
from tooling.stack import Stack
from tooling.wiring import StackConfig

WORLD = "exp2_person_mailbox"
TEXT = "I need to send a letter"
"""The paper's Experiment 2 request: the simulated VLM picks the blue mailbox."""
MAILBOX = (5.0, -1.0)
"""Where the world puts the mailbox (map frame, m)."""
STILL_ROBOTS = {"LANGNAV_SIM_NAV__LINEAR_SPEED": "1e-6", "LANGNAV_SIM_NAV__MAX_ANGULAR": "1e-6"}
"""Simulator motion limits that keep every robot at its start pose while a goal runs until it
is canceled, so the scene (and the recorded VLM answer) is the same for every request. The
simulated clock still runs at wall-clock speed, so the simulator's stamps compare with ours."""


# ---------------------------------------------------------------- figures


def percentile(values: Sequence[float], q: float) -> float:
    """Return the ``q``-th percentile (0-100) with linear interpolation, as numpy's default."""
    if not values:
        return math.nan
    ordered = sorted(values)
    rank = (len(ordered) - 1) * q / 100.0
    low = math.floor(rank)
    high = min(low + 1, len(ordered) - 1)
    return ordered[low] + (ordered[high] - ordered[low]) * (rank - low)


def verdict(ok: bool) -> str:
    """Return PASS or FAIL."""
    return "PASS" if ok else "FAIL"


def summary(
    label: str,
    seconds: Sequence[float],
    *,
    target_ms: float | None = None,
    target_q: int = 95,
    width: int = 46,
) -> str:
    """Return one line: count, p50/p95/p99/max in ms, and PASS/FAIL of ``p<target_q>``."""
    ms = [s * 1000.0 for s in seconds]
    if not ms:
        return f"{label:<{width}} no samples" + ("  FAIL" if target_ms is not None else "")
    line = (
        f"{label:<{width}} n={len(ms):<4} p50 {percentile(ms, 50):7.2f}  "
        f"p95 {percentile(ms, 95):7.2f}  p99 {percentile(ms, 99):7.2f}  "
        f"max {max(ms):7.2f} ms"
    )
    if target_ms is not None:
        ok = percentile(ms, target_q) <= target_ms
        line += f"  p{target_q} <= {target_ms:g} ms: {verdict(ok)}"
    return line


def header(title: str, *lines: str) -> None:
    """Print a benchmark's title and what it measures."""
    print(f"== {title}")
    for line in lines:
        print(f"   {line}")


def run_main(main: Callable[[], None]) -> None:
    """Run ``main``, unwinding on Ctrl-C or SIGTERM so every process it started is stopped."""
    interrupt_on_signals()
    try:
        main()
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        raise SystemExit(130) from None


# ---------------------------------------------------------------- the stack


@contextmanager
def running_stack(
    *,
    robots: Sequence[str] = ("bot1",),
    env: Mapping[str, str] | None = None,
    timeout: float = 150.0,
    vlm_server_port: int | None = None,
    color_compressed: bool = False,
) -> Iterator[Stack]:
    """Run the whole system on free loopback ports; yield it once it answers requests.

    ``vlm_server_port``: where the simulated VLM server listens (a free port if None).
    """
    with tempfile.TemporaryDirectory(prefix="langnav-bench-") as logs:
        stack = Stack(
            StackConfig(
                router_port=free_port(),
                gateway_port=free_port(),
                vlm_server_port=vlm_server_port or free_port(),
                robots=tuple(robots),
                color_compressed=color_compressed,
                log_dir=Path(logs),
                env={
                    "LANGNAV_SIM_WORLD": WORLD,
                    "LANGNAV_SIM_BACKGROUND_NICE": str(ROBOT_SIDE_NICE),
                    **(env or {}),
                },
            )
        )
        try:
            stack.start(timeout=timeout)
            yield stack
        except Exception:
            print(stack.log_tails())
            raise
        finally:
            stack.stop()


ROBOT_SIDE_NICE = 10
"""Nice value of the simulated robots' own work (see the module docstring); langnav's
services, and the simulator's action servers, run at 0."""


# ---------------------------------------------------------------- the instant VLM server


class InstantVlmServer:
    """An OpenAI-compatible VLM server that answers at once with a recorded, correct answer."""

    def __init__(self, model: str = MODEL) -> None:
        self.upstream: str | None = None
        """The simulated VLM server's API root, asked once for the answer to record."""
        self._recorded: bytes | None = None
        self._lock = threading.Lock()
        self.server = FakeVlmServer(self.answer, record=False, model=model)

    @property
    def base_url(self) -> str:
        """The API root to give the vlm service (``LANGNAV_VLM_BASE_URL``)."""
        return self.server.base_url

    @property
    def content(self) -> dict[str, Any] | None:
        """The recorded answer's content (the VLM's JSON), once there is one."""
        if self._recorded is None:
            return None
        text = json.loads(self._recorded)["choices"][0]["message"]["content"]
        return dict(json.loads(text.strip().removeprefix("```json").removesuffix("```")))

    def describe(self) -> str:
        """Say in one line what the recorded answer is."""
        content = self.content
        if content is None:
            return "no answer recorded yet"
        boxes = [o.get("bbox_2d") for o in content.get("objects", [])]
        return f"target {content.get('target')!r}, found {content.get('found')}, boxes {boxes}"

    def answer(self, call: Call) -> Reply:
        """Answer one chat completion: the first from upstream, recorded; then the record."""
        if call.method == "GET":
            if call.path.rstrip("/") == "/v1/bench/recorded":
                return Reply(200, self.describe().encode())
            return self.server.canned(call)  # the model listing
        if call.path.rstrip("/") != "/v1/chat/completions":
            return error_reply(404, f"no route {call.path}")
        with self._lock:
            if self._recorded is not None:
                return Reply(200, self._recorded)
            # Held while asking upstream: concurrent first calls wait for the one recording.
            if self.upstream is None:
                return error_reply(503, "no upstream VLM server to record an answer from")
            reply = forward(self.upstream, call, timeout=30)
            if reply.status == 200:
                self._recorded = reply.body
            return reply

    def __enter__(self) -> InstantVlmServer:
        self.server.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.server.close()


@dataclass
class InstantVlm:
    """An :class:`InstantVlmServer` running in a child process."""

    base_url: str
    """The API root to give the vlm service (``LANGNAV_VLM_BASE_URL``)."""
    pid: int

    def describe(self) -> str:
        """Say in one line what the recorded answer is (asked of the child)."""
        with urllib.request.urlopen(f"{self.base_url}/bench/recorded", timeout=5) as resp:  # noqa: S310
            return str(resp.read().decode())


@contextmanager
def instant_vlm(upstream_port: int) -> Iterator[InstantVlm]:
    """Run an InstantVlmServer in a child process.

    It records its answer from the simulated VLM server at ``upstream_port`` on the first call.
    """
    child = subprocess.Popen(
        [sys.executable, __file__, "instant-vlm", f"http://127.0.0.1:{upstream_port}/v1"],
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert child.stdout is not None
        ready, _, _ = select.select([child.stdout], [], [], 30.0)
        # The child's first line: its API root.
        line = child.stdout.readline().strip() if ready else "(nothing within 30 s)"
        if not line.startswith("http://"):
            raise RuntimeError(f"the instant VLM server did not start (said {line!r})")
        yield InstantVlm(base_url=line, pid=child.pid)
    finally:
        child.terminate()
        try:
            child.wait(timeout=5)
        except subprocess.TimeoutExpired:
            child.kill()
            child.wait(timeout=5)


def _serve_instant_vlm(upstream: str) -> None:
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(0))
    with InstantVlmServer() as server:
        server.upstream = upstream
        print(server.base_url, flush=True)
        threading.Event().wait()


# ---------------------------------------------------------------- a Zenoh client


@dataclass
class RequestTiming:
    """What one request went through, with the coordinator's event stamps (wall clock)."""

    robot: str
    request_id: str
    stamps: dict[RequestStage, float] = field(default_factory=dict)
    """The first event of each stage."""
    terminal: RequestStage | None = None
    error: str | None = None
    goal_stamp: float | None = None
    """When the robot accepted the goal (its GoalStatus stamp, set on send_goal arrival)."""
    target: Point3 | None = None
    """Where grounding put the target (map frame), from the navigating event."""

    def span(self, start: RequestStage, end: RequestStage) -> float | None:
        """Seconds from the first ``start`` event to the first ``end`` event."""
        if start in self.stamps and end in self.stamps:
            return self.stamps[end] - self.stamps[start]
        return None

    @property
    def to_navigating(self) -> float | None:
        """accepted → navigating: the coordinator has the goal and sends it to the navigator."""
        return self.span(RequestStage.ACCEPTED, RequestStage.NAVIGATING)

    @property
    def to_goal(self) -> float | None:
        """accepted → the robot received the goal (send_goal arrived at the action server)."""
        if self.goal_stamp is None or RequestStage.ACCEPTED not in self.stamps:
            return None
        return self.goal_stamp - self.stamps[RequestStage.ACCEPTED]

    @property
    def navigating_to_goal(self) -> float | None:
        """navigating → the robot received the goal: the navigator and the bridge keys."""
        if self.goal_stamp is None or RequestStage.NAVIGATING not in self.stamps:
            return None
        return self.goal_stamp - self.stamps[RequestStage.NAVIGATING]


STAGE_SPANS = (
    ("accepted -> capturing", RequestStage.ACCEPTED, RequestStage.CAPTURING),
    ("capturing -> locating (frame, TF)", RequestStage.CAPTURING, RequestStage.LOCATING),
    ("locating -> grounding (vlm)", RequestStage.LOCATING, RequestStage.GROUNDING),
    ("grounding -> navigating (grounding)", RequestStage.GROUNDING, RequestStage.NAVIGATING),
)


def print_drift(before: Mapping[str, Pose2D | None], after: Mapping[str, Pose2D | None]) -> None:
    """Print how far the robots moved (the recorded VLM answer assumes they did not)."""
    moved = [
        (math.hypot(a.x - b.x, a.y - b.y), abs(math.remainder(a.yaw - b.yaw, math.tau)))
        for robot, b in before.items()
        if b is not None and (a := after.get(robot)) is not None
    ]
    if len(moved) < len(before):
        print("   robot poses: not known for every robot")
        return
    distance, turn = max(m[0] for m in moved), max(m[1] for m in moved)
    print(f"   robots moved at most {distance * 100:.1f} cm and {math.degrees(turn):.2f} deg")


def print_overhead(timings: Sequence[RequestTiming], *, target_ms: float, indent: str = "") -> None:
    """Print the overhead figures of ``timings`` (PASS/FAIL against ``target_ms`` at p95)."""
    ok = [t for t in timings if t.error is None]
    print(
        indent
        + summary(
            "accepted -> navigating (coordinator stamps)",
            [s for t in ok if (s := t.to_navigating) is not None],
            target_ms=target_ms,
        )
    )
    print(
        indent
        + summary(
            "accepted -> goal at the robot (send_goal)",
            [s for t in ok if (s := t.to_goal) is not None],
            target_ms=target_ms,
        )
    )
    print(f"{indent}  where the time goes:")
    for label, start, end in STAGE_SPANS:
        spans = [s for t in ok if (s := t.span(start, end)) is not None]
        print(indent + "  " + summary(label, spans, width=44))
    spans = [s for t in ok if (s := t.navigating_to_goal) is not None]
    print(indent + "  " + summary("navigating -> goal at the robot (navigator)", spans, width=44))
    offsets = [
        math.hypot(t.target.x - MAILBOX[0], t.target.y - MAILBOX[1])
        for t in ok
        if t.target is not None
    ]
    if offsets:
        # A wrong box (the scene changed under the recorded answer) lands far from the mailbox.
        print(
            f"{indent}grounded targets: {len(offsets)}, at most {max(offsets):.2f} m from the "
            f"mailbox's centre (its box is 0.45 m wide)"
        )
    errors = [t for t in timings if t.error is not None]
    print(f"{indent}errors: {len(errors)} of {len(timings)}")
    for t in errors[:5]:
        print(f"{indent}  {t.robot} {t.request_id}: {t.error}")


class LangnavClient:
    """Submit requests over Zenoh and time them; robots' goal arrivals from their action status
    (:meth:`match_goals`, once the requests are done)."""

    def __init__(self, zenoh: ZenohSettings, robots: Sequence[str]) -> None:
        """Join the router as ``zenoh`` says (``Stack.session_settings(access.TOOLS)``)."""
        self._session = open_session(zenoh)
        self.bus = ZenohBus(self._session)
        self._lock = threading.Lock()
        self._inboxes: dict[str, queue.SimpleQueue[RequestEvent | None]] = {}
        """Events of the requests being followed; None: the client is closing."""
        self._closed = False
        self._handles: list[Closeable] = [
            self.bus.subscribe(keys.request_events(robot), self._on_event) for robot in robots
        ]

    def _on_event(self, sample: Sample) -> None:
        event = decode(RequestEvent, sample.payload)
        with self._lock:
            inbox = self._inboxes.get(event.request_id)
        if inbox is not None:
            inbox.put(event)

    def run_request(
        self,
        robot: str,
        text: str = TEXT,
        *,
        cancel: bool = True,
        timeout: float = 30.0,
        round_barrier: threading.Barrier | None = None,
    ) -> RequestTiming:
        """Submit one request and follow it to its end, canceling it once it is navigating.

        With ``round_barrier``, the cancel waits until every request of the round (the
        barrier's parties) is navigating, so no cancel runs while others are still on their way
        to the goal; a request that ends before navigating breaks the barrier.
        """
        timing = RequestTiming(robot=robot, request_id=uuid.uuid4().hex)
        inbox: queue.SimpleQueue[RequestEvent | None] = queue.SimpleQueue()
        with self._lock:
            if self._closed:
                timing.error = "the client is closed"
                return timing
            self._inboxes[timing.request_id] = inbox
        try:
            self._follow(timing, inbox, text, cancel=cancel, timeout=timeout, barrier=round_barrier)
        except BusError as exc:
            timing.error = f"{exc.error.code}: {exc.error.message}"
        finally:
            with self._lock:
                del self._inboxes[timing.request_id]
            if round_barrier is not None and RequestStage.NAVIGATING not in timing.stamps:
                round_barrier.abort()  # the others need not wait for this one
        return timing

    def _follow(
        self,
        timing: RequestTiming,
        inbox: queue.SimpleQueue[RequestEvent | None],
        text: str,
        *,
        cancel: bool,
        timeout: float,
        barrier: threading.Barrier | None,
    ) -> None:
        robot, request_id = timing.robot, timing.request_id
        reply = query_model(
            self.bus,
            keys.requests(robot),
            SubmitReply,
            encode(SubmitRequest(text=text, request_id=request_id)),
            timeout=10.0,
            service="coordinator",
        )
        if not reply.accepted:
            timing.error = f"not accepted: {reply.error}"
            return
        deadline = time.monotonic() + timeout
        while timing.terminal is None:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                timing.error = f"no terminal event within {timeout:g} s"
                return
            try:
                event = inbox.get(timeout=remaining)
            except queue.Empty:
                continue
            if event is None:
                timing.error = "the client closed before the request ended"
                return
            first = event.stage not in timing.stamps
            timing.stamps.setdefault(event.stage, event.stamp)
            if event.goal is not None:
                timing.target = event.goal.target
            if event.stage.terminal:
                timing.terminal = event.stage
                if event.error is not None:
                    timing.error = f"{event.error.code}: {event.error.message}"
            elif cancel and first and event.stage is RequestStage.NAVIGATING:
                if barrier is not None:
                    try:
                        barrier.wait(timeout=max(0.0, deadline - time.monotonic()))
                    except threading.BrokenBarrierError:
                        pass  # another request ended early or timed out: cancel this one now
                query_model(
                    self.bus,
                    keys.request_cancel(robot, request_id),
                    CancelReply,
                    timeout=10.0,
                    service="coordinator",
                )
        if RequestStage.NAVIGATING not in timing.stamps:
            timing.error = timing.error or f"ended {timing.terminal} before navigating"

    def match_goals(self, timings: Sequence[RequestTiming]) -> None:
        """Give each request that navigated the time its robot accepted the goal.

        Read once per robot after the requests, from its latched action status (it lists every
        goal of the last 15 minutes with that time): following the status live would put the
        robots' status traffic into the bursts being timed. Requests to one robot run one at a
        time, so a request's goal is the first one accepted between its start and its end.
        """
        navigated: dict[str, list[RequestTiming]] = {}
        for timing in timings:
            if timing.error is None and RequestStage.NAVIGATING in timing.stamps:
                if RequestStage.ACCEPTED in timing.stamps:
                    navigated.setdefault(timing.robot, []).append(timing)
                else:
                    timing.error = "no accepted event, so no window to find its goal in"
        for robot, mine in navigated.items():
            config = RobotConfig(name=robot)
            status = keys.action_keys(config.bridge_namespace, config.topics.navigate_to_pose)
            replies = [r for r in self.bus.query(status.status, timeout=5.0) if r.ok]
            if not replies:
                for timing in mine:
                    timing.error = f"no action status from {robot} to read the goal from"
                continue
            listed = {
                goal_id: sec + nanosec * 1e-9
                for reply in replies
                for goal_id, sec, nanosec, _ in read_goal_statuses(reply.payload)
            }
            stamps = sorted(listed.values())
            taken = 0
            for timing in sorted(mine, key=lambda t: t.stamps[RequestStage.ACCEPTED]):
                start = timing.stamps[RequestStage.ACCEPTED]
                end = timing.stamps.get(timing.terminal) if timing.terminal else None
                taken = bisect.bisect_left(stamps, start, lo=taken)
                if taken < len(stamps) and (end is None or stamps[taken] <= end):
                    timing.goal_stamp = stamps[taken]
                    taken += 1
                else:
                    timing.error = "the robot's action status never listed the goal"

    def pose(self, robot: str) -> Pose2D | None:
        """Return the robot's pose as the coordinator knows it."""
        status = query_model(
            self.bus, keys.robot_status(robot), RobotStatus, timeout=5.0, service="coordinator"
        )
        return status.pose

    def close(self) -> None:
        """Wake every request being followed, undeclare everything and close the session."""
        with self._lock:
            self._closed = True
            for inbox in self._inboxes.values():
                inbox.put(None)
        for handle in self._handles:
            handle.close()
        self.bus.close()
        self._session.close()  # type: ignore[no-untyped-call]  # zenoh's stub lacks the type

    def __enter__(self) -> LangnavClient:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


# ---------------------------------------------------------------- CPU


def cpu_seconds(pid: int) -> float:
    """Return the CPU time (user + system) process ``pid`` has used, in seconds."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def machine_cpu() -> tuple[float, float]:
    """Return the machine's (busy, total) CPU seconds so far, over all its CPUs."""
    values = [int(v) for v in Path("/proc/stat").read_text().split("\n", 1)[0].split()[1:]]
    tick = os.sysconf("SC_CLK_TCK")
    idle = values[3] + values[4]  # idle and iowait
    return (sum(values) - idle) / tick, sum(values) / tick


def stack_cpu(stack: Stack) -> dict[str, float]:
    """Return the CPU seconds used so far by each process of ``stack``."""
    return {name: cpu_seconds(proc.pid) for name, proc in stack.processes.items()}


def print_cpu_per_request(
    busy: Mapping[str, float], idle: Mapping[str, float], requests: int, indent: str = ""
) -> None:
    """Print each process's CPU per request: its CPU while busy less the same time at rest."""
    print(f"{indent}CPU per request (whole request incl. its cancel, less the same time at rest):")
    for name in busy:
        per = 1000.0 * (busy[name] - idle.get(name, 0.0)) / requests
        print(f"{indent}  {name:<12} {per:6.2f} ms")


# ---------------------------------------------------------------- memory


def _parents() -> dict[int, int]:
    parents: dict[int, int] = {}
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            stat = Path(f"/proc/{entry}/stat").read_text()
        except OSError:
            continue  # it exited meanwhile
        # "pid (comm) state ppid ...": comm may hold spaces and parentheses.
        parents[int(entry)] = int(stat.rsplit(")", 1)[1].split()[1])
    return parents


def process_tree(pid: int) -> list[int]:
    """Return ``pid`` and all its descendants."""
    children: dict[int, list[int]] = {}
    for child, parent in _parents().items():
        children.setdefault(parent, []).append(child)
    tree, todo = [], [pid]
    while todo:
        current = todo.pop()
        tree.append(current)
        todo.extend(children.get(current, []))
    return tree


def _status_kib(pid: int, field_name: str, path: str = "status") -> int:
    try:
        text = Path(f"/proc/{pid}/{path}").read_text()
    except OSError:
        return 0
    for line in text.splitlines():
        if line.startswith(field_name + ":"):
            return int(line.split()[1])
    return 0


@dataclass(frozen=True)
class Memory:
    """Resident size of a process tree, in MiB."""

    rss: float
    """Sum of VmRSS (shared pages are counted in every process that maps them)."""
    pss: float
    """Sum of Pss (shared pages split between the processes that map them)."""


def tree_memory(pid: int) -> Memory:
    """Return the resident size of ``pid`` plus its children."""
    tree = process_tree(pid)
    rss = sum(_status_kib(p, "VmRSS") for p in tree)
    pss = sum(_status_kib(p, "Pss", "smaps_rollup") for p in tree)
    return Memory(rss=rss / 1024.0, pss=pss / 1024.0)


if __name__ == "__main__":
    # Run by instant_vlm(); on its own this file has nothing to measure.
    if sys.argv[1:2] != ["instant-vlm"] or len(sys.argv) != 3:
        raise SystemExit(
            "bench/_common.py holds the helpers of the other benchmarks; nothing to measure "
            "(usage as the instant VLM server: python bench/_common.py instant-vlm <API root>)"
        )
    _serve_instant_vlm(sys.argv[2])
