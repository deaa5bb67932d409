"""The control loop's configuration: one ControlConfig and one TraceConfig, each default declared
once. app.settings nests both as its `control` and `traces` groups (with the CLI flags, the
environment and the TOML file); the loop reads nothing else.

Units are in the field names or descriptions (README: Conventions).
"""

from __future__ import annotations

from typing import Annotated

from pydantic import AfterValidator, BaseModel, ConfigDict, Field, model_validator

from kinematics import DRIVE_MODES, POLICIES, ControllerConfig, check_mode, check_policy
from kinematics.preview import MAX_HORIZON as MAX_PREVIEW_HORIZON

#: Hard bounds on any twist the API accepts; the configured speed limits sit below these.
API_MAX_LINEAR_SPEED = 1.0  # [m/s]
API_MAX_YAW_RATE = 3.0  # [rad/s]

# The phase controller's own defaults (kinematics.ControllerConfig), so they are written once.
_PHASES = ControllerConfig()


class _Config(BaseModel):
    model_config = ConfigDict(extra="forbid", validate_default=True)


class ControlConfig(_Config):
    """The control loop: drive mode and policy at start, rates, timeouts, the operator's speed
    limits and the phase controller's ramps and thresholds (kinematics.ControllerConfig)."""

    mode: Annotated[str, AfterValidator(check_mode)] = Field(
        "symmetric_ackermann", description=f"Drive mode at start: one of {', '.join(DRIVE_MODES)}"
    )
    policy: Annotated[str, AfterValidator(check_policy)] = Field(
        "paper", description=f"ICR projection policy at start: one of {', '.join(POLICIES)}"
    )

    control_rate_hz: float = Field(100.0, ge=50.0, le=400.0, description="Control-loop rate [Hz]")
    state_rate_hz: float = Field(30.0, ge=20.0, le=60.0, description="WebSocket state stream rate [Hz]")
    scene_rate_hz: float = Field(30.0, ge=5.0, le=60.0, description="viser scene update rate [Hz]")
    watchdog_s: float = Field(0.3, gt=0.05, le=1.0, description="Drive input older than this decelerates to zero [s]")
    lease_timeout_s: float = Field(1.0, gt=0.1, le=10.0, description="The control lease ends after this silence [s]")
    telemetry_timeout_s: float = Field(
        0.5, gt=0.02, le=5.0, description="Telemetry older than this is a link fault [s]"
    )

    max_linear_speed: float = Field(
        0.4, gt=0.0, le=API_MAX_LINEAR_SPEED, description="Operator linear speed limit at start [m/s]"
    )
    max_yaw_rate: float = Field(1.0, gt=0.0, le=API_MAX_YAW_RATE, description="Operator yaw-rate limit at start [rad/s]")
    linear_accel: float = Field(_PHASES.linear_accel, gt=0.0, le=10.0, description="Ramp limit on the body speed [m/s^2]")
    yaw_accel: float = Field(_PHASES.yaw_accel, gt=0.0, le=30.0, description="Ramp limit on the yaw rate [rad/s^2]")
    steer_tolerance: float = Field(
        _PHASES.steer_tolerance, gt=0.0, le=0.2,
        description="Re-steer is done when every wheel is this close to its goal [rad]",
    )
    confirm_s: float = Field(
        _PHASES.confirm_time, ge=0.0, le=2.0, description="Steering must stay settled this long before driving [s]"
    )
    stopped_wheel_rate: float = Field(
        _PHASES.stopped_wheel_rate, gt=0.0, le=1.0, description="Wheels slower than this count as stopped [rad/s]"
    )
    creep_speed: float = Field(
        _PHASES.creep_speed,
        gt=0.0,
        le=0.2,
        description="Re-steer creep of a rover that steers itself from the body twist (the real rover's "
        "cmd_vel): fastest wheel speed over the ground while its wheels turn [m/s]",
    )

    preview_horizon_s: float = Field(
        3.0, gt=0.0, le=MAX_PREVIEW_HORIZON, description="How far ahead the motion preview looks [s]"
    )

    @model_validator(mode="after")
    def _consistent_timing(self) -> ControlConfig:
        if self.watchdog_s >= self.lease_timeout_s:
            raise ValueError(
                f"watchdog_s ({self.watchdog_s} s) must be shorter than lease_timeout_s ({self.lease_timeout_s} s)"
            )
        if self.telemetry_timeout_s <= 1.0 / self.control_rate_hz:
            raise ValueError(
                f"telemetry_timeout_s ({self.telemetry_timeout_s} s) must exceed one control period "
                f"({1.0 / self.control_rate_hz:.4f} s)"
            )
        return self

    def controller_config(self) -> ControllerConfig:
        """The phase controller's ramps and thresholds, in kinematics' names and units."""
        return ControllerConfig(
            linear_accel=self.linear_accel,
            yaw_accel=self.yaw_accel,
            steer_tolerance=self.steer_tolerance,
            confirm_time=self.confirm_s,
            stopped_wheel_rate=self.stopped_wheel_rate,
            creep_speed=self.creep_speed,
        )


class TraceConfig(_Config):
    """The traces of the path driven (truth and odometry), kept by the control loop."""

    trace_capacity: int = Field(20000, ge=100, le=1_000_000, description="Samples kept per trace (ring buffer)")
    trace_rate_hz: float = Field(20.0, gt=0.0, le=100.0, description="Trace sampling rate while moving [Hz]")
