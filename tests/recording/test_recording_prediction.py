"""The predictive display's values in a recording: predicted_pose and link_delay come back as
they went in (the drawn path does not: it is display-only and not compared)."""

from __future__ import annotations

import dataclasses
import math

from backend.jsonable import plain
from recording import SessionRecorder, read_recording


def test_predicted_pose_and_link_delay_round_trip(tmp_path, make_state):
    states = []
    for k in range(60):
        state = make_state(k)
        if k % 3:  # some ticks with a delayed link and a prediction, some without
            state = dataclasses.replace(
                state, link_delay=1.3, predicted_pose=(0.01 * k, -0.02 * k, math.remainder(0.05 * k, 2 * math.pi)),
                predicted_path=((0.0, 0.0), (0.01 * k, -0.02 * k)),
            )
        states.append(state)
    recorder = SessionRecorder(tmp_path, fsync=False)
    recorder.start({"session": "sim"})
    for state in states:
        assert recorder.record(state)
    data = read_recording(tmp_path / recorder.stop().name)
    back = data.states()
    assert back == [dataclasses.replace(s, backend=plain(s.backend)) for s in states]
    assert [s.link_delay for s in back] == [1.3 if k % 3 else None for k in range(60)]
    assert back[1].predicted_pose == (0.01, -0.02, 0.05) and back[0].predicted_pose is None
    assert all(s.predicted_path == () for s in back), "the drawn path is not recorded"
