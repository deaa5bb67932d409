"""The paper's figures of merit as pure numpy functions (ROVER_MODEL.md section 8).

- endpoint_error: where the odometry ends against where the rover truly ended, in metres and
  as a percentage of the true path length (the paper's flat-ground figure of merit);
- path_deviation: distance of a track from the nominal path polyline (RMS, max, mean);
- slip_windows / slip_samples: slip s = 1 - d_true / d_ref over short windows while driving,
  d_ref being what the wheels claim (odometry chord, or r * rolled wheel angle); slip_statistics
  gives median / quartiles / IQR in percent, slip_by_slope groups samples by slope;
- residual_statistics: each wheel's misfit to the rigid-body motion (odometry residual);
- tracking_statistics: each wheel's goal against its measurement;
- track_gap: two time-stamped tracks compared at common times (reality gap).

Arrays in, numbers or arrays out; inputs are never modified. Lengths [m], times [s], angles
[rad] unless a name ends in _deg; slip as a fraction in arrays, percent in the *_pct keys.
Imports nothing of ours but the wheel names (backend.interface).
"""

from __future__ import annotations

import math

import numpy as np

from backend.interface import WHEEL_NAMES

#: Default slip window [s] and the least reference distance a window needs to count [m].
SLIP_WINDOW = 0.25
SLIP_MIN_DISTANCE = 0.005
#: Start-up transient left out of each driving stretch before slip is measured [s] (the uphill
#: test's, and the reports' for any run).
SLIP_SKIP = 1.0
#: Point-segment distance pairs evaluated at once in path_deviation (bounds the memory).
DEVIATION_BLOCK = 2_000_000


def _points(name: str, values, dims: tuple[int, ...] = (2, 3)) -> np.ndarray:
    array = np.asarray(values, dtype=float)
    if array.ndim != 2 or array.shape[1] not in dims:
        raise ValueError(f"{name} must be an (N, {' or '.join(map(str, dims))}) array of points [m], got shape {array.shape}")
    return array


def wrap_angle(angle):
    """Angle(s) [rad] wrapped into [-pi, pi)."""
    return (np.asarray(angle, dtype=float) + math.pi) % (2.0 * math.pi) - math.pi


def path_length(points) -> float:
    """Length [m] of the polyline through `points` (N, 2 or 3); 0 for fewer than two points."""
    p = _points("points", points)
    if p.shape[0] < 2:
        return 0.0
    return float(np.sum(np.linalg.norm(np.diff(p, axis=0), axis=1)))


def endpoint_error(estimate, truth) -> dict:
    """End-point error of a track estimate (e.g. odometry) against the truth.

    estimate, truth: (N, 2) positions [m] at the same instants, starting together.
    Returns error_m (distance between the two end points), path_length_m (of the truth) and
    error_pct = 100 * error_m / path_length_m (NaN for a zero-length path).
    """
    e = _points("estimate", estimate, (2,))
    g = _points("truth", truth, (2,))
    if e.shape != g.shape or e.shape[0] == 0:
        raise ValueError(f"estimate {e.shape} and truth {g.shape} must be non-empty and of the same shape")
    error = float(np.linalg.norm(e[-1] - g[-1]))
    length = path_length(g)
    return {
        "error_m": error,
        "path_length_m": length,
        "error_pct": 100.0 * error / length if length > 0.0 else math.nan,
    }


def distance_to_polyline(points, polyline) -> np.ndarray:
    """(N,) distance [m] of each point (N, 2) to the polyline (M, 2), M >= 1."""
    p = _points("points", points, (2,))
    line = _points("polyline", polyline, (2,))
    if line.shape[0] == 0:
        raise ValueError("polyline must have at least one point")
    if line.shape[0] == 1:
        return np.linalg.norm(p - line[0], axis=1)
    a = line[:-1]
    ab = line[1:] - a
    ab2 = np.einsum("ij,ij->i", ab, ab)
    safe = np.where(ab2 > 0.0, ab2, 1.0)  # zero-length segments collapse to their start point
    out = np.empty(p.shape[0])
    block = max(1, DEVIATION_BLOCK // a.shape[0])
    for start in range(0, p.shape[0], block):
        chunk = p[start : start + block]
        ap = chunk[:, None, :] - a[None, :, :]
        s = np.clip(np.einsum("nmi,mi->nm", ap, ab) / safe, 0.0, 1.0)
        s = np.where(ab2 > 0.0, s, 0.0)
        d = ap - s[..., None] * ab[None, :, :]
        out[start : start + block] = np.sqrt(np.min(np.einsum("nmi,nmi->nm", d, d), axis=1))
    return out


def path_deviation(track, nominal) -> dict:
    """How far a track (N, 2) strays from the nominal path polyline (M, 2): rms, max, mean [m]."""
    d = distance_to_polyline(track, nominal)
    if d.size == 0:
        return {"rms": math.nan, "max": math.nan, "mean": math.nan}
    return {"rms": float(np.sqrt(np.mean(d**2))), "max": float(np.max(d)), "mean": float(np.mean(d))}


def _runs(mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Start (inclusive) and end (exclusive) indices of the True runs of a bool mask."""
    edges = np.flatnonzero(np.diff(np.concatenate([[0], mask.astype(np.int8), [0]])))
    return edges[0::2], edges[1::2]


def slip_windows(
    t,
    true_position,
    reference,
    driving,
    *,
    skip: float = 0.0,
    window: float = SLIP_WINDOW,
    min_distance: float = SLIP_MIN_DISTANCE,
) -> dict:
    """Slip over consecutive windows of `window` [s] inside each driving stretch.

    t: (N,) increasing times [s]. true_position: (N, 2 or 3) where the rover truly was [m] (3D
    on a slope, so the true distance is along the slope). reference: what the wheels claim,
    either (N, 2 or 3) positions (the odometry; its chord is used) or (N,) cumulative rolled
    distance [m] (r * wheel angle). driving: (N,) bool, True while the rover is driven; the
    first `skip` [s] of each driving stretch (the start-up transient) is left out. Windows
    whose reference distance is below `min_distance` [m] give no sample.
    Returns {"slip": (K,) fractions, "start": (K,) and "end": (K,) sample indices}.
    """
    times = np.asarray(t, dtype=float).reshape(-1)
    truth = _points("true_position", true_position)
    ref = np.asarray(reference, dtype=float)
    drive = np.asarray(driving, dtype=bool).reshape(-1)
    n = times.shape[0]
    if truth.shape[0] != n or ref.shape[0] != n or drive.shape[0] != n:
        raise ValueError(
            f"t ({n}), true_position ({truth.shape[0]}), reference ({ref.shape[0]}) and driving "
            f"({drive.shape[0]}) must have the same length"
        )
    if not (math.isfinite(window) and window > 0.0):
        raise ValueError(f"window must be a positive time [s], got {window!r}")
    if not (math.isfinite(skip) and skip >= 0.0):
        raise ValueError(f"skip must be a time >= 0 [s], got {skip!r}")
    starts, ends = [], []
    for begin, end in zip(*_runs(drive), strict=False):
        cuts = np.arange(times[begin] + skip, times[end - 1] - window + 1e-9, window)
        if cuts.size == 0:
            continue
        i = np.searchsorted(times, cuts)
        j = np.minimum(np.searchsorted(times, cuts + window), end - 1)
        keep = j > i
        starts.append(i[keep])
        ends.append(j[keep])
    if not starts:
        empty = np.zeros(0, dtype=int)
        return {"slip": np.zeros(0), "start": empty, "end": empty}
    i, j = np.concatenate(starts), np.concatenate(ends)
    true_distance = np.linalg.norm(truth[j] - truth[i], axis=1)
    if ref.ndim == 1:
        ref_distance = np.abs(ref[j] - ref[i])
    else:
        ref_distance = np.linalg.norm(ref[j] - ref[i], axis=1)
    keep = ref_distance >= min_distance
    return {
        "slip": 1.0 - true_distance[keep] / ref_distance[keep],
        "start": i[keep],
        "end": j[keep],
    }


def slip_samples(t, true_position, reference, driving, **options) -> np.ndarray:
    """(K,) slip fractions; see slip_windows for the arguments."""
    return slip_windows(t, true_position, reference, driving, **options)["slip"]


def rolled_distance(wheel_angle, wheel_radius: float) -> np.ndarray:
    """(N,) cumulative distance [m] the wheels claim: r times the mean of the four cumulative
    wheel angles' absolute increments (N, 4) [rad]; the reference of the paper's slip
    s = 1 - v_true / (r * omega)."""
    angle = np.asarray(wheel_angle, dtype=float)
    if angle.ndim != 2 or angle.shape[1] != 4:
        raise ValueError(f"wheel_angle must be (N, 4) cumulative angles [rad], got shape {angle.shape}")
    if not (math.isfinite(wheel_radius) and wheel_radius > 0.0):
        raise ValueError(f"wheel_radius must be a positive length [m], got {wheel_radius!r}")
    steps = np.abs(np.diff(angle, axis=0)).mean(axis=1) * wheel_radius
    return np.concatenate([[0.0], np.cumsum(steps)])


def slip_statistics(samples) -> dict:
    """Median, quartiles, IQR and mean of slip fractions, in percent; n the sample count.
    NaN statistics for no samples."""
    s = np.asarray(samples, dtype=float).reshape(-1)
    s = s[np.isfinite(s)]
    if s.size == 0:
        nan = math.nan
        return {"median_pct": nan, "q1_pct": nan, "q3_pct": nan, "iqr_pct": nan, "mean_pct": nan, "n": 0}
    q1, median, q3 = np.percentile(s, [25.0, 50.0, 75.0])
    return {
        "median_pct": 100.0 * float(median),
        "q1_pct": 100.0 * float(q1),
        "q3_pct": 100.0 * float(q3),
        "iqr_pct": 100.0 * float(q3 - q1),
        "mean_pct": 100.0 * float(np.mean(s)),
        "n": int(s.size),
    }


def slip_by_slope(slope_deg, samples, edges_deg=None) -> list[dict]:
    """Slip statistics per slope.

    slope_deg: (K,) slope of each sample [deg]; samples: (K,) slip fractions. Without
    edges_deg the samples are grouped by their exact slope (runs at set slopes, as in the
    paper); with edges_deg (B+1,) they fall into the bins [e_k, e_k+1) (slopes measured on the
    way, e.g. from the body tilt). Returns one row per non-empty group, sorted by slope:
    {"slope_deg" (the group's slope or bin centre), "slope_lo_deg", "slope_hi_deg", **slip_statistics}.
    """
    slope = np.asarray(slope_deg, dtype=float).reshape(-1)
    s = np.asarray(samples, dtype=float).reshape(-1)
    if slope.shape != s.shape:
        raise ValueError(f"slope_deg {slope.shape} and samples {s.shape} must have the same length")
    rows = []
    if edges_deg is None:
        for value in np.unique(slope[np.isfinite(slope)]):
            rows.append({"slope_deg": float(value), "slope_lo_deg": float(value), "slope_hi_deg": float(value),
                         **slip_statistics(s[slope == value])})
        return rows
    edges = np.asarray(edges_deg, dtype=float).reshape(-1)
    if edges.size < 2 or np.any(np.diff(edges) <= 0):
        raise ValueError(f"edges_deg must be at least two increasing slopes [deg], got {edges.tolist()}")
    which = np.searchsorted(edges, slope, side="right") - 1
    for k in range(edges.size - 1):
        member = which == k
        if np.any(member):
            rows.append({"slope_deg": float(0.5 * (edges[k] + edges[k + 1])), "slope_lo_deg": float(edges[k]),
                         "slope_hi_deg": float(edges[k + 1]), **slip_statistics(s[member])})
    return rows


def tilt_deg(roll, pitch) -> np.ndarray:
    """Tilt of the body's z axis from the vertical [deg] for ZYX roll and pitch [rad]: on a
    plane the body rests on, the ground slope."""
    r = np.asarray(roll, dtype=float)
    p = np.asarray(pitch, dtype=float)
    return np.degrees(np.arccos(np.clip(np.cos(r) * np.cos(p), -1.0, 1.0)))


def _masked(name: str, values, mask) -> np.ndarray:
    array = np.asarray(values, dtype=float)
    if array.ndim != 2 or array.shape[1] != 4:
        raise ValueError(f"{name} must be (N, 4) per-wheel values (FL, FR, RL, RR), got shape {array.shape}")
    if mask is not None:
        m = np.asarray(mask, dtype=bool).reshape(-1)
        if m.shape[0] != array.shape[0]:
            raise ValueError(f"mask ({m.shape[0]}) must have one entry per row of {name} ({array.shape[0]})")
        array = array[m]
    return array


def residual_statistics(residual, mask=None, names=WHEEL_NAMES) -> dict:
    """Per-wheel statistics of the odometry residual (N, 4) [m/s or m]: mean, rms, p95, max, n,
    over the rows where mask (N,) is True (e.g. while moving). NaN rows are left out."""
    r = _masked("residual", residual, mask)
    out = {}
    for k, name in enumerate(names):
        v = r[:, k]
        v = v[np.isfinite(v)]
        if v.size == 0:
            out[name] = {"mean": math.nan, "rms": math.nan, "p95": math.nan, "max": math.nan, "n": 0}
            continue
        out[name] = {
            "mean": float(np.mean(v)),
            "rms": float(np.sqrt(np.mean(v**2))),
            "p95": float(np.percentile(v, 95.0)),
            "max": float(np.max(v)),
            "n": int(v.size),
        }
    return out


def tracking_statistics(goal, measured, mask=None, names=WHEEL_NAMES, angular: bool = False) -> dict:
    """Per-wheel goal-vs-measurement error (measured - goal), (N, 4) each: mean (bias), rms,
    max_abs, n, over the rows where mask is True. angular=True wraps the error into [-pi, pi)."""
    g = _masked("goal", goal, mask)
    m = _masked("measured", measured, mask)
    if g.shape != m.shape:
        raise ValueError(f"goal {g.shape} and measured {m.shape} must have the same shape")
    error = m - g
    if angular:
        error = wrap_angle(error)
    out = {}
    for k, name in enumerate(names):
        e = error[:, k]
        e = e[np.isfinite(e)]
        if e.size == 0:
            out[name] = {"mean": math.nan, "rms": math.nan, "max_abs": math.nan, "n": 0}
            continue
        out[name] = {
            "mean": float(np.mean(e)),
            "rms": float(np.sqrt(np.mean(e**2))),
            "max_abs": float(np.max(np.abs(e))),
            "n": int(e.size),
        }
    return out


def track_gap(t_a, track_a, t_b, track_b) -> dict:
    """Two tracks compared at the same instants: track_b (M, D) is interpolated linearly onto
    the times t_a (N,) that lie within t_b's span. Returns the (K,) gap distances [m] and their
    rms, max, and the gap at the last common instant (end) [m]."""
    ta = np.asarray(t_a, dtype=float).reshape(-1)
    tb = np.asarray(t_b, dtype=float).reshape(-1)
    a = _points("track_a", track_a)
    b = _points("track_b", track_b)
    if a.shape[0] != ta.shape[0] or b.shape[0] != tb.shape[0] or a.shape[1] != b.shape[1]:
        raise ValueError(f"tracks must match their times and each other's dimension: {a.shape} at {ta.shape}, {b.shape} at {tb.shape}")
    if tb.size == 0 or ta.size == 0:
        raise ValueError("both tracks need at least one sample")
    inside = (ta >= tb[0]) & (ta <= tb[-1])
    times = ta[inside]
    if times.size == 0:
        raise ValueError(f"the tracks do not overlap in time: [{ta[0]}, {ta[-1]}] s vs [{tb[0]}, {tb[-1]}] s")
    b_at = np.column_stack([np.interp(times, tb, b[:, k]) for k in range(b.shape[1])])
    gap = np.linalg.norm(a[inside] - b_at, axis=1)
    return {
        "t": times,
        "gap": gap,
        "rms": float(np.sqrt(np.mean(gap**2))),
        "max": float(np.max(gap)),
        "end": float(gap[-1]),
    }
