"""The drive-phase controller: solve and plan_transition run tick by tick through the
stop -> re-steer -> confirm -> drive cycle, with twist ramps.

The one implementation of the cycle: the app's control loop and the simulation scenarios both
drive through it. Pure state machine (no clock, no I/O): the caller passes the time and the
measured steering angles and wheel rates, never the truth. Defaults: ramp 1 m/s^2 and
3 rad/s^2, steering tolerance 0.03 rad, confirm 0.1 s, stopped below 0.05 rad/s, creep 0.05 m/s.
Conventions: REP-103, wheel order FL, FR, RL, RR, SI units, radians.

Phases:
- idle: no motion asked for (or the ramp has run down); wheels stopped, steering held.
- drive: the wheels follow the solved, ramped twist; a change the transition planner can drive
  through (same part of the admissible set, small steering change) stays here.
- stopping: the planner refused to drive through; the present wheel goals decelerate at the ramp
  limits with the steering held, until the measured wheels are stopped.
- resteer: wheels stopped (creeping, twist-steered), steering goals at the solution for the
  target; waits until every measured angle is within steer_tolerance.
- confirm: the steering stays settled for confirm_time before the ramp restarts from zero (from
  the creep, twist-steered).

Twist-steered rovers (set_twist_steered(True)): a rover whose own kinematics node turns a body
twist into steering (the Archimede's /Archimede/cmd_vel) steers only while a non-zero twist
arrives, and homes its steering to 0 on a zero twist (in every mode but in-place). Zero goals
during resteer and confirm would turn its wheels back, so for such a rover those phases carry the
re-steer solution scaled down to a creep: the same ICR and steering goals, the wheel speeds and
twist scaled so the fastest wheel rolls at creep_speed over the ground. The phases still end on
the measured steering, and the drive ramp starts from that creep instead of from zero, so the
node never sees a zero twist between re-steer and drive. Why a creep: the node's only input is
the twist and it drives every non-zero twist it gets, so turning the wheels without rolling them
is not on offer; the full target twist would roll at speed on misaligned wheels, and a zero
twist homes them. A creep is the least motion that keeps the node steering toward the target's
ICR (creep_speed is a setting because a node may treat a very small twist as zero). How far the
rover moves: the steering slews its full 125.66 deg range at the servo rate cap (about
4.8 rad/s) in about 0.46 s, so a re-steer at creep speed c moves the rover at most about
c * 0.5 s (2.5 cm at the default 0.05 m/s), about the target's ICR, i.e. the way it was asked to go.
Stopping still runs down to a zero twist (the node may start homing then; the re-steer turns the
wheels from wherever they are), and a zero target or halt() is a zero twist as for any rover.

Mode of the goals: ControlOutput.goal_mode (and goal_mode) names the drive mode the present goals
were solved in. After set_mode it stays the old mode while stopping and while idle, and becomes
the new one with the first goals solved in it (the first resteer tick); a mode switch while
stopped with no motion asked for changes it only once motion is asked for.

Per-tick cost: the goals live in preallocated arrays, kinematics.solve is skipped when nothing it
depends on changed (mode, policy, twist, steering seed), and each tick allocates only the
ControlOutput it returns.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import numpy.typing as npt

from .arrays import FloatArray
from .geometry import RoverGeometry
from .projection import check_policy
from .solve import Solution, solve
from .transition import plan_transition

#: Slack on the confirm timer, so a confirm_time that is a whole number of float ticks passes [s].
CONFIRM_SLACK = 1e-9
#: The phase names ControlOutput.phase and PhaseController.phase take: their one home
#: (backend.state.Phase takes its values from here and adds the control loop's estop and fault).
PHASES = ("idle", "drive", "stopping", "resteer", "confirm")

_NO_ICR = np.full(2, np.nan)
_NO_ICR.flags.writeable = False


@dataclasses.dataclass(frozen=True)
class ControllerConfig:
    """linear_accel [m/s^2] and yaw_accel [rad/s^2]: ramp limits on the body twist;
    steer_tolerance [rad]: re-steer is done when every wheel is this close to its goal;
    confirm_time [s]: steering must stay settled this long before driving (0 allowed);
    stopped_wheel_rate [rad/s]: wheels slower than this count as stopped;
    creep_speed [m/s]: a twist-steered rover re-steers rolling its fastest wheel this fast over
    the ground (wheel rate times wheel radius); unused for a rover steered by joint goals."""

    linear_accel: float = 1.0
    yaw_accel: float = 3.0
    steer_tolerance: float = 0.03
    confirm_time: float = 0.1
    stopped_wheel_rate: float = 0.05
    creep_speed: float = 0.05

    def __post_init__(self) -> None:
        for field in dataclasses.fields(self):
            value = getattr(self, field.name)
            if not (math.isfinite(value) and value >= 0 and (value > 0 or field.name == "confirm_time")):
                raise ValueError(f"{field.name} must be a positive finite number, got {value!r}")


@dataclasses.dataclass(frozen=True)
class ControlOutput:
    """One tick's goals: steer (4,) [rad], wheel_speed (4,) [rad/s], twist (3,) the body twist
    they realise [vx m/s, vy m/s, wz rad/s], phase (one of PHASES), reason: why the last
    re-steer was needed ("" before the first).

    solution: the kinematics.Solution behind the goals (row 0): the driven one in drive (also
    on the tick that decides to stop for a re-steer), the re-steer goal in resteer and confirm
    (from the tick that decides to re-steer a stopped rover on); None while stopping or idle.
    The arrays are the caller's to keep; nobody writes them afterwards.
    goal_mode: the drive mode the goals were solved in (PhaseController.goal_mode); None only
    for an output not made by a PhaseController.
    """

    steer: FloatArray
    wheel_speed: FloatArray
    twist: FloatArray
    phase: str
    reason: str
    solution: Solution | None = None
    goal_mode: str | None = None

    @property
    def icr_commanded(self) -> FloatArray:
        """(2,) the ICR the target asked for [m, body frame]; NaN at infinity or without a solution."""
        return _NO_ICR if self.solution is None else self.solution.icr_commanded[0]

    @property
    def icr(self) -> FloatArray:
        """(2,) the ICR after projection onto the mode's admissible set [m]; NaN as icr_commanded."""
        return _NO_ICR if self.solution is None else self.solution.icr[0]

    @property
    def admissible(self) -> bool:
        """The target was admissible as asked (no projection); True without a solution."""
        return True if self.solution is None else bool(self.solution.admissible[0])


class PhaseController:
    """Turns a target body twist into servo goals for one drive mode, tick by tick.

    geometry: the rover; mode: a kinematics.DRIVE_MODES name; config: ramp limits and phase
    tolerances; policy: the projection policy, "paper" | "twist"; twist_steered: the rover
    steers itself from the body twist (see the module docstring), default False (joint goals).
    """

    def __init__(
        self,
        geometry: RoverGeometry,
        mode: str,
        config: ControllerConfig | None = None,
        policy: str = "paper",
        twist_steered: bool = False,
    ) -> None:
        self.geometry = geometry
        self.config = config if config is not None else ControllerConfig()
        check_policy(policy)
        solve(mode, np.zeros(3), geometry, policy=policy)  # validates the mode (check_mode) now
        self._mode = mode
        self._goal_mode = mode
        self._policy = policy
        self._mode_changed = False
        self._twist_steered = False
        self.set_twist_steered(twist_steered)
        self.phase = "idle"
        self.reason = ""
        self.resteers = 0
        self._steer_goal = np.zeros(4)
        self._speed_goal = np.zeros(4)
        self._twist_set = np.zeros(3)  # the ramped target
        self._twist_out = np.zeros(3)  # what the wheel goals realise
        self._target = np.zeros(3)
        self._steer = np.zeros(4)  # measured, copied in
        self._scratch3 = np.zeros(3)  # ramp step
        self._scratch4 = np.zeros(4)  # steering error, |wheel speed|
        self._creep_scale = 0.0  # the re-steer goal's scale down to creep (twist-steered)
        self._region: int | None = None
        self._confirm_since = 0.0
        self._solution: Solution | None = None
        self._cache: Solution | None = None
        self._cache_key: tuple[object, ...] | None = None

    # ------------------------------------------------------------------ settings
    @property
    def mode(self) -> str:
        return self._mode

    @property
    def policy(self) -> str:
        return self._policy

    @property
    def goal_mode(self) -> str:
        """The drive mode the present goals were solved in (see the module docstring)."""
        return self._goal_mode

    @property
    def twist_steered(self) -> bool:
        """The rover steers itself from the body twist: re-steer at creep speed, not at zero."""
        return self._twist_steered

    def set_twist_steered(self, twist_steered: bool) -> None:
        """Say how the rover takes its steering: True for a body twist its own kinematics node
        turns into steering, False for per-joint goals. Takes effect at the next tick."""
        if not isinstance(twist_steered, bool):
            raise ValueError(f"twist_steered must be True or False, got {twist_steered!r}")
        self._twist_steered = twist_steered

    def set_mode(self, mode: str) -> None:
        """Switch drive mode; the next motion stops (if moving), re-steers and confirms first,
        even when it would look continuous. ValueError for an unknown mode."""
        if mode != self._mode:
            solve(mode, np.zeros(3), self.geometry, policy=self._policy)
            self._mode = mode
            self._mode_changed = True

    def set_policy(self, policy: str) -> None:
        """Switch projection policy ("paper" | "twist"). Takes effect at the next tick; the
        transition planner decides whether the changed solution can be driven through."""
        check_policy(policy)
        self._policy = policy

    def reset(self, steer: npt.ArrayLike | None = None) -> None:
        """Stopped, idle, steering goals at `steer` (4,) [rad] (default zeros). A pending mode
        switch still re-steers before the next motion."""
        if steer is None:
            self._steer_goal.fill(0.0)
        else:
            values = np.asarray(steer, dtype=float).reshape(-1)
            if values.shape != (4,) or not np.all(np.isfinite(values)):
                raise ValueError(f"steer must be 4 finite angles [rad] (FL, FR, RL, RR), got {steer!r}")
            np.copyto(self._steer_goal, values)
        self.halt()

    def halt(self) -> None:
        """Stop at once, without the ramp (e-stop, fault, the pose reset): wheel goals and twist
        zero, steering goals held, phase idle. The next motion plans from stopped."""
        self._speed_goal.fill(0.0)
        self._twist_set.fill(0.0)
        self._twist_out.fill(0.0)
        self._region = None
        self._solution = None
        self.phase = "idle"

    # ------------------------------------------------------------------ state
    @property
    def stopped(self) -> bool:
        return self.phase == "idle" and not np.any(self._speed_goal)

    @property
    def solution(self) -> Solution | None:
        """The solution behind the present goals (see ControlOutput.solution)."""
        return self._solution

    @property
    def region(self) -> int | None:
        """The kinematics.Region of the motion being driven; None when not driving."""
        return self._region

    def output(self) -> ControlOutput:
        """The present goals, without stepping (copies)."""
        return ControlOutput(
            steer=self._steer_goal.copy(), wheel_speed=self._speed_goal.copy(), twist=self._twist_out.copy(),
            phase=self.phase, reason=self.reason, solution=self._solution, goal_mode=self._goal_mode,
        )

    # ------------------------------------------------------------------ the tick
    def update(
        self, target: npt.ArrayLike, steer_measured: npt.ArrayLike, wheel_rate_measured: npt.ArrayLike,
        now: float, dt: float,
    ) -> ControlOutput:
        """One control tick: target twist [vx m/s, vy m/s, wz rad/s], measured steering (4,) [rad]
        and wheel rates (4,) [rad/s], the time now [s] and the tick period dt [s] (> 0).
        ValueError for non-finite or wrongly shaped input (the state is left as it was)."""
        fastest = self._take_inputs(target, steer_measured, wheel_rate_measured, dt)
        moving = bool(self._speed_goal.any()) or fastest > self.config.stopped_wheel_rate
        target_zero = not self._target.any()

        if self.phase == "stopping":
            self._solution = None
            self._decelerate(dt)
            if moving:
                return self.output()
            self._region = None
            if target_zero:
                self.phase = "idle"
                return self.output()
            self.phase = "resteer"
            return self._resteer(now)

        if self.phase in ("resteer", "confirm"):
            if target_zero:
                self._speed_goal.fill(0.0)  # the creep, twist-steered
                self._twist_out.fill(0.0)
                self._solution = None
                self.phase = "idle"
                return self.output()
            return self._resteer(now)

        # idle or drive: follow the ramped target.
        self._ramp(dt)
        if not self._twist_set.any():
            self._speed_goal.fill(0.0)
            self._twist_out.fill(0.0)
            self._region = None
            self._solution = None
            self.phase = "idle"
            return self.output()
        solution = self._solve(self._twist_set)
        self._solution = solution
        plan = plan_transition(
            self._steer, solution, self.geometry, previous_region=self._region, mode_changed=self._mode_changed
        )
        if plan.needs_resteer:
            self.resteers += 1
            self.reason = plan.reason
            self._twist_set.fill(0.0)
            if moving:
                self.phase = "stopping"
                self._decelerate(dt)
                return self.output()
            self._region = None
            self.phase = "resteer"
            return self._resteer(now)
        self._mode_changed = False
        self._goal_mode = self._mode
        np.copyto(self._steer_goal, solution.steer[0])
        np.multiply(solution.wheel_speed[0], plan.speed_scale, out=self._speed_goal)
        np.multiply(solution.twist[0], plan.speed_scale, out=self._twist_out)
        self._region = int(solution.region[0])
        self.phase = "drive"
        return self.output()

    def _resteer(self, now: float) -> ControlOutput:
        """A resteer or confirm tick: steering goals at the target's solution, wheels held (or
        creeping, twist-steered), until the measured steering has been settled confirm_time."""
        goal = self._solve(self._target)
        self._solution = goal
        self._goal_mode = self._mode
        np.copyto(self._steer_goal, goal.steer[0])
        self._creep(goal)
        np.subtract(self._steer, self._steer_goal, out=self._scratch4)
        np.abs(self._scratch4, out=self._scratch4)
        if float(self._scratch4.max()) > self.config.steer_tolerance:
            self.phase = "resteer"
        elif self.phase == "resteer":
            self.phase = "confirm"
            self._confirm_since = now
        elif now - self._confirm_since >= self.config.confirm_time - CONFIRM_SLACK:
            self.phase = "drive"
            self._mode_changed = False
            # The ramp starts from the creep (zero for joint goals): the target's direction,
            # scaled like the goals, so the ICR stays put as it speeds up.
            np.multiply(self._target, self._creep_scale, out=self._twist_set)
        return self.output()

    def _take_inputs(
        self, target: npt.ArrayLike, steer_measured: npt.ArrayLike, wheel_rate_measured: npt.ArrayLike, dt: float
    ) -> float:
        """Validate the inputs, then copy them in (nothing changes on bad input). Returns the
        fastest measured wheel rate |w| [rad/s]."""
        arrays = []
        for name, values, size, unit in (
            ("target", target, 3, "[vx m/s, vy m/s, wz rad/s]"),
            ("steer_measured", steer_measured, 4, "(4,) angles [rad]"),
            ("wheel_rate_measured", wheel_rate_measured, 4, "(4,) rates [rad/s]"),
        ):
            array = np.asarray(values, dtype=float)
            # Four-element checks in Python floats: cheaper than ufunc dispatch at every tick.
            if array.shape != (size,) or not all(map(math.isfinite, array.tolist())):
                raise ValueError(f"{name} must be {size} finite values {unit}, got {values!r}")
            arrays.append(array)
        if not (isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0.0):
            raise ValueError(f"dt must be a positive finite tick period [s], got {dt!r}")
        np.copyto(self._target, arrays[0])
        np.copyto(self._steer, arrays[1])
        fastest: float = max(map(abs, arrays[2].tolist()))
        return fastest

    def _solve(self, twist: FloatArray) -> Solution:
        """kinematics.solve, skipped when mode, policy, twist and steering seed are unchanged."""
        key = (self._mode, self._policy, *twist.tolist(), *self._steer_goal.tolist())
        cached = self._cache
        if key != self._cache_key or cached is None:  # (a key is stored with its solution: for mypy)
            cached = solve(self._mode, twist, self.geometry, current_steer=self._steer_goal, policy=self._policy)
            self._cache = cached
            self._cache_key = key
        return cached

    def _creep(self, goal: Solution) -> None:
        """The re-steer wheel goals and twist: zero for joint goals; for a twist-steered rover the
        goal's, scaled so the fastest wheel rolls at creep_speed over the ground (never faster
        than the goal itself). A goal with every wheel still (a target the mode cannot realise
        at all) creeps at zero."""
        self._creep_scale = 0.0
        if self._twist_steered:
            np.abs(goal.wheel_speed[0], out=self._scratch4)  # overwritten by the caller next
            fastest = float(self._scratch4.max()) * self.geometry.wheel_radius  # [m/s]
            if fastest > 0.0:
                self._creep_scale = min(1.0, self.config.creep_speed / fastest)
        if self._creep_scale == 0.0:
            self._speed_goal.fill(0.0)
            self._twist_out.fill(0.0)
        else:
            np.multiply(goal.wheel_speed[0], self._creep_scale, out=self._speed_goal)
            np.multiply(goal.twist[0], self._creep_scale, out=self._twist_out)

    def _ramp(self, dt: float) -> None:
        # Straight line in twist space, so a deceleration keeps the ICR.
        delta = np.subtract(self._target, self._twist_set, out=self._scratch3)
        step = 1.0
        linear = math.hypot(delta[0], delta[1])
        if linear > 0.0:
            step = min(step, self.config.linear_accel * dt / linear)
        yaw = abs(delta[2])
        if yaw > 0.0:
            step = min(step, self.config.yaw_accel * dt / yaw)
        if step >= 1.0:
            np.copyto(self._twist_set, self._target)
        else:
            delta *= step
            self._twist_set += delta

    def _decelerate(self, dt: float) -> None:
        """Scale the present wheel goals down at the ramp limits, steering held."""
        step = 1.0
        linear = math.hypot(self._twist_out[0], self._twist_out[1])
        if linear > 0.0:
            step = min(step, self.config.linear_accel * dt / linear)
        yaw = abs(self._twist_out[2])
        if yaw > 0.0:
            step = min(step, self.config.yaw_accel * dt / yaw)
        keep = max(1.0 - step, 0.0)
        self._speed_goal *= keep
        self._twist_out *= keep
