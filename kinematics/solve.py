"""The pipeline: command -> mode constraint -> projection -> inverse kinematics -> desaturation."""

from __future__ import annotations

import concurrent.futures
import dataclasses
import functools
import math
import os
import threading

import numpy as np

from . import kernel
from .geometry import RoverGeometry, default_geometry
from .inverse import ZERO_LINEAR_SPEED, ZERO_YAW_RATE
from .kernel import POLICY_CODES
from .modes import get_mode
from .projection import check_policy
from .sets import mode_set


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


def _one_twist(twist) -> np.ndarray | None:
    """The common single command, a (3,) float array or three numbers, as a (1, 3) array without
    numpy's general conversion (the larger part of a single call's cost); None otherwise."""
    if type(twist) is np.ndarray:
        if twist.shape != (3,) or twist.dtype != np.float64:
            return None
        vx, vy, wz = twist.tolist()
    elif type(twist) in (list, tuple) and len(twist) == 3:
        vx, vy, wz = twist
        if not (type(vx) in _PLAIN and type(vy) in _PLAIN and type(wz) in _PLAIN):
            return None
    else:
        return None
    if not (math.isfinite(vx) and math.isfinite(vy) and math.isfinite(wz)):
        return None  # the general path names the bad component
    return np.array([[vx, vy, wz]], dtype=float)


_PLAIN = (float, int)


def _as_twists(twist) -> np.ndarray:
    one = _one_twist(twist)
    if one is not None:
        return one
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
    return _kernel_ready(array)


_NO_STEER = np.zeros((1, 4))  # the kernel only reads it


def _as_steer(current_steer, rows: int) -> np.ndarray:
    """(1, 4) or (rows, 4) contiguous steering angles [rad]; one row serves every command."""
    if current_steer is None:
        return _NO_STEER
    array = np.asarray(current_steer, dtype=float)
    if array.shape not in ((4,), (rows, 4)):
        raise ValueError(f"current_steer must have shape (4,) or ({rows}, 4) [rad], got {array.shape}")
    if not np.isfinite(array).all():
        raise ValueError("current_steer must be finite [rad]")
    return _kernel_ready(array.reshape(-1, 4))


def _kernel_ready(array: np.ndarray) -> np.ndarray:
    """C-contiguous and writeable: other layouts, and read-only arrays, are other types to numba,
    each a compile of its own."""
    if array.flags.c_contiguous and array.flags.writeable:
        return array
    return np.array(array, order="C")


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


def solve(mode, twist, geometry: RoverGeometry | None = None, current_steer=None, policy: str = "paper") -> Solution:
    """Solve body twists into the eight joint goals of one drive mode.

    mode: a name from DRIVE_MODES. twist: (3,) or (N, 3) [vx m/s forward +, vy m/s left +,
    wz rad/s CCW +]. current_steer: (4,) or (N, 4) present steering angles [rad], kept at a zero
    command and for a wheel whose contact point is still (ICR on the wheel); zeros if None.
    policy: "paper" (nearest ICR, wz kept) or "twist" (nearest twist).

    One pipeline for a single twist and a batch: kernel.solve_rows, compiled by numba.

    Edge cases: zero command -> zero speeds, steering held; ICR at infinity -> translation with
    the heading limited to the mode's bands; ICR on a wheel -> that wheel keeps its angle;
    saturation -> one common factor on all four speeds and the twist.
    Raises ValueError for an unknown mode or policy, a wrong shape, NaN or inf.
    """
    drive_mode = get_mode(mode)
    check_policy(policy)
    geometry = geometry if geometry is not None else default_geometry()
    command = _as_twists(twist)
    rows = command.shape[0]
    steer_now = _as_steer(current_steer, rows)
    table = _packed(drive_mode.name, geometry)
    twist_out = np.empty((rows, 3))
    icr_commanded = np.empty((rows, 2))
    icr = np.empty((rows, 2))
    steer = np.empty((rows, 4))
    wheel_speed = np.empty((rows, 4))
    feasible = np.empty(rows, dtype=bool)
    scale = np.empty(rows)
    region = np.empty(rows, dtype=np.int64)
    _run_kernel(table, command, steer_now, POLICY_CODES[policy],
                (twist_out, icr_commanded, icr, steer, wheel_speed, feasible, scale, region))
    # The frozen dataclass's __init__ (one object.__setattr__ per field) costs more than the
    # kernel on a single call; filling __dict__ builds the same object.
    solution = object.__new__(Solution)
    solution.__dict__.update(
        mode=drive_mode.name,
        policy=policy,
        twist=twist_out,
        icr_commanded=icr_commanded,
        icr=icr,
        steer=steer,
        wheel_speed=wheel_speed,
        admissible=feasible,
        scale=scale,
        region=region,
    )
    return solution


#: A batch of at least this many rows is split into one slice per core, solved on threads at
#: once: rows are independent and the compiled kernel releases the GIL. Below it a thread
#: hand-off costs more than it saves (a 4096-row batch takes about 0.7 ms on one core).
PARALLEL_ROWS = 4_096
#: Most threads one batch uses.
MAX_THREADS = 4
_POOL: concurrent.futures.ThreadPoolExecutor | None = None
_POOL_LOCK = threading.Lock()


def _threads() -> int:
    return max(1, min(MAX_THREADS, len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1))


def _pool() -> concurrent.futures.ThreadPoolExecutor:
    global _POOL
    with _POOL_LOCK:
        if _POOL is None:
            _POOL = concurrent.futures.ThreadPoolExecutor(max_workers=_threads(), thread_name_prefix="kinematics")
        return _POOL


def _run_kernel(table: np.ndarray, command: np.ndarray, steer_now: np.ndarray, policy_code: int,
                outputs: tuple[np.ndarray, ...]) -> None:
    """kernel.solve_rows over all rows; large batches in row slices on threads (same results:
    every row is solved on its own). Row slices of C-contiguous arrays are C-contiguous, so no
    slice needs a compile of its own."""
    solve_rows = _kernel()
    rows = command.shape[0]
    threads = _threads() if kernel.COMPILED and rows >= PARALLEL_ROWS else 1
    if threads == 1:
        solve_rows(table, command, steer_now, policy_code, *outputs)
        return
    one_steer = steer_now.shape[0] == 1
    bounds = np.linspace(0, rows, threads + 1).astype(int)

    def part(lo: int, hi: int) -> None:
        steer_part = steer_now if one_steer else steer_now[lo:hi]
        solve_rows(table, command[lo:hi], steer_part, policy_code, *(out[lo:hi] for out in outputs))

    for done in [_pool().submit(part, lo, hi) for lo, hi in zip(bounds[:-1], bounds[1:])]:
        done.result()


@functools.lru_cache(maxsize=64)
def _packed(mode: str, geometry: RoverGeometry) -> np.ndarray:
    return kernel.pack(mode_set(mode, geometry))


_KERNEL = None


def _kernel():
    """kernel.solve_rows, compiled (or loaded from numba's cache) on the first call."""
    global _KERNEL
    if _KERNEL is None:
        _KERNEL = kernel.warmed_up()
    return _KERNEL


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
