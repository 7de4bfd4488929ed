"""The public API as the harness uses it: the gateway's websocket chat and REST status."""

from __future__ import annotations

import asyncio
import json
import time
from dataclasses import dataclass

import httpx
import websockets

from shared.messages import Pose2D, RequestEvent, RobotStatus


class GatewayError(RuntimeError):
    """The gateway refused a request or the connection failed."""


@dataclass(frozen=True)
class Run:
    """Everything one request produced."""

    events: list[RequestEvent]
    elapsed_s: float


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

    def request(self, text: str, *, navigate: bool = True, timeout: float) -> Run:
        """Send ``text`` over the websocket chat and collect its events to the terminal one."""
        return asyncio.run(self._request(text, navigate, timeout))

    async def _request(self, text: str, navigate: bool, timeout: float) -> Run:
        ws_url = self.base_url.replace("http", "ws", 1)
        url = f"{ws_url}/api/v1/robots/{self.robot}/chat"
        started = time.monotonic()
        deadline = started + timeout
        events: list[RequestEvent] = []
        try:
            async with websockets.connect(
                url, open_timeout=10, additional_headers=self._headers
            ) as ws:
                await ws.send(json.dumps({"text": text, "navigate": navigate}))
                while not events or not events[-1].stage.terminal:
                    left = deadline - time.monotonic()
                    if left <= 0:
                        raise GatewayError(f"request did not end within {timeout:g} s")
                    frame = json.loads(await asyncio.wait_for(ws.recv(), timeout=left))
                    if frame.get("type") == "error":
                        raise GatewayError(f"gateway refused the request: {frame.get('error')}")
                    if frame.get("type") == "event":
                        events.append(RequestEvent.model_validate(frame["event"]))
        except (OSError, websockets.WebSocketException, TimeoutError) as exc:
            raise GatewayError(f"websocket {url}: {exc}") from exc
        return Run(events=events, elapsed_s=time.monotonic() - started)
