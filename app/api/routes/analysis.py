"""Analysis of a recording: its figures of merit as JSON, and the report's plots (PNG) and tables
(CSV) as files.

The report (experiments.report.write_report) is made once per recording, on the first request, into
a cache beside the recordings (<recordings>/.analysis/<recording stem>/), and remade when the
recording has changed: see app.analysis_worker. It is made in the runtime's analysis worker
process, never in the server's threads, so decoding the MCAP and plotting cannot take the GIL
from the control loop; the handlers await it without blocking the event loop, and requests for
one recording share one build. The JSON's `worker_pid` is the id of the process that made the
report (the worker's, not the server's). Like listing and downloading, analysis needs no token.
"""

from __future__ import annotations

import asyncio
import json
from pathlib import Path as FilePath
from typing import Annotated, Any

from fastapi import APIRouter, HTTPException, Path, status
from fastapi.responses import FileResponse

from app.analysis_worker import AnalysisFailed, Report, WorkerLost
from app.api.busy import BUSY
from app.api.deps import RuntimeDep
from app.api.models import ErrorOut
from app.api.routes.recordings import NAME_ERRORS, PREFIX, RecordingName, recording_path

router = APIRouter(prefix=PREFIX, tags=["recordings"])

MEDIA_TYPES = {".png": "image/png", ".csv": "text/csv; charset=utf-8", ".json": "application/json"}
ANALYSIS_ERRORS = {
    **NAME_ERRORS,
    409: {"model": ErrorOut, "description": "The recording is still being written"},
    422: {"model": ErrorOut, "description": "The recording cannot be read or analysed"},
    429: BUSY[429],
    503: {"model": ErrorOut, "description": "The analysis worker process died (the next request starts a new one), "
          "or the server computes as many analyses as it allows (see Retry-After)"},
}

ReportFile = Annotated[
    str, Path(description="A file of the report, as the analysis JSON lists it", examples=["20260101-120000-sim_path.png"])
]


def _recording(runtime, name: str) -> FilePath:
    path = recording_path(runtime, name)
    recorder_status = runtime.recorder.status()
    if recorder_status["recording"] and recorder_status["name"] == name:
        raise HTTPException(
            status.HTTP_409_CONFLICT, f"recording {name!r} is still being written; POST /api/recordings/stop first"
        )
    return path


async def _report(runtime, name: str) -> Report:
    """The report of recording `name`, from the cache or made by the analysis worker."""
    path = _recording(runtime, name)
    try:
        build = asyncio.wrap_future(runtime.analysis.report(path))
        # shield: a request that goes away (cancelled at shutdown) must not cancel a build other
        # requests wait for; its outcome is then read by no one, and must not be logged as lost.
        build.add_done_callback(lambda done: done.cancelled() or done.exception())
        return await asyncio.shield(build)
    except AnalysisFailed as error:
        raise HTTPException(status.HTTP_422_UNPROCESSABLE_ENTITY, str(error)) from None
    except FileNotFoundError:  # removed since the name was checked
        raise HTTPException(
            status.HTTP_404_NOT_FOUND, f"no recording named {name!r}; GET /api/recordings lists the recordings"
        ) from None
    except WorkerLost as error:
        raise HTTPException(status.HTTP_503_SERVICE_UNAVAILABLE, str(error)) from None


def _file_kind(file_name: str) -> str:
    return FilePath(file_name).suffix.lstrip(".")


@router.get(
    "/{name}/analysis",
    responses=ANALYSIS_ERRORS,
    summary="Figures of merit of one recording (end-point error, path length and deviation, slip, "
    "per-wheel residuals) and the URLs of its plots (PNG) and tables (CSV)",
)
async def recording_analysis(runtime: RuntimeDep, name: RecordingName) -> dict[str, Any]:
    """Made on the first request (seconds for a long recording), then served from the cache.
    Figures that cannot be formed (no truth, no nominal path, too short to measure slip) are null.
    Lengths [m], angles [deg], slip and end error in %. worker_pid: the process that made the
    report (the analysis worker, not the server)."""
    report = await _report(runtime, name)
    stem = FilePath(name).stem
    metrics = json.loads((report.directory / f"{stem}_metrics.json").read_text())  # a few kB
    base = f"{PREFIX}/{name}/analysis"
    return {
        "recording": name,
        "label": metrics.get("label"),
        "metrics": metrics.get("metrics", {}),
        "files": [{"name": f, "kind": _file_kind(f), "url": f"{base}/{f}"} for f in report.files],
        "worker_pid": report.worker_pid,
    }


@router.get(
    "/{name}/analysis/{file}",
    response_class=FileResponse,
    responses={
        200: {"content": {"image/png": {}, "text/csv": {}, "application/json": {}}, "description": "A report file"},
        **ANALYSIS_ERRORS,
    },
    summary="One file of a recording's report: a plot (PNG), a table (CSV) or the metrics (JSON)",
)
async def recording_analysis_file(runtime: RuntimeDep, name: RecordingName, file: ReportFile) -> FileResponse:
    report = await _report(runtime, name)
    # Only names the report made are served: the request never builds a path of its own.
    if file not in report.files:
        raise HTTPException(
            status.HTTP_404_NOT_FOUND,
            f"no report file {file!r} for {name!r}; expected one of {', '.join(report.files)}",
        )
    target = report.directory / file
    return FileResponse(target, media_type=MEDIA_TYPES.get(target.suffix, "application/octet-stream"), filename=file)
