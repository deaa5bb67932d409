"""The scene's motion preview and predictive display (app.scene.motion.MotionOverlay), driven by
synthetic RoverState snapshots and watched through a minimal viser client (tests.app.test_scene's
SceneMirror): where the ghosts stand, that the nodes are built once and updated in place."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import viser

from app.scene.motion import MotionOverlay, compose
from app.settings import Settings
from backend.state import Phase
from kinematics import RoverGeometry, solve
from tests.app.test_scene import SceneMirror, make_state

GEOMETRY = RoverGeometry.archimede()
ARC = (0.2, 0.0, 0.25)  # symmetric Ackermann about (0, 0.8 m)
HORIZON = 2.0
#: Messages that change an existing node; anything else naming a node creates it.
UPDATES = {"SceneNodeUpdateMessage", "SetPositionMessage", "SetOrientationMessage", "SetSceneNodeVisibilityMessage"}
NODES = ("/preview", "/preview/ghost", "/preview/path", "/preview/pause", "/predicted", "/predicted/ghost", "/predicted/path")


@pytest.fixture
def server():
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    yield server
    server.stop()


@pytest.fixture
def overlay(server):
    settings = Settings(preview_horizon_s=HORIZON, linear_accel=10.0, yaw_accel=30.0)
    overlay = MotionOverlay(server, GEOMETRY, settings, base_height=0.2, preview_period=0.0)
    yield overlay
    overlay.close()


class Mirror(SceneMirror):
    """SceneMirror that also keeps each node's orientation (wxyz)."""

    def _apply(self, message: dict) -> None:
        super()._apply(message)
        if message["type"] == "SetOrientationMessage" and message.get("name") in self.nodes:
            self.nodes[message["name"]]["wxyz"] = tuple(message["wxyz"])

    def pose(self, name: str) -> tuple[float, float, float]:
        """A node's (x, y, yaw) in its parent's frame (yaw about z)."""
        node = self.nodes[name]
        x, y = (node["position"] or (0.0, 0.0, 0.0))[:2]
        w, _, _, z = node.get("wxyz", (1.0, 0.0, 0.0, 0.0))
        return x, y, 2.0 * math.atan2(z, w)

    def world_path(self, root: str) -> np.ndarray:
        """The path under `root` as (N, 2) world points: its segments placed by root's pose."""
        segments = np.asarray(self.nodes[f"{root}/path"]["props"]["points"], dtype=float).reshape(-1, 2, 3)
        points = np.vstack((segments[:, 0, :], segments[-1:, 1, :]))
        return compose(self.pose(root), points)[:, :2]

    def world_ghost(self, root: str) -> np.ndarray:
        ghost = self.pose(f"{root}/ghost")
        return compose(self.pose(root), np.array([ghost]))[0]


@pytest.fixture
def client(server):
    mirror = Mirror(server.get_port())
    yield mirror
    mirror.close()


def driving(truth=(1.0, 2.0, 0.285, 0.0, 0.0, math.pi / 2), **changes):
    """A rover driving the ARC, its wheels at the arc's steering."""
    steer = tuple(float(v) for v in solve("symmetric_ackermann", np.array(ARC), GEOMETRY).steer[0])
    state = make_state(truth=truth, odometry=(truth[0], truth[1], truth[5]), steer=steer)
    return dataclasses.replace(state, command=ARC, **changes)


def created(mirror: SceneMirror, name: str) -> int:
    return sum(1 for kind, node in mirror.log if node == name and kind not in UPDATES)


def visible(mirror: SceneMirror, name: str) -> bool:
    node = mirror.nodes.get(name)
    return node is not None and node["visible"]


def test_nodes_are_named_and_hidden_while_nothing_is_held(overlay, client):
    overlay.update(dataclasses.replace(driving(), command=(0.0, 0.0, 0.0), phase=Phase.IDLE), 0.0)
    client.poll(lambda m: all(name in m.nodes for name in NODES), "the overlay's nodes")
    assert not any(visible(client, name) for name in ("/preview", "/predicted", "/preview/pause"))


def test_a_held_arc_puts_the_ghost_at_the_arc_end_and_updates_in_place(overlay, client):
    truth = (1.0, 2.0, 0.285, 0.0, 0.0, math.pi / 2)
    for _ in range(3):
        overlay.update(driving(truth), 0.0)
    # The arc of radius 0.8 m for HORIZON s at 0.25 rad/s, from the rover facing +y (world).
    angle = 0.25 * HORIZON
    local = (0.8 * math.sin(angle), 0.8 * (1.0 - math.cos(angle)))
    expected = (truth[0] - local[1], truth[1] + local[0])

    def placed(m):
        return visible(m, "/preview") and m.nodes["/preview"]["position"] is not None and "wxyz" in m.nodes["/preview"]

    client.poll(placed, "the preview ghost and path shown")
    assert client.world_ghost("/preview")[:2] == pytest.approx(expected, abs=2e-3)
    points = client.world_path("/preview")
    assert points[0] == pytest.approx(truth[:2], abs=1e-4) and points[-1] == pytest.approx(expected, abs=2e-3)
    assert not visible(client, "/preview/pause"), "driving on: no re-steer"
    assert all(created(client, name) == 1 for name in NODES), "nodes are built once, then updated"
    # Driving on along the arc: the frame moves with the rover; the path, fixed in it, is not re-sent.
    sent = sum(1 for kind, node in client.log if node == "/preview/path")
    moved = (truth[0] - 0.05, truth[1] + 0.1, truth[2], 0.0, 0.0, truth[5] + 0.125)
    overlay.update(driving(moved), 0.0)
    client.poll(lambda m: m.pose("/preview")[0] == pytest.approx(moved[0], abs=1e-6), "the preview frame moved")
    assert sum(1 for kind, node in client.log if node == "/preview/path") == sent


def test_a_re_steer_shows_its_pause(overlay, client):
    overlay.update(driving(), 0.0)  # steering at the arc
    state = dataclasses.replace(driving(), command=(0.0, 0.2, 0.0), phase=Phase.IDLE, mode="general_ackermann")
    overlay.update(state, 0.0)  # a crab at 90 deg: the wheels turn far first
    client.poll(lambda m: visible(m, "/preview/pause") and "re-steer" in m.nodes["/preview/pause"]["props"]["text"],
                "the re-steer pause label")


def test_a_picked_icr_previews_the_drive_about_it_before_driving(overlay, client):
    idle = dataclasses.replace(driving(), command=(0.0, 0.0, 0.0), phase=Phase.IDLE)
    overlay.update(idle, 0.0, target_icr=np.array([0.0, 1.0]), icr_speed=0.1)
    client.poll(lambda m: visible(m, "/preview"), "the click preview")
    # About (0, 1 m) forward at 0.1 m/s: the ghost ends up ahead and to the left.
    client.poll(lambda m: m.pose("/preview/ghost")[0] > 0.1 and m.pose("/preview/ghost")[1] > 0.0, "the ghost on the arc")
    overlay.update(idle, 0.0, target_icr=None, icr_speed=0.1)
    client.poll(lambda m: not visible(m, "/preview"), "the preview hidden without a pick")


def test_an_estop_previews_nothing(overlay, client):
    overlay.update(driving(), 0.0)
    client.poll(lambda m: visible(m, "/preview"), "the preview while driving")
    overlay.update(driving(phase=Phase.ESTOP), 0.0)
    client.poll(lambda m: not visible(m, "/preview"), "no preview in e-stop")


def test_a_delayed_link_draws_the_predicted_rover_and_its_path_from_the_delayed_one(overlay, client):
    truth = (0.0, 0.0, 0.285, 0.0, 0.0, 0.0)
    path = tuple((0.02 * k, 0.0) for k in range(48))  # straight ahead to x = 0.94 m
    state = driving(truth, link_delay=1.0, predicted_pose=(0.94, 0.0, 0.0), predicted_path=path)
    overlay.update(state, 0.0)
    client.poll(lambda m: visible(m, "/predicted") and m.nodes["/predicted/ghost"]["position"] is not None,
                "the predicted ghost")
    assert client.world_ghost("/predicted")[:2] == pytest.approx((0.94, 0.0), abs=1e-6)
    points = client.world_path("/predicted")
    assert points[0] == pytest.approx((0.0, 0.0), abs=1e-9) and points[-1] == pytest.approx((0.94, 0.0))
    # The preview starts where the commands sent now take effect: at the predicted rover.
    client.poll(lambda m: visible(m, "/preview") and m.nodes["/preview"]["position"] is not None, "the preview")
    assert client.world_path("/preview")[0] == pytest.approx((0.94, 0.0), abs=1e-4)
    # Without a delay, no predicted rover.
    overlay.update(dataclasses.replace(state, link_delay=None), 0.0)
    client.poll(lambda m: not visible(m, "/predicted"), "the predicted rover hidden without a delay")
