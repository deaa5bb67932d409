"""Motion preview: where a requested body twist takes the rover over the next seconds, with the
re-steer pause when the wheels must re-steer first.

The preview runs the control loop's own PhaseController (kinematics.phases: solve, projection,
desaturation, the transition planner, stop -> re-steer -> confirm -> drive and the ramps) tick by
tick against a plain plant model, so it shows what the loop will make of the request, not a
second copy of its rules. The plant is the re-steer model the transition planner times a
re-steer with (TransitionPlan.resteer_time): each steering joint slews to its goal at the
geometry's max_steer_rate, and the wheels roll at their goals. The controller is ticked only
while something changes (the re-steer, the confirm, the ramp, the steering settling); the rest of
the horizon is the last twist held, and the whole twist sequence is integrated in one vectorised
pass along exact SE(2) arcs (about 1 ms for a 3 s horizon with a re-steer, on the 2-core
development machine). A delayed link's round trip (feedback_delay) makes the controller see the
plant that much late, as the loop does, so the re-steer pause includes it.

Edge cases: a zero request previews standing still (and no pause); a request the mode cannot
realise at all (e.g. a sideways one in car-like mode) previews what the projection makes of it,
possibly standing still; a pure yaw request in symmetric Ackermann becomes the forward arc at the
minimum radius, as solve makes it. A rover already driving is given as `driving` (the request it
is following, its ramp done): the preview then starts from that motion, and a change the planner
cannot drive through previews the deceleration, the pause and the new ramp.

Conventions: REP-103 body frame at the time of the request (x forward, y left, z up), wheel order
FL, FR, RL, RR, SI units, radians; poses are rows [t s, x m, y m, yaw rad], t from the request.
"""

from __future__ import annotations

import collections
import dataclasses
import math

import numpy as np
import numpy.typing as npt

from .arrays import FloatArray
from .geometry import RoverGeometry
from .phases import ControllerConfig, PhaseController
from .solve import Solution

#: Longest horizon a preview may cover [s].
MAX_HORIZON = 30.0
#: Default spacing of the returned poses [s].
SAMPLE_PERIOD = 0.05
#: Below this angle step [rad] the arc integration uses its series form.
SMALL_ANGLE = 1e-9
#: Steering closer to its goal than this counts as settled for ending the tick phase [rad].
SETTLED = 1e-9
#: The priming tick's length [s]: longer than any ramp, so it ends at the driven request.
PRIME_TICK = 1e4


@dataclasses.dataclass(frozen=True)
class Preview:
    """resteer_s [s]: how long from the request until the wheels drive the new motion (stopping,
    re-steer and confirm; 0 when the planner drives straight through); reason: why it re-steers
    ("" when not: "mode_switch", "steering_jump", "crosses_excluded_region");
    poses: (K, 4) rows [t s, x m, y m, yaw rad] in the body frame at the request, t from 0 to
    the horizon; twist: (3,) the twist held at the end [vx m/s, vy m/s, wz rad/s], after
    projection and desaturation; solution: the kinematics.Solution of that motion (None when the
    preview ends standing still)."""

    resteer_s: float
    reason: str
    poses: FloatArray
    twist: FloatArray
    solution: Solution | None


def _vector(name: str, values: npt.ArrayLike, size: int, unit: str) -> FloatArray:
    try:
        array = np.asarray(values, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be {size} numbers {unit}, got {values!r}") from None
    if array.shape != (size,) or not np.all(np.isfinite(array)):
        raise ValueError(f"{name} must be {size} finite numbers {unit}, got {values!r}")
    return array


def _positive(name: str, value: object, upper: float) -> float:
    if not (isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
            and 0.0 < value <= upper):
        raise ValueError(f"{name} must be a number in (0, {upper}] s, got {value!r}")
    return float(value)


def preview(
    mode: str,
    twist: npt.ArrayLike,
    geometry: RoverGeometry,
    steer: npt.ArrayLike,
    *,
    driving: npt.ArrayLike | None = None,
    driving_mode: str | None = None,
    policy: str = "paper",
    config: ControllerConfig | None = None,
    horizon: float = 3.0,
    period: float = 0.01,
    sample_period: float = SAMPLE_PERIOD,
    twist_steered: bool = False,
    feedback_delay: float = 0.0,
) -> Preview:
    """The motion the control loop makes of request `twist` [vx m/s, vy m/s, wz rad/s] in drive
    mode `mode` over `horizon` [s] (0 < horizon <= MAX_HORIZON).

    steer: (4,) the measured steering angles now [rad]. driving: the request [vx, vy, wz] the
    rover is driving now, its ramp done (None: stopped); driving_mode: the mode it drives in
    (default `mode`; another one makes the preview a mode switch, which re-steers). policy,
    config, twist_steered: as PhaseController takes them; period [s]: the control period the
    loop ticks at; sample_period [s]: spacing of the returned poses (the last one is at the
    horizon); feedback_delay [s] (>= 0): the controller sees the measured steering and wheel
    rates this late, a delayed link's round trip (a re-steer then waits that much longer for the
    steering to read settled). ValueError naming the problem for an unknown mode or policy,
    non-finite or wrongly shaped arrays, a period outside (0, 1] s or a negative feedback_delay.
    """
    request = _vector("twist", twist, 3, "[vx m/s, vy m/s, wz rad/s]")
    steer_now = _vector("steer", steer, 4, "(FL, FR, RL, RR) [rad]")
    horizon = _positive("horizon", horizon, MAX_HORIZON)
    period = _positive("period", period, 1.0)
    sample_period = _positive("sample_period", sample_period, MAX_HORIZON)
    current = None if driving is None else _vector("driving", driving, 3, "[vx m/s, vy m/s, wz rad/s]")
    if not (isinstance(feedback_delay, (int, float)) and math.isfinite(feedback_delay)
            and 0.0 <= feedback_delay <= 2.0 * MAX_HORIZON):
        raise ValueError(f"feedback_delay must be a number in [0, {2.0 * MAX_HORIZON}] s, got {feedback_delay!r}")
    start_mode = mode if driving_mode is None else driving_mode
    controller = PhaseController(geometry, start_mode, config, policy=policy, twist_steered=twist_steered)
    controller.reset(steer_now)
    measured = steer_now.copy()
    rate = np.zeros(4)
    if current is not None and current.any():
        # One tick as long as any ramp puts the controller where a loop that has been following
        # `current` is: driving it, its region known, its ramp done.
        primed = controller.update(current, steer_now, rate, 0.0, PRIME_TICK)
        if primed.phase == "drive":
            np.copyto(measured, primed.steer)
            np.copyto(rate, primed.wheel_speed)
    controller.set_mode(mode)  # ValueError for an unknown mode; a switch re-steers

    # What the controller reads: the plant as it was feedback_delay ago (oldest first).
    lag = int(round(feedback_delay / period))
    seen = collections.deque([(measured.copy(), rate.copy())] * (lag + 1), maxlen=lag + 1)
    ticks = max(1, int(math.ceil(horizon / period - 1e-9)))
    twists = np.zeros((ticks, 3))
    slew = geometry.max_steer_rate * period
    resteer_s, reason = 0.0, ""
    paused = False
    last = None
    out = controller.output()
    k = 0
    while k < ticks:
        seen_steer, seen_rate = seen[0]
        out = controller.update(request, seen_steer, seen_rate, k * period, period)
        twists[k] = out.twist
        if out.phase in ("stopping", "resteer", "confirm"):
            paused = True
            reason = controller.reason
        elif paused:
            paused = False
            resteer_s = k * period  # the first tick that drives again
        # The plant: steering slews at the rate cap, the wheels take their goals.
        np.add(measured, np.clip(out.steer - measured, -slew, slew), out=measured)
        np.copyto(rate, out.wheel_speed)
        seen.append((measured.copy(), rate.copy()))
        k += 1
        settled = out.phase in ("drive", "idle") and max(
            float(np.max(np.abs(out.steer - measured))), float(np.max(np.abs(out.steer - seen[0][0])))
        ) <= SETTLED
        key = (out.phase, *out.twist.tolist())
        if settled and key == last:
            break  # nothing changes any more: the rest of the horizon holds this twist
        last = key
    if paused:
        resteer_s = horizon  # still re-steering at the horizon
    twists[k:] = out.twist
    poses = _integrate(twists, period, horizon, sample_period)
    moving = bool(out.twist.any())
    return Preview(
        resteer_s=float(resteer_s), reason=reason if resteer_s > 0.0 else "", poses=poses,
        twist=out.twist.copy(), solution=out.solution if moving else None,
    )


def integrate_twists(twists: npt.ArrayLike, durations: npt.ArrayLike,
                     start: npt.ArrayLike = (0.0, 0.0, 0.0)) -> FloatArray:
    """Poses (N + 1, 3) [x m, y m, yaw rad] from `start` (x, y, yaw) under body twists (N, 3)
    [vx m/s, vy m/s, wz rad/s], each held for its duration (N,) [s], along exact SE(2) arcs (a
    series form below SMALL_ANGLE per step). Row 0 is `start`; yaw is not wrapped (it counts
    whole turns). Vectorised; ValueError for mismatched shapes or non-finite values."""
    twists = np.asarray(twists, dtype=float).reshape(-1, 3)
    durations = np.asarray(durations, dtype=float).reshape(-1)
    origin = _vector("start", start, 3, "(x m, y m, yaw rad)")
    if durations.shape != (twists.shape[0],):
        raise ValueError(f"durations must be one per twist, {twists.shape[0]}, got {durations.shape[0]}")
    if not (np.all(np.isfinite(twists)) and np.all(np.isfinite(durations))):
        raise ValueError("twists and durations must be finite")
    step = twists * durations[:, None]  # body-frame (dx, dy, dtheta) of each segment
    dtheta = step[:, 2]
    small = np.abs(dtheta) < SMALL_ANGLE
    safe = np.where(small, 1.0, dtheta)
    a = np.where(small, 1.0 - dtheta * dtheta / 6.0, np.sin(dtheta) / safe)  # sin(t)/t
    b = np.where(small, dtheta / 2.0, (1.0 - np.cos(dtheta)) / safe)  # (1 - cos t)/t
    local_x = a * step[:, 0] - b * step[:, 1]
    local_y = b * step[:, 0] + a * step[:, 1]
    poses = np.empty((twists.shape[0] + 1, 3))
    poses[0] = origin
    np.cumsum(dtheta, out=poses[1:, 2])
    poses[1:, 2] += origin[2]
    heading = poses[:-1, 2]  # at the start of each segment
    c, s = np.cos(heading), np.sin(heading)
    np.cumsum(c * local_x - s * local_y, out=poses[1:, 0])
    np.cumsum(s * local_x + c * local_y, out=poses[1:, 1])
    poses[1:, 0] += origin[0]
    poses[1:, 1] += origin[1]
    return poses


def _integrate(twists: FloatArray, period: float, horizon: float, sample_period: float) -> FloatArray:
    """Poses [t, x, y, yaw] from the origin under `twists` (N, 3), each held for `period` [s]
    (the last tick cut at the horizon), sampled every sample_period [s] and at the horizon."""
    n = twists.shape[0]
    durations = np.full(n, period)
    durations[-1] = horizon - period * (n - 1)
    poses = integrate_twists(twists, durations)
    t = np.concatenate(([0.0], np.cumsum(durations)))
    samples = np.arange(0.0, horizon, sample_period)
    samples = np.append(samples[samples < horizon - 1e-9], horizon)
    # Poses are exact at tick boundaries; each sample takes the boundary at or before it
    # (sample_period is a multiple of period in practice, so nothing is lost).
    index = np.clip(np.searchsorted(t, samples + 1e-9, side="right") - 1, 0, n)
    heading = (poses[index, 2] + np.pi) % (2.0 * np.pi) - np.pi
    return np.column_stack((t[index], poses[index, 0], poses[index, 1], heading))
