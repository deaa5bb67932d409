"""Rover geometry: wheel positions, wheel radius, steering limits and actuator caps."""

from __future__ import annotations

import dataclasses
import math
from typing import Any, Literal

import numpy as np
import numpy.typing as npt

from .arrays import FloatArray

#: Steering range of the FL and RR wheels [rad], as in the authors' code (-92.00 deg .. +33.66 deg).
ARCHIMEDE_STEER_LIMITS_FL_RR = (-1.6057029, 0.5875145)
#: Archimede wheelbase (front to rear wheel centres) [m] and track (left to right) [m].
ARCHIMEDE_WHEELBASE = 0.720
ARCHIMEDE_TRACK = 0.443
#: Wheel radius [m] per wheel set: setup A low grousers, setup B high grousers.
ARCHIMEDE_WHEEL_RADIUS = {"low_grousers": 0.085, "high_grousers": 0.093}
#: DYNAMIXEL XM430-W350 no-load speed at 12 V [rad/s], used for both caps.
ARCHIMEDE_SERVO_SPEED = 4.8
#: Masses [kg] from the paper's table.
ARCHIMEDE_BODY_MASS = 1.61
ARCHIMEDE_LEG_MASS = 1.58
ARCHIMEDE_HEIGHT = 0.350
#: XM430-W350 stall torque at 12 V [N m].
ARCHIMEDE_SERVO_TORQUE = 4.1

WheelSet = Literal["low_grousers", "high_grousers"]


def _deg(value: float) -> float:
    return math.degrees(value)


@dataclasses.dataclass(frozen=True, eq=False)
class RoverGeometry:
    """A four-wheel-steering rover, wheel order FL, FR, RL, RR.

    wheel_positions: (4, 2) wheel contact centres in the body frame [m] (x forward, y left).
    wheel_radius: [m].
    steer_limits: (4, 2) per-wheel [low, high] steering angle [rad], CCW positive from +x.
        Each range must be shorter than pi so a wheel has at most one way to point along a line.
    max_wheel_speed: drive-wheel speed cap [rad/s].
    max_steer_rate: steering-joint rate cap [rad/s].

    Derived once: the 8x3 odometry matrix `odometry_matrix` (rows [1, 0, -y_i] and
    [0, 1, x_i]) and its pseudo-inverse `odometry_pinv`, and `wheel_centre_radius` (the mean
    distance of the wheels from the body origin [m], the length scale of the twist norm).
    """

    wheel_positions: FloatArray
    wheel_radius: float
    steer_limits: FloatArray
    max_wheel_speed: float
    max_steer_rate: float
    name: str = "rover"
    # Derived in __post_init__ (not arguments, not in the repr).
    odometry_matrix: FloatArray = dataclasses.field(init=False, repr=False, compare=False)
    odometry_pinv: FloatArray = dataclasses.field(init=False, repr=False, compare=False)
    wheel_centre_radius: float = dataclasses.field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        positions = np.array(self.wheel_positions, dtype=float)
        limits = np.array(self.steer_limits, dtype=float)
        if positions.shape != (4, 2):
            raise ValueError(f"wheel_positions must be (4, 2) [m] in order FL, FR, RL, RR, got {positions.shape}")
        if limits.shape != (4, 2):
            raise ValueError(f"steer_limits must be (4, 2) [rad] as [low, high] per wheel, got {limits.shape}")
        if not (np.all(np.isfinite(positions)) and np.all(np.isfinite(limits))):
            raise ValueError("wheel_positions and steer_limits must be finite")
        if not (math.isfinite(self.wheel_radius) and self.wheel_radius > 0):
            raise ValueError(f"wheel_radius must be a positive length [m], got {self.wheel_radius}")
        for cap_name in ("max_wheel_speed", "max_steer_rate"):
            cap = getattr(self, cap_name)
            if not (math.isfinite(cap) and cap > 0):
                raise ValueError(f"{cap_name} must be positive [rad/s], got {cap}")
        span = limits[:, 1] - limits[:, 0]
        if np.any(span <= 0):
            raise ValueError(f"steer_limits need low < high for every wheel, got {limits.tolist()}")
        if np.any(span >= math.pi):
            raise ValueError(
                "each steering range must span less than pi (180 deg) so a wheel has one way to point "
                f"along a line; spans are {np.degrees(span).round(2).tolist()} deg"
            )
        if np.any(limits[:, 0] > 0) or np.any(limits[:, 1] < 0):
            raise ValueError("every steering range must contain 0 (straight ahead)")
        if np.unique(positions.round(9), axis=0).shape[0] != 4:
            raise ValueError("wheel positions must be four distinct points")
        positions.setflags(write=False)
        limits.setflags(write=False)
        object.__setattr__(self, "wheel_positions", positions)
        object.__setattr__(self, "steer_limits", limits)
        object.__setattr__(self, "wheel_radius", float(self.wheel_radius))
        object.__setattr__(self, "max_wheel_speed", float(self.max_wheel_speed))
        object.__setattr__(self, "max_steer_rate", float(self.max_steer_rate))

        rows = np.zeros((8, 3))
        rows[0::2, 0] = 1.0
        rows[0::2, 2] = -positions[:, 1]
        rows[1::2, 1] = 1.0
        rows[1::2, 2] = positions[:, 0]
        pinv = np.linalg.pinv(rows)
        rows.setflags(write=False)
        pinv.setflags(write=False)
        object.__setattr__(self, "odometry_matrix", rows)
        object.__setattr__(self, "odometry_pinv", pinv)
        object.__setattr__(self, "wheel_centre_radius", float(np.mean(np.hypot(positions[:, 0], positions[:, 1]))))

    # -- constructors -------------------------------------------------------------------------
    @classmethod
    def from_dimensions(
        cls,
        *,
        wheelbase: float,
        track: float,
        wheel_radius: float,
        steer_limits: npt.ArrayLike | None = None,
        max_wheel_speed: float = ARCHIMEDE_SERVO_SPEED,
        max_steer_rate: float = ARCHIMEDE_SERVO_SPEED,
        name: str = "rover",
    ) -> RoverGeometry:
        """A rectangular rover: wheels at (+-wheelbase/2, +-track/2) [m].

        steer_limits defaults to the Archimede's asymmetric ranges (FL/RR mirror FR/RL).
        """
        for label, value in (("wheelbase", wheelbase), ("track", track)):
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{label} must be a positive length [m], got {value}")
        lx, ly = wheelbase / 2.0, track / 2.0
        positions = np.array([[lx, ly], [lx, -ly], [-lx, ly], [-lx, -ly]])
        if steer_limits is None:
            steer_limits = archimede_steer_limits()
        return cls(
            wheel_positions=positions,
            wheel_radius=wheel_radius,
            steer_limits=np.asarray(steer_limits, dtype=float),
            max_wheel_speed=max_wheel_speed,
            max_steer_rate=max_steer_rate,
            name=name,
        )

    @classmethod
    def archimede(cls, wheel_set: WheelSet = "low_grousers") -> RoverGeometry:
        """The paper's rover (ROVER_MODEL.md section 1)."""
        if wheel_set not in ARCHIMEDE_WHEEL_RADIUS:
            raise ValueError(f"wheel_set must be one of {sorted(ARCHIMEDE_WHEEL_RADIUS)}, got {wheel_set!r}")
        return cls.from_dimensions(
            wheelbase=ARCHIMEDE_WHEELBASE,
            track=ARCHIMEDE_TRACK,
            wheel_radius=ARCHIMEDE_WHEEL_RADIUS[wheel_set],
            name=f"archimede_{wheel_set}",
        )

    # -- derived quantities ---------------------------------------------------------------------
    @property
    def half_wheelbase(self) -> float:
        """lx [m]: half the x-distance between front and rear wheel centres."""
        return float(np.max(self.wheel_positions[:, 0]) - np.min(self.wheel_positions[:, 0])) / 2.0

    @property
    def half_track(self) -> float:
        """ly [m]: half the y-distance between left and right wheel centres."""
        return float(np.max(self.wheel_positions[:, 1]) - np.min(self.wheel_positions[:, 1])) / 2.0

    def describe(self) -> dict[str, Any]:
        """A JSON-ready summary for people (degrees where a person reads them)."""
        return {
            "name": self.name,
            "wheel_positions_m": self.wheel_positions.tolist(),
            "wheel_radius_m": self.wheel_radius,
            "steer_limits_rad": self.steer_limits.tolist(),
            "steer_limits_deg": np.degrees(self.steer_limits).round(2).tolist(),
            "max_wheel_speed_rad_s": self.max_wheel_speed,
            "max_steer_rate_rad_s": self.max_steer_rate,
        }


def archimede_steer_limits() -> FloatArray:
    """(4, 2) steering limits [rad]: FL and RR -92..+33.66 deg, FR and RL the mirror image."""
    lo, hi = ARCHIMEDE_STEER_LIMITS_FL_RR
    return np.array([[lo, hi], [-hi, -lo], [-hi, -lo], [lo, hi]])


_DEFAULT_GEOMETRY: RoverGeometry | None = None


def default_geometry() -> RoverGeometry:
    """The Archimede with low-grouser wheels, built once on first use."""
    global _DEFAULT_GEOMETRY
    if _DEFAULT_GEOMETRY is None:
        _DEFAULT_GEOMETRY = RoverGeometry.archimede()
    return _DEFAULT_GEOMETRY
