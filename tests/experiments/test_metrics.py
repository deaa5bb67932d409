"""experiments.metrics on synthetic runs whose answers are known, and against the simulator's runs."""

from __future__ import annotations

import math

import numpy as np
import pytest
import shapely
from hypothesis import given, settings
from hypothesis import strategies as st

from experiments import metrics
from kinematics import RoverGeometry


def test_path_length_of_a_unit_square():
    square = np.array([[0, 0], [1, 0], [1, 1], [0, 1], [0, 0]], dtype=float)
    assert metrics.path_length(square) == pytest.approx(4.0)
    assert metrics.path_length(square[:1]) == 0.0
    assert metrics.path_length(np.array([[0, 0, 0], [0, 3, 4]])) == pytest.approx(5.0)


def test_endpoint_error_straight_line_5_percent():
    s = np.linspace(0.0, 2.0, 201)
    truth = np.column_stack([s, np.zeros_like(s)])
    estimate = truth.copy()
    estimate[:, 0] *= 1.05  # odometry that over-counts distance by 5 %
    result = metrics.endpoint_error(estimate, truth)
    assert result["error_m"] == pytest.approx(0.1)
    assert result["path_length_m"] == pytest.approx(2.0)
    assert result["error_pct"] == pytest.approx(5.0)


def test_endpoint_error_of_a_closed_square_uses_the_path_length():
    # A square driven back to the start: the end points coincide with the truth's start, but the
    # error is relative to the 4 m driven, not to the (zero) displacement.
    side = np.linspace(0.0, 1.0, 11)
    truth = np.vstack([np.column_stack([side, 0 * side]), np.column_stack([1 + 0 * side, side]),
                       np.column_stack([1 - side, 1 + 0 * side]), np.column_stack([0 * side, 1 - side])])
    estimate = truth + np.array([0.0, 0.02]) * np.linspace(0, 1, len(truth))[:, None]
    result = metrics.endpoint_error(estimate, truth)
    assert result["error_m"] == pytest.approx(0.02) and result["error_pct"] == pytest.approx(0.5)


def test_distance_to_polyline_by_hand():
    corner = np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 2.0]])
    points = np.array([[1.0, 0.3], [3.0, 1.0], [2.5, 2.5], [-1.0, 0.0], [2.0, 0.0]])
    np.testing.assert_allclose(metrics.distance_to_polyline(points, corner), [0.3, 1.0, math.sqrt(0.5), 1.0, 0.0])
    # A single-point "polyline" and repeated vertices are handled.
    np.testing.assert_allclose(metrics.distance_to_polyline(points[:1], corner[:1]), [math.hypot(1.0, 0.3)])
    np.testing.assert_allclose(metrics.distance_to_polyline(points[:1], corner[[0, 0, 1]]), [0.3])


# Millimetre grid coordinates: the oracle (GEOS) itself breaks down on segments of ~1e-300 m.
_MM = st.integers(-5000, 5000)


@settings(max_examples=40, deadline=None)
@given(
    st.lists(st.tuples(_MM, _MM), min_size=2, max_size=12),
    st.lists(st.tuples(_MM, _MM), min_size=1, max_size=30),
)
def test_distance_to_polyline_matches_shapely(vertices, points):
    line = np.array(vertices, dtype=float) * 1e-3
    pts = np.array(points, dtype=float) * 1.2e-3
    expected = shapely.distance(shapely.points(pts), shapely.LineString(line)) if len(np.unique(line, axis=0)) > 1 else (
        np.linalg.norm(pts - line[0], axis=1)
    )
    np.testing.assert_allclose(metrics.distance_to_polyline(pts, line), expected, atol=1e-9)


def test_path_deviation_of_an_offset_arc():
    angle = np.linspace(0.0, math.pi / 2, 2000)
    nominal = 1.5 * np.column_stack([np.sin(angle), 1 - np.cos(angle)])
    centre = np.array([0.0, 1.5])
    track_angle = np.linspace(0.0, math.pi / 2, 300)
    # A track 2 cm outside the nominal quarter circle of R = 1.5 m.
    track = centre + 1.52 * np.column_stack([np.sin(track_angle), -np.cos(track_angle)])
    result = metrics.path_deviation(track, nominal)
    assert result["rms"] == pytest.approx(0.02, abs=1e-5)
    assert result["max"] == pytest.approx(0.02, abs=1e-5)


def _slope_run(slip: float, slope_deg: float, speed: float = 0.2, drive=(1.0, 5.0), end=6.0, dt=0.01):
    """Odometry (planar, along the slope) runs at `speed`, the truth at speed * (1 - slip) up a
    plane of `slope_deg` (3D); the rover drives only between drive[0] and drive[1] [s]."""
    t = np.arange(0.0, end, dt)
    driving = (t >= drive[0]) & (t < drive[1])
    moved = np.cumsum(np.where(driving, speed * dt, 0.0))
    odometry = np.column_stack([moved, np.zeros_like(t)])
    along = moved * (1.0 - slip)
    sigma = math.radians(slope_deg)
    truth = np.column_stack([along * math.cos(sigma), np.zeros_like(t), along * math.sin(sigma)])
    return t, truth, odometry, driving


def test_slip_windows_on_a_known_slip():
    t, truth, odometry, driving = _slope_run(0.25, 10.0)
    windows = metrics.slip_windows(t, truth, odometry, driving, skip=1.0, window=0.25)
    # Driving 1..5 s, the first second left out: 3 s of 0.25 s windows.
    assert windows["slip"].size in (11, 12)
    np.testing.assert_allclose(windows["slip"], 0.25, atol=1e-9)
    assert np.all(t[windows["start"]] >= 2.0 - 1e-9) and np.all(windows["end"] > windows["start"])
    stats = metrics.slip_statistics(windows["slip"])
    assert stats["median_pct"] == pytest.approx(25.0) and stats["iqr_pct"] == pytest.approx(0.0, abs=1e-9)


def test_slip_with_the_rolled_wheel_distance_as_reference():
    t, truth, _odometry, driving = _slope_run(0.4, 15.0)
    radius = 0.085
    rate = np.where(driving, 0.2 / radius, 0.0)  # wheels turning for 0.2 m/s
    angle = np.repeat(np.cumsum(rate * 0.01)[:, None], 4, axis=1)
    rolled = metrics.rolled_distance(angle, radius)
    samples = metrics.slip_samples(t, truth, rolled, driving, skip=0.5)
    np.testing.assert_allclose(samples, 0.4, atol=1e-9)


def test_slip_ignores_standing_and_short_stretches():
    t = np.arange(0.0, 4.0, 0.01)
    truth = np.zeros((t.size, 3))
    odometry = np.zeros((t.size, 2))
    driving = np.zeros(t.size, dtype=bool)
    driving[50:60] = True  # 0.1 s: shorter than one window
    assert metrics.slip_samples(t, truth, odometry, driving).size == 0
    driving[:] = True  # driving but not moving: no reference distance, no sample
    assert metrics.slip_samples(t, truth, odometry, driving).size == 0


def test_slip_statistics_percentiles():
    stats = metrics.slip_statistics([0.1, 0.2, 0.3, 0.4, math.nan])
    assert stats["n"] == 4
    assert stats["median_pct"] == pytest.approx(25.0)
    assert stats["q1_pct"] == pytest.approx(17.5) and stats["q3_pct"] == pytest.approx(32.5)
    assert stats["iqr_pct"] == pytest.approx(15.0) and stats["mean_pct"] == pytest.approx(25.0)
    assert math.isnan(metrics.slip_statistics([])["median_pct"])


def test_slip_by_slope_groups_and_bins():
    slope = np.array([5, 5, 10, 10, 10, 20.0])
    slip = np.array([0.1, 0.2, 0.3, 0.3, 0.6, 0.9])
    rows = metrics.slip_by_slope(slope, slip)
    assert [r["slope_deg"] for r in rows] == [5.0, 10.0, 20.0]
    assert [r["n"] for r in rows] == [2, 3, 1]
    assert rows[1]["median_pct"] == pytest.approx(30.0)
    binned = metrics.slip_by_slope(slope + 0.7, slip, edges_deg=[2.5, 7.5, 12.5, 17.5, 22.5])
    assert [(r["slope_deg"], r["n"]) for r in binned] == [(5.0, 2), (10.0, 3), (20.0, 1)]
    with pytest.raises(ValueError, match="increasing"):
        metrics.slip_by_slope(slope, slip, edges_deg=[5.0, 5.0])


def test_tilt_of_a_body_on_a_slope():
    assert metrics.tilt_deg(0.0, math.radians(-12.0)) == pytest.approx(12.0)
    assert metrics.tilt_deg(math.radians(3.0), 0.0) == pytest.approx(3.0)


def test_residual_statistics_find_the_slipping_wheel():
    n = 100
    residual = np.full((n, 4), 0.001)
    residual[:, 2] = np.linspace(0.0, 0.1, n)  # RL disagrees more and more
    moving = np.ones(n, dtype=bool)
    moving[:10] = False
    stats = metrics.residual_statistics(residual, mask=moving)
    assert stats["fl"]["rms"] == pytest.approx(0.001) and stats["fl"]["n"] == 90
    assert stats["rl"]["max"] == pytest.approx(0.1)
    assert stats["rl"]["mean"] == pytest.approx(np.mean(residual[10:, 2]))
    assert max(stats, key=lambda w: stats[w]["rms"]) == "rl"


def test_tracking_statistics_bias_and_wrap():
    goal = np.zeros((50, 4))
    measured = np.zeros((50, 4))
    measured[:, 0] = 0.02  # FL lags its goal by a constant 0.02
    measured[:, 1] = 2 * math.pi - 0.01  # FR: a whole turn off is no error in angle
    stats = metrics.tracking_statistics(goal, measured, angular=True)
    assert stats["fl"]["mean"] == pytest.approx(0.02) and stats["fl"]["rms"] == pytest.approx(0.02)
    assert stats["fr"]["max_abs"] == pytest.approx(0.01)
    assert stats["rr"]["max_abs"] == 0.0


def test_track_gap_of_two_parallel_tracks():
    t_a = np.linspace(0.0, 10.0, 101)
    a = np.column_stack([0.1 * t_a, np.zeros_like(t_a)])
    t_b = np.linspace(-1.0, 8.0, 37)  # other times, shorter span
    b = np.column_stack([0.1 * t_b, np.full_like(t_b, 0.05)])
    gap = metrics.track_gap(t_a, a, t_b, b)
    assert gap["t"][0] == 0.0 and gap["t"][-1] == pytest.approx(8.0)
    assert gap["rms"] == pytest.approx(0.05) and gap["max"] == pytest.approx(0.05) and gap["end"] == pytest.approx(0.05)
    with pytest.raises(ValueError, match="do not overlap"):
        metrics.track_gap(t_a, a, t_b + 100.0, b)


def test_bad_input_is_named():
    with pytest.raises(ValueError, match="points"):
        metrics.path_length(np.zeros(3))
    with pytest.raises(ValueError, match="same shape"):
        metrics.endpoint_error(np.zeros((3, 2)), np.zeros((4, 2)))
    with pytest.raises(ValueError, match="same length"):
        metrics.slip_windows(np.arange(3.0), np.zeros((3, 3)), np.zeros((2, 2)), np.ones(3, bool))
    with pytest.raises(ValueError, match="window"):
        metrics.slip_windows(np.arange(3.0), np.zeros((3, 3)), np.zeros((3, 2)), np.ones(3, bool), window=0.0)
    with pytest.raises(ValueError, match="FL, FR, RL, RR"):
        metrics.residual_statistics(np.zeros((5, 3)))
    with pytest.raises(ValueError, match="wheel_radius"):
        metrics.rolled_distance(np.zeros((5, 4)), 0.0)


def test_the_scenario_runners_figures_match_a_hand_computation_from_its_raw_series():
    """The figures of an uphill run, recomputed here from the raw series without experiments.metrics:
    slip s = 1 - (true 3-D distance) / (r x mean |wheel rate| x dt) over the driving phase after
    the settling skip, the end-point error and the truth's path length."""
    from experiments.scenarios import SLIP_SKIP, run_scenario

    result = run_scenario("uphill", soil="A", slope_deg=15.0, wheel_speed=3.0, duration=2.0)
    s = result.series
    t = s["t"]
    driving = np.flatnonzero(s["phase"] == "drive")
    steady = driving[t[driving] >= t[driving[0]] + SLIP_SKIP]
    world = np.column_stack([s["world_x"], s["world_y"], s["world_z"]])[steady]
    true_distance = np.sum(np.linalg.norm(np.diff(world, axis=0), axis=1))
    rates = np.column_stack([s[f"rate_{w}"] for w in ("fl", "fr", "rl", "rr")])[steady]
    rolled = np.sum(np.abs(rates[1:]).mean(axis=1) * np.diff(t[steady])) * RoverGeometry.archimede().wheel_radius
    slip_pct = 100.0 * (1.0 - true_distance / rolled)
    assert 10.0 < slip_pct < 60.0  # loose soil at 15 deg slips, and not all the way
    # The runner's median over windows and the whole-run ratio agree on a steady climb.
    assert result.metrics["slip_median_pct"] == pytest.approx(slip_pct, abs=1.0)
    assert result.metrics["slip_samples"] > 0

    truth = np.column_stack([s["truth_x"], s["truth_y"]])
    odometry = np.column_stack([s["odo_x"], s["odo_y"]])
    error = math.hypot(*(odometry[-1] - truth[-1]))
    length = float(np.sum(np.hypot(*np.diff(truth, axis=0).T)))
    assert result.metrics["end_error_m"] == pytest.approx(error, rel=1e-9)
    assert result.metrics["path_length"] == pytest.approx(length, rel=1e-6)
    assert result.metrics["end_error_pct"] == pytest.approx(100.0 * error / length, rel=1e-6)
