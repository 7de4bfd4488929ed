"""Faults on the whole system (issue 13): what the user is told must be what the robot did.

One stack on the simulator serves every case but one (the robot is put back at its start pose
between them); a robot that barely moves, so that Nav2's recoveries run, has a stack of its own.
Each case injects a fault by hand, as an operator would — ``kill -9`` of the navigator, the
coordinator or vlm mid-request (with and without a cancel), the router down for 5 s, the
simulator paused (SIGSTOP / SIGCONT), a flood of submissions — and then checks:

- the robot's **real** pose, from the simulator's own state (``keys.sim_robot_state``), against
  the request's terminal event: ``succeeded`` → standing at the goal; ``canceled`` or a
  ``failed`` other than ``stop_unconfirmed`` → standing still;
- exactly one terminal event per request, on the bus (subscribed before submitting), on the
  client's websocket where it uses one, and in the request's record.

The VLM server is the simulated one behind :class:`SlowVlm`, a forwarding proxy that speaks the
same OpenAI-compatible protocol and can hold each answer back (a real VLM takes seconds), so a
fault can land while a request is ``locating``. Every wait is bounded.
"""

from __future__ import annotations

import json
import math
import os
import signal
import threading
import time
import uuid
from collections import defaultdict, deque
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any, TypeVar

import httpx
import pytest
from websockets.sync.client import ClientConnection, connect

from shared import keys
from shared.bus import BusError, Sample, query_model
from shared.messages import (
    CancelReply,
    ErrorCode,
    Point3,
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
from tooling.procs import free_port, wait_until
from tooling.stack import Stack
from tooling.wiring import RestartPolicy, StackConfig

pytestmark = [pytest.mark.e2e, pytest.mark.timeout(180)]

T = TypeVar("T")

ROBOT = "bot1"
WORLD = "exp2_person_mailbox"
START = Pose2D(x=-1.93, y=1.95, yaw=0.0)
TEXT = "I need to send a letter. Can you give me a way to send it?"
"""The paper's Experiment 2 request from START: the robot drives ~7 m to the mailbox."""
SPEED = 3.0
"""Simulated seconds per wall second: the drive takes ~10 s, long enough to hit mid-way."""
STALL_S = 3.0
"""The coordinator's stall bound (``stall_timeout_s``) in this stack."""
AT_GOAL_M = 0.4
"""Nav2's xy tolerance (0.25 m) plus the goal checker's last step."""
STILL_M = 0.02
STILL_S = 1.5
MOVING_M = 0.3
"""How far the robot has driven before a fault is injected mid-drive."""


# ---------------------------------------------------------------- the VLM server's stand-in


class SlowVlm:
    """An OpenAI-compatible proxy to the simulated VLM server that holds answers ``delay`` s.

    It counts the calls, those in flight, and those the client abandoned (closed the
    connection) while held back.
    """

    def __init__(self) -> None:
        self.upstream = ""
        self.delay = 0.0
        self.calls = 0
        self.abandoned = 0
        self.in_flight = 0
        self.max_in_flight = 0
        self._lock = threading.Lock()
        self._server = FakeVlmServer(self.answer, record=False)

    @property
    def base_url(self) -> str:
        return self._server.base_url

    def answer(self, call: Call) -> Reply:
        """Forward ``call`` upstream, a chat call after ``delay`` s unless its client leaves."""
        if call.method != "POST":
            return forward(self.upstream, call)
        with self._lock:
            self.calls += 1
            self.in_flight += 1
            self.max_in_flight = max(self.max_in_flight, self.in_flight)
        abandoned = False
        try:
            abandoned = call.client_gone(self.delay)
            return Reply(0, b"") if abandoned else forward(self.upstream, call)
        finally:
            with self._lock:
                self.in_flight -= 1
                self.abandoned += abandoned

    def __enter__(self) -> SlowVlm:
        self._server.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._server.close()


# ---------------------------------------------------------------- what the bus says


class Observer:
    """Every event of the robot's requests and the robot's true pose, as they arrive."""

    def __init__(self, stack: Stack) -> None:
        # The tools' identity: the public API, and the simulator's keys for the robot's truth.
        self._session = open_session(stack.session_settings(access.TOOLS))
        self.bus = ZenohBus(self._session)
        self._cond = threading.Condition()
        self.events: dict[str, list[RequestEvent]] = defaultdict(list)
        self.poses: deque[tuple[float, Pose2D]] = deque(maxlen=5000)
        """(local receive time, the simulator's pose of the robot)."""
        self._handles = [
            self.bus.subscribe(keys.request_events(ROBOT), self._on_event),
            self.bus.subscribe(keys.sim_robot_state(ROBOT), self._on_state),
        ]

    def _on_event(self, sample: Sample) -> None:
        event = decode(RequestEvent, sample.payload)
        with self._cond:
            self.events[event.request_id].append(event)
            self._cond.notify_all()

    def _on_state(self, sample: Sample) -> None:
        state = decode(SimRobotState, sample.payload)
        with self._cond:
            self.poses.append((time.monotonic(), state.pose))
            self._cond.notify_all()

    def wait(self, probe: Callable[[], T | None], *, timeout: float, what: str) -> T:
        """Return ``probe()``'s first non-None value, looked at on every message."""
        deadline = time.monotonic() + timeout
        with self._cond:
            while (found := probe()) is None:
                left = deadline - time.monotonic()
                if left <= 0:
                    raise AssertionError(f"timed out after {timeout:g} s waiting for {what}")
                self._cond.wait(min(left, 0.2))
            return found

    def event(
        self, request_id: str, match: Callable[[RequestEvent], bool], *, timeout: float, what: str
    ) -> RequestEvent:
        """Return the request's first event that ``match`` accepts."""
        return self.wait(
            lambda: next((e for e in self.events[request_id] if match(e)), None),
            timeout=timeout,
            what=f"{what} of {request_id}",
        )

    def stage(self, request_id: str, stage: RequestStage, *, timeout: float) -> RequestEvent:
        return self.event(request_id, lambda e: e.stage is stage, timeout=timeout, what=stage)

    def terminal(self, request_id: str, *, timeout: float) -> RequestEvent:
        return self.event(request_id, lambda e: e.stage.terminal, timeout=timeout, what="the end")

    def terminals(self, request_id: str) -> list[RequestEvent]:
        with self._cond:
            return [e for e in self.events[request_id] if e.stage.terminal]

    def pose(self) -> Pose2D:
        """The robot's pose now (a state received within the last second)."""

        def fresh() -> Pose2D | None:
            if self.poses and time.monotonic() - self.poses[-1][0] < 1.0:
                return self.poses[-1][1]
            return None

        return self.wait(fresh, timeout=5.0, what="the simulator's robot state")

    def moved_from(self, origin: Pose2D, distance: float, *, timeout: float) -> None:
        """Wait until the robot is ``distance`` m from ``origin``."""
        self.wait(
            lambda: True if self.poses and _dist(self.poses[-1][1], origin) >= distance else None,
            timeout=timeout,
            what=f"the robot {distance} m on its way",
        )

    def movement(self, seconds: float = STILL_S) -> float:
        """Watch the robot for ``seconds``; return how far it got from where it was."""
        start = time.monotonic()
        time.sleep(seconds)
        with self._cond:
            window = [p for t, p in self.poses if t >= start]
        assert len(window) >= 5, f"only {len(window)} robot states in {seconds} s"
        return max(_dist(p, window[0]) for p in window)

    def close(self) -> None:
        for handle in self._handles:
            handle.close()
        self.bus.close()
        self._session.close()  # type: ignore[no-untyped-call]  # zenoh's stub lacks the type


def _dist(a: Pose2D | Point3, b: Pose2D | Point3) -> float:
    return math.hypot(a.x - b.x, a.y - b.y)


def goal_of(events: list[RequestEvent]) -> Point3 | None:
    """The navigation goal a request announced, if it got that far."""
    return next((e.goal.goal.position for e in events if e.goal is not None), None)


def assert_truthful(obs: Observer, end: RequestEvent) -> None:
    """Check the robot's real pose against what ``end`` told the user."""
    assert end.stage.terminal, end
    code = end.error.code if end.error is not None else None
    if code is ErrorCode.STOP_UNCONFIRMED:
        return  # it says the robot may still be moving: true whatever it does
    moved = obs.movement()
    assert moved < STILL_M, f"told {end.stage} ({end.message!r}) but the robot moved {moved:.3f} m"
    if end.stage is RequestStage.SUCCEEDED:
        goal = goal_of(obs.events[end.request_id])
        if goal is not None and any(
            e.stage is RequestStage.NAVIGATING for e in obs.events[end.request_id]
        ):
            off = _dist(obs.pose(), goal)
            assert off < AT_GOAL_M, f"told succeeded but the robot is {off:.2f} m from the goal"


def assert_one_end(obs: Observer, record: RequestRecord, end: RequestEvent) -> None:
    """Exactly one terminal event: on the bus, and in the record, the same one, last."""
    assert [e.seq for e in obs.terminals(end.request_id)] == [end.seq]
    ends = [e for e in record.events if e.stage.terminal]
    assert [(e.seq, e.stage) for e in ends] == [(end.seq, end.stage)], record
    assert record.events[-1].seq == end.seq and record.stage is end.stage
    assert [e.seq for e in record.events] == list(range(len(record.events)))


# ---------------------------------------------------------------- the stack


@pytest.fixture(scope="module")
def slow() -> Iterator[SlowVlm]:
    with SlowVlm() as vlm:
        yield vlm


@contextmanager
def running(
    tmp: pytest.TempPathFactory, env: dict[str, str], *, vlm_server_port: int | None = None
) -> Iterator[Stack]:
    """A stack of ROBOT on the simulator at START, with ``env`` added; logs shown on failure."""
    running = Stack(
        StackConfig(
            router_port=free_port(),
            gateway_port=free_port(),
            vlm_server_port=vlm_server_port or free_port(),
            log_dir=tmp.mktemp("fault-logs"),
            env={
                "LANGNAV_SIM_WORLD": WORLD,
                "LANGNAV_SIM_START_POSES": json.dumps(
                    {ROBOT: {"x": START.x, "y": START.y, "yaw": START.yaw}}
                ),
                "LANGNAV_SIM_SPEED": str(SPEED),
                # This stack's own: no request of another run restored into it.
                "LANGNAV_COORDINATOR_JOURNAL_PATH": str(tmp.mktemp("journal") / "journal.db"),
                # A fresh simulated VLM server's first answer waits for its label embeddings,
                # 40-70 s on a loaded machine (2 CPUs, load 15-20): these cases are not about
                # VLM latency, so its bounds are raised, in order.
                "LANGNAV_VLM_TIMEOUT_S": "100",
                "LANGNAV_VLM_DEADLINE_S": "110",
                "LANGNAV_COORDINATOR_VLM_TIMEOUT_S": "120",
                **env,
            },
            # Every case kills something: never give up on this stack.
            restart=RestartPolicy(max_restarts=50, window_s=600.0, backoff_s=0.5),
        )
    )
    try:
        running.start(timeout=120)
    except Exception:
        print(running.log_tails())  # noqa: T201 - test diagnostics
        raise
    try:
        yield running
    finally:
        running.stop()


@pytest.fixture(scope="module")
def stack(slow: SlowVlm, tmp_path_factory: pytest.TempPathFactory) -> Iterator[Stack]:
    vlm_port = free_port()
    slow.upstream = f"http://127.0.0.1:{vlm_port}/v1"
    env = {
        "LANGNAV_VLM_BASE_URL": slow.base_url,
        "LANGNAV_COORDINATOR_STALL_TIMEOUT_S": str(STALL_S),
    }
    with running(tmp_path_factory, env, vlm_server_port=vlm_port) as up:
        yield up


@pytest.fixture(scope="module")
def obs(stack: Stack) -> Iterator[Observer]:
    observer = Observer(stack)
    yield observer
    observer.close()


@pytest.fixture(scope="module")
def http(stack: Stack) -> Iterator[httpx.Client]:
    with httpx.Client(base_url=stack.config.gateway_url, timeout=10) as client:
        yield client


def _status(obs: Observer) -> RobotStatus | None:
    try:
        return query_model(
            obs.bus, keys.robot_status(ROBOT), RobotStatus, timeout=2.0, service="coordinator"
        )
    except BusError:
        return None


@pytest.fixture(autouse=True)
def settled(stack: Stack, obs: Observer, slow: SlowVlm) -> Iterator[None]:
    """Every process up, no request running, the robot standing at START; logs on failure."""
    slow.delay = 0.0
    wait_until(lambda: slow.in_flight == 0, timeout=90, what="no VLM call left from before")
    for name in list(stack.processes):
        stack.restart(name)  # one a failed case left down; a running one is left alone
    for service in ("vlm", "grounding", "navigator", "coordinator", "gateway"):
        wait_until(
            lambda s=service: bool(obs.bus.alive(keys.alive(s), timeout=1.0)),  # type: ignore[misc]
            timeout=60,
            what=f"the {service} service",
        )
    wait_until(lambda: _status(obs) is not None, timeout=30, what="the robot's status")
    status = _status(obs)
    if status is not None and status.active_request is not None:
        _cancel_over_bus(obs, status.active_request)
        obs.terminal(status.active_request, timeout=30)
    placed = query_model(
        obs.bus,
        keys.sim_pose(ROBOT),
        Pose2D,
        encode(SimSetPose(pose=START)),
        timeout=10.0,
        service="sim_robot",
    )
    assert _dist(placed, START) < 1e-6
    time.sleep(0.5)  # a frame of the new view, not one from before the move
    wait_until(
        lambda: (s := _status(obs)) is not None and s.frames_ok, timeout=30, what="fresh frames"
    )
    yield


def _submit_over_bus(obs: Observer, *, navigate: bool = True, text: str = TEXT) -> str:
    request_id = uuid.uuid4().hex
    reply = query_model(
        obs.bus,
        keys.requests(ROBOT),
        SubmitReply,
        encode(SubmitRequest(text=text, request_id=request_id, navigate=navigate)),
        timeout=10.0,
        service="coordinator",
    )
    assert reply.accepted, reply
    return request_id


def _cancel_over_bus(obs: Observer, request_id: str) -> CancelReply:
    return query_model(
        obs.bus,
        keys.request_cancel(ROBOT, request_id),
        CancelReply,
        timeout=15.0,
        service="coordinator",
    )


def _submit_over_http(http: httpx.Client, *, navigate: bool = True) -> str:
    sent = http.post(f"/api/v1/robots/{ROBOT}/requests", json={"text": TEXT, "navigate": navigate})
    assert sent.status_code == 202, sent.text
    return str(sent.json()["request_id"])


def _cancel_over_http(http: httpx.Client, request_id: str) -> httpx.Response:
    return http.post(
        f"/api/v1/robots/{ROBOT}/requests/{request_id}/cancel",
        headers={"Content-Type": "application/json"},
    )


def _record(http: httpx.Client, request_id: str, *, timeout: float = 30.0) -> RequestRecord:
    """The request's record once it is terminal (asked again while the coordinator is away)."""
    deadline = time.monotonic() + timeout
    last = "nothing"
    while time.monotonic() < deadline:
        got = http.get(f"/api/v1/robots/{ROBOT}/requests/{request_id}")
        if got.status_code == 200:
            record = RequestRecord.model_validate(got.json())
            if record.stage.terminal:
                return record
        last = f"{got.status_code} {got.text[:300]}"
        time.sleep(0.5)
    raise AssertionError(f"no terminal record of {request_id} within {timeout:g} s: {last}")


def _driving(obs: Observer, request_id: str) -> None:
    """Wait until the request is navigating and the robot is on its way."""
    obs.stage(request_id, RequestStage.NAVIGATING, timeout=30)
    obs.moved_from(START, MOVING_M, timeout=20)


def _health(http: httpx.Client) -> dict[str, Any]:
    return dict(http.get("/health").json())


# ---------------------------------------------------------------- the chat websocket


class Chat:
    """One chat websocket of the robot: frames out, frames in (each read bounded)."""

    def __init__(self, ws: ClientConnection) -> None:
        self.ws = ws

    def send(self, frame: dict[str, Any]) -> None:
        self.ws.send(json.dumps(frame))

    def recv(self, timeout: float) -> dict[str, Any]:
        return dict(json.loads(self.ws.recv(timeout=timeout)))

    def submit(self) -> str:
        self.send({"text": TEXT})
        frame = self.recv(10)
        assert frame["type"] == "accepted", frame
        return str(frame["request_id"])

    def events_until(
        self, request_id: str, stop: Callable[[RequestEvent], bool], *, timeout: float
    ) -> list[RequestEvent]:
        """Read this request's events until ``stop`` accepts one (an error frame fails)."""
        deadline = time.monotonic() + timeout
        got: list[RequestEvent] = []
        while not got or not stop(got[-1]):
            left = deadline - time.monotonic()
            assert left > 0, f"no such event within {timeout:g} s; got {[e.stage for e in got]}"
            frame = self.recv(left)
            assert frame["type"] != "error", frame
            if frame["type"] == "event" and frame["event"]["request_id"] == request_id:
                got.append(RequestEvent.model_validate(frame["event"]))
        return got

    def quiet(self, request_id: str, seconds: float = 2.0) -> list[RequestEvent]:
        """Whatever more arrives for ``request_id`` within ``seconds`` (nothing, after an end)."""
        deadline = time.monotonic() + seconds
        more: list[RequestEvent] = []
        while (left := deadline - time.monotonic()) > 0:
            try:
                frame = self.recv(left)
            except TimeoutError:
                break
            if frame.get("type") == "event" and frame["event"]["request_id"] == request_id:
                more.append(RequestEvent.model_validate(frame["event"]))
        return more


@contextmanager
def chat(stack: Stack) -> Iterator[Chat]:
    """Open a chat websocket of the robot."""
    url = stack.config.gateway_url.replace("http", "ws", 1) + f"/api/v1/robots/{ROBOT}/chat"
    with connect(url, open_timeout=10) as ws:
        yield Chat(ws)


def _terminal(event: RequestEvent) -> bool:
    return event.stage.terminal


def _ws_end(chat: Chat, request_id: str, *, timeout: float) -> RequestEvent:
    """Read to the request's terminal event; check that no second one follows."""
    events = chat.events_until(request_id, _terminal, timeout=timeout)
    assert [e for e in chat.quiet(request_id) if e.stage.terminal] == []
    seqs = [e.seq for e in events]
    assert len(set(seqs)) == len(seqs) and seqs == sorted(seqs), seqs
    return events[-1]


# ---------------------------------------------------------------- the cases


@pytest.mark.timeout(300)  # the stack's start and its first VLM answer
def test_a_request_as_soon_as_health_is_ok_succeeds_at_the_goal(
    stack: Stack, obs: Observer, http: httpx.Client
) -> None:
    health = _health(http)
    assert health["status"] == "ok", health
    request_id = _submit_over_http(http)
    end = obs.terminal(request_id, timeout=150)
    assert end.stage is RequestStage.SUCCEEDED, end
    assert_truthful(obs, end)
    assert_one_end(obs, _record(http, request_id), end)


def test_navigator_killed_mid_drive_then_cancel_stops_the_robot(
    stack: Stack, obs: Observer, http: httpx.Client
) -> None:
    request_id = _submit_over_http(http)
    _driving(obs, request_id)
    stack.kill("navigator", restart=False)
    try:
        canceled = _cancel_over_http(http, request_id)
        assert canceled.status_code == 200 and canceled.json()["accepted"], canceled.text
        end = obs.terminal(request_id, timeout=20)
        assert end.stage is RequestStage.CANCELED, end
        assert_truthful(obs, end)
        goal = goal_of(obs.events[request_id])
        assert goal is not None and _dist(obs.pose(), goal) > 1.0, "it drove on to the goal"
        assert_one_end(obs, _record(http, request_id), end)
    finally:
        stack.restart("navigator")
    # A restarted navigator does not take up the canceled goal again.
    wait_until(
        lambda: bool(obs.bus.alive(keys.alive("navigator"), timeout=1.0)),
        timeout=30,
        what="the navigator back",
    )
    assert obs.movement(2.0) < STILL_M


def test_a_cancel_nothing_can_confirm_ends_stop_unconfirmed_never_canceled(
    stack: Stack, obs: Observer, http: httpx.Client
) -> None:
    # The navigator gone and the robot's action server silent (the simulator paused): the stop
    # cannot be confirmed, so the user must not hear "canceled".
    request_id = _submit_over_http(http)
    _driving(obs, request_id)
    stack.kill("navigator", restart=False)
    sim = stack.processes["sim_robot"].pid
    os.kill(sim, signal.SIGSTOP)
    try:
        canceled = _cancel_over_http(http, request_id)
        assert canceled.status_code == 200, canceled.text
        end = obs.terminal(request_id, timeout=60)
        assert end.stage is RequestStage.FAILED and end.error is not None, end
        assert end.error.code is ErrorCode.STOP_UNCONFIRMED, end.error
    finally:
        os.kill(sim, signal.SIGCONT)
        stack.restart("navigator")
    assert_one_end(obs, _record(http, request_id), end)


def test_navigator_killed_mid_drive_is_restarted_and_the_request_succeeds(
    stack: Stack, obs: Observer, http: httpx.Client
) -> None:
    request_id = _submit_over_http(http)
    _driving(obs, request_id)
    before = stack.restarts.get("navigator", 0)
    stack.kill("navigator")  # the stack restarts it
    end = obs.terminal(request_id, timeout=60)
    assert stack.restarts.get("navigator", 0) == before + 1
    assert end.stage is RequestStage.SUCCEEDED, end
    assert_truthful(obs, end)
    assert_one_end(obs, _record(http, request_id), end)


def test_coordinator_killed_mid_drive_the_websocket_client_gets_the_end(
    stack: Stack, obs: Observer, http: httpx.Client
) -> None:
    with chat(stack) as client:
        request_id = client.submit()
        client.events_until(request_id, lambda e: e.stage is RequestStage.NAVIGATING, timeout=30)
        obs.moved_from(START, MOVING_M, timeout=20)
        stack.kill("coordinator")  # the stack restarts it
        end = _ws_end(client, request_id, timeout=60)
    assert end.stage is RequestStage.SUCCEEDED, end
    assert_truthful(obs, end)
    assert_one_end(obs, _record(http, request_id), end)


def test_coordinator_killed_mid_drive_then_cancel_after_its_restart(
    stack: Stack, obs: Observer, http: httpx.Client
) -> None:
    request_id = _submit_over_http(http)
    _driving(obs, request_id)
    stack.kill("coordinator", restart=False)
    wait_until(lambda: stack.processes["coordinator"].poll() is not None, timeout=5, what="exit")
    refused = _cancel_over_http(http, request_id)
    assert refused.status_code == 503, refused.text
    assert refused.json()["error"]["code"] == ErrorCode.SERVICE_UNAVAILABLE
    stack.restart("coordinator")
    deadline = time.monotonic() + 30
    while (answer := _cancel_over_http(http, request_id)).status_code != 200:
        assert answer.status_code == 503 and time.monotonic() < deadline, answer.text
        time.sleep(0.5)
    end = obs.terminal(request_id, timeout=30)
    # Canceled, or it had arrived before the cancel: the robot says which.
    assert end.stage in (RequestStage.CANCELED, RequestStage.SUCCEEDED), end
    assert_truthful(obs, end)
    assert_one_end(obs, _record(http, request_id), end)


def test_router_down_for_5_s_the_websocket_client_gets_exactly_one_end(
    stack: Stack, obs: Observer, http: httpx.Client
) -> None:
    with chat(stack) as client:
        request_id = client.submit()
        client.events_until(request_id, lambda e: e.stage is RequestStage.NAVIGATING, timeout=30)
        obs.moved_from(START, MOVING_M, timeout=20)
        stack.kill("router", restart=False)
        time.sleep(5.0)
        stack.restart("router")
        end = _ws_end(client, request_id, timeout=60)
    assert end.stage is RequestStage.SUCCEEDED, end
    assert_truthful(obs, end)
    # The bus lost the events sent while the router was down; the record has them all.
    record = _record(http, request_id)
    ends = [e for e in record.events if e.stage.terminal]
    assert [(e.seq, e.stage) for e in ends] == [(end.seq, end.stage)], record
    assert [e.seq for e in record.events] == list(range(len(record.events)))


def test_vlm_killed_while_locating_fails_vlm_unavailable_at_once(
    stack: Stack, obs: Observer, http: httpx.Client, slow: SlowVlm
) -> None:
    slow.delay = 10.0
    request_id = _submit_over_http(http)
    obs.stage(request_id, RequestStage.LOCATING, timeout=20)
    wait_until(lambda: slow.in_flight > 0, timeout=10, what="the VLM call")
    stack.kill("vlm", restart=False)
    killed = time.monotonic()
    try:
        end = obs.terminal(request_id, timeout=15)
        took = time.monotonic() - killed
        assert end.stage is RequestStage.FAILED and end.error is not None, end
        assert end.error.code is ErrorCode.VLM_UNAVAILABLE, end.error
        assert took < 8.0, f"{took:.1f} s to notice vlm had gone"
        assert_truthful(obs, end)
        assert _dist(obs.pose(), START) < STILL_M
        health = _health(http)
        assert health["status"] != "ok" and health["services"]["vlm"]["alive"] is False, health
        assert_one_end(obs, _record(http, request_id), end)
    finally:
        stack.restart("vlm")
    wait_until(lambda: _health(http)["status"] == "ok", timeout=30, what="/health ok again")


@pytest.mark.parametrize(
    ("service", "code"),
    [("vlm", ErrorCode.VLM_UNAVAILABLE), ("navigator", ErrorCode.NAVIGATION_UNAVAILABLE)],
)
def test_a_request_needing_a_dead_service_ends_at_once_saying_so(
    stack: Stack, obs: Observer, http: httpx.Client, service: str, code: ErrorCode
) -> None:
    stack.kill(service, restart=False)
    wait_until(
        lambda: not obs.bus.alive(keys.alive(service), timeout=1.0),
        timeout=15,
        what=f"the {service}'s token gone",
    )
    try:
        request_id = _submit_over_bus(obs)
        end = obs.terminal(request_id, timeout=60)
        assert end.stage is RequestStage.FAILED and end.error is not None, end
        assert end.error.code is code, end.error
        # From the step that needed it (locating, or navigating with the goal) to the end.
        [asked] = [e for e in obs.events[request_id] if e.seq == end.seq - 1]
        took = end.stamp - asked.stamp
        assert took < 5.0, f"{took:.1f} s to say that {service} is not running"
        assert_truthful(obs, end)
        assert _dist(obs.pose(), START) < STILL_M
        assert_one_end(obs, _record(http, request_id), end)
    finally:
        stack.restart(service)


def test_vlm_killed_while_locating_then_cancel_ends_canceled(
    stack: Stack, obs: Observer, http: httpx.Client, slow: SlowVlm
) -> None:
    slow.delay = 10.0
    request_id = _submit_over_bus(obs)
    obs.stage(request_id, RequestStage.LOCATING, timeout=20)
    wait_until(lambda: slow.in_flight > 0, timeout=10, what="the VLM call")
    stack.kill("vlm")  # the stack restarts it
    reply = _cancel_over_bus(obs, request_id)
    assert reply.accepted, reply
    end = obs.terminal(request_id, timeout=10)
    assert end.stage is RequestStage.CANCELED, end
    assert_truthful(obs, end)
    assert _dist(obs.pose(), START) < STILL_M
    assert_one_end(obs, _record(http, request_id), end)


def test_an_estimate_only_request_leaves_the_drive_alone(
    stack: Stack, obs: Observer, http: httpx.Client
) -> None:
    driving = _submit_over_http(http)
    _driving(obs, driving)
    estimate = _submit_over_bus(obs, navigate=False)
    told = obs.terminal(estimate, timeout=30)
    assert told.stage is RequestStage.SUCCEEDED and told.goal is not None, told
    assert RequestStage.NAVIGATING not in [e.stage for e in obs.events[estimate]]
    end = obs.terminal(driving, timeout=60)
    assert end.stage is RequestStage.SUCCEEDED, end
    assert_truthful(obs, end)
    assert_one_end(obs, _record(http, driving), end)
    assert_one_end(obs, _record(http, estimate), told)


def test_a_paused_simulator_is_reported_then_the_drive_ends(
    stack: Stack, obs: Observer, http: httpx.Client
) -> None:
    request_id = _submit_over_http(http)
    _driving(obs, request_id)
    sim = stack.processes["sim_robot"].pid
    seen = len(obs.events[request_id])
    os.kill(sim, signal.SIGSTOP)
    try:
        # A progress event already on its way when the simulator stopped may still come:
        # what must come is the word that the robot is silent, and no end.
        stall = obs.event(
            request_id,
            lambda e: e.seq >= seen and (e.stage.terminal or e.progress is None),
            timeout=STALL_S + 5.0,
            what="an event while the robot is silent",
        )
        assert stall.stage is RequestStage.NAVIGATING, stall
        assert "has not reported" in stall.message, stall
        time.sleep(2.0)  # past the coordinator's frame_max_age_s (2 s)
        health = _health(http)
        assert health["status"] != "ok", health
    finally:
        os.kill(sim, signal.SIGCONT)
    end = obs.terminal(request_id, timeout=60)
    assert end.stage is RequestStage.SUCCEEDED, end
    assert_truthful(obs, end)
    assert_one_end(obs, _record(http, request_id), end)


def test_a_request_before_the_first_frame_waits_for_it(
    stack: Stack, obs: Observer, http: httpx.Client
) -> None:
    stack.kill("coordinator", restart=False)
    stack.restart("coordinator")
    request_id = uuid.uuid4().hex

    def submitted() -> bool:
        try:
            reply = query_model(
                obs.bus,
                keys.requests(ROBOT),
                SubmitReply,
                encode(SubmitRequest(text=TEXT, request_id=request_id)),
                timeout=1.0,
                service="coordinator",
            )
        except BusError:
            return False  # not up yet
        assert reply.accepted, reply
        return True

    wait_until(submitted, timeout=60, what="the restarted coordinator taking a request")
    event = obs.event(
        request_id,
        lambda e: e.stage.terminal or e.stage is RequestStage.NAVIGATING,
        timeout=60,
        what="navigating",
    )
    assert event.stage is RequestStage.NAVIGATING, event
    reply = _cancel_over_bus(obs, request_id)
    assert reply.accepted, reply
    end = obs.terminal(request_id, timeout=30)
    assert end.stage is RequestStage.CANCELED, end
    assert_truthful(obs, end)
    assert_one_end(obs, _record(http, request_id), end)


def test_a_websocket_client_resumes_from_its_last_seq(
    stack: Stack, obs: Observer, http: httpx.Client
) -> None:
    with chat(stack) as first:
        request_id = first.submit()
        seen = first.events_until(
            request_id, lambda e: e.stage is RequestStage.NAVIGATING, timeout=30
        )
    obs.moved_from(START, MOVING_M, timeout=20)
    with chat(stack) as second:
        second.send({"type": "resume", "request_id": request_id, "seq": seen[-1].seq})
        resumed = second.recv(10)
        assert resumed["type"] == "resumed" and resumed["request_id"] == request_id, resumed
        second.send({"type": "cancel", "request_id": request_id})
        rest = second.events_until(request_id, _terminal, timeout=30)
        assert [e for e in second.quiet(request_id) if e.stage.terminal] == []
    seqs = [e.seq for e in seen + rest]
    assert seqs == list(range(len(seqs))), seqs
    end = rest[-1]
    assert end.stage is RequestStage.CANCELED, end
    assert_truthful(obs, end)
    assert_one_end(obs, _record(http, request_id), end)


def _threads(pid: int) -> int:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("Threads:"):
            return int(line.split()[1])
    raise AssertionError(f"no thread count for {pid}")


FLOOD = 150
"""Within the journal's 200 requests per robot (``journal_size``), with the other cases'."""


def test_a_flood_of_submissions_is_bounded_and_loses_nothing(
    stack: Stack, obs: Observer, http: httpx.Client, slow: SlowVlm
) -> None:
    slow.delay = 2.0
    coordinator = stack.processes["coordinator"].pid
    baseline = _threads(coordinator)
    peak = baseline
    flooding = threading.Event()

    def sample() -> None:
        nonlocal peak
        while flooding.is_set():
            peak = max(peak, _threads(coordinator))
            time.sleep(0.05)

    accepted: list[str] = []
    refusals: list[ErrorCode] = []
    flooding.set()
    sampler = threading.Thread(target=sample, daemon=True)
    sampler.start()
    try:
        for _ in range(FLOOD):
            request_id = uuid.uuid4().hex
            try:
                reply = query_model(
                    obs.bus,
                    keys.requests(ROBOT),
                    SubmitReply,
                    encode(SubmitRequest(text=TEXT, request_id=request_id)),
                    timeout=10.0,
                    service="coordinator",
                )
            except BusError as exc:
                refusals.append(exc.error.code)
                continue
            if reply.accepted:
                accepted.append(request_id)
            else:
                assert reply.error is not None, reply  # a refusal says why
                refusals.append(reply.error.code)
        last = accepted[-1]
        ends = {r: obs.terminal(r, timeout=60) for r in accepted[:-1]}
        obs.stage(last, RequestStage.NAVIGATING, timeout=60)
        # The dead requests' VLM calls are abandoned, not left to hold the VLM.
        wait_until(lambda: slow.in_flight == 0, timeout=5, what="no VLM call in flight")
    finally:
        flooding.clear()
        sampler.join(timeout=5)
        slow.delay = 0.0
    assert peak <= baseline + 40, f"coordinator threads {baseline} -> {peak}"
    assert ErrorCode.INTERNAL not in refusals, refusals
    end = obs.terminal(last, timeout=60)
    assert end.stage is RequestStage.SUCCEEDED, end
    assert_truthful(obs, end)
    ends[last] = end
    for request_id, told in ends.items():
        assert told.error is None or told.error.code is not ErrorCode.INTERNAL, told
        record = query_model(
            obs.bus,
            keys.request(ROBOT, request_id),
            RequestRecord,
            timeout=5.0,
            service="coordinator",
        )
        assert_one_end(obs, record, told)


def test_rapid_http_submissions_get_429_and_the_accepted_ones_end_once(
    stack: Stack, obs: Observer, http: httpx.Client
) -> None:
    answers = [
        http.post(f"/api/v1/robots/{ROBOT}/requests", json={"text": TEXT}) for _ in range(30)
    ]
    codes = [a.status_code for a in answers]
    assert set(codes) == {202, 429}, codes
    for refused in (a for a in answers if a.status_code == 429):
        assert refused.json()["error"]["code"] == ErrorCode.RATE_LIMITED
        assert int(refused.headers["Retry-After"]) >= 1
    accepted = [str(a.json()["request_id"]) for a in answers if a.status_code == 202]
    last = accepted[-1]
    obs.stage(last, RequestStage.NAVIGATING, timeout=60)
    assert _cancel_over_bus(obs, last).accepted
    for request_id in accepted:
        end = obs.terminal(request_id, timeout=30)
        assert_one_end(obs, _record(http, request_id), end)
    assert_truthful(obs, obs.terminal(last, timeout=1))


@pytest.mark.timeout(300)  # a stack of its own, and its first VLM answer
def test_a_stuck_robot_s_recoveries_are_reported_then_its_abort(
    tmp_path_factory: pytest.TempPathFactory,
) -> None:
    # A robot of its own stack that barely moves: no progress, so Nav2's recoveries, then abort.
    stuck_env = {
        "LANGNAV_SIM_NAV__LINEAR_SPEED": "1e-6",
        "LANGNAV_SIM_NAV__PROGRESS_TIMEOUT": "3",
        "LANGNAV_SIM_NAV__MAX_RECOVERIES": "2",
        "LANGNAV_SIM_NAV__WAIT_TIME": "1",
    }
    with running(tmp_path_factory, stuck_env) as stuck:
        observer = Observer(stuck)
        try:
            request_id = _submit_over_bus(observer)
            observer.stage(request_id, RequestStage.NAVIGATING, timeout=150)
            recovery = observer.event(
                request_id,
                lambda e: e.stage.terminal or "recover" in e.message.lower(),
                timeout=30,
                what="a recovery event",
            )
            assert not recovery.stage.terminal, recovery
            end = observer.terminal(request_id, timeout=60)
            assert end.stage is RequestStage.FAILED and end.error is not None, end
            assert end.error.code is ErrorCode.NAVIGATION_FAILED, end.error
            assert_truthful(observer, end)
            record = query_model(
                observer.bus,
                keys.request(ROBOT, request_id),
                RequestRecord,
                timeout=5.0,
                service="coordinator",
            )
            assert_one_end(observer, record, end)
        finally:
            observer.close()
        logs = stuck.config.log_dir
    # Stopped cleanly: no handler of the simulated VLM server left stuck (issue 13, item 6).
    assert logs is not None
    sim_log = (logs / "sim_robot.log").read_text(errors="replace")
    assert "did not stop within" not in sim_log, sim_log[-3000:]
