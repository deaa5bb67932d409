"""Recording analysis, and the decoding of a recording for replay, in a worker process, off
the server's threads.

Reading a recording's MCAP and plotting its report take seconds of pure-Python work for a long
recording (about 3 s of CPU for 60 s at 100 Hz). In a thread of the server that work would hold
the GIL against the 100 Hz control loop; here it runs in one separate worker process instead.
The worker is spawned, not forked: the server runs threads (the control loop, viser, PyBullet's
client), and a forked copy of a threaded process can deadlock on a lock some thread held. It
imports this module, the recording reader (recording: numpy, mcap) and experiments.report
(matplotlib's Agg canvas, no pyplot), plus the server's entry module as spawning does (app.cli,
light at import); never the server, viser or PyBullet. So it starts in about a second, on the
first analysis asked for.

The report cache: a recording's report is made once, into <recordings>/.analysis/<stem>/, and
remade when the recording's size or modification time differs from the ones its manifest
(manifest.json: source stamp, files, worker_pid) was made from. The worker builds a report in a
temporary directory and renames it into place, so a reader never sees half a report (and
removes what a worker killed mid-build left, at its next build of that recording).

Failures: a recording that cannot be read or analysed raises AnalysisFailed (the route's 422);
one removed meanwhile, FileNotFoundError. A worker process that dies (crashed, or killed, e.g.
by the kernel's out-of-memory killer) fails the analyses it was given, and the next request
that finds it dead, with WorkerLost; the next analysis after that starts a new worker. A report
being made when the server stops is abandoned (its worker is terminated, so Ctrl-C is prompt).

    worker = AnalysisWorker()
    report = worker.report(path).result()   # concurrent.futures.Future[Report]
    worker.close()
"""

from __future__ import annotations

import concurrent.futures
import dataclasses
import json
import multiprocessing
import multiprocessing.connection
import os
import shutil
import signal
import tempfile
import threading
from concurrent.futures.process import BrokenProcessPool
from pathlib import Path

from experiments.report import write_report
from experiments.runs import RunSeries
from recording import RecordingError, read_recording

#: The report cache, beside the recordings (the listing skips it: it is not a *.mcap file).
CACHE_DIR = ".analysis"
#: What a report directory was made from, and which files it holds.
MANIFEST = "manifest.json"
#: Worker processes: one, so analyses queue and a report is never built twice at once.
WORKERS = 1
#: How long close() waits for a terminated worker and the pool's manager thread to end [s].
CLOSE_TIMEOUT = 5.0


class AnalysisFailed(ValueError):
    """The recording cannot be read or analysed; the message says which and why."""


class WorkerLost(RuntimeError):
    """The analysis worker process died (or the worker is closed); the message says what to do."""


@dataclasses.dataclass(frozen=True)
class Report:
    """A recording's report: its directory, its files' names and the pid of the process that
    made it (the analysis worker's, never the server's; a report cached by an earlier server
    run keeps the pid it was made by)."""

    directory: Path
    files: tuple[str, ...]
    worker_pid: int | None

    @classmethod
    def from_manifest(cls, directory: Path, manifest: dict) -> Report:
        return cls(directory, tuple(manifest["files"]), manifest.get("worker_pid"))


def source_stamp(recording: Path) -> dict:
    """What a report is made from: the recording's name, size [bytes] and mtime [ns]."""
    stat = recording.stat()
    return {"recording": recording.name, "size_bytes": stat.st_size, "mtime_ns": stat.st_mtime_ns}


def report_dir(recording: Path) -> Path:
    return recording.parent / CACHE_DIR / recording.stem


def cached_report(recording: Path, stamp: dict) -> Report | None:
    """The report of `recording` if one made from `stamp` is in the cache, else None."""
    directory = report_dir(recording)
    try:
        manifest = json.loads((directory / MANIFEST).read_text())
    except (OSError, ValueError):
        return None
    if not isinstance(manifest, dict) or manifest.get("source") != stamp:
        return None
    return Report.from_manifest(directory, manifest)


def build_report(recording: str, stamp: dict) -> dict:
    """Make the report of `recording` (a path) into the cache; its manifest. Runs in the worker.

    AnalysisFailed when the recording cannot be read or analysed; FileNotFoundError when it is
    gone. A module-level function of a module that is cheap to import: the worker runs it."""
    path = Path(recording)
    cached = cached_report(path, stamp)  # made since the server looked: nothing to do
    if cached is not None:
        return {"source": stamp, "files": list(cached.files), "worker_pid": cached.worker_pid}
    directory = report_dir(path)
    directory.parent.mkdir(parents=True, exist_ok=True)
    build = _new_build_dir(directory.parent, path.stem)
    try:
        try:
            out = write_report(RunSeries.from_recording(read_recording(path)), build, stem=path.stem)
        except (RecordingError, ValueError, IndexError) as error:
            raise AnalysisFailed(f"recording {path.name!r} cannot be analysed: {error}") from None
        manifest = {"source": stamp, "files": sorted(Path(f).name for f in out["files"]), "worker_pid": os.getpid()}
        (build / MANIFEST).write_text(json.dumps(manifest, sort_keys=True))
        if directory.exists():
            shutil.rmtree(directory)
        build.rename(directory)
    finally:
        if build.exists():
            shutil.rmtree(build, ignore_errors=True)
    return manifest


def _new_build_dir(cache: Path, stem: str) -> Path:
    """A new, empty .<stem>+<pid>+<random> directory in `cache` to build a report in. Build
    directories of `stem` left by a worker that died mid-build (their pid is gone) are removed
    first. '+' is in no recording name, so one stem's builds never match another's."""
    prefix = f".{stem}+"
    for entry in cache.iterdir():
        pid = entry.name[len(prefix) :].split("+", 1)[0] if entry.name.startswith(prefix) else ""
        if pid.isdigit() and not _running(int(pid)):
            shutil.rmtree(entry, ignore_errors=True)
    return Path(tempfile.mkdtemp(prefix=f"{prefix}{os.getpid()}+", dir=cache))


def _running(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # someone else's process
        return True
    return True


#: How much lower than the server a worker runs (os.nice increment).
WORKER_NICENESS = 10


def init_worker() -> None:
    """In a worker (this one's, and app.calibration_jobs'), at its start: leave Ctrl-C to the
    server (a terminal sends SIGINT to the whole process group; the server stops the worker
    itself), and exit when the server dies without stopping it (SIGKILL), rather than linger as
    an orphan. It also runs at a lower priority: a worker keeps a core busy for seconds (a
    calibration for minutes), and a process of its own removes GIL contention with the control
    loop, not CPU contention on a two-core machine."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if hasattr(os, "nice"):
        os.nice(WORKER_NICENESS)
    parent = multiprocessing.parent_process()
    if parent is not None:

        def exit_with_parent() -> None:
            multiprocessing.connection.wait([parent.sentinel])
            os._exit(1)

        threading.Thread(target=exit_with_parent, name="exit-with-server", daemon=True).start()


class AnalysisWorker:
    """Recording reports, made in one spawned worker process (started on the first report
    asked for, and again after it has died). report() may be called from any thread, and never
    blocks on an analysis: it returns a future. Requests for one recording in one state share
    one build. close() at the server's stop."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._pool: concurrent.futures.ProcessPoolExecutor | None = None
        self._closed = False
        # (path, size, mtime) -> the future every request for that build waits on
        self._builds: dict[tuple, concurrent.futures.Future] = {}

    def report(self, recording: Path) -> concurrent.futures.Future:
        """The Report of `recording` (an existing file), as a future: already done when the cache
        holds it, else done when the worker has made it. The future fails with AnalysisFailed,
        FileNotFoundError or WorkerLost (see the module's docstring)."""
        stamp = source_stamp(recording)
        cached = cached_report(recording, stamp)
        if cached is not None:
            done: concurrent.futures.Future = concurrent.futures.Future()
            done.set_result(cached)
            return done
        key = (str(recording), stamp["size_bytes"], stamp["mtime_ns"])
        with self._lock:
            if self._closed:
                raise WorkerLost("the analysis worker is stopped: the server is shutting down")
            shared = self._builds.get(key)
            if shared is not None:
                return shared
            pool = self._pool_locked()
            shared = concurrent.futures.Future()
            try:
                submitted = pool.submit(build_report, str(recording), stamp)
            except BrokenProcessPool:
                self._discard(pool)
                raise WorkerLost(self._lost_message(recording, "had died since the last analysis")) from None
            self._builds[key] = shared
        submitted.add_done_callback(lambda future: self._finish(key, pool, recording, future, shared))
        return shared

    def decode(self, recording: Path) -> concurrent.futures.Future:
        """The RecordingData of `recording`, decoded in the worker (a replay's data: the MCAP
        decode is the slow part, seconds of pure Python for a long recording; the server only
        unpickles the arrays). The future fails with RecordingError or ValueError for a file
        that is not a readable recording, FileNotFoundError, or WorkerLost."""
        with self._lock:
            if self._closed:
                raise WorkerLost("the analysis worker is stopped: the server is shutting down")
            pool = self._pool_locked()
            try:
                submitted = pool.submit(read_recording, str(recording))
            except BrokenProcessPool:
                self._discard(pool)
                raise WorkerLost(self._lost_message(recording, "had died since the last request", "read")) from None
        shared: concurrent.futures.Future = concurrent.futures.Future()

        def finish(future: concurrent.futures.Future) -> None:
            error = None if future.cancelled() else future.exception()
            if future.cancelled() or isinstance(error, BrokenProcessPool):
                with self._lock:
                    self._discard(pool)
                shared.set_exception(WorkerLost(self._lost_message(recording, "died while reading it", "read")))
            elif error is not None:
                shared.set_exception(error)
            else:
                shared.set_result(future.result())

        submitted.add_done_callback(finish)
        return shared

    def _pool_locked(self) -> concurrent.futures.ProcessPoolExecutor:
        """The worker pool, started now if there is none (holding the lock)."""
        if self._pool is None:
            self._pool = concurrent.futures.ProcessPoolExecutor(
                max_workers=WORKERS, mp_context=multiprocessing.get_context("spawn"), initializer=init_worker
            )
        return self._pool

    def _finish(self, key, pool, recording: Path, future: concurrent.futures.Future, shared) -> None:
        """Hand the worker's answer to the shared future (in the pool's manager thread)."""
        with self._lock:
            self._builds.pop(key, None)
        if future.cancelled():
            shared.set_exception(WorkerLost("the analysis was abandoned: the server is shutting down"))
            return
        error = future.exception()
        if isinstance(error, BrokenProcessPool):
            with self._lock:
                self._discard(pool)
                closed = self._closed
            if closed:
                shared.set_exception(WorkerLost("the analysis was abandoned: the server is shutting down"))
            else:
                shared.set_exception(WorkerLost(self._lost_message(recording, "died while analysing it")))
        elif error is not None:
            shared.set_exception(error)
        else:
            shared.set_result(Report.from_manifest(report_dir(recording), future.result()))

    def _discard(self, pool) -> None:
        """Forget a dead pool (holding the lock), so the next report starts a new worker. A broken
        pool shuts itself down: it fails its futures, then reaps its process."""
        if self._pool is pool:
            self._pool = None

    @staticmethod
    def _lost_message(recording: Path, what: str, job: str = "analysed") -> str:
        return (
            f"the analysis worker process {what} (crashed, or killed: out of memory?) and {recording.name!r} was "
            f"not {job}; a new worker starts with the next request: try again"
        )

    def close(self) -> None:
        """Stop the worker: queued analyses are cancelled and one being made is abandoned (its
        process is terminated: ProcessPoolExecutor would wait for it, and a report of a long
        recording would hold the server's stop for as long). Idempotent."""
        with self._lock:
            self._closed = True
            pool, self._pool = self._pool, None
        if pool is None:
            return
        # The pool forgets its processes and its manager thread at shutdown: take them first
        # (private attributes; Python 3.14's terminate_workers() does the same).
        processes = list((pool._processes or {}).values())
        manager = pool._executor_manager_thread
        pool.shutdown(wait=False, cancel_futures=True)
        for process in processes:
            process.terminate()
        for process in processes:
            process.join(CLOSE_TIMEOUT)
        if manager is not None:
            manager.join(CLOSE_TIMEOUT)
