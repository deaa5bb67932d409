"""The one interface every rover backend implements (PyBullet simulation, real rover link).

Conventions: REP-103 body frame (x forward, y left, z up), wheel order FL, FR, RL, RR,
SI units and radians. Times are seconds. The app drives any backend through this
interface alone and never asks which one it has.

Threading: `send`, `latest`, `status`, `health`, `reset`, `stop`, `estop`, `release_estop`, `arm`,
`disarm` may be called from any thread; a backend queues requests that touch hardware (or the
physics client) and applies them in the loop that owns it.
"""

from __future__ import annotations

import abc
import dataclasses
import enum
import math
from collections.abc import Mapping
from typing import Any

import numpy as np
import numpy.typing as npt

from kinematics.pose import checked_pose

WHEEL_NAMES: tuple[str, str, str, str] = ("fl", "fr", "rl", "rr")


class ArmRefused(RuntimeError):
    """Backend.arm() cannot arm now; the message says why and what to do (e.g. the link is not
    connected, or the backend's e-stop is latched)."""


def _as_four(name: str, values: Any) -> npt.NDArray[np.float64]:
    array = np.asarray(values, dtype=float).reshape(-1)
    if array.shape != (4,):
        raise ValueError(f"{name} must have 4 values (FL, FR, RL, RR), got shape {np.shape(values)}")
    return array


@dataclasses.dataclass(frozen=True)
class WheelCommand:
    """What the control loop asks of the rover for one tick.

    steer: (4,) steering goals [rad], CCW positive from +x, inside each wheel's limits.
    wheel_speed: (4,) drive-wheel speed goals [rad/s], positive rolls along the steer angle.
    twist: (3,) the body twist these goals realise, [vx m/s, vy m/s, wz rad/s]; backends that
        take a body command (the real rover's cmd_vel, SteeringCommand.BODY_TWIST) send this
        instead of the joint goals. For such a backend a re-steer carries a creep-speed twist
        about the new ICR here (the wheel goals are then that creep, not zeros).
    mode: the drive mode (kinematics.DRIVE_MODES key) the goals above belong to: during the
        deceleration before a mode switch it is still the old mode; it becomes the new one
        with the first goals solved in it. None when the goals belong to no mode.
    stamp: time.monotonic() when the command was made [s]; backends refuse stale commands.
    """

    steer: npt.NDArray[np.float64]
    wheel_speed: npt.NDArray[np.float64]
    twist: npt.NDArray[np.float64]
    mode: str | None
    stamp: float

    def __post_init__(self) -> None:
        object.__setattr__(self, "steer", _as_four("steer", self.steer))
        object.__setattr__(self, "wheel_speed", _as_four("wheel_speed", self.wheel_speed))
        twist = np.asarray(self.twist, dtype=float).reshape(-1)
        if twist.shape != (3,):
            raise ValueError(f"twist must be [vx, vy, wz], got shape {np.shape(self.twist)}")
        object.__setattr__(self, "twist", twist)

    @property
    def is_finite(self) -> bool:
        return bool(
            np.all(np.isfinite(self.steer))
            and np.all(np.isfinite(self.wheel_speed))
            and np.all(np.isfinite(self.twist))
            and math.isfinite(self.stamp)
        )

    @classmethod
    def stop(cls, steer: Any, stamp: float, mode: str | None = None) -> WheelCommand:
        """Zero wheel speeds, steering held where it is."""
        return cls(steer=steer, wheel_speed=np.zeros(4), twist=np.zeros(3), mode=mode, stamp=stamp)


@dataclasses.dataclass(frozen=True)
class Pose3D:
    """A pose in the world frame: position [m], roll/pitch/yaw [rad] (ZYX, REP-103)."""

    x: float
    y: float
    z: float
    roll: float
    pitch: float
    yaw: float

    def as_array(self) -> npt.NDArray[np.float64]:
        return np.array([self.x, self.y, self.z, self.roll, self.pitch, self.yaw])

    def as_tuple(self) -> tuple[float, float, float, float, float, float]:
        return (self.x, self.y, self.z, self.roll, self.pitch, self.yaw)


@dataclasses.dataclass(frozen=True)
class Telemetry:
    """What the rover measured, as a real rover measures it.

    stamp: backend clock [s] (simulation time for the simulator, the rover's header stamp for
        the link); received: time.monotonic() when the app-side got it [s].
    steer: (4,) measured steering angles [rad]; wheel_angle: (4,) cumulative drive-wheel angles
        from the encoders [rad]; wheel_rate: (4,) drive-wheel rates [rad/s].
    truth_pose / truth_twist: ground truth where known (simulation, motion capture), else None;
        truth_twist is [vx, vy, vz, wx, wy, wz] in the body frame [m/s, rad/s].
    rover_odometry: the rover's own odometry (x, y, yaw) where it publishes one, else None.
    """

    stamp: float
    received: float
    steer: npt.NDArray[np.float64]
    wheel_angle: npt.NDArray[np.float64]
    wheel_rate: npt.NDArray[np.float64]
    truth_pose: Pose3D | None = None
    truth_twist: npt.NDArray[np.float64] | None = None
    rover_odometry: tuple[float, float, float] | None = None


class SteeringCommand(str, enum.Enum):
    """How a backend's rover takes its steering (BackendStatus.steering).

    JOINT_GOALS: the backend applies WheelCommand.steer and wheel_speed joint by joint (the
        simulator; the real rover's servo goal topic cmd_vel_motors). Zero wheel speeds with
        new steering goals turn the wheels on the spot.
    BODY_TWIST: the backend sends WheelCommand.twist and the rover's own kinematics node turns
        it into steering (the Archimede's /Archimede/cmd_vel). That node steers only while a
        non-zero twist arrives and homes the steering to 0 on a zero twist in every mode but
        in-place, so the app re-steers such a rover with a creep-speed twist instead of zeros.
    """

    JOINT_GOALS = "joint_goals"
    BODY_TWIST = "body_twist"


class LinkState(str, enum.Enum):
    """Connection state of a backend, shown in the API and the UI."""

    DISCONNECTED = "DISCONNECTED"
    CONNECTING = "CONNECTING"
    CONNECTED = "CONNECTED"
    STALE = "STALE"
    LOST = "LOST"


@dataclasses.dataclass(frozen=True)
class TerrainInfo:
    """The ground a backend's rover is on, as plain data (backend sits below description, so it
    cannot hold a description.terrain object; description.terrain fills this in from its own
    describe() and rebuilds a terrain from it, see description.terrain.terrain_info).

    kind: "flat" | "incline" | "heightfield" (description.terrain's kinds; others may appear and
        are drawn as level ground). parameters: the rest of that terrain's describe(), in its
        order, e.g. (("slope_deg", 10.0), ("heading_deg", 0.0)); names carry their units.
    """

    kind: str
    parameters: tuple[tuple[str, Any], ...] = ()

    @classmethod
    def from_description(cls, description: Mapping[str, Any]) -> TerrainInfo:
        """From a terrain's describe() dict ({"kind": ..., **parameters}); ValueError without a kind."""
        kind = description.get("kind")
        if not isinstance(kind, str):
            raise ValueError(f"a terrain description needs a str kind, got {kind!r}")
        return cls(kind, tuple((str(k), v) for k, v in description.items() if k != "kind"))

    def get(self, name: str, default: Any = None) -> Any:
        """One parameter by name (e.g. "slope_deg"), or default."""
        return next((value for key, value in self.parameters if key == name), default)

    def as_description(self) -> dict[str, Any]:
        """The terrain's describe() dict again: {"kind": kind, **parameters}."""
        return {"kind": self.kind, **dict(self.parameters)}


@dataclasses.dataclass(frozen=True)
class ShadowReport:
    """The shadow simulation a shadowed backend runs beside the real rover (app.backends).

    healthy / message: the shadow's own health (it never gates motion); pose: its base_link
    pose in the world frame (Pose3D: x, y, z [m], roll, pitch, yaw [rad]) or None before its
    first telemetry (a diverged simulation may report non-finite values; the published form
    has null for them, and backend.report reads such a pose back as None); soil: the soil it
    simulates, or None.
    """

    healthy: bool
    message: str = ""
    pose: Pose3D | None = None
    soil: str | None = None


@dataclasses.dataclass(frozen=True)
class BackendHealth:
    """What the control loop needs on every tick (Backend.health()). `healthy` False means the
    app must stop and say `message`; telemetry_age [s] is the age of the newest telemetry;
    link_delay [s]: the one-way delay of commands to the rover and of its telemetry back, where
    known (a delayed link, a measured round trip halved); None: none known (take it as 0)."""

    name: str
    link: LinkState
    healthy: bool
    armed: bool
    requires_arming: bool
    message: str = ""
    telemetry_age: float | None = None
    steering: SteeringCommand = SteeringCommand.JOINT_GOALS
    link_delay: float | None = None


@dataclasses.dataclass(frozen=True)
class BackendStatus(BackendHealth):
    """The full report (Backend.status()): the health plus the facts the app reads, typed, and
    the operator's diagnostics.

    terrain: the ground the rover is on, where the backend knows it (the simulation), else None.
    soil: the simulated soil's name, else None. shadow: a shadowed backend's shadow simulation,
        else None.
    diagnostics: free-form counters and notes for the operator to read (sim step counters, link
        counters, server statuses), shown in the API's backend.details. Display-only: the app
        never parses it; anything it needs to read is a typed field above. Read-only: a backend
        may hand the same mapping to several callers.
    """

    terrain: TerrainInfo | None = None
    soil: str | None = None
    shadow: ShadowReport | None = None
    diagnostics: Mapping[str, Any] = dataclasses.field(default_factory=dict)

    @classmethod
    def from_health(cls, health: BackendHealth, **facts: Any) -> BackendStatus:
        """A full status with `health`'s fields and the given facts (terrain=, soil=, shadow=,
        diagnostics=)."""
        return cls(
            health.name, health.link, health.healthy, health.armed, health.requires_arming, health.message,
            health.telemetry_age, health.steering, health.link_delay, **facts,
        )


class Backend(abc.ABC):
    """A rover the app can drive: the PyBullet simulation or the real rover link."""

    name: str = "backend"

    @abc.abstractmethod
    def start(self) -> None:
        """Start the backend's own thread or connection. Idempotent."""

    @abc.abstractmethod
    def send(self, command: WheelCommand) -> None:
        """Hand over the latest command. Non-finite or stale commands mean stop."""

    @abc.abstractmethod
    def latest(self) -> Telemetry | None:
        """The newest telemetry, or None before the first one."""

    @abc.abstractmethod
    def status(self) -> BackendStatus:
        """The full report: health, link state, typed facts and diagnostics (at the state
        stream's rate; the control tick reads health())."""

    def health(self) -> BackendHealth:
        """Health and link state only, cheap enough for every control tick. Default: status()
        (a BackendStatus is a BackendHealth); backends whose status builds diagnostics override it."""
        return self.status()

    def check_reset_pose(self, pose: tuple[float, float, float] | None) -> tuple[float, float, float] | None:
        """The pose a reset() to `pose` takes, as floats (None: the start), or ValueError naming
        what is wrong, so a caller can refuse a bad pose before it queues the reset. Default:
        three finite numbers (kinematics.pose.checked_pose); a backend with a terrain bounds
        x and y by its extent."""
        return checked_pose(pose)

    @abc.abstractmethod
    def reset(self, pose: tuple[float, float, float] | None = None) -> None:
        """Put the rover back at pose (x [m], y [m], yaw [rad]) or its start, stopped."""

    def stop(self) -> None:
        """Stop the wheels now, without latching. Default: a zero command at the measured steer."""
        import time

        telemetry = self.latest()
        steer = telemetry.steer if telemetry is not None else np.zeros(4)
        self.send(WheelCommand.stop(steer, time.monotonic()))

    def estop(self) -> None:
        """Emergency stop: stop the wheels now and latch, where the backend has a latch of its
        own, until release_estop(). Default: stop() (the app's control loop keeps its own latch
        and sends zero wheel goals while it is set). A backend with a hardware or topic e-stop
        latches it here and may disarm, so motion afterwards needs arm() again."""
        self.stop()

    def release_estop(self) -> None:
        """Clear the latch estop() set (default: nothing to clear). Does not arm and does not
        move the wheels; the app decides when motion resumes."""

    def arm(self) -> None:
        """Allow motion (backends that need an explicit arm after connecting). Raises
        ArmRefused (or another RuntimeError) naming the reason when it cannot arm now."""

    def disarm(self) -> None:
        """Refuse motion until armed again."""

    @abc.abstractmethod
    def close(self) -> None:
        """Stop the wheels and release everything. Idempotent."""
