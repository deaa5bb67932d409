"""The shadow simulation (`serve --backend rover --shadow-sim`) in the viser scene and panel: its
trace and ghost rover, the divergence readout, and the whole path end to end against the
project's rosbridge emulator (the real rover is the one thing tests stand in for).

Scene and panel tests use synthetic RoverStates that carry a shadow pose where a shadowed
backend publishes it: state.backend["details"]["shadow"]["pose"] = [x, y, z, roll, pitch, yaw]
(backend.report reads it back as state.backend_facts.shadow).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from app.gui import RoverGui, format_shadow, shadow_divergence, shadow_pose
from app.scene import RoverScene
from description.robot import urdf_path
from kinematics import RoverGeometry

# The scene fixtures are test_scene's own (a viser server, a RoverScene on a FakePort, a mirror
# client), imported so that pytest finds them here too.
from tests.app.test_scene import FakePort, SceneMirror, client, make_state, port, scene, server  # noqa: F401

BASE_Z = 0.285  # base_link height of the rover on flat ground [m]
SHADOW_TOGGLE = "Shadow-sim trace and ghost (magenta)"


def shadowed(state, pose, healthy: bool = True, message: str = ""):
    """`state` as a shadowed backend reports it: the shadow's pose (or None) in the details."""
    backend = {**state.backend, "name": "rover+shadow"}
    report = {"healthy": healthy, "message": message, "pose": None if pose is None else list(pose)}
    backend["details"] = {"shadow": report}
    return dataclasses.replace(state, backend=backend)


def chunk_points(mirror: SceneMirror, trace: str) -> np.ndarray:
    """All points of one trace's chunks as a browser tab holds them, (N, 3) [m]."""
    chunks = sorted(mirror.under(f"/traces/{trace}"))
    if not chunks:
        return np.zeros((0, 3))
    return np.concatenate([np.asarray(mirror.nodes[c]["props"]["points"], dtype=float).reshape(-1, 3) for c in chunks])


# -- the scene ----------------------------------------------------------------------------------


def test_the_ghost_appears_at_the_shadow_pose_only_with_a_shadow(scene, client):
    scene.update(make_state())
    client.poll(lambda m: "/shadow" in m.nodes and "/traces/shadow" in m.nodes, "the shadow nodes")
    assert not client.nodes["/shadow"]["visible"]  # no shadow simulation: nothing to show
    assert client.under("/traces/shadow") == set()
    _, toggle = client.gui_by_label(SHADOW_TOGGLE)
    assert toggle["props"]["visible"] is False

    pose = (1.0, 0.5, BASE_Z, 0.0, 0.0, 0.4)
    scene.update(shadowed(make_state(), pose))

    def ghost_placed(m):
        node = m.nodes["/shadow"]
        return node["visible"] and node["position"] is not None and np.allclose(node["position"], pose[:3])

    client.poll(ghost_placed, "the ghost at the shadow pose")
    ghost = client.nodes["/shadow/ghost"]
    assert ghost["type"] == "BoxMessage" and ghost["props"]["opacity"] < 1.0
    # Placed in one atomic batch with its position.
    assert tuple(client.nodes["/shadow"]["wxyz"]) == pytest.approx((math.cos(0.2), 0.0, 0.0, math.sin(0.2)))
    # The ghost's box stands on the ground below the shadow's base_link.
    assert ghost["props"]["dimensions"][2] == pytest.approx(scene.base_height)
    client.poll(lambda m: m.gui_by_label(SHADOW_TOGGLE)[1]["props"]["visible"], "the shadow toggle shown")

    # The shadow stops reporting a pose: the ghost goes, its trace stays.
    scene.update(shadowed(make_state(), None, healthy=False, message="sim stopped"))
    client.poll(lambda m: not m.nodes["/shadow"]["visible"], "the ghost hidden without a pose")
    assert scene.traces["shadow"].total_points == 1


def test_the_shadow_trace_grows_in_its_own_colour_and_clears_on_a_new_epoch(scene, client):
    for i in range(30):
        truth = (0.05 * i, 0.0, BASE_Z, 0.0, 0.0, 0.0)
        shadow = (0.04 * i, 0.002 * i, BASE_Z, 0.0, 0.0, 0.0)
        scene.update(shadowed(make_state(truth=truth, odometry=(0.05 * i, 0.0, 0.0)), shadow))
    client.poll(
        lambda m: len(chunk_points(m, "shadow"))
        and chunk_points(m, "shadow")[:, 0].max() == pytest.approx(0.04 * 29, abs=1e-5),
        "the shadow trace reaching the last shadow pose",
    )
    points = chunk_points(client, "shadow")
    # On the ground under the shadow's base_link, following the shadow, not the truth.
    assert np.allclose(points[:, 2], BASE_Z - scene.base_height, atol=0.02)
    assert np.allclose(points[:, 1], points[:, 0] * 0.05, atol=1e-5)
    colours = {
        trace: np.asarray(client.nodes[sorted(client.under(f"/traces/{trace}"))[-1]]["props"]["colors"]).tobytes()
        for trace in ("shadow", "truth", "odometry")
    }
    assert len(set(colours.values())) == 3

    old = client.under("/traces/shadow")
    scene.update(shadowed(make_state(epoch=1), (2.0, 0.0, BASE_Z, 0.0, 0.0, 0.0)))
    client.poll(lambda m: not (old & set(m.nodes)), "the old shadow chunks removed")
    assert scene.traces["shadow"].total_points == 1


def test_the_shadow_trace_is_chunked_and_bounded(server, monkeypatch):
    import app.scene.traces as traces_module

    monkeypatch.setattr(traces_module, "TRACE_CHUNK_POINTS", 10)
    monkeypatch.setattr(traces_module, "TRACE_MAX_POINTS", 40)
    scene = RoverScene(server, RoverGeometry.archimede(), urdf_path(), FakePort())
    try:
        for i in range(300):
            scene.update(shadowed(make_state(), (0.02 * i, 0.0, BASE_Z, 0.0, 0.0, 0.0)))
        assert scene.traces["shadow"].total_points == 300
        assert 1 < scene.traces["shadow"].chunk_count <= 4
        mirror = SceneMirror(server.get_port())
        try:
            mirror.poll(lambda m: bool(m.under("/traces/shadow")), "the shadow trace")
            xs = chunk_points(mirror, "shadow")[:, 0]
            assert xs.max() == pytest.approx(0.02 * 299, abs=1e-4) and xs.min() > 0.02 * (299 - 40)
        finally:
            mirror.close()
    finally:
        scene.close()


def test_the_toggle_hides_the_shadow_trace_and_ghost(server, scene, client):
    pose = (0.5, 0.0, BASE_Z, 0.0, 0.0, 0.0)
    scene.update(shadowed(make_state(), pose))
    client.poll(lambda m: m.nodes.get("/shadow", {}).get("visible"), "the ghost shown")
    client.register(server)
    uuid, _ = client.gui_by_label(SHADOW_TOGGLE)
    client.send({"type": "GuiUpdateMessage", "uuid": uuid, "updates": {"value": False}})
    client.poll(
        lambda m: not m.nodes["/shadow"]["visible"] and not m.nodes["/traces/shadow"]["visible"],
        "the shadow trace and ghost hidden",
    )
    # The next ticks keep them hidden (the hidden trace grows on, in the same batch as the
    # ghost's visibility); the other traces are untouched.
    scene.update(shadowed(make_state(), (0.6, 0.0, BASE_Z, 0.0, 0.0, 0.0)))
    client.poll(lambda m: len(chunk_points(m, "shadow")) and chunk_points(m, "shadow")[:, 0].max() == pytest.approx(0.6),
                "the hidden shadow trace reaching the next pose")
    assert not client.nodes["/shadow"]["visible"] and client.nodes["/traces/truth"]["visible"]
    client.send({"type": "GuiUpdateMessage", "uuid": uuid, "updates": {"value": True}})
    client.poll(lambda m: m.nodes["/shadow"]["visible"] and m.nodes["/traces/shadow"]["visible"], "shown again")


# -- the divergence readout -----------------------------------------------------------------------


def test_shadow_pose_is_read_only_when_complete_and_finite():
    state = make_state()
    assert shadow_pose(state) is None  # not a shadowed backend
    assert shadow_pose(shadowed(state, None)) is None
    assert shadow_pose(shadowed(state, (1, 2, 0.3, 0, 0, 0.5))) == (1.0, 2.0, 0.3, 0.0, 0.0, 0.5)
    for bad in ([1.0, 2.0, 0.3], [None, 2.0, 0.3, 0.0, 0.0, 0.5], [1.0, 2.0, 0.3, 0.0, 0.0, math.nan], [True] * 6):
        broken = dataclasses.replace(state, backend={"details": {"shadow": {"pose": bad}}})
        assert shadow_pose(broken) is None, bad


def test_divergence_uses_truth_when_there_is_one_else_odometry():
    shadow = (0.7, 0.4, BASE_Z, 0.0, 0.0, -0.1)
    with_truth = shadowed(make_state(truth=(1.0, 0.0, BASE_Z, 0.0, 0.0, 0.1), odometry=(5.0, 5.0, 0.0)), shadow)
    gap, heading = shadow_divergence(with_truth)
    assert gap == pytest.approx(0.5) and heading == pytest.approx(0.2)
    without = shadowed(
        make_state(truth=None, odometry=(0.7, -0.6, math.pi - 0.05)), (0.7, 0.4, BASE_Z, 0.0, 0.0, -math.pi + 0.05)
    )
    gap, heading = shadow_divergence(without)
    assert gap == pytest.approx(1.0) and heading == pytest.approx(-0.1)  # wrapped across ±180°
    assert "rover (odometry)" in format_shadow(without, 1.0, 0.1)
    assert shadow_divergence(make_state()) is None


def test_readout_shows_the_gap_and_its_maximum_and_is_hidden_without_a_shadow(server):
    gui = RoverGui(server, FakePort(), RoverGeometry.archimede())
    mirror = SceneMirror(server.get_port())
    try:
        mirror.poll(lambda m: m.gui_by_label("Shadow simulation") is not None, "the shadow folder")
        folder_uuid, folder = mirror.gui_by_label("Shadow simulation")
        gui.update(make_state(truth=(1.0, 0.0, BASE_Z, 0.0, 0.0, 0.0)), now=0.0)
        assert folder["props"]["visible"] is False and gui.shadow_folder.visible is False

        far = shadowed(make_state(truth=(1.0, 0.0, BASE_Z, 0.0, 0.0, 0.1)), (0.7, 0.4, BASE_Z, 0.0, 0.0, -0.1))
        gui.update(far, now=1.0)
        mirror.poll(lambda m: m.gui[folder_uuid]["props"]["visible"], "the shadow folder shown")
        near = shadowed(make_state(truth=(1.0, 0.0, BASE_Z, 0.0, 0.0, 0.0)), (0.9, 0.0, BASE_Z, 0.0, 0.0, 0.05))
        gui.update(near, now=2.0)

        def readout(m):
            for component in m.gui.values():
                text = component["props"].get("_markdown", "")
                if "Position gap" in text and "0.100 m" in text:
                    return text
            return None

        mirror.poll(lambda m: readout(m) is not None, "the readout of the near state")
        text = readout(mirror)
        # Now 0.1 m and -2.9° apart; at most 0.5 m and 11.5° apart so far.
        assert "**Position gap:** 0.100 m (max 0.500 m)" in text
        assert "**Heading gap:** -2.9° (max 11.5°)" in text
        assert "| rover (truth) | +1.000 | +0.000 | +0.0 |" in text
        assert "| shadow sim | +0.900 | +0.000 | +2.9 |" in text
        assert gui.max_divergence == (pytest.approx(0.5), pytest.approx(0.2))

        # A new epoch (reset or clear) starts the maximum again.
        gui.update(dataclasses.replace(near, trace_epoch=1), now=3.0)
        assert gui.max_divergence == (pytest.approx(0.1), pytest.approx(0.05))
        assert "(max 0.100 m)" in gui.shadow_md.content
    finally:
        mirror.close()
        gui.close()


def test_peaks_between_readouts_count_towards_the_maximum(server):
    gui = RoverGui(server, FakePort(), RoverGeometry.archimede())
    try:
        origin = (0.0, 0.0, BASE_Z, 0.0, 0.0, 0.0)
        ahead = (0.3, 0.0, BASE_Z, 0.0, 0.0, 0.0)
        gui.update(shadowed(make_state(truth=origin), origin), now=0.0)
        # 0.01 s later: not yet time to re-render, but the peak must still be kept.
        gui.update(shadowed(make_state(truth=ahead), origin), now=0.01)
        gui.update(shadowed(make_state(truth=origin), origin), now=1.0)
        assert "**Position gap:** 0.000 m (max 0.300 m)" in gui.shadow_md.content
    finally:
        gui.close()


def test_an_unhealthy_or_silent_shadow_says_so():
    state = make_state()
    assert "no pose yet" in format_shadow(shadowed(state, None), 0.0, 0.0)
    sick = shadowed(state, (0.0, 0.0, BASE_Z, 0.0, 0.0, 0.0), healthy=False, message="physics diverged")
    text = format_shadow(sick, 0.0, 0.0)
    assert "UNHEALTHY" in text and "physics diverged" in text


# -- end to end: serve --backend rover --shadow-sim -----------------------------------------------


@pytest.fixture(scope="module")
def emulator(run_emulator):
    with run_emulator() as info:
        yield info


def test_serve_with_a_shadow_simulation_overlays_its_track(emulator, launch, teleop_factory):
    server = launch("--backend", "rover", "--shadow-sim", "--rover-url", emulator["url"])
    try:
        first = server.state()
        assert first["backend"]["name"].endswith("+shadow")
        start = first["backend"]["details"]["shadow"]["pose"]
        assert start is not None and abs(start[0]) < 0.05

        client = teleop_factory(server)
        client.take_control()
        client.send({"type": "arm"})
        client.wait_state(lambda s: s["backend"]["armed"])
        with client.hold(vx=0.2):
            client.wait_state(lambda s: s["backend"]["details"]["shadow"]["pose"][0] > 0.3)
        # Both the rover (its odometry) and the simulation fed the same commands moved forward.
        state = server.wait_state(lambda s: s["phase"] == "idle")
        shadow = state["backend"]["details"]["shadow"]
        assert shadow["healthy"] and shadow["pose"][0] > 0.3 and abs(shadow["pose"][1]) < 0.05
        assert state["odometry_pose"]["x"] > 0.3

        viewer = SceneMirror(url=server.ws_url + "viser")
        try:
            # The traces' chunks and the ghost's pose can arrive in different message windows
            # (a fresh-clone run saw the odometry trace's first chunk only): wait for all three.
            def reached(m, trace):
                points = chunk_points(m, trace)
                return len(points) > 0 and points[:, 0].max() > 0.3

            viewer.poll(
                lambda m: reached(m, "shadow") and reached(m, "odometry")
                and m.nodes.get("/shadow", {}).get("position") is not None,
                "the shadow and odometry traces and the ghost's pose over viser's WebSocket",
            )
            ghost = viewer.nodes["/shadow"]
            assert ghost["visible"] and ghost["position"][0] == pytest.approx(shadow["pose"][0], abs=0.05)
        finally:
            viewer.close()
    finally:
        server.stop()
