"""How the sim thread shares the process: its GIL pauses and its timer slack (sim/NOTES.md)."""

from __future__ import annotations

import ctypes
import sys

#: After stepping this long without blocking [s of wall time] the sim thread blocks for
#: GIL_PAUSE [s]. PyBullet keeps the GIL while it steps, so otherwise every other thread of the
#: process gets it back after each blocking call (a sleep, a lock, a read) only by forcing a
#: switch after sys.getswitchinterval() (5 ms), and not even then if numpy's BLAS calls in the
#: step keep releasing and retaking it (seconds, sim/NOTES.md). With Linux's default timer slack
#: (50 us) a pause lasted 85-200 us, 4-10 % of fast mode's speed; the sim thread sets its own
#: slack to SIM_TIMER_SLACK, and a pause lasts ~30 us.
GIL_SLICE = 0.002
GIL_PAUSE = 2e-5
#: The sim thread's timer slack [ns] on Linux (prctl PR_SET_TIMERSLACK): how late the kernel may
#: end its timed waits to batch wake-ups. Also keeps real-time pacing to the microsecond.
SIM_TIMER_SLACK = 1000
_PR_SET_TIMERSLACK = 29


def set_thread_timer_slack(nanoseconds: int) -> bool:
    """Set the calling thread's timer slack (Linux only); False where that is not possible."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        prctl = ctypes.CDLL(None, use_errno=True).prctl
    except (OSError, AttributeError):
        return False
    return prctl(_PR_SET_TIMERSLACK, ctypes.c_ulong(nanoseconds), 0, 0, 0) == 0
