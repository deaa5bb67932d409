"""Replay of a recording: a timeline (play, pause, seek, speed) over the recorded RoverStates.

No backend: the replay only hands out recorded states, so the scene and the GUI show a
recording with the same overlays as a live session. `state_at(t)` is a pure function of the
recording (the last tick at or before t, zero-order hold: what the control loop had
published then), so the same times give the same states. The play head advances with
`clock` [s] (time.monotonic) times the speed while playing and stops at the end.

Traces: the live scene appends each state's pose to its traces and clears them when
RoverState.trace_epoch changes. A seek backwards would draw a line back across the trace, so
current_state() reports a new epoch after each backward seek (and after clear_traces); the
scene then clears, and `traces_until(t)` gives the recorded trace up to t to refill it.

    replay = Replay.open(path)   # or Replay(read_recording(path))
    replay.play(); replay.set_speed(2.0); replay.seek(12.5)
    state = replay.current_state()   # feed scene.update(state)
"""

from __future__ import annotations

import dataclasses
import math
import threading
import time
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from backend.interface import TerrainInfo
from backend.report import status_facts
from backend.state import RoverState
from recording import RecordingData, read_recording

#: Playback speeds the timeline accepts [x real time].
MIN_SPEED = 0.05
MAX_SPEED = 32.0


class ReplayReadOnly(RuntimeError):
    """Something asked a replay to move the rover; a replay has no backend."""


class Replay:
    """A timeline over one recording.

    data: the recording (RecordingData with at least one tick). clock: monotonic time [s].
    Thread-safe: the API may call play/pause/seek/set_speed while the scene thread calls
    current_state().
    """

    def __init__(self, data: RecordingData, clock: Callable[[], float] = time.monotonic) -> None:
        if len(data) == 0:
            raise ValueError(f"recording {data.path.name} has no ticks to replay; record a session first")
        if np.any(np.diff(data.t) < 0.0):
            raise ValueError(f"recording {data.path.name} has ticks out of time order; it cannot be replayed")
        self.data = data
        self._clock = clock
        self._lock = threading.Lock()
        self._cache: dict[int, RoverState] = {}
        self._playing = False
        self._speed = 1.0
        self._anchor_t = float(data.t[0])  # play-head time at _anchor_clock [s]
        self._anchor_clock = clock()
        self._view_epoch = 0  # bumped by backward seeks and clear_traces
        self._epoch_span = int(np.max(data.trace_epoch)) + 1  # len(data) > 0, checked above

    @classmethod
    def open(cls, path: Path | str, clock: Callable[[], float] = time.monotonic) -> Replay:
        return cls(read_recording(path), clock=clock)

    # -- timeline --------------------------------------------------------------------------------
    @property
    def start(self) -> float:
        """Time of the first tick [s]."""
        return float(self.data.t[0])

    @property
    def end(self) -> float:
        """Time of the last tick [s]."""
        return float(self.data.t[-1])

    @property
    def duration(self) -> float:
        return self.end - self.start

    @property
    def playing(self) -> bool:
        with self._lock:
            self._advance()
            return self._playing

    @property
    def speed(self) -> float:
        return self._speed

    def position(self) -> float:
        """The play head [s], in the recording's time (start..end)."""
        with self._lock:
            return self._advance()

    def play(self) -> None:
        """Play from the play head (from the start again when it stands at the end)."""
        with self._lock:
            t = self._advance()
            if t >= self.end:
                t = self.start
                self._view_epoch += 1
            self._anchor(t)
            self._playing = True

    def pause(self) -> None:
        with self._lock:
            self._anchor(self._advance())
            self._playing = False

    def seek(self, t: float) -> float:
        """Move the play head to t [s] (clamped to start..end); returns the new position."""
        if not (isinstance(t, (int, float)) and math.isfinite(t)):
            raise ValueError(f"seek time must be a finite number of seconds in [{self.start}, {self.end}], got {t!r}")
        with self._lock:
            now = self._advance()
            target = min(max(float(t), self.start), self.end)
            if target < now:
                self._view_epoch += 1
            self._anchor(target)
            return target

    def set_speed(self, speed: float) -> None:
        """Playback speed [x real time], MIN_SPEED..MAX_SPEED."""
        if not (isinstance(speed, (int, float)) and math.isfinite(speed) and MIN_SPEED <= speed <= MAX_SPEED):
            raise ValueError(f"speed must be in [{MIN_SPEED}, {MAX_SPEED}] x real time, got {speed!r}")
        with self._lock:
            self._anchor(self._advance())
            self._speed = float(speed)

    def clear_traces(self) -> None:
        """Ask the scene to clear its traces (a new view epoch)."""
        with self._lock:
            self._view_epoch += 1

    def _anchor(self, t: float) -> None:
        self._anchor_t = t
        self._anchor_clock = self._clock()

    def _advance(self) -> float:
        """The play head now (caller holds the lock); stops the playback at the end."""
        if not self._playing:
            return self._anchor_t
        t = self._anchor_t + (self._clock() - self._anchor_clock) * self._speed
        if t >= self.end:
            self._playing = False
            self._anchor(self.end)
            return self.end
        return t

    @property
    def terrain(self) -> TerrainInfo | None:
        """The recorded backend's terrain (the first a recorded status reports, backend.report's
        status_facts) for RoverScene.show_terrain; None when it reported none."""
        for backend in self.data.backend:
            terrain = status_facts(backend).terrain
            if terrain is not None:
                return terrain
        return None

    # -- states ----------------------------------------------------------------------------------
    def index_at(self, t: float) -> int:
        """The tick shown at time t [s]: the last one at or before t."""
        return self.data.index_at(t)

    def state_at(self, t: float) -> RoverState:
        """The recorded state at time t [s] (the last tick at or before t), exactly as recorded."""
        if not (isinstance(t, (int, float)) and math.isfinite(t)):
            raise ValueError(f"t must be a finite time [s], got {t!r}")
        i = self.data.index_at(t)
        state = self._cache.get(i)
        if state is None:
            state = self.data.state(i)
            if len(self._cache) > 4096:
                self._cache.clear()
            self._cache[i] = state
        return state

    def states_at(self, times: Sequence[float]) -> list[RoverState]:
        return [self.state_at(t) for t in times]

    def current_state(self) -> RoverState:
        """The state at the play head, its trace epoch shifted by the view epoch (see module doc)."""
        with self._lock:
            t = self._advance()
            view = self._view_epoch
        state = self.state_at(t)
        if view == 0:
            return state
        return dataclasses.replace(state, trace_epoch=state.trace_epoch + view * self._epoch_span)

    def traces_until(self, t: float) -> dict:
        """Recorded traces up to time t [s], since the last trace clear before t:
        {"truth": (K, 3), "odometry": (K, 3)} rows (t [s], x [m], y [m]) (truth empty without truth)."""
        data = self.data
        i = data.index_at(t)
        epoch = data.trace_epoch[i]
        first = i
        while first > 0 and data.trace_epoch[first - 1] == epoch:
            first -= 1
        rows = slice(first, i + 1)
        times = data.t[rows]
        odometry = np.column_stack([times, data.odometry_pose[rows, 0], data.odometry_pose[rows, 1]])
        truth_xy = data.truth_pose[rows, :2]
        has = np.all(np.isfinite(truth_xy), axis=1)
        truth = np.column_stack([times[has], truth_xy[has, 0], truth_xy[has, 1]])
        return {"truth": truth, "odometry": odometry}

    def status(self) -> dict:
        """For the API: the recording, the play head [s], playing, speed, ticks, the tick shown."""
        with self._lock:
            t = self._advance()
            playing = self._playing
        return {
            "recording": self.data.path.name,
            "start": self.start,
            "end": self.end,
            "duration": self.duration,
            "position": t,
            "playing": playing,
            "speed": self._speed,
            "ticks": len(self.data),
            "index": self.data.index_at(t),
            "truncated": self.data.truncated,
            "meta": self.data.meta,
        }


class ReplayPort:
    """A read-only app.port.ControlPort over a Replay, for the scene and the GUI.

    snapshot() gives the replay's current state; clear_traces() clears the view; estop() and
    release_estop() succeed and do nothing (nothing moves); everything that would move the
    rover or change its mode raises ReplayReadOnly (map it to HTTP 409).
    """

    def __init__(self, replay: Replay) -> None:
        self.replay = replay

    def _refuse(self, what: str) -> None:
        raise ReplayReadOnly(f"cannot {what} during a replay: the replay is read-only; stop the replay to drive")

    def set_mode(self, mode: str, source: str | None = None) -> None:
        self._refuse("change the drive mode")

    def set_policy(self, policy: str, source: str | None = None) -> None:
        self._refuse("change the projection policy")

    def set_speed_limits(self, max_linear: float, max_angular: float, source: str | None = None) -> None:
        self._refuse("change the speed limits")

    def drive(self, twist, source: str, duration: float | None = None) -> None:
        self._refuse("drive")

    def drive_icr(self, icr_x: float, icr_y: float, speed: float, source: str) -> None:
        self._refuse("drive")

    def estop(self, source: str) -> None:
        """Nothing moves during a replay, so an e-stop succeeds at once (it must never fail)."""

    def release_estop(self, source: str, generation: int) -> None:
        """Nothing to release during a replay (the runtime's switch refuses it before this)."""

    def reset(self, pose=None, source: str | None = None) -> None:
        self._refuse("reset the rover")

    def clear_traces(self) -> None:
        self.replay.clear_traces()

    def snapshot(self) -> RoverState:
        return self.replay.current_state()
