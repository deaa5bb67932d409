"""The server process's scheduling priority (issue 20).

Measured: with 100 viewers, a flood and their processes on the other core, one or two ticks in
every 30 s window started about 30 ms late, with or without the flood, while a bare sleep loop in
its own process was never more than 4-8 ms late. The same run with every thread of the server at
niceness -10 had no tick over 7 ms late: the stalls were the server's threads (the GIL's holder
among them) waiting for a core other programs had. A robot's control loop should not wait for
them, so `archimede serve` asks for niceness `nice` (settings) for every thread it has, before
it starts the rest, whose threads inherit it. Lowering niceness needs root or CAP_SYS_NICE
(`docker run --cap-add SYS_NICE`, systemd's Nice=); without it the server keeps the niceness it
was started with and says so once.
"""

from __future__ import annotations

import logging
import os
from pathlib import Path

log = logging.getLogger(__name__)


def niceness() -> int:
    """The calling thread's niceness (Linux threads each have their own)."""
    return os.getpriority(os.PRIO_PROCESS, 0)


def ask_for(nice: int) -> int:
    """Set every thread of this process to niceness `nice` where the OS allows; the calling
    thread's niceness afterwards. A request the OS refuses leaves the thread as it was."""
    if not -20 <= nice <= 19:
        raise ValueError(f"nice must be a niceness in -20..19, got {nice!r}")
    tasks = Path("/proc/self/task")
    threads = [int(entry.name) for entry in tasks.iterdir()] if tasks.is_dir() else [0]
    refused = None
    for thread in threads:
        try:
            os.setpriority(os.PRIO_PROCESS, thread, nice)
        except PermissionError as error:
            refused = error
        except ProcessLookupError:
            pass  # the thread ended meanwhile
    if refused is not None:
        log.warning(
            "archimede serve: could not take niceness %d (%s); running at %d. Grant CAP_SYS_NICE or "
            "run with --nice 0 to silence this", nice, refused.strerror, niceness(),
        )
    return niceness()
