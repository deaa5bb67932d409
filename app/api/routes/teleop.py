"""WS /api/teleop: hold-to-drive input in, the state stream out.

Client -> server (JSON text frames of at most 4096 bytes, MAX_TELEOP_FRAME):
    {"type": "take_control"}                 take the lease (needs the token); repeat to renew it
    {"type": "drive", "vx": .., "vy": .., "wz": ..}   [m/s, m/s, rad/s], >= 10 Hz while held;
                                             each holds for the watchdog period (0.3 s)
    {"type": "release_control"}
    {"type": "mode", "mode": "..", "policy": "paper"|"twist" (optional)}
    {"type": "estop"}                        any client, no token needed
    {"type": "estop_release", "generation": N}   N: the state's estop_generation the operator saw
                                             (required); a later press stays latched (error)
    {"type": "arm"}
Server -> client:
    {"type": "hello", "client_id": "ws:N", "can_drive": bool, "token_required": bool,
     "watchdog_s", "lease_timeout_s", "state_rate_hz", "max_frame_bytes"}   once, first
    {"type": "state", ...}                   GET /api/state's content, at >= state_rate_hz, and
                                             right after a tick that picked up a new drive frame
    {"type": "error", "message": ".."}       for every refused or malformed frame (an arm the
                                             backend refuses: its reason)

Any frame from the lease holder counts against the lease's silence timeout (lease_timeout_s,
1 s). A client that took control and lost it to silence re-takes it with its next drive frame
if nobody else has it; losing it to another client needs a new take_control. Closing the socket
releases the lease, and the rover decelerates. A handshake from a web page of another origin
(or under a foreign Host) is refused with 403 before it gets here (app.guard).
"""

from __future__ import annotations

import asyncio
import contextlib
import logging

from fastapi import APIRouter, WebSocket
from pydantic import TypeAdapter, ValidationError
from starlette.websockets import WebSocketDisconnect

from app.api.driving_client import DrivingClient, admit
from app.api.models import (
    MAX_TELEOP_FRAME,
    TELEOP_TYPES,
    ArmMsg,
    DriveMsg,
    EStopMsg,
    EStopReleaseMsg,
    ModeMsg,
    ReleaseControlMsg,
    TakeControlMsg,
    TeleopMsg,
)
from app.hub import ClientOverflow, TeleopClient
from backend.interface import ArmRefused
from control import EStopLatched
from control.lease import LeaseError

log = logging.getLogger(__name__)

router = APIRouter(prefix="/api", tags=["teleop"])

_MESSAGES = TypeAdapter(TeleopMsg)


def describe(error: ValidationError) -> str:
    """One line naming what is wrong with a frame."""
    parts = []
    for item in error.errors()[:3]:
        kind, loc = item["type"], [str(p) for p in item["loc"]]
        if kind == "json_invalid":
            return f"malformed JSON: {item['msg']}; send one JSON object per frame"
        if kind == "union_tag_not_found":
            return f"missing 'type'; expected one of {', '.join(TELEOP_TYPES)}"
        if kind == "union_tag_invalid":
            got = item.get("ctx", {}).get("tag", "?")
            return f"unknown message type {got!r}; expected one of {', '.join(TELEOP_TYPES)}"
        if kind == "dict_type" and not loc:
            return "a frame must be a JSON object with a 'type'"
        field = ".".join(loc[1:]) or "frame"
        shown = f" (got {item['input']!r})" if "input" in item and kind != "missing" else ""
        parts.append(f"{field}: {item['msg']}{shown}")
    tag = error.errors()[0]["loc"][0] if error.errors() and error.errors()[0]["loc"] else "frame"
    return f"invalid {tag!r} message: " + "; ".join(parts)


async def handle(client: TeleopClient, driver: DrivingClient, text: str) -> str | None:
    """Apply one text frame; the error message to send back, or None. Release and arm wait for
    the control loop to apply them, so they run in a worker thread, off the event loop."""
    driver.heard()
    control = driver.control
    if len(text.encode()) > MAX_TELEOP_FRAME:
        return f"frame too large: {len(text.encode())} bytes > {MAX_TELEOP_FRAME}"
    try:
        message = _MESSAGES.validate_json(text)
    except ValidationError as error:
        return describe(error)
    if message.needs_token and not client.can_drive:
        return f"{message.type} needs the token: reconnect with ?token=<token>"
    try:
        if isinstance(message, DriveMsg):
            if not client.controlling:
                return "send take_control before drive"
            control.drive((message.vx, message.vy, message.wz), client.id)
        elif isinstance(message, TakeControlMsg):
            control.take_control(client.id)
            client.controlling = True
        elif isinstance(message, ReleaseControlMsg):
            client.controlling = False
            control.release_control(client.id)
        elif isinstance(message, ModeMsg):
            control.set_mode(message.mode, source=client.id)
            if message.policy is not None:
                control.set_policy(message.policy, source=client.id)
        elif isinstance(message, EStopMsg):
            control.estop(client.id)
        elif isinstance(message, EStopReleaseMsg):
            await asyncio.to_thread(control.release_estop, client.id, message.generation)
        elif isinstance(message, ArmMsg):
            await asyncio.to_thread(control.arm, client.id)
    except LeaseError as error:
        client.controlling = False
        return str(error)
    except (EStopLatched, ArmRefused, ValueError) as error:
        return str(error)
    return None


async def _send_loop(websocket: WebSocket, client: TeleopClient) -> None:
    while True:
        for frame in await client.frames():
            await websocket.send_text(frame)


@router.websocket("/teleop")
async def teleop(websocket: WebSocket) -> None:
    app = websocket.app
    settings, control, hub = app.state.settings, app.state.runtime.control, app.state.hub
    admission = admit(settings, websocket)
    await websocket.accept()
    client = hub.connect(can_drive=admission.can_drive)
    driver = DrivingClient(control, client.id, client.can_drive)
    client.push(
        {
            "type": "hello",
            "client_id": client.id,
            "can_drive": client.can_drive,
            "token_required": settings.server.token is not None,
            "watchdog_s": settings.control.watchdog_s,
            "lease_timeout_s": settings.control.lease_timeout_s,
            "state_rate_hz": settings.control.state_rate_hz,
            "max_frame_bytes": MAX_TELEOP_FRAME,
        }
    )
    if admission.notice is not None:
        client.error(admission.notice)
    sender = asyncio.create_task(_send_loop(websocket, client))
    try:
        while True:
            message = await websocket.receive()
            if message["type"] == "websocket.disconnect":
                break
            if message.get("text") is None:
                client.error("binary frames are not accepted; send JSON text")
                continue
            reply = await handle(client, driver, message["text"])
            if reply is not None:
                client.error(reply)
    except ClientOverflow as error:
        log.warning("teleop: %s; closing it", error)
        with contextlib.suppress(RuntimeError, WebSocketDisconnect):
            await websocket.close(code=1008, reason="too many unread frames")
    except (WebSocketDisconnect, RuntimeError):
        pass
    finally:
        hub.disconnect(client)
        driver.close()
        sender.cancel()
        with contextlib.suppress(asyncio.CancelledError, Exception):
            await sender
