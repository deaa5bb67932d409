"""GET /api/preview against a real server: the preview of a request, with its re-steer pause, and
nothing moving because of it; bad input is a 422 that names the problem."""

from __future__ import annotations

import math

import pytest

from app.api.models import PreviewOut, RoverStateOut

#: The server's preview_horizon_s (not the 3 s default, so the test sees the setting used).
HORIZON = 2.5
#: The symmetric-Ackermann minimum turning radius [m] (ly + lx cot 33.66 deg).
R_MIN = 0.2215 + 0.36 / math.tan(math.radians(33.66))


@pytest.fixture(scope="module")
def server(launch):
    server = launch(env={"ARCHIMEDE_PREVIEW_HORIZON_S": str(HORIZON)})
    server.wait_state(lambda s: s["phase"] == "idle" and s["truth_pose"] is not None)
    yield server
    server.stop()


def wheels(state: dict) -> list[float]:
    """Each wheel's steer, steer goal, speed and speed goal, FL to RR, in one list."""
    return [w[key] for w in state["wheels"] for key in ("steer", "steer_goal", "speed", "speed_goal")]


def test_a_pure_yaw_in_symmetric_ackermann_previews_the_forward_arc_after_a_re_steer(server):
    with server.client() as http:
        answer = http.get("api/preview", params={"wz": 0.3, "mode": "symmetric_ackermann"})
    assert answer.status_code == 200, answer.text
    preview = PreviewOut.model_validate(answer.json())
    assert preview.mode == "symmetric_ackermann"
    assert preview.reason == "steering_jump" and 0.1 < preview.resteer_s < 0.5  # from straight wheels
    assert preview.poses[0] == [0.0, 0.0, 0.0, 0.0]
    assert preview.poses[-1][0] == pytest.approx(HORIZON), "default horizon: the setting"
    assert preview.twist.vx / preview.twist.wz == pytest.approx(R_MIN, abs=1e-3)
    t, x, y, yaw = preview.poses[-1]
    assert x > 0.1 and y > 0.0 and yaw > 0.0, "a forward left arc, not a spin"
    assert math.hypot(x, y - R_MIN) == pytest.approx(R_MIN, abs=1e-3)
    assert all(p[1:] == [0.0, 0.0, 0.0] for p in preview.poses if p[0] < preview.resteer_s)


def test_a_preview_moves_nothing(server):
    before = server.state()
    assert before["phase"] == "idle" and before["lease_holder"] is None
    with server.client() as http:
        for params in ({"wz": 0.3}, {"vx": 0.3, "vy": 0.1, "mode": "general_ackermann"}, {"wz": -1.0, "mode": "in_place"}):
            assert http.get("api/preview", params={**params, "horizon": 1.0}).status_code == 200
    # The rover stays as it was for a while after (loop time, polled): steering, goals, lease, mode.
    state = server.wait_state(lambda s: s["time"] > before["time"] + 1.0)
    assert wheels(state) == pytest.approx(wheels(before), abs=1e-3)
    assert all(w["speed_goal"] == 0.0 for w in state["wheels"])
    assert state["phase"] == "idle" and state["lease_holder"] is None and state["mode"] == before["mode"]
    assert math.hypot(state["truth_pose"]["x"] - before["truth_pose"]["x"], state["truth_pose"]["y"] - before["truth_pose"]["y"]) < 1e-3


def test_the_state_carries_the_predicted_pose_at_the_odometry_without_a_link_delay(server):
    state = RoverStateOut.model_validate(server.state())
    assert state.link_delay is None
    assert state.predicted_pose is not None
    assert (state.predicted_pose.x, state.predicted_pose.y) == pytest.approx(
        (state.odometry_pose.x, state.odometry_pose.y), abs=1e-6
    )


@pytest.mark.parametrize(
    "params, needle",
    [
        ({"vx": "nan"}, "vx"),
        ({"wz": "inf"}, "wz"),
        ({"vx": 1.5}, "vx"),
        ({"vx": 0.9, "vy": 0.9}, "(vx, vy)"),
        ({"horizon": 0}, "horizon"),
        ({"horizon": 31}, "horizon"),
        ({"mode": "warp"}, "mode"),
        ({"vx": "fast"}, "vx"),
    ],
)
def test_bad_input_is_a_422_naming_the_problem(server, params, needle):
    with server.client() as http:
        answer = http.get("api/preview", params=params)
    assert answer.status_code == 422
    assert needle in answer.text


def test_the_schema_documents_the_preview(server):
    with server.client() as http:
        schema = http.get("openapi.json").json()
    operation = schema["paths"]["/api/preview"]["get"]
    assert operation["responses"]["200"]["content"]["application/json"]["schema"] == {"$ref": "#/components/schemas/PreviewOut"}
    assert {p["name"] for p in operation["parameters"]} == {"vx", "vy", "wz", "mode", "horizon"}
    assert set(schema["components"]["schemas"]["PreviewOut"]["required"]) >= {"resteer_s", "poses"}
