"""The ICR picture and the robot description in a recording: /archimede/regions holds decodable
foxglove.SceneUpdates (read back with nothing but the file's own protobuf schema) with the
recorded mode's region polygons, the axle lines and the wheel arrows of the recorded ticks, and
/robot_description the URDF once; a recording without these channels (written before them) reads
back as before."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
from foxglove.messages import SceneUpdate
from hypothesis import given, settings
from hypothesis import strategies as st
from mcap.reader import make_reader
from mcap.writer import Writer
from mcap_ros2.decoder import DecoderFactory

from description.drawing import RegionMesh, axle_segments, finite_icr, region_parts, wheel_arrows
from description.robot import generate_urdf
from kinematics import solve
from recording import SessionRecorder, read_recording
from recording.scene import SceneStream
from recording.schemas import REGIONS_TOPIC, ROBOT_DESCRIPTION_TOPIC
from tests.recording.conftest import GEOMETRY, synthetic_state
from tests.scene_messages import axle_ends, mode_of, protobuf_class, urdf_frames

WHEEL_XY = np.asarray(GEOMETRY.wheel_positions, dtype=float)


def _record(directory: Path, states) -> Path:
    recorder = SessionRecorder(directory, fsync=False)
    recorder.start({"session": "sim"})
    for state in states:
        assert recorder.record(state)
    return Path(directory) / recorder.stop().name


def _pictures(path: Path) -> list[tuple[float, dict]]:
    """(the tick's RoverState.time [s], {entity id: entity}) of every SceneUpdate in the file,
    joined to its tick through /archimede/drive's time at the same log time."""
    with path.open("rb") as handle:
        reader = make_reader(handle)
        times, updates = {}, []
        for schema, channel, message in reader.iter_messages(topics=["/archimede/drive", REGIONS_TOPIC]):
            if channel.topic == REGIONS_TOPIC:
                assert (channel.message_encoding, schema.name, schema.encoding) == ("protobuf", "foxglove.SceneUpdate", "protobuf")
                scene_update = protobuf_class(schema.name, schema.data)
                updates.append((message.log_time, scene_update.FromString(message.data)))
            else:
                times[message.log_time] = json.loads(message.data)["time"]
    return [(times[log_time], {e.id: e for e in update.entities}) for log_time, update in updates]


def test_a_recording_holds_the_mode_s_regions_and_the_ticks_overlays(tmp_path):
    states = [synthetic_state(k) for k in range(260)]  # the mode changes every 25 ticks
    by_time = {s.time: s for s in states}
    pictures = _pictures(_record(tmp_path, states))

    modes_seen = set()
    for t, entities in pictures:
        state = by_time[t]
        if "regions" in entities:
            regions = entities["regions"]
            assert mode_of(regions) == state.mode and regions.frame_id == "base_link" and regions.frame_locked
            meshes = [p for p in region_parts(state.mode, GEOMETRY) if isinstance(p, RegionMesh)]
            assert [len(tri.points) for tri in regions.triangles] == [3 * len(m.faces) for m in meshes]
            modes_seen.add(state.mode)
        if "axles" in entities:
            steer = np.array([w.steer for w in state.wheels])
            projected = finite_icr(state.icr)
            expected = axle_segments(WHEEL_XY, steer, None if projected is None else np.array(projected))
            np.testing.assert_allclose(axle_ends(entities["axles"]), expected, atol=1e-9)
            arrows = wheel_arrows(WHEEL_XY, steer, [w.speed for w in state.wheels], GEOMETRY.wheel_radius)
            assert len(entities["wheel_velocity"].arrows) == (0 if arrows is None else 4)
            icr_balls = [(b.pose.position.x, b.pose.position.y) for b in entities["icr"].spheres]
            assert icr_balls == [icr for icr in (finite_icr(state.icr_commanded), projected) if icr is not None]
    assert modes_seen == {"symmetric_ackermann", "general_ackermann"}
    # Each mode change is drawn at the very tick it happens.
    changes = [s.time for prev, s in zip(states, states[1:], strict=False) if s.mode != prev.mode]
    drawn = {t for t, entities in pictures if "regions" in entities}
    assert changes and set(changes) <= drawn
    # The overlays change every tick here, yet are written at most at the viser scene's rate.
    overlay_times = [t for t, entities in pictures if "axles" in entities]
    assert len(overlay_times) < 0.5 * len(states) and min(np.diff(overlay_times)) >= 1 / 30 - 1e-9


def test_the_robot_description_is_recorded_once_and_is_the_urdf(tmp_path):
    path = _record(tmp_path, [synthetic_state(k) for k in range(20)])
    with path.open("rb") as handle:
        reader = make_reader(handle, decoder_factories=[DecoderFactory()])
        messages = list(reader.iter_decoded_messages(topics=[ROBOT_DESCRIPTION_TOPIC, "/tf"]))
    descriptions = [m for m in messages if m.channel.topic == ROBOT_DESCRIPTION_TOPIC]
    assert len(descriptions) == 1 and descriptions[0].schema.name == "std_msgs/msg/String"
    assert descriptions[0].message.log_time == min(m.message.log_time for m in messages)  # before any other tick
    urdf = descriptions[0].decoded_message.data
    assert urdf == generate_urdf(GEOMETRY)
    root, _links, _movable = urdf_frames(urdf)
    tf = next(m for m in messages if m.channel.topic == "/tf").decoded_message
    assert root in {t.child_frame_id for t in tf.transforms}


def test_a_recording_without_the_new_channels_reads_back_the_same(tmp_path):
    """A file as the recorder wrote it before /archimede/regions and /robot_description."""
    states = [synthetic_state(k) for k in range(60)]
    path = _record(tmp_path, states)
    old = tmp_path / "old.mcap"
    with path.open("rb") as source, old.open("wb") as target:
        reader = make_reader(source)
        writer = Writer(target)
        writer.start(profile="ros2", library="archimede-teleop")
        for record in reader.iter_metadata():
            writer.add_metadata(record.name, record.metadata)
        schema_ids, channel_ids = {}, {}
        for schema, channel, message in reader.iter_messages():
            if channel.topic in (REGIONS_TOPIC, ROBOT_DESCRIPTION_TOPIC):
                continue
            if schema.id not in schema_ids:
                schema_ids[schema.id] = writer.register_schema(schema.name, schema.encoding, schema.data)
            if channel.id not in channel_ids:
                channel_ids[channel.id] = writer.register_channel(channel.topic, channel.message_encoding, schema_ids[schema.id])
            writer.add_message(channel_ids[channel.id], message.log_time, message.data, message.publish_time)
        writer.finish()
    assert read_recording(old).states() == read_recording(path).states()
    assert len(read_recording(old)) == len(states)


@settings(max_examples=60, deadline=None)
@given(
    x=st.floats(-3.0, 3.0),
    y=st.floats(-3.0, 3.0).filter(lambda v: abs(v) > 0.05),
)
def test_the_axle_lines_meet_at_the_icr_the_rover_turns_about(x, y):
    """Steered by the kinematics about an admissible ICR, every wheel's axle line, as drawn,
    ends at that ICR (or at the wheel itself when the ICR is its contact point)."""
    solution = solve("general_ackermann", np.array([y, -x, 1.0]), GEOMETRY)
    icr = finite_icr(solution.icr[0])
    if icr is None:
        return
    ends = axle_segments(WHEEL_XY, solution.steer[0], np.array(icr))[:, 1]
    assert np.all(np.hypot(ends[:, 0] - icr[0], ends[:, 1] - icr[1]) < 1e-6)


def test_the_stream_sends_the_regions_on_start_every_second_and_after_a_resend():
    stream = SceneStream(GEOMETRY)  # SCENE_REPEAT_S = 1 s: every 100 ticks of 10 ms
    schema = SceneUpdate.get_schema()
    scene_update = protobuf_class(schema.name, bytes(schema.data))
    ids = []
    for k in range(220):
        if k == 150:
            stream.resend()
        state = dataclasses.replace(synthetic_state(k), mode="parallel")  # one mode throughout
        update = stream.update(state, 10**9 + k)
        ids.append(set() if update is None else {e.id for e in scene_update.FromString(update).entities})
    assert [k for k, entity_ids in enumerate(ids) if "regions" in entity_ids] == [0, 100, 150]
    assert ids[150] == {"regions", "icr", "axles", "wheel_velocity"}
