"""Server settings: one pydantic-settings class, read from CLI flags, ARCHIMEDE_* variables and
an optional TOML file (in that order of precedence). Validators refuse unsafe configurations.

Units are in the field names or descriptions: seconds [s], hertz [Hz], m/s, rad/s, rad.
"""

from __future__ import annotations

import ipaddress
import os
from pathlib import Path
from typing import Annotated, Literal

from pydantic import Field, SecretStr, field_validator, model_validator
from pydantic_settings import BaseSettings, NoDecode, SettingsConfigDict, TomlConfigSettingsSource

from app.guard import normalize_host, normalize_origin
from kinematics import DRIVE_MODES, POLICIES

#: Hard bounds on any twist the API accepts; the configured speed limits sit below these.
API_MAX_LINEAR_SPEED = 1.0  # [m/s]
API_MAX_YAW_RATE = 3.0  # [rad/s]
#: A token shorter than this is too easy to guess to guard motion.
MIN_TOKEN_LENGTH = 8


def is_loopback(host: str) -> bool:
    """True for 127.0.0.0/8, ::1 and "localhost"; any other name counts as off-loopback."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


class Settings(BaseSettings):
    """Everything `archimede serve` needs. Environment variables use the prefix ARCHIMEDE_."""

    model_config = SettingsConfigDict(env_prefix="ARCHIMEDE_", extra="forbid", validate_default=True)

    host: str = Field("127.0.0.1", description="Address to bind; off-loopback needs a token")
    port: int = Field(8000, ge=0, le=65535, description="TCP port to bind; 0 picks a free one")
    token: SecretStr | None = Field(
        None, description=f"Bearer token that guards driving (at least {MIN_TOKEN_LENGTH} characters)"
    )
    config_file: Path | None = Field(None, description="TOML file with more settings; env and flags override it")
    allowed_hosts: Annotated[list[str], NoDecode] = Field(
        default_factory=list,
        description=(
            "More Host names the server answers to, besides 127.0.0.1, localhost and [::1] with the bound "
            "port and the bound host: 'name' (with the bound port, or none as a reverse proxy sends it) or "
            "'name:port'; no wildcards. ARCHIMEDE_ALLOWED_HOSTS takes them comma-separated"
        ),
    )
    allowed_origins: Annotated[list[str], NoDecode] = Field(
        default_factory=list,
        description=(
            "More page origins ('http://host[:port]' or 'https://host[:port]') that may open the WebSockets "
            "and send requests that change things; the server's own origins (any allowed host, http or "
            "https) need no entry. ARCHIMEDE_ALLOWED_ORIGINS takes them comma-separated"
        ),
    )

    backend: Literal["sim", "rover"] = Field("sim", description="Which rover to drive")
    wheel_set: Literal["low_grousers", "high_grousers"] | None = Field(
        None, description="Archimede wheel set; default: the soil's setup (B: high grousers), else low grousers"
    )
    terrain: Literal["flat", "incline", "heightfield"] = Field("flat", description="Simulated terrain (backend=sim)")
    slope_deg: float = Field(0.0, ge=0.0, le=30.0, description="Incline slope [deg] (terrain=incline)")
    slope_heading_deg: float = Field(0.0, ge=-180.0, le=180.0, description="Uphill direction [deg], CCW from +x")
    soil: Literal["hard", "A", "B", "tephra", "eac1a"] = Field(
        "hard", description="Simulated ground: hard, the paper's setup A (tephra, low grousers) or B (EAC-1A, high grousers)"
    )
    seed: int = Field(0, ge=0, description="Seed of the rough heightfield and the soil variation")
    mode: str = Field("symmetric_ackermann", description="Drive mode at start (kinematics.DRIVE_MODES)")
    policy: str = Field("paper", description="ICR projection policy at start (kinematics.POLICIES)")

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
    linear_accel: float = Field(1.0, gt=0.0, le=10.0, description="Ramp limit on the body speed [m/s^2]")
    yaw_accel: float = Field(3.0, gt=0.0, le=30.0, description="Ramp limit on the yaw rate [rad/s^2]")
    steer_tolerance: float = Field(
        0.03, gt=0.0, le=0.2, description="Re-steer is done when every wheel is this close to its goal [rad]"
    )
    confirm_s: float = Field(0.1, ge=0.0, le=2.0, description="Steering must stay settled this long before driving [s]")
    stopped_wheel_rate: float = Field(
        0.05, gt=0.0, le=1.0, description="Wheels slower than this count as stopped [rad/s]"
    )
    creep_speed: float = Field(
        0.05,
        gt=0.0,
        le=0.2,
        description="Re-steer creep of a rover that steers itself from the body twist (the real rover's "
        "cmd_vel): fastest wheel speed over the ground while its wheels turn [m/s]",
    )

    trace_capacity: int = Field(20000, ge=100, le=1_000_000, description="Samples kept per trace (ring buffer)")
    trace_rate_hz: float = Field(20.0, gt=0.0, le=100.0, description="Trace sampling rate while moving [Hz]")

    rover_url: str | None = Field(None, description="rosbridge WebSocket URL of the real rover (backend=rover)")
    rover_config: Path | None = Field(None, description="rover_link configuration file (backend=rover)")
    shadow_sim: bool = Field(False, description="Run the simulation alongside the real rover for comparison")

    recordings_dir: Path = Field(
        Path("recordings"),
        description="Directory of the session recordings (MCAP); a relative path is from the working directory",
    )

    @classmethod
    def settings_customise_sources(cls, settings_cls, init_settings, env_settings, dotenv_settings, file_secret_settings):
        # The config file is named by a flag or a variable, so it is read after those are known.
        config_file = init_settings.init_kwargs.get("config_file") or os.environ.get("ARCHIMEDE_CONFIG_FILE")
        sources = [init_settings, env_settings]
        if config_file:
            path = Path(config_file)
            if not path.is_file():
                raise ValueError(f"config file {str(path)!r} does not exist; pass an existing TOML file")
            sources.append(TomlConfigSettingsSource(settings_cls, toml_file=path))
        return tuple(sources)

    @field_validator("allowed_hosts", "allowed_origins", mode="before")
    @classmethod
    def _comma_separated(cls, value: object) -> object:
        return [part for part in value.split(",") if part.strip()] if isinstance(value, str) else value

    @field_validator("allowed_hosts")
    @classmethod
    def _valid_hosts(cls, value: list[str]) -> list[str]:
        return list(dict.fromkeys(normalize_host(entry) for entry in value))

    @field_validator("allowed_origins")
    @classmethod
    def _valid_origins(cls, value: list[str]) -> list[str]:
        return list(dict.fromkeys(normalize_origin(entry) for entry in value))

    @field_validator("mode")
    @classmethod
    def _known_mode(cls, value: str) -> str:
        if value not in DRIVE_MODES:
            raise ValueError(f"unknown drive mode {value!r}; expected one of {', '.join(DRIVE_MODES)}")
        return value

    @field_validator("policy")
    @classmethod
    def _known_policy(cls, value: str) -> str:
        if value not in POLICIES:
            raise ValueError(f"unknown projection policy {value!r}; expected one of {', '.join(POLICIES)}")
        return value

    @field_validator("token")
    @classmethod
    def _strong_token(cls, value: SecretStr | None) -> SecretStr | None:
        if value is not None and len(value.get_secret_value()) < MIN_TOKEN_LENGTH:
            raise ValueError(f"token must have at least {MIN_TOKEN_LENGTH} characters; choose a longer one")
        return value

    @model_validator(mode="after")
    def _wheel_set_of_the_setup(self) -> "Settings":
        fixed = {"A": "low_grousers", "B": "high_grousers"}.get(self.soil)
        if self.wheel_set is None:
            self.wheel_set = fixed or "low_grousers"
        elif fixed is not None and self.wheel_set != fixed:
            raise ValueError(
                f"soil {self.soil!r} is the paper's setup with {fixed}; drop wheel_set or use soil tephra/eac1a"
            )
        return self

    @model_validator(mode="after")
    def _safe(self) -> "Settings":
        if not is_loopback(self.host) and self.token is None:
            raise ValueError(
                f"refusing to bind {self.host!r} (not loopback) without a token: "
                "pass --token or set ARCHIMEDE_TOKEN, or bind 127.0.0.1"
            )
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

    @property
    def token_value(self) -> str | None:
        return None if self.token is None else self.token.get_secret_value()

    def public_url(self, port: int | None = None) -> str:
        """The URL a person opens (the bound port when `port` is given)."""
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"http://{host}:{self.port if port is None else port}/"
