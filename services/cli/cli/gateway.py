"""The gateway's public API as the command line uses it: REST calls and the chat websocket."""

from __future__ import annotations

import json
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from typing import Any, TypeVar

import httpx
import websockets
from pydantic import TypeAdapter, ValidationError

from cli.core import ExitStatus
from shared.messages import CancelReply, RequestPage, RequestRecord, RobotStatus, ServiceError

M = TypeVar("M")

JSON_POST = {"Content-Type": "application/json"}


class GatewayError(RuntimeError):
    """The gateway refused (``REFUSED``) or could not be reached (``UNREACHABLE``)."""

    def __init__(self, status: ExitStatus, message: str) -> None:
        super().__init__(message)
        self.status = status


def unreachable(what: str, exc: BaseException) -> GatewayError:
    """Return the error for a gateway that did not answer ``what``."""
    return GatewayError(ExitStatus.UNREACHABLE, f"{what}: {exc or type(exc).__name__}")


class Gateway:
    """One gateway at ``url``, with an API key or none; open it with ``async with``."""

    def __init__(self, url: str, api_key: str | None, *, timeout: float = 10.0) -> None:
        self.url = url.rstrip("/")
        self._headers = {"Authorization": f"Bearer {api_key}"} if api_key else {}
        self._timeout = timeout
        self._http = httpx.AsyncClient(base_url=self.url, headers=self._headers, timeout=timeout)

    async def __aenter__(self) -> Gateway:
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self._http.aclose()

    async def robots(self) -> list[RobotStatus]:
        """Return every robot's status."""
        return await self._call("GET", "/api/v1/robots", TypeAdapter(list[RobotStatus]))

    async def record(self, robot: str, request_id: str) -> RequestRecord:
        """Return one request's record."""
        path = f"/api/v1/robots/{robot}/requests/{request_id}"
        return await self._call("GET", path, TypeAdapter(RequestRecord))

    async def cancel(self, robot: str, request_id: str) -> CancelReply:
        """Ask for a request to be canceled; the reply says whether it will be."""
        path = f"/api/v1/robots/{robot}/requests/{request_id}/cancel"
        return await self._call("POST", path, TypeAdapter(CancelReply), body={})

    async def history(self, robot: str, *, limit: int, before: float | None) -> RequestPage:
        """Return a page of the robot's requests, newest first."""
        params: dict[str, Any] = {"limit": limit}
        if before is not None:
            params["before"] = before
        path = f"/api/v1/robots/{robot}/requests"
        return await self._call("GET", path, TypeAdapter(RequestPage), params=params)

    async def _call(
        self,
        method: str,
        path: str,
        answer: TypeAdapter[M],
        *,
        body: object | None = None,
        params: dict[str, Any] | None = None,
    ) -> M:
        what = f"{method} {self.url}{path}"
        try:
            response = await self._http.request(
                method,
                path,
                params=params,
                content=None if body is None else json.dumps(body),
                headers=JSON_POST if body is not None else None,
            )
        except httpx.HTTPError as exc:
            raise unreachable(what, exc) from exc
        if response.is_success:
            try:
                return answer.validate_json(response.content)
            except ValidationError as exc:
                raise GatewayError(ExitStatus.UNREACHABLE, f"{what}: unexpected answer") from exc
        status = ExitStatus.UNREACHABLE if response.status_code >= 502 else ExitStatus.REFUSED
        raise GatewayError(status, f"{what}: {response.status_code} {_error_text(response)}")

    @asynccontextmanager
    async def chat(self, robot: str) -> AsyncIterator[ChatSocket]:
        """Open the robot's chat websocket (the key in its header, never in the URL)."""
        url = f"{self.url.replace('http', 'ws', 1)}/api/v1/robots/{robot}/chat"
        try:
            socket = await websockets.connect(
                url, additional_headers=self._headers, open_timeout=self._timeout
            )
        except (OSError, TimeoutError, websockets.WebSocketException) as exc:
            raise unreachable(f"websocket {url}", exc) from exc
        try:
            yield ChatSocket(socket, url)
        finally:
            await socket.close()


class ChatSocket:
    """One open chat websocket: frames out, frames in (JSON objects)."""

    def __init__(self, socket: websockets.ClientConnection, url: str) -> None:
        self._socket = socket
        self._url = url

    async def send(self, frame: dict[str, Any]) -> None:
        """Send one client frame (``submit``, ``cancel``, ``resume``)."""
        try:
            await self._socket.send(json.dumps(frame))
        except websockets.WebSocketException as exc:
            raise unreachable(f"websocket {self._url}", exc) from exc

    async def receive(self) -> dict[str, Any]:
        """Return the next server frame; a closed socket or a garbled frame is unreachable."""
        try:
            raw = await self._socket.recv()
        except websockets.WebSocketException as exc:
            raise unreachable(f"websocket {self._url}", exc) from exc
        try:
            frame = json.loads(raw)
        except ValueError:
            frame = None
        if not isinstance(frame, dict) or not isinstance(frame.get("type"), str):
            raise GatewayError(ExitStatus.UNREACHABLE, f"websocket {self._url}: not a frame")
        return frame


def _error_text(response: httpx.Response) -> str:
    """Return the message of the gateway's one error shape, else the body's start."""
    try:
        return ServiceError.model_validate_json(response.content).error.message
    except ValidationError:
        return response.text[:200]
