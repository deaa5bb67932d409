"""The one solve pipeline, row by row: mode test, projection, inverse kinematics, desaturation.

`solve` runs every command, a single (3,) twist or an (N, 3) batch, through one loop,
`_solve_range`: a batch enters by `solve_rows`, a single command by `solve_one` (scalars in,
so the call skips numpy's array conversion). Results go into one field-major float64 buffer
per call (`FIELDS`); `field` reads a field out of it. The code is plain Python over floats; numba compiles it (``cache=True``: the first call after
an install compiles for a few seconds, later processes load the machine code from the on-disk
cache). Without numba the same functions run as Python, correct but slower.

A mode set is packed once into one float64 vector (`pack`) so a call passes one array, not
twenty: the dispatcher's cost per argument is what a single call pays most, so a single
call passes two arrays (the vector and its buffer) and scalars.
"""

from __future__ import annotations

import math
import os
import tempfile
from collections.abc import Callable
from typing import Any, TypeAlias, TypeVar

import numpy as np

from .arrays import BoolArray, FloatArray, IntArray
from .projection import MIRROR_BIAS, TIE_TOLERANCE
from .sets import ANGLE_TOLERANCE, INNER_MARGIN, POINT_TOLERANCE, ModeSet, s_plus

try:
    import numba
except ImportError:  # pragma: no cover - numba is a dependency; this keeps the code usable without it
    numba = None

COMPILED = numba is not None

#: A twist whose components are all below these is a zero command [m/s], [rad/s].
ZERO_LINEAR_SPEED = 1e-9
ZERO_YAW_RATE = 1e-9
#: A wheel whose contact point moves slower than this keeps its steering angle [m/s].
WHEEL_STILL_SPEED = 1e-9

_Function = TypeVar("_Function", bound=Callable[..., Any])


def _jit(function: _Function) -> _Function:
    if numba is None:
        return function
    # nogil: the sim thread and the server's threads can solve at the same time. The dispatcher
    # is called as the function is (numba reads the argument types at the call, not the
    # annotations), so it keeps the function's type.
    compiled: _Function = numba.njit(cache=True, nogil=True, error_model="numpy")(function)
    return compiled


# Layout of the packed vector (indices into it).
_WHEELS, _FIRST, _LAST, _LOW, _HIGH, _INNER = 0, 8, 16, 24, 28, 32
_RADIUS, _CAP, _LENGTH_SCALE, _ORIGIN_ONLY, _HAS_LINE, _LINE_X, _PIECES_N, _HEADINGS_N = range(36, 44)
_ALLOWED = 44  # 8 flags, one per Region code
_PIECES = 52  # K rows of (ax, ay, dx, dy, length), then H rows of (lo, hi)
#: Region codes (modes.Region), spelled out so the compiled code needs no enum.
_NONE, _OUTER_LEFT, _OUTER_RIGHT, _INNER_CODE, _LATERAL_FRONT, _LATERAL_REAR, _CRAB, _SIDEWAYS = range(8)
POLICY_CODES = {"paper": 0, "twist": 1}
_HALF_PI = 0.5 * math.pi
_QUARTER_PI = 0.25 * math.pi
_TWO_PI = 2.0 * math.pi
_POINT_TOLERANCE_SQUARED = POINT_TOLERANCE * POINT_TOLERANCE


def pack(sets: ModeSet) -> FloatArray:
    """The mode set and its geometry as one float64 vector (layout above); do not modify it."""
    geometry = sets.geometry
    low = geometry.steer_limits[:, 0]
    high = geometry.steer_limits[:, 1]
    first = np.stack([np.cos(low + 0.5 * math.pi), np.sin(low + 0.5 * math.pi)], axis=1)
    last = np.stack([np.cos(high + 0.5 * math.pi), np.sin(high + 0.5 * math.pi)], axis=1)
    allowed = np.zeros(8)
    allowed[[int(r) for r in sets.mode.finite_regions]] = 1.0
    pieces = np.column_stack([sets.seg_start, sets.seg_dir, sets.seg_length]).reshape(-1)
    head = [
        geometry.wheel_positions.reshape(-1), first.reshape(-1), last.reshape(-1), low, high,
        np.asarray(s_plus(geometry).inner_bounds, dtype=float),
        [geometry.wheel_radius, geometry.max_wheel_speed, geometry.wheel_centre_radius,
         float(sets.mode.origin_only), float(sets.line_x is not None),
         sets.line_x if sets.line_x is not None else 0.0, sets.seg_start.shape[0], sets.headings.shape[0]],
        allowed,
    ]
    # Left writeable: numba compiles read-only arrays as another type (a second compile).
    return np.concatenate([np.asarray(part, dtype=float) for part in head] + [pieces, sets.headings.reshape(-1)])


@_jit
def _norm(x: float, y: float) -> float:
    # sqrt of the sum, not math.hypot: within an ulp here (no overflow at these magnitudes) and
    # several times cheaper compiled. Threshold tests use _below instead.
    return math.sqrt(x * x + y * y)


@_jit
def _below(x: float, y: float, threshold: float) -> bool:
    """hypot(x, y) <= threshold, decided by math.hypot exactly as before (an ulp matters at the
    threshold) but only called when both components are that small (hypot >= each of them)."""
    if abs(x) > threshold or abs(y) > threshold:
        return False
    return math.hypot(x, y) <= threshold


@_jit
def _region_of_point(t: FloatArray, x: float, y: float, known_admissible: bool) -> int:
    """Region code of a finite ICR (NONE outside S+), as sets.classify."""
    if not known_admissible:
        for i in range(4):
            wx = x - t[_WHEELS + 2 * i]
            wy = y - t[_WHEELS + 2 * i + 1]
            distance2 = wx * wx + wy * wy
            if distance2 < _POINT_TOLERANCE_SQUARED:
                continue  # an ICR on the wheel centre leaves that wheel free
            after_first = t[_FIRST + 2 * i] * wy - t[_FIRST + 2 * i + 1] * wx
            before_last = wx * t[_LAST + 2 * i + 1] - wy * t[_LAST + 2 * i]
            if after_first * before_last < -ANGLE_TOLERANCE * distance2:
                return _NONE
    if (t[_INNER] - INNER_MARGIN <= x <= t[_INNER + 2] + INNER_MARGIN
            and t[_INNER + 1] - INNER_MARGIN <= y <= t[_INNER + 3] + INNER_MARGIN):
        return _INNER_CODE
    if abs(y) >= abs(x):
        return _OUTER_LEFT if y > 0 else _OUTER_RIGHT
    return _LATERAL_FRONT if x > 0 else _LATERAL_REAR


@_jit
def _translation_region(vx: float, vy: float) -> int:
    gap = abs((math.atan2(vy, vx) + _HALF_PI) % math.pi - _HALF_PI)  # from straight, mod pi
    return _CRAB if gap < _QUARTER_PI else _SIDEWAYS


@_jit
def _heading_ok(t: FloatArray, vx: float, vy: float) -> bool:
    """sets.heading_admissible: the band widened by the angle tolerance on each side."""
    beta = math.atan2(vy, vx)
    base = _PIECES + 5 * int(t[_PIECES_N])
    for h in range(int(t[_HEADINGS_N])):
        lo = t[base + 2 * h]
        hi = t[base + 2 * h + 1]
        if math.sin(beta - lo + ANGLE_TOLERANCE) * math.sin(hi + ANGLE_TOLERANCE - beta) >= 0.0:
            return True
    return False


@_jit
def _evaluate(
    t: FloatArray, vx: float, vy: float, wz: float, known_admissible: bool
) -> tuple[bool, int, float, float]:
    """(admissible, region, icr x, icr y) of a twist, the ICR NaN if none. A zero twist is
    admissible with region NONE; a translation is tested on the mode's heading bands."""
    if abs(wz) > ZERO_YAW_RATE:
        x = -vy / wz
        y = vx / wz
        code = _region_of_point(t, x, y, known_admissible)
        if int(t[_PIECES_N]) == 0:
            return False, code, x, y
        if t[_ORIGIN_ONLY] != 0.0:
            return _below(x, y, POINT_TOLERANCE), code, x, y
        inside = t[_ALLOWED + code] != 0.0
        if t[_HAS_LINE] != 0.0:
            inside = inside and abs(x - t[_LINE_X]) <= POINT_TOLERANCE
        return inside, code, x, y
    if _below(vx, vy, ZERO_LINEAR_SPEED):
        return True, _NONE, math.nan, math.nan
    return _heading_ok(t, vx, vy), _translation_region(vx, vy), math.nan, math.nan


@_jit
def _nearest_velocity(t: FloatArray, vx: float, vy: float) -> tuple[float, float]:
    """The velocity kept along the nearest admissible heading: as it is inside a band, else its
    part along the nearest band end; no headings: zero."""
    count = int(t[_HEADINGS_N])
    if count == 0:
        return 0.0, 0.0
    base = _PIECES + 5 * int(t[_PIECES_N])
    beta = math.atan2(vy, vx)
    for h in range(count):
        lo = t[base + 2 * h]
        if (beta - lo) % math.pi <= (t[base + 2 * h + 1] - lo) + 1e-12:
            return vx, vy
    target = 0.0
    best_gap = math.inf
    for e in range(2 * count):  # interval ends; the first nearest wins
        end = t[base + e]
        gap = abs((beta - end + _HALF_PI) % math.pi - _HALF_PI)
        if gap < best_gap:
            best_gap = gap
            target = end
    ux = math.cos(target)
    uy = math.sin(target)
    along = vx * ux + vy * uy
    return along * ux, along * uy


@_jit
def _nearest_point(
    t: FloatArray, x: float, y: float, wz: float, scratch: FloatArray, at: int
) -> tuple[float, float]:
    """Nearest point of the mode's finite set to (x, y) (policy "paper", see projection): the
    clamped foot on each boundary piece; ties (TIE_TOLERANCE) go to forward motion, then to
    the ICR ahead, then to the first piece. scratch[at:at + K]: work space."""
    count = int(t[_PIECES_N])
    nearest = math.inf
    for k in range(count):
        j = _PIECES + 5 * k
        along = min(max((x - t[j]) * t[j + 2] + (y - t[j + 1]) * t[j + 3], 0.0), t[j + 4])
        ex = x - (t[j] + along * t[j + 2])
        ey = y - (t[j + 1] + along * t[j + 3])
        distance2 = ex * ex + ey * ey
        scratch[at + k] = distance2
        nearest = min(nearest, distance2)
    limit = nearest + TIE_TOLERANCE * (1.0 + x * x + y * y)
    best_key, best_x, best_y = -1, x, y
    for k in range(count):
        if scratch[at + k] <= limit:  # the nearest, and pieces tied with it: rebuild their feet
            j = _PIECES + 5 * k
            along = min(max((x - t[j]) * t[j + 2] + (y - t[j + 1]) * t[j + 3], 0.0), t[j + 4])
            fx = t[j] + along * t[j + 2]
            fy = t[j + 1] + along * t[j + 3]
            key = 2 * (wz * fy > 0.0) + (fx > 0.0)
            if key > best_key:
                best_key, best_x, best_y = key, fx, fy
    return best_x, best_y


@_jit
def _project_twist(t: FloatArray, vx: float, vy: float, wz: float) -> tuple[float, float, float]:
    """Policy "twist" (see projection): the admissible twist nearest in ||(vx, vy, L wz)||. Candidates are visited by kind (t = 0, t = length, t*), then by piece,
    so exact ties between mirror-image pieces resolve the same way as before."""
    scale_l = t[_LENGTH_SCALE]
    cz = wz * scale_l
    best_gain = 0.0
    bx, by, bz = 0.0, 0.0, 0.0
    count = int(t[_PIECES_N])
    for kind in range(3):
        for k in range(count):
            j = _PIECES + 5 * k
            ax, ay, dx, dy, length = t[j], t[j + 1], t[j + 2], t[j + 3], t[j + 4]
            p = ay * ay + ax * ax + scale_l * scale_l
            q = ay * dy + ax * dx
            s = dy * dy + dx * dx
            u = vx * ay - vy * ax + cz * scale_l
            v = vx * dy - vy * dx
            if kind == 0:
                along = 0.0
            elif kind == 1:
                along = length if math.isfinite(length) else 0.0
            else:
                denominator = v * q - u * s
                t_star = (u * q - v * p) / denominator if abs(denominator) > 1e-15 else 0.0
                along = min(max(t_star, 0.0), length)
            projection = u + v * along
            gain = projection * projection / (p + 2.0 * q * along + s * along * along)
            if projection > 0.0:
                gain *= 1.0 + MIRROR_BIAS
            if gain > best_gain:
                best_gain = gain
                bx, by, bz = ay + along * dy, -(ax + along * dx), scale_l
    if int(t[_HEADINGS_N]) > 0:
        hx, hy = _nearest_velocity(t, vx, vy)
        gain = (hx * hx + hy * hy) * (1.0 + MIRROR_BIAS)
        if gain > best_gain:
            bx, by, bz = hx, hy, 0.0
    norm2 = bx * bx + by * by + bz * bz
    if norm2 <= 0.0:
        return 0.0, 0.0, 0.0
    factor = (vx * bx + vy * by + cz * bz) / norm2
    return factor * bx, factor * by, factor * bz / scale_l


#: The solved fields of one command, in the order and widths they take in an output buffer.
#: A buffer for N rows is field-major: each field's N rows are one C-ordered (N, width) block
#: (width 1: an (N,) block), so every field is a plain view of the buffer. admissible and
#: region are stored as 0.0/1.0 and as the Region code; `field` converts them.
FIELDS = (("twist", 3), ("icr_commanded", 2), ("icr", 2), ("steer", 4), ("wheel_speed", 4),
          ("admissible", 1), ("scale", 1), ("region", 1))
#: Floats one row takes in a buffer.
ROW_FLOATS = sum(width for _, width in FIELDS)
#: Offset of each field's block, in units of rows (a block starts at offset * N).
_OFFSET = {name: sum(width for _, width in FIELDS[:index]) for index, (name, _) in enumerate(FIELDS)}
_WIDTH = dict(FIELDS)
_TW, _ICRC, _ICR, _ST, _SP, _AD, _SC, _RE = (_OFFSET[name] for name, _ in FIELDS)
#: A single call's buffer: one row, the command and the four present steering angles it was
#: given, then work space for one float per boundary piece of the mode set (single_floats).
SINGLE_HEAD = ROW_FLOATS + 7
#: solve_one's status codes.
OK, BAD_TWIST, BAD_STEER = 0, 1, 2


def single_floats(t: FloatArray) -> int:
    """Length of solve_one's buffer for the packed mode set t."""
    return SINGLE_HEAD + int(t[_PIECES_N])


def field(buffer: FloatArray, rows: int, name: str) -> FloatArray | BoolArray | IntArray:
    """Field `name` of a buffer of `rows` solved rows: a view ((N, width), or (N,) for width
    1), except admissible (a new bool array) and region (a new int64 array)."""
    width = _WIDTH[name]
    start = _OFFSET[name] * rows
    block = buffer[start:start + width * rows]
    if name == "admissible":
        mask: BoolArray = block != 0.0  # (numpy's stubs type != as Any)
        return mask
    if name == "region":
        return block.astype(np.int64)
    return block if width == 1 else block.reshape(rows, width)


@_jit
def _solve_range(
    t: FloatArray, twist: FloatArray, twist_at: int, steer_now: FloatArray, steer_at: int, steer_stride: int,
    policy: int, first: int, stop: int, out: FloatArray, n: int, scratch: FloatArray, scratch_at: int,
) -> None:
    """Solve rows first..stop-1 into out, a field-major buffer of n rows (layout FIELDS).

    Row r's command [vx m/s, vy m/s, wz rad/s] is twist[twist_at + 3 r:][:3], its present
    steering [rad] steer_now[steer_at + steer_stride r:][:4] (stride 0: one row of angles
    serves every command). policy: POLICY_CODES value. scratch[scratch_at:]: work space for one
    float per boundary piece. The steps and tolerances are those described in solve.solve.

    The one loop both entry points run. Everything is flat indices into the arrays given:
    a view made in compiled code costs a single call more than its arithmetic, as does a
    call per row.
    """
    for row in range(first, stop):
        vx = twist[twist_at + 3 * row]
        vy = twist[twist_at + 3 * row + 1]
        wz = twist[twist_at + 3 * row + 2]
        held = steer_at + steer_stride * row
        feasible, region, cx, cy = _evaluate(t, vx, vy, wz, False)
        out[_ICRC * n + 2 * row] = cx
        out[_ICRC * n + 2 * row + 1] = cy
        is_turning = abs(wz) > ZERO_YAW_RATE
        is_zero = not is_turning and _below(vx, vy, ZERO_LINEAR_SPEED)
        if is_zero:
            vx, vy, wz = 0.0, 0.0, 0.0
        if not feasible:
            if policy == 1:
                vx, vy, wz = _project_twist(t, vx, vy, wz)
            elif not is_turning or int(t[_PIECES_N]) == 0:
                # a translation, or a mode that only translates: wz is dropped
                vx, vy = _nearest_velocity(t, vx, vy)
                wz = 0.0
            else:
                qx, qy = _nearest_point(t, cx, cy, wz, scratch, scratch_at)
                vx, vy = wz * qy, -wz * qx
            region = _evaluate(t, vx, vy, wz, True)[1]
        out[_AD * n + row] = 1.0 if feasible else 0.0
        out[_RE * n + row] = region
        steer_out = _ST * n + 4 * row
        speed_out = _SP * n + 4 * row

        # Inverse kinematics: each wheel along its contact-point velocity, inside its range.
        peak = 0.0
        for i in range(4):
            lo = t[_LOW + i]
            hi = t[_HIGH + i]
            wvx = vx - wz * t[_WHEELS + 2 * i + 1]
            wvy = vy + wz * t[_WHEELS + 2 * i]
            if abs(wvx) < WHEEL_STILL_SPEED and abs(wvy) < WHEEL_STILL_SPEED and math.hypot(wvx, wvy) < WHEEL_STILL_SPEED:
                # a still wheel keeps its angle (hypot decides, as before, at the threshold)
                out[steer_out + i] = min(max(steer_now[held + i], lo), hi)
                out[speed_out + i] = 0.0
                continue
            # (angle - lo) mod 2 pi with one wrap: angle in [-pi, pi] and lo in (-pi, 0] (the
            # geometry's rule), so this is np.mod's result without its cost.
            turn = math.atan2(wvy, wvx) - lo
            if turn < 0.0:
                turn += _TWO_PI
            elif turn >= _TWO_PI:
                turn -= _TWO_PI
            forwards = turn < math.pi  # else the wheel points the other way and runs backwards
            offset = turn if forwards else turn - math.pi
            span = hi - lo
            if offset > span:  # past the range: the nearer end (as the tests' numpy oracle does)
                if math.pi - offset < offset - span:
                    offset = 0.0
                    forwards = not forwards
                else:
                    offset = span
            out[steer_out + i] = min(max(lo + offset, lo), hi)
            magnitude = _norm(wvx, wvy)
            speed = (magnitude if forwards else -magnitude) / t[_RADIUS]
            out[speed_out + i] = speed
            peak = max(peak, abs(speed))

        # Desaturation: one factor on the four speeds and the twist.
        scale = t[_CAP] / peak if peak > t[_CAP] else 1.0
        if scale != 1.0:
            for i in range(4):
                out[speed_out + i] *= scale
            vx, vy, wz = vx * scale, vy * scale, wz * scale
        out[_SC * n + row] = scale
        if abs(wz) > ZERO_YAW_RATE:
            out[_ICR * n + 2 * row] = -vy / wz
            out[_ICR * n + 2 * row + 1] = vx / wz
        else:
            out[_ICR * n + 2 * row] = math.nan
            out[_ICR * n + 2 * row + 1] = math.nan
            if _below(vx, vy, ZERO_LINEAR_SPEED):
                # What projection or desaturation left under the zero thresholds is a zero
                # command: steering held, nothing rolls (rolling at held angles realises nothing).
                vx, vy, wz = 0.0, 0.0, 0.0
                for i in range(4):
                    out[steer_out + i] = min(max(steer_now[held + i], t[_LOW + i]), t[_HIGH + i])
                    out[speed_out + i] = 0.0
        out[_TW * n + 3 * row] = vx
        out[_TW * n + 3 * row + 1] = vy
        out[_TW * n + 3 * row + 2] = wz


@_jit
def solve_rows(t: FloatArray, twist: FloatArray, steer_now: FloatArray, policy: int, lo: int, hi: int,
               out: FloatArray) -> None:
    """Solve rows lo..hi-1 of twist (N, 3) [m/s, m/s, rad/s] into out, a field-major buffer
    of N rows (ROW_FLOATS * N floats, layout FIELDS).

    t: pack(mode set). steer_now: (N, 4) or (1, 4) present steering [rad], the one row then
    serving every command. policy: POLICY_CODES value.
    """
    per_row = 0 if steer_now.shape[0] == 1 else 4
    _solve_range(t, twist.reshape(twist.size), 0, steer_now.reshape(steer_now.size), 0, per_row, policy, lo, hi,
                 out, twist.shape[0], np.empty(int(t[_PIECES_N])), 0)


@_jit
def solve_one(t: FloatArray, vx: float, vy: float, wz: float, s0: float, s1: float, s2: float, s3: float,
              policy: int, out: FloatArray) -> int:
    """One command [m/s, m/s, rad/s] with present steering s0..s3 [rad] into out, a buffer of
    single_floats(t) floats: the solved row (layout FIELDS), the command and steering as
    given, work space. Scalars and one buffer: every array argument costs a single call more
    than its solving does. Returns OK, or BAD_TWIST / BAD_STEER (a NaN or inf; out is then
    unspecified) for the caller to name."""
    if not (math.isfinite(vx) and math.isfinite(vy) and math.isfinite(wz)):
        return BAD_TWIST
    if not (math.isfinite(s0) and math.isfinite(s1) and math.isfinite(s2) and math.isfinite(s3)):
        return BAD_STEER
    out[ROW_FLOATS] = vx
    out[ROW_FLOATS + 1] = vy
    out[ROW_FLOATS + 2] = wz
    out[ROW_FLOATS + 3] = s0
    out[ROW_FLOATS + 4] = s1
    out[ROW_FLOATS + 5] = s2
    out[ROW_FLOATS + 6] = s3
    _solve_range(t, out, ROW_FLOATS, out, ROW_FLOATS + 3, 0, policy, 0, 1, out, 1, out, SINGLE_HEAD)
    return OK


def _lock_path() -> str:
    return os.path.join(tempfile.gettempdir(), f"archimede-kinematics-numba-{os.getuid() if hasattr(os, 'getuid') else 0}.lock")


#: solve_rows and solve_one as warmed_up gives them: a compiled entry point or the function.
SolveRows: TypeAlias = Callable[[FloatArray, FloatArray, FloatArray, int, int, int, FloatArray], None]
SolveOne: TypeAlias = Callable[
    [FloatArray, float, float, float, float, float, float, float, int, FloatArray], int
]


def warmed_up() -> tuple[SolveRows, SolveOne]:
    """(solve_rows, solve_one), compiled or loaded from numba's on-disk cache.

    The first process compiles (seconds) under an exclusive file lock; processes starting at
    the same time (parallel test workers) wait for it and then load its cache instead of each
    compiling too. solve_one comes back as its compiled entry point: the dispatcher's matching
    of ten arguments to a signature costs a single call 0.1 us, and its one caller, solve,
    passes exactly the types it was compiled for (float64 arrays, floats, an int).
    """
    if numba is None:
        return solve_rows, solve_one
    one_args = (np.zeros(_PIECES), 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0, np.empty(SINGLE_HEAD))

    def warm() -> None:
        solve_rows(np.zeros(_PIECES), np.zeros((1, 3)), np.zeros((1, 4)), 0, 0, 1, np.empty(ROW_FLOATS))
        solve_one(*one_args)

    try:
        import fcntl
    except ImportError:  # pragma: no cover - not POSIX: compile without the lock
        warm()
    else:
        with open(_lock_path(), "a") as lock:
            fcntl.flock(lock, fcntl.LOCK_EX)
            try:
                warm()
            finally:
                fcntl.flock(lock, fcntl.LOCK_UN)
    dispatcher: Any = solve_one  # numba's Dispatcher: overloads maps argument types to compiled code
    compiled = dispatcher.overloads.get(tuple(numba.typeof(arg) for arg in one_args))
    return solve_rows, getattr(compiled, "entry_point", solve_one)
