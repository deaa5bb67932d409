"""The session recorder: RoverStates to one MCAP file per start()/stop(), written by its own thread.

The control loop hands each RoverState to `SessionRecorder.record`, which only puts it on a
bounded queue and never blocks; a writer thread encodes (recording.encoders, and the ICR picture
of recording.scene) and writes. The
writer closes a chunk (zstd, CRCs, message indexes) and flushes it to the file (and fsyncs) at
least every `flush_period` seconds, so a crash or SIGKILL loses at most that much (plus any
backlog in the queue; the writer needs well under a millisecond per tick): the reader reads a
file without its summary (no footer) chunk by chunk and keeps every complete tick.
"""

from __future__ import annotations

import datetime
import json
import logging
import os
import queue
import threading
import time
from pathlib import Path

from backend.state import RoverState
from kinematics import RoverGeometry

from .catalogue import (
    RecordingInfo,
    list_recordings,
    new_recording_path,
    recording_info,
    recording_path,
)
from .encoders import StateEncoders
from .errors import RecordingError
from .scene import SceneStream, robot_description
from .schemas import FORMAT, REGIONS_TOPIC, ROBOT_DESCRIPTION_TOPIC, channel_specs

log = logging.getLogger(__name__)

#: Longest time between two chunk flushes [s]; a crash loses at most this much.
FLUSH_PERIOD = 1.0
#: Queue capacity [ticks]: 80 s of a 100 Hz control loop, far more than a writer stall lasts.
QUEUE_SIZE = 8192
#: Chunks are also closed when they grow past this many bytes (before compression).
CHUNK_BYTES = 512 * 1024
#: How long stop() waits for the writer to drain the queue and close the file [s].
STOP_TIMEOUT = 30.0
_STOP = object()


class SessionRecorder:
    """Records RoverStates to MCAP files in `directory`, one file per start()/stop().

    geometry: the rover's geometry (for the odometry residuals and the metadata; default the
    Archimede with low grousers). queue_size: ticks the queue holds [-], >= 16.
    flush_period: longest time between chunk flushes [s], 0.05..10 (what a crash may lose).
    chunk_bytes: a chunk is also closed when it grows past this size [bytes] (before compression).
    fsync: also fsync after each flush (survives power loss, not just a process crash).
    clock: wall clock [s since the epoch] used for the file name and the log times.

    Threading: record() is for the control loop (one producer) and never blocks; start(), stop()
    and status() may be called from any thread (stop() blocks until the file is closed: call it
    off the event loop).
    """

    def __init__(
        self,
        directory: Path | str,
        *,
        geometry: RoverGeometry | None = None,
        queue_size: int = QUEUE_SIZE,
        flush_period: float = FLUSH_PERIOD,
        chunk_bytes: int = CHUNK_BYTES,
        fsync: bool = True,
        clock=time.time,
    ) -> None:
        if not (isinstance(queue_size, int) and queue_size >= 16):
            raise ValueError(f"queue_size must be an int >= 16 ticks, got {queue_size!r}")
        if not (isinstance(flush_period, (int, float)) and 0.05 <= flush_period <= 10.0):
            raise ValueError(f"flush_period must be in [0.05, 10] s, got {flush_period!r}")
        self.directory = Path(directory)
        self.geometry = geometry if geometry is not None else RoverGeometry.archimede("low_grousers")
        self.queue_size = queue_size
        if not (isinstance(chunk_bytes, int) and 4096 <= chunk_bytes <= 256 * 1024 * 1024):
            raise ValueError(f"chunk_bytes must be an int in [4096, 256 MiB], got {chunk_bytes!r}")
        self.flush_period = float(flush_period)
        self.chunk_bytes = chunk_bytes
        self.fsync = bool(fsync)
        self._clock = clock
        self._lock = threading.Lock()
        self._queue: queue.Queue | None = None
        self._thread: threading.Thread | None = None
        self._path: Path | None = None
        self._meta: dict = {}
        self._started: str | None = None
        self._last_state: RoverState | None = None
        self._enqueued = 0
        self._dropped = 0
        self._written = 0
        self._error: str | None = None

    # -- control-loop side -----------------------------------------------------------------------
    def record(self, state: RoverState) -> bool:
        """Queue one state for writing; never blocks. False when not recording, when the same
        state object was already queued, or when the queue was full (counted as dropped)."""
        q = self._queue
        if q is None or state is self._last_state:
            return False
        self._last_state = state
        try:
            q.put_nowait(state)
        except queue.Full:
            self._dropped += 1
            if self._dropped == 1:
                log.warning("recorder queue full (%d ticks): dropping ticks; see status()['dropped']", self.queue_size)
            return False
        self._enqueued += 1
        return True

    @property
    def active(self) -> bool:
        return self._queue is not None

    # -- API side --------------------------------------------------------------------------------
    def start(self, meta: dict | None = None) -> RecordingInfo:
        """Open a new recording file and start the writer thread.

        meta: JSON-ready facts about the session (e.g. {"session": "sim"|"rover"|"shadow",
        "backend": ..., "wheel_set": ..., "soil": ...}); "session" names the file.
        RecordingError if one is already running or the directory cannot be written.
        """
        meta = dict(meta or {})
        try:
            json.dumps(meta, allow_nan=False)
        except (TypeError, ValueError) as error:
            raise ValueError(f"meta must be JSON-ready (str, numbers, lists, dicts), got {meta!r}: {error}") from None
        with self._lock:
            if self._queue is not None:
                raise RecordingError(f"a recording is already running ({self._path.name}); stop it first")
            try:
                self.directory.mkdir(parents=True, exist_ok=True)
            except OSError as error:
                raise RecordingError(f"cannot create the recordings directory {self.directory}: {error}") from None
            now = self._clock()
            started = datetime.datetime.fromtimestamp(now, tz=datetime.UTC)
            path = new_recording_path(self.directory, started, meta.get("session"))
            full_meta = {
                **meta,
                "format": FORMAT,
                "started": started.isoformat(),
                "geometry": {
                    "wheel_radius": self.geometry.wheel_radius,
                    "wheel_positions": self.geometry.wheel_positions.tolist(),
                    "steer_limits": self.geometry.steer_limits.tolist(),
                    "max_wheel_speed": self.geometry.max_wheel_speed,
                },
            }
            try:
                handle = open(path, "xb")
            except OSError as error:
                raise RecordingError(f"cannot create {path}: {error}") from None
            self._path = path
            self._meta = full_meta
            self._started = started.isoformat()
            self._enqueued = self._dropped = self._written = 0
            self._error = None
            self._last_state = None
            ready = threading.Event()
            q: queue.Queue = queue.Queue(maxsize=self.queue_size)
            self._thread = threading.Thread(
                target=self._writer_main, args=(handle, q, full_meta, int(now * 1e9), ready),
                name="mcap-recorder", daemon=True,
            )
            self._thread.start()
            ready.wait(STOP_TIMEOUT)
            if self._error is not None:
                self._thread.join(STOP_TIMEOUT)
                self._thread = None
                path.unlink(missing_ok=True)
                raise RecordingError(f"the recorder could not start: {self._error}")
            self._queue = q
            log.info("recording to %s", path)
            return self._info(active=True)

    def stop(self) -> RecordingInfo | None:
        """Stop recording: drain the queue, write the summary, close the file. Returns the
        finished recording, or None when nothing was being recorded. Blocks (off the event loop)."""
        with self._lock:
            q, thread = self._queue, self._thread
            if q is None or thread is None:
                return None
            self._queue = None  # record() stops queueing from here on
            try:
                q.put(_STOP, timeout=STOP_TIMEOUT)  # waiting is fine here: this is not the control loop
            except queue.Full:
                log.error("recorder queue stayed full for %.0f s; the writer is stuck", STOP_TIMEOUT)
            thread.join(STOP_TIMEOUT)
            if thread.is_alive():
                log.error("recorder did not finish %s within %.0f s", self._path, STOP_TIMEOUT)
            self._thread = None
            log.info("recording stopped: %s (%d ticks, %d dropped)", self._path, self._written, self._dropped)
            return recording_info(self._path, dropped=self._dropped)

    def status(self) -> dict:
        """recording (bool), name, started, ticks queued / written / dropped, queue depth, error."""
        q = self._queue
        return {
            "recording": q is not None,
            "name": None if self._path is None else self._path.name,
            "started": self._started,
            "queued": self._enqueued,
            "written": self._written,
            "dropped": self._dropped,
            "queue_depth": 0 if q is None else q.qsize(),
            "queue_size": self.queue_size,
            "error": self._error,
        }

    def close(self) -> None:
        """Stop any recording (for the app's shutdown)."""
        self.stop()

    def recordings(self) -> list[RecordingInfo]:
        """The recordings in this recorder's directory, newest first (the one being written marked active)."""
        active = self._path.name if self._queue is not None and self._path is not None else None
        return list_recordings(self.directory, active=active)

    def path_for(self, name: str) -> Path:
        """The file of recording `name` (ValueError for a bad name, FileNotFoundError if absent)."""
        return recording_path(self.directory, name)

    def _info(self, active: bool) -> RecordingInfo:
        return RecordingInfo(
            name=self._path.name, size_bytes=self._path.stat().st_size, started=self._started, duration_s=None,
            messages=None, complete=False, active=active, meta=self._meta, dropped=self._dropped,
        )

    # -- writer thread ---------------------------------------------------------------------------
    def _writer_main(self, handle, q: queue.Queue, meta: dict, start_ns: int, ready: threading.Event) -> None:
        from mcap.writer import CompressionType, Writer

        try:
            encoders = StateEncoders(self.geometry)
            scene = SceneStream(self.geometry)
            writer = Writer(handle, chunk_size=self.chunk_bytes, compression=CompressionType.ZSTD)
            writer.start(profile="ros2", library="archimede-teleop")
            writer.add_metadata("archimede.session", _metadata_strings(meta))
            channels = self._register(writer)
            writer.flush()
            self._sync(handle)
        except Exception as error:
            self._error = f"{type(error).__name__}: {error}"
            handle.close()
            ready.set()
            return
        ready.set()
        first_time: float | None = None
        last_flush = time.monotonic()
        pending = False
        try:
            while True:
                timeout = max(0.0, last_flush + self.flush_period - time.monotonic()) if pending else None
                try:
                    item = q.get(timeout=timeout)
                except queue.Empty:
                    item = None
                if item is _STOP:
                    break
                if item is not None and self._error is None:
                    if first_time is None:
                        first_time = item.time
                    stamp = start_ns + int(round((item.time - first_time) * 1e9))
                    try:
                        if self._written == 0:  # the URDF once, at the first tick, for Foxglove's URDF layer
                            description = robot_description(self.geometry)
                            writer.add_message(channels[ROBOT_DESCRIPTION_TOPIC], log_time=stamp, data=description, publish_time=stamp)
                        for topic, payload in encoders.messages(item, stamp):
                            writer.add_message(channels[topic], log_time=stamp, data=payload, publish_time=stamp)
                        picture = scene.update(item, stamp)
                        if picture is not None:
                            writer.add_message(channels[REGIONS_TOPIC], log_time=stamp, data=picture, publish_time=stamp)
                        self._written += 1
                        pending = True
                    except Exception as error:  # a bad state or a full disk must not kill the thread
                        self._error = f"{type(error).__name__}: {error}"
                        log.exception("recorder could not write a tick; recording stops writing")
                    # Give the GIL back between ticks so the control loop never waits a whole
                    # switch interval (5 ms) behind a long serialisation burst.
                    time.sleep(0)
                if pending and time.monotonic() - last_flush >= self.flush_period:
                    self._flush(writer, handle)
                    last_flush = time.monotonic()
                    pending = False
        finally:
            try:
                writer.add_metadata(
                    "archimede.end",
                    {"ticks": str(self._written), "dropped": str(self._dropped), "error": self._error or ""},
                )
                writer.finish()
                self._sync(handle)
            except Exception as error:
                self._error = self._error or f"{type(error).__name__}: {error}"
                log.exception("recorder could not finish the file")
            finally:
                handle.close()

    def _register(self, writer) -> dict[str, int]:
        channels: dict[str, int] = {}
        schema_ids: dict[str, int] = {}
        for spec in channel_specs():
            if spec.schema_name not in schema_ids:
                schema_ids[spec.schema_name] = writer.register_schema(spec.schema_name, spec.schema_encoding, spec.schema_data)
            channels[spec.topic] = writer.register_channel(spec.topic, spec.message_encoding, schema_ids[spec.schema_name])
        return channels

    def _flush(self, writer, handle) -> None:
        try:
            writer.flush()
            self._sync(handle)
        except Exception as error:
            self._error = self._error or f"{type(error).__name__}: {error}"
            log.exception("recorder flush failed")

    def _sync(self, handle) -> None:
        handle.flush()
        if self.fsync:
            os.fsync(handle.fileno())


def _metadata_strings(meta: dict) -> dict[str, str]:
    """MCAP metadata is str -> str: the whole meta as JSON, plus each top-level value for people."""
    out = {"meta_json": json.dumps(meta, sort_keys=True)}
    for key, value in meta.items():
        out[str(key)] = value if isinstance(value, str) else json.dumps(value, sort_keys=True)
    return out
