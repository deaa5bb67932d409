"""The calibration worker's job (app.calibration_jobs runs it in its spawned process): one
soil calibration (experiments.calibration) into its directory, with its progress on disk.

Imports the calibration, so PyBullet and scipy: only the worker imports this module."""

from __future__ import annotations

import json
import os
from pathlib import Path

from experiments.calibration import CalibrationError, calibrate, recorded_run
from experiments.calibration_report import PROGRESS_FILE, write_calibration
from experiments.executor import Executor
from sim.soils import resolve_ground


def run_job(directory: str, recordings: list[str], start: str, fit: list[str], slope_deg: float | None) -> list[str]:
    """Fit `fit` from soil `start` on `recordings` (paths) into `directory`; the names of the
    files written. progress.json there is rewritten (atomically) after each simulated run.
    CalibrationError when the calibration cannot be made (its message says why)."""
    out = Path(directory)
    progress_path = out / PROGRESS_FILE
    temporary = progress_path.with_suffix(".tmp")

    def progress(event: dict) -> None:
        temporary.write_text(json.dumps(event))
        os.replace(temporary, progress_path)

    for path in recordings:
        if not Path(path).is_file():
            raise CalibrationError(f"no recording named {Path(path).name!r}; GET /api/recordings lists the recordings")
    soil, _ = resolve_ground(start)
    runs = [recorded_run(path, slope_deg) for path in recordings]
    with Executor(1) as executor:
        result = calibrate(runs, soil, fit, executor=executor, progress=progress)
    return [Path(f).name for f in write_calibration(result, out)]
