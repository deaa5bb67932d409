"""`archimede serve --backend rover` against the project's rosbridge emulator (the real rover
is the one thing tests stand in for): arming, driving, a frozen link faulting the loop, the
e-stop going through the link's own latch and e-stop topic, and an arc on both command paths."""

from __future__ import annotations

import json
import math
import socket
import time

import pytest

from tests.app.conftest import POLL_INTERVAL

#: The e-stop topic the emulated rover listens on and the link is configured to publish.
ESTOP_TOPIC = "/Archimede/estop"
DEADLINE = 20.0


@pytest.fixture(scope="module")
def emulator(run_emulator):
    with run_emulator("--control-port", "0", "--estop-topic", ESTOP_TOPIC) as info:
        yield info


def control(emulator: dict, command: dict) -> dict:
    with socket.create_connection(("127.0.0.1", emulator["control_port"]), timeout=10) as sock:
        sock.sendall((json.dumps(command) + "\n").encode())
        reply = sock.makefile().readline()
    return json.loads(reply)


def rover_estopped(emulator: dict) -> bool:
    return control(emulator, {"cmd": "state"})["rover"]["estopped"]


def wait_rover_estopped(emulator: dict, expected: bool) -> None:
    end = time.monotonic() + DEADLINE
    while rover_estopped(emulator) is not expected:
        if time.monotonic() > end:
            raise AssertionError(f"the emulated rover's e-stop did not become {expected} within {DEADLINE} s")
        time.sleep(POLL_INTERVAL)  # a poll interval inside the deadline loop, not a wait


@pytest.fixture(scope="module")
def rover_srv(emulator, launch, tmp_path_factory):
    config = tmp_path_factory.mktemp("rover") / "link.toml"
    config.write_text(f'[estop]\ntopic = "{ESTOP_TOPIC}"\n')
    server = launch("--backend", "rover", "--rover-url", emulator["url"], "--rover-config", str(config))
    yield server
    server.stop()


def test_rover_needs_arming_then_drives_and_a_frozen_link_faults(rover_srv, emulator, teleop_factory):
    client = teleop_factory(rover_srv)
    state = client.take_control()
    assert state["backend"]["link"] == "CONNECTED" and state["truth_pose"] is None
    with client.hold(vx=0.2):
        waiting = client.wait_state(lambda s: "not armed" in s["message"])
        assert waiting["twist"]["vx"] == 0.0 and waiting["phase"] == "idle"
        client.send({"type": "arm"})
        driving = client.wait_state(lambda s: s["phase"] == "drive" and s["backend"]["armed"])
        assert driving["command"]["vx"] == 0.2
        moved = client.wait_state(lambda s: s["odometry_pose"]["x"] > driving["odometry_pose"]["x"] + 0.05)
        assert moved["rover_odometry_pose"] is not None

        assert control(emulator, {"cmd": "freeze"}) == {"ok": True}
        faulted = client.wait_state(lambda s: s["phase"] == "fault")
        assert faulted["message"] and all(w["speed_goal"] == 0.0 for w in faulted["wheels"])
        assert control(emulator, {"cmd": "unfreeze"}) == {"ok": True}
        # The link comes back disarmed, and the held key does not restart the rover.
        back = client.wait_state(lambda s: s["phase"] != "fault" and s["backend"]["link"] == "CONNECTED")
        assert back["twist"] == {"vx": 0.0, "vy": 0.0, "wz": 0.0}


def test_estop_latches_the_links_own_estop_and_a_refused_arm_says_why(rover_srv, emulator, teleop_factory):
    rover_srv.wait_state(lambda s: s["lease_holder"] is None and s["backend"]["link"] == "CONNECTED")
    with rover_srv.client() as http:
        assert http.post("api/arm").status_code == 202
        rover_srv.wait_state(lambda s: s["backend"]["armed"])

        latched = http.post("api/estop")
        assert latched.status_code == 200 and latched.json()["estop"] is True
        # The link latched its own e-stop (and disarmed), and the rover got it on the topic.
        state = rover_srv.wait_state(lambda s: s["phase"] == "estop" and not s["backend"]["armed"])
        assert state["backend"]["details"]["estop_latched"] is True
        wait_rover_estopped(emulator, True)

        refused = http.post("api/arm")
        assert refused.status_code == 409
        assert "e-stop is latched" in refused.json()["detail"]

    client = teleop_factory(rover_srv)
    client.take_control()
    client.send({"type": "arm"})
    assert "e-stop is latched" in client.wait_error()

    client.release_estop()
    released = client.wait_state(lambda s: not s["estop"] and s["phase"] != "estop")
    assert not released["backend"]["armed"]  # releasing never arms
    wait_rover_estopped(emulator, False)
    client.send({"type": "arm"})
    client.wait_state(lambda s: s["backend"]["armed"])
    with client.hold(vx=0.2):
        client.wait_state(lambda s: s["phase"] == "drive" and s["twist"]["vx"] > 0.0)


#: Each command path: the emulator's options and the link configuration that selects it.
PATHS = {
    "twist": ((), ""),
    "servos": (("--no-onboard-kinematics",), '[command]\npath = "servos"\n'),
}


@pytest.fixture(scope="module", params=sorted(PATHS))
def path_rig(request, run_emulator, launch, tmp_path_factory):
    emulator_args, link_config = PATHS[request.param]
    with run_emulator("--control-port", "0", *emulator_args) as info:
        config = tmp_path_factory.mktemp(f"rover_{request.param}") / "link.toml"
        config.write_text(link_config)
        server = launch("--backend", "rover", "--rover-url", info["url"], "--rover-config", str(config))
        try:
            yield request.param, info, server
        finally:
            server.stop()


def test_symmetric_arc_leaves_resteer_and_turns_the_rover_left(path_rig, teleop_factory):
    """Issue 9: vx 0.2 m/s, wz 0.2 rad/s in symmetric Ackermann stayed in phase resteer over the
    twist path. On both paths the rover must now turn about its ICR (0, 1 m)."""
    path, emulator, server = path_rig
    client = teleop_factory(server)
    client.take_control()
    client.send({"type": "mode", "mode": "symmetric_ackermann"})
    client.send({"type": "arm"})
    armed = client.wait_state(lambda s: s["backend"]["armed"])
    assert armed["backend"]["details"]["command_path"] == path
    with client.hold(vx=0.2, wz=0.2):
        client.wait_state(lambda s: s["phase"] == "drive" and s["twist"]["wz"] > 0.1)
        end = time.monotonic() + DEADLINE
        while (rover := control(emulator, {"cmd": "state"})["rover"])["pose"][2] < 0.5:
            if time.monotonic() > end:
                raise AssertionError(f"the rover did not turn 0.5 rad on the {path} path: {rover}")
            time.sleep(POLL_INTERVAL)  # a poll interval inside the deadline loop, not a wait
    x, y, yaw = rover["pose"]
    assert y > 0.0 and abs(math.hypot(x, y - 1.0) - 1.0) < 0.05  # on the circle about (0, 1 m)
