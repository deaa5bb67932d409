"""Fan-out of the state stream to the teleop WebSocket clients, on the server's event loop.

One task snapshots the control loop, serialises the state once and offers the text to every
client. A client keeps only the newest state (a slow client skips frames instead of queueing
them); error and hello frames queue and arrive exactly once. Every client gets a state each
state_rate_hz period. The control loop also wakes the hub after a tick that picked up a new
drive request, and the hub sends that state at once to the lease holder, so the driver sees its
command without waiting for the next period; a state with news for everyone (a new e-stop, its
release, another phase) goes to every client at once. The lease holder is offered each state
first: its sender then runs before the viewers' on the loop, and the driver's echo does not wait
for 100 viewers' sends. (Sending the driver's echoes to every viewer too, at the driver's 50 Hz,
was 40 % more sends on the event loop, and an e-stop's request waited behind them.)
"""

from __future__ import annotations

import asyncio
import collections
import contextlib
import itertools
import json
import logging

from control import ControlLoop

from .serialize import StateFrames

log = logging.getLogger(__name__)

#: Frames that may wait for one client before it counts as unresponsive.
MAX_QUEUED = 64


class ClientOverflow(RuntimeError):
    """A client stopped reading its queued frames."""


class TeleopClient:
    """One teleop WebSocket: its lease name, whether its token allows driving, its outbox."""

    def __init__(self, client_id: str, can_drive: bool) -> None:
        self.id = client_id
        self.can_drive = can_drive
        self.controlling = False  # took control explicitly (and has not released or lost it)
        self._queue: collections.deque[str] = collections.deque()
        self._state: str | None = None
        self._ready = asyncio.Event()

    def offer_state(self, text: str) -> None:
        self._state = text
        self._ready.set()

    def push(self, message: dict) -> None:
        if len(self._queue) >= MAX_QUEUED:
            raise ClientOverflow(f"client {self.id} has {MAX_QUEUED} unread frames")
        self._queue.append(json.dumps(message, allow_nan=False))
        self._ready.set()

    def error(self, message: str) -> None:
        self.push({"type": "error", "message": message})

    async def frames(self) -> list[str]:
        """Wait for something to send: queued frames first, then the newest state."""
        await self._ready.wait()
        self._ready.clear()
        out = list(self._queue)
        self._queue.clear()
        if self._state is not None:
            out.append(self._state)
            self._state = None
        return out


class StateHub:
    def __init__(self, control: ControlLoop, rate_hz: float) -> None:
        self._control = control
        self._period = 1.0 / rate_hz
        self._frames = StateFrames()
        self._clients: dict[str, TeleopClient] = {}
        self._ids = itertools.count(1)
        self._wake: asyncio.Event | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._task: asyncio.Task | None = None
        # (estop, estop_generation, phase) of the last state offered to every client.
        self._shown: tuple | None = None

    def start(self) -> None:
        """Start broadcasting (call on the event loop)."""
        self._loop = asyncio.get_running_loop()
        self._wake = asyncio.Event()
        self._control.add_listener(self._wake_threadsafe)
        self._task = asyncio.create_task(self._run(), name="state-hub")

    async def stop(self) -> None:
        self._control.remove_listener(self._wake_threadsafe)
        if self._task is not None:
            self._task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._task
            self._task = None

    def connect(self, can_drive: bool) -> TeleopClient:
        client = TeleopClient(f"ws:{next(self._ids)}", can_drive)
        self._clients[client.id] = client
        return client

    def disconnect(self, client: TeleopClient) -> None:
        self._clients.pop(client.id, None)

    def __len__(self) -> int:
        return len(self._clients)

    def _wake_threadsafe(self) -> None:
        # Called from the control thread; the loop may already be closing at shutdown.
        with contextlib.suppress(RuntimeError):
            self._loop.call_soon_threadsafe(self._wake.set)

    async def _run(self) -> None:
        loop = asyncio.get_running_loop()
        wake = self._wake
        self._broadcast(everyone=True)
        next_everyone = loop.time() + self._period
        while True:
            if not wake.is_set():
                # A timer that sets the same event, not wait_for(): that made a task and a
                # timeout per frame.
                timer = loop.call_at(next_everyone, wake.set)
                try:
                    await wake.wait()
                finally:
                    timer.cancel()
            wake.clear()
            everyone = loop.time() >= next_everyone
            if self._broadcast(everyone) or everyone:
                next_everyone = loop.time() + self._period

    def _broadcast(self, everyone: bool) -> bool:
        """Offer the newest state to the lease holder, and to every client when `everyone` or
        when the state has news for all (_news); True when every client was offered it."""
        if not self._clients:
            return everyone
        state = self._control.snapshot()
        news = self._news(state)
        try:
            text = self._frames.frame(state)
        except ValueError:  # a non-finite value slipped into the state: skip the frame
            log.exception("state frame could not be serialised")
            return False
        clients = list(self._clients.values())
        for client in clients:
            if client.controlling:
                client.offer_state(text)
        if everyone or news:
            for client in clients:
                if not client.controlling:
                    client.offer_state(text)
            self._shown = (state.estop, state.estop_generation, state.phase)
        return everyone or news

    def _news(self, state) -> bool:
        """The state changes what every viewer must see now: the e-stop latched, a new press or
        a release, or another phase (a fault, a re-steer), since the last state all were sent."""
        return (state.estop, state.estop_generation, state.phase) != self._shown
