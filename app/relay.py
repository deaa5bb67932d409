"""The viser client on the public port: its page at /viser/ and a WebSocket relay to the private
loopback viser server.

viser runs its own HTTP+WebSocket server on its own thread and cannot be mounted, so FastAPI
serves viser's single-file client (viser/client/build/index.html) and relays the socket both
ways. The client builds its socket URL from the page URL, so it connects back through here.
The relay passes the client's `viser-v<version>` subprotocol upstream and echoes the one viser
selects, or viser closes with 1002 "version mismatch".

When a token is set, the viewer needs it too (viser tabs can drive): open /viser/?token=T once;
the page sets an HttpOnly cookie that the socket handshake carries. Host and Origin are checked
before any of this (app.guard): the viewer's panel drives, so a page from another origin cannot
open the relay.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
from pathlib import Path

import viser
import websockets
from fastapi import APIRouter, Request, WebSocket, status
from fastapi.responses import PlainTextResponse, RedirectResponse, Response
from starlette.concurrency import run_in_threadpool
from starlette.websockets import WebSocketDisconnect
from websockets.asyncio.client import connect

from .api.deps import bearer, token_problem
from .encoded_files import EncodedFiles
from .viser_private import RELAY_HEADER

log = logging.getLogger(__name__)

#: The viser client page (one self-contained file).
CLIENT_PAGE = Path(viser.__file__).parent / "client" / "build" / "index.html"
#: Largest viser message accepted from the upstream server [bytes] (viser's own limit).
MAX_MESSAGE = 50 * 1024 * 1024
#: How long to wait for the private viser server to accept the upstream socket [s].
UPSTREAM_TIMEOUT = 3.0
TOKEN_COOKIE = "archimede_token"
#: The client page, gzip-compressed for browsers that take it, revalidated by its ETag (its URL
#: has no content hash, so it may not be cached without asking).
CLIENT_FILES = EncodedFiles()

router = APIRouter(tags=["viser"])


def _viser_upstream(request_or_socket: Request | WebSocket) -> tuple[int, str] | None:
    """(private viser port, relay secret), or None while viser is not running."""
    runtime = getattr(request_or_socket.app.state, "runtime", None)
    if runtime is None or runtime.viser_port is None or runtime.viser_secret is None:
        return None
    return runtime.viser_port, runtime.viser_secret


def _provided_token(request_or_socket: Request | WebSocket) -> str | None:
    return (
        bearer(request_or_socket.headers.get("authorization"))
        or request_or_socket.query_params.get("token")
        or request_or_socket.cookies.get(TOKEN_COOKIE)
    )


@router.get("/viser", include_in_schema=False)
async def viser_redirect(request: Request) -> RedirectResponse:
    query = request.url.query
    return RedirectResponse("/viser/" + (f"?{query}" if query else ""), status_code=status.HTTP_307_TEMPORARY_REDIRECT)


@router.get("/viser/", include_in_schema=False)
async def viser_page(request: Request) -> Response:
    provided = _provided_token(request)
    problem = token_problem(request.app.state.settings, provided)
    if problem is not None:
        code, message = problem
        return PlainTextResponse(f"{message} (open /viser/?token=<token>)", status_code=code)
    # Off the event loop: the first request reads and compresses 0.8 MB.
    response = await run_in_threadpool(
        CLIENT_FILES.response, CLIENT_PAGE, request.headers, media_type="text/html", cache_control="no-cache"
    )
    if provided is not None and request.app.state.settings.server.token_value is not None:
        response.set_cookie(TOKEN_COOKIE, provided, httponly=True, samesite="strict", path="/viser")
    return response


@router.websocket("/viser")
@router.websocket("/viser/")
async def viser_socket(websocket: WebSocket) -> None:
    if token_problem(websocket.app.state.settings, _provided_token(websocket)) is not None:
        await websocket.close(code=status.WS_1008_POLICY_VIOLATION, reason="the viewer needs the token")
        return
    upstream_address = _viser_upstream(websocket)
    offered = [p for p in websocket.scope.get("subprotocols", []) if p.startswith("viser-v")]
    if upstream_address is None:
        await websocket.close(code=status.WS_1011_INTERNAL_ERROR, reason="viser is not running")
        return
    port, secret = upstream_address
    try:
        upstream = await connect(
            f"ws://127.0.0.1:{port}/",
            additional_headers={RELAY_HEADER: secret},
            subprotocols=offered or None,
            compression=None,
            max_size=MAX_MESSAGE,
            open_timeout=UPSTREAM_TIMEOUT,
            ping_interval=None,  # loopback: the downstream socket tells us when the tab goes
        )
    except (OSError, TimeoutError, websockets.exceptions.WebSocketException) as error:
        log.warning("viser relay: upstream connect to 127.0.0.1:%d failed: %s", port, error)
        await websocket.close(code=status.WS_1011_INTERNAL_ERROR, reason="viser is not reachable")
        return
    await websocket.accept(subprotocol=upstream.subprotocol)
    async with upstream:
        await _pump(websocket, upstream)


async def _pump(websocket: WebSocket, upstream) -> None:
    """Copy frames both ways until either side closes, then close the other with its code."""

    async def down_to_up() -> tuple[int, str]:
        while True:
            message = await websocket.receive()
            if message["type"] == "websocket.disconnect":
                return message.get("code", 1000), message.get("reason") or ""
            data = message.get("bytes")
            await upstream.send(data if data is not None else message.get("text", ""))

    async def up_to_down() -> tuple[int, str]:
        try:
            async for data in upstream:
                if isinstance(data, bytes):
                    await websocket.send_bytes(data)
                else:
                    await websocket.send_text(data)
        except websockets.exceptions.ConnectionClosed:
            pass
        return upstream.close_code or 1000, upstream.close_reason or ""

    tasks = {asyncio.create_task(down_to_up()), asyncio.create_task(up_to_down())}
    done: set[asyncio.Task] = set()
    try:
        done, _ = await asyncio.wait(tasks, return_when=asyncio.FIRST_COMPLETED)
    finally:
        for task in tasks:
            task.cancel()
        for task in tasks:
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await task
    code, reason = 1000, ""
    for task in done:
        if not task.cancelled() and task.exception() is None:
            code, reason = task.result()
            break
    # 1005/1006 are reserved for "no code" and may not be sent in a close frame.
    code = 1000 if code in (1005, 1006) else code
    with contextlib.suppress(RuntimeError, WebSocketDisconnect, websockets.exceptions.WebSocketException):
        await upstream.close(code, reason)
    with contextlib.suppress(RuntimeError, WebSocketDisconnect):
        await websocket.close(code, reason)
