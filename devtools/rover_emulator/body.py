"""The fake rover's body: the Archimede's dimensions and servo speed, from ROVER_MODEL.md §1.

Written down here from the spec, not taken from the project's kinematics package: that package
is the code the emulator tests, so a wrong number there must show up as a difference between
what the app believes and what the emulated rover does, not be copied into both.
tests/rover_link/test_emulator_contract.py checks that the two agree.

Body frame REP-103 (x forward, y left), wheel order FL, FR, RL, RR, metres and radians.
"""

from __future__ import annotations

import dataclasses

import numpy as np

#: Front to rear wheel centres [m] (the paper's table).
WHEELBASE = 0.720
#: Left to right wheel centres [m] (the paper's table).
TRACK = 0.443
#: Wheel radius [m] per wheel set: setup A low grousers (0.170 m), setup B high (0.186 m).
WHEEL_RADIUS = {"low_grousers": 0.085, "high_grousers": 0.093}
#: Steering range of FL and RR [rad], -92.00 deg .. +33.66 deg (the authors' code); FR and RL
#: have the mirror image.
STEER_RANGE_FL_RR = (-1.6057029, 0.5875145)
#: XM430-W350 no-load speed at 12 V [rad/s]: how fast a steering servo slews.
SERVO_SPEED = 4.8


@dataclasses.dataclass(frozen=True)
class Body:
    """Where the wheels are and how far they steer.

    wheel_positions: (4, 2) contact centres in the body frame [m].
    wheel_radius: [m].
    steer_limits: (4, 2) per-wheel [low, high] steering angle [rad], CCW positive from +x.
    """

    wheel_positions: np.ndarray
    wheel_radius: float
    steer_limits: np.ndarray

    @classmethod
    def archimede(cls, wheel_set: str = "low_grousers") -> Body:
        """The paper's rover with one of its two wheel sets ("low_grousers", "high_grousers")."""
        if wheel_set not in WHEEL_RADIUS:
            raise ValueError(f"wheel_set must be one of {sorted(WHEEL_RADIUS)}, got {wheel_set!r}")
        lx, ly = WHEELBASE / 2.0, TRACK / 2.0
        low, high = STEER_RANGE_FL_RR
        return cls(
            wheel_positions=np.array([[lx, ly], [lx, -ly], [-lx, ly], [-lx, -ly]]),
            wheel_radius=WHEEL_RADIUS[wheel_set],
            steer_limits=np.array([[low, high], [-high, -low], [-high, -low], [low, high]]),
        )
