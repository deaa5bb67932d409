"""The drive-phase controller against an ideal servo plant (steering moves at its rate cap)."""

import math

import numpy as np
import pytest

from kinematics import ControllerConfig, PhaseController, RoverGeometry, solve

G = RoverGeometry.archimede()
DT = 0.02


class IdealServos:
    """Steering follows its goal at the rate cap; wheels reach their goal speed at once."""

    def __init__(self):
        self.steer = np.zeros(4)
        self.rate = np.zeros(4)

    def apply(self, output):
        step = np.clip(output.steer - self.steer, -G.max_steer_rate * DT, G.max_steer_rate * DT)
        self.steer = self.steer + step
        self.rate = output.wheel_speed.copy()


def run(controller, plant, target, ticks, start=0.0):
    phases = []
    for i in range(ticks):
        output = controller.update(target, plant.steer, plant.rate, start + i * DT, DT)
        if output.phase in ("resteer", "confirm"):
            assert np.all(output.wheel_speed == 0), "wheels roll while re-steering"
        plant.apply(output)
        phases.append(output.phase)
    return phases


def test_wedge_to_centre_goes_through_stop_resteer_confirm_drive():
    controller, plant = PhaseController(G, "general_ackermann"), IdealServos()
    phases = run(controller, plant, [0.2, 0.0, 0.1], 100)
    assert phases[-1] == "drive" and np.any(plant.rate != 0)
    phases = run(controller, plant, [0.0, 0.0, 0.4], 200, start=2.0)
    seen = [p for i, p in enumerate(phases) if i == 0 or p != phases[i - 1]]
    # the ramp drives on while the ICR is still in the wedge, then stops before crossing S-
    assert seen == ["drive", "stopping", "resteer", "confirm", "drive"], seen
    assert controller.reason == "crosses_excluded_region"
    np.testing.assert_allclose(plant.steer, [-1.0193, 1.0193, 1.0193, -1.0193], atol=1e-3)


def test_zero_target_ramps_down_and_holds_the_steering():
    controller, plant = PhaseController(G, "parallel"), IdealServos()
    run(controller, plant, [0.1, 0.03, 0.0], 150)
    held = plant.steer.copy()
    phases = run(controller, plant, [0.0, 0.0, 0.0], 50, start=3.0)
    assert phases[-1] == "idle" and np.all(plant.rate == 0)
    np.testing.assert_allclose(plant.steer, held)


def test_mode_switch_re_steers_before_driving():
    controller, plant = PhaseController(G, "parallel"), IdealServos()
    run(controller, plant, [0.1, 0.0, 0.0], 50)
    controller.set_mode("lateral")
    phases = run(controller, plant, [0.0, 0.1, 0.0], 150, start=1.0)
    assert "resteer" in phases and phases[-1] == "drive"
    np.testing.assert_allclose(np.degrees(plant.steer), [-90, 90, 90, -90], atol=0.5)


def drive_until(controller, plant, target, phase, ticks=400, start=0.0):
    """Run until the controller reports `phase`; the output of that tick."""
    for i in range(ticks):
        output = controller.update(target, plant.steer, plant.rate, start + i * DT, DT)
        plant.apply(output)
        if output.phase == phase:
            return output
    raise AssertionError(f"phase {phase!r} not reached in {ticks} ticks (now {controller.phase!r})")


def test_output_carries_the_solution_and_its_icrs_only_while_it_is_driven():
    controller, plant = PhaseController(G, "symmetric_ackermann"), IdealServos()
    idle = controller.update([0.0, 0.0, 0.0], plant.steer, plant.rate, 0.0, DT)
    assert idle.solution is None and np.all(np.isnan(idle.icr)) and idle.admissible
    out = drive_until(controller, plant, [0.2, 0.0, 0.2], "drive")
    for _ in range(100):  # past the ramp
        out = controller.update([0.2, 0.0, 0.2], plant.steer, plant.rate, 1.0, DT)
        plant.apply(out)
    # Left turn of radius v / wz = 1 m about a point on the y axis; admissible in this mode.
    np.testing.assert_allclose(out.icr_commanded, [0.0, 1.0], atol=1e-9)
    np.testing.assert_allclose(out.icr, [0.0, 1.0], atol=1e-9)
    assert out.admissible and out.solution is controller.solution
    np.testing.assert_allclose(out.twist, [0.2, 0.0, 0.2], atol=1e-9)
    stopped = drive_until(controller, plant, [0.0, 0.0, 0.0], "idle", start=3.0)
    assert stopped.solution is None and np.all(np.isnan(stopped.icr_commanded))


def steady(controller, plant, target, ticks=150, start=0.0):
    outputs = []
    for i in range(ticks):
        outputs.append(controller.update(target, plant.steer, plant.rate, start + i * DT, DT))
        plant.apply(outputs[-1])
    return outputs


def test_steady_drive_reuses_the_solution_until_an_input_of_solve_changes():
    controller, plant = PhaseController(G, "symmetric_ackermann"), IdealServos()
    ask = [0.2, 0.0, 0.5]  # tighter than the mode allows: the two policies project it differently
    outputs = steady(controller, plant, ask)
    paper = outputs[-1]
    assert paper.phase == "drive" and not paper.admissible
    assert all(o.solution is paper.solution for o in outputs[-10:])  # no solve per tick at a steady twist
    controller.set_policy("twist")
    outputs = steady(controller, plant, ask, start=3.0)
    twist = outputs[-1]
    assert twist.phase == "drive" and controller.policy == "twist"
    np.testing.assert_allclose(twist.twist, solve("symmetric_ackermann", ask, G, policy="twist").twist[0], atol=1e-9)
    np.testing.assert_allclose(paper.twist, solve("symmetric_ackermann", ask, G, policy="paper").twist[0], atol=1e-9)
    assert not np.allclose(paper.twist, twist.twist)


def test_ramp_limits_come_from_the_config():
    config = ControllerConfig(linear_accel=0.5, yaw_accel=3.0)
    controller, plant = PhaseController(G, "parallel", config), IdealServos()
    out = drive_until(controller, plant, [0.3, 0.0, 0.0], "drive")
    speeds = [out.twist[0]]
    for i in range(5):
        out = controller.update([0.3, 0.0, 0.0], plant.steer, plant.rate, 2.0 + i * DT, DT)
        plant.apply(out)
        speeds.append(out.twist[0])
    np.testing.assert_allclose(np.diff(speeds), 0.5 * DT, rtol=1e-9)  # vx rises at 0.5 m/s^2


def test_halt_stops_at_once_and_holds_the_steering():
    controller, plant = PhaseController(G, "symmetric_ackermann"), IdealServos()
    driving = drive_until(controller, plant, [0.2, 0.0, 0.2], "drive")
    for i in range(50):
        driving = controller.update([0.2, 0.0, 0.2], plant.steer, plant.rate, 1.0 + i * DT, DT)
        plant.apply(driving)
    controller.halt()
    held = controller.output()
    assert held.phase == "idle" and controller.stopped and held.solution is None
    assert not held.wheel_speed.any() and not held.twist.any()
    np.testing.assert_array_equal(held.steer, driving.steer)


def test_a_mode_switch_re_steers_even_when_the_input_lapses_midway():
    controller, plant = PhaseController(G, "parallel"), IdealServos()
    run(controller, plant, [0.1, 0.0, 0.0], 50)
    controller.set_mode("lateral")
    goal = drive_until(controller, plant, [0.0, 0.1, 0.0], "resteer", start=1.0).steer
    t = 1.0
    # Most of the way round (close enough that the planner alone would drive on, speed-scaled),
    # then the operator lets go.
    while np.max(np.abs(plant.steer - goal)) > 0.2:
        t += DT
        plant.apply(controller.update([0.0, 0.1, 0.0], plant.steer, plant.rate, t, DT))
    assert controller.phase == "resteer"
    drive_until(controller, plant, [0.0, 0.0, 0.0], "idle", start=t + DT)
    phases = run(controller, plant, [0.0, 0.1, 0.0], 150, start=t + 1.0)
    assert "confirm" in phases and phases.index("confirm") < phases.index("drive")
    assert controller.reason == "mode_switch"


def test_output_arrays_are_the_callers_to_keep():
    controller, plant = PhaseController(G, "parallel"), IdealServos()
    first = drive_until(controller, plant, [0.1, 0.03, 0.0], "drive")
    kept = first.wheel_speed.copy()
    second = controller.update([0.1, 0.03, 0.0], plant.steer, plant.rate, 1.0, DT)
    assert second.wheel_speed is not first.wheel_speed
    np.testing.assert_array_equal(first.wheel_speed, kept)  # the next tick did not write it


@pytest.mark.parametrize(
    ("target", "steer", "rate", "dt", "named"),
    [
        ([0.1, 0.0], np.zeros(4), np.zeros(4), DT, "target"),
        ([math.nan, 0.0, 0.0], np.zeros(4), np.zeros(4), DT, "target"),
        ([0.1, 0.0, 0.0], np.zeros(3), np.zeros(4), DT, "steer_measured"),
        ([0.1, 0.0, 0.0], np.zeros(4), [0.0, math.inf, 0.0, 0.0], DT, "wheel_rate_measured"),
        ([0.1, 0.0, 0.0], np.zeros(4), np.zeros(4), 0.0, "dt"),
    ],
)
def test_bad_input_is_refused_and_changes_nothing(target, steer, rate, dt, named):
    controller, plant = PhaseController(G, "parallel"), IdealServos()
    before = drive_until(controller, plant, [0.1, 0.0, 0.0], "drive")
    with pytest.raises(ValueError, match=named):
        controller.update(target, steer, rate, 1.0, dt)
    after = controller.output()
    assert after.phase == "drive"
    np.testing.assert_array_equal(after.wheel_speed, before.wheel_speed)


def test_unknown_mode_and_policy_are_refused():
    controller = PhaseController(G, "parallel")
    with pytest.raises(ValueError, match="warp"):
        controller.set_mode("warp")
    with pytest.raises(ValueError, match="nearest"):
        controller.set_policy("nearest")
    with pytest.raises(ValueError, match="nearest"):
        PhaseController(G, "parallel", policy="nearest")
    assert (controller.mode, controller.policy) == ("parallel", "paper")


# -- a rover that steers itself from the twist, and the mode of the goals ----------------------


class SelfSteeringRover:
    """The rover's own kinematics node (cmd_vel): it takes only the twist, in the mode of the
    goals (the link switches the rover's mode when that changes), steers toward the twist's
    inverse kinematics at the rate cap and drives the wheels at its speeds; a zero twist homes
    the steering to 0 (in every mode but in-place) and stops the wheels."""

    def __init__(self, steer=None):
        self.steer = np.zeros(4) if steer is None else np.array(steer, dtype=float)
        self.rate = np.zeros(4)

    def apply(self, output):
        if np.any(output.twist):
            solution = solve(output.goal_mode, output.twist, G, current_steer=self.steer)
            goal, self.rate = solution.steer[0], solution.wheel_speed[0].copy()
        else:
            goal = self.steer if output.goal_mode == "in_place" else np.zeros(4)
            self.rate = np.zeros(4)
        self.steer = self.steer + np.clip(goal - self.steer, -G.max_steer_rate * DT, G.max_steer_rate * DT)


def follow(controller, plant, target, ticks, start=0.0):
    outputs = []
    for i in range(ticks):
        outputs.append(controller.update(target, plant.steer, plant.rate, start + i * DT, DT))
        plant.apply(outputs[-1])
    return outputs


def fastest_over_ground(output):
    return float(np.max(np.abs(output.wheel_speed))) * G.wheel_radius


def test_twist_steered_resteer_creeps_about_the_targets_icr():
    controller, plant = PhaseController(G, "symmetric_ackermann", twist_steered=True), SelfSteeringRover()
    target = [0.2, 0.0, 0.2]  # left turn about (0, 1): a steering jump from straight, so a re-steer
    outputs = follow(controller, plant, target, 60)
    creeping = [o for o in outputs if o.phase in ("resteer", "confirm")]
    assert creeping and outputs[-1].phase == "drive" and controller.reason == "steering_jump"
    goal = solve("symmetric_ackermann", target, G)
    for out in creeping:
        assert np.any(out.twist)
        np.testing.assert_allclose((-out.twist[1] / out.twist[2], out.twist[0] / out.twist[2]), (0.0, 1.0), atol=1e-9)
        assert fastest_over_ground(out) == pytest.approx(ControllerConfig().creep_speed, rel=1e-9)
        np.testing.assert_allclose(out.steer, goal.steer[0], atol=1e-9)  # steering goals unchanged
        # wheel speeds consistent with the twist: the goal's, scaled like it
        np.testing.assert_allclose(out.wheel_speed * goal.twist[0][0], goal.wheel_speed[0] * out.twist[0], atol=1e-12)
    # the phases still end on the measured steering
    assert np.max(np.abs(plant.steer - goal.steer[0])) <= ControllerConfig().steer_tolerance


def test_joint_goal_resteer_still_holds_the_wheels():
    controller, plant = PhaseController(G, "symmetric_ackermann"), IdealServos()
    outputs = follow(controller, plant, [0.2, 0.0, 0.2], 60)
    held = [o for o in outputs if o.phase in ("resteer", "confirm")]
    assert held and outputs[-1].phase == "drive"
    assert all(not o.twist.any() and not o.wheel_speed.any() for o in held)


def test_twist_steered_drive_ramps_up_from_the_creep_across_a_mode_switch():
    config = ControllerConfig(creep_speed=0.04)
    controller, plant = PhaseController(G, "parallel", config, twist_steered=True), SelfSteeringRover()
    follow(controller, plant, [0.1, 0.0, 0.0], 50)
    controller.set_mode("lateral")
    outputs = follow(controller, plant, [0.0, 0.2, 0.0], 100, start=1.0)
    phases = [o.phase for o in outputs]
    first, drive = phases.index("resteer"), phases.index("drive")
    assert first < phases.index("confirm") < drive
    # From the first re-steer goal on, the node never sees a zero twist (it would home the wheels).
    assert all(np.any(o.twist) for o in outputs[first:])
    np.testing.assert_allclose(np.degrees(plant.steer), [-90, 90, 90, -90], atol=0.5)
    np.testing.assert_array_equal(outputs[drive].twist, outputs[drive - 1].twist)  # the tick that ends confirm
    assert outputs[drive].twist[1] == pytest.approx(0.04, rel=1e-9)  # lateral: every wheel at the body speed
    speeds = [o.twist[1] for o in outputs[drive : drive + 4]]
    np.testing.assert_allclose(np.diff(speeds), config.linear_accel * DT, rtol=1e-9)  # the ramp goes on from the creep


def test_twist_steered_zero_target_during_resteer_goes_idle():
    controller, plant = PhaseController(G, "symmetric_ackermann", twist_steered=True), SelfSteeringRover()
    out = drive_until(controller, plant, [0.2, 0.0, 0.2], "resteer")
    assert np.any(out.twist)
    out = controller.update([0.0, 0.0, 0.0], plant.steer, plant.rate, 1.0, DT)
    assert out.phase == "idle" and not out.twist.any() and not out.wheel_speed.any() and out.solution is None


def test_twist_steered_creep_never_speeds_up_a_target_slower_than_it():
    controller, plant = PhaseController(G, "symmetric_ackermann", twist_steered=True), SelfSteeringRover()
    target = [0.01, 0.0, 0.01]  # its fastest wheel is far slower than the creep
    out = drive_until(controller, plant, target, "resteer")
    np.testing.assert_allclose(out.twist, solve("symmetric_ackermann", target, G).twist[0], atol=1e-12)


def test_goal_mode_is_the_old_mode_while_stopping_and_the_new_from_the_first_resteer_goal():
    controller, plant = PhaseController(G, "parallel"), IdealServos()
    out = drive_until(controller, plant, [0.1, 0.0, 0.0], "drive")
    assert out.goal_mode == "parallel" == controller.goal_mode
    follow(controller, plant, [0.1, 0.0, 0.0], 20, start=1.0)
    controller.set_mode("lateral")
    outputs = follow(controller, plant, [0.0, 0.1, 0.0], 150, start=2.0)
    modes = {phase: {o.goal_mode for o in outputs if o.phase == phase} for phase in ("stopping", "resteer", "drive")}
    assert modes == {"stopping": {"parallel"}, "resteer": {"lateral"}, "drive": {"lateral"}}
    switch = next(i for i, o in enumerate(outputs) if o.goal_mode == "lateral")
    assert outputs[switch].phase == "resteer" and not outputs[switch - 1].wheel_speed.any()  # stopped first


def test_goal_mode_after_a_switch_at_rest_waits_for_motion():
    controller, plant = PhaseController(G, "parallel"), IdealServos()
    controller.set_mode("lateral")
    idle = controller.update([0.0, 0.0, 0.0], plant.steer, plant.rate, 0.0, DT)
    assert idle.goal_mode == "parallel" and controller.mode == "lateral"
    controller.halt()
    assert controller.output().goal_mode == "parallel"
    out = drive_until(controller, plant, [0.0, 0.1, 0.0], "resteer", start=1.0)
    assert out.goal_mode == "lateral"


def test_creep_and_steering_settings_are_checked():
    with pytest.raises(ValueError, match="creep_speed"):
        ControllerConfig(creep_speed=0.0)
    controller = PhaseController(G, "parallel")
    with pytest.raises(ValueError, match="twist_steered"):
        controller.set_twist_steered("yes")
    controller.set_twist_steered(True)
    assert controller.twist_steered
