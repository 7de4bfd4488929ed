"""Fixtures for the gateway tests: an in-memory bus and a coordinator double on it.

The double speaks the coordinator's real contracts (keys, message models, error replies) so the
gateway is exercised exactly as it will be by the real coordinator.
"""

from __future__ import annotations

import json
import threading
import time
import uuid
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from functools import partial
from typing import Any

import anyio
import pytest
from fastapi.testclient import TestClient
from pydantic import ValidationError
from starlette.testclient import WebSocketTestSession

from gateway.app import create_app
from gateway.config import GatewaySettings
from shared import keys
from shared.bus import Bus, Closeable, Query, publish_model, reply_error, reply_model
from shared.memory_bus import InMemoryBus
from shared.messages import (
    BBox,
    CancelReply,
    Detection,
    ErrorCode,
    ErrorInfo,
    HistoryQuery,
    NavOutcome,
    NavProgress,
    NavResult,
    Pose2D,
    RequestEvent,
    RequestPage,
    RequestRecord,
    RequestStage,
    RobotStatus,
    SubmitReply,
    SubmitRequest,
)

REPLY = "I'll take you to the mailbox."


def progress(left: float, recoveries: int = 0) -> NavProgress:
    """Nav2 feedback with ``left`` metres to go."""
    return NavProgress(
        request_id="x",
        current_pose=Pose2D(x=1.0, y=2.0),
        distance_remaining=left,
        navigation_time_s=1.0,
        estimated_time_remaining_s=left / 0.26,
        number_of_recoveries=recoveries,
    )


def script_events() -> list[dict[str, Any]]:
    """Return the stages of a successful request after ``accepted`` (seq 1..4)."""

    return [
        {
            "stage": RequestStage.LOCATING,
            "message": "Found the mailbox",
            "reply": REPLY,
            "detection": Detection(
                label="mailbox", bbox=BBox(x_min=10, y_min=20, x_max=110, y_max=220)
            ),
        },
        {"stage": RequestStage.NAVIGATING, "message": "On the way", "progress": progress(3.0)},
        {"stage": RequestStage.NAVIGATING, "message": "On the way", "progress": progress(1.0)},
        {
            "stage": RequestStage.SUCCEEDED,
            "message": "Arrived at the mailbox",
            "result": NavResult(request_id="x", outcome=NavOutcome.SUCCEEDED),
        },
    ]


@dataclass
class _Request:
    robot: str
    text: str
    created: float
    events: list[RequestEvent] = field(default_factory=list)

    @property
    def stage(self) -> RequestStage:
        return self.events[-1].stage

    @property
    def active(self) -> bool:
        return not self.stage.terminal


class CoordinatorDouble:
    """An in-test coordinator on the bus: submit, record, cancel, status, history, RequestEvents.

    On submit it records the request and publishes its ``accepted`` event *before* replying
    (as a fast coordinator may), then — unless ``hold`` — the rest of the script.
    ``publish_order`` permutes what is published (the record keeps seq order); ``drop_seqs``
    are recorded but never published (lost events); ``frames_ok`` is what each robot's status
    says of its camera, ``poses`` where each robot is. With ``peers`` it also declares the
    liveliness tokens of the services a request needs (vlm, grounding, navigator), as they
    would on the bus.
    """

    def __init__(
        self, bus: Bus, robots: tuple[str, ...] = ("bot1",), *, peers: bool = True
    ) -> None:
        self.bus = bus
        self.robots = robots
        self.frames_ok = dict.fromkeys(robots, True)
        self.poses: dict[str, Pose2D] = {}
        self.hold = False
        self.busy_when_active = True
        self.refuse_with: ErrorInfo | None = None
        self.garbage_reply = False
        self.stall = threading.Event()
        self.stalling = False
        self.publish_order: Callable[[list[RequestEvent]], list[RequestEvent]] = list
        self.drop_seqs: set[int] = set()
        self.submissions: list[SubmitRequest] = []
        self.requests: dict[str, _Request] = {}
        self._lock = threading.Lock()
        self._handles: list[Closeable] = []
        self.come_back()
        self.peer_tokens = {
            service: bus.declare_token(keys.alive(service, "test"))
            for service in (("vlm", "grounding", "navigator") if peers else ())
        }

    def come_back(self) -> None:
        """Serve the queryables and declare the token (again, after :meth:`go_away`)."""
        for robot in self.robots:
            self._handles += [
                self.bus.serve(keys.requests(robot), self._on_submit),
                self.bus.serve(keys.request(robot, keys.ANY), self._on_record),
                self.bus.serve(keys.request_cancel(robot, keys.ANY), self._on_cancel),
                # Bound to the robot: a wildcard status query carries "*" as its key.
                self.bus.serve(keys.robot_status(robot), partial(self._on_status, robot)),
                self.bus.serve(keys.request_history(robot), partial(self._on_history, robot)),
            ]
        self._handles.append(self.bus.declare_token(keys.alive("coordinator", "test")))

    def go_away(self) -> None:
        """Stop answering, as when the router between us is down (the requests are kept)."""
        for handle in self._handles:
            handle.close()
        self._handles = []

    def close(self) -> None:
        self.stall.set()
        self.go_away()
        for token in self.peer_tokens.values():
            token.close()

    # ------------------------------------------------------------ event production

    def _record(self, request_id: str, stage: RequestStage, **fields: Any) -> RequestEvent:
        with self._lock:
            request = self.requests[request_id]
            event = RequestEvent(
                request_id=request_id,
                robot=request.robot,
                seq=len(request.events),
                stage=stage,
                **fields,
            )
            request.events.append(event)
        return event

    def _publish(self, events: list[RequestEvent]) -> None:
        for event in self.publish_order(events):
            if event.seq not in self.drop_seqs:
                publish_model(self.bus, keys.request_events(event.robot, event.request_id), event)

    def emit(self, request_id: str, stage: RequestStage, message: str, **fields: Any) -> None:
        """Record and publish one more event of a request."""
        self._publish([self._record(request_id, stage, message=message, **fields)])

    def run_script(self, request_id: str) -> None:
        """Record and publish the rest of a request's script (to its terminal event)."""
        self._publish([self._record(request_id, **fields) for fields in script_events()])

    # ------------------------------------------------------------ queryables

    def _on_submit(self, query: Query) -> None:
        robot = keys.robot_of(query.key)
        if self.stalling:
            self.stall.wait(10)
            return
        if self.garbage_reply:
            query.reply(b'{"not": "a SubmitReply"}')
            return
        try:
            submit = SubmitRequest.model_validate_json(query.payload)
        except ValidationError as exc:
            reply_error(query, ErrorCode.INVALID_REQUEST, str(exc))
            return
        self.submissions.append(submit)
        request_id = submit.request_id or uuid.uuid4().hex
        if self.refuse_with is not None:
            reply_model(
                query, SubmitReply(request_id=request_id, accepted=False, error=self.refuse_with)
            )
            return
        with self._lock:
            busy = any(r.robot == robot and r.active for r in self.requests.values())
        if busy and self.busy_when_active:
            reply_error(query, ErrorCode.BUSY, f"{robot} is busy with another request")
            return
        with self._lock:
            self.requests[request_id] = _Request(robot=robot, text=submit.text, created=time.time())
        accepted = self._record(request_id, RequestStage.ACCEPTED, message="Request accepted")
        self._publish([accepted])
        if not self.hold:
            self.run_script(request_id)
        reply_model(query, SubmitReply(request_id=request_id, accepted=True))

    def _record_of(self, request_id: str, request: _Request) -> RequestRecord:
        return RequestRecord(
            request_id=request_id,
            robot=request.robot,
            text=request.text,
            created=request.created,
            stage=request.stage,
            reply=next((e.reply for e in request.events if e.reply), None),
            events=list(request.events),
        )

    def _on_record(self, query: Query) -> None:
        request_id = query.key.rsplit("/", 1)[1]
        with self._lock:
            request = self.requests.get(request_id)
            if request is None:
                reply_error(query, ErrorCode.UNKNOWN_REQUEST, f"no request {request_id}")
                return
            record = self._record_of(request_id, request)
        reply_model(query, record)

    def _on_history(self, robot: str, query: Query) -> None:
        try:
            page = HistoryQuery.model_validate_json(query.payload or b"{}")
        except ValidationError as exc:
            reply_error(query, ErrorCode.INVALID_REQUEST, str(exc))
            return
        with self._lock:
            records = [
                self._record_of(request_id, request)
                for request_id, request in self.requests.items()
                if request.robot == robot and (page.before is None or request.created < page.before)
            ]
        records.sort(key=lambda r: r.created, reverse=True)
        more = len(records) > page.limit
        records = records[: page.limit]
        next_before = records[-1].created if more else None
        reply_model(query, RequestPage(records=records, next_before=next_before))

    def _on_cancel(self, query: Query) -> None:
        request_id = query.key.split("/")[-2]
        with self._lock:
            request = self.requests.get(request_id)
        if request is None:
            reply_error(query, ErrorCode.UNKNOWN_REQUEST, f"no request {request_id}")
            return
        if not request.active:
            reply_model(
                query,
                CancelReply(request_id=request_id, accepted=False, message="already finished"),
            )
            return
        self._publish([self._record(request_id, RequestStage.CANCELED, message="Canceled")])
        reply_model(query, CancelReply(request_id=request_id, accepted=True, message="canceling"))

    def _on_status(self, robot: str, query: Query) -> None:
        with self._lock:
            active = next(
                (i for i, r in self.requests.items() if r.robot == robot and r.active), None
            )
        reply_model(
            query,
            RobotStatus(
                robot=robot,
                frames_ok=self.frames_ok[robot],
                pose=self.poses.get(robot),
                active_request=active,
            ),
        )


# ---------------------------------------------------------------- fixtures


@pytest.fixture
def bus() -> Iterator[InMemoryBus]:
    memory = InMemoryBus()
    yield memory
    memory.close()


@pytest.fixture
def make_coordinator() -> Iterator[Callable[[Bus], CoordinatorDouble]]:
    doubles: list[CoordinatorDouble] = []

    def make(bus: Bus) -> CoordinatorDouble:
        doubles.append(CoordinatorDouble(bus, robots=("bot1", "bot2")))
        return doubles[-1]

    yield make
    for double in doubles:
        double.close()


@pytest.fixture
def coordinator(
    bus: InMemoryBus, make_coordinator: Callable[[Bus], CoordinatorDouble]
) -> CoordinatorDouble:
    return make_coordinator(bus)


@pytest.fixture
def settings() -> GatewaySettings:
    return GatewaySettings(query_timeout_s=2.0, event_check_s=5.0, ws_idle_timeout_s=30.0)


JSON = {"Content-Type": "application/json"}
"""What every POST must say it sends."""


def assert_error(response: Any, status: int, code: str) -> str:
    """Check a response is the one error shape with ``status`` and ``code``; return its message."""
    assert response.status_code == status, response.text
    body = response.json()
    assert set(body) == {"error"}
    assert set(body["error"]) == {"code", "message"}
    assert body["error"]["code"] == code
    assert body["error"]["message"]
    message: str = body["error"]["message"]
    return message


@pytest.fixture
def make_client(bus: InMemoryBus) -> Iterator[Callable[[GatewaySettings], TestClient]]:
    clients: list[TestClient] = []

    def make(settings: GatewaySettings) -> TestClient:
        client = TestClient(create_app(bus, settings))
        client.__enter__()
        clients.append(client)
        return client

    yield make
    for client in clients:
        client.__exit__(None, None, None)


@pytest.fixture
def client(
    make_client: Callable[[GatewaySettings], TestClient],
    settings: GatewaySettings,
    coordinator: CoordinatorDouble,
) -> TestClient:
    return make_client(settings)


def receive_frame(ws: WebSocketTestSession, timeout: float = 5.0) -> dict[str, Any]:
    """Receive one JSON frame within ``timeout`` (TestClient's own receive waits forever)."""

    async def next_message() -> Any:
        with anyio.fail_after(timeout):
            return await ws._send_rx.receive()

    message = ws.portal.call(next_message)
    ws._raise_on_close(message)
    frame: dict[str, Any] = json.loads(message["text"])
    return frame


@pytest.fixture
def recv() -> Callable[..., dict[str, Any]]:
    return receive_frame
