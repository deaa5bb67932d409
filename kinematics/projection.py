"""Replace an inadmissible command by an admissible one (paper section 2.2.2).

Two policies:
- "paper" (default): move the ICR to the nearest point of the mode's set (Euclidean, body
  plane) and keep wz, so the linear velocity becomes (wz Y', -wz X'). A pure translation keeps
  the part of its velocity along the nearest admissible heading.
- "twist": the admissible twist nearest to the command in the norm ||(vx, vy, L wz)||, with L
  the wheel-centre radius. It keeps the speed closer to what was asked.

Cases handled on purpose (see each function): a finite ICR in a mode that only translates
(wz is dropped, the velocity is kept along the nearest heading); a translation in a mode with
no admissible heading (zero twist: nothing realises it without turning); the origin-only set.
"""

from __future__ import annotations

import math

import numpy as np

from .sets import ModeSet

POLICIES = ("paper", "twist")
#: Mirror-image ICRs can be equally good (a translation asked in inner mode is as near to a
#: left as to a right rotation); this relative bonus picks counter-clockwise yaw, or a
#: translation, in such ties.
MIRROR_BIAS = 1e-9
#: Rows are projected in chunks of this many to keep the (rows x pieces) temporaries in cache.
_CHUNK = 8192


def check_policy(name: object) -> str:
    """`name` itself when it is one of POLICIES; ValueError naming it and the valid ones
    otherwise. The one check of a policy name, for every caller that takes one."""
    if not isinstance(name, str) or name not in POLICIES:
        raise ValueError(f"unknown projection policy {name!r}; expected one of {', '.join(POLICIES)}")
    return name


#: Candidates this close to the nearest (relative to 1 + |P|^2) are ties: a pure yaw request is
#: equally far from the left and the right wedge, an ICR on the y axis from mirror-image points
#: of the central region. Ties go to forward motion (wz * Y' > 0), then to the ICR ahead (X' > 0),
#: then to the first piece, the same rule in single.py so both paths agree.
TIE_TOLERANCE = 1e-9


def nearest_on_pieces(points: np.ndarray, mode_set: ModeSet, yaw_rate: np.ndarray | None = None) -> np.ndarray:
    """(N, 2) nearest point of the mode's finite set to each point [m].

    The nearest point of a closed set from outside lies on its boundary; the boundary is the
    union of the pieces, so the clamped foot of the perpendicular on each piece is a candidate.
    yaw_rate (N,) [rad/s] is needed by the tie rule (TIE_TOLERANCE).
    """
    start, direction, length = mode_set.seg_start, mode_set.seg_dir, mode_set.seg_length
    # Expanded so the (rows x pieces) work is two matrix products and a few elementwise passes:
    # |P - A - t d|^2 = |P|^2 - 2 P.A + |A|^2 - t (2 (P - A).d - t), with |d| = 1.
    start_dot_dir = np.sum(start * direction, axis=1)
    start_norm2 = np.sum(start * start, axis=1)
    out = np.empty_like(points)
    for lo in range(0, points.shape[0], _CHUNK):
        chunk = points[lo : lo + _CHUNK]
        along = chunk @ direction.T
        along -= start_dot_dir
        t = np.clip(along, 0.0, length)
        d2 = chunk @ start.T  # |P|^2 is left out: it is the same for every piece of a row
        d2 *= -2.0
        d2 += start_norm2
        along *= 2.0
        along -= t
        along *= t
        d2 -= along
        best = np.argmin(d2, axis=1)
        rows = np.arange(chunk.shape[0])
        # d2 lacks |P|^2, so the tolerance is absolute in the true squared distance as well
        limit = d2[rows, best] + TIE_TOLERANCE * (1.0 + np.sum(chunk * chunk, axis=1))
        nearest = d2[rows, best]
        d2[rows, best] = np.inf
        several = np.flatnonzero(np.min(d2, axis=1) <= limit)
        d2[rows, best] = nearest
        if several.size:  # rare: only these rows pay for the tie rule
            tied = d2[several] <= limit[several, None]
            foot_x = start[:, 0] + t[several] * direction[:, 0]
            foot_y = start[:, 1] + t[several] * direction[:, 1]
            wz = yaw_rate[lo + several, None] if yaw_rate is not None else np.ones((several.size, 1))
            preference = 2 * (wz * foot_y > 0.0) + (foot_x > 0.0)
            best[several] = np.argmax(np.where(tied, preference, -1), axis=1)
        t_best = np.take_along_axis(t, best[:, None], axis=1)
        out[lo : lo + _CHUNK] = start[best] + t_best * direction[best]
    return out


def _angular_gap(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance between two line directions (mod pi) [rad], in [0, pi/2]."""
    return np.abs(np.mod(a - b + 0.5 * math.pi, math.pi) - 0.5 * math.pi)


def nearest_heading(velocity: np.ndarray, headings: np.ndarray) -> np.ndarray:
    """(N, 2) the linear velocity kept along the nearest admissible heading [m/s].

    velocity: (N, 2) [vx, vy]; headings: (H, 2) intervals mod pi. A heading inside an interval is
    kept as it is; otherwise the velocity is projected on the nearest interval end (its part
    along that direction), which is the nearest admissible velocity. No headings: zero.
    """
    if headings.shape[0] == 0:
        return np.zeros_like(velocity)
    beta = np.arctan2(velocity[:, 1], velocity[:, 0])
    ends = headings.reshape(-1)  # interval ends, lo and hi interleaved
    gaps = _angular_gap(beta[:, None], ends[None, :])
    target = ends[np.argmin(gaps, axis=1)]
    offset = np.mod(beta[:, None] - headings[None, :, 0], math.pi)
    inside = np.any(offset <= (headings[None, :, 1] - headings[None, :, 0]) + 1e-12, axis=1)
    unit = np.stack([np.cos(target), np.sin(target)], axis=1)
    along = np.sum(velocity * unit, axis=1, keepdims=True) * unit
    return np.where(inside[:, None], velocity, along)


def project_paper(twist: np.ndarray, icr: np.ndarray, is_translation: np.ndarray, mode_set: ModeSet) -> np.ndarray:
    """(N, 3) admissible twists by the paper's rule, for rows that are not admissible.

    twist: (N, 3) commands; icr: (N, 2) their ICRs (ignored where is_translation).
    """
    out = np.zeros_like(twist)
    finite = ~is_translation
    if mode_set.has_finite and np.any(finite):
        wz = twist[finite, 2]
        projected = nearest_on_pieces(icr[finite], mode_set, wz)
        out[finite, 0] = wz * projected[:, 1]
        out[finite, 1] = -wz * projected[:, 0]
        out[finite, 2] = wz
    elif np.any(finite):
        # A translation-only mode cannot keep wz: drop it and keep the admissible velocity.
        out[finite, :2] = nearest_heading(twist[finite, :2], mode_set.headings)
    if np.any(is_translation):
        out[is_translation, :2] = nearest_heading(twist[is_translation, :2], mode_set.headings)
    return out


def _twist_direction(points: np.ndarray, length_scale: float) -> np.ndarray:
    """Scaled twist (vx, vy, L wz) of a unit-wz rotation about each ICR point: (Y, -X, L)."""
    return np.stack([points[..., 1], -points[..., 0], np.full(points.shape[:-1], length_scale)], axis=-1)


def project_twist(twist: np.ndarray, mode_set: ModeSet, length_scale: float) -> np.ndarray:
    """(N, 3) the admissible twist nearest to each command in ||(vx, vy, L wz)||.

    The admissible twists form a cone of directions a(P) = (Y, -X, L) over the mode's ICRs plus
    the admissible translations; the nearest point of a ray {s a} to c is (c.a/|a|^2) a, and the
    best direction maximises (c.a)^2/|a|^2. Along a boundary piece P = A + t d that ratio of
    quadratics in t has one interior maximiser t* = (u q - v p)/(v q - u s); so the candidates are
    t = 0, t = length and t* on every piece, plus the nearest admissible translation.
    """
    scaled = twist * np.array([1.0, 1.0, length_scale])
    best_gain = np.zeros(twist.shape[0])
    best_dir = np.zeros_like(twist)
    if mode_set.has_finite:
        start, direction, length = mode_set.seg_start, mode_set.seg_dir, mode_set.seg_length
        a0 = _twist_direction(start, length_scale)  # (K, 3)
        a1 = np.stack([direction[:, 1], -direction[:, 0], np.zeros(direction.shape[0])], axis=1)
        p = np.sum(a0 * a0, axis=1)
        q = np.sum(a0 * a1, axis=1)
        s = np.sum(a1 * a1, axis=1)
        u = scaled @ a0.T  # (N, K)
        v = scaled @ a1.T
        denominator = v * q[None, :] - u * s[None, :]
        safe = np.where(np.abs(denominator) > 1e-15, denominator, 1.0)
        t_star = np.where(np.abs(denominator) > 1e-15, (u * q[None, :] - v * p[None, :]) / safe, 0.0)
        finite_length = np.where(np.isfinite(length), length, 0.0)
        for t in (np.zeros_like(u), np.broadcast_to(finite_length[None, :], u.shape), np.clip(t_star, 0.0, length[None, :])):
            projection = u + v * t
            norm2 = p[None, :] + 2.0 * q[None, :] * t + s[None, :] * t * t
            gain = projection * projection / norm2 * (1.0 + MIRROR_BIAS * (projection > 0.0))
            k = np.argmax(gain, axis=1)
            rows = np.arange(twist.shape[0])
            candidate_gain = gain[rows, k]
            better = candidate_gain > best_gain
            if np.any(better):
                tk = t[rows, k]
                points = start[k] + tk[:, None] * direction[k]
                best_dir[better] = _twist_direction(points[better], length_scale)
                best_gain[better] = candidate_gain[better]
    if mode_set.has_translation:
        velocity = nearest_heading(scaled[:, :2], mode_set.headings)
        gain = np.sum(velocity * velocity, axis=1) * (1.0 + MIRROR_BIAS)
        better = gain > best_gain
        best_dir[better, :2] = velocity[better]
        best_dir[better, 2] = 0.0
        best_gain[better] = gain[better]
    norm2 = np.sum(best_dir * best_dir, axis=1)
    factor = np.where(norm2 > 0, np.sum(scaled * best_dir, axis=1) / np.where(norm2 > 0, norm2, 1.0), 0.0)
    result = factor[:, None] * best_dir
    result[:, 2] /= length_scale
    return result
