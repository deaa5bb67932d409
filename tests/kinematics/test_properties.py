"""Property tests over random twists, modes and batch shapes."""

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from kinematics import DRIVE_MODES, RoverGeometry, admissible, forward, solve
from kinematics.kernel import ZERO_YAW_RATE
from tests.kinematics.numpy_ik import desaturate, steer_for_velocity, wheel_velocities

G = RoverGeometry.archimede()
MODES = st.sampled_from(sorted(DRIVE_MODES))
POLICY = st.sampled_from(["paper", "twist"])
component = st.floats(-3.0, 3.0, allow_nan=False, allow_infinity=False)
twist_1 = st.tuples(component, component, component).map(np.array)
twists = hnp.arrays(np.float64, st.tuples(st.integers(1, 40), st.just(3)), elements=component)
steers = hnp.arrays(np.float64, (4,), elements=st.floats(-0.5, 0.5))


def mode_limits():
    return G.steer_limits[:, 0], G.steer_limits[:, 1]


@settings(max_examples=300, deadline=None)
@given(mode=MODES, policy=POLICY, batch=twists)
def test_steer_inside_limits_and_speeds_under_cap(mode, policy, batch):
    sol = solve(mode, batch, policy=policy)
    low, high = mode_limits()
    assert np.all(sol.steer >= low) and np.all(sol.steer <= high)
    assert np.all(np.abs(sol.wheel_speed) <= G.max_wheel_speed * (1 + 1e-12))
    assert sol.twist.shape == batch.shape and sol.steer.shape == (batch.shape[0], 4)
    assert np.all((sol.scale > 0) & (sol.scale <= 1))


#: Slack of the independent admissibility oracle below: steering [rad], ICR lines [m], speeds.
ORACLE_STEER = 1e-6
ORACLE_LINE = 1e-6
ORACLE_ZERO = 1e-9


def wheels_can_steer(twist) -> bool:
    """The definition of S+ (ROVER_MODEL.md section 4), written apart from kinematics: every
    wheel's contact velocity v_i = (vx - wz y_i, vy + wz x_i) points, modulo pi, inside its range."""
    vx, vy, wz = twist
    for (x, y), (low, high) in zip(G.wheel_positions, G.steer_limits, strict=False):
        u, v = vx - wz * y, vy + wz * x
        if math.hypot(u, v) < ORACLE_ZERO:
            continue  # the ICR on the wheel: any angle realises it
        angle = math.atan2(v, u)
        if not any(low - ORACLE_STEER <= a <= high + ORACLE_STEER for a in (angle, angle - math.pi, angle + math.pi)):
            return False
    return True


def keeps_the_mode_constraint(mode: str, twist) -> bool:
    """The mode's own constraint on the ICR (ROVER_MODEL.md section 5), on the twist."""
    vx, vy, wz = twist
    lx, ly = np.abs(G.wheel_positions[0])
    if max(abs(vx), abs(vy), abs(wz)) < ORACLE_ZERO:
        return True
    turning = abs(wz) > ORACLE_ZERO
    icr = (-vy / wz, vx / wz) if turning else None
    if mode == "car_like":
        return abs(icr[0] + lx) < ORACLE_LINE if turning else abs(vy) < ORACLE_ZERO
    if mode == "symmetric_ackermann":
        return abs(vy) < ORACLE_LINE * max(1.0, abs(wz))
    if mode == "in_place":
        return abs(vx) < ORACLE_ZERO and abs(vy) < ORACLE_ZERO
    if mode == "lateral":
        return abs(vx) < ORACLE_ZERO and not turning
    if mode == "parallel":
        return not turning
    # The outer wedges: |Y| >= ly + (lx + |X|) cot(33.66 deg), 33.66 deg the narrow side of the ranges.
    in_outer_wedge = turning and abs(icr[1]) >= ly + (lx + abs(icr[0])) / math.tan(G.steer_limits[0, 1]) - ORACLE_LINE
    if mode == "outer_ackermann":
        return not turning or in_outer_wedge
    if mode == "inner_ackermann":
        return turning and not in_outer_wedge
    return True  # general_ackermann: all of S+


@settings(max_examples=300, deadline=None)
@given(mode=MODES, policy=POLICY, batch=twists)
def test_achieved_twist_can_be_steered_and_keeps_its_mode_constraint(mode, policy, batch):
    sol = solve(mode, batch, policy=policy)
    for twist in sol.twist:
        assert wheels_can_steer(twist), f"{mode}: {twist} needs a steering angle outside a wheel's range"
        assert keeps_the_mode_constraint(mode, twist), f"{mode}: {twist} leaves the mode's ICR set"


@settings(max_examples=300, deadline=None)
@given(mode=MODES, policy=POLICY, batch=twists)
def test_projecting_an_achieved_twist_again_leaves_it_unchanged(mode, policy, batch):
    sol = solve(mode, batch, policy=policy)
    again = solve(mode, sol.twist, policy=policy)
    assert np.all(again.admissible)
    np.testing.assert_allclose(again.twist, sol.twist, atol=1e-9)


@settings(max_examples=300, deadline=None)
@given(mode=MODES, policy=POLICY, batch=twists, steer=steers)
def test_the_kernel_s_ik_is_the_numpy_oracle_s_on_the_achieved_twist(mode, policy, batch, steer):
    """The kernel's steering and wheel speeds against tests/kinematics/numpy_ik.py's, from the
    twist the kernel achieved (its projection is tested above; this checks the IK behind it)."""
    sol = solve(mode, batch, current_steer=steer, policy=policy)
    oracle_steer, oracle_speed = steer_for_velocity(wheel_velocities(sol.twist, G), G, np.broadcast_to(steer, sol.steer.shape))
    speed, _, scale = desaturate(oracle_speed, sol.twist, G.max_wheel_speed)
    moving = np.abs(oracle_speed) > 0.0
    np.testing.assert_allclose(np.where(moving, sol.steer, 0.0), np.where(moving, oracle_steer, 0.0), atol=1e-9)
    np.testing.assert_allclose(sol.wheel_speed, speed, atol=1e-9)
    np.testing.assert_allclose(scale, 1.0, rtol=1e-12)  # the achieved twist is within the cap already


@settings(max_examples=300, deadline=None)
@given(mode=MODES, policy=POLICY, batch=twists)
def test_forward_of_a_solution_returns_its_twist_with_zero_residual(mode, policy, batch):
    sol = solve(mode, batch, policy=policy)
    twist, residual = forward(sol.steer, sol.wheel_speed)
    np.testing.assert_allclose(twist, sol.twist, atol=1e-9)
    assert np.all(residual < 1e-9)


@pytest.mark.parametrize("batched", [False, True])
def test_a_projection_that_lands_on_the_zero_threshold_is_a_zero_command(batched):
    """Found by hypothesis: (1e-9, 1e-9, 1e-9) in lateral mode projects to a sideways speed of
    exactly the zero threshold; the wheels then held their angles but rolled, realising no rigid
    motion. A command left under the thresholds is a zero command: nothing rolls."""
    steer_now = np.array([0.1, -0.1, 0.2, -0.2])
    command = np.array([1e-9, 1e-9, 1e-9])
    sol = solve("lateral", np.stack([command, command]) if batched else command, current_steer=steer_now)
    assert np.all(sol.twist[0] == 0.0) and np.all(sol.wheel_speed[0] == 0.0)
    np.testing.assert_array_equal(sol.steer[0], steer_now)
    twist, residual = forward(sol.steer, sol.wheel_speed)
    assert np.all(residual < 1e-9)


@settings(max_examples=150, deadline=None)
@given(mode=MODES, policy=POLICY, twist=twist_1, steer=steers)
def test_single_call_matches_the_batched_path(mode, policy, twist, steer):
    one = solve(mode, twist, current_steer=steer, policy=policy)
    batch = solve(mode, np.stack([twist, twist * 0.5]), current_steer=steer, policy=policy)
    for field in ("twist", "icr", "icr_commanded", "steer", "wheel_speed", "scale", "admissible", "region"):
        np.testing.assert_allclose(getattr(one, field)[0], getattr(batch, field)[0], atol=1e-12, equal_nan=True)


# -- an oracle written here, independent of kinematics.sets -----------------------------------
# The rover from ROVER_MODEL.md, by hand: wheel centres (FL, FR, RL, RR) and steering ranges.
LX, LY = 0.360, 0.2215
ORACLE_WHEELS = np.array([[LX, LY], [LX, -LY], [-LX, LY], [-LX, -LY]])
_SMALL, _LARGE = 0.5875145, 1.6057029  # 33.66 deg, 92.00 deg, the (code) values
ORACLE_LIMITS = np.array([[-_LARGE, _SMALL], [-_SMALL, _LARGE], [-_SMALL, _LARGE], [-_LARGE, _SMALL]])
#: Minimum turning radii of the line modes (ROVER_MODEL.md section 5) [m].
LINE_MODES = {"car_like": (-LX, LY + 2 * LX / math.tan(_SMALL)), "symmetric_ackermann": (0.0, LY + LX / math.tan(_SMALL))}
#: Translation heading bands (mod pi) [rad]: crab |beta| <= 33.66 deg, sideways 88..92 deg.
CRAB = (-_SMALL, _SMALL)
SIDEWAYS = (math.pi - _LARGE, _LARGE)
ORACLE_HEADINGS = {
    "car_like": [(0.0, 0.0)],
    "symmetric_ackermann": [(0.0, 0.0)],
    "lateral": [(math.pi / 2, math.pi / 2)],
    "parallel": [CRAB, SIDEWAYS],
    "outer_ackermann": [CRAB],
    "general_ackermann": [CRAB, SIDEWAYS],
}
#: Slack of the oracle on a steering angle at the set's boundary [rad] and on a line [m].
ORACLE_ANGLE_SLACK = 1e-6
ORACLE_LINE_SLACK = 1e-9


def oracle_s_plus(points, margin=-ORACLE_ANGLE_SLACK):
    """(N,) bool: every wheel has an angle inside its range rolling perpendicular to P - p_i.

    The rolling direction for wz > 0 is (Y - y_i, x_i - X); a steering angle is that direction's
    angle or its opposite (k pi). margin > 0 asks for the interior, < 0 closes the set."""
    p = np.atleast_2d(np.asarray(points, dtype=float))
    ok = np.ones(len(p), dtype=bool)
    for (wx, wy), (low, high) in zip(ORACLE_WHEELS, ORACLE_LIMITS, strict=False):
        dx, dy = p[:, 0] - wx, p[:, 1] - wy
        angle = np.arctan2(-dx, dy)
        fits = np.zeros(len(p), dtype=bool)
        for k in range(-2, 3):
            shifted = angle + k * math.pi
            fits |= (shifted >= low + margin) & (shifted <= high - margin)
        ok &= fits | (np.hypot(dx, dy) < 1e-9)
    return ok


def oracle_mode_set(mode, points, margin=-ORACLE_ANGLE_SLACK):
    """(N,) bool: finite ICRs in the mode's set. Parts of S+ told apart by where they lie: the
    central region inside |x| < 1.5, |y| < 0.5 m; the outer wedges |y| > |x| outside it; the
    far lateral wedges (apex x = +-6.7 m) what is left."""
    p = np.atleast_2d(np.asarray(points, dtype=float))
    x, y = p[:, 0], p[:, 1]
    s_plus = oracle_s_plus(p, margin)
    inner = (np.abs(x) < 1.5) & (np.abs(y) < 0.5)
    outer = (np.abs(y) > np.abs(x)) & ~inner
    if mode in LINE_MODES:
        line_x, radius = LINE_MODES[mode]
        return s_plus & (np.abs(x - line_x) <= ORACLE_LINE_SLACK) & (np.abs(y) >= radius - 1e-9)
    if mode == "in_place":
        return np.hypot(x, y) <= ORACLE_LINE_SLACK
    if mode == "outer_ackermann":
        return s_plus & outer
    if mode == "inner_ackermann":
        return s_plus & inner
    if mode == "general_ackermann":
        return s_plus
    return np.zeros(len(p), dtype=bool)  # translation-only modes


def oracle_heading_ok(mode, beta):
    """A translation at heading beta [rad] (mod pi) is in the mode's set."""
    for low, high in ORACLE_HEADINGS.get(mode, []):
        for k in range(-2, 3):
            if low - ORACLE_ANGLE_SLACK <= beta + k * math.pi <= high + ORACLE_ANGLE_SLACK:
                return True
    return False


def oracle_samples(mode, rng, count=60000, extent=3.0):
    """Finite ICRs of a mode's set, sampled with the oracle alone."""
    if mode in LINE_MODES:
        line_x, _ = LINE_MODES[mode]
        y = np.concatenate([rng.uniform(-8, 8, 4000), np.linspace(-3, 3, 6001)])
        points = np.stack([np.full_like(y, line_x), y], axis=1)
    else:
        points = np.concatenate([rng.uniform(-extent, extent, (count, 2)), rng.uniform(-1, 1, (count // 2, 2))])
    return points[oracle_mode_set(mode, points)]


def test_the_oracle_knows_the_spec_points():
    """ROVER_MODEL.md section 4: (0, 0.5) and (0.52, 0) are in S-; the wedge apex (0, 0.7621), the
    octagon's vertex (0, 0.2341) and the origin are in S+."""
    assert not oracle_s_plus([[0.0, 0.5], [0.52, 0.0], [0.0, 0.75]]).any()
    assert oracle_s_plus([[0.0, 0.7622], [0.0, 0.2340], [0.0, 0.0], [0.5074, 0.0]]).all()


def test_the_library_set_agrees_with_the_oracle_off_the_boundary():
    rng = np.random.default_rng(3)
    points = np.concatenate([rng.uniform(-3, 3, (20000, 2)), rng.uniform(-0.8, 0.8, (20000, 2))])
    for mode in FINITE_MODES:
        inside = oracle_mode_set(mode, points, margin=1e-4)
        outside = ~oracle_mode_set(mode, points, margin=-1e-4)
        library = admissible(mode, points)
        assert library[inside].all() and not library[outside].any(), mode


FINITE_MODES = ["car_like", "symmetric_ackermann", "outer_ackermann", "inner_ackermann", "general_ackermann"]


@settings(max_examples=60, deadline=None)
@given(mode=st.sampled_from(FINITE_MODES), x=st.floats(-2.5, 2.5), y=st.floats(-2.5, 2.5))
def test_the_paper_projection_lands_in_the_mode_set_and_nothing_there_is_nearer(mode, x, y):
    wz = 0.01
    assume(abs(y) > 1e-6)  # (x, 0) is a tie between the two sides
    assume(not oracle_mode_set(mode, [[x, y]], margin=1e-6)[0])
    sol = solve(mode, [wz * y, -wz * x, wz])
    projected = sol.icr[0]
    assert np.isfinite(projected).all()
    assert oracle_mode_set(mode, [projected])[0], f"projection {projected} is not in the {mode} set"
    assert sol.twist[0][2] == wz, "the paper's projection keeps wz"
    np.testing.assert_allclose(sol.twist[0], wz * np.array([projected[1], -projected[0], 1.0]), atol=1e-12)
    distance = math.hypot(projected[0] - x, projected[1] - y)
    if mode in LINE_MODES:
        line_x, radius = LINE_MODES[mode]
        nearest = (line_x, math.copysign(max(abs(y), radius), y))  # closed form
        assert distance == pytest.approx(math.hypot(nearest[0] - x, nearest[1] - y), abs=1e-9)
    samples = oracle_samples(mode, np.random.default_rng(0))
    best = np.min(np.hypot(samples[:, 0] - x, samples[:, 1] - y))
    assert distance <= best + 1e-9


@settings(max_examples=60, deadline=None)
@given(mode=st.sampled_from(FINITE_MODES + ["parallel", "lateral"]), command=twist_1)
def test_the_twist_projection_is_admissible_and_no_sampled_admissible_twist_is_nearer(mode, command):
    command = command * 0.05
    assume(np.linalg.norm(command) > 1e-6)
    assume(not _oracle_twist_ok(mode, command, margin=1e-6))
    sol = solve(mode, command, policy="twist")
    assert _oracle_twist_ok(mode, sol.twist[0]), f"{sol.twist[0]} is not admissible in {mode}"
    length = G.wheel_centre_radius
    weight = np.array([1.0, 1.0, length])
    rng = np.random.default_rng(1)
    candidates = []
    if mode in FINITE_MODES:
        points = oracle_samples(mode, rng)
        candidates.append(np.stack([points[:, 1], -points[:, 0], np.ones(len(points))], axis=1))  # unit-wz twists
    for low, high in ORACLE_HEADINGS.get(mode, []):
        for beta in (np.linspace(low, high, 50), np.linspace(low, high, 50) + math.pi):
            candidates.append(np.stack([np.cos(beta), np.sin(beta), np.zeros_like(beta)], axis=1))
    a = np.concatenate(candidates) * weight
    c = command * weight
    # the nearest point of each ray {s a, s >= 0} to c
    s = np.maximum((a @ c) / np.sum(a * a, axis=1), 0.0)
    best = np.min(np.linalg.norm(s[:, None] * a - c, axis=1))
    achieved = np.linalg.norm((sol.twist[0] / sol.scale[0]) * weight - c)
    assert achieved <= best + 1e-9


def _oracle_twist_ok(mode, twist, margin=-ORACLE_ANGLE_SLACK):
    vx, vy, wz = (float(v) for v in twist)
    # The spec's convention, not the solver's logic: a yaw rate at or under ZERO_YAW_RATE is a
    # translation (ICR at infinity). A stricter cut here judged a 2.4e-12 rad/s residual of the
    # twist projection as an ICR 1e10 m away, off car_like's axle line.
    if abs(wz) > ZERO_YAW_RATE:
        return bool(oracle_mode_set(mode, [[-vy / wz, vx / wz]], margin)[0])
    if math.hypot(vx, vy) < 1e-12:
        return True
    return oracle_heading_ok(mode, math.atan2(vy, vx))


def _admissible_commands(mode, rng, count):
    """Twists admissible in `mode` by construction: ICRs drawn from the oracle's set (interior)
    turned into twists, and translations inside the mode's heading bands."""
    commands = []
    if mode == "in_place":
        commands.append(np.stack([np.zeros(count), np.zeros(count), rng.uniform(-0.02, 0.02, count)], axis=1))
    elif mode in FINITE_MODES:
        if mode in LINE_MODES:
            line_x, radius = LINE_MODES[mode]
            y = rng.choice([-1.0, 1.0], count) * rng.uniform(radius + 1e-3, 6.0, count)
            points = np.stack([np.full(count, line_x), y], axis=1)
        else:
            points = oracle_samples(mode, rng, count=20 * count)
            points = points[oracle_mode_set(mode, points, margin=1e-4)][:count]
        wz = rng.uniform(0.001, 0.01, len(points)) * rng.choice([-1.0, 1.0], len(points))
        commands.append(np.stack([wz * points[:, 1], -wz * points[:, 0], wz], axis=1))
    for low, high in ORACLE_HEADINGS.get(mode, []):
        beta = rng.uniform(low, high, count) + rng.choice([0.0, math.pi], count)
        speed = rng.uniform(0.01, 0.05, count)
        commands.append(np.stack([speed * np.cos(beta), speed * np.sin(beta), np.zeros(count)], axis=1))
    return np.concatenate(commands)


@pytest.mark.parametrize("mode", sorted(DRIVE_MODES))
@pytest.mark.parametrize("policy", ["paper", "twist"])
def test_admissible_commands_built_by_hand_come_back_unchanged_and_flagged(mode, policy):
    commands = _admissible_commands(mode, np.random.default_rng(7), 300)
    assert len(commands) >= 300
    sol = solve(mode, commands, policy=policy)
    assert sol.admissible.all(), commands[~sol.admissible][:3]
    np.testing.assert_allclose(sol.twist, commands, rtol=1e-12, atol=1e-12)
    assert np.all(sol.scale == 1.0)


@settings(max_examples=200, deadline=None)
@given(
    radius=st.floats(1.0, 20.0),
    side=st.sampled_from([-1.0, 1.0]),
    offset=st.floats(-0.3, 0.3),
    step=st.floats(-1e-3, 1e-3),
)
def test_small_command_changes_inside_a_region_give_small_steering_changes(radius, side, offset, step):
    wz = 0.05
    x0, y0 = offset, side * radius
    x1, y1 = x0 + step, y0 + step
    ok = admissible("outer_ackermann", [[x0, y0], [x1, y1]])
    assume(ok.all())
    a = solve("outer_ackermann", [wz * y0, -wz * x0, wz])
    b = solve("outer_ackermann", [wz * y1, -wz * x1, wz])
    # d(delta)/d(ICR) is at most 1/(distance to the wheel), here >= 0.5 m away
    assert np.max(np.abs(a.steer - b.steer)) <= 2 * math.sqrt(2) * abs(step) / 0.5 + 1e-12
