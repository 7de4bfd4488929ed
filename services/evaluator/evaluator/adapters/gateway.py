"""The public API as the harness uses it: the gateway's websocket chat and REST status."""

from __future__ import annotations

import asyncio
import json
import time
from collections.abc import Sequence
from dataclasses import dataclass, field

import httpx
import websockets

from evaluator.cases import FollowUp
from shared.messages import Pose2D, RequestEvent, RequestStage, RobotStatus


class GatewayError(RuntimeError):
    """The gateway refused a request or the connection failed."""


@dataclass(frozen=True)
class Run:
    """Everything one request produced (the last one, when a message superseded it)."""

    events: list[RequestEvent]
    elapsed_s: float
    replies: list[str] = field(default_factory=list)
    """The answers to the follow-up messages that started no request."""


class _FollowUps:
    """Which follow-up is due after an event: each once, in order."""

    def __init__(self, then: Sequence[FollowUp]) -> None:
        self._pending = list(then)
        self._longest: float | None = None

    def due(self, event: RequestEvent) -> FollowUp | None:
        if event.progress is not None:
            left = event.progress.distance_remaining
            self._longest = max(self._longest or left, left)
        if not self._pending or event.stage is not self._pending[0].when:
            return None
        follow = self._pending[0]
        driven = (self._longest or 0.0) - (
            event.progress.distance_remaining if event.progress else 0.0
        )
        if follow.when is RequestStage.NAVIGATING and (
            event.progress is None or driven < follow.after_m
        ):
            return None
        return self._pending.pop(0)


class GatewayClient:
    """Send requests to one robot through a gateway and follow them to their end."""

    def __init__(self, base_url: str, robot: str, *, api_key: str | None = None) -> None:
        self.base_url = base_url.rstrip("/")
        self.robot = robot
        self._headers = {"Authorization": f"Bearer {api_key}"} if api_key else {}

    def status(self, *, timeout: float = 10.0) -> RobotStatus:
        """Return the robot's status (pose, frames, active request)."""
        try:
            response = httpx.get(
                f"{self.base_url}/api/v1/robots", headers=self._headers, timeout=timeout
            )
        except httpx.HTTPError as exc:
            raise GatewayError(f"gateway at {self.base_url} unreachable: {exc}") from exc
        if response.status_code != 200:
            raise GatewayError(f"GET /api/v1/robots: HTTP {response.status_code} {response.text}")
        for item in response.json():
            status = RobotStatus.model_validate(item)
            if status.robot == self.robot:
                return status
        raise GatewayError(f"robot {self.robot!r} is not served by the gateway")

    def pose(self) -> Pose2D | None:
        """Return the robot's current pose in the map, if known."""
        return self.status().pose

    def request(
        self, text: str, *, navigate: bool = True, timeout: float, then: Sequence[FollowUp] = ()
    ) -> Run:
        """Send ``text`` over the websocket chat and collect its events to the terminal one,
        sending each of ``then`` when the request reaches its stage."""
        return asyncio.run(self._request(text, navigate, timeout, then))

    async def _request(
        self, text: str, navigate: bool, timeout: float, then: Sequence[FollowUp]
    ) -> Run:
        ws_url = self.base_url.replace("http", "ws", 1)
        url = f"{ws_url}/api/v1/robots/{self.robot}/chat"
        started = time.monotonic()
        deadline = started + timeout
        events: list[RequestEvent] = []
        replies: list[str] = []
        follow_ups = _FollowUps(then)
        following: str | None = None
        answered = True
        """Whether the last message sent was answered (a new request may supersede the one
        followed: its end is not the case's end then)."""
        try:
            async with websockets.connect(
                url, open_timeout=10, additional_headers=self._headers
            ) as ws:
                await ws.send(json.dumps({"text": text, "navigate": navigate}))
                while not answered or not events or not events[-1].stage.terminal:
                    left = deadline - time.monotonic()
                    if left <= 0:
                        raise GatewayError(f"request did not end within {timeout:g} s")
                    frame = json.loads(await asyncio.wait_for(ws.recv(), timeout=left))
                    kind = frame.get("type")
                    if kind == "error":
                        raise GatewayError(f"gateway refused the request: {frame.get('error')}")
                    if kind == "accepted":
                        # The first request, or a follow-up's new one that superseded it.
                        following, events, answered = frame["request_id"], [], True
                    elif kind == "reply":
                        replies.append(str(frame.get("text", "")))
                        answered = True
                    elif kind == "event":
                        event = RequestEvent.model_validate(frame["event"])
                        if event.request_id != following:
                            continue  # the superseded request's last events
                        events.append(event)
                        follow = follow_ups.due(event)
                        if follow is not None:
                            await ws.send(json.dumps({"text": follow.say}))
                            answered = False
        except (OSError, websockets.WebSocketException, TimeoutError) as exc:
            raise GatewayError(f"websocket {url}: {exc}") from exc
        return Run(events=events, elapsed_s=time.monotonic() - started, replies=replies)
