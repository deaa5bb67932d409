"""The Foxglove subscriber of `archimede bench latency`: one client of the live Foxglove server
(`archimede serve --foxglove-port`), written from the protocol's published spec (subprotocol
foxglove.websocket.v1: serverInfo and advertise as JSON, then a `subscribe` to every advertised
channel; message data as binary frames, opcode 0x01), that reads and counts everything it is
sent and decodes nothing. It stands for Foxglove's app watching every panel at once, so the
`foxglove` case measures what a watcher costs the control loop.
"""

from __future__ import annotations

import asyncio
import contextlib
import json

import websockets
from websockets.asyncio.client import connect

SUBPROTOCOL = "foxglove.websocket.v1"
#: How long the connection, the advertisement and the first message may take [s].
WARMUP_TIMEOUT = 30.0


class FoxgloveSubscriber:
    """`async with FoxgloveSubscriber(port)`: connected, subscribed to every channel and already
    receiving; `messages` and `bytes` count the binary message frames since reset()."""

    def __init__(self, port: int) -> None:
        self.url = f"ws://127.0.0.1:{port}/"
        self.channels = 0
        self.messages = 0
        self.bytes = 0
        self._ws = None
        self._task: asyncio.Task | None = None
        self._first = asyncio.Event()

    def reset(self) -> None:
        self.messages = self.bytes = 0

    async def __aenter__(self) -> FoxgloveSubscriber:
        self._ws = await connect(self.url, subprotocols=[SUBPROTOCOL], max_size=None, open_timeout=WARMUP_TIMEOUT)
        async with asyncio.timeout(WARMUP_TIMEOUT):
            channels: list[dict] = []
            while not channels:
                message = json.loads(await self._ws.recv())
                if message.get("op") == "advertise":
                    channels = message["channels"]
            subscriptions = [{"id": i, "channelId": channel["id"]} for i, channel in enumerate(channels, start=1)]
            await self._ws.send(json.dumps({"op": "subscribe", "subscriptions": subscriptions}))
            self.channels = len(channels)
            self._task = asyncio.create_task(self._drain())
            await self._first.wait()
        return self

    async def _drain(self) -> None:
        with contextlib.suppress(websockets.exceptions.ConnectionClosed):
            async for frame in self._ws:
                if isinstance(frame, bytes) and frame[:1] == b"\x01":
                    self.messages += 1
                    self.bytes += len(frame)
                    self._first.set()

    async def __aexit__(self, *exc) -> None:
        if self._task is not None:
            self._task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._task
        if self._ws is not None:
            await self._ws.close()
