"""The emulator's network: a TCP forwarder in front of its WebSocket server that injects faults.

Each fault is modelled where it happens on a real link, because that decides what a client
can still take back with a TCP reset:

- freeze: a partition. Bytes are held as if still unacknowledged in the sender's kernel; on
  resume they are delivered (the measured hazard in STACK_NOTES.md), but a reset from the
  sender during the freeze discards them, as a real SO_LINGER(1, 0) close does.
- delay: latency. Bytes are in flight and arrive `delay` seconds later, even if the sender
  resets meanwhile (the reset travels behind them).
- slow consumer: the rover reads at `bytes_per_s`. The backlog is already acknowledged (it sits
  in the rover's receive buffer), so it is delivered even after a reset; Linux lets a reader
  drain its receive queue after an RST arrives (checked on this machine).
- drop: both connections reset now; restart: the listener closes for a while, then reopens
  on the same port.

For client -> rover bytes the forwarder also finds WebSocket frame boundaries, so the server
can learn when each message left the client (`pop_ingress`) and tests can measure how old a
command was when the rover got it. It also notes how each client connection ended, as its own
socket saw it (`client_endings`): a TCP reset from the client (ECONNRESET) or an orderly close
(end of stream), so tests can check the client reset its socket rather than trust its word.

The forwarder's own resets set SO_LINGER (on, 0 s) on its sockets with its own code, not the
client's helper: the emulator stays independent of the code it tests.
"""

from __future__ import annotations

import asyncio
import collections
import contextlib
import dataclasses
import socket
import struct
import threading
import time

#: Read size per socket read [bytes].
READ_CHUNK = 65536
#: Slice delivered per step when the consumer is slow [bytes].
SLOW_SLICE = 64
#: End of the HTTP upgrade request that precedes WebSocket frames.
_HTTP_END = b"\r\n\r\n"
#: struct linger {l_onoff = 1, l_linger = 0 s}: close() then sends a TCP reset and drops what
#: the kernel still holds.
_LINGER_RESET = struct.pack("ii", 1, 0)


@dataclasses.dataclass(frozen=True)
class ClientEnding:
    """How a client connection ended, as the forwarder's socket saw it.

    t: time.monotonic() [s] when the forwarder saw it; how: "reset" (the client's kernel sent a
    TCP reset: ECONNRESET on read), "eof" (an orderly close: end of stream) or "error <name>"
    (another socket error). Connections the forwarder itself reset are not listed.
    """

    t: float
    how: str


def _reset_on_close(sock: socket.socket) -> None:
    """Make the next close of sock a TCP reset (the forwarder's own, independent of the client)."""
    with contextlib.suppress(OSError):  # already closed: nothing left to discard
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, _LINGER_RESET)


class _FrameClock:
    """Tracks WebSocket frame boundaries in a client byte stream; yields message ingress times."""

    def __init__(self, out: collections.deque[float]) -> None:
        self._out = out
        self._handshake = bytearray()
        self._in_handshake = True
        self._head = bytearray()
        self._remaining = 0
        self._ends_message = False

    def feed(self, data: bytes, t: float) -> None:
        view = memoryview(data)
        if self._in_handshake:
            self._handshake += view
            end = self._handshake.find(_HTTP_END)
            if end < 0:
                return
            view = memoryview(bytes(self._handshake[end + len(_HTTP_END) :]))
            self._handshake = bytearray()
            self._in_handshake = False
        i = 0
        while i < len(view):
            if self._remaining:
                take = min(self._remaining, len(view) - i)
                self._remaining -= take
                i += take
                if not self._remaining and self._ends_message:
                    self._out.append(t)
                continue
            self._head.append(view[i])
            i += 1
            need = self._header_length()
            if need is None or len(self._head) < need:
                continue
            fin, opcode, length = self._parse_head()
            self._head.clear()
            self._ends_message = fin and opcode in (0, 1, 2)
            self._remaining = length
            if not length and self._ends_message:
                self._out.append(t)

    def _header_length(self) -> int | None:
        if len(self._head) < 2:
            return None
        short = self._head[1] & 0x7F
        extra = 2 if short == 126 else 8 if short == 127 else 0
        return 2 + extra + (4 if self._head[1] & 0x80 else 0)

    def _parse_head(self) -> tuple[bool, int, int]:
        fin = bool(self._head[0] & 0x80)
        opcode = self._head[0] & 0x0F
        short = self._head[1] & 0x7F
        if short == 126:
            length = int.from_bytes(self._head[2:4], "big")
        elif short == 127:
            length = int.from_bytes(self._head[2:10], "big")
        else:
            length = short
        return fin, opcode, length


class _Pipe:
    """One direction of one session: held bytes and how the source ended."""

    def __init__(self) -> None:
        self.pending: collections.deque[tuple[float, bytes]] = collections.deque()
        self.wake = asyncio.Event()
        self.source_eof = False
        self.source_reset = False
        self.target_dead = False


class _Session:
    def __init__(self, link: FaultyLink, client: tuple[asyncio.StreamReader, asyncio.StreamWriter]) -> None:
        self.link = link
        self.client_reader, self.client_writer = client
        self.upstream_writer: asyncio.StreamWriter | None = None
        self.up = _Pipe()  # client -> rover
        self.down = _Pipe()  # rover -> client
        self.ingress: collections.deque[float] = collections.deque()
        self._clock = _FrameClock(self.ingress)
        self.tasks: list[asyncio.Task[None]] = []
        self.closed = False

    def wake(self) -> None:
        self.up.wake.set()
        self.down.wake.set()

    async def run(self) -> None:
        try:
            up_reader, up_writer = await asyncio.open_connection("127.0.0.1", self.link.upstream_port)
        except OSError:
            self.kill()
            return
        self.upstream_writer = up_writer
        self.link.sessions[up_writer.get_extra_info("sockname")[1]] = self
        client_pump = self._pump(self.client_reader, self.up, self._clock.feed, self.down, self._client_ended)
        self.tasks = [
            asyncio.create_task(client_pump),
            asyncio.create_task(self._pump(up_reader, self.down, None, self.up, None)),
            asyncio.create_task(self._forward(self.up, up_writer, slow=True)),
            asyncio.create_task(self._forward(self.down, self.client_writer, slow=False)),
        ]
        await asyncio.gather(*self.tasks, return_exceptions=True)
        self.kill()

    def _client_ended(self, how: str) -> None:
        if not self.closed:  # not the forwarder's own reset
            self.link.note_client_ending(ClientEnding(time.monotonic(), how))

    async def _pump(self, reader: asyncio.StreamReader, pipe: _Pipe, observe, reverse: _Pipe, ended) -> None:
        try:
            while True:
                data = await reader.read(READ_CHUNK)
                if not data:
                    pipe.source_eof = True
                    if ended is not None:
                        ended("eof")
                    break
                now = time.monotonic()
                if observe is not None:
                    observe(data, now)
                pipe.pending.append((now, data))
                pipe.wake.set()
        except OSError as error:
            if ended is not None:
                ended("reset" if isinstance(error, ConnectionResetError) else f"error {type(error).__name__}")
            pipe.source_reset = True
            if self.link.frozen:
                # Unacknowledged bytes die with the sender's reset.
                pipe.pending.clear()
            # Nothing can be delivered to an endpoint that reset.
            reverse.target_dead = True
            reverse.pending.clear()
            reverse.wake.set()
        pipe.wake.set()

    async def _forward(self, pipe: _Pipe, writer: asyncio.StreamWriter, slow: bool) -> None:
        try:
            while not pipe.target_dead:
                if not pipe.pending:
                    if pipe.source_eof or pipe.source_reset:
                        break
                    await self._wait(pipe, None)
                    continue
                if self.link.frozen:
                    await self._wait(pipe, None)
                    continue
                due = pipe.pending[0][0] + self.link.delay
                now = time.monotonic()
                if now < due:
                    await self._wait(pipe, due - now)
                    continue
                rate = self.link.slow_bytes_per_s if slow else None
                if rate:
                    ingress, data = pipe.pending.popleft()
                    piece, rest = data[:SLOW_SLICE], data[SLOW_SLICE:]
                    if rest:
                        pipe.pending.appendleft((ingress, rest))
                    writer.write(piece)
                    await writer.drain()
                    await asyncio.sleep(len(piece) / rate)  # the slow reader's pace, not synchronisation
                    continue
                _, data = pipe.pending.popleft()
                writer.write(data)
                await writer.drain()
        except OSError:
            pass
        # The other end learns how the source ended: a reset travels as a reset.
        if pipe.target_dead:
            return
        if pipe.source_reset:
            self._reset_writer(writer)
        else:
            with contextlib.suppress(OSError, RuntimeError):
                if writer.can_write_eof():
                    writer.write_eof()

    async def _wait(self, pipe: _Pipe, timeout: float | None) -> None:
        pipe.wake.clear()
        if timeout is None:
            await pipe.wake.wait()
        else:
            with contextlib.suppress(asyncio.TimeoutError):
                async with asyncio.timeout(timeout):
                    await pipe.wake.wait()

    @staticmethod
    def _reset_writer(writer: asyncio.StreamWriter) -> None:
        sock = writer.get_extra_info("socket")
        if sock is not None:
            _reset_on_close(sock)
        writer.transport.abort()

    def kill(self) -> None:
        """Reset both connections now and forget everything held."""
        if self.closed:
            return
        self.closed = True
        self.up.pending.clear()
        self.down.pending.clear()
        self._reset_writer(self.client_writer)
        if self.upstream_writer is not None:
            self._reset_writer(self.upstream_writer)
            self.link.sessions.pop(self.upstream_writer.get_extra_info("sockname")[1], None)
        for task in self.tasks:
            task.cancel()


class FaultyLink:
    """Listens on host:port and forwards each connection to 127.0.0.1:upstream_port."""

    def __init__(self, upstream_port: int, host: str = "127.0.0.1", port: int = 0) -> None:
        self.upstream_port = upstream_port
        self.host = host
        self.port = port
        self.frozen = False
        self.delay = 0.0
        self.slow_bytes_per_s: float | None = None
        #: upstream local port (what the WebSocket server sees as the peer port) -> session
        self.sessions: dict[int, _Session] = {}
        self._server: asyncio.Server | None = None
        self._all: set[_Session] = set()
        self._handlers: set[asyncio.Task[None]] = set()
        self._endings: list[ClientEnding] = []
        self._endings_lock = threading.Lock()  # noted on the emulator's loop, read from any thread

    async def start(self) -> int:
        self._server = await asyncio.start_server(self._accept, self.host, self.port, reuse_address=True)
        self.port = self._server.sockets[0].getsockname()[1]
        return self.port

    async def _accept(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        session = _Session(self, (reader, writer))
        self._all.add(session)
        try:
            await session.run()
        finally:
            self._all.discard(session)

    def _changed(self) -> None:
        for session in self._all:
            session.wake()

    def set_frozen(self, frozen: bool) -> None:
        self.frozen = frozen
        self._changed()

    def set_delay(self, seconds: float) -> None:
        if not seconds >= 0:
            raise ValueError(f"delay must be >= 0 s, got {seconds}")
        self.delay = float(seconds)
        self._changed()

    def set_slow(self, bytes_per_s: float | None) -> None:
        if bytes_per_s is not None and not bytes_per_s > 0:
            raise ValueError(f"slow consumer rate must be > 0 bytes/s or None, got {bytes_per_s}")
        self.slow_bytes_per_s = bytes_per_s
        self._changed()

    def note_client_ending(self, ending: ClientEnding) -> None:
        with self._endings_lock:
            self._endings.append(ending)

    def client_endings(self) -> list[ClientEnding]:
        """How each client connection so far ended (the ones the forwarder reset left out), oldest
        first. Safe to call from any thread."""
        with self._endings_lock:
            return list(self._endings)

    def pop_ingress(self, peer_port: int) -> float | None:
        """When the oldest not-yet-claimed message of that connection left the client."""
        session = self.sessions.get(peer_port)
        if session is None or not session.ingress:
            return None
        return session.ingress.popleft()

    def drop(self) -> None:
        """Reset every connection now."""
        for session in list(self._all):
            session.kill()

    async def restart(self, down_for: float) -> None:
        """Stop listening and reset everything; listen again on the same port after down_for [s]."""
        await self.close()
        await asyncio.sleep(down_for)  # the outage itself, not synchronisation
        self._server = await asyncio.start_server(self._accept, self.host, self.port, reuse_address=True)

    @property
    def listening(self) -> bool:
        return self._server is not None and self._server.is_serving()

    async def close(self) -> None:
        if self._server is not None:
            self._server.close()
            self.drop()
            with contextlib.suppress(Exception):
                async with asyncio.timeout(1.0):
                    await self._server.wait_closed()
            self._server = None
        self.drop()
