"""The emulator's own machinery: frame timing through the faulty link, the CLI, the control port."""

from __future__ import annotations

import collections
import json
import os
import signal
import socket
import subprocess
import sys
from pathlib import Path

import pytest

from backend.interface import LinkState
from devtools.rover_emulator.link import _FrameClock
from rover_link import RoverLinkBackend, RoverLinkConfig

REPO = Path(__file__).resolve().parents[2]


def client_frame(opcode: int, payload: bytes, fin: bool = True) -> bytes:
    """A masked client frame (RFC 6455), with the length encodings 7-bit, 16-bit and 64-bit."""
    head = bytes([(0x80 if fin else 0) | opcode])
    n = len(payload)
    if n < 126:
        head += bytes([0x80 | n])
    elif n < 1 << 16:
        head += bytes([0x80 | 126]) + n.to_bytes(2, "big")
    else:
        head += bytes([0x80 | 127]) + n.to_bytes(8, "big")
    mask = b"\x01\x02\x03\x04"
    return head + mask + bytes(b ^ mask[i % 4] for i, b in enumerate(payload))


@pytest.mark.parametrize("chunk", [1, 3, 7, 64, 1 << 20])
def test_frame_clock_times_each_message_once_whatever_the_chunking(chunk):
    stream = b"GET / HTTP/1.1\r\nHost: x\r\n\r\n"
    stream += client_frame(1, b"hello")
    stream += client_frame(9, b"ping")  # control frame: not a message
    stream += client_frame(1, b"x" * 300)
    stream += client_frame(1, b"part one ", fin=False) + client_frame(0, b"part two")  # one fragmented message
    stream += client_frame(2, b"y" * 70_000)
    stream += client_frame(1, b"")
    out: collections.deque[float] = collections.deque()
    clock = _FrameClock(out)
    for i in range(0, len(stream), chunk):
        clock.feed(stream[i : i + chunk], float(i))
    assert len(out) == 5
    assert list(out) == sorted(out)


def control(port: int, request: dict) -> dict:
    with socket.create_connection(("127.0.0.1", port), timeout=5.0) as sock:
        sock.sendall((json.dumps(request) + "\n").encode())
        return json.loads(sock.makefile().readline())


def test_cli_emulator_serves_a_backend_and_takes_faults_over_the_control_port(kit):
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    proc = subprocess.Popen(
        [sys.executable, "-m", "devtools.rover_emulator", "--port", "0", "--control-port", "0"],
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        text=True,
        env=env,
        cwd=REPO,
    )
    backend = None
    try:
        ports = json.loads(proc.stdout.readline())
        assert ports["url"] == f"ws://127.0.0.1:{ports['port']}"
        # Patient limits: only the freeze below may make the link LOST, not a busy machine.
        backend = RoverLinkBackend(RoverLinkConfig(url=ports["url"], safety=kit.PATIENT_SAFETY))
        backend.start()
        kit.wait_link(backend, LinkState.CONNECTED)
        assert control(ports["control_port"], {"cmd": "freeze"}) == {"ok": True}
        kit.wait_until(lambda: backend.status().link is LinkState.LOST, what="LOST while frozen")
        assert control(ports["control_port"], {"cmd": "unfreeze"}) == {"ok": True}
        kit.wait_link(backend, LinkState.CONNECTED)
        state = control(ports["control_port"], {"cmd": "state"})
        assert state["ok"] and state["rover"]["mode"] == "full_ackermann"
        bad = control(ports["control_port"], {"cmd": "explode"})
        assert not bad["ok"] and "unknown cmd 'explode'" in bad["error"]
    finally:
        if backend is not None:
            backend.close()
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(10.0) == 0
