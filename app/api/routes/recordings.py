"""Session recordings: start and stop recording the control loop to MCAP, list and download.

Recording needs the token when one is set (it writes files on the server), not the control
lease: an observer may record someone else's drive. Listing and downloading need nothing, like
reading the state. The handlers are plain defs: FastAPI runs them in its thread pool, so file
work (opening, draining the writer at stop, reading each file's summary) never blocks the
event loop.
"""

from __future__ import annotations

from pathlib import Path as FilePath
from typing import Annotated

from fastapi import APIRouter, HTTPException, Path, status
from fastapi.responses import FileResponse

from app.api.deps import Driver, RuntimeDep
from app.api.models import RECORDING_NAME_PATTERN, ErrorOut
from app.api.recording_models import (
    RecorderStatusOut,
    RecordingInfoOut,
    RecordingsOut,
    RecordingStartIn,
)
from recording import RecordingError, RecordingInfo

router = APIRouter(prefix="/api/recordings", tags=["recordings"])

PREFIX = "/api/recordings"
NAME_ERRORS = {
    400: {"model": ErrorOut, "description": "Not a recording file name"},
    404: {"model": ErrorOut, "description": "No such recording"},
}

RecordingName = Annotated[
    str,
    Path(
        description="Recording file name, as GET /api/recordings lists it (400 when it is not one)",
        examples=["20260101-120000-sim.mcap"],
        json_schema_extra={"pattern": RECORDING_NAME_PATTERN},
    ),
]


def info_out(info: RecordingInfo) -> RecordingInfoOut:
    return RecordingInfoOut(**info.as_dict(), url=f"{PREFIX}/{info.name}")


def recording_path(runtime, name: str) -> FilePath:
    """The file of recording `name`: 400 for a name that is not a recording file's, 404 for none."""
    try:
        return runtime.recorder.path_for(name)
    except ValueError as error:
        raise HTTPException(status.HTTP_400_BAD_REQUEST, str(error)) from None
    except FileNotFoundError as error:
        raise HTTPException(status.HTTP_404_NOT_FOUND, str(error)) from None


@router.post(
    "/start",
    response_model=RecordingInfoOut,
    status_code=status.HTTP_201_CREATED,
    responses={409: {"model": ErrorOut, "description": "Already recording, or the file cannot be made"}},
    summary="Start recording the session to a new MCAP file",
)
def start_recording(runtime: RuntimeDep, _driver: Driver, body: RecordingStartIn | None = None) -> RecordingInfoOut:
    note = None if body is None else body.note
    try:
        info = runtime.recorder.start(runtime.session_meta(note))
    except RecordingError as error:
        raise HTTPException(status.HTTP_409_CONFLICT, str(error)) from None
    return info_out(info)


@router.post(
    "/stop",
    response_model=RecordingInfoOut,
    responses={409: {"model": ErrorOut, "description": "Nothing is being recorded"}},
    summary="Stop recording: the file is finished and listed",
)
def stop_recording(runtime: RuntimeDep, _driver: Driver) -> RecordingInfoOut:
    info = runtime.recorder.stop()
    if info is None:
        raise HTTPException(status.HTTP_409_CONFLICT, "nothing is being recorded; POST /api/recordings/start first")
    return info_out(info)


@router.get("", response_model=RecordingsOut, summary="The recorder's status and every recording, newest first")
def list_recordings(runtime: RuntimeDep) -> RecordingsOut:
    recorder = runtime.recorder
    return RecordingsOut(
        status=RecorderStatusOut(**recorder.status()),
        recordings=[info_out(info) for info in recorder.recordings()],
    )


@router.get(
    "/{name}",
    response_class=FileResponse,
    responses={200: {"content": {"application/octet-stream": {}}, "description": "The MCAP file"}, **NAME_ERRORS},
    summary="Download one recording (MCAP; opens in Foxglove)",
)
def download_recording(runtime: RuntimeDep, name: RecordingName) -> FileResponse:
    path = recording_path(runtime, name)
    return FileResponse(path, media_type="application/octet-stream", filename=path.name)

