"""A small asyncio rosbridge v2 client: one WebSocket, JSON ops, no hidden queues.

Written for the rover link instead of roslibpy (STACK_NOTES.md): nothing published while the
link is down is kept for later, `status` messages from the server reach the caller, and a lost
link is aborted with a TCP reset so the kernel discards whatever it still holds.

All methods run on the event loop that opened the connection; nothing here blocks it.
Times are time.monotonic() seconds.
"""

from __future__ import annotations

import asyncio
import collections
import dataclasses
import json
import logging
import socket
import struct
import time
import urllib.parse
from collections.abc import Callable
from typing import Any

from websockets.asyncio.client import ClientConnection, connect
from websockets.exceptions import ConnectionClosed

LOG = logging.getLogger(__name__)

#: Bytes the WebSocket layer may buffer in user space before `send` waits; small on purpose
#: so motion never piles up above the kernel.
WRITE_LIMIT_BYTES = 4096
#: Incoming messages held by the WebSocket layer before it stops reading the socket.
MAX_INCOMING_QUEUE = 64
#: Unanswered pings kept for round-trip bookkeeping; none is sent beyond this.
MAX_OUTSTANDING_PINGS = 64
#: Graceful close handshake budget before falling back to a reset [s].
CLOSE_TIMEOUT_S = 0.5

PublishHandler = Callable[[Any, float], None]


class RosbridgeError(Exception):
    """The rosbridge server refused something or the connection failed."""


class ServiceCallError(RosbridgeError):
    """A call_service answered result=false, timed out, or the link closed first."""


@dataclasses.dataclass(frozen=True)
class ServerStatus:
    """A rosbridge `status` message: level (error/warning/info), text, the op id it refers to."""

    level: str
    msg: str
    id: str | None
    received: float


def _encode(message: dict[str, Any]) -> str:
    # allow_nan=False: a NaN must never leave as a command; the caller gets a ValueError.
    return json.dumps(message, allow_nan=False, separators=(",", ":"))


def _split_url(url: str) -> tuple[str, int]:
    parts = urllib.parse.urlsplit(url)
    if parts.scheme not in ("ws", "wss") or not parts.hostname:
        raise ValueError(f"rosbridge url {url!r} must look like ws://HOST:9090")
    return parts.hostname, parts.port or (443 if parts.scheme == "wss" else 80)


def reset_socket(sock: Any) -> None:
    """Make the next close of sock a TCP reset (SO_LINGER on, 0 s): the kernel drops its buffer."""
    try:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, struct.pack("ii", 1, 0))
    except OSError:
        pass  # already closed: nothing left to discard


class RosbridgeConnection:
    """One open rosbridge connection. Create with `await RosbridgeConnection.open(url, ...)`.

    on_status(ServerStatus) sees every `status` op; on_bad_message(text, reason) sees every
    incoming frame that is not a rosbridge op we understand; both are public attributes and
    may be replaced after opening. Subscription handlers get (msg, received_monotonic) and run
    on the loop; a handler's exception is logged and counted in handler_errors.
    """

    def __init__(
        self,
        ws: ClientConnection,
        *,
        on_status: Callable[[ServerStatus], None] | None = None,
        on_bad_message: Callable[[str, str], None] | None = None,
    ) -> None:
        self._ws = ws
        self.on_status = on_status
        self.on_bad_message = on_bad_message
        self._handlers: dict[str, PublishHandler] = {}
        self._calls: dict[str, asyncio.Future[dict[str, Any]]] = {}
        self._call_counter = 0
        self._pings: collections.deque[tuple[float, asyncio.Future[float]]] = collections.deque()
        self.last_rtt: float | None = None
        #: send time of the newest ping whose pong came back: everything sent before it arrived.
        self.confirmed_sent_before: float | None = None
        self.handler_errors = 0
        self.closed = asyncio.Event()
        self.close_reason = ""
        self._reader = asyncio.get_running_loop().create_task(self._read_loop(), name="rosbridge-reader")

    @classmethod
    async def open(
        cls,
        url: str,
        *,
        timeout: float = 2.0,
        send_buffer_bytes: int = 8192,
        max_message_bytes: int = 1 << 20,
        on_status: Callable[[ServerStatus], None] | None = None,
        on_bad_message: Callable[[str, str], None] | None = None,
    ) -> RosbridgeConnection:
        """Connect (TCP + WebSocket handshake within timeout [s]) with a small send buffer."""
        host, port = _split_url(url)
        loop = asyncio.get_running_loop()

        async def _connect() -> ClientConnection:
            infos = await loop.getaddrinfo(host, port, type=socket.SOCK_STREAM)
            if not infos:
                raise RosbridgeError(f"cannot resolve {host}")
            family, kind, proto, _, address = infos[0]
            sock = socket.socket(family, kind, proto)
            try:
                # A small SO_SNDBUF bounds how many commands the kernel can hold back on a
                # stalled link; a reset discards them.
                sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, send_buffer_bytes)
                sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
                sock.setblocking(False)
                await loop.sock_connect(sock, address)
                return await connect(
                    url,
                    sock=sock,
                    proxy=None,
                    compression=None,
                    open_timeout=None,
                    ping_interval=None,
                    close_timeout=CLOSE_TIMEOUT_S,
                    max_size=max_message_bytes,
                    max_queue=MAX_INCOMING_QUEUE,
                    write_limit=WRITE_LIMIT_BYTES,
                )
            except BaseException:
                reset_socket(sock)
                sock.close()
                raise

        try:
            async with asyncio.timeout(timeout):
                ws = await _connect()
        except TimeoutError:
            raise RosbridgeError(f"no rosbridge handshake from {url} within {timeout:.1f} s") from None
        except (OSError, ValueError) as exc:
            raise RosbridgeError(f"cannot connect to {url}: {exc}") from None
        except Exception as exc:  # websockets' handshake errors (InvalidStatus, InvalidMessage, ...)
            raise RosbridgeError(f"rosbridge handshake with {url} failed: {exc}") from None
        return cls(ws, on_status=on_status, on_bad_message=on_bad_message)

    # ---- sending -------------------------------------------------------------------------

    async def _send(self, message: dict[str, Any]) -> None:
        try:
            await self._ws.send(_encode(message))
        except ConnectionClosed as exc:
            raise RosbridgeError(f"link closed: {exc}") from None

    def buffered_bytes(self) -> int:
        """Bytes written but still in user space (the kernel refused them so far)."""
        transport = self._ws.transport
        return 0 if transport is None or transport.is_closing() else transport.get_write_buffer_size()

    async def advertise(self, topic: str, type_name: str) -> None:
        await self._send({"op": "advertise", "id": f"advertise:{topic}", "topic": topic, "type": type_name})

    async def unadvertise(self, topic: str) -> None:
        await self._send({"op": "unadvertise", "id": f"advertise:{topic}", "topic": topic})

    async def publish(self, topic: str, msg: dict[str, Any]) -> None:
        # A constant id per topic lets a server's error status name the topic that failed.
        await self._send({"op": "publish", "id": f"publish:{topic}", "topic": topic, "msg": msg})

    async def subscribe(
        self,
        topic: str,
        type_name: str | None,
        handler: PublishHandler,
        *,
        throttle_rate_ms: int = 0,
        queue_length: int = 0,
    ) -> None:
        self._handlers[topic] = handler
        message: dict[str, Any] = {
            "op": "subscribe",
            "id": f"subscribe:{topic}",
            "topic": topic,
            "throttle_rate": int(throttle_rate_ms),
            "queue_length": int(queue_length),
        }
        if type_name is not None:
            message["type"] = type_name
        await self._send(message)

    async def unsubscribe(self, topic: str) -> None:
        self._handlers.pop(topic, None)
        await self._send({"op": "unsubscribe", "id": f"subscribe:{topic}", "topic": topic})

    async def call_service(
        self, service: str, args: dict[str, Any], *, type_name: str | None = None, timeout: float = 2.0
    ) -> dict[str, Any]:
        """call_service and wait for its service_response; returns `values`.

        Raises ServiceCallError when the server answers result=false, on timeout [s], or when
        the link closes first.
        """
        self._call_counter += 1
        call_id = f"call_service:{service}:{self._call_counter}"
        future: asyncio.Future[dict[str, Any]] = asyncio.get_running_loop().create_future()
        self._calls[call_id] = future
        message: dict[str, Any] = {"op": "call_service", "id": call_id, "service": service, "args": args}
        if type_name is not None:
            message["type"] = type_name
        try:
            await self._send(message)
            async with asyncio.timeout(timeout):
                return await future
        except TimeoutError:
            raise ServiceCallError(f"{service}: no response within {timeout:.1f} s") from None
        except RosbridgeError as exc:
            raise ServiceCallError(f"{service}: {exc}") from None
        finally:
            self._calls.pop(call_id, None)

    async def ping(self) -> None:
        """Send a WebSocket ping; its pong confirms that everything sent before it arrived.

        With MAX_OUTSTANDING_PINGS unanswered, no new ping is sent: the oldest one already
        measures the silence, and forgetting it would hide how long the silence lasts.
        """
        if len(self._pings) >= MAX_OUTSTANDING_PINGS:
            return
        sent = time.monotonic()
        try:
            waiter = await self._ws.ping()
        except ConnectionClosed:
            return
        self._pings.append((sent, waiter))
        waiter.add_done_callback(lambda fut, sent=sent: self._pong(sent, fut))

    def _pong(self, sent: float, fut: asyncio.Future[float]) -> None:
        if fut.cancelled() or fut.exception() is not None:
            return
        now = time.monotonic()
        if self.confirmed_sent_before is None or sent > self.confirmed_sent_before:
            self.confirmed_sent_before = sent
            self.last_rtt = now - sent
        while self._pings and self._pings[0][0] <= sent:
            self._pings.popleft()

    def oldest_unanswered_ping_age(self, now: float) -> float:
        """How long the oldest unanswered ping has waited [s] (0 when none is waiting)."""
        return now - self._pings[0][0] if self._pings else 0.0

    # ---- receiving -----------------------------------------------------------------------

    async def _read_loop(self) -> None:
        try:
            async for raw in self._ws:
                self._dispatch(raw, time.monotonic())
            self.close_reason = self._describe_close()
        except ConnectionClosed:
            self.close_reason = self._describe_close()
        except Exception as exc:  # a transport error surfaces here; the connection is gone
            self.close_reason = f"connection error: {exc!r}"
        finally:
            for future in self._calls.values():
                if not future.done():
                    future.set_exception(RosbridgeError(self.close_reason or "link closed"))
            self.closed.set()

    def _describe_close(self) -> str:
        exc = self._ws.protocol.close_exc
        if getattr(exc, "rcvd", None) is not None:
            return f"server closed the WebSocket (code {exc.rcvd.code} {exc.rcvd.reason!r})"
        cause = f": {exc.__cause__!r}" if exc is not None and exc.__cause__ is not None else ""
        return f"connection lost (no close frame){cause}"

    def _bad(self, text: str, reason: str) -> None:
        if self.on_bad_message is not None:
            self.on_bad_message(text[:200], reason)

    def _dispatch(self, raw: str | bytes, received: float) -> None:
        if isinstance(raw, bytes):
            self._bad(repr(raw[:64]), "binary frame (this client only speaks JSON text)")
            return
        try:
            message = json.loads(raw)
        except ValueError as exc:
            self._bad(raw, f"not JSON: {exc}")
            return
        if not isinstance(message, dict) or not isinstance(message.get("op"), str):
            self._bad(raw, "not a rosbridge op (no 'op' string)")
            return
        op = message["op"]
        if op == "publish":
            handler = self._handlers.get(message.get("topic"))  # type: ignore[arg-type]
            if handler is None:
                self._bad(raw, f"publish on a topic we did not subscribe: {message.get('topic')!r}")
                return
            try:
                handler(message.get("msg"), received)
            except Exception:
                self.handler_errors += 1
                LOG.exception("handler for %s failed", message.get("topic"))
        elif op == "service_response":
            future = self._calls.get(message.get("id"))  # type: ignore[arg-type]
            if future is None or future.done():
                return  # a late answer to a call we gave up on
            if message.get("result") is False:
                future.set_exception(ServiceCallError(f"{message.get('service')}: {message.get('values')!r}"))
            elif isinstance(message.get("values"), dict):
                future.set_result(message["values"])
            else:
                future.set_exception(ServiceCallError(f"malformed service_response values: {message!r}"[:200]))
        elif op == "status":
            if self.on_status is not None:
                self.on_status(
                    ServerStatus(
                        level=str(message.get("level", "")),
                        msg=str(message.get("msg", "")),
                        id=message.get("id") if isinstance(message.get("id"), str) else None,
                        received=received,
                    )
                )
        else:
            self._bad(raw, f"unexpected op {op!r}")

    # ---- ending --------------------------------------------------------------------------

    def abort(self) -> None:
        """Reset the TCP connection now: no close handshake, the kernel drops unsent bytes."""
        transport = self._ws.transport
        if transport is not None:
            sock = transport.get_extra_info("socket")
            if sock is not None:
                reset_socket(sock)
            transport.abort()
        self.close_reason = self.close_reason or "aborted by the client"

    async def close(self) -> None:
        """Close gracefully, falling back to a reset after CLOSE_TIMEOUT_S."""
        try:
            async with asyncio.timeout(CLOSE_TIMEOUT_S):
                await self._ws.close()
        except (TimeoutError, OSError, ConnectionClosed):
            self.abort()
        await self.wait_closed()

    async def wait_closed(self) -> None:
        await self.closed.wait()
        if not self._reader.done():
            self._reader.cancel()
