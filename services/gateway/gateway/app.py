"""The gateway's FastAPI application: ``create_app`` puts together the REST API (``routes``), its
layers (``middleware``) and the one error shape (``handlers``) with the health checks, the chat
websocket and the chat page, which are here."""

from __future__ import annotations

from importlib.metadata import version
from pathlib import Path as FilePath

from fastapi import FastAPI, WebSocket
from fastapi.responses import HTMLResponse, JSONResponse
from fastapi.staticfiles import StaticFiles
from fastapi_offline import FastAPIOffline
from starlette.types import Receive, Scope, Send

from gateway.adapters.chat import ChatSession, Gate, admit
from gateway.adapters.coordinator import CoordinatorClient
from gateway.adapters.robot_view import RobotViews
from gateway.config import GatewaySettings
from gateway.core.access import KeyRing, RateLimiter
from gateway.core.errors import ApiError
from gateway.core.frames import ErrorFrame
from gateway.core.health import Health
from gateway.handlers import add_error_handlers, safe_path
from gateway.middleware import add_middleware
from gateway.routes import api_router
from gateway.view import welcome_page
from shared.bus import Bus
from shared.messages import ErrorCode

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
    add_middleware(app, settings)
    add_error_handlers(app)
    _add_health(app, client)
    views = RobotViews(
        bus,
        settings.robots,
        client,
        idle_s=settings.view_idle_s,
        plan_max_age_s=settings.plan_max_age_s,
        query_timeout_s=settings.query_timeout_s,
    )
    app.include_router(api_router(client, gate, settings, views))
    _add_websockets(app, client, gate)
    _add_page(app, settings)  # last: the /static mount
    return app
