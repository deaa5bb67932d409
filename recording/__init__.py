"""Session recording to MCAP files that Foxglove opens, and the reader that turns them back into
time series and RoverStates.

One recording is one MCAP file (zstd chunks, CRCs, message indexes, summary): standard ROS 2
channels in CDR for Foxglove's panels, and the project's JSON channels, which together hold
every RoverState field. A crash loses at most the last flush period (1 s by default).

- recording.schemas: the topics, ROS 2 message definitions and JSON schemas;
- recording.cdr: the ROS 2 CDR encoding of the standard messages (mcap_ros2's encoder);
- recording.encoders: one RoverState as the messages of every channel;
- recording.scene: the ICR picture as Foxglove SceneUpdates and the robot description, for the
  recorder and the live Foxglove server alike;
- recording.writer: SessionRecorder, the queue and writer thread behind the control loop;
- recording.catalogue: file names, the listing and the look-up of a recording by name;
- recording.reader: read_recording -> RecordingData (time series, and RoverStates again).

Imports kinematics, backend and description only (and the Foxglove SDK's message types). Units: SI, radians; wheel order FL, FR, RL, RR; REP-103.
"""

from __future__ import annotations

from .catalogue import (
    MCAP_MAGIC,
    NAME_PATTERN,
    RecordingInfo,
    list_recordings,
    recording_path,
)
from .errors import RecordingError
from .reader import RecordingData, read_recording
from .schemas import PROJECT_CHANNELS, STANDARD_CHANNELS
from .writer import SessionRecorder

__all__ = [
    "MCAP_MAGIC",
    "NAME_PATTERN",
    "PROJECT_CHANNELS",
    "STANDARD_CHANNELS",
    "RecordingData",
    "RecordingError",
    "RecordingInfo",
    "SessionRecorder",
    "list_recordings",
    "read_recording",
    "recording_path",
]
