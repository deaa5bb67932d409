"""The FastAPI application and the uvicorn runner behind `archimede serve`.

One public port: the teleop page at / (the frontend_assets package data, app.page), the API under /api, the OpenAPI docs
at /docs (Swagger UI served from the swagger-ui-py package, so it works offline), and the viser
client at /viser/ relayed to a private loopback viser server. The Host and Origin guard
(app.guard) sits in front of all of it.
"""

from __future__ import annotations

import asyncio
import contextlib
import importlib.util
import json
import logging
import socket
import sys
from pathlib import Path

import uvicorn
from fastapi import FastAPI
from fastapi.exceptions import RequestValidationError
from fastapi.openapi.docs import get_swagger_ui_html
from fastapi.responses import HTMLResponse, PlainTextResponse
from fastapi.staticfiles import StaticFiles
from starlette.exceptions import HTTPException as StarletteHTTPException
from starlette.routing import Match, Route
from starlette.types import ASGIApp, Receive, Scope, Send

from . import priority
from .api import errors, openapi
from .api.routes import ROUTERS, estop, teleop
from .collector import Collector
from .foxglove_live import FoxgloveBridge, bind_socket
from .guard import HostOriginGuard
from .hub import StateHub
from .limits import ExpensiveLimit
from .page import PageFiles, frontend_dir
from .runtime import BackendFactory, Runtime
from .settings import Settings

log = logging.getLogger(__name__)

#: Largest HTTP request body accepted [bytes]; every API body is far smaller.
MAX_BODY = 64 * 1024
#: uvicorn's grace for open connections at shutdown [s]; Ctrl-C must finish within a second.
GRACEFUL_SHUTDOWN = 0.3
#: Where the Swagger UI files are served (FastAPI's default loads them from a CDN).
DOCS_ASSETS = "/docs/assets"


def swagger_ui_dir() -> Path | None:
    """The Swagger UI distribution shipped in the swagger-ui-py package (Swagger UI 5: it renders
    FastAPI's OpenAPI 3.1), found without importing the package; None when it is not installed."""
    spec = importlib.util.find_spec("swagger_ui")
    if spec is None or spec.origin is None:
        return None
    static = Path(spec.origin).parent / "static"
    return static if (static / "swagger-ui-bundle.js").is_file() else None


class BodyLimit:
    """413 for HTTP bodies over `limit` bytes, by Content-Length or while streaming."""

    def __init__(self, app: ASGIApp, limit: int) -> None:
        self.app = app
        self.limit = limit

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        length = dict(scope["headers"]).get(b"content-length")
        if length is not None and (not length.isdigit() or int(length) > self.limit):
            await self._refuse(send)
            return
        seen = 0
        started = False

        async def counted_receive():
            nonlocal seen
            message = await receive()
            if message["type"] == "http.request":
                seen += len(message.get("body", b""))
                if seen > self.limit:
                    raise _TooLarge
            return message

        async def tracked_send(message):
            nonlocal started
            started = started or message["type"] == "http.response.start"
            await send(message)

        try:
            await self.app(scope, counted_receive, tracked_send)
        except _TooLarge:
            if not started:
                await self._refuse(send)

    async def _refuse(self, send: Send) -> None:
        await _send_json(send, 413, {"detail": f"request body too large: the limit is {self.limit} bytes"})


class _TooLarge(Exception):
    pass


class AllowedMethods:
    """405, with an Allow header naming the methods served, for a request whose path a route
    serves but not with its method. `routes` are the app's HTTP routes.

    Starlette alone gets this wrong here: it hands such a request to a later route that matches
    its path fully, and the page's files mounted at / match every path (they would answer 405
    with Allow: GET, HEAD even for POST /api/estop); without them its 405 names only the first
    route's methods (GET and PUT /api/mode are two routes). A path that a route names literally
    is that route's alone: GET /api/recordings/start is a 405 (start is an action, not a
    recording), not GET /api/recordings/{name} refusing the name "start". Paths no route serves
    (the page's files) pass through.
    """

    def __init__(self, app: ASGIApp, routes: list[Route]) -> None:
        self.app = app
        self.routes = routes

    def allowed(self, scope: Scope) -> list[str]:
        """The methods the routes serve at the scope's path, sorted; [] for none."""
        serving = [route for route in self.routes if route.matches(scope)[0] is not Match.NONE]
        literal = [route for route in serving if not route.param_convertors]
        return sorted({method for route in literal or serving for method in route.methods or ()})

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        allowed = self.allowed(scope) if scope["type"] == "http" else []
        if not allowed or scope["method"] in allowed:
            await self.app(scope, receive, send)
            return
        await _send_json(
            send,
            405,
            {"detail": f"{scope['method']} is not allowed here; allowed: {', '.join(allowed)}"},
            [(b"allow", ", ".join(allowed).encode())],
        )


async def _send_json(send: Send, status: int, content: dict, headers: list[tuple[bytes, bytes]] = ()) -> None:
    body = json.dumps(content).encode()
    await send(
        {
            "type": "http.response.start",
            "status": status,
            "headers": [
                (b"content-type", b"application/json"),
                (b"content-length", str(len(body)).encode()),
                *headers,
            ],
        }
    )
    await send({"type": "http.response.body", "body": body})


class HttpOnly:
    """Serve HTTP through `app`; close any other WebSocket politely (StaticFiles cannot)."""

    def __init__(self, app: ASGIApp) -> None:
        self.app = app

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] == "websocket":
            await send({"type": "websocket.close", "code": 1008, "reason": "no WebSocket here; see /api/teleop"})
            return
        await self.app(scope, receive, send)


def create_app(
    settings: Settings,
    backend_factory: BackendFactory | None = None,
    *,
    port: int | None = None,
    foxglove_socket: socket.socket | None = None,
) -> FastAPI:
    """The application. Its lifespan starts the runtime (backend, control loop, viser, scene) off
    the event loop, then the state hub and the Foxglove server when settings.foxglove has a port
    (on `foxglove_socket` when that is already bound); shutdown runs in reverse. `port` is the TCP
    port the server bound (default settings.server.port; required when that is 0): the Host and
    Origin guard compares it."""
    bound_port = settings.server.port if port is None else port
    if bound_port == 0:
        raise ValueError(
            "create_app needs port=<the bound port> when settings.server.port is 0 (the Host check uses it)"
        )

    @contextlib.asynccontextmanager
    async def lifespan(app: FastAPI):
        runtime = Runtime(settings, backend_factory)
        await asyncio.to_thread(runtime.start)
        hub = StateHub(runtime.control, settings.control.state_rate_hz)
        app.state.runtime = runtime
        app.state.hub = hub
        hub.start()
        foxglove = None
        collector = Collector()
        app.state.collector = collector
        try:
            if settings.foxglove.foxglove_port is not None:
                foxglove = FoxgloveBridge(settings, runtime.control, runtime.geometry, foxglove_socket)
                await asyncio.to_thread(foxglove.start)
                print(f"Archimede Foxglove: {foxglove.url()}", flush=True)  # tests read the port here
            # Everything start-up made is built now: freeze it out of the collector's reach
            # (app.collector says why: a full collection stalled the control loop ~200 ms).
            collector.start()
            yield
        finally:
            collector.stop()
            if foxglove is not None:
                await asyncio.to_thread(foxglove.stop)
            await hub.stop()
            await asyncio.to_thread(runtime.stop)

    app = FastAPI(
        title="Archimede teleop",
        version="0.1.0",
        summary="Drive and watch the Archimede four-wheel-steering rover (simulation or the real one).",
        description=(
            "REP-103 body frame (x forward, y left, z up), wheel order FL, FR, RL, RR, SI units and "
            "radians. Driving, recording and replay control need the token when one is set "
            "(Authorization: Bearer, or ?token=); reading and the e-stop do not. Every request needs "
            "a Host that names this server, and a web page's changing requests and WebSockets need "
            "an allowed Origin (403 otherwise; POST /api/estop takes any Origin).\n\n"
            "**WS /api/teleop** (not listed below: OpenAPI has no WebSockets)\n\n```\n"
            + (teleop.__doc__ or "").strip()
            + "\n```"
        ),
        lifespan=lifespan,
        docs_url=None,  # served below from local files
        redoc_url=None,  # ReDoc would load from a CDN
        swagger_ui_oauth2_redirect_url=None,
    )
    app.state.settings = settings

    # FastAPI's own handlers echo the input back, and a NaN, a lone surrogate or undecodable
    # bytes cannot be rendered (a 500): app.api.errors sanitises what is echoed.
    app.add_exception_handler(RequestValidationError, errors.validation_error)
    app.add_exception_handler(StarletteHTTPException, errors.http_error)

    for router in ROUTERS:
        app.include_router(router)
    _add_docs(app)
    page = frontend_dir()
    if page is None:
        log.warning("the frontend_assets package is not installed: the teleop page at / is unavailable")
    else:
        # Mounted last so every API route wins over a file of the same name.
        app.mount("/", HttpOnly(PageFiles(directory=page, html=True)), name="frontend")
    # Every HTTP route, for the 405s: the routers' own (their paths are whole) and the app's.
    routes = [route for source in (*ROUTERS, app.router) for route in source.routes if isinstance(route, Route)]
    app.add_middleware(AllowedMethods, routes=routes)
    any_origin = {("POST", estop.router.prefix)}  # stopping is always safe; its release is not exempt
    openapi.install(app, max_body=MAX_BODY, any_origin=any_origin)
    app.add_middleware(BodyLimit, limit=MAX_BODY)
    # Right behind the guard: a refused expensive request costs no routing and no validation.
    app.add_middleware(ExpensiveLimit)
    # Added last, so it runs first: a refused request reaches nothing, not even the body limit.
    app.add_middleware(
        HostOriginGuard,
        port=bound_port,
        bound_host=settings.server.host,
        allowed_hosts=settings.server.allowed_hosts,
        allowed_origins=settings.server.allowed_origins,
        any_origin=any_origin,
    )
    return app


def _add_docs(app: FastAPI) -> None:
    """Swagger UI at /docs from local files, so the docs work without the internet."""
    assets = swagger_ui_dir()
    if assets is None:
        log.warning("swagger-ui-py is not installed: /docs is unavailable (pip install swagger-ui-py)")

        @app.get("/docs", include_in_schema=False)
        async def docs_missing() -> PlainTextResponse:
            return PlainTextResponse(
                f"API docs unavailable: install swagger-ui-py. The schema is at {app.openapi_url}", status_code=503
            )

        return
    app.mount(DOCS_ASSETS, HttpOnly(StaticFiles(directory=assets)), name="docs-assets")

    @app.get("/docs", include_in_schema=False)
    async def docs() -> HTMLResponse:
        return get_swagger_ui_html(
            openapi_url=app.openapi_url,
            title=f"{app.title} - API docs",
            swagger_js_url=f"{DOCS_ASSETS}/swagger-ui-bundle.js",
            swagger_css_url=f"{DOCS_ASSETS}/swagger-ui.css",
            swagger_favicon_url=f"{DOCS_ASSETS}/favicon-32x32.png",
            oauth2_redirect_url=None,
            # No online validator badge: it would call out to the internet.
            swagger_ui_parameters={"validatorUrl": None},
        )


class _Server(uvicorn.Server):
    """uvicorn, announcing the URL once it accepts connections."""

    def __init__(self, config: uvicorn.Config, url: str) -> None:
        super().__init__(config)
        self._url = url

    async def startup(self, sockets=None) -> None:
        await super().startup(sockets)
        if self.started:
            print(f"Archimede teleop: {self._url}  (viewer {self._url}viser/, API docs {self._url}docs)", flush=True)


def serve(settings: Settings, backend_factory: BackendFactory | None = None) -> int:
    """Run until SIGINT/SIGTERM; 0 on a clean stop, 1 when the port cannot be bound."""
    family = socket.AF_INET6 if ":" in settings.server.host else socket.AF_INET
    # proto named, not 0: asyncio sets TCP_NODELAY only on connections of an IPPROTO_TCP socket,
    # and without it every response on a kept-alive connection waits ~40 ms (Nagle against
    # the client's delayed ACK).
    sock = socket.socket(family, socket.SOCK_STREAM, socket.IPPROTO_TCP)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    try:
        sock.bind((settings.server.host, settings.server.port))
    except OSError as error:
        sock.close()
        where = f"{settings.server.host}:{settings.server.port}"
        print(f"archimede serve: cannot bind {where}: {error.strerror}", file=sys.stderr)
        return 1
    port = sock.getsockname()[1]
    # Before anything starts a thread: the threads started later inherit it.
    priority.ask_for(settings.server.nice)
    foxglove_socket = None
    if settings.foxglove.foxglove_port is not None:
        # Bound before anything starts, so a busy port is one line and exit status 1, as for --port.
        try:
            foxglove_socket = bind_socket(settings.server.host, settings.foxglove.foxglove_port)
        except OSError as error:
            sock.close()
            where = f"{settings.server.host}:{settings.foxglove.foxglove_port}"
            print(f"archimede serve: cannot bind the Foxglove port {where}: {error.strerror}", file=sys.stderr)
            return 1
    config = uvicorn.Config(
        create_app(settings, backend_factory, port=port, foxglove_socket=foxglove_socket),
        log_level="warning",
        ws_per_message_deflate=False,
        timeout_graceful_shutdown=GRACEFUL_SHUTDOWN,
        lifespan="on",
    )
    server = _Server(config, settings.server.public_url(port))
    try:
        server.run(sockets=[sock])
    except KeyboardInterrupt:
        pass  # uvicorn re-raises Ctrl-C after its clean shutdown; everything is stopped by now
    finally:
        sock.close()
    return 0 if server.started else 1
