"""Joint sensors as the rover's DYNAMIXEL XM430 servos report them.

Steering angles come from each steering servo's absolute encoder, drive-wheel angles from the
drive servos' multi-turn position (cumulative), drive rates from their present-velocity
register. All are quantised like the servo (4096 ticks per turn; 0.229 rpm per velocity unit)
and may carry Gaussian noise and a fixed steering calibration offset. Noise is on each reading,
never integrated. Arrays are in wheel order FL, FR, RL, RR; radians and rad/s.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

#: XM430 position resolution [ticks per turn].
XM430_TICKS_PER_TURN = 4096
#: XM430 present-velocity unit [rad/s] (0.229 rpm).
XM430_VELOCITY_UNIT = 0.229 * 2.0 * math.pi / 60.0


@dataclasses.dataclass(frozen=True)
class SensorConfig:
    """Encoder model.

    ticks_per_turn: position quantisation [ticks/turn], None for ideal readings.
    velocity_unit: rate quantisation [rad/s], None for ideal rates.
    steer_noise: std of the steering-angle noise [rad]; wheel_noise: std of the wheel-angle
        noise [rad]; rate_noise: std of the wheel-rate noise [rad/s]. All >= 0.
    steer_offset: (4,) fixed steering calibration error [rad], added to every reading.
    seed: RNG seed for the noise (same seed and readings, same noise).
    """

    ticks_per_turn: int | None = XM430_TICKS_PER_TURN
    velocity_unit: float | None = XM430_VELOCITY_UNIT
    steer_noise: float = 0.0
    wheel_noise: float = 0.0
    rate_noise: float = 0.0
    steer_offset: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
    seed: int = 0

    def __post_init__(self) -> None:
        if self.ticks_per_turn is not None and not (isinstance(self.ticks_per_turn, int) and self.ticks_per_turn > 0):
            raise ValueError(f"ticks_per_turn must be a positive int or None, got {self.ticks_per_turn!r}")
        if self.velocity_unit is not None and not (math.isfinite(self.velocity_unit) and self.velocity_unit > 0):
            raise ValueError(f"velocity_unit must be a positive rate [rad/s] or None, got {self.velocity_unit!r}")
        for name in ("steer_noise", "wheel_noise", "rate_noise"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"{name} must be a finite std >= 0, got {value!r}")
        offset = tuple(float(v) for v in self.steer_offset)
        if len(offset) != 4 or not all(math.isfinite(v) for v in offset):
            raise ValueError(f"steer_offset must be 4 finite angles [rad] (FL, FR, RL, RR), got {self.steer_offset!r}")
        object.__setattr__(self, "steer_offset", offset)

    @classmethod
    def ideal(cls) -> SensorConfig:
        """No quantisation, no noise."""
        return cls(ticks_per_turn=None, velocity_unit=None)


class Encoders:
    """Turns the simulator's joint values into sensor readings (one instance per simulation run)."""

    def __init__(self, config: SensorConfig) -> None:
        self.config = config
        self._tick = None if config.ticks_per_turn is None else 2.0 * math.pi / config.ticks_per_turn
        self._offset = np.asarray(config.steer_offset, dtype=float)
        self._rng = np.random.default_rng(config.seed)

    def reset(self) -> None:
        """Restart the noise sequence (a reset simulation repeats its readings)."""
        self._rng = np.random.default_rng(self.config.seed)

    @staticmethod
    def _quantise(values: np.ndarray, step: float | None) -> np.ndarray:
        return values if step is None else np.round(values / step) * step

    def read(
        self, steer: np.ndarray, wheel_angle: np.ndarray, wheel_rate: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(steer [rad], cumulative wheel angle [rad], wheel rate [rad/s]) as the servos report them."""
        cfg = self.config
        steer_read = steer + self._offset
        wheel_read = np.array(wheel_angle, dtype=float)
        rate_read = np.array(wheel_rate, dtype=float)
        if cfg.steer_noise > 0:
            steer_read = steer_read + self._rng.normal(0.0, cfg.steer_noise, 4)
        if cfg.wheel_noise > 0:
            wheel_read = wheel_read + self._rng.normal(0.0, cfg.wheel_noise, 4)
        if cfg.rate_noise > 0:
            rate_read = rate_read + self._rng.normal(0.0, cfg.rate_noise, 4)
        return (
            self._quantise(steer_read, self._tick),
            self._quantise(wheel_read, self._tick),
            self._quantise(rate_read, cfg.velocity_unit),
        )
