"""The ``/api/v1`` REST routes: robots, requests (submit, history, record, cancel) and what the
chat page shows of a robot (camera, map, scene); the key and content-type checks they pass."""

from __future__ import annotations

import logging
import time
import uuid
from collections.abc import Awaitable, Callable
from typing import Annotated, Any

from fastapi import APIRouter, Depends, Path, Query, Request, Response
from fastapi.security import HTTPBearer

from gateway.adapters.chat import Gate
from gateway.adapters.coordinator import CoordinatorClient
from gateway.adapters.robot_view import RobotViews
from gateway.config import GatewaySettings
from gateway.core.access import KeyRing, bearer_token, is_json_media_type
from gateway.core.errors import ApiError
from gateway.core.frames import STARTS_REQUEST
from gateway.core.inputs import (
    ID_PATTERN,
    SubmissionAccepted,
    SubmissionBody,
    check_cancel_body,
    parse_json,
    request_answer,
    request_navigate,
    request_text,
)
from gateway.view import MapView, SceneView
from shared.messages import (
    HISTORY_LIMIT_MAX,
    CancelReply,
    ErrorCode,
    RequestPage,
    RequestRecord,
    RobotStatus,
    ServiceError,
)

log = logging.getLogger(__name__)

# Documents the header in OpenAPI; the key itself is checked by ``KeyRing``.
_BEARER = HTTPBearer(auto_error=False, description="An API key of the gateway.")

# Module level: FastAPI resolves these annotations in the module's namespace.
RobotName = Annotated[str, Path(pattern=ID_PATTERN, description="Robot name.")]
RequestIdPath = Annotated[str, Path(pattern=ID_PATTERN, description="Request id.")]


def _responses(*statuses: int) -> dict[int | str, dict[str, Any]]:
    """Document error statuses with the one error body."""
    return {status: {"model": ServiceError} for status in statuses}


def _key_check(keys: KeyRing) -> Callable[[Request], Awaitable[None]]:
    """A dependency that lets a request in with a configured key (its client's name kept)."""

    async def require_key(request: Request) -> None:
        name = keys.identify(bearer_token(request.headers.get("authorization")))
        if name is None:
            raise ApiError(
                ErrorCode.UNAUTHORIZED, "send an API key as 'Authorization: Bearer <key>'"
            )
        request.state.client_name = name

    return require_key


async def require_json(request: Request) -> None:
    """Refuse a state-changing request that a cross-site form or beacon could send."""
    if not is_json_media_type(request.headers.get("content-type")):
        raise ApiError(
            ErrorCode.INVALID_REQUEST,
            "send 'Content-Type: application/json' (the body may be empty for a cancel)",
            status=415,
        )


def client_of(request: Request) -> str:
    """Who sent ``request``: its key's name, else its address (rate limit and log)."""
    name = getattr(request.state, "client_name", None)
    if name is not None:
        return str(name)
    return f"address {request.client.host if request.client else 'unknown'}"


def _image(media_type: str, description: str) -> dict[int | str, dict[str, Any]]:
    """Document a 200 answer that is an image, not JSON."""
    return {200: {"content": {media_type: {}}, "description": description}}


def _image_response(
    request: Request, body: bytes, media_type: str, tag: str, headers: dict[str, str]
) -> Response:
    """Answer an image the page polls: 304 without a body when it has this one already."""
    headers = {"ETag": f'"{tag}"', "Cache-Control": "no-cache", **headers}
    if request.headers.get("if-none-match") == headers["ETag"]:
        return Response(status_code=304, headers=headers)
    return Response(body, media_type=media_type, headers=headers)


def _view_routes(views: RobotViews) -> APIRouter:
    """What the chat page shows of a robot: its camera, its map and what moves on it."""
    view = APIRouter(tags=["view"])

    @view.get(
        "/robots/{robot}/camera.jpg",
        response_class=Response,
        responses={
            **_image("image/jpeg", "The latest frame, `X-Source-Width`/`-Height` its full size."),
            **_responses(404, 422, 502, 503),
        },
    )
    async def camera(
        robot: RobotName,
        request: Request,
        width: Annotated[int, Query(ge=32, le=1280, description="Largest width (px).")] = 480,
        quality: Annotated[int, Query(ge=10, le=95, description="JPEG quality.")] = 70,
    ) -> Response:
        """Return the robot's latest camera frame as a JPEG, shrunk to at most ``width``.

        Detections of the request events are in the pixels of the full frame, whose size the
        ``X-Source-Width`` and ``X-Source-Height`` headers give; ``X-Frame-Age`` says how old
        the frame is (s). The gateway receives frames only while pages ask for them.
        """
        frame = await views.camera(robot, width, quality)
        headers = {
            "X-Source-Width": str(frame.source_width),
            "X-Source-Height": str(frame.source_height),
            "X-Frame-Age": f"{frame.age_s:.3f}",
        }
        return _image_response(request, frame.jpeg, "image/jpeg", frame.tag, headers)

    @view.get("/robots/{robot}/map", responses=_responses(404, 422, 502, 503, 504))
    async def robot_map(robot: RobotName, request: Request) -> MapView:
        """Describe the robot's occupancy grid (``/map``); its picture is at ``image``."""
        image = request.app.url_path_for("map_png", robot=robot)
        return (await views.map(robot, image)).view

    @view.get(
        "/robots/{robot}/map.png",
        name="map_png",
        response_class=Response,
        responses={
            **_image("image/png", "The grid, north up: free light, occupied dark, unknown grey."),
            **_responses(404, 422, 502, 503, 504),
        },
    )
    async def map_png(robot: RobotName, request: Request) -> Response:
        """Return the robot's occupancy grid as a greyscale PNG, one pixel a cell."""
        picture = await views.map(robot, request.app.url_path_for("map_png", robot=robot))
        return _image_response(request, picture.png, "image/png", picture.view.version, {})

    @view.get("/robots/{robot}/scene", responses=_responses(404, 422))
    async def scene(robot: RobotName) -> SceneView:
        """Return the robot's pose, the other robots on its map, its latest planned path and the
        objects the coordinator remembers there."""
        return await views.scene(robot)

    return view


def api_router(
    client: CoordinatorClient, gate: Gate, settings: GatewaySettings, views: RobotViews
) -> APIRouter:
    """The ``/api/v1`` REST routes, behind the key check when keys are configured."""
    guarded = [Depends(_BEARER), Depends(_key_check(gate.keys))] if not gate.keys.open else []
    api = APIRouter(
        prefix="/api/v1",
        dependencies=guarded,
        responses=_responses(401) if guarded else {},
    )
    posting = [Depends(require_json)]

    @api.get("/robots", tags=["robots"], responses=_responses(502, 503))
    async def list_robots() -> list[RobotStatus]:
        """List every robot a coordinator serves, with its current status."""
        return await client.robots()

    @api.post(
        "/robots/{robot}/requests",
        tags=["requests"],
        status_code=202,
        dependencies=posting,
        responses=_responses(400, 404, 409, 413, 415, 422, 429, 502, 503, 504),
        openapi_extra={
            "requestBody": {
                "required": True,
                "content": {"application/json": {"schema": SubmissionBody.model_json_schema()}},
            }
        },
    )
    async def submit(robot: RobotName, request: Request, response: Response) -> SubmissionAccepted:
        """Submit a natural-language request; follow it at ``events`` or on the websocket."""
        body = parse_json(await request.body())
        text = request_text(body, settings.max_text_length)
        navigate = request_navigate(body)
        answer = request_answer(body)
        wait = gate.limiter.take(client_of(request), time.monotonic())
        if wait:
            raise gate.limiter.refusal(wait)
        await client.require_robot(robot)
        request_id = uuid.uuid4().hex
        reply = await client.submit(robot, text, request_id, navigate=navigate, answer=answer)
        app = request.app
        if reply.intent in STARTS_REQUEST:
            log.info("request %s for %s by %s", request_id, robot, client_of(request))
        acted_on = reply.request_id
        record_url = (
            str(app.url_path_for("get_request", robot=robot, request_id=acted_on))
            if acted_on
            else None
        )
        if record_url is not None and reply.intent in STARTS_REQUEST:
            response.headers["Location"] = record_url
        return SubmissionAccepted(
            request_id=acted_on,
            robot=robot,
            events=record_url,
            cancel=str(app.url_path_for("cancel_request", robot=robot, request_id=acted_on))
            if acted_on
            else None,
            intent=reply.intent,
            reply=reply.reply,
            websocket=str(app.url_path_for("chat", robot=robot)),
        )

    @api.get(
        "/robots/{robot}/requests",
        tags=["requests"],
        name="list_requests",
        responses=_responses(404, 422, 502, 503, 504),
    )
    async def list_requests(
        robot: RobotName,
        limit: Annotated[
            int, Query(ge=1, le=HISTORY_LIMIT_MAX, description="Most requests on the page.")
        ] = 20,
        before: Annotated[
            float | None,
            Query(
                gt=0,
                description="Only requests created before this time: the previous page's "
                "`next_before`.",
            ),
        ] = None,
    ) -> RequestPage:
        """List the robot's requests from the coordinator's journal, newest first (the running
        one too); pass ``next_before`` as ``before`` for the next page (null: no more)."""
        return await client.history(robot, limit=limit, before=before)

    @api.get(
        "/robots/{robot}/requests/{request_id}",
        tags=["requests"],
        name="get_request",
        responses=_responses(404, 422, 502, 503, 504),
    )
    async def get_request(robot: RobotName, request_id: RequestIdPath) -> RequestRecord:
        """Return a request's stage, reply and every event so far."""
        return await client.record(robot, request_id)

    @api.post(
        "/robots/{robot}/requests/{request_id}/cancel",
        tags=["requests"],
        name="cancel_request",
        dependencies=posting,
        responses=_responses(400, 404, 413, 415, 422, 502, 503, 504),
        openapi_extra={
            "requestBody": {
                "required": True,
                "description": "No fields: `{}` (or an empty body with the JSON content type).",
                "content": {"application/json": {"schema": {"type": "object", "maxProperties": 0}}},
            }
        },
    )
    async def cancel_request(
        robot: RobotName, request_id: RequestIdPath, request: Request
    ) -> CancelReply:
        """Ask the coordinator to cancel a request (``accepted`` says whether it will)."""
        check_cancel_body(await request.body())
        return await client.cancel(robot, request_id)

    api.include_router(_view_routes(views))
    return api
