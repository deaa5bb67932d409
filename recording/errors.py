"""The one error of the recording package."""

from __future__ import annotations


class RecordingError(RuntimeError):
    """A recording cannot be started, written or read; the message says why and what to do."""
