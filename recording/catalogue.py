"""The recordings on disk: their file names, the listing, and the look-up of one by name.

A recording is <YYYYmmdd-HHMMSS>-<kind>.mcap (UTC start, kind sim, rover, shadow or session; -2,
-3, ... when the name is taken) in the recordings directory. A name from outside (the API) must
match NAME_PATTERN: a plain file name, no directories. A file is complete when it ends with the
MCAP magic (it was stopped cleanly and has its summary); an incomplete one is still readable.
"""

from __future__ import annotations

import dataclasses
import datetime
import json
import os
import re
from pathlib import Path

#: A recording name: letters, digits, '.', '_' and '-', ending in .mcap (no directories).
NAME_PATTERN = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]{0,120}\.mcap$")
#: The MCAP magic that opens and closes a complete file.
MCAP_MAGIC = b"\x89MCAP0\r\n"
#: Session kinds that name the file (anything else is recorded as "session").
SESSION_KINDS = ("sim", "rover", "shadow")


@dataclasses.dataclass(frozen=True)
class RecordingInfo:
    """One recording file.

    name: file name (use it in the API); size_bytes; started: ISO 8601 UTC or None; duration_s:
    recorded span [s] (None while it is being written or when the file has no summary);
    messages: message count (None without summary); complete: the file has its summary (it was
    stopped cleanly; an incomplete file is still readable); active: being written now;
    meta: the session metadata given to start(); dropped: ticks the recorder had to drop.
    """

    name: str
    size_bytes: int
    started: str | None
    duration_s: float | None
    messages: int | None
    complete: bool
    active: bool
    meta: dict
    dropped: int | None = None

    def as_dict(self) -> dict:
        return dataclasses.asdict(self)


def new_recording_path(directory: Path, started: datetime.datetime, session: object) -> Path:
    """A path in `directory` no file has yet, for a recording started at `started` (UTC) of
    session kind `session` (one of SESSION_KINDS, else named "session")."""
    kind = session if session in SESSION_KINDS else "session"
    stem = f"{started:%Y%m%d-%H%M%S}-{kind}"
    path = directory / f"{stem}.mcap"
    index = 2
    while path.exists():
        path = directory / f"{stem}-{index}.mcap"
        index += 1
    return path


def recording_path(directory: Path | str, name: str) -> Path:
    """The file of recording `name` in `directory`. ValueError for a name that is not a plain
    *.mcap file name (no directories); FileNotFoundError when there is no such recording."""
    if not isinstance(name, str) or not NAME_PATTERN.match(name) or ".." in name:
        raise ValueError(
            f"recording name {name!r} is not valid: expected a file name like 20260101-120000-sim.mcap "
            "(letters, digits, '.', '_', '-'), as GET /api/recordings lists them"
        )
    path = Path(directory) / name
    if not path.is_file():
        raise FileNotFoundError(f"no recording named {name!r}; GET /api/recordings lists the recordings")
    return path


def _is_complete(path: Path) -> bool:
    size = path.stat().st_size
    if size < 2 * len(MCAP_MAGIC):
        return False
    with path.open("rb") as handle:
        handle.seek(-len(MCAP_MAGIC), os.SEEK_END)
        return handle.read(len(MCAP_MAGIC)) == MCAP_MAGIC


def _read_session_meta(path: Path) -> dict:
    """The archimede.session metadata, read from the start of the file (no full scan)."""
    from mcap.records import Chunk, Metadata
    from mcap.stream_reader import StreamReader

    try:
        with path.open("rb") as handle:
            for record in StreamReader(handle, emit_chunks=True).records:
                if isinstance(record, Metadata) and record.name == "archimede.session":
                    return json.loads(record.metadata.get("meta_json", "{}"))
                if isinstance(record, Chunk):
                    break  # the session metadata precedes the first chunk
    except Exception:  # an unreadable head means no metadata, not a failed listing
        return {}
    return {}


def recording_info(path: Path | str, *, active: bool = False, dropped: int | None = None) -> RecordingInfo:
    """What list_recordings says about one file."""
    from mcap.reader import make_reader

    path = Path(path)
    meta = _read_session_meta(path)
    complete = not active and _is_complete(path)
    duration = messages = None
    if complete:
        try:
            with path.open("rb") as handle:
                reader = make_reader(handle)
                summary = reader.get_summary()
                if summary is not None and summary.statistics is not None:
                    stats = summary.statistics
                    messages = stats.message_count
                    duration = (stats.message_end_time - stats.message_start_time) / 1e9 if messages else 0.0
                if dropped is None:
                    for record in reader.iter_metadata():
                        if record.name == "archimede.end":
                            dropped = int(record.metadata.get("dropped", "0"))
        except Exception:  # a damaged summary: the data is still there, the listing says incomplete
            complete = False
    return RecordingInfo(
        name=path.name, size_bytes=path.stat().st_size, started=meta.get("started"), duration_s=duration,
        messages=messages, complete=complete, active=active, meta=meta, dropped=dropped,
    )


def list_recordings(directory: Path | str, active: str | None = None) -> list[RecordingInfo]:
    """Every *.mcap recording in `directory`, newest first; `active` names the file being written."""
    directory = Path(directory)
    if not directory.is_dir():
        return []
    paths = [p for p in directory.iterdir() if p.is_file() and NAME_PATTERN.match(p.name)]
    infos = [recording_info(p, active=p.name == active) for p in paths]
    return sorted(infos, key=lambda info: (info.started or "", info.name), reverse=True)
