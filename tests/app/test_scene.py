"""RoverScene and RoverGui on a real viser server, read back (and operated) over viser's own
WebSocket as a browser tab would.

The scene is driven by synthetic RoverState snapshots and a fake ControlPort that records calls
(the scene is under test, not the control loop). A small client decodes viser's wire format
(zstd-compressed msgpack plus aligned binary buffers) into a mirror of the scene tree.
"""

from __future__ import annotations

import dataclasses
import json
import math
import time
import types

import msgpack
import numpy as np
import pytest
import viser
import viser.transforms as vtf
import websockets.sync.client
import zstandard

import sim
from app.gui import PLOT_MAX_POINTS, RoverGui, ScenePanel, format_pick, format_status, format_wheels
from app.scene import RoverScene
from app.scene import camera as camera_module
from app.scene.rover_model import RoverModel
from app.scene.rover_scene import POSE_TOLERANCE
from backend.state import Phase, RoverState, WheelState
from control import ControlLoop
from control.config import ControlConfig
from description.robot import urdf_path
from kinematics import DRIVE_MODES, POLICIES, RoverGeometry

DEADLINE_S = 10.0
STEER_LIMITS = RoverGeometry.archimede().steer_limits
SUBPROTOCOL = f"viser-v{viser.__version__}"


# -- a minimal viser client ---------------------------------------------------------------------


def _decode_frame(raw: bytes) -> list[dict]:
    """One server frame -> its messages, with binary placeholders replaced by numpy arrays."""
    inner_len = int.from_bytes(raw[0:8], "little")
    compressed_len = int.from_bytes(raw[8:16], "little")
    inner = zstandard.ZstdDecompressor().decompress(raw[16 : 16 + compressed_len], max_output_size=inner_len)
    payload = msgpack.unpackb(inner, raw=False)
    buffers, offset = [], 16 + compressed_len
    for length in payload["binaryBufferLengths"]:
        offset += (8 - offset % 8) % 8
        buffers.append(raw[offset : offset + length])
        offset += length

    def resolve(value):
        if isinstance(value, dict):
            if "__binary_index" in value and "dtype" in value:
                return np.frombuffer(buffers[value["__binary_index"]], dtype=np.dtype(value["dtype"]))
            return {k: resolve(v) for k, v in value.items()}
        if isinstance(value, list):
            return [resolve(v) for v in value]
        return value

    return [resolve(m) for m in payload["messages"]]


class SceneMirror:
    """What a browser tab would hold: scene nodes by name (type, props, pose, visibility), GUI
    components by uuid (type, props, value), notifications shown, and a count of GUI updates.
    `log` lists every message received as (type, scene node name or None), in order.

    port: a viser server's own port; or url: any WebSocket that speaks viser (e.g. the app's
    relay at ws://127.0.0.1:PORT/viser)."""

    def __init__(self, port: int | None = None, *, url: str | None = None) -> None:
        if (port is None) == (url is None):
            raise ValueError("pass a viser port or a url, not both or neither")
        self.ws = websockets.sync.client.connect(
            url or f"ws://127.0.0.1:{port}", subprotocols=[SUBPROTOCOL], max_size=None, open_timeout=DEADLINE_S
        )
        self.log: list[tuple[str, str | None]] = []
        self.nodes: dict[str, dict] = {}
        self.gui: dict[str, dict] = {}
        self.gui_updates: dict[str, int] = {}
        self.notifications: list[dict] = []
        self.environment: dict | None = None  # the last EnvironmentMapMessage
        self.replayed = False

    def close(self) -> None:
        self.ws.close()

    def _apply(self, message: dict) -> None:
        kind = message["type"]
        name = message.get("name")
        self.log.append((kind, name))
        if kind == "ReplayDoneMessage":
            self.replayed = True
        elif kind.startswith("Gui") and "uuid" in message and "props" in message:
            self.gui[message["uuid"]] = {"type": kind, "props": dict(message["props"]), "value": message.get("value")}
        elif kind == "GuiUpdateMessage" and message["uuid"] in self.gui:
            component = self.gui[message["uuid"]]
            for key, value in message["updates"].items():
                if key == "value":
                    component["value"] = value
                else:
                    component["props"][key] = value
            self.gui_updates[message["uuid"]] = self.gui_updates.get(message["uuid"], 0) + 1
        elif kind == "GuiRemoveMessage":
            self.gui.pop(message["uuid"], None)
        elif kind == "NotificationShowMessage":
            self.notifications.append(dict(message["props"]))
        elif kind == "EnvironmentMapMessage":
            self.environment = message
        elif kind == "RemoveSceneNodeMessage":
            self.nodes.pop(name, None)
        elif "props" in message and name is not None:
            self.nodes[name] = {"type": kind, "props": dict(message["props"]), "visible": True, "position": None}
        elif name in self.nodes:
            node = self.nodes[name]
            if kind == "SceneNodeUpdateMessage":
                node["props"].update(message["updates"])
            elif kind == "SetPositionMessage":
                node["position"] = tuple(message["position"])
            elif kind == "SetOrientationMessage":
                node["wxyz"] = tuple(message["wxyz"])
            elif kind == "SetSceneNodeVisibilityMessage":
                node["visible"] = bool(message["visible"])

    def poll(self, condition, what: str) -> None:
        """Read frames until condition(self) holds; fail naming `what` at the deadline."""
        deadline = time.monotonic() + DEADLINE_S
        while not (self.replayed and condition(self)):
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                pytest.fail(f"viser client never saw {what}; nodes: {sorted(self.nodes)[:60]}")
            try:
                raw = self.ws.recv(timeout=remaining)
            except TimeoutError:
                continue
            for message in _decode_frame(raw):
                self._apply(message)

    def send(self, message: dict) -> None:
        self.ws.send(msgpack.packb(message, use_bin_type=True))

    def announce_camera(self) -> None:
        """Send a camera pose: viser counts a client as connected (and routes its clicks) from
        its first camera message on, as the browser client sends one at start."""
        self.send(
            {
                "type": "ViewerCameraMessage",
                "wxyz": (1.0, 0.0, 0.0, 0.0),
                "position": (0.0, 0.0, 3.0),
                "fov": 1.0,
                "near": 0.01,
                "far": 100.0,
                "image_height": 600,
                "image_width": 800,
                "look_at": (0.0, 0.0, 0.0),
                "up_direction": (0.0, 0.0, 1.0),
            }
        )

    def under(self, prefix: str) -> set[str]:
        return {n for n in self.nodes if n.startswith(prefix + "/")}

    def gui_by_label(self, label: str) -> tuple[str, dict] | None:
        """(uuid, component) of the GUI element with this label, or None."""
        for uuid, component in self.gui.items():
            if component["props"].get("label") == label:
                return uuid, component
        return None

    def register(self, server: viser.ViserServer) -> None:
        """Announce a camera and wait until viser counts this client as connected (it routes a
        client's clicks and GUI input only from then on)."""
        self.announce_camera()
        deadline = time.monotonic() + DEADLINE_S
        while not server.get_clients():
            if time.monotonic() > deadline:
                pytest.fail("viser never registered the test client")
            time.sleep(0.01)  # poll interval


# -- fixtures -----------------------------------------------------------------------------------


class FakePort:
    """Records what the scene asks of the control loop: (name, *args), plus a dict of the
    keyword arguments when there are any."""

    def __init__(self) -> None:
        self.calls: list[tuple] = []

    def __getattr__(self, name: str):
        if name.startswith("_"):
            raise AttributeError(name)
        return lambda *args, **kwargs: self.calls.append((name, *args) + ((kwargs,) if kwargs else ()))


def make_state(
    *,
    mode: str = "symmetric_ackermann",
    truth=(0.0, 0.0, 0.285, 0.0, 0.0, 0.0),
    odometry=(0.0, 0.0, 0.0),
    icr_commanded=(0.0, 0.5),
    icr=(0.0, 0.8),
    steer=(0.0, 0.0, 0.0, 0.0),
    speed=(0.0, 0.0, 0.0, 0.0),
    epoch: int = 0,
) -> RoverState:
    wheels = tuple(
        WheelState(name, s, s, v, v, 0.0, float(lim[0]), float(lim[1]))
        for name, s, v, lim in zip(("fl", "fr", "rl", "rr"), steer, speed, STEER_LIMITS, strict=False)
    )
    return RoverState(
        time=0.0,
        mode=mode,
        policy="paper",
        phase=Phase.DRIVE,
        estop=False,
        lease_holder=None,
        command=(0.1, 0.0, 0.1),
        twist=(0.1, 0.0, 0.1),
        admissible=False,
        icr_commanded=icr_commanded,
        icr=icr,
        truth_pose=truth,
        odometry_pose=odometry,
        rover_odometry_pose=None,
        wheels=wheels,
        backend={"name": "sim", "link": "CONNECTED", "healthy": True},
        distance_travelled=0.0,
        odometry_error=0.0 if truth is not None else None,
        trace_epoch=epoch,
    )


@pytest.fixture
def server():
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    yield server
    server.stop()


@pytest.fixture
def port():
    return FakePort()


@pytest.fixture
def scene(server, port):
    """The scene with the viewer's folder operating it, as the runtime builds them."""
    scene = RoverScene(server, RoverGeometry.archimede(), urdf_path(), port)
    panel = ScenePanel.for_scene(server, scene)
    yield scene
    panel.close()
    scene.close()


@pytest.fixture
def client(server):
    mirror = SceneMirror(server.get_port())
    yield mirror
    mirror.close()


# -- tests --------------------------------------------------------------------------------------


def test_named_nodes_exist_for_a_new_client(scene, client):
    scene.update(make_state())
    required = {"/rover", "/icr/commanded", "/icr/projected", "/regions/symmetric_ackermann", "/traces/odometry", "/traces/truth"}
    # One update can span several of viser's message windows: wait for the pieces too.
    client.poll(
        lambda m: required <= set(m.nodes) and bool(m.under("/regions/symmetric_ackermann")),
        "the named scene nodes and the mode's region pieces",
    )
    # The URDF's links hang below /rover, and the mode's set has drawable pieces.
    assert any(name.startswith("/rover/visual/") for name in client.nodes)
    pieces = client.under("/regions/symmetric_ackermann")
    assert {client.nodes[p]["type"] for p in pieces} <= {"MeshMessage", "LineSegmentsMessage", "IcosphereMessage"}


def _glb_materials(glb: bytes) -> list[dict]:
    """The glTF materials of a binary glTF (its JSON chunk follows the 12-byte header)."""
    length = int.from_bytes(glb[12:16], "little")
    return json.loads(glb[20 : 20 + length]).get("materials", [])


def test_the_scene_needs_no_environment_map_and_the_rover_is_matte(scene, client):
    # viser's client keeps its canvas hidden until an environment map is decoded, seconds with
    # software WebGL; glTF's default material is fully metallic, which only such a map lights.
    scene.update(make_state())
    client.poll(lambda m: m.environment is not None and "/lights/fill" in m.nodes
                and any(n.startswith("/rover/visual/") for n in m.nodes), "the lights and the rover")
    assert client.environment["hdri_data"] is None
    assert client.nodes["/lights/fill"]["type"] == "HemisphereLightMessage"
    meshes = [n for n, node in client.nodes.items() if n.startswith("/rover/visual/") and node["type"] == "GlbMessage"]
    assert len(meshes) == 11  # body, two legs, four steering links, four wheels
    for name in meshes:
        (material,) = _glb_materials(bytes(client.nodes[name]["props"]["glb_data"]))
        assert material["pbrMetallicRoughness"]["metallicFactor"] == 0.0, name
    # Each keeps its URDF colour: a wheel (the geometry below a wheel link) is near black.
    (wheel,) = [n for n in meshes if n.rsplit("/", 2)[-2] == "fl_wheel_link"]
    (material,) = _glb_materials(bytes(client.nodes[wheel]["props"]["glb_data"]))
    assert material["pbrMetallicRoughness"]["baseColorFactor"][:3] == pytest.approx([0.08, 0.08, 0.08], abs=0.01)


def test_mode_switch_replaces_the_region_nodes(scene, client):
    scene.update(make_state(mode="symmetric_ackermann"))
    client.poll(lambda m: "/regions/symmetric_ackermann" in m.nodes, "the symmetric_ackermann regions")
    scene.update(make_state(mode="general_ackermann"))
    client.poll(
        lambda m: "/regions/general_ackermann" in m.nodes and not m.under("/regions/symmetric_ackermann")
        and "/regions/symmetric_ackermann" not in m.nodes
        and any("/inner_" in p for p in m.under("/regions/general_ackermann")),
        "general_ackermann replacing symmetric_ackermann",
    )
    meshes = [p for p in client.under("/regions/general_ackermann") if client.nodes[p]["type"] == "MeshMessage"]
    # All of S+: both outer wedges and the central region are filled polygons, kinds told apart by name.
    assert any("/outer_" in p for p in meshes) and any("/inner_" in p for p in meshes)
    outer = next(p for p in meshes if "/outer_" in p)
    inner = next(p for p in meshes if "/inner_" in p)
    assert client.nodes[outer]["props"]["color"] != client.nodes[inner]["props"]["color"]
    assert client.nodes[outer]["props"]["opacity"] < 1.0
    # A mode whose set is one point draws it as a point, not a polygon.
    scene.update(make_state(mode="in_place"))
    client.poll(
        lambda m: "/regions/in_place/point_0" in m.nodes and "/regions/general_ackermann" not in m.nodes,
        "in_place replacing general_ackermann",
    )


def test_unchanged_mode_keeps_the_same_region_nodes(scene, server):
    scene.update(make_state(mode="car_like"))
    first = server.scene.get_handle_by_name("/regions/car_like")
    scene.update(make_state(mode="car_like", truth=(1.0, 0.0, 0.285, 0.0, 0.0, 0.3)))
    assert server.scene.get_handle_by_name("/regions/car_like") is first


def test_every_mode_draws_something(scene, client):
    for mode in DRIVE_MODES:
        scene.update(make_state(mode=mode))
        client.poll(lambda m, mode=mode: bool(m.under(f"/regions/{mode}")), f"region pieces for {mode}")


def test_pose_and_icr_markers_follow_the_state(scene, client):
    truth = (1.5, -0.5, 0.285, 0.0, 0.0, math.pi / 2)
    scene.update(make_state(truth=truth, icr_commanded=(0.0, 0.5), icr=(0.0, 0.8)))

    def placed(m):
        rover, regions_frame = m.nodes.get("/rover"), m.nodes.get("/regions")
        commanded, projected = m.nodes.get("/icr/commanded"), m.nodes.get("/icr/projected")
        return (
            rover is not None and rover["position"] is not None and np.allclose(rover["position"], truth[:3])
            and regions_frame is not None and regions_frame["position"] is not None
            and commanded is not None and commanded["visible"] and commanded["position"] is not None
            and projected is not None and projected["visible"] and projected["position"] is not None
        )

    client.poll(placed, "the rover pose and both ICR markers")
    # The overlays sit on the ground below base_link; the ICRs are body-frame points on them.
    assert np.allclose(client.nodes["/regions"]["position"], (1.5, -0.5, truth[2] - scene.base_height), atol=1e-6)
    assert np.allclose(client.nodes["/icr/commanded"]["position"], (0.0, 0.5, 0.0), atol=1e-6)
    assert np.allclose(client.nodes["/icr/projected"]["position"], (0.0, 0.8, 0.0), atol=1e-6)
    # A pure translation has no finite ICR: both markers hide.
    scene.update(make_state(truth=truth, icr_commanded=None, icr=None))
    client.poll(
        lambda m: not m.nodes["/icr/commanded"]["visible"] and not m.nodes["/icr/projected"]["visible"],
        "the ICR markers hidden for a translation",
    )


def test_axle_lines_meet_at_the_projected_icr(scene, client):
    geometry = RoverGeometry.archimede()
    icr = np.array([0.0, 1.2])
    # Steer every wheel perpendicular to the line joining it to the ICR.
    rel = icr[None, :] - geometry.wheel_positions
    steer = np.arctan2(-rel[:, 0], rel[:, 1])
    steer = np.where(steer > math.pi / 2, steer - math.pi, np.where(steer < -math.pi / 2, steer + math.pi, steer))
    scene.update(make_state(icr=tuple(icr), steer=tuple(steer)))

    def ends_at_icr(m):
        node = m.nodes.get("/icr/axles")
        if node is None:
            return False
        ends = np.asarray(node["props"]["points"], dtype=float).reshape(4, 2, 3)[:, 1, :2]
        return np.allclose(ends, icr[None, :], atol=1e-4)

    client.poll(ends_at_icr, "the four axle lines ending at the ICR")


def test_joint_frames_posed_in_closed_form_match_viser_urdf(server):
    # Oracle: ViserUrdf.update_cfg, which solves the URDF tree through yourdfpy and trimesh.
    model = RoverModel(server, urdf_path())
    rng = np.random.default_rng(7)
    joints = len(model.urdf.get_actuated_joint_names())
    handles = model.joints.handles
    assert len(handles) == joints  # every joint of the rover moves
    for _ in range(5):
        cfg = rng.uniform(-3.0, 3.0, size=joints)
        assert model.joints.update(cfg) == joints
        ours = [(h.wxyz.copy(), h.position.copy()) for h in handles]
        model.urdf.update_cfg(cfg)
        for (wxyz, position), handle in zip(ours, handles, strict=False):
            assert abs(float(np.dot(wxyz, handle.wxyz))) == pytest.approx(1.0, abs=1e-9)  # q and -q agree
            assert np.allclose(position, handle.position, atol=1e-12)
    # Only the joints that moved are sent again.
    assert model.joints.update(cfg) == 0
    cfg[3] += 0.1
    assert model.joints.update(cfg) == 1


def test_an_unchanged_state_is_not_sent_again(scene, client):
    moving = make_state(
        truth=(0.5, 0.2, 0.285, 0.0, 0.0, 0.3), steer=(0.1, 0.1, -0.1, -0.1), speed=(2.0, 2.0, 2.0, 2.0),
        icr_commanded=(0.0, 0.55),
    )

    def commanded_at(y):
        return lambda m: m.nodes.get("/icr/commanded", {}).get("position") is not None and np.allclose(
            m.nodes["/icr/commanded"]["position"], (0.0, y, 0.0)
        )

    scene.update(moving)
    scene.update(dataclasses.replace(moving, icr_commanded=(0.0, 0.5)))
    client.poll(commanded_at(0.5), "the first updates")  # messages arrive in order: all before too
    mark = len(client.log)
    for _ in range(5):
        scene.update(dataclasses.replace(moving, icr_commanded=(0.0, 0.5)))
    scene.update(dataclasses.replace(moving, icr_commanded=(0.0, 0.6)))
    client.poll(commanded_at(0.6), "the commanded ICR moved")
    sent = {name for _kind, name in client.log[mark:] if name is not None}
    # Only what changed: the marker and the segment to the projected ICR; not the rover, its
    # joints, the ground overlays, axles, arrows or traces.
    assert sent <= {"/icr/commanded", "/icr/projection"}, sent


def test_a_creeping_pose_is_sent_once_it_has_added_up_to_the_tolerance(scene, client):
    def rover_at(x):
        return lambda m: m.nodes.get("/rover", {}).get("position") is not None and np.isclose(
            m.nodes["/rover"]["position"][0], x, atol=1e-9, rtol=0.0
        )

    step = POSE_TOLERANCE / 10  # a standing rover's creep, per tick, exaggerated
    scene.update(make_state(truth=(0.0, 0.0, 0.285, 0.0, 0.0, 0.0)))
    client.poll(rover_at(0.0), "the rover at its start")
    mark = len(client.log)
    for i in range(1, 10):  # 0.9 of the tolerance in all
        scene.update(make_state(truth=(i * step, 0.0, 0.285, 0.0, 0.0, 0.0)))
    x = 11 * step  # beyond it
    scene.update(make_state(truth=(x, 0.0, 0.285, 0.0, 0.0, 0.0)))
    client.poll(rover_at(x), "the rover moved beyond the tolerance")
    moves = [name for kind, name in client.log[mark:] if kind == "SetPositionMessage" and name == "/rover"]
    assert len(moves) == 1, moves


def test_traces_grow_in_chunks_and_clear_on_a_new_epoch(scene, client):
    for i in range(30):
        x = 0.05 * i
        scene.update(make_state(truth=(x, 0.0, 0.285, 0.0, 0.0, 0.0), odometry=(1.02 * x, 0.01 * x, 0.0)))

    def furthest_x(m, trace):
        chunks = m.under(f"/traces/{trace}")
        if not chunks:
            return -1.0
        return max(np.asarray(m.nodes[c]["props"]["points"], dtype=float).reshape(-1, 3)[:, 0].max() for c in chunks)

    client.poll(
        lambda m: abs(furthest_x(m, "truth") - 0.05 * 29) < 1e-5 and abs(furthest_x(m, "odometry") - 1.02 * 0.05 * 29) < 1e-5,
        "both traces reaching the last pose",
    )
    chunk = sorted(client.under("/traces/truth"))[-1]
    # The two traces are told apart by colour.
    odo_chunk = sorted(client.under("/traces/odometry"))[-1]
    assert not np.array_equal(client.nodes[chunk]["props"]["colors"], client.nodes[odo_chunk]["props"]["colors"])
    old = client.under("/traces/truth") | client.under("/traces/odometry")
    scene.update(make_state(truth=(2.0, 0.0, 0.285, 0.0, 0.0, 0.0), epoch=1))
    client.poll(lambda m: not (old & set(m.nodes)), "the old trace chunks removed")
    # Each trace starts again from the pose of the new epoch.
    assert scene.traces["truth"].total_points == 1
    assert furthest_x(client, "truth") in (-1.0, pytest.approx(2.0))


def test_traces_are_bounded(server, port, monkeypatch):
    import app.scene.traces as traces_module

    monkeypatch.setattr(traces_module, "TRACE_CHUNK_POINTS", 10)
    monkeypatch.setattr(traces_module, "TRACE_MAX_POINTS", 40)
    scene = RoverScene(server, RoverGeometry.archimede(), urdf_path(), port)
    try:
        for i in range(500):
            scene.update(make_state(truth=(0.02 * i, 0.0, 0.285, 0.0, 0.0, 0.0)))
        assert scene.traces["truth"].chunk_count <= 4
        client = SceneMirror(server.get_port())
        try:
            client.poll(lambda m: "/traces/truth" in m.nodes, "the truth trace")
            chunks = client.under("/traces/truth")
            assert 1 <= len(chunks) <= 4
            # The newest chunk holds the newest point; the oldest points are gone.
            xs = np.concatenate(
                [np.asarray(client.nodes[c]["props"]["points"], dtype=float).reshape(-1, 3)[:, 0] for c in chunks]
            )
            assert xs.max() == pytest.approx(0.02 * 499, abs=1e-4)
            assert xs.min() > 0.02 * (499 - 40)
        finally:
            client.close()
    finally:
        scene.close()


def test_traces_skip_points_while_standing_still(scene):
    for _ in range(50):
        scene.update(make_state())
    assert scene.traces["truth"].total_points == 1
    assert scene.traces["odometry"].total_points == 1


def test_without_truth_the_rover_follows_odometry(scene, client):
    scene.update(make_state(truth=None, odometry=(2.0, 1.0, 0.5)))
    client.poll(
        lambda m: m.nodes.get("/rover", {}).get("position") is not None
        and np.allclose(m.nodes["/rover"]["position"], (2.0, 1.0, scene.base_height)),
        "the rover placed at the odometry pose",
    )
    assert scene.traces["truth"].total_points == 0


def test_the_camera_follows_the_rover_keeping_its_view(server, scene, client, monkeypatch):
    clock = [1000.0]  # the follow is rate-limited on the scene module's clock: step it by hand
    monkeypatch.setattr(camera_module, "time", types.SimpleNamespace(monotonic=lambda: clock[0]))
    client.register(server)
    camera = next(iter(server.get_clients().values())).camera
    position, look_at = camera.position.copy(), camera.look_at.copy()
    scene.update(make_state(truth=(0.0, 0.0, 0.285, 0.0, 0.0, 0.0)))  # where the follow starts from
    clock[0] += 1.0
    scene.update(make_state(truth=(1.0, 0.5, 0.285, 0.0, 0.0, 0.0)))
    np.testing.assert_allclose(camera.position - position, (1.0, 0.5, 0.0), atol=1e-9)
    np.testing.assert_allclose(camera.look_at - look_at, (1.0, 0.5, 0.0), atol=1e-9)


def test_a_click_on_the_ground_picks_the_icr_and_shows_its_snap(server, scene, client, port):
    # Rover at (1, 0) facing +y (yaw 90 deg), so world +y is body +x.
    scene.update(make_state(mode="symmetric_ackermann", truth=(1.0, 0.0, 0.285, 0.0, 0.0, math.pi / 2)))
    client.poll(lambda m: "/icr/target" in m.nodes, "the ICR target node")
    client.register(server)
    # A ray from a camera above (0, 0.5) down through the world ground point (1.0, 0.5) -> body (0.5, 0).
    origin = np.array([0.0, 0.5, 2.0])
    direction = np.array([1.0, 0.0, -2.0]) / math.sqrt(5.0)
    client.send(
        {
            "type": "ScenePointerMessage",
            "event_type": "click",
            "ray_origin": tuple(origin),
            "ray_direction": tuple(direction),
            "screen_pos": ((0.5, 0.5),),
            "modifier": None,
        }
    )
    client.poll(
        lambda m: m.nodes["/icr/target"]["visible"] and m.nodes["/icr/target_snapped"]["visible"],
        "the picked ICR and its snapped point",
    )
    assert np.allclose(scene.target_icr, (0.5, 0.0), atol=1e-6)
    assert np.allclose(client.nodes["/icr/target"]["position"][:2], (0.5, 0.0), atol=1e-6)
    # The tab's own readout says what it picked, so a person (and the browser test) can see it.
    client.poll(lambda m: _markdown(m, "picked ICR x +0.500 m, y +0.000 m") is not None, "the tab's pick readout")
    # Symmetric Ackermann's set is the y axis outside the minimum radius: the snap lands there.
    snapped = np.asarray(client.nodes["/icr/target_snapped"]["position"][:2])
    assert abs(snapped[0]) < 1e-6 and abs(snapped[1]) >= 0.76
    assert scene.drive_to_target("viser:0")
    name, icr_x, icr_y, speed, source = port.calls[-1]
    assert (name, source) == ("drive_icr", "viser:0")
    assert (icr_x, icr_y) == pytest.approx((0.5, 0.0), abs=1e-6)
    assert speed != 0.0


def test_the_pick_readout_names_the_pick_and_where_the_mode_turns_about_it():
    assert "no ICR picked" in format_pick(None, None)
    assert format_pick(np.array([0.5, -0.0001]), (0.0, 0.7621)).endswith(
        "picked ICR x +0.500 m, y +0.000 m (rover frame); this mode turns about x +0.000 m, y +0.762 m."
    )
    assert format_pick(np.array([-1.0, 2.0]), None).endswith("this mode drives it as a straight line.")


def test_no_target_means_no_drive_request(scene, port):
    scene.update(make_state())
    assert not scene.drive_to_target()
    assert port.calls == []


def test_a_ray_that_misses_the_ground_picks_nothing(scene):
    scene.update(make_state())
    assert scene.pick(np.array([0.0, 0.0, 2.0]), np.array([0.0, 1.0, 0.5])) is None
    assert scene.target_icr is None


def test_a_heightfield_backend_gets_a_terrain_mesh_and_an_incline_a_tilted_grid(scene, client):
    details = {"terrain": {"kind": "heightfield", "seed": 3, "size": 64, "spacing_m": 0.05,
                           "rms_height_m": 0.02, "correlation_length_m": 0.25}}
    state = make_state()
    scene.update(dataclasses.replace(state, backend={**state.backend, "details": details}))
    client.poll(lambda m: "/ground/terrain" in m.nodes, "the terrain mesh")
    vertices = np.asarray(client.nodes["/ground/terrain"]["props"]["vertices"], dtype=float).reshape(-1, 3)
    assert vertices.shape[0] == 64 * 64
    assert 0.0 < np.ptp(vertices[:, 2]) < 0.5  # centimetre bumps, not a flat sheet
    incline = {"terrain": {"kind": "incline", "slope_deg": 10.0, "heading_deg": 0.0}}
    scene.update(dataclasses.replace(state, backend={**state.backend, "details": incline}))
    client.poll(lambda m: "/ground/terrain" not in m.nodes, "the terrain mesh removed for the incline")
    # The grid's x axis now rises 10 deg towards +x (as the tab has it).
    def tilted(m) -> bool:
        wxyz = m.nodes["/ground/grid"].get("wxyz")
        return wxyz is not None and not np.allclose(wxyz, (1.0, 0.0, 0.0, 0.0))

    client.poll(tilted, "the grid tilted")
    x_axis = vtf.SO3(np.asarray(client.nodes["/ground/grid"]["wxyz"], dtype=float)).as_matrix()[:, 0]
    assert math.degrees(math.atan2(x_axis[2], x_axis[0])) == pytest.approx(10.0)


def test_close_removes_the_scene(server, port):
    scene = RoverScene(server, RoverGeometry.archimede(), urdf_path(), port)
    scene.update(make_state())
    scene.close()
    scene.close()
    client = SceneMirror(server.get_port())
    try:
        client.poll(lambda m: True, "the end of the replay")
        assert [n for n in client.nodes if n.split("/")[1] in {"rover", "icr", "regions", "traces", "wheels", "shadow"}] == []
    finally:
        client.close()


def test_bad_urdf_path_is_refused(server, port, tmp_path):
    with pytest.raises(ValueError, match="urdf_path"):
        RoverScene(server, RoverGeometry.archimede(), tmp_path / "missing.urdf", port)


# -- the GUI panel ------------------------------------------------------------------------------


class RefusingPort(FakePort):
    """Refuses e-stop release as the control loop does while another client holds the lease."""

    def release_estop(self, source, generation):
        self.calls.append(("release_estop", source, generation))
        raise RuntimeError("cannot release the e-stop: client 'ws:3' holds control")


def wait_for_call(port: FakePort, name: str):
    deadline = time.monotonic() + DEADLINE_S
    while True:
        for call in port.calls:
            if call[0] == name:
                return call
        if time.monotonic() > deadline:
            pytest.fail(f"the panel never called port.{name}; calls: {port.calls}")
        time.sleep(0.01)  # poll interval


@pytest.fixture
def gui(server, port):
    gui = RoverGui(server, port, RoverGeometry.archimede(), max_linear_speed=0.3, max_yaw_rate=0.8)
    yield gui
    gui.close()


@pytest.fixture
def gui_client(server, gui):
    mirror = SceneMirror(server.get_port())
    mirror.poll(lambda m: m.gui_by_label("Drive mode") is not None, "the drive panel")
    mirror.register(server)
    yield mirror
    mirror.close()


def _markdown(mirror: SceneMirror, needle: str) -> tuple[str, str] | None:
    for uuid, component in mirror.gui.items():
        text = component["props"].get("_markdown", "")
        if component["type"] == "GuiMarkdownMessage" and needle in text:
            return uuid, text
    return None


def test_panel_offers_all_modes_policies_limits_and_safety(gui_client):
    _, dropdown = gui_client.gui_by_label("Drive mode")
    assert list(dropdown["props"]["options"]) == [m.label for m in DRIVE_MODES.values()]
    _, policy = gui_client.gui_by_label("Projection")
    assert list(policy["props"]["options"]) == list(POLICIES)
    _, linear = gui_client.gui_by_label("Max speed [m/s]")
    _, yaw = gui_client.gui_by_label("Max yaw rate [rad/s]")
    assert (linear["value"], yaw["value"]) == (pytest.approx(0.3), pytest.approx(0.8))
    assert linear["props"]["min"] > 0.0  # the control loop refuses a zero limit
    for label in ("EMERGENCY STOP", "Release e-stop #0", "Reset rover", "Clear traces"):
        assert gui_client.gui_by_label(label) is not None, label
    assert any(c["type"] == "GuiUplotMessage" for c in gui_client.gui.values())


def _tab_source(server: viser.ViserServer) -> dict:
    """The lease source keyword a request from the (one) test tab carries."""
    return {"source": f"viser:{next(iter(server.get_clients()))}"}


def test_choosing_a_mode_in_the_dropdown_sets_it_on_the_port(gui_client, port, server):
    uuid, _ = gui_client.gui_by_label("Drive mode")
    gui_client.send({"type": "GuiUpdateMessage", "uuid": uuid, "updates": {"value": DRIVE_MODES["in_place"].label}})
    assert wait_for_call(port, "set_mode") == ("set_mode", "in_place", _tab_source(server))


def test_policy_speed_limits_and_reset_reach_the_port_with_the_tabs_lease_name(gui_client, port, server):
    uuid, _ = gui_client.gui_by_label("Projection")
    gui_client.send({"type": "GuiUpdateMessage", "uuid": uuid, "updates": {"value": "twist"}})
    assert wait_for_call(port, "set_policy") == ("set_policy", "twist", _tab_source(server))
    uuid, _ = gui_client.gui_by_label("Max speed [m/s]")
    gui_client.send({"type": "GuiUpdateMessage", "uuid": uuid, "updates": {"value": 0.25}})
    assert wait_for_call(port, "set_speed_limits") == (
        "set_speed_limits", pytest.approx(0.25), pytest.approx(0.8), _tab_source(server)
    )
    uuid, _ = gui_client.gui_by_label("Reset rover")
    gui_client.send({"type": "GuiUpdateMessage", "uuid": uuid, "updates": {"value": True}})
    assert wait_for_call(port, "reset") == ("reset", _tab_source(server))


def test_estop_button_stops_with_the_tabs_lease_name(gui_client, port, server):
    uuid, _ = gui_client.gui_by_label("EMERGENCY STOP")
    gui_client.send({"type": "GuiUpdateMessage", "uuid": uuid, "updates": {"value": True}})
    name, source = wait_for_call(port, "estop")
    client_id = next(iter(server.get_clients()))
    assert source == f"viser:{client_id}"


def _click(mirror: SceneMirror, label: str) -> str:
    uuid, _ = mirror.gui_by_label(label)
    mirror.send({"type": "GuiUpdateMessage", "uuid": uuid, "updates": {"value": True}})
    return uuid


def test_the_release_button_shows_and_releases_the_generation_of_the_state_it_displayed(gui_client, gui, port, server):
    """The button says which press it releases, from the state the panel was given, and its
    click names that one; a press shown later replaces the button, and a click on the old
    one (a screen not yet redrawn) never names the newer press."""
    source = f"viser:{next(iter(server.get_clients()))}"
    gui.update(dataclasses.replace(make_state(), estop=True, estop_generation=3), now=0.0)
    gui_client.poll(lambda m: m.gui_by_label("Release e-stop #3") is not None, "the button naming press #3")
    assert gui_client.gui_by_label("Release e-stop #0") is None  # replaced, not a second button
    _click(gui_client, "Release e-stop #3")
    assert wait_for_call(port, "release_estop") == ("release_estop", source, 3)

    port.calls.clear()
    old_uuid, _ = gui_client.gui_by_label("Release e-stop #3")
    gui.update(dataclasses.replace(make_state(), estop=True, estop_generation=4), now=0.1)
    gui_client.send({"type": "GuiUpdateMessage", "uuid": old_uuid, "updates": {"value": True}})
    gui_client.poll(lambda m: m.gui_by_label("Release e-stop #4") is not None, "the button naming press #4")
    _click(gui_client, "Release e-stop #4")
    deadline = time.monotonic() + DEADLINE_S
    while ("release_estop", source, 4) not in port.calls:
        if time.monotonic() > deadline:
            pytest.fail(f"the new button never released press #4; calls: {port.calls}")
        time.sleep(0.01)  # poll interval
    releases = [call for call in port.calls if call[0] == "release_estop"]
    assert releases in ([("release_estop", source, 4)], [("release_estop", source, 3), ("release_estop", source, 4)])


def _snapshot_showing(loop: ControlLoop, generation: int) -> RoverState:
    """The loop's first snapshot (built at its tick) with this e-stop generation."""
    deadline = time.monotonic() + DEADLINE_S
    while (state := loop.snapshot()).estop_generation != generation:
        if time.monotonic() > deadline:
            pytest.fail(f"the loop's state never showed e-stop generation {generation}")
        time.sleep(0.01)  # poll interval
    return state


def test_the_panel_never_releases_a_press_it_has_not_shown(server, live_loop):
    """On the real loop: the panel showed press #1; someone presses again before the panel
    redraws: the Release click names #1, is refused in that tab, and the latch stays."""
    gui = RoverGui(server, live_loop, RoverGeometry.archimede())
    mirror = SceneMirror(server.get_port())
    try:
        mirror.poll(lambda m: m.gui_by_label("Release e-stop #0") is not None, "the release button")
        mirror.register(server)
        live_loop.estop("viser:someone")
        gui.update(_snapshot_showing(live_loop, 1))
        mirror.poll(lambda m: m.gui_by_label("Release e-stop #1") is not None, "the button naming press #1")
        live_loop.estop("ws:2")  # not shown yet
        _click(mirror, "Release e-stop #1")
        mirror.poll(lambda m: bool(m.notifications), "the refusal")
        assert mirror.notifications[-1]["title"] == "Cannot release the e-stop"
        assert "pressed again by 'ws:2'" in mirror.notifications[-1]["body"]
        assert live_loop.estop_latched and live_loop.estop_generation == 2
        gui.update(_snapshot_showing(live_loop, 2))  # now shown: its button releases it
        mirror.poll(lambda m: m.gui_by_label("Release e-stop #2") is not None, "the button naming press #2")
        _click(mirror, "Release e-stop #2")
        deadline = time.monotonic() + DEADLINE_S
        while live_loop.estop_latched:
            if time.monotonic() > deadline:
                pytest.fail("the button showing press #2 never released it")
            time.sleep(0.01)  # poll interval
    finally:
        mirror.close()
        gui.close()


def test_a_refusal_becomes_a_notification_in_that_tab(server):
    port = RefusingPort()
    gui = RoverGui(server, port, RoverGeometry.archimede())
    mirror = SceneMirror(server.get_port())
    try:
        mirror.poll(lambda m: m.gui_by_label("Release e-stop #0") is not None, "the release button")
        mirror.register(server)
        uuid, _ = mirror.gui_by_label("Release e-stop #0")
        mirror.send({"type": "GuiUpdateMessage", "uuid": uuid, "updates": {"value": True}})
        mirror.poll(lambda m: bool(m.notifications), "a notification")
        assert "ws:3" in mirror.notifications[-1]["body"]
    finally:
        mirror.close()
        gui.close()


@pytest.fixture
def live_loop():
    """The real control loop on the PyBullet simulation; a long lease, so a held lease cannot
    lapse while a test waits for viser."""
    backend = sim.make_backend("flat")
    backend.start()
    loop = ControlLoop(backend, RoverGeometry.archimede(), ControlConfig(lease_timeout_s=10.0))
    loop.start()
    yield loop
    loop.stop()
    backend.close()


def test_a_tab_cannot_change_the_rover_under_another_clients_lease(server, live_loop):
    gui = RoverGui(server, live_loop, RoverGeometry.archimede(), max_linear_speed=0.4, max_yaw_rate=1.0)
    mirror = SceneMirror(server.get_port())
    try:
        mirror.poll(lambda m: m.gui_by_label("Drive mode") is not None, "the drive panel")
        mirror.register(server)
        gui.update(live_loop.snapshot())
        mode_uuid, _ = mirror.gui_by_label("Drive mode")
        start_mode = live_loop.mode
        start_label = DRIVE_MODES[start_mode].label
        live_loop.take_control("ws:7")

        mirror.send({"type": "GuiUpdateMessage", "uuid": mode_uuid, "updates": {"value": DRIVE_MODES["in_place"].label}})
        mirror.poll(lambda m: len(m.notifications) >= 1, "the mode refusal")
        assert mirror.notifications[-1]["title"] == "Cannot switch to in_place"
        assert "'ws:7' holds control" in mirror.notifications[-1]["body"]
        assert live_loop.mode == start_mode
        # The dropdown goes back to the mode in force.
        gui.update(live_loop.snapshot())
        mirror.poll(lambda m: m.gui[mode_uuid]["value"] == start_label, "the dropdown back on the loop's mode")

        # Speed limits too: refused, unchanged, and the slider goes back.
        linear_uuid, _ = mirror.gui_by_label("Max speed [m/s]")
        mirror.send({"type": "GuiUpdateMessage", "uuid": linear_uuid, "updates": {"value": 0.9}})
        mirror.poll(lambda m: len(m.notifications) >= 2, "the speed-limit refusal")
        assert mirror.notifications[-1]["title"] == "Cannot set the speed limits"
        mirror.poll(lambda m: m.gui[linear_uuid]["value"] == pytest.approx(0.4), "the slider back at 0.4 m/s")
        assert live_loop.speed_limits() == (pytest.approx(0.4), pytest.approx(1.0))

        # Once the lease is free, the same request goes through.
        live_loop.release_control("ws:7")
        mirror.send({"type": "GuiUpdateMessage", "uuid": mode_uuid, "updates": {"value": DRIVE_MODES["in_place"].label}})
        deadline = time.monotonic() + DEADLINE_S
        while live_loop.mode != "in_place":
            if time.monotonic() > deadline:
                pytest.fail(f"the mode never changed after the lease was released; still {live_loop.mode}")
            time.sleep(0.01)  # poll interval
    finally:
        mirror.close()
        gui.close()


def test_the_dropdown_follows_the_loop_without_echoing_back(gui_client, gui, port):
    gui.update(make_state(mode="symmetric_ackermann"), now=0.0)
    gui.update(make_state(mode="lateral"), now=1.0)
    uuid, _ = gui_client.gui_by_label("Drive mode")
    gui_client.poll(lambda m: m.gui[uuid]["value"] == DRIVE_MODES["lateral"].label, "the dropdown showing lateral")
    assert [c for c in port.calls if c[0] == "set_mode"] == []


def test_readouts_show_poses_wheels_and_status_and_are_sent_only_on_change(gui_client, gui):
    state = make_state(truth=(1.25, -0.5, 0.285, 0.0, 0.0, 0.1), odometry=(1.3, -0.45, 0.12))
    gui.update(state, now=10.0)
    gui_client.poll(lambda m: _markdown(m, "odometry − truth") is not None, "the pose readout")
    uuid, text = _markdown(gui_client, "odometry − truth")
    assert "+1.250" in text and "+1.300" in text and "+0.050" in text
    assert _markdown(gui_client, "-92 … +34") is not None  # FL's own limits, in degrees
    status_uuid, status = _markdown(gui_client, "**Phase:**")
    assert "driving" in status and "CONNECTED" in status
    before = gui_client.gui_updates.get(uuid, 0)
    for i in range(1, 6):  # same state, readout period elapsed each time: nothing to send
        gui.update(state, now=10.0 + i)
    moved = dataclasses.replace(state, truth_pose=(2.0, -0.5, 0.285, 0.0, 0.0, 0.1))
    gui.update(moved, now=20.0)
    gui_client.poll(lambda m: "+2.000" in m.gui[uuid]["props"]["_markdown"], "the pose readout updated")
    assert gui_client.gui_updates.get(uuid, 0) == before + 1


def test_readouts_are_rate_limited(gui):
    gui.update(make_state(truth=(1.0, 0.0, 0.285, 0.0, 0.0, 0.0)), now=100.0)
    first = gui.pose_md.content
    gui.update(make_state(truth=(2.0, 0.0, 0.285, 0.0, 0.0, 0.0)), now=100.01)
    assert gui.pose_md.content == first
    gui.update(make_state(truth=(2.0, 0.0, 0.285, 0.0, 0.0, 0.0)), now=101.0)
    assert gui.pose_md.content != first


def test_error_plot_accumulates_clears_on_epoch_and_stays_bounded(gui):
    for i in range(50):
        state = dataclasses.replace(make_state(), distance_travelled=0.1 * i, odometry_error=0.001 * i)
        gui.update(state, now=float(i))
    x, y = gui.plot_points
    assert len(x) == 50 and x[-1] == pytest.approx(4.9) and y[-1] == pytest.approx(0.049)
    assert np.all(np.diff(x) > 0)
    gui.update(dataclasses.replace(make_state(epoch=1), distance_travelled=0.0, odometry_error=0.0), now=60.0)
    assert len(gui.plot_points[0]) == 1
    for i in range(1, 3 * PLOT_MAX_POINTS):
        state = dataclasses.replace(make_state(epoch=1), distance_travelled=0.02 * i, odometry_error=0.0)
        gui.update(state, now=60.0)  # same instant: accumulate only, nothing due to send
    x, _ = gui.plot_points
    assert len(x) <= PLOT_MAX_POINTS
    assert x[0] == pytest.approx(0.0) and x[-1] == pytest.approx(0.02 * (3 * PLOT_MAX_POINTS - 1))


def test_no_truth_means_no_plot_points_and_a_clear_readout(gui):
    state = dataclasses.replace(make_state(truth=None), odometry_error=None)
    gui.update(state, now=0.0)
    assert len(gui.plot_points[0]) == 0
    assert "no ground truth" in gui.pose_md.content


def test_status_text_names_estop_projection_and_unarmed_link():
    state = dataclasses.replace(
        make_state(),
        phase=Phase.ESTOP,
        estop=True,
        admissible=False,
        lease_holder="ws:2",
        backend={"name": "rover", "link": "STALE", "healthy": False, "armed": False, "requires_arming": True},
        message="e-stop latched by ws:2; release it to drive",
    )
    text = format_status(state)
    for needle in ("EMERGENCY STOP", "LATCHED", "`ws:2`", "STALE", "UNHEALTHY", "NOT ARMED", "projected", "release it to drive"):
        assert needle in text, needle


def test_wheel_at_its_limit_is_flagged():
    geometry = RoverGeometry.archimede()
    steer = (geometry.steer_limits[0, 1], 0.0, 0.0, 0.0)  # FL at +33.66 deg
    text = format_wheels(make_state(steer=steer))
    fl_line = next(line for line in text.splitlines() if line.startswith("| FL"))
    fr_line = next(line for line in text.splitlines() if line.startswith("| FR"))
    assert "at limit" in fl_line and "at limit" not in fr_line


def test_bad_starting_limits_are_refused(server, port):
    with pytest.raises(ValueError, match="max_linear_speed"):
        RoverGui(server, port, RoverGeometry.archimede(), max_linear_speed=5.0)


def test_the_speed_limit_sliders_end_at_the_api_maxima(server, port, monkeypatch):
    """The sliders' maxima are control.config's API maxima, read where the panel is built (a
    lower maximum there moves the slider's end and refuses a starting limit above it)."""
    import app.gui.panel as panel_module
    from control.config import API_MAX_LINEAR_SPEED, API_MAX_YAW_RATE

    mirror = SceneMirror(server.get_port())
    try:
        gui = RoverGui(server, port, RoverGeometry.archimede())
        mirror.poll(lambda m: m.gui_by_label("Max yaw rate [rad/s]") is not None, "the limit sliders")
        assert mirror.gui_by_label("Max speed [m/s]")[1]["props"]["max"] == pytest.approx(API_MAX_LINEAR_SPEED)
        assert mirror.gui_by_label("Max yaw rate [rad/s]")[1]["props"]["max"] == pytest.approx(API_MAX_YAW_RATE)
        gui.close()
    finally:
        mirror.close()
    monkeypatch.setattr(panel_module, "API_MAX_LINEAR_SPEED", 0.5)
    monkeypatch.setattr(panel_module, "API_MAX_YAW_RATE", 2.0)
    gui = RoverGui(server, port, RoverGeometry.archimede(), max_linear_speed=0.4, max_yaw_rate=1.0)
    try:
        assert (gui.linear_slider.max, gui.yaw_slider.max) == (pytest.approx(0.5), pytest.approx(2.0))
    finally:
        gui.close()
    with pytest.raises(ValueError, match="max_linear_speed must be within"):
        RoverGui(server, port, RoverGeometry.archimede(), max_linear_speed=0.6)
