"""POST /api/regions (what-if geometry) against a real server: the shape GET /api/regions
answers, each mode's minimum turning radius, no motion, and every bad geometry refused with a
422 that names the problem."""

from __future__ import annotations

import math

import pytest

from app.api.models import RegionsOut
from app.api.whatif_models import WhatIfRegionsOut

LX, LY = 0.360, 0.2215
ARCHIMEDE_DEG = [[-92.0, 33.66], [-33.66, 92.0], [-33.66, 92.0], [-92.0, 33.66]]


def body(**changes) -> dict:
    request = {"mode": "symmetric_ackermann", "steer_limits_deg": ARCHIMEDE_DEG, "lx": LX, "ly": LY}
    request.update(changes)
    return request


def no_motion(state: dict) -> bool:
    return state["command"] == {"vx": 0.0, "vy": 0.0, "wz": 0.0} and all(w["speed_goal"] == 0.0 for w in state["wheels"])


def test_the_archimede_itself_gives_what_get_regions_gives(srv):
    exact = [[round(math.degrees(v), 9) for v in pair] for pair in
             [[-1.6057029, 0.5875145], [-0.5875145, 1.6057029], [-0.5875145, 1.6057029], [-1.6057029, 0.5875145]]]
    with srv.client() as http:
        for mode in ("outer_ackermann", "car_like", "in_place"):
            answer = http.post("api/regions", json=body(mode=mode, steer_limits_deg=exact))
            assert answer.status_code == 200, answer.text
            what_if = WhatIfRegionsOut.model_validate(answer.json())
            real = RegionsOut.model_validate(http.get("api/regions", params={"mode": mode}).json())
            mine = what_if.model_dump(exclude={"min_turn_radius_m"})
            assert mine.keys() == real.model_dump().keys()
            assert mine["mode"] == real.mode and len(mine["polygons"]) == len(real.polygons)
            assert len(mine["segments"]) == len(real.segments) and mine["points"] == real.points
            for got, want in zip(what_if.segments, real.segments, strict=False):
                assert sum(got, []) == pytest.approx(sum(want, []), abs=1e-6)
        radii = what_if.min_turn_radius_m
        assert radii["symmetric_ackermann"] == pytest.approx(0.7621, abs=1e-4)
        assert radii["car_like"] == pytest.approx(math.hypot(LX, 1.3026), abs=1e-4)
        assert radii["in_place"] == 0.0 and radii["lateral"] is None and radii["parallel"] is None


def test_every_range_at_45_deg_moves_the_symmetric_edge_to_ly_plus_lx(srv):
    lx, ly = 0.5, 0.3
    with srv.client() as http:
        before = http.get("api/state").json()
        answer = http.post("api/regions", json=body(steer_limits_deg=[[-45.0, 45.0]] * 4, lx=lx, ly=ly))
        assert answer.status_code == 200, answer.text
        regions = WhatIfRegionsOut.model_validate(answer.json())
        nearest = sorted(min(abs(p[1]) for p in segment) for segment in regions.segments)
        assert nearest == pytest.approx([ly + lx, ly + lx], abs=1e-9)
        assert regions.min_turn_radius_m["symmetric_ackermann"] == pytest.approx(ly + lx, abs=1e-9)
        assert regions.min_turn_radius_m["in_place"] is None  # atan(lx / ly) = 59 deg > 45 deg
        after = srv.later_state()
        # Nothing changed on the rover: its mode, its motion, its own regions.
        assert after["mode"] == before["mode"] and no_motion(after)
        real = http.get("api/regions", params={"mode": "symmetric_ackermann"}).json()
        assert min(abs(p[1]) for s in real["segments"] for p in s) == pytest.approx(0.7621, abs=1e-4)


def test_the_mode_defaults_to_the_current_one(srv):
    with srv.client() as http:
        current = http.get("api/state").json()["mode"]
        request = body()
        del request["mode"]
        assert http.post("api/regions", json=request).json()["mode"] == current


BAD = [
    ("low >= high", body(steer_limits_deg=[[0.0, 0.0], *ARCHIMEDE_DEG[1:]]), "FL steering range needs low < high"),
    ("span", body(steer_limits_deg=[ARCHIMEDE_DEG[0], [-100.0, 90.0], *ARCHIMEDE_DEG[2:]]), "FR steering range"),
    ("low above 0", body(steer_limits_deg=[*ARCHIMEDE_DEG[:2], [10.0, 92.0], ARCHIMEDE_DEG[3]]), "less than or equal to 0"),
    ("beyond 180", body(steer_limits_deg=[*ARCHIMEDE_DEG[:3], [-200.0, 33.0]]), "greater than or equal to -135"),
    ("three wheels", body(steer_limits_deg=ARCHIMEDE_DEG[:3]), "steer_limits_deg"),
    ("three ends", body(steer_limits_deg=[[-10.0, 0.0, 10.0], *ARCHIMEDE_DEG[1:]]), "at most 2 items"),
    ("text", body(steer_limits_deg=[["-10", 10.0], *ARCHIMEDE_DEG[1:]]), "valid number"),
    ("lx too long", body(lx=5.0), "lx"),
    ("ly too short", body(ly=0.0), "ly"),
    ("unknown mode", body(mode="warp_drive"), "warp_drive"),
    ("extra field", body(wheel_radius=0.1), "wheel_radius"),
]


@pytest.mark.parametrize("case, request_body, problem", BAD, ids=[case for case, _, _ in BAD])
def test_bad_geometry_is_a_422_naming_the_problem(srv, case, request_body, problem):
    with srv.client() as http:
        answer = http.post("api/regions", json=request_body)
        assert answer.status_code == 422, answer.text
        assert problem in answer.text
        assert no_motion(srv.later_state())


def test_non_finite_numbers_are_a_422(srv):
    with srv.client() as http:
        for text in ('"lx": NaN', '"lx": Infinity'):
            raw = ('{"steer_limits_deg": [[-92, 33.66], [-33.66, 92], [-33.66, 92], [-92, 33.66]], '
                   + text + ', "ly": 0.2215}')
            answer = http.post("api/regions", content=raw, headers={"content-type": "application/json"})
            assert answer.status_code == 422, answer.text
            assert "lx" in answer.text
