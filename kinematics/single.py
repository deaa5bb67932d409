"""The one-command path of `solve`, in plain floats.

A control loop solves one twist per tick; numpy's per-call overhead on arrays of four would
dominate that (about 150 us against the 30 us budget). This module repeats the batched
pipeline of solve.py/sets.py/projection.py/inverse.py step by step on Python floats, with the
same tolerances; tests check that both paths agree on random commands in every mode.
"""

from __future__ import annotations

import dataclasses
import functools
import math

from .geometry import RoverGeometry
from .inverse import WHEEL_STILL_SPEED, ZERO_LINEAR_SPEED, ZERO_YAW_RATE
from .modes import Region
from .projection import TIE_TOLERANCE
from .sets import ANGLE_TOLERANCE, INNER_MARGIN, POINT_TOLERANCE, ModeSet, s_plus

_NAN = float("nan")
_MIRROR_BIAS = 1e-9  # as projection.MIRROR_BIAS
POINT_TOLERANCE_SQUARED = POINT_TOLERANCE**2


@dataclasses.dataclass(frozen=True)
class _Tables:
    """A mode set's arrays as tuples of floats."""

    wheels: tuple[tuple[float, float], ...]
    sector_first: tuple[tuple[float, float], ...]
    sector_last: tuple[tuple[float, float], ...]
    low: tuple[float, ...]
    high: tuple[float, ...]
    inner_bounds: tuple[float, float, float, float]
    pieces: tuple[tuple[float, float, float, float, float], ...]  # ax, ay, dx, dy, length
    headings: tuple[tuple[float, float], ...]
    allowed: frozenset[int]
    origin_only: bool
    line_x: float | None
    radius: float
    cap: float
    length_scale: float


@functools.lru_cache(maxsize=64)
def tables(sets: ModeSet) -> _Tables:
    geometry = sets.geometry
    lows = [float(v) for v in geometry.steer_limits[:, 0]]
    highs = [float(v) for v in geometry.steer_limits[:, 1]]
    first = tuple((math.cos(lo + 0.5 * math.pi), math.sin(lo + 0.5 * math.pi)) for lo in lows)
    last = tuple((math.cos(hi + 0.5 * math.pi), math.sin(hi + 0.5 * math.pi)) for hi in highs)
    pieces = tuple(
        (float(a[0]), float(a[1]), float(d[0]), float(d[1]), float(n))
        for a, d, n in zip(sets.seg_start, sets.seg_dir, sets.seg_length)
    )
    return _Tables(
        wheels=tuple((float(x), float(y)) for x, y in geometry.wheel_positions),
        sector_first=first,
        sector_last=last,
        low=tuple(lows),
        high=tuple(highs),
        inner_bounds=tuple(float(v) for v in s_plus(geometry).inner_bounds),
        pieces=pieces if sets.has_finite else (),
        headings=tuple((float(lo), float(hi)) for lo, hi in sets.headings),
        allowed=frozenset(int(r) for r in sets.mode.finite_regions),
        origin_only=sets.mode.origin_only,
        line_x=sets.line_x,
        radius=geometry.wheel_radius,
        cap=geometry.max_wheel_speed,
        length_scale=geometry.wheel_centre_radius,
    )


def _in_s_plus(t: _Tables, x: float, y: float) -> bool:
    for (px, py), (ax, ay), (bx, by) in zip(t.wheels, t.sector_first, t.sector_last):
        wx, wy = x - px, y - py
        distance2 = wx * wx + wy * wy
        if distance2 < POINT_TOLERANCE_SQUARED:
            continue
        if (ax * wy - ay * wx) * (wx * by - wy * bx) < -ANGLE_TOLERANCE * distance2:
            return False
    return True


def _classify(t: _Tables, x: float, y: float, known_admissible: bool) -> int:
    if not known_admissible and not _in_s_plus(t, x, y):
        return int(Region.NONE)
    xmin, ymin, xmax, ymax = t.inner_bounds
    if xmin - INNER_MARGIN <= x <= xmax + INNER_MARGIN and ymin - INNER_MARGIN <= y <= ymax + INNER_MARGIN:
        return int(Region.INNER)
    if abs(y) >= abs(x):
        return int(Region.OUTER_LEFT) if y > 0 else int(Region.OUTER_RIGHT)
    return int(Region.LATERAL_FRONT) if x > 0 else int(Region.LATERAL_REAR)


def _contains(t: _Tables, x: float, y: float, known_admissible: bool) -> tuple[bool, int]:
    code = _classify(t, x, y, known_admissible)
    if not t.pieces:
        return False, code
    if t.origin_only:
        return math.hypot(x, y) <= POINT_TOLERANCE, code
    inside = code in t.allowed
    if t.line_x is not None:
        inside = inside and abs(x - t.line_x) <= POINT_TOLERANCE
    return inside, code


def _heading_ok(t: _Tables, vx: float, vy: float) -> bool:
    beta = math.atan2(vy, vx)
    # The band widened by the angle tolerance, as sets.heading_admissible does.
    return any(
        math.sin(beta - lo + ANGLE_TOLERANCE) * math.sin(hi + ANGLE_TOLERANCE - beta) >= 0.0 for lo, hi in t.headings
    )


def _translation_region(vx: float, vy: float) -> int:
    beta = math.atan2(vy, vx)
    gap = abs(((beta + 0.5 * math.pi) % math.pi) - 0.5 * math.pi)
    return int(Region.CRAB) if gap < 0.25 * math.pi else int(Region.SIDEWAYS)


def _icr(vx: float, vy: float, wz: float) -> tuple[float, float, bool, bool]:
    """(icr_x, icr_y, is_zero, is_translation), as solve.icr_of."""
    if abs(wz) > ZERO_YAW_RATE:
        return -vy / wz, vx / wz, False, False
    is_zero = math.hypot(vx, vy) <= ZERO_LINEAR_SPEED
    return _NAN, _NAN, is_zero, not is_zero


def _evaluate(t: _Tables, vx: float, vy: float, wz: float, known_admissible: bool = False):
    """(admissible, region, icr_x, icr_y, is_zero, is_translation), as solve.evaluate_twists."""
    x, y, is_zero, is_translation = _icr(vx, vy, wz)
    if is_zero:
        return True, int(Region.NONE), x, y, True, False
    if is_translation:
        return _heading_ok(t, vx, vy), _translation_region(vx, vy), x, y, False, True
    inside, code = _contains(t, x, y, known_admissible)
    return inside, code, x, y, False, False


def _nearest_point(t: _Tables, x: float, y: float, wz: float) -> tuple[float, float]:
    feet = []
    for ax, ay, dx, dy, length in t.pieces:
        along = (x - ax) * dx + (y - ay) * dy
        if along < 0.0:
            along = 0.0
        elif along > length:
            along = length
        fx, fy = ax + along * dx, ay + along * dy
        ex, ey = x - fx, y - fy
        feet.append((ex * ex + ey * ey, fx, fy))
    nearest = min(d2 for d2, _, _ in feet)
    limit = nearest + TIE_TOLERANCE * (1.0 + x * x + y * y)
    # ties: forward motion, then the ICR ahead, then the first piece (projection.TIE_TOLERANCE)
    best_key, best_x, best_y = -1, x, y
    for d2, fx, fy in feet:
        if d2 <= limit:
            key = 2 * (wz * fy > 0.0) + (fx > 0.0)
            if key > best_key:
                best_key, best_x, best_y = key, fx, fy
    return best_x, best_y


def _angular_gap(a: float, b: float) -> float:
    return abs(((a - b + 0.5 * math.pi) % math.pi) - 0.5 * math.pi)


def _nearest_velocity(t: _Tables, vx: float, vy: float) -> tuple[float, float]:
    if not t.headings:
        return 0.0, 0.0
    beta = math.atan2(vy, vx)
    for lo, hi in t.headings:
        if (beta - lo) % math.pi <= (hi - lo) + 1e-12:
            return vx, vy
    target = min((end for pair in t.headings for end in pair), key=lambda end: _angular_gap(beta, end))
    ux, uy = math.cos(target), math.sin(target)
    along = vx * ux + vy * uy
    return along * ux, along * uy


def _project_paper(t: _Tables, vx, vy, wz, icr_x, icr_y, is_translation):
    if is_translation or not t.pieces:
        px, py = _nearest_velocity(t, vx, vy)
        return px, py, 0.0
    qx, qy = _nearest_point(t, icr_x, icr_y, wz)
    return wz * qy, -wz * qx, wz


def _project_twist(t: _Tables, vx, vy, wz):
    length_scale = t.length_scale
    cz = wz * length_scale
    best_gain, best = 0.0, (0.0, 0.0, 0.0)
    # Same visiting order as the batched projection (candidate kind, then piece), so exact ties
    # between mirror-image pieces resolve the same way in both paths.
    terms = []
    for ax, ay, dx, dy, length in t.pieces:
        p = ay * ay + ax * ax + length_scale * length_scale
        q = ay * dy + ax * dx
        s = dy * dy + dx * dx
        u = vx * ay - vy * ax + cz * length_scale
        v = vx * dy - vy * dx
        denominator = v * q - u * s
        t_star = (u * q - v * p) / denominator if abs(denominator) > 1e-15 else 0.0
        finite_length = length if math.isfinite(length) else 0.0
        terms.append((ax, ay, dx, dy, p, q, s, u, v, (0.0, finite_length, min(max(t_star, 0.0), length))))
    for kind in range(3):
        for ax, ay, dx, dy, p, q, s, u, v, alongs in terms:
            along = alongs[kind]
            projection = u + v * along
            gain = projection * projection / (p + 2.0 * q * along + s * along * along)
            if projection > 0.0:
                gain *= 1.0 + _MIRROR_BIAS
            if gain > best_gain:
                best_gain = gain
                best = (ay + along * dy, -(ax + along * dx), length_scale)
    if t.headings:
        hx, hy = _nearest_velocity(t, vx, vy)
        gain = (hx * hx + hy * hy) * (1.0 + _MIRROR_BIAS)
        if gain > best_gain:
            best_gain, best = gain, (hx, hy, 0.0)
    norm2 = best[0] ** 2 + best[1] ** 2 + best[2] ** 2
    if norm2 <= 0.0:
        return 0.0, 0.0, 0.0
    factor = (vx * best[0] + vy * best[1] + cz * best[2]) / norm2
    return factor * best[0], factor * best[1], factor * best[2] / length_scale


def solve_one(sets: ModeSet, geometry: RoverGeometry, twist, steer_now, policy: str):
    """One command [vx, vy, wz] -> the fields of a one-row Solution, as Python lists."""
    t = tables(sets)
    vx, vy, wz = (float(v) for v in twist)
    feasible, region, icr_x, icr_y, is_zero, is_translation = _evaluate(t, vx, vy, wz)
    ax, ay, az = (0.0, 0.0, 0.0) if is_zero else (vx, vy, wz)
    if not feasible:
        if policy == "paper":
            ax, ay, az = _project_paper(t, vx, vy, wz, icr_x, icr_y, is_translation)
        else:
            ax, ay, az = _project_twist(t, vx, vy, wz)
        region = _evaluate(t, ax, ay, az, known_admissible=True)[1]

    steer, speed = [0.0] * 4, [0.0] * 4
    for i, ((px, py), lo, hi) in enumerate(zip(t.wheels, t.low, t.high)):
        wvx, wvy = ax - az * py, ay + az * px
        magnitude = math.hypot(wvx, wvy)
        if magnitude < WHEEL_STILL_SPEED:
            steer[i] = min(max(steer_now[i], lo), hi)
            continue
        angle = math.atan2(wvy, wvx)
        span = hi - lo
        turn = (angle - lo) % (2.0 * math.pi)
        forwards = turn < math.pi
        offset = turn if forwards else turn - math.pi
        if offset > span:  # past the range: the nearer end (see inverse.steer_for_velocity)
            if math.pi - offset < offset - span:
                offset, forwards = 0.0, not forwards
            else:
                offset = span
        steer[i] = min(max(lo + offset, lo), hi)
        speed[i] = (magnitude if forwards else -magnitude) / t.radius

    peak = max(abs(w) for w in speed)
    scale = t.cap / peak if peak > t.cap else 1.0
    if scale != 1.0:
        speed = [w * scale for w in speed]
        ax, ay, az = ax * scale, ay * scale, az * scale
    achieved_x, achieved_y, achieved_zero, _ = _icr(ax, ay, az)
    if achieved_zero:  # a zero command, as in solve.solve
        steer = [min(max(s, lo), hi) for s, lo, hi in zip(steer_now, t.low, t.high)]
        speed = [0.0] * 4
        ax, ay, az = 0.0, 0.0, 0.0
    return {
        "twist": [ax, ay, az],
        "icr_commanded": [icr_x, icr_y],
        "icr": [achieved_x, achieved_y],
        "steer": steer,
        "wheel_speed": speed,
        "admissible": feasible,
        "scale": scale,
        "region": region,
    }
