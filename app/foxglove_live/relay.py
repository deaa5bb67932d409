"""The public Foxglove port: the app's Host/Origin guard, the token, and a WebSocket relay to the
private SDK server (app.foxglove_live.feed) that keeps client publishing for itself.

The SDK's server checks neither Host nor Origin, so it listens on a private loopback port and
this relay, an ASGI app behind app.guard.HostOriginGuard (the very checks of the main port, with
the Foxglove origins added), is what clients reach. It runs in its own uvicorn server on its own
thread, so the main port's event loop never carries Foxglove traffic.

Subprotocols: clients offer `foxglove.websocket.v1` (the published spec) or `foxglove.sdk.v1`;
the SDK 0.30 accepts only the second, with the same messages for everything used here, so the
relay speaks `foxglove.sdk.v1` upstream and echoes what the client chose.

Client -> server: `advertise`, `unadvertise` and binary publish frames go to a CommandSession
(app.foxglove_live.commands), never upstream; the rest (subscribe, unsubscribe) is relayed.
Server -> client: relayed, except that `serverInfo` gains the `clientPublish` capability and the
encodings the command channel takes, which this relay (not the SDK) implements.
"""

from __future__ import annotations

import asyncio
import contextlib
import itertools
import json
import logging
import socket
import threading
import time
from collections.abc import Callable

import uvicorn
import websockets
from starlette.types import Receive, Scope, Send
from starlette.websockets import WebSocket, WebSocketDisconnect
from websockets.asyncio.client import connect

from app.api.driving_client import admit
from app.settings import Settings
from control import ControlLoop

from .commands import ENCODINGS, STATUS_ERROR, STATUS_WARNING, CommandSession

log = logging.getLogger(__name__)

#: Subprotocols a client may offer, in order of preference.
SUBPROTOCOLS = ("foxglove.websocket.v1", "foxglove.sdk.v1")
#: The one the SDK server speaks.
UPSTREAM_SUBPROTOCOL = "foxglove.sdk.v1"
#: Largest client frame [bytes]: subscriptions and Twists are far smaller.
MAX_CLIENT_FRAME = 64 * 1024
#: How long to wait for the SDK server to accept the upstream socket [s].
UPSTREAM_TIMEOUT = 3.0
#: uvicorn's grace for open connections at shutdown [s], as on the main port.
GRACEFUL_SHUTDOWN = 0.3
#: How long start() waits for the relay to accept connections, stop() for its thread [s].
START_TIMEOUT = 10.0
_POLL = 0.01  # [s] between two looks at uvicorn's started flag, inside START_TIMEOUT


class FoxgloveRelay:
    """ASGI app: a Foxglove WebSocket relay to the SDK server on 127.0.0.1:`upstream_port`."""

    def __init__(self, settings: Settings, control: ControlLoop, upstream_port: int) -> None:
        self.settings = settings
        self.control = control
        self.upstream_port = upstream_port
        self._ids = itertools.count(1)

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] == "http":
            body = b"This is a Foxglove WebSocket server: open it from Foxglove (ws://HOST:PORT/).\n"
            await send({"type": "http.response.start", "status": 426, "headers": [(b"content-type", b"text/plain")]})
            await send({"type": "http.response.body", "body": body})
        elif scope["type"] == "websocket":
            await self._session(WebSocket(scope, receive, send))

    async def _session(self, websocket: WebSocket) -> None:
        offered = websocket.scope.get("subprotocols", [])
        chosen = next((p for p in SUBPROTOCOLS if p in offered), None)
        if chosen is None:
            await websocket.close(code=1002, reason=f"offer the subprotocol {SUBPROTOCOLS[0]}")
            return
        admission = admit(self.settings, websocket)
        try:
            upstream = await connect(
                f"ws://127.0.0.1:{self.upstream_port}/",
                subprotocols=[UPSTREAM_SUBPROTOCOL],
                compression=None,
                max_size=None,  # the SDK's own messages, whatever their size
                open_timeout=UPSTREAM_TIMEOUT,
                ping_interval=None,  # loopback: the downstream socket tells us when the client goes
            )
        except (OSError, TimeoutError, websockets.exceptions.WebSocketException) as error:
            log.warning("foxglove relay: upstream connect to 127.0.0.1:%d failed: %s", self.upstream_port, error)
            await websocket.close(code=1011, reason="the Foxglove server is not reachable")
            return
        await websocket.accept(subprotocol=chosen)
        sender = _Sender(websocket)
        session = CommandSession(self.control, f"foxglove:{next(self._ids)}", admission.can_drive, sender.status)
        if admission.notice is not None:
            sender.status(STATUS_WARNING, admission.notice)
        try:
            async with upstream:
                await _pump(websocket, upstream, session, sender)
        finally:
            session.close()


class _Sender:
    """Downstream sends from the two directions' tasks, one at a time."""

    def __init__(self, websocket: WebSocket) -> None:
        self.websocket = websocket
        self.lock = asyncio.Lock()
        self._pending: set[asyncio.Task] = set()

    async def send(self, data: str | bytes) -> None:
        async with self.lock:
            if isinstance(data, bytes):
                await self.websocket.send_bytes(data)
            else:
                await self.websocket.send_text(data)

    def status(self, level: int, message: str) -> None:
        """Queue a protocol `status` message (level 0 info, 1 warning, 2 error)."""
        text = json.dumps({"op": "status", "level": level, "message": message})
        task = asyncio.get_running_loop().create_task(self._send_quietly(text))
        self._pending.add(task)
        task.add_done_callback(self._pending.discard)

    async def _send_quietly(self, text: str) -> None:
        with contextlib.suppress(RuntimeError, WebSocketDisconnect):  # the client has gone
            await self.send(text)


def with_client_publish(text: str) -> str:
    """A `serverInfo` with the clientPublish capability and the command encodings; any other
    message unchanged."""
    try:
        message = json.loads(text)
    except json.JSONDecodeError:
        return text
    if not isinstance(message, dict) or message.get("op") != "serverInfo":
        return text
    capabilities = list(message.get("capabilities") or [])
    if "clientPublish" not in capabilities:
        capabilities.append("clientPublish")
    encodings = list(message.get("supportedEncodings") or [])
    encodings += [e for e in ENCODINGS if e not in encodings]
    return json.dumps({**message, "capabilities": capabilities, "supportedEncodings": encodings})


def parse_frame(text: str) -> tuple[dict | None, str | None]:
    """(the client's text frame as a JSON object, None), or (None, what is wrong with it): a
    bad frame is answered with a status and the connection stays, as for every other."""
    try:
        parsed = json.loads(text)
    except json.JSONDecodeError:
        parsed = None
    except RecursionError:  # the parser's nesting limit: a hostile frame, e.g. '[' * 60000
        return None, "a text frame nests too deeply to be parsed; send one JSON object with an 'op'"
    if not isinstance(parsed, dict):
        return None, "a text frame must be one JSON object with an 'op'"
    return parsed, None


async def _pump(websocket: WebSocket, upstream, session: CommandSession, sender: _Sender) -> None:
    """Relay both ways until either side closes, with client publishing kept for `session`."""

    async def down_to_up() -> None:
        while True:
            message = await websocket.receive()
            if message["type"] == "websocket.disconnect":
                return
            data = message.get("bytes")
            if data is not None:
                session.publish(data)
                continue
            text = message.get("text") or ""
            parsed, problem = parse_frame(text)
            if problem is not None:
                sender.status(STATUS_ERROR, problem)
                continue
            if parsed.get("op") == "advertise":
                session.advertise(parsed)
            elif parsed.get("op") == "unadvertise":
                session.unadvertise(parsed)
            else:
                await upstream.send(text)

    async def up_to_down() -> None:
        with contextlib.suppress(websockets.exceptions.ConnectionClosed):
            async for data in upstream:
                await sender.send(data if isinstance(data, bytes) else with_client_publish(data))

    tasks = {asyncio.create_task(down_to_up()), asyncio.create_task(up_to_down())}
    try:
        await asyncio.wait(tasks, return_when=asyncio.FIRST_COMPLETED)
    finally:
        for task in tasks:
            task.cancel()
        for task in tasks:
            with contextlib.suppress(asyncio.CancelledError, WebSocketDisconnect, RuntimeError, Exception):
                await task
        with contextlib.suppress(RuntimeError, WebSocketDisconnect):
            await websocket.close()


def bind_socket(host: str, port: int) -> socket.socket:
    """A TCP socket bound to host:port (0: a free port), not yet listening; OSError when the
    port cannot be bound."""
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    # IPPROTO_TCP named, so asyncio sets TCP_NODELAY on the connections (see app.server).
    sock = socket.socket(family, socket.SOCK_STREAM, socket.IPPROTO_TCP)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    try:
        sock.bind((host, port))
    except OSError:
        sock.close()
        raise
    return sock


class RelayServer:
    """uvicorn serving `make_app(bound_port)` on `sock` (bind_socket) in its own thread."""

    def __init__(self, make_app: Callable[[int], object], sock: socket.socket) -> None:
        self._make_app = make_app
        self._sock = sock
        self.port: int = sock.getsockname()[1]
        self._server: uvicorn.Server | None = None
        self._thread: threading.Thread | None = None

    def start(self) -> None:
        """Serve; RuntimeError when uvicorn does not start within START_TIMEOUT."""
        sock = self._sock
        config = uvicorn.Config(
            self._make_app(self.port),
            log_level="warning",
            lifespan="off",
            ws_per_message_deflate=False,
            ws_max_size=MAX_CLIENT_FRAME,
            timeout_graceful_shutdown=GRACEFUL_SHUTDOWN,
        )
        self._server = uvicorn.Server(config)
        # Off the main thread uvicorn installs no signal handlers: Ctrl-C stays the main server's.
        self._thread = threading.Thread(target=self._server.run, kwargs={"sockets": [sock]}, name="foxglove-relay", daemon=True)
        self._thread.start()
        end = time.monotonic() + START_TIMEOUT
        while not self._server.started:
            if not self._thread.is_alive() or time.monotonic() > end:
                self.stop()
                raise RuntimeError(f"the Foxglove relay did not start on port {self.port}")
            time.sleep(_POLL)  # poll interval of the readiness loop above

    def stop(self) -> None:
        if self._server is not None:
            self._server.should_exit = True
        if self._thread is not None:
            self._thread.join(START_TIMEOUT)
            self._thread = None
        self._server = None
        self._sock.close()
