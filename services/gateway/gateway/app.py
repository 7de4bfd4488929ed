"""The gateway's FastAPI application: REST API, chat websocket, chat page, one error shape."""

from __future__ import annotations

import logging
import time
import uuid
from collections.abc import Awaitable, Callable
from importlib.metadata import version
from pathlib import Path as FilePath
from typing import Annotated, Any

from fastapi import APIRouter, Depends, FastAPI, Path, Query, Request, Response, WebSocket
from fastapi.exceptions import RequestValidationError
from fastapi.middleware.cors import CORSMiddleware
from fastapi.responses import HTMLResponse, JSONResponse
from fastapi.security import HTTPBearer
from fastapi.staticfiles import StaticFiles
from fastapi_offline import FastAPIOffline
from starlette.datastructures import Headers
from starlette.exceptions import HTTPException as StarletteHTTPException
from starlette.routing import Match
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from gateway.adapters.chat import ChatSession, Gate, admit
from gateway.adapters.coordinator import CoordinatorClient
from gateway.adapters.robot_view import RobotViews
from gateway.config import GatewaySettings
from gateway.core.access import KeyRing, RateLimiter, bearer_token, is_json_media_type
from gateway.core.errors import ApiError, code_for_status, describe_validation_errors
from gateway.core.frames import STARTS_REQUEST, ErrorFrame
from gateway.core.health import Health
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
from gateway.view import MapView, SceneView, welcome_page
from shared.bus import Bus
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
access_log = logging.getLogger("gateway.access")

STATIC_DIR = FilePath(__file__).parent / "static"

_DESCRIPTION = """
Natural-language navigation requests for langnav robots.

* Every error, whatever its source, has the body `{"error": {"code": ..., "message": ...}}`.
* `POST` routes take only `Content-Type: application/json` (415 otherwise): a web page of
  another site cannot post to them without the browser asking first, and that is refused.
* When API keys are configured, `/api` routes need `Authorization: Bearer <key>`.
* Submissions are rate limited per client (429 `rate_limited` with `Retry-After`).

**Chat websocket** `/api/v1/robots/{robot}/chat`: with keys configured, send the key in an
`Authorization: Bearer` header or as the first frame `{"type": "auth", "api_key": "<key>"}`
(never in the URL). Then send `{"text": "...", "ref": "<optional>"}` to submit, `{"type":
"cancel", "request_id": "..."}` to cancel, `{"type": "resume", "request_id": "...", "seq": <last
seq received>}` to follow a request again after a reconnect, or `{"type": "follow"}` to get
every request of the robot, whoever made it; the server answers `{"type": "accepted",
"request_id", ...}`, `{"type": "resumed", ...}`, `{"type": "following", "robot"}` or `{"type":
"error", "error": {...}}`, then streams `{"type": "event", "event": <RequestEvent>}` in `seq`
order, each once, up to the terminal event. After `follow`, each request the socket did not make
or resume (the active one first) comes as `{"type": "followed", "record": <RequestRecord>}`,
then the events after the record's last. Close codes are 4000 + the HTTP status of the failure
(4401 bad key, 4403 foreign origin, 4404 unknown robot or path, 4503 no coordinator, 4408 idle).
"""

_PAGE_HEADERS = {
    # The page only loads its own script and style and talks to this origin (blob: images are
    # the camera frames and the map it fetched with its key).
    "Content-Security-Policy": (
        "default-src 'self'; connect-src 'self' ws: wss:; img-src 'self' data: blob:; "
        "frame-ancestors 'none'"
    ),
    "X-Content-Type-Options": "nosniff",
}

# Documents the header in OpenAPI; the key itself is checked by ``KeyRing``.
_BEARER = HTTPBearer(auto_error=False, description="An API key of the gateway.")

# Module level: FastAPI resolves these annotations in the module's namespace.
RobotName = Annotated[str, Path(pattern=ID_PATTERN, description="Robot name.")]
RequestIdPath = Annotated[str, Path(pattern=ID_PATTERN, description="Request id.")]


def safe_path(scope: Scope, limit: int = 120) -> str:
    """The request's path as sent (percent-escapes kept: no control characters), cut short."""
    raw = scope.get("raw_path")
    path = raw.decode("ascii", "backslashreplace") if raw else str(scope.get("path", ""))
    return path if len(path) <= limit else f"{path[:limit]}…"


def _error_response(error: ApiError, headers: dict[str, str] | None = None) -> JSONResponse:
    return JSONResponse(
        error.body.model_dump(mode="json"),
        error.status,
        headers={**error.headers, **(headers or {})},
    )


def _responses(*statuses: int) -> dict[int | str, dict[str, Any]]:
    """Document error statuses with the one error body."""
    return {status: {"model": ServiceError} for status in statuses}


class AccessLogMiddleware:
    """Log each HTTP request and websocket: client, method, path, status — nothing secret.

    Query strings are left out (a client may have put a key there) and no header is logged.
    Takes the place of uvicorn's access log, which prints both.
    """

    def __init__(self, app: ASGIApp) -> None:
        self.app = app

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] not in ("http", "websocket"):
            await self.app(scope, receive, send)
            return
        started = time.monotonic()
        outcome = {"status": 0}

        async def logged_send(message: Message) -> None:
            kind = message["type"]
            if kind == "http.response.start":
                outcome["status"] = int(message["status"])
            elif kind == "websocket.accept":
                outcome["status"] = 101
            elif kind == "websocket.close" and outcome["status"] in (0, 101):
                outcome["status"] = int(message.get("code", 1000))
            await send(message)

        try:
            await self.app(scope, receive, logged_send)
        finally:
            client = scope.get("client")
            method = scope.get("method", "WS")
            query = "?…" if scope.get("query_string") else ""
            access_log.info(
                "%s %s %s%s %d %.0f ms",
                client[0] if client else "-",
                method,
                safe_path(scope),
                query,
                outcome["status"],
                (time.monotonic() - started) * 1000,
            )


class BodyLimitMiddleware:
    """Refuse request bodies larger than ``max_bytes`` with 413 ``payload_too_large``."""

    def __init__(self, app: ASGIApp, max_bytes: int) -> None:
        self.app = app
        self.max_bytes = max_bytes

    def _too_large(self) -> ApiError:
        return ApiError(
            ErrorCode.PAYLOAD_TOO_LARGE, f"request bodies may have at most {self.max_bytes} bytes"
        )

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        declared = Headers(scope=scope).get("content-length")
        if declared is not None and declared.isdigit() and int(declared) > self.max_bytes:
            await _error_response(self._too_large())(scope, receive, send)
            return
        received = 0

        async def limited_receive() -> Message:
            nonlocal received
            message = await receive()
            if message["type"] == "http.request":
                received += len(message.get("body", b""))
                if received > self.max_bytes:
                    # Raised inside the route's body read, so the ApiError handler answers.
                    raise self._too_large()
            return message

        await self.app(scope, limited_receive, send)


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


async def on_api_error(request: Request, exc: ApiError) -> JSONResponse:
    """An ``ApiError`` as the one error body (5xx logged, 401 with its challenge)."""
    if exc.status >= 500:
        log.warning(
            "%s %s -> %d %s: %s",
            request.method,
            safe_path(request.scope),
            exc.status,
            exc.info.code.value,
            exc.info.message,
        )
    headers = {"WWW-Authenticate": "Bearer"} if exc.status == 401 else None
    return _error_response(exc, headers)


async def on_validation_error(request: Request, exc: RequestValidationError) -> JSONResponse:
    """FastAPI's validation failure as ``invalid_request`` with the first problems in words."""
    message = describe_validation_errors(exc.errors())
    return _error_response(ApiError(ErrorCode.INVALID_REQUEST, message))


async def on_http_error(request: Request, exc: StarletteHTTPException) -> JSONResponse:
    """Starlette's own 404/405/... in the one error body, naming the path."""
    message = str(exc.detail)
    if exc.status_code == 404:
        message = f"no such resource: {safe_path(request.scope)}"
    headers = dict(exc.headers) if exc.headers else {}
    if exc.status_code == 405:
        message = f"{request.method} is not allowed on {safe_path(request.scope)}"
        # Starlette names the methods of the first route on the path only (GET and POST of
        # `/requests` are two routes).
        allowed = _methods_on(request)
        if allowed:
            headers["Allow"] = ", ".join(allowed)
    error = ApiError(code_for_status(exc.status_code), message, status=exc.status_code)
    return _error_response(error, headers or None)


def _methods_on(request: Request) -> list[str]:
    """Every method some route serves at the request's path."""
    return [
        method
        for method in ("GET", "HEAD", "POST", "PUT", "PATCH", "DELETE")
        if any(
            route.matches({**request.scope, "type": "http", "method": method})[0] is Match.FULL
            for route in request.app.router.routes
        )
    ]


async def on_crash(request: Request, exc: Exception) -> JSONResponse:
    """Anything unexpected: logged with its trace, answered 500 without details."""
    log.error("%s %s failed", request.method, safe_path(request.scope), exc_info=exc)
    return _error_response(
        ApiError(ErrorCode.INTERNAL, "the gateway failed; see its log", status=500)
    )


def _add_middleware(app: FastAPI, settings: GatewaySettings) -> None:
    app.add_middleware(BodyLimitMiddleware, max_bytes=settings.max_body_bytes)
    if settings.allowed_origins:
        app.add_middleware(
            CORSMiddleware,
            allow_origins=settings.allowed_origins,
            allow_methods=["GET", "POST"],
            allow_headers=["Authorization", "Content-Type"],
        )
    app.add_middleware(AccessLogMiddleware)


def _add_error_handlers(app: FastAPI) -> None:
    # The decorator form: it takes handlers typed with their own exception class.
    app.exception_handler(ApiError)(on_api_error)
    app.exception_handler(RequestValidationError)(on_validation_error)
    app.exception_handler(StarletteHTTPException)(on_http_error)
    app.exception_handler(Exception)(on_crash)


def _add_health(app: FastAPI, client: CoordinatorClient) -> None:
    @app.get("/health", tags=["health"], response_model=Health, responses={503: {"model": Health}})
    async def health() -> JSONResponse:
        """Report each service and each robot's camera: 200 ``ok`` only if a request could be
        served now, 503 ``degraded`` (with ``problems``) otherwise. No API key needed."""
        report = await client.health()
        return JSONResponse(report.model_dump(mode="json"), 200 if report.status == "ok" else 503)

    @app.get("/health/live", tags=["health"])
    async def live() -> dict[str, str]:
        """Answer 200 while the gateway serves HTTP, whatever is behind it (liveness: the
        container's healthcheck); whether a request could be served now is ``/health``'s."""
        return {"status": "live"}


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


def _api_router(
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


async def no_such_socket(websocket: WebSocket) -> None:
    """Explain an unknown websocket path (else: a bare HTTP 403 to the handshake)."""
    await websocket.accept()
    error = ApiError(ErrorCode.NOT_FOUND, f"no websocket at {safe_path(websocket.scope)}")
    await websocket.send_text(ErrorFrame(error=error.info).model_dump_json())
    await websocket.close(code=4000 + error.status, reason=error.info.code.value)


def _add_websockets(app: FastAPI, client: CoordinatorClient, gate: Gate) -> None:
    # On the app, not the router: the router's key check would refuse the handshake unexplained.
    @app.websocket("/api/v1/robots/{robot}/chat", name="chat")
    async def chat(websocket: WebSocket, robot: str) -> None:
        """Chat with one robot: submissions, cancels and resumes in, events out."""
        identity = await admit(websocket, robot, client, gate)
        if identity is not None:
            await ChatSession(websocket, robot, client, gate, identity).run()

    # A route for every other path, ahead of the /static mount (which takes HTTP only) ...
    app.add_api_websocket_route("/{path:path}", no_such_socket)
    # ... and the router's fallback for what no route pattern matches (a decoded newline).
    http_not_found = app.router.default

    async def unmatched(scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] == "websocket":
            await no_such_socket(WebSocket(scope, receive, send))
        else:
            await http_not_found(scope, receive, send)

    app.router.default = unmatched


def _add_page(app: FastAPI, settings: GatewaySettings) -> None:
    html = welcome_page((STATIC_DIR / "index.html").read_text(), settings.example_requests)

    @app.get("/", include_in_schema=False)
    async def page() -> HTMLResponse:
        """Serve the chat page."""
        return HTMLResponse(html, headers=_PAGE_HEADERS)

    app.mount("/static", StaticFiles(directory=STATIC_DIR), name="static")


def create_app(bus: Bus, settings: GatewaySettings) -> FastAPI:
    """Wire the gateway's routes onto ``bus``."""
    client = CoordinatorClient(bus, timeout=settings.query_timeout_s)
    keys = KeyRing({name: key.get_secret_value() for name, key in settings.keys().items()})
    gate = Gate(
        keys=keys,
        limiter=RateLimiter(settings.submit_rate_per_s, settings.submit_burst),
        settings=settings,
    )
    # Swagger UI at /docs and ReDoc at /redoc from the package's own copies of their scripts
    # (under /static-offline-docs): no CDN, so they render on a robot's offline network.
    app = FastAPIOffline(
        title="langnav gateway",
        version=version("langnav-gateway"),
        description=_DESCRIPTION,
    )
    _add_middleware(app, settings)
    _add_error_handlers(app)
    _add_health(app, client)
    views = RobotViews(
        bus,
        settings.robots,
        client,
        idle_s=settings.view_idle_s,
        plan_max_age_s=settings.plan_max_age_s,
        query_timeout_s=settings.query_timeout_s,
    )
    app.include_router(_api_router(client, gate, settings, views))
    _add_websockets(app, client, gate)
    _add_page(app, settings)  # last: the /static mount
    return app
