"""Soil calibrations asked for from the page, run in a spawned worker process, off the server.

A calibration replays recordings in the simulation tens of times (experiments.calibration):
seconds to minutes of PyBullet and Python. In a thread of the server that would hold the GIL
against the 100 Hz control loop, so, as the recording analyses do (app.analysis_worker), it
runs in one worker process of its own (app.calibration_run.run_job), spawned (the server runs
threads; a forked copy of a threaded process can deadlock), one calibration at a time. Inside the worker the replays go
through experiments.executor.Executor in that process.

Each calibration gets a directory <recordings>/.calibration/<id>/ (the recordings listing skips
it: it is not a *.mcap file): progress.json, rewritten (atomically) after every simulated run,
is what the status reads while the fit runs; then experiments.calibration_report's files
(fitted_soil.toml, calibration.json, slip_vs_slope.png). A calibration that cannot be made (a
recording without slope or motion, say) fails with its CalibrationError's message; a worker
that dies fails its calibration with a message to try again. close() at the server's stop
terminates a calibration in progress (Ctrl-C must be prompt).
"""

from __future__ import annotations

import concurrent.futures
import dataclasses
import importlib
import json
import multiprocessing
import secrets
import threading
import time
from concurrent.futures.process import BrokenProcessPool
from pathlib import Path

from app.analysis_worker import init_worker
from experiments.calibration_report import PROGRESS_FILE, REPORT_FILE
from sim.soils import resolve_ground

#: The calibrations' directory, beside the recordings.
CACHE_DIR = ".calibration"
#: The module whose run_job the worker runs (imported there, by name).
WORKER_MODULE = "app.calibration_run"
#: Calibrations remembered (the oldest finished one is forgotten past this; its files stay).
KEEP = 20
#: How long close() waits for a terminated worker [s].
CLOSE_TIMEOUT = 5.0


class CalibrationBusy(RuntimeError):
    """A calibration is already running; the message names it."""


class CalibrationRefused(ValueError):
    """A calibration that cannot start (a start soil without a slip model); the message says why."""


def _run_in_worker(*args) -> list[str]:
    """The worker's entry: app.calibration_run.run_job, imported by name in the worker only, so
    that the server itself never loads the calibration's PyBullet (tests/app/test_import_floors)."""
    return importlib.import_module(WORKER_MODULE).run_job(*args)


@dataclasses.dataclass
class Job:
    """One calibration: its id, directory, what it fits, and the worker's future (of run_job)."""

    id: str
    directory: Path
    recordings: tuple[str, ...]
    start: str
    fit: tuple[str, ...]
    slope_deg: float | None
    future: concurrent.futures.Future
    started: float

    def status(self) -> dict:
        """state (running, done, failed), progress 0..1, runs / evaluations so far, message,
        the report (calibration.json) and files once done. Reads two small files."""
        out = {"id": self.id, "recordings": list(self.recordings), "start": self.start, "fit": list(self.fit),
               "slope_deg": self.slope_deg, "runs_simulated": 0, "evaluations": 0, "max_evaluations": 0,
               "progress": 0.0, "message": "", "report": None, "files": []}
        try:
            event = json.loads((self.directory / PROGRESS_FILE).read_text())
            out.update(runs_simulated=int(event["runs"]), evaluations=int(event["evaluations"]),
                       max_evaluations=int(event["max_evaluations"]))
        except (OSError, ValueError, KeyError, TypeError):
            pass  # no run finished yet
        if not self.future.done():
            fraction = out["evaluations"] / out["max_evaluations"] if out["max_evaluations"] else 0.0
            return {**out, "state": "running", "progress": min(0.99, fraction),
                    "message": f"{out['runs_simulated']} replays simulated"}
        error = None if self.future.cancelled() else self.future.exception()
        if self.future.cancelled() or isinstance(error, BrokenProcessPool):
            return {**out, "state": "failed", "message": "the calibration worker process died (crashed, or killed: "
                    "out of memory?) or the server is stopping; start the calibration again"}
        if error is not None:
            return {**out, "state": "failed", "message": str(error)}
        report = json.loads((self.directory / REPORT_FILE).read_text())
        return {**out, "state": "done", "progress": 1.0, "report": report, "files": list(self.future.result()),
                "message": f"fitted {', '.join(self.fit)}: rms gap {report['optimizer']['rms_before_pp']:.2f} -> "
                           f"{report['optimizer']['rms_after_pp']:.2f} percentage points"}


class CalibrationJobs:
    """The calibrations of one server: one at a time in a spawned worker process (started on
    the first calibration asked for). Any thread may call start() and get(); close() at stop."""

    def __init__(self, recordings_dir: Path | str) -> None:
        self.directory = Path(recordings_dir) / CACHE_DIR
        self._lock = threading.Lock()
        self._pool: concurrent.futures.ProcessPoolExecutor | None = None
        self._jobs: dict[str, Job] = {}
        self._closed = False

    def start(self, recordings: list[Path], start: str, fit: list[str], slope_deg: float | None) -> Job:
        """Start a calibration of `fit` from soil `start` on `recordings` (existing files).
        CalibrationBusy while another runs; CalibrationRefused for a start soil without a slip model."""
        soil, _ = resolve_ground(start)
        if not soil.deformable:
            raise CalibrationRefused(f"the start soil {start!r} is rigid ground: it has no slip model to fit")
        with self._lock:
            if self._closed:
                raise CalibrationBusy("the calibration worker is stopped: the server is shutting down")
            running = [job for job in self._jobs.values() if not job.future.done()]
            if running:
                raise CalibrationBusy(f"calibration {running[0].id} is still running; wait for it to finish")
            job_id = secrets.token_hex(4)
            directory = self.directory / job_id
            directory.mkdir(parents=True, exist_ok=False)
            if self._pool is None:
                self._pool = concurrent.futures.ProcessPoolExecutor(
                    max_workers=1, mp_context=multiprocessing.get_context("spawn"), initializer=init_worker)
            try:
                future = self._pool.submit(_run_in_worker, str(directory), [str(p) for p in recordings], start, list(fit),
                                           slope_deg)
            except BrokenProcessPool:
                self._pool = None
                raise CalibrationBusy("the calibration worker had died; try again (a new one starts)") from None
            future.add_done_callback(self._forget_broken_pool)
            job = Job(job_id, directory, tuple(p.name for p in recordings), start, tuple(fit), slope_deg, future,
                      time.time())
            self._jobs[job_id] = job
            while len(self._jobs) > KEEP:
                self._jobs.pop(next(iter(self._jobs)))
            return job

    def get(self, job_id: str) -> Job | None:
        with self._lock:
            return self._jobs.get(job_id)

    def _forget_broken_pool(self, future: concurrent.futures.Future) -> None:
        if not future.cancelled() and isinstance(future.exception(), BrokenProcessPool):
            with self._lock:
                self._pool = None  # the next calibration starts a new worker

    def close(self) -> None:
        """Stop the worker, terminating a calibration in progress. Idempotent."""
        with self._lock:
            self._closed = True
            pool, self._pool = self._pool, None
        if pool is None:
            return
        processes = list((pool._processes or {}).values())  # forgotten by shutdown(); see app.analysis_worker
        pool.shutdown(wait=False, cancel_futures=True)
        for process in processes:
            process.terminate()
        for process in processes:
            process.join(CLOSE_TIMEOUT)
