"""The REST API and the viser relay against a real server process: shapes, and every bad input
answered with a 4xx (or an error frame) that names the problem, with no motion."""

from __future__ import annotations

import json
import math

import httpx
import pytest
import viser
import websockets.sync.client
from websockets.exceptions import ConnectionClosed, InvalidStatus

from app.api.models import (
    DiagnosticsOut,
    InfoOut,
    ModeOut,
    RegionsOut,
    RoverStateOut,
    SolveOut,
    TracesOut,
)
from kinematics import DRIVE_MODES
from tests.app.conftest import LOOP_SETTLE

SUBPROTOCOL = f"viser-v{viser.__version__}"


def no_motion(state: dict) -> bool:
    return state["command"] == {"vx": 0.0, "vy": 0.0, "wz": 0.0} and all(w["speed_goal"] == 0.0 for w in state["wheels"])


def test_health_info_state_and_diagnostics(srv):
    with srv.client() as http:
        health = http.get("api/health").json()
        assert health["status"] == "ok" and health["backend"] == "sim" and health["control_loop_running"]
        info = InfoOut.model_validate(http.get("api/info").json())
        assert [m.name for m in info.modes] == list(DRIVE_MODES)
        assert info.token_required is False and info.viser_path == "/viser/"
        state = RoverStateOut.model_validate(http.get("api/state").json())
        assert state.backend.name == "sim" and state.truth_pose is not None
        assert [w.name for w in state.wheels] == ["fl", "fr", "rl", "rr"]
        diagnostics = DiagnosticsOut.model_validate(http.get("api/diagnostics", params={"window_s": 1}).json())
        assert diagnostics.ticks > 0 and diagnostics.window_ticks <= 100


def test_mode_get_and_put(srv):
    with srv.client() as http:
        current = ModeOut.model_validate(http.get("api/mode").json())
        assert current.mode == "symmetric_ackermann" and len(current.modes) == len(DRIVE_MODES)
        changed = http.put("api/mode", json={"mode": "parallel", "policy": "twist"})
        assert changed.status_code == 200
        assert (changed.json()["mode"], changed.json()["policy"]) == ("parallel", "twist")
    state = srv.wait_state(lambda s: s["mode"] == "parallel")
    assert state["policy"] == "twist"


def test_regions_of_a_mode(srv):
    with srv.client() as http:
        outer = RegionsOut.model_validate(http.get("api/regions", params={"mode": "outer_ackermann"}).json())
        assert {p.kind for p in outer.polygons} == {"outer"} and len(outer.headings) == 1
        lo, hi = outer.headings[0]
        assert math.isclose(hi, math.radians(33.66), abs_tol=1e-3) and math.isclose(lo, -hi)
        current = RegionsOut.model_validate(http.get("api/regions").json())
        assert current.mode == "symmetric_ackermann" and current.segments and not current.polygons
        in_place = RegionsOut.model_validate(http.get("api/regions", params={"mode": "in_place"}).json())
        assert in_place.points == [[0.0, 0.0]]


def test_solve_is_kinematics_only(srv):
    with srv.client() as http:
        response = http.post("api/solve", json={"mode": "in_place", "wz": 0.5})
        assert response.status_code == 200
        solution = SolveOut.model_validate(response.json())
    assert [round(s, 3) for s in solution.steer] == [-1.019, 1.019, 1.019, -1.019]
    assert solution.icr == {"x": 0.0, "y": 0.0} or (solution.icr.x, solution.icr.y) == (0.0, 0.0)
    assert solution.region == "inner"
    assert no_motion(srv.later_state())


def test_traces_grow_while_driving_and_clear(srv, teleop_factory):
    client = teleop_factory(srv)
    client.take_control()
    with client.hold(vx=0.3):
        client.wait_state(lambda s: s["distance_travelled"] > 0.1)
    with srv.client() as http:
        traces = TracesOut.model_validate(http.get("api/traces").json())
        assert len(traces.truth.t) >= 2 and len(traces.odometry.t) >= 2
        assert traces.truth.t == sorted(traces.truth.t)
        assert traces.truth.x[-1] > traces.truth.x[0]
        later = TracesOut.model_validate(http.get("api/traces", params={"since": traces.truth.t[-2]}).json())
        assert later.truth.t[0] == traces.truth.t[-1]
        client.close()
        srv.wait_state(lambda s: s["lease_holder"] is None)
        assert http.post("api/traces/clear").status_code == 204
    cleared = srv.wait_state(lambda s: s["trace_epoch"] == traces.epoch + 1)
    with srv.client() as http:
        assert http.get("api/traces").json()["epoch"] == cleared["trace_epoch"]


def test_reset_puts_the_rover_and_the_odometry_at_a_pose(srv):
    with srv.client() as http:
        response = http.post("api/reset", json={"x": 1.0, "y": -0.5, "yaw": 0.5})
        assert response.status_code == 202
    state = srv.wait_state(lambda s: s["truth_pose"] is not None and abs(s["truth_pose"]["x"] - 1.0) < 0.01)
    assert abs(state["truth_pose"]["y"] + 0.5) < 0.01 and abs(state["truth_pose"]["yaw"] - 0.5) < 0.01
    settled = srv.wait_state(lambda s: abs(s["odometry_pose"]["x"] - 1.0) < 0.01)
    assert abs(settled["odometry_pose"]["yaw"] - 0.5) < 0.01 and settled["distance_travelled"] < 0.01


def test_docs_and_openapi(srv):
    with srv.client() as http:
        assert http.get("docs").status_code == 200
        schema = http.get("openapi.json").json()
    paths = schema["paths"]
    for path in ("/api/health", "/api/state", "/api/mode", "/api/command", "/api/estop", "/api/estop/release",
                 "/api/reset", "/api/regions", "/api/solve", "/api/traces"):
        assert path in paths, path
    vx = schema["components"]["schemas"]["DriveCommandIn"]["properties"]["vx"]
    assert "m/s" in vx["description"] and vx["maximum"] == 1.0


# -- bad input: a 4xx naming the problem, and no motion -------------------------------------------

BAD_REQUESTS = [
    ("put", "api/mode", {"json": {"mode": "warp_drive"}}, 422, "warp_drive"),
    ("put", "api/mode", {"json": {}}, 422, "mode"),
    ("put", "api/mode", {"json": {"mode": "in_place", "policy": "nearest"}}, 422, "policy"),
    ("get", "api/regions", {"params": {"mode": "warp_drive"}}, 422, "warp_drive"),
    ("get", "api/regions", {"params": {"extent": "-1"}}, 422, "extent"),
    ("post", "api/command", {"json": {"vx": 5.0}}, 422, "vx"),
    ("post", "api/command", {"json": {"vx": 0.8, "vy": 0.8}}, 422, "out of range"),
    ("post", "api/command", {"json": {"vx": "fast"}}, 422, "vx"),
    ("post", "api/command", {"json": {"vx": True}}, 422, "vx"),
    ("post", "api/command", {"content": b'{"vx": NaN}', "headers": {"content-type": "application/json"}}, 422, "vx"),
    ("post", "api/command", {"content": b'{"wz": Infinity}', "headers": {"content-type": "application/json"}}, 422,
     "wz"),
    ("post", "api/command", {"json": {"vx": 0.1, "duration": 11}}, 422, "duration"),
    ("post", "api/command", {"json": {"vx": 0.1, "duration": 0}}, 422, "duration"),
    ("post", "api/command", {"json": {"vx": 0.1, "warp": 9}}, 422, "warp"),
    ("post", "api/command", {"json": [0.1, 0, 0]}, 422, "body"),
    ("post", "api/command", {"content": b'{"vx": 0.1', "headers": {"content-type": "application/json"}}, 422,
     "json"),
    ("post", "api/command", {"content": b"x" * 70000, "headers": {"content-type": "application/json"}}, 413,
     "too large"),
    ("post", "api/command", {"json": {"vx": 0.1}, "headers": {"X-Client-Id": "bad id!"}}, 400, "X-Client-Id"),
    ("post", "api/reset", {"json": {"x": 1.0}}, 422, "y"),
    ("post", "api/reset", {"json": {"x": 1e9, "y": 0.0, "yaw": 0.0}}, 422, "x"),
    ("put", "api/limits", {"json": {"max_linear": 0.0, "max_angular": 1.0}}, 422, "max_linear"),
    ("put", "api/limits", {"json": {"max_linear": 0.2}}, 422, "max_angular"),
    ("post", "api/solve", {"json": {"mode": "lateral", "vy": 0.1, "current_steer": [0, 0, 0]}}, 422,
     "current_steer"),
    ("post", "api/solve", {"json": {"mode": "nope", "vx": 0.1}}, 422, "nope"),
    ("get", "api/traces", {"params": {"since": "yesterday"}}, 422, "since"),
    ("get", "api/diagnostics", {"params": {"window_s": "0"}}, 422, "window_s"),
]


@pytest.mark.parametrize(("method", "path", "kwargs", "status", "named"), BAD_REQUESTS)
def test_bad_request_is_refused_with_a_reason(srv, method, path, kwargs, status, named):
    with srv.client() as http:
        response = getattr(http, method)(path, **kwargs)
    assert response.status_code == status
    body = response.text
    assert named.lower() in body.lower(), body
    assert no_motion(srv.later_state())


BAD_FRAMES = [
    ({"type": "drive", "vx": 5.0, "vy": 0.0, "wz": 0.0}, "vx"),
    ({"type": "drive", "vx": "0.1", "vy": 0.0, "wz": 0.0}, "vx"),
    ({"type": "drive", "vx": 0.1, "vy": 0.0}, "wz: field required"),
    ({"type": "drive", "vx": 0.1, "vy": 0.0, "wz": 0.0, "boost": 1}, "boost"),
    ('{"type": "drive", "vx": NaN, "vy": 0.0, "wz": 0.0}', "finite"),
    ('{"type": "drive", "vx": 1e999, "vy": 0.0, "wz": 0.0}', "finite"),
    ({"type": "drive", "vx": 0.8, "vy": 0.8, "wz": 0.0}, "out of range"),
    ({"type": "mode", "mode": "warp_drive"}, "warp_drive"),
    ({"type": "mode"}, "mode: field required"),
    ({"type": "teleport"}, "unknown message type 'teleport'"),
    ({"vx": 0.1}, "missing 'type'"),
    ("[1, 2, 3]", "json object"),
    ("{not json", "malformed json"),
    ('"drive"', "json object"),
    (b"\x01\x02", "binary frames"),
    ("x" * 5000, "frame too large"),
]


@pytest.mark.parametrize(("frame", "named"), BAD_FRAMES, ids=[str(i) for i in range(len(BAD_FRAMES))])
def test_bad_frame_gets_an_error_frame_and_no_motion(srv, teleop_factory, frame, named):
    client = teleop_factory(srv)
    client.take_control()
    client.send(frame)
    message = client.wait_error()
    assert named.lower() in message.lower(), message
    # The socket stays usable and nothing moves, once the loop has ticked on the frame.
    client.send({"type": "take_control"})
    now = client.wait_state(lambda s: True)["time"]
    assert no_motion(client.wait_state(lambda s: s["time"] >= now + LOOP_SETTLE))
    assert client.errors == []


def test_drive_without_take_control_is_refused(srv, teleop_factory):
    client = teleop_factory(srv)
    client.send({"type": "drive", "vx": 0.2, "vy": 0.0, "wz": 0.0})
    assert "take_control" in client.wait_error()
    now = client.wait_state(lambda s: True)["time"]
    assert no_motion(client.wait_state(lambda s: s["time"] >= now + LOOP_SETTLE))


# -- the teleop page and the viser relay --------------------------------------------------------


def test_viser_page_redirect_and_no_cache(srv):
    with srv.client() as http:
        redirect = http.get("viser")
        assert redirect.status_code == 307 and redirect.headers["location"] == "/viser/"
        page = http.get("viser/")
    assert page.status_code == 200
    assert page.headers["content-type"].startswith("text/html")
    assert page.headers["cache-control"] == "no-cache"
    assert "<title>Viser</title>" in page.text


def test_viser_socket_is_relayed_with_its_subprotocol(srv):
    with websockets.sync.client.connect(srv.ws_url + "viser", subprotocols=[SUBPROTOCOL], open_timeout=10) as ws:
        assert ws.subprotocol == SUBPROTOCOL
        first = ws.recv(timeout=10)
        assert isinstance(first, bytes) and len(first) > 16  # viser's framed, compressed messages
    with httpx.Client(base_url=srv.url) as http:
        assert http.get("api/diagnostics").status_code == 200


def test_viser_version_mismatch_is_passed_back(srv):
    with websockets.sync.client.connect(srv.ws_url + "viser/", subprotocols=["viser-v0.0.1"], open_timeout=10) as ws:
        with pytest.raises(ConnectionClosed) as closed:
            while True:
                ws.recv(timeout=10)
    assert closed.value.rcvd.code == 1002
    assert "mismatch" in closed.value.rcvd.reason.lower()


def test_unknown_websocket_path_is_closed(srv):
    with pytest.raises((InvalidStatus, ConnectionClosed)):
        with websockets.sync.client.connect(srv.ws_url + "nowhere", open_timeout=10) as ws:
            ws.recv(timeout=10)


def test_state_json_has_no_nan(srv):
    with srv.client() as http:
        text = http.get("api/state").text
    json.loads(text, parse_constant=lambda name: pytest.fail(f"{name} in the state JSON"))


def test_teleop_page_is_served_at_the_root_after_the_api(srv):
    with srv.client() as http:
        page = http.get("")
        assert page.status_code == 200 and page.headers["content-type"].startswith("text/html")
        assert "<html" in page.text.lower()
        assert http.get("api/nothing-here").status_code == 404


def test_arm_on_a_backend_that_needs_none_is_accepted_and_the_refusal_is_documented(srv, teleop_factory):
    with srv.client() as http:
        response = http.post("api/arm")
        assert response.status_code == 202 and response.json() == {"accepted": True}
        refusals = http.get("openapi.json").json()["paths"]["/api/arm"]["post"]["responses"]
    assert "refuses to arm" in refusals["409"]["description"]
    client = teleop_factory(srv)
    client.take_control()
    client.send({"type": "arm"})
    client.send({"type": "teleport"})  # frames are answered in order: an arm refusal would come first
    assert "teleport" in client.wait_error()
