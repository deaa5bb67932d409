"""Driving the simulated rover over WS /api/teleop against a real server process: motion,
watchdog, e-stop latch and release, control-lease conflicts."""

from __future__ import annotations

import math
import threading

import pytest

from app.api.models import RoverStateOut
from tests.app.conftest import DEADLINE

#: The drive input of these tests [m/s], well inside the default speed limit.
SPEED = 0.3


def moved(state: dict, start: dict) -> float:
    a, b = state["truth_pose"], start["truth_pose"]
    return math.hypot(a["x"] - b["x"], a["y"] - b["y"])


def stopped(state: dict) -> bool:
    return (
        state["phase"] == "idle"
        and state["twist"] == {"vx": 0.0, "vy": 0.0, "wz": 0.0}
        and all(w["speed_goal"] == 0.0 and abs(w["speed"]) < 0.05 for w in state["wheels"])
    )


def test_hello_then_state_frames_in_the_documented_shape(srv, teleop_factory):
    client = teleop_factory(srv)
    assert client.hello["can_drive"] is True
    assert client.hello["client_id"].startswith("ws:")
    frame = client.next_of("state")
    RoverStateOut.model_validate({k: v for k, v in frame.items() if k != "type"})
    assert len(frame["wheels"]) == 4 and [w["name"] for w in frame["wheels"]] == ["fl", "fr", "rl", "rr"]


def test_driving_forward_moves_the_truth_and_the_watchdog_stops_it(srv, teleop_factory):
    client = teleop_factory(srv)
    start = client.take_control()
    with client.hold(vx=SPEED):
        driving = client.wait_state(lambda s: s["phase"] == "drive")
        assert driving["command"] == {"vx": SPEED, "vy": 0.0, "wz": 0.0}
        far = client.wait_state(lambda s: moved(s, start) > 0.3)
    # Straight ahead: no sideways drift or yaw to speak of, and odometry agrees with the truth.
    yaw = start["truth_pose"]["yaw"]
    dx = far["truth_pose"]["x"] - start["truth_pose"]["x"]
    dy = far["truth_pose"]["y"] - start["truth_pose"]["y"]
    assert -math.sin(yaw) * dx + math.cos(yaw) * dy == pytest.approx(0.0, abs=0.02)
    assert abs(far["truth_pose"]["yaw"] - start["truth_pose"]["yaw"]) < 0.05
    assert far["odometry_error"] < 0.05
    assert far["distance_travelled"] > 0.3

    # No more drive input: the watchdog ramps the rover down to a stop on its own, though the
    # lease is still held (renewed without driving, so it cannot lapse however slow the stop is
    # seen): the watchdog stops motion, not the lease.
    holders = []
    with client.renewing():
        halted = client.wait_state(lambda s: holders.append(s["lease_holder"]) or stopped(s))
    assert halted["command"] == {"vx": 0.0, "vy": 0.0, "wz": 0.0}
    # Every state on the way (the stream sends each at 30 Hz; a renewal comes every 0.2 s) shows
    # the lease held: had the watchdog dropped it, frames between the drop and the next renewal
    # would show no holder.
    assert set(holders) == {client.id}
    # ... and it stays stopped.
    later = [client.next_of("state") for _ in range(10)][-1]
    assert moved(later, halted) < 0.005


def test_estop_latches_until_released_and_needs_neutral_input_after(srv, teleop_factory):
    driver = teleop_factory(srv)
    bystander = teleop_factory(srv)
    driver.take_control()
    with driver.hold(vx=SPEED):
        driver.wait_state(lambda s: s["phase"] == "drive")
        bystander.send({"type": "estop"})  # any client may e-stop, without the lease
        latched = driver.wait_state(lambda s: s["phase"] == "estop")
        assert latched["estop"] is True
        assert all(w["speed_goal"] == 0.0 for w in latched["wheels"])
        assert "e-stop latched" in driver.wait_error()  # drive frames are refused while latched
        driver.wait_state(lambda s: all(abs(w["speed"]) < 0.05 for w in s["wheels"]))

        # Another client cannot release it while the driver holds the lease.
        bystander.send({"type": "estop_release", "generation": latched["estop_generation"]})
        assert driver.id in bystander.wait_error()
        assert driver.wait_state(lambda s: True)["estop"] is True

        # Released while the key is still held: the rover waits for neutral input.
        driver.send({"type": "estop_release", "generation": latched["estop_generation"]})
        waiting = driver.wait_state(lambda s: not s["estop"] and "release the drive controls" in s["message"])
        assert waiting["phase"] == "idle" and waiting["twist"]["vx"] == 0.0
    driver.wait_state(lambda s: s["message"] == "")
    with driver.hold(vx=SPEED):
        driver.wait_state(lambda s: s["phase"] == "drive" and s["twist"]["vx"] > 0.0)


def test_rest_estop_is_open_to_anyone_and_latches(srv, teleop_factory):
    watcher = teleop_factory(srv)
    with srv.client() as http:
        response = http.post("api/estop")
        assert response.status_code == 200
        assert response.json()["estop"] is True
        generation = response.json()["generation"]
        watcher.wait_state(lambda s: s["phase"] == "estop")
        refused = http.post("api/command", json={"vx": 0.1})
        assert refused.status_code == 409
        assert "e-stop latched" in refused.json()["detail"]
        released = http.post("api/estop/release", params={"generation": generation})
        assert released.status_code == 200 and released.json()["estop"] is False
    watcher.wait_state(lambda s: s["phase"] == "idle" and not s["estop"])


def test_a_release_naming_an_older_estop_keeps_a_later_one(srv, teleop_factory):
    """An operator releases the e-stop they saw; someone else has pressed it again since: the
    latch stays, over REST and over the WebSocket, until a release names the newer press."""
    watcher = teleop_factory(srv)
    with srv.client() as http:
        seen = http.post("api/estop").json()["generation"]
        watcher.wait_state(lambda s: s["estop"] and s["estop_generation"] == seen)
        released = http.post("api/estop/release", params={"generation": seen})
        assert released.status_code == 200 and released.json()["estop"] is False
        later = http.post("api/estop").json()["generation"]
        assert later > seen
        stale = http.post("api/estop/release", params={"generation": seen})
        assert stale.status_code == 409 and "e-stop" in stale.json()["detail"]
        assert http.get("api/state").json()["estop"] is True
        unknown = http.post("api/estop/release", params={"generation": later + 1})
        assert unknown.status_code == 409 and "has not happened" in unknown.json()["detail"]
        watcher.send({"type": "estop_release", "generation": seen})
        assert "e-stop" in watcher.wait_error()
        assert watcher.wait_state(lambda s: True)["estop"] is True
        watcher.send({"type": "estop_release", "generation": later})
        watcher.wait_state(lambda s: not s["estop"] and s["estop_generation"] == later)


def test_a_release_that_names_no_press_is_refused_and_the_latch_stays(srv, teleop_factory):
    """REST (422 naming the query parameter) and the WebSocket (an error frame naming the
    field): a release must say which press it releases."""
    watcher = teleop_factory(srv)
    with srv.client() as http:
        seen = http.post("api/estop").json()["generation"]
        refused = http.post("api/estop/release")
        assert refused.status_code == 422
        (error,) = refused.json()["detail"]
        assert error["loc"] == ["query", "generation"] and error["type"] == "missing"
        assert http.get("api/state").json()["estop"] is True
        watcher.send({"type": "estop_release"})
        assert "generation" in watcher.wait_error()
        watcher.send({"type": "estop_release", "generation": None})
        assert "generation" in watcher.wait_error()
        assert watcher.wait_state(lambda s: True)["estop"] is True
        assert http.get("api/state").json()["estop_generation"] == seen


#: Rounds of a press racing a release of the press before it, over the real server.
SERVER_RACES = 60


def test_a_press_racing_a_release_of_the_earlier_press_stays_latched(srv):
    """Two REST clients started together (a barrier): one presses, one releases the press it
    saw. In whatever order the server takes them, the new press is latched afterwards."""
    barrier = threading.Barrier(2, timeout=DEADLINE)
    lost, refused = [], 0
    with srv.client() as presser, srv.client() as releaser:
        seen = presser.post("api/estop").json()["generation"]
        for round_index in range(SERVER_RACES):
            answers = {}

            def press(answers=answers) -> None:
                barrier.wait()
                answers["press"] = presser.post("api/estop")

            def release(seen=seen, answers=answers) -> None:
                barrier.wait()
                answers["release"] = releaser.post("api/estop/release", params={"generation": seen})

            threads = [threading.Thread(target=press), threading.Thread(target=release)]
            for thread in threads:
                thread.start()
            for thread in threads:
                thread.join(DEADLINE)
            assert answers["press"].status_code == 200 and answers["release"].status_code in (200, 409), answers
            refused += answers["release"].status_code == 409
            state = srv.state()
            if not (state["estop"] and state["estop_generation"] == seen + 1):
                lost.append((round_index, state["estop"], state["estop_generation"]))
            seen += 1
    assert lost == [], f"{len(lost)} of {SERVER_RACES} presses cleared by a release of the press before"
    assert refused > 0  # not vacuous: some presses came first, or while a release was on its way


def test_one_client_drives_the_others_watch(srv, teleop_factory):
    first = teleop_factory(srv)
    second = teleop_factory(srv)
    first.take_control()

    second.send({"type": "take_control"})
    assert first.id in second.wait_error()
    second.send({"type": "drive", "vx": SPEED, "vy": 0.0, "wz": 0.0})
    assert "take_control" in second.wait_error()
    with srv.client(headers={"X-Client-Id": "script"}) as http:
        conflict = http.post("api/command", json={"vx": SPEED})
        assert conflict.status_code == 409
        assert first.id in conflict.json()["detail"]
        assert http.put("api/mode", json={"mode": "in_place"}).status_code == 409
    state = second.wait_state(lambda s: True)
    assert state["lease_holder"] == first.id and state["command"]["vx"] == 0.0

    first.send({"type": "release_control"})
    released = first.wait_state(lambda s: s["lease_holder"] is None)
    second.wait_state(lambda s: s["time"] >= released["time"])  # skip frames from before
    taken = second.take_control()
    first.send({"type": "take_control"})
    assert second.id in first.wait_error()

    # Closing the socket gives the lease up.
    second.close()
    first.wait_state(lambda s: s["time"] > taken["time"] and s["lease_holder"] is None)


def test_the_lease_ends_after_silence(srv, teleop_factory):
    quiet = teleop_factory(srv)
    other = teleop_factory(srv)
    taken = quiet.take_control()
    # quiet says nothing more: after lease_timeout_s of silence the lease is free again.
    lapsed = other.wait_state(lambda s: s["time"] > taken["time"] and s["lease_holder"] is None)
    assert lapsed["time"] - taken["time"] > 0.5 * quiet.hello["lease_timeout_s"]  # not released at once
    other.take_control()


def test_a_silent_holder_retakes_a_free_lease_by_driving(srv, teleop_factory):
    client = teleop_factory(srv)
    taken = client.take_control()
    client.wait_state(lambda s: s["time"] > taken["time"] and s["lease_holder"] is None)
    with client.hold(vx=0.2):
        client.wait_state(lambda s: s["lease_holder"] == client.id and s["phase"] == "drive")
    assert client.errors == []


def test_rest_command_takes_a_free_lease_for_its_duration(srv, teleop_factory):
    watcher = teleop_factory(srv)
    with srv.client(headers={"X-Client-Id": "script"}) as http:
        response = http.post("api/command", json={"vx": SPEED, "duration": 1.5})
        assert response.status_code == 200
        body = response.json()
        assert body["lease_holder"] == "rest:script" and body["duration"] == 1.5
        watcher.wait_state(lambda s: s["phase"] == "drive" and s["lease_holder"] == "rest:script")
        watcher.send({"type": "take_control"})
        assert "rest:script" in watcher.wait_error()
    # The request lapses by itself: the rover stops and the lease frees.
    watcher.wait_state(lambda s: stopped(s) and s["lease_holder"] is None)


def test_speed_limits_scale_the_request(srv, teleop_factory):
    with srv.client() as http:
        limited = http.put("api/limits", json={"max_linear": 0.1, "max_angular": 1.0})
        assert limited.status_code == 200 and limited.json() == {"max_linear": 0.1, "max_angular": 1.0}
    client = teleop_factory(srv)
    client.take_control()
    with client.hold(vx=SPEED):
        state = client.wait_state(lambda s: s["command"]["vx"] > 0.0)
    assert state["command"]["vx"] == 0.1


def test_mode_switch_stops_resteers_confirms_then_drives(srv, teleop_factory):
    client = teleop_factory(srv)
    client.take_control()
    phases: list[str] = []

    def record(state: dict) -> None:
        if not phases or phases[-1] != state["phase"]:
            phases.append(state["phase"])

    with client.hold(wz=0.5):
        # Symmetric Ackermann turns a pure yaw request into a forward arc at the minimum radius.
        # (Wait for full speed: stopping from a crawl takes less than one state frame.)
        arc = client.wait_state(lambda s: s["phase"] == "drive" and s["twist"]["vx"] > 0.25)
        assert arc["icr"]["x"] == 0.0 and arc["icr"]["y"] > 0.7
        client.send({"type": "mode", "mode": "in_place"})
        spinning = client.wait_state(
            lambda s: record(s) or (s["mode"] == "in_place" and s["phase"] == "drive" and s["twist"]["wz"] > 0.0)
        )
    assert "stopping" in phases, phases
    after_switch = phases[phases.index("stopping") :]
    assert [p for p in after_switch if p in ("stopping", "resteer", "confirm", "drive")][:3] == [
        "stopping",
        "resteer",
        "confirm",
    ]
    assert spinning["twist"]["vx"] == 0.0 and spinning["icr"] == {"x": 0.0, "y": 0.0}
    # In place: each wheel tangent to the circle about the body origin (+-58.4 deg).
    assert [round(w["steer_goal"], 3) for w in spinning["wheels"]] == [-1.019, 1.019, 1.019, -1.019]
