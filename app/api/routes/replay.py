"""Replay a recording in the 3-D view: open, play, pause, seek, speed, back to live.

While a replay is shown, the viser scene and its panel show the recorded states and are
read-only (their clicks are refused; the e-stop still reaches the live rover). The live control
loop, GET /api/state and the teleop WebSocket carry on with the live rover. Changing the replay
needs the token when one is set (it changes what every viewer sees); reading its status does not.
Plain-def handlers run in the thread pool: opening waits while the analysis worker process
decodes the whole file (the decode never runs in the server's threads).
"""

from __future__ import annotations

from fastapi import APIRouter, HTTPException, status

from app.analysis_worker import WorkerLost
from app.api.deps import Driver, RuntimeDep
from app.api.models import ErrorOut
from app.api.recording_models import ReplayOpenIn, ReplaySeekIn, ReplaySpeedIn, ReplayStatusOut
from app.api.routes.recordings import recording_path
from app.replay import Replay
from app.serialize import state_to_dict
from recording import RecordingError

router = APIRouter(prefix="/api/replay", tags=["replay"])

NO_REPLAY = {409: {"model": ErrorOut, "description": "No replay is shown; POST /api/replay first"}}


def status_out(replay: Replay | None) -> ReplayStatusOut:
    if replay is None:
        return ReplayStatusOut(active=False)
    return ReplayStatusOut(active=True, **replay.status(), state=state_to_dict(replay.current_state()))


def _current(runtime) -> Replay:
    replay = runtime.replay
    if replay is None:
        raise HTTPException(status.HTTP_409_CONFLICT, "no replay is shown; POST /api/replay {\"name\": ...} first")
    return replay


@router.get("", response_model=ReplayStatusOut, summary="The replay shown, its play head and the state there")
def get_replay(runtime: RuntimeDep) -> ReplayStatusOut:
    return status_out(runtime.replay)


@router.post(
    "",
    response_model=ReplayStatusOut,
    responses={
        400: {"model": ErrorOut, "description": "Not a recording file name"},
        404: {"model": ErrorOut, "description": "No such recording"},
        422: {
            "model": ErrorOut,
            "description": "The body does not match the schema, or the file is not a readable recording or has no ticks",
        },
        503: {"model": ErrorOut, "description": "The worker process that decodes recordings died; the next request starts a new one"},
    },
    summary="Show a recording in the 3-D view (paused at its start; replaces any replay shown)",
)
def open_replay(runtime: RuntimeDep, body: ReplayOpenIn, _driver: Driver) -> ReplayStatusOut:
    recording_path(runtime, body.name)  # 400 / 404 before anything is read
    try:
        replay = runtime.open_replay(body.name)
    except FileNotFoundError as error:  # removed between the check and the read
        raise HTTPException(status.HTTP_404_NOT_FOUND, str(error)) from None
    except (RecordingError, ValueError) as error:
        raise HTTPException(status.HTTP_422_UNPROCESSABLE_CONTENT, str(error)) from None
    except WorkerLost as error:
        raise HTTPException(status.HTTP_503_SERVICE_UNAVAILABLE, str(error)) from None
    return status_out(replay)


@router.delete("", response_model=ReplayStatusOut, summary="Back to the live rover (idempotent)")
def close_replay(runtime: RuntimeDep, _driver: Driver) -> ReplayStatusOut:
    runtime.close_replay()
    return status_out(None)


@router.post("/play", response_model=ReplayStatusOut, responses=NO_REPLAY, summary="Play from the play head")
def play(runtime: RuntimeDep, _driver: Driver) -> ReplayStatusOut:
    replay = _current(runtime)
    replay.play()
    return status_out(replay)


@router.post("/pause", response_model=ReplayStatusOut, responses=NO_REPLAY, summary="Pause at the play head")
def pause(runtime: RuntimeDep, _driver: Driver) -> ReplayStatusOut:
    replay = _current(runtime)
    replay.pause()
    return status_out(replay)


@router.post(
    "/seek", response_model=ReplayStatusOut, responses=NO_REPLAY, summary="Move the play head (clamped)"
)
def seek(runtime: RuntimeDep, body: ReplaySeekIn, _driver: Driver) -> ReplayStatusOut:
    replay = _current(runtime)
    try:
        replay.seek(body.t)
    except ValueError as error:
        raise HTTPException(status.HTTP_422_UNPROCESSABLE_CONTENT, str(error)) from None
    return status_out(replay)


@router.post("/speed", response_model=ReplayStatusOut, responses=NO_REPLAY, summary="Set the playback speed")
def speed(runtime: RuntimeDep, body: ReplaySpeedIn, _driver: Driver) -> ReplayStatusOut:
    replay = _current(runtime)
    try:
        replay.set_speed(body.speed)
    except ValueError as error:
        raise HTTPException(status.HTTP_422_UNPROCESSABLE_CONTENT, str(error)) from None
    return status_out(replay)
