"""`archimede serve --nice N`: every thread of the server at the niceness it asked for (lowering
it needs root or CAP_SYS_NICE, so the lowering test runs only with that privilege), reported by
GET /api/diagnostics; a niceness the OS refuses leaves the server running at its own."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from app import priority

PRIVILEGED = os.geteuid() == 0  # root; a CAP_SYS_NICE grant alone is not probed here


def _thread_niceness(pid: int) -> set[int]:
    """The niceness of each thread of process `pid`, from /proc (field 19 of stat)."""
    values = set()
    for task in Path(f"/proc/{pid}/task").iterdir():
        values.add(int((task / "stat").read_text().rsplit(")", 1)[1].split()[16]))
    return values


@pytest.mark.skipif(not Path("/proc/self/task").is_dir(), reason="reads threads from Linux /proc")
@pytest.mark.parametrize("nice", [5, pytest.param(-5, marks=pytest.mark.skipif(not PRIVILEGED, reason="needs root"))])
def test_every_thread_of_the_server_runs_at_the_niceness_asked_for(launch, nice):
    server = launch("--nice", str(nice))
    try:
        with server.client() as http:
            reported = http.get("api/diagnostics").json()["niceness"]
        threads = _thread_niceness(server.proc.pid)
    finally:
        server.stop()
    assert reported == nice and threads == {nice}


def test_a_niceness_out_of_range_is_refused_by_name():
    with pytest.raises(ValueError, match="nice must be a niceness in -20..19"):
        priority.ask_for(-21)


def test_a_refused_niceness_keeps_the_one_the_server_had_and_says_so(monkeypatch, caplog):
    def refuse(which, who, value):
        raise PermissionError(1, "Operation not permitted")

    before = priority.niceness()
    monkeypatch.setattr(priority.os, "setpriority", refuse)
    with caplog.at_level("WARNING", logger="app.priority"):
        assert priority.ask_for(-10) == before
    assert "could not take niceness -10" in caplog.text and "CAP_SYS_NICE" in caplog.text
