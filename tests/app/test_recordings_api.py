"""Recording and replay through the API of a real `archimede serve` (simulation): record a drive
over the teleop WebSocket, stop, list, download, read the MCAP back with the mcap reader, replay
it and follow the play head, and every refusal (status, then body).

One server for the module, recording into a temporary directory; one recording made by a drive
of ~1 s is shared by the tests that read or replay it.
"""

from __future__ import annotations

import contextlib
import io
import json
import math
import threading
import time

import pytest
import websockets.sync.client
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from description.drawing import RegionMesh, region_parts
from kinematics import RoverGeometry
from recording import MCAP_MAGIC, PROJECT_CHANNELS, STANDARD_CHANNELS, read_recording
from tests.app.conftest import POLL_INTERVAL
from tests.scene_messages import mode_of, protobuf_class

#: Bound on waiting for a condition [s]; a healthy run meets it far sooner.
DEADLINE = 20.0
#: How far the drive goes [m] (about a second at DRIVE_SPEED, with the ramp).
DRIVE_DISTANCE = 0.15
DRIVE_SPEED = 0.2  # [m/s]
#: The rover at rest moves less than this between the last recorded tick and a later read [m].
AT_REST = 0.005
NOTE = "api test: straight drive"
JOINTS = [f"{w}_{kind}_joint" for kind in ("steer", "wheel") for w in ("fl", "fr", "rl", "rr")]


@pytest.fixture(scope="module")
def rec_dir(tmp_path_factory):
    return tmp_path_factory.mktemp("recordings")


@pytest.fixture(scope="module")
def server(launch, rec_dir):
    server = launch(env={"ARCHIMEDE_RECORDINGS_DIR": str(rec_dir)})
    yield server
    server.stop()


def _poll(fetch, predicate, what: str, deadline: float = DEADLINE):
    end = time.monotonic() + deadline
    while True:
        value = fetch()
        if predicate(value):
            return value
        if time.monotonic() > end:
            raise AssertionError(f"{what}: not seen within {deadline} s; last: {value}")
        time.sleep(POLL_INTERVAL)  # a poll interval inside the deadline loop, not a wait


@contextlib.contextmanager
def driving(server, vx: float, period: float = 0.05):
    """Hold a drive input over the teleop WebSocket (as a held key does: a drive frame every
    `period` s) while the block runs; the socket is read throughout, as a browser tab reads it."""
    with websockets.sync.client.connect(server.ws_url + "api/teleop", open_timeout=10) as ws:
        hello = json.loads(ws.recv(timeout=DEADLINE))
        assert hello["type"] == "hello" and hello["can_drive"] is True
        stop = threading.Event()

        def drain() -> None:
            with contextlib.suppress(Exception):
                for _ in ws:
                    pass

        def send() -> None:
            while not stop.is_set():
                with contextlib.suppress(Exception):
                    ws.send(json.dumps({"type": "drive", "vx": vx, "vy": 0.0, "wz": 0.0}))
                stop.wait(period)

        threads = [threading.Thread(target=drain, daemon=True), threading.Thread(target=send, daemon=True)]
        ws.send(json.dumps({"type": "take_control"}))
        server.wait_state(lambda s: s["lease_holder"] == hello["client_id"])
        for thread in threads:
            thread.start()
        try:
            yield
        finally:
            stop.set()
            threads[1].join()
            ws.send(json.dumps({"type": "release_control"}))


@pytest.fixture(scope="module")
def recorded(server):
    """Record a straight drive of DRIVE_DISTANCE; returns what the API said along the way."""
    with server.client() as http:
        started = http.post("api/recordings/start", json={"note": NOTE})
        assert started.status_code == 201, started.text
        again = http.post("api/recordings/start")
        before = server.state()
        with driving(server, DRIVE_SPEED):
            server.wait_state(lambda s: s["distance_travelled"] > before["distance_travelled"] + DRIVE_DISTANCE)
        server.wait_state(lambda s: s["phase"] == "idle" and all(abs(w["speed"]) < 0.05 for w in s["wheels"]))
        during = http.get("api/recordings").json()
        stopped = http.post("api/recordings/stop")
        assert stopped.status_code == 200, stopped.text
        after = server.state()
    return {"started": started.json(), "again": again, "during": during, "stopped": stopped.json(),
            "before": before, "after": after}


def test_start_answers_with_the_active_recording_and_its_session_facts(recorded):
    started = recorded["started"]
    assert started["active"] is True and started["complete"] is False
    assert started["url"] == f"/api/recordings/{started['name']}"
    assert started["name"].endswith("-sim.mcap")
    meta = started["meta"]
    assert (meta["session"], meta["backend"], meta["wheel_set"], meta["soil"]) == ("sim", "sim", "low_grousers", "hard")
    assert meta["note"] == NOTE and meta["geometry"]["wheel_radius"] > 0.0


def test_a_second_start_while_recording_is_refused(recorded):
    again = recorded["again"]
    assert again.status_code == 409
    assert "already running" in again.json()["detail"] and recorded["started"]["name"] in again.json()["detail"]


def test_status_while_recording_counts_ticks_without_drops(recorded):
    status = recorded["during"]["status"]
    assert status["recording"] is True and status["name"] == recorded["started"]["name"]
    assert status["written"] > 0 and status["dropped"] == 0 and status["error"] is None
    listed = {r["name"]: r for r in recorded["during"]["recordings"]}
    assert listed[status["name"]]["active"] is True


def test_stop_finishes_the_file_and_the_list_shows_it(server, recorded):
    stopped = recorded["stopped"]
    assert stopped["name"] == recorded["started"]["name"]
    assert stopped["complete"] is True and stopped["active"] is False and stopped["dropped"] == 0
    assert stopped["messages"] > 0 and stopped["duration_s"] > 0.0
    with server.client() as http:
        listing = http.get("api/recordings").json()
    assert listing["status"]["recording"] is False
    entry = next(r for r in listing["recordings"] if r["name"] == stopped["name"])
    assert entry == stopped


def test_stop_without_a_recording_is_refused(server, recorded):
    with server.client() as http:
        response = http.post("api/recordings/stop")
    assert response.status_code == 409
    assert "nothing is being recorded" in response.json()["detail"]


@pytest.fixture(scope="module")
def downloaded(server, recorded, tmp_path_factory):
    name = recorded["stopped"]["name"]
    with server.client() as http:
        response = http.get(f"api/recordings/{name}")
    path = tmp_path_factory.mktemp("download") / name
    path.write_bytes(response.content)
    return response, path


def test_download_is_the_whole_mcap_file(recorded, downloaded):
    response, _path = downloaded
    assert response.status_code == 200
    assert response.headers["content-type"] == "application/octet-stream"
    assert recorded["stopped"]["name"] in response.headers["content-disposition"]
    assert len(response.content) == recorded["stopped"]["size_bytes"]
    assert response.content.startswith(MCAP_MAGIC) and response.content.endswith(MCAP_MAGIC)


def test_the_mcap_has_every_channel_and_decodes_with_standard_readers(recorded, downloaded):
    response, _path = downloaded
    reader = make_reader(io.BytesIO(response.content), decoder_factories=[DecoderFactory()])
    summary = reader.get_summary()
    topics = {channel.topic: channel for channel in summary.channels.values()}
    assert set(PROJECT_CHANNELS) | set(STANDARD_CHANNELS) <= set(topics)
    counts = {topics[t].id: 0 for t in topics}
    counts.update(summary.statistics.channel_message_counts)
    per_topic = {t: counts[c.id] for t, c in topics.items()}
    ticks = per_topic["/archimede/drive"]
    assert ticks > 50  # about a second of a 100 Hz loop
    assert sum(per_topic.values()) == recorded["stopped"]["messages"]
    for topic in ("/archimede/icr", "/archimede/wheels", "/archimede/poses", "/archimede/link", "/tf",
                  "/archimede/joint_states", "/archimede/cmd_vel", "/archimede/pose/truth"):
        assert per_topic[topic] == ticks, topic

    phases, commanded_vx = set(), []
    for _schema, _channel, message in reader.iter_messages(topics=["/archimede/drive"]):
        drive = json.loads(message.data)
        phases.add(drive["phase"])
        commanded_vx.append(drive["command"]["vx"])
    assert "drive" in phases and max(commanded_vx) == pytest.approx(DRIVE_SPEED)
    assert json.loads(message.data)["phase"] == "idle"  # the file ends with the rover stopped

    joint = next(reader.iter_decoded_messages(topics=["/archimede/joint_states"]))
    assert list(joint.decoded_message.name) == JOINTS
    assert joint.schema.name == "sensor_msgs/msg/JointState"


def test_the_session_s_recording_shows_its_mode_s_regions_in_foxglove(recorded, downloaded):
    """/archimede/regions: foxglove.SceneUpdates, decoded with the file's own protobuf schema,
    whose "regions" entity is the session's mode's admissible set; the overlays come along."""
    response, _path = downloaded
    mode = recorded["before"]["mode"]
    reader = make_reader(io.BytesIO(response.content))
    entities: dict[str, list] = {}
    for schema, _channel, message in reader.iter_messages(topics=["/archimede/regions"]):
        scene_update = protobuf_class(schema.name, schema.data)
        for entity in scene_update.FromString(message.data).entities:
            entities.setdefault(entity.id, []).append(entity)
    assert {"regions", "icr", "axles", "wheel_velocity"} <= set(entities)
    assert {mode_of(entity) for entity in entities["regions"]} == {mode}
    meshes = [p for p in region_parts(mode, RoverGeometry.archimede()) if isinstance(p, RegionMesh)]
    assert [len(t.points) for t in entities["regions"][0].triangles] == [3 * len(m.faces) for m in meshes]
    assert any(len(entity.arrows) == 4 for entity in entities["wheel_velocity"])  # it drove


def test_reading_the_recording_back_gives_the_drive_the_server_reported(recorded, downloaded):
    _response, path = downloaded
    data = read_recording(path)
    assert not data.truncated and data.dropped == 0
    assert data.meta["note"] == NOTE
    assert len(data) > 50 and bool(data.has_truth) and data.duration > 0.0
    assert "drive" in data.phase and data.phase[-1] == "idle"
    assert bool((abs(data.wheel_speed) < 1e3).all()) and (data.t[1:] > data.t[:-1]).all()
    after = recorded["after"]
    # The last recorded tick is the rover at rest where the server says it is.
    assert math.dist(data.truth_pose[-1, :2], (after["truth_pose"]["x"], after["truth_pose"]["y"])) < AT_REST
    assert data.distance_travelled[-1] == pytest.approx(after["distance_travelled"], abs=AT_REST)
    assert data.distance_travelled[-1] - data.distance_travelled[0] > DRIVE_DISTANCE - AT_REST


# -- replay ------------------------------------------------------------------------------------


def _replay(http) -> dict:
    response = http.get("api/replay")
    assert response.status_code == 200
    return response.json()


def test_replay_follows_seek_and_play_and_leaves_the_live_state_alone(server, recorded, downloaded):
    name = recorded["stopped"]["name"]
    data = read_recording(downloaded[1])
    with server.client() as http:
        opened = http.post("api/replay", json={"name": name})
        assert opened.status_code == 200, opened.text
        status = opened.json()
        assert status["active"] is True and status["recording"] == name and status["playing"] is False
        assert status["ticks"] == len(data) and status["start"] == data.t[0] and status["end"] == data.t[-1]
        assert status["position"] == status["start"] and status["state"]["time"] == data.t[0]

        # Seek: the state shown is the recorded tick at or before the play head, exactly.
        middle = 0.5 * (data.t[0] + data.t[-1])
        sought = http.post("api/replay/seek", json={"t": middle}).json()
        i = data.index_at(middle)
        assert sought["position"] == middle and sought["index"] == i
        assert sought["state"]["time"] == data.t[i]
        assert sought["state"]["truth_pose"]["x"] == data.truth_pose[i, 0]
        assert sought["state"]["odometry_pose"]["y"] == data.odometry_pose[i, 1]
        assert http.post("api/replay/seek", json={"t": 1e9}).json()["position"] == data.t[-1]
        assert http.post("api/replay/seek", json={"t": -1e9}).json()["position"] == data.t[0]

        # Play at 1x: the play head moves on; pause holds it.
        assert http.post("api/replay/play").json()["playing"] is True
        _poll(lambda: _replay(http), lambda s: s["position"] > data.t[0], "the play head moving")
        paused = http.post("api/replay/pause").json()
        assert paused["playing"] is False
        assert _replay(http)["position"] == paused["position"]

        # Faster: it plays to the end and stops there, showing the last tick.
        assert http.post("api/replay/speed", json={"speed": 8.0}).json()["speed"] == 8.0
        http.post("api/replay/play")
        positions = []
        end = _poll(lambda: _replay(http), lambda s: positions.append(s["position"]) or not s["playing"],
                    "the replay reaching its end")
        assert positions == sorted(positions)
        assert end["position"] == data.t[-1] and end["state"]["time"] == data.t[-1]
        assert end["state"]["phase"] == "idle"

        # Meanwhile the live loop carries on: its clock is past the recording's end.
        assert server.state()["time"] > data.t[-1]

        back = http.delete("api/replay")
        assert back.status_code == 200 and back.json()["active"] is False
        assert _replay(http) == back.json()
        assert http.delete("api/replay").json()["active"] is False  # idempotent


@pytest.mark.parametrize("path, body", [("api/replay/play", None), ("api/replay/pause", None),
                                        ("api/replay/seek", {"t": 1.0}), ("api/replay/speed", {"speed": 2.0})])
def test_timeline_requests_without_a_replay_are_refused(server, path, body):
    with server.client() as http:
        http.delete("api/replay")
        response = http.post(path, json=body)
    assert response.status_code == 409
    assert "no replay is shown" in response.json()["detail"]


# -- refusals ----------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("name", "status", "named"),
    [
        ("notes.txt", 400, "is not valid"),
        ("-starts-with-dash.mcap", 400, "is not valid"),
        ("..mcap", 400, "is not valid"),
        ("20000101-000000-sim.mcap", 404, "no recording named"),
    ],
)
def test_bad_or_unknown_names_are_refused_for_download_and_replay(server, name, status, named):
    with server.client() as http:
        download = http.get(f"api/recordings/{name}")
        replay = http.post("api/replay", json={"name": name})
        shown = _replay(http)
    for response in (download, replay):
        assert response.status_code == status, response.request.url
        assert named in response.json()["detail"]
    assert shown["active"] is False


def test_a_file_that_is_not_a_recording_cannot_be_replayed(server, rec_dir):
    (rec_dir / "19990101-000000-sim.mcap").write_bytes(b"not an mcap file at all")
    with server.client() as http:
        response = http.post("api/replay", json={"name": "19990101-000000-sim.mcap"})
        assert response.status_code == 422
        assert "not a readable MCAP recording" in response.json()["detail"]
        listed = {r["name"]: r for r in http.get("api/recordings").json()["recordings"]}
    assert listed["19990101-000000-sim.mcap"]["complete"] is False  # listed, marked incomplete


@pytest.mark.parametrize(
    ("path", "content", "named"),
    [
        ("api/replay/seek", '{"t": NaN}', "t"),
        ("api/replay/seek", '{"t": "3"}', "t"),
        ("api/replay/speed", '{"speed": 100}', "speed"),
        ("api/replay/speed", '{"speed": 0}', "speed"),
        ("api/recordings/start", json.dumps({"note": "x" * 501}), "note"),
        ("api/recordings/start", '{"notes": "typo"}', "notes"),
        ("api/replay", "{}", "name"),
    ],
)
def test_malformed_bodies_are_refused_naming_the_field(server, path, content, named):
    with server.client() as http:
        response = http.post(path, content=content, headers={"Content-Type": "application/json"})
        recorder = http.get("api/recordings").json()["status"]
    assert response.status_code == 422
    assert any(named in ".".join(str(p) for p in item["loc"]) for item in response.json()["detail"])
    assert recorder["recording"] is False
