"""The control loop: operator command -> drive mode -> kinematics.PhaseController ->
backend, and telemetry -> least-squares odometry -> RoverState, at a fixed rate on one thread.

ControlLoop (loop.py) is the façade and implements app.port.ControlPort; each of its jobs is a
module:
- inputs: what the operator asks for (mode, policy, speed limits, drive request, reset) and the
  checks of those inputs;
- mailbox: the e-stop release and the arm, queued to the loop thread and awaited with a deadline
  (REQUEST_DEADLINE);
- schedule: the tick clock (lateness, skipped ticks) and the drive request's watchdog;
- safety: the e-stop latch with its generation counter, the send lock, arming, faults and the
  safe state they lead to;
- estimator: telemetry -> odometry, truth, distance travelled and traces;
- publishing: the published copy of each tick, RoverState, tick hooks and listeners;
- diagnostics: tick timing statistics.

Conventions: REP-103, wheel order FL, FR, RL, RR, SI units and radians; times are
time.monotonic() [s] unless named otherwise.
"""

from backend.interface import ArmRefused

from .inputs import MAX_DRIVE_DURATION, UnreachableMode, twist_from_icr
from .loop import ControlLoop
from .safety import EStopLatched, UnknownEStop

__all__ = [
    "MAX_DRIVE_DURATION",
    "ArmRefused",
    "ControlLoop",
    "EStopLatched",
    "UnknownEStop",
    "UnreachableMode",
    "twist_from_icr",
]
