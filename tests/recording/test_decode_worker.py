"""A replay's recording is decoded in the analysis worker process, not in the server's threads:
the data comes back equal to an in-process read, from a process that is not this one, and a
file that is not a recording fails with the reader's own error."""

from __future__ import annotations

import dataclasses
import os

import numpy as np
import pytest

from app.analysis_worker import AnalysisWorker
from recording import RecordingError, SessionRecorder, read_recording


@pytest.fixture(scope="module")
def worker():
    worker = AnalysisWorker()
    yield worker
    worker.close()


def _recording(directory, make_state, count=200):
    recorder = SessionRecorder(directory, fsync=False)
    recorder.start({"session": "sim"})
    for k in range(count):
        recorder.record(make_state(k))
    return directory / recorder.stop().name


def test_the_worker_decodes_a_recording_as_the_reader_does_in_another_process(worker, tmp_path, make_state):
    path = _recording(tmp_path, make_state)
    decoded = worker.decode(path).result(timeout=120)
    here = read_recording(path)
    assert len(decoded) == len(here) == 200
    for field in dataclasses.fields(here):
        np.testing.assert_equal(getattr(decoded, field.name), getattr(here, field.name), err_msg=field.name)
    pids = {process.pid for process in (worker._pool._processes or {}).values()}
    assert pids and os.getpid() not in pids


def test_a_file_that_is_not_a_recording_fails_with_the_readers_error(worker, tmp_path):
    bogus = tmp_path / "20260101-000000-bogus.mcap"
    bogus.write_bytes(b"not an mcap file at all")
    with pytest.raises(RecordingError):
        worker.decode(bogus).result(timeout=120)
