"""The pipeline: command -> mode constraint -> projection -> inverse kinematics -> desaturation."""

from __future__ import annotations

import concurrent.futures
import dataclasses
import functools
import math
import os
import threading
from typing import Any, TypeAlias

import numpy as np
import numpy.typing as npt

from . import kernel
from .arrays import BoolArray, FloatArray, IntArray
from .geometry import RoverGeometry, default_geometry
from .kernel import POLICY_CODES, ZERO_LINEAR_SPEED, ZERO_YAW_RATE
from .modes import DriveMode, get_mode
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

    A result of `solve` holds the kernel's one output buffer and makes each array field (a
    view into it, or for admissible and region a converted copy) on its first read: most
    callers read two or three fields, and making all eight costs more than a single solve.
    """

    mode: str
    policy: str
    twist: FloatArray
    icr_commanded: FloatArray
    icr: FloatArray
    steer: FloatArray
    wheel_speed: FloatArray
    admissible: BoolArray
    scale: FloatArray
    region: IntArray

    def __len__(self) -> int:
        rows: int = self.twist.shape[0]
        return rows

    def __getattr__(self, name: str) -> FloatArray | BoolArray | IntArray:
        # Called only for a name the instance does not hold yet: an array field of a solve()
        # result, made from the buffer once and then kept like any other field.
        state = self.__dict__
        buffer = state.get("_buffer")
        if buffer is None or name not in _ARRAY_FIELDS:
            raise AttributeError(f"{type(self).__name__!r} object has no attribute {name!r}")
        value = kernel.field(buffer, state.get("_rows", 1), name)
        state[name] = value
        return value

    def row(self, index: int) -> Solution:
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


_ARRAY_FIELDS = frozenset(name for name, _ in kernel.FIELDS)


def _solution(mode: str, policy: str, buffer: FloatArray, rows: int = 1) -> Solution:
    """The Solution of a kernel output buffer of `rows` rows. The frozen dataclass's __init__
    would take all eight arrays; the fields come from the buffer when read instead."""
    solution = object.__new__(Solution)
    state = solution.__dict__
    state["mode"] = mode
    state["policy"] = policy
    state["_buffer"] = buffer
    if rows != 1:
        state["_rows"] = rows
    return solution


def _one_twist(twist: Any) -> FloatArray | None:
    """The common single command, a (3,) float array or three numbers, as a (1, 3) array without
    numpy's general conversion (the larger part of a single call's cost); None otherwise.
    (Any: the exact-type tests below are what decide, and mypy does not narrow by `type() in`.)"""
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


def _as_twists(twist: npt.ArrayLike) -> FloatArray:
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


def _as_steer(current_steer: npt.ArrayLike | None, rows: int) -> FloatArray:
    """(1, 4) or (rows, 4) contiguous steering angles [rad]; one row serves every command."""
    if current_steer is None:
        return _NO_STEER
    array = np.asarray(current_steer, dtype=float)
    if array.shape not in ((4,), (rows, 4)):
        raise ValueError(f"current_steer must have shape (4,) or ({rows}, 4) [rad], got {array.shape}")
    if not np.isfinite(array).all():
        raise ValueError("current_steer must be finite [rad]")
    return _kernel_ready(array.reshape(-1, 4))


def _kernel_ready(array: FloatArray) -> FloatArray:
    """C-contiguous and writeable: other layouts, and read-only arrays, are other types to numba,
    each a compile of its own."""
    if array.flags.c_contiguous and array.flags.writeable:
        return array
    return np.array(array, order="C")


def icr_of(twist: FloatArray) -> tuple[FloatArray, BoolArray, BoolArray]:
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


def solve(mode: str | DriveMode, twist: npt.ArrayLike, geometry: RoverGeometry | None = None,
          current_steer: npt.ArrayLike | None = None, policy: str = "paper") -> Solution:
    """Solve body twists into the eight joint goals of one drive mode.

    mode: a name from DRIVE_MODES. twist: (3,) or (N, 3) [vx m/s forward +, vy m/s left +,
    wz rad/s CCW +]. current_steer: (4,) or (N, 4) present steering angles [rad], kept at a zero
    command and for a wheel whose contact point is still (ICR on the wheel); zeros if None.
    policy: "paper" (nearest ICR, wz kept) or "twist" (nearest twist).

    One pipeline for a single twist and a batch: kernel._solve_range, compiled by numba.

    Edge cases: zero command -> zero speeds, steering held; ICR at infinity -> translation with
    the heading limited to the mode's bands; ICR on a wheel -> that wheel keeps its angle;
    saturation -> one common factor on all four speeds and the twist.
    Raises ValueError for an unknown mode or policy, a wrong shape, NaN or inf.
    """
    # A single command with arguments seen before takes the short way: no re-validation, the
    # numbers as they are and one buffer to the kernel. The kernel's entry point converts each
    # number as float() does, as numpy's asarray(dtype=float) does, and raises for anything
    # that is not a number (a row of a 2-D array, a word); that, a count that is not three
    # (four), or a NaN the kernel finds sends the call the general way below, which validates
    # everything and names what is wrong.
    # The short way tests exact runtime types (type() is, type() in), which mypy does not narrow
    # a union by: it reads the command and the steering as Any.
    given: Any = twist
    given_steer: Any = current_steer
    try:
        if geometry is None and policy == "paper":  # the common call: a lookup by the mode alone
            table, code, name, size = _PREPARED_DEFAULT[mode]
        else:
            table, code, name, size = _PREPARED[mode, geometry, policy]
    except (KeyError, TypeError):
        table = None
    # (An array is looked at only when it holds three numbers: tolist() of a batch would cost
    # more than solving it.)
    if table is not None and ((type(given) is _NDARRAY and given.size == 3) or type(given) in _SEQUENCES):
        buffer = _empty(size)
        try:
            vx, vy, wz = given.tolist() if type(given) is _NDARRAY else given
            if given_steer is None:
                status = _ONE(table, vx, vy, wz, 0.0, 0.0, 0.0, 0.0, code, buffer)
            else:
                if type(given_steer) is _NDARRAY:
                    s0, s1, s2, s3 = given_steer.tolist()
                elif type(given_steer) in _SEQUENCES:
                    s0, s1, s2, s3 = given_steer
                else:  # a string, a set, a generator: the general way names it
                    raise TypeError
                status = _ONE(table, vx, vy, wz, s0, s1, s2, s3, code, buffer)
        except (TypeError, ValueError, OverflowError):
            status = None
        if status == _OK:
            solution = _new(Solution)  # _solution(), spelled out: a call is 5 % of this path
            state = solution.__dict__
            state["mode"] = name
            state["policy"] = policy
            state["_buffer"] = buffer
            return solution
    table, code, name, _ = _prepare(mode, geometry, policy)
    command = _as_twists(twist)
    rows = command.shape[0]
    steer_now = _as_steer(current_steer, rows)
    buffer = np.empty(kernel.ROW_FLOATS * rows)
    _run_kernel(table, command, steer_now, code, buffer)
    return _solution(name, policy, buffer, rows)


_NDARRAY = np.ndarray
_empty = np.empty
_new = object.__new__
_OK = kernel.OK
_SEQUENCES = (list, tuple)


_Prepared: TypeAlias = tuple[FloatArray, int, str, int]
#: (mode, geometry, policy) as a caller passed them -> (packed table, policy code, mode name,
#: single-call buffer length), for arguments that passed validation; cleared when it grows
#: past _PREPARED_MAX.
_PREPARED: dict[tuple[str | DriveMode, RoverGeometry | None, str], _Prepared] = {}
#: The same for the default geometry and policy, by mode alone.
_PREPARED_DEFAULT: dict[str | DriveMode, _Prepared] = {}
_PREPARED_MAX = 64


def _prepare(mode: str | DriveMode, geometry: RoverGeometry | None, policy: str) -> _Prepared:
    """Validate mode and policy (ValueError naming them) and pack the mode set once."""
    drive_mode = get_mode(mode)
    check_policy(policy)
    table = _packed(drive_mode.name, geometry if geometry is not None else default_geometry())
    prepared = (table, POLICY_CODES[policy], drive_mode.name, kernel.single_floats(table))
    _warm()
    try:
        if len(_PREPARED) >= _PREPARED_MAX:
            _PREPARED.clear()
        _PREPARED[mode, geometry, policy] = prepared
        if geometry is None and policy == "paper":
            if len(_PREPARED_DEFAULT) >= _PREPARED_MAX:
                _PREPARED_DEFAULT.clear()
            _PREPARED_DEFAULT[mode] = prepared
    except TypeError:  # an unhashable mode object: it always takes this way
        pass
    return prepared


#: A batch of at least this many rows is split into one slice per core, solved on threads at
#: once (the caller's thread takes the last slice): rows are independent and the compiled
#: kernel releases the GIL. Measured on 2 cores (archimede bench kinematics): 1000 rows went
#: from 6.4x to 7.9x WPILib's per-call rate split in two; below ~500 rows (~80 us of work) a
#: thread hand-off costs more than it saves.
PARALLEL_ROWS = 512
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


def _run_kernel(table: FloatArray, command: FloatArray, steer_now: FloatArray, policy_code: int,
                buffer: FloatArray) -> None:
    """kernel.solve_rows over all rows into buffer; large batches in row ranges on threads
    (same results: every row is solved on its own, into its own places in the buffer)."""
    rows = command.shape[0]
    threads = _threads() if kernel.COMPILED and rows >= PARALLEL_ROWS else 1
    if threads == 1:
        _ROWS(table, command, steer_now, policy_code, 0, rows, buffer)
        return
    bounds = np.linspace(0, rows, threads + 1).astype(int).tolist()
    pool = _pool()
    parts = [pool.submit(_ROWS, table, command, steer_now, policy_code, lo, hi, buffer)
             for lo, hi in zip(bounds[:-2], bounds[1:-1], strict=False)]
    # The calling thread solves the last range itself rather than wait idle for a worker.
    _ROWS(table, command, steer_now, policy_code, bounds[-2], bounds[-1], buffer)
    for done in parts:
        done.result()


@functools.lru_cache(maxsize=64)
def _packed(mode: str, geometry: RoverGeometry) -> FloatArray:
    return kernel.pack(mode_set(mode, geometry))


#: kernel.solve_rows and kernel.solve_one once compiled or loaded by _warm() (the functions as
#: defined until then; solve calls them only after _prepare has warmed them up).
_ROWS: kernel.SolveRows = kernel.solve_rows
_ONE: kernel.SolveOne = kernel.solve_one
_WARMED = False


def _warm() -> None:
    """Compile the kernel, or load it from numba's cache, on the first call that needs it."""
    global _ROWS, _ONE, _WARMED
    if not _WARMED:
        _ROWS, _ONE = kernel.warmed_up()
        _WARMED = True


def admissible(
    mode: str | DriveMode, icr_points: npt.ArrayLike, geometry: RoverGeometry | None = None
) -> BoolArray:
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
