"""Restarting the simulated rover with an edited geometry (POST /api/geometry, the what-if
panel's "Apply to the simulation"), against real server processes: the simulation, the API's
geometry and regions all follow, the new rover drives, a latched e-stop and the lease rules
carry over, a moving rover is refused, and the real rover always refuses."""

from __future__ import annotations

import math

import pytest

from sim.soil_file import soil_values
from sim.soils import SOILS
from tests.app.conftest import repeating
from tests.app.test_scene import SceneMirror

EDITED = {"steer_limits_deg": [[-45.0, 45.0]] * 4, "lx": 0.5, "ly": 0.3}
ARCHIMEDE = {"steer_limits_deg": [[-92.0, 33.66], [-33.66, 92.0], [-33.66, 92.0], [-92.0, 33.66]], "lx": 0.36, "ly": 0.2215}


@pytest.fixture(scope="module")
def own_srv(launch):
    """A server of its own: these tests change its rover."""
    server = launch()
    yield server
    server.stop()


@pytest.fixture
def sim_srv(own_srv, restore_server):
    restore_server(own_srv)
    return own_srv


def test_the_edited_rover_replaces_the_simulated_one_and_drives(sim_srv):
    with sim_srv.client() as http:
        answer = http.post("api/geometry", json=EDITED)
        assert answer.status_code == 200, answer.text
        assert answer.json()["min_turn_radius_m"]["symmetric_ackermann"] == pytest.approx(0.8, abs=1e-9)
        geometry = http.get("api/info").json()["geometry"]
        assert geometry["wheel_positions_m"] == [[0.5, 0.3], [0.5, -0.3], [-0.5, 0.3], [-0.5, -0.3]]
        assert geometry["steer_limits_deg"] == [[-45.0, 45.0]] * 4
        # The live regions are the new rover's: symmetric Ackermann from |y| = ly + lx cot 45 deg.
        real = http.get("api/regions", params={"mode": "symmetric_ackermann"}).json()
        assert min(abs(p[1]) for s in real["segments"] for p in s) == pytest.approx(0.8, abs=1e-9)
        state = sim_srv.wait_state(lambda s: s["phase"] == "idle" and s["truth_pose"] is not None)
        assert all(w["steer_max"] == pytest.approx(math.radians(45.0)) for w in state["wheels"])
        # The 3-D scene shows the same edited URDF: the left leg at y = ly, FL's steering at x = lx.
        viewer = SceneMirror(url=sim_srv.ws_url + "viser")
        try:
            leg, steer = "/rover/visual/left_leg", "/rover/visual/left_leg/fl_steer_link"
            viewer.poll(lambda m: leg in m.nodes and steer in m.nodes and m.nodes[steer]["position"], "the rover's links")
            assert viewer.nodes[leg]["position"][1] == pytest.approx(0.3, abs=1e-6)
            assert viewer.nodes[steer]["position"][0] == pytest.approx(0.5, abs=1e-6)
        finally:
            viewer.close()
        start = state["truth_pose"]["x"]
        with repeating(lambda: http.post("api/command", json={"vx": 0.2}), 0.1):
            moved = sim_srv.wait_state(lambda s: s["truth_pose"]["x"] > start + 0.1)
        assert moved["backend"]["name"] == "sim"
        sim_srv.wait_state(lambda s: s["phase"] == "idle" and all(w["speed_goal"] == 0.0 for w in s["wheels"]))
        assert http.post("api/geometry", json=ARCHIMEDE).status_code == 200


def test_a_moving_rover_is_refused_and_keeps_its_geometry(sim_srv):
    with sim_srv.client() as http:
        with repeating(lambda: http.post("api/command", json={"vx": 0.2}), 0.1):
            sim_srv.wait_state(lambda s: s["phase"] == "drive")
            answer = http.post("api/geometry", json=EDITED)
        assert answer.status_code == 409 and "stop it" in answer.json()["detail"]
        assert http.get("api/info").json()["geometry"]["wheel_positions_m"][0] == [0.36, 0.2215]


def test_a_latched_estop_and_the_lease_carry_over(sim_srv):
    with sim_srv.client() as http:
        assert http.post("api/estop").status_code == 200
        assert http.post("api/geometry", json=EDITED).status_code == 200
        state = sim_srv.wait_state(lambda s: s["truth_pose"] is not None and s["phase"] == "estop")
        assert state["estop"] is True
        refused = http.post("api/command", json={"vx": 0.2})
        assert refused.status_code == 409 and "e-stop" in refused.json()["detail"]
        # Another client may not change the rover while this one holds the lease.
        other = http.post("api/geometry", json=ARCHIMEDE, headers={"X-Client-Id": "someone-else"})
        assert other.status_code == 409 and "holds control" in other.json()["detail"]
        assert sim_srv.release(http).status_code == 200
        assert http.post("api/geometry", json=ARCHIMEDE).status_code == 200


def _idle_in(mode: str):
    return lambda s: s["mode"] == mode and s["phase"] == "idle" and all(w["speed_goal"] == 0.0 for w in s["wheels"])


def test_a_mode_the_edited_rover_cannot_drive_is_refused(sim_srv):
    """+-45 deg cannot point the wheels of a 1.0 x 0.6 m rover round its centre (that needs
    59 deg): in-place rotation is refused on it, and the rover is not edited while in it."""
    with sim_srv.client() as http:
        assert http.put("api/mode", json={"mode": "in_place", "policy": "paper"}).status_code == 200
        sim_srv.wait_state(_idle_in("in_place"))
        refused = http.post("api/geometry", json=EDITED)
        assert refused.status_code == 409 and "pick another drive mode" in refused.json()["detail"]
        # A refusal takes no lease: another client may still do what needs a free one.
        assert http.post("api/reset", headers={"X-Client-Id": "someone-else"}).status_code == 202
        assert http.get("api/info").json()["geometry"]["wheel_positions_m"][0] == [0.36, 0.2215]
        assert http.put("api/mode", json={"mode": "symmetric_ackermann", "policy": "paper"}).status_code == 200
        sim_srv.wait_state(_idle_in("symmetric_ackermann"))
        assert http.post("api/geometry", json=EDITED).status_code == 200
        answer = http.put("api/mode", json={"mode": "in_place", "policy": "paper"})
        assert answer.status_code == 409  # a valid mode, in conflict with the edited rover
        assert "in_place cannot be driven by this rover" in answer.json()["detail"] and "FL, FR, RL, RR" in answer.json()["detail"]
        assert http.get("api/mode").json()["mode"] == "symmetric_ackermann"
        assert http.post("api/geometry", json=ARCHIMEDE).status_code == 200
        assert http.put("api/mode", json={"mode": "in_place", "policy": "paper"}).status_code == 200


def test_an_edited_rover_keeps_a_soil_set_at_run_time(launch):
    """A fitted soil applied with PUT /api/sim/soil is the ground of a rover edited after it."""
    server = launch()
    try:
        with server.client() as http:
            soil = {**soil_values(SOILS["eac1a"]), "name": "lab"}
            assert http.put("api/sim/soil", json=soil).status_code == 202
            server.wait_state(lambda s: s["backend"]["details"].get("soil") == "lab" and s["phase"] == "idle")
            assert http.post("api/geometry", json=EDITED).status_code == 200
            state = server.wait_state(lambda s: s["truth_pose"] is not None and s["phase"] == "idle")
            assert state["backend"]["details"]["soil"] == "lab"
            assert all(w["steer_max"] == pytest.approx(math.radians(45.0)) for w in state["wheels"])
    finally:
        server.stop()


def test_bad_geometry_is_a_422_and_changes_nothing(sim_srv):
    with sim_srv.client() as http:
        answer = http.post("api/geometry", json={**EDITED, "steer_limits_deg": [[-100.0, 90.0]] * 4})
        assert answer.status_code == 422 and "FL steering range" in answer.text
        assert http.get("api/info").json()["geometry"]["wheel_positions_m"][0] == [0.36, 0.2215]


def test_the_real_rover_never_changes_its_geometry(run_emulator, launch):
    with run_emulator() as emulator:
        server = launch("--backend", "rover", "--rover-url", emulator["url"])
        try:
            with server.client() as http:
                answer = http.post("api/geometry", json=ARCHIMEDE)
                assert answer.status_code == 409
                assert "real rover" in answer.json()["detail"]
                assert http.get("api/info").json()["backend"] == "rover"
        finally:
            server.stop()
