"""Replay: the timeline (play, pause, seek, speed) over recorded states, determinism, read-only."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from app.replay import Replay, ReplayPort, ReplayReadOnly
from backend.jsonable import plain
from recording import SessionRecorder, read_recording


class FakeClock:
    """A monotonic clock the test moves by hand [s]."""

    def __init__(self) -> None:
        self.now = 100.0

    def __call__(self) -> float:
        return self.now


@pytest.fixture
def recording(tmp_path, make_state):
    recorder = SessionRecorder(tmp_path, fsync=False)
    recorder.start({"session": "sim"})
    states = [make_state(k) for k in range(300)]  # t = 12.50 .. 15.49 s, trace epochs 0, 1, 2
    for state in states:
        recorder.record(state)
    info = recorder.stop()
    return tmp_path / info.name, [dataclasses.replace(s, backend=plain(s.backend)) for s in states]


def test_state_at_holds_the_last_tick(recording):
    path, states = recording
    replay = Replay.open(path)
    assert replay.start == states[0].time and replay.end == states[-1].time
    assert replay.state_at(0.0) == states[0]  # before the start: the first tick
    assert replay.state_at(1e6) == states[-1]  # after the end: the last tick
    for k in (0, 1, 57, 299):
        assert replay.state_at(states[k].time) == states[k]
        if k < 299:
            between = 0.5 * (states[k].time + states[k + 1].time)
            assert replay.state_at(between) == states[k]


def test_timeline_play_pause_speed_seek(recording):
    path, states = recording
    clock = FakeClock()
    replay = Replay(read_recording(path), clock=clock)
    assert replay.position() == replay.start and not replay.playing

    replay.play()
    clock.now += 1.0
    assert replay.position() == pytest.approx(replay.start + 1.0)
    replay.set_speed(2.0)
    clock.now += 0.5
    assert replay.position() == pytest.approx(replay.start + 2.0)
    replay.pause()
    clock.now += 10.0
    assert replay.position() == pytest.approx(replay.start + 2.0) and not replay.playing
    assert replay.current_state() == states[200]

    assert replay.seek(13.0) == 13.0
    assert replay.current_state().time == pytest.approx(13.0)
    replay.play()
    clock.now += 100.0  # runs off the end: the replay stops on the last tick
    assert replay.position() == replay.end and not replay.playing
    assert replay.current_state().time == states[-1].time
    replay.play()  # from the end, play starts over
    assert replay.position() == replay.start and replay.playing

    assert replay.terrain is None  # the made-up backend reports no terrain
    status = replay.status()
    assert status["ticks"] == 300 and status["recording"] == path.name and status["speed"] == 2.0


def test_replays_are_deterministic(recording):
    path, _states = recording

    def run() -> list:
        clock = FakeClock()
        replay = Replay(read_recording(path), clock=clock)
        shown = []
        script = [("play", None), ("speed", 1.7), ("seek", 14.2), ("speed", 0.3), ("pause", None), ("seek", 12.9), ("play", None)]
        for action, value in script:
            for _ in range(25):  # a 30 Hz scene between two operator actions
                clock.now += 1.0 / 30.0
                shown.append(replay.current_state())
            if action == "play":
                replay.play()
            elif action == "pause":
                replay.pause()
            elif action == "speed":
                replay.set_speed(value)
            else:
                replay.seek(value)
        return shown

    first, second = run(), run()
    assert first == second
    assert len({s.time for s in first}) > 50  # it really moved through the recording


def test_backward_seek_asks_the_scene_to_clear_its_traces(recording):
    path, states = recording
    replay = Replay(read_recording(path), clock=FakeClock())
    replay.seek(13.6)
    epoch = replay.current_state().trace_epoch
    assert epoch == states[110].trace_epoch
    replay.seek(14.0)  # forward: the trace continues
    assert replay.current_state().trace_epoch == states[150].trace_epoch
    replay.seek(13.0)  # backward: a new epoch, so the live scene's traces clear
    assert replay.current_state().trace_epoch not in {s.trace_epoch for s in states}

    traces = replay.traces_until(13.6)
    odometry = traces["odometry"]
    # Since the last recorded clear (epoch 1 starts at tick 100) up to the tick shown at 13.6 s.
    np.testing.assert_allclose(odometry[:, 0], [s.time for s in states[100:111]])
    np.testing.assert_allclose(odometry[:, 1], [s.odometry_pose[0] for s in states[100:111]])
    assert traces["truth"].shape == (6, 3)  # only the ticks that had a truth (every other one)


def test_replay_port_is_read_only(recording):
    path, _states = recording
    replay = Replay.open(path, clock=FakeClock())
    port = ReplayPort(replay)
    for call in (
        lambda: port.drive(np.zeros(3), "client"),
        lambda: port.drive_icr(0.0, 1.0, 0.1, "client"),
        lambda: port.set_mode("in_place"),
        lambda: port.set_policy("twist"),
        lambda: port.set_speed_limits(0.1, 0.1),
        lambda: port.reset(),
    ):
        with pytest.raises(ReplayReadOnly, match="read-only"):
            call()
    port.estop("client")  # never fails: nothing moves anyway
    port.release_estop("client", 1)
    assert port.snapshot() == replay.current_state()
    port.clear_traces()
    assert port.snapshot().trace_epoch != replay.state_at(replay.position()).trace_epoch


def test_bad_timeline_input(recording, tmp_path):
    path, _states = recording
    replay = Replay.open(path)
    with pytest.raises(ValueError, match="seek time"):
        replay.seek(math.nan)
    with pytest.raises(ValueError, match="speed"):
        replay.set_speed(0.0)
    with pytest.raises(ValueError, match="speed"):
        replay.set_speed(100.0)
    empty = SessionRecorder(tmp_path / "empty", fsync=False)
    empty.start({})
    info = empty.stop()
    with pytest.raises(ValueError, match="no ticks"):
        Replay.open(tmp_path / "empty" / info.name)


def test_replay_feeds_the_live_scene(recording):
    """The scene the live app uses takes replayed states as they are."""
    import viser

    from app.scene import RoverScene
    from description.robot import urdf_path
    from kinematics import RoverGeometry

    path, states = recording
    replay = Replay.open(path, clock=FakeClock())
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    try:
        scene = RoverScene(server, RoverGeometry.archimede("low_grousers"), urdf_path("low_grousers"), ReplayPort(replay))
        checked = 0
        for t in (12.5, 13.0, 14.0, 13.2):
            replay.seek(t)
            state = replay.current_state()
            scene.update(state)
            if state.truth_pose is not None:
                np.testing.assert_allclose(server.scene.get_handle_by_name("/rover").position, state.truth_pose[:3], atol=1e-6)
                checked += 1
        scene.close()
        # Without a truth pose in the replayed states the loop above would check nothing.
        assert checked, "no replayed state carried a truth pose"
    finally:
        server.stop()


@pytest.fixture
def live_loop():
    """The real control loop over the real simulator (not started: requests are only recorded)."""
    from control import ControlLoop
    from control.config import ControlConfig
    from kinematics import RoverGeometry
    from sim.backend import SimBackend
    from sim.world import SimConfig

    backend = SimBackend(SimConfig(), realtime=True)
    backend.start()
    control = ControlLoop(backend, RoverGeometry.archimede("low_grousers"), ControlConfig())
    try:
        yield control
    finally:
        control.stop()
        backend.close()


def test_the_scene_port_refuses_motion_during_a_replay_but_the_estop_reaches_the_live_loop(recording, live_loop):
    from app.runtime import PortSwitch

    path, _states = recording
    replay = Replay.open(path, clock=FakeClock())
    port = PortSwitch(live_loop)
    port.set_mode("in_place")
    assert live_loop.mode == "in_place" and not port.replaying

    port.use(ReplayPort(replay))
    assert port.replaying and port.snapshot() == replay.current_state()
    for call in (
        lambda: port.set_mode("lateral"),
        lambda: port.drive(np.array([0.1, 0.0, 0.0]), "viser:1"),
        lambda: port.drive_icr(0.0, 1.0, 0.1, "viser:1"),
        lambda: port.reset(),
    ):
        with pytest.raises(ReplayReadOnly, match="read-only"):
            call()
    assert live_loop.mode == "in_place" and live_loop.requested_twist() == (0.0, 0.0, 0.0)
    port.estop("viser:1")
    assert live_loop.estop_latched  # a replay on screen never swallows a stop
    with pytest.raises(ReplayReadOnly, match="back to live"):
        port.release_estop("viser:1", live_loop.estop_generation)
    assert live_loop.estop_latched

    port.use(None)
    assert not port.replaying and port.snapshot() == live_loop.snapshot()
    port.release_estop("viser:1", live_loop.estop_generation)
    assert not live_loop.estop_latched


def test_the_scene_port_refuses_a_release_that_names_no_press(live_loop):
    """The viewer panel's path: a release without a generation is refused, live or replaying,
    and the latch stays."""
    from app.runtime import PortSwitch

    port = PortSwitch(live_loop)
    port.estop("viser:1")
    with pytest.raises(ValueError, match="generation is required"):
        port.release_estop("viser:1", None)
    assert live_loop.estop_latched
    with pytest.raises(TypeError, match="generation"):
        port.release_estop("viser:1")  # the old call, without one
    assert live_loop.estop_latched


def test_the_scene_port_passes_the_tab_source_so_the_lease_is_checked(live_loop):
    from app.runtime import PortSwitch
    from control.lease import LeaseError

    port = PortSwitch(live_loop)
    live_loop.take_control("ws:7")
    for call in (
        lambda: port.set_mode("lateral", source="viser:1"),
        lambda: port.set_policy("twist", source="viser:1"),
        lambda: port.set_speed_limits(0.2, 0.5, source="viser:1"),
        lambda: port.reset(source="viser:1"),
    ):
        with pytest.raises(LeaseError):
            call()
    assert live_loop.mode != "lateral" and live_loop.policy == "paper"
    live_loop.release_control("ws:7")
    port.set_mode("lateral", source="viser:1")
    assert live_loop.mode == "lateral"
