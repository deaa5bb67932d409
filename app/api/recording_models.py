"""API models of the recordings and the replay (app/api/models.py holds the rest, and the
shared bases and the state these reuse)."""

from __future__ import annotations

from pydantic import Field

from app.replay import MAX_SPEED as MAX_REPLAY_SPEED
from app.replay import MIN_SPEED as MIN_REPLAY_SPEED

from .models import RECORDING_NAME_PATTERN, RoverStateOut, _In, _Out

#: Longest note a recording may carry [characters].
MAX_NOTE_LENGTH = 500


class RecordingStartIn(_In):
    note: str | None = Field(
        None, max_length=MAX_NOTE_LENGTH, description="Free text kept in the recording's metadata (who, what, why)"
    )


class RecordingInfoOut(_Out):
    """One recording file (MCAP, opens in Foxglove)."""

    name: str = Field(description="File name; GET /api/recordings/{name} downloads it")
    url: str = Field(description="Download path of the file")
    size_bytes: int = Field(description="File size [bytes]")
    started: str | None = Field(description="Start time, ISO 8601 UTC")
    duration_s: float | None = Field(description="Recorded span [s]; null while recording or without a summary")
    messages: int | None = Field(description="Messages in the file; null while recording or without a summary")
    complete: bool = Field(description="Stopped cleanly (has its summary); an incomplete file is still readable")
    active: bool = Field(description="Being written now")
    meta: dict = Field(description="Session metadata: session kind, backend, wheel set, soil, note, geometry")
    dropped: int | None = Field(description="Control ticks the recorder had to drop (queue full); null when unknown")


class RecorderStatusOut(_Out):
    recording: bool = Field(description="A recording is being written")
    name: str | None = Field(description="The current (or last) recording's file name")
    started: str | None = Field(description="When it started, ISO 8601 UTC")
    queued: int = Field(description="Control ticks queued for writing since the start")
    written: int = Field(description="Control ticks written to the file")
    dropped: int = Field(description="Control ticks dropped because the queue was full")
    queue_depth: int = Field(description="Ticks waiting to be written now")
    queue_size: int = Field(description="Queue capacity [ticks]")
    error: str | None = Field(description="Why writing stopped, if it did; null when fine")


class RecordingsOut(_Out):
    status: RecorderStatusOut
    recordings: list[RecordingInfoOut] = Field(description="Newest first")


class ReplayOpenIn(_In):
    name: str = Field(
        max_length=200,
        description="Recording file name, as GET /api/recordings lists it (400 when it is not one)",
        json_schema_extra={"pattern": RECORDING_NAME_PATTERN},
    )


class ReplaySeekIn(_In):
    t: float = Field(description="Play-head time [s] in the recording's clock (start..end; clamped)")


class ReplaySpeedIn(_In):
    speed: float = Field(
        ge=MIN_REPLAY_SPEED, le=MAX_REPLAY_SPEED, description=f"Playback speed [x real time], {MIN_REPLAY_SPEED}..{MAX_REPLAY_SPEED}"
    )


class ReplayStatusOut(_Out):
    """The replay shown in the 3-D view instead of the live rover (read-only), or active=false."""

    active: bool = Field(description="A replay is shown; the 3-D view and its panel are read-only")
    recording: str | None = Field(None, description="The replayed recording's file name")
    start: float | None = Field(None, description="Time of its first tick [s, the recording's loop clock]")
    end: float | None = Field(None, description="Time of its last tick [s]")
    duration: float | None = Field(None, description="end - start [s]")
    position: float | None = Field(None, description="Play head [s], start..end")
    playing: bool = False
    speed: float | None = Field(None, description="Playback speed [x real time]")
    ticks: int | None = Field(None, description="Recorded control ticks")
    index: int | None = Field(None, description="The tick shown (0-based)")
    truncated: bool | None = Field(None, description="The file ended early (a crash); read up to its last chunk")
    meta: dict | None = Field(None, description="The recording's session metadata")
    state: RoverStateOut | None = Field(None, description="The recorded state at the play head")
