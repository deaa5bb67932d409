"""The pipeline: command -> mode constraint -> projection -> inverse kinematics -> desaturation."""

from __future__ import annotations

import dataclasses

import numpy as np

from .geometry import RoverGeometry, default_geometry
from .inverse import ZERO_LINEAR_SPEED, ZERO_YAW_RATE, desaturate, steer_for_velocity, wheel_velocities
from .modes import Region, get_mode
from .projection import check_policy, project_paper, project_twist
from .sets import ModeSet, heading_admissible, mode_set
from .single import solve_one


@dataclasses.dataclass(frozen=True)
class Solution:
    """A batch of solved commands, N rows. Units: m/s, rad/s, m, rad.

    twist: (N, 3) achieved [vx, vy, wz] after projection and desaturation.
    icr_commanded, icr: (N, 2) ICR of the command and of the achieved twist in the body frame,
        NaN where the motion is a pure translation or zero.
    steer: (N, 4) steering angles, inside each wheel's limits.
    wheel_speed: (N, 4) wheel speeds, |omega_i| <= the cap.
    admissible: (N,) the command was feasible in the mode as given (zero counts as feasible).
    scale: (N,) the desaturation factor in (0, 1].
    region: (N,) Region code of the achieved motion.
    """

    mode: str
    policy: str
    twist: np.ndarray
    icr_commanded: np.ndarray
    icr: np.ndarray
    steer: np.ndarray
    wheel_speed: np.ndarray
    admissible: np.ndarray
    scale: np.ndarray
    region: np.ndarray

    def __len__(self) -> int:
        return self.twist.shape[0]

    def row(self, index: int) -> "Solution":
        """One row as a batch of one."""
        pick = slice(index, index + 1)
        return dataclasses.replace(
            self,
            twist=self.twist[pick],
            icr_commanded=self.icr_commanded[pick],
            icr=self.icr[pick],
            steer=self.steer[pick],
            wheel_speed=self.wheel_speed[pick],
            admissible=self.admissible[pick],
            scale=self.scale[pick],
            region=self.region[pick],
        )


def _as_twists(twist) -> np.ndarray:
    try:
        array = np.asarray(twist, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"twist must be numbers [vx m/s, vy m/s, wz rad/s], got {twist!r}") from None
    if array.ndim == 1:
        array = array[None, :]
    if array.ndim != 2 or array.shape[1] != 3:
        raise ValueError(f"twist must have shape (3,) or (N, 3) as [vx, vy, wz], got {np.shape(twist)}")
    if not np.all(np.isfinite(array)):
        bad = np.argwhere(~np.isfinite(array))[0]
        raise ValueError(
            f"twist must be finite; row {bad[0]} component {'vx vy wz'.split()[bad[1]]} is {array[bad[0], bad[1]]}"
        )
    return array


def _as_steer(current_steer, rows: int) -> np.ndarray:
    if current_steer is None:
        return np.zeros((rows, 4))
    array = np.asarray(current_steer, dtype=float)
    if array.shape not in ((4,), (rows, 4)):
        raise ValueError(f"current_steer must have shape (4,) or ({rows}, 4) [rad], got {array.shape}")
    if not np.all(np.isfinite(array)):
        raise ValueError("current_steer must be finite [rad]")
    return np.broadcast_to(array, (rows, 4))


def icr_of(twist: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """ICR (N, 2) = (-vy/wz, vx/wz) [m], and masks (is_zero, is_translation).

    Where wz is (numerically) zero the ICR is at infinity: NaN, and the row is a translation
    (or a zero command when the linear speed is zero too).
    """
    linear = np.hypot(twist[:, 0], twist[:, 1])
    turning = np.abs(twist[:, 2]) > ZERO_YAW_RATE
    is_zero = ~turning & (linear <= ZERO_LINEAR_SPEED)
    is_translation = ~turning & ~is_zero
    wz = np.where(turning, twist[:, 2], 1.0)
    icr = np.stack([-twist[:, 1] / wz, twist[:, 0] / wz], axis=1)
    icr[~turning] = np.nan
    return icr, is_zero, is_translation


def _translation_region(twist: np.ndarray) -> np.ndarray:
    heading = np.arctan2(twist[:, 1], twist[:, 0])
    gap = np.abs(np.mod(heading + 0.5 * np.pi, np.pi) - 0.5 * np.pi)  # from straight, mod pi
    return np.where(gap < 0.25 * np.pi, int(Region.CRAB), int(Region.SIDEWAYS))


def evaluate_twists(twist: np.ndarray, sets: ModeSet, known_admissible: bool = False) -> tuple[np.ndarray, ...]:
    """For (N, 3) twists: (admissible (N,) bool, region (N,) int, icr (N, 2), is_zero, is_translation).

    A zero twist counts as admissible with region NONE.
    """
    icr, is_zero, is_translation = icr_of(twist)
    ok = is_zero.copy()
    region = np.full(twist.shape[0], int(Region.NONE))
    finite = ~is_zero & ~is_translation
    if np.any(finite):
        ok[finite], region[finite] = sets.evaluate(icr[finite], known_admissible)
    if np.any(is_translation):
        moving = twist[is_translation]
        ok[is_translation] = heading_admissible(np.arctan2(moving[:, 1], moving[:, 0]), sets.headings)
        region[is_translation] = _translation_region(moving)
    return ok, region, icr, is_zero, is_translation


def solve(mode, twist, geometry: RoverGeometry | None = None, current_steer=None, policy: str = "paper") -> Solution:
    """Solve body twists into the eight joint goals of one drive mode.

    mode: a name from DRIVE_MODES. twist: (3,) or (N, 3) [vx m/s forward +, vy m/s left +,
    wz rad/s CCW +]. current_steer: (4,) or (N, 4) present steering angles [rad], kept at a zero
    command and for a wheel whose contact point is still (ICR on the wheel); zeros if None.
    policy: "paper" (nearest ICR, wz kept) or "twist" (nearest twist).

    A single (3,) twist takes the plain-float path of single.py (same results, ~10x faster).

    Edge cases: zero command -> zero speeds, steering held; ICR at infinity -> translation with
    the heading limited to the mode's bands; ICR on a wheel -> that wheel keeps its angle;
    saturation -> one common factor on all four speeds and the twist.
    Raises ValueError for an unknown mode or policy, a wrong shape, NaN or inf.
    """
    drive_mode = get_mode(mode)
    check_policy(policy)
    geometry = geometry if geometry is not None else default_geometry()
    command = _as_twists(twist)
    steer_now = _as_steer(current_steer, command.shape[0])
    sets = mode_set(drive_mode.name, geometry)
    if np.ndim(twist) == 1:
        return _solve_single(drive_mode.name, policy, sets, geometry, command[0], steer_now[0])

    feasible, region, icr_commanded, is_zero, is_translation = evaluate_twists(command, sets)
    achieved = command.copy()
    achieved[is_zero] = 0.0
    fix = ~feasible
    if np.any(fix):
        if policy == "paper":
            achieved[fix] = project_paper(command[fix], icr_commanded[fix], is_translation[fix], sets)
        else:
            achieved[fix] = project_twist(command[fix], sets, geometry.wheel_centre_radius)
        region[fix] = evaluate_twists(achieved[fix], sets, known_admissible=True)[1]

    velocity = wheel_velocities(achieved, geometry)
    steer, wheel_speed = steer_for_velocity(velocity, geometry, steer_now)
    wheel_speed, achieved, scale = desaturate(wheel_speed, achieved, geometry.max_wheel_speed)

    icr, achieved_zero, _ = icr_of(achieved)
    if np.any(achieved_zero):
        # What the projection or desaturation left under the zero thresholds is a zero command:
        # steering held and nothing rolls (wheels rolling at held angles would not realise it).
        held = np.clip(steer_now, geometry.steer_limits[:, 0], geometry.steer_limits[:, 1])
        steer = np.where(achieved_zero[:, None], held, steer)
        wheel_speed[achieved_zero] = 0.0
        achieved[achieved_zero] = 0.0
    return Solution(
        mode=drive_mode.name,
        policy=policy,
        twist=achieved,
        icr_commanded=icr_commanded,
        icr=icr,
        steer=steer,
        wheel_speed=wheel_speed,
        admissible=feasible,
        scale=scale,
        region=region,
    )


def _solve_single(mode: str, policy: str, sets: ModeSet, geometry: RoverGeometry, command, steer_now) -> Solution:
    fields = solve_one(sets, geometry, command.tolist(), steer_now.tolist(), policy)
    return Solution(
        mode=mode,
        policy=policy,
        twist=np.array([fields["twist"]]),
        icr_commanded=np.array([fields["icr_commanded"]]),
        icr=np.array([fields["icr"]]),
        steer=np.array([fields["steer"]]),
        wheel_speed=np.array([fields["wheel_speed"]]),
        admissible=np.array([fields["admissible"]]),
        scale=np.array([fields["scale"]]),
        region=np.array([fields["region"]]),
    )


def admissible(mode, icr_points, geometry: RoverGeometry | None = None) -> np.ndarray:
    """(N,) bool: finite ICR points [m, body frame] lie in the mode's admissible set."""
    drive_mode = get_mode(mode)
    geometry = geometry if geometry is not None else default_geometry()
    points = np.asarray(icr_points, dtype=float)
    if points.ndim == 1:
        points = points[None, :]
    if points.ndim != 2 or points.shape[1] != 2:
        raise ValueError(f"icr_points must have shape (2,) or (N, 2) [m], got {np.shape(icr_points)}")
    if not np.all(np.isfinite(points)):
        raise ValueError("icr_points must be finite; a translation has no finite ICR (use solve)")
    return mode_set(drive_mode.name, geometry).contains(points)
