"""Server settings, grouped by concern: one pydantic-settings class `Settings` of nested models
(server, control, traces, rover, sim, link, recording, foxglove), read from CLI flags, ARCHIMEDE_*
variables and an optional TOML file, in that order of precedence. Validators refuse unsafe
configurations.

Every field has one name, unique across the groups, that it goes by outside Python: the
variable ARCHIMEDE_<NAME> (ARCHIMEDE_PORT), a top-level key of the TOML file (`port = 9001`, the
flat format the server has always read) or a key of its group's table (`[server]` then
`port = 9001`), and a keyword of `Settings(port=...)` (as well as `Settings(server={...})`). A
field marked with `Flag` is an option of `archimede serve`: app.cli builds the options from these
models (type, choices, default and help), so nothing here is repeated there.

Units are in the field names or descriptions: seconds [s], hertz [Hz], m/s, rad/s, rad, deg.
"""

from __future__ import annotations

import dataclasses
import ipaddress
import os
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import (
    AfterValidator,
    BaseModel,
    ConfigDict,
    Field,
    SecretStr,
    field_validator,
    model_validator,
)
from pydantic.fields import FieldInfo
from pydantic_settings import (
    BaseSettings,
    PydanticBaseSettingsSource,
    SettingsConfigDict,
    TomlConfigSettingsSource,
)

from app.guard import normalize_host, normalize_origin
from backend.delay import MAX_DELAY as MAX_LINK_DELAY
from control.config import ControlConfig, TraceConfig
from description.robot import WHEEL_SETS
from description.terrain import TERRAIN_KINDS
from sim.soil_file import load_soil_file
from sim.soils import GROUNDS, SETUPS

#: A token shorter than this is too easy to guess to guard motion.
MIN_TOKEN_LENGTH = 8
#: Prefix of the environment variables, one per field: ARCHIMEDE_<FIELD NAME>.
ENV_PREFIX = "ARCHIMEDE_"

#: What can be driven: the PyBullet simulation or the real rover through rover_link.
BackendName = Literal["sim", "rover"]
#: The Archimede wheel sets (description.robot has one URDF per set).
WheelSetName = Literal[WHEEL_SETS]  # type: ignore[valid-type]
#: The simulated terrains (description.terrain) and grounds: soils and the paper's setups (sim.soils).
TerrainName = Literal[TERRAIN_KINDS]  # type: ignore[valid-type]
GroundName = Literal[GROUNDS]  # type: ignore[valid-type]
#: The wheel set the paper's setups were run with; any other soil takes either.
SETUP_WHEEL_SET = {setup: wheel_set for setup, (_soil, wheel_set) in SETUPS.items()}


@dataclasses.dataclass(frozen=True)
class Flag:
    """Marks a settings field as an option of `archimede serve`: the option's name ("--slope"),
    and its metavar in the help when argparse's (the field name upper-cased) would not say it."""

    name: str
    metavar: str | None = None


def is_loopback(host: str) -> bool:
    """True for 127.0.0.0/8, ::1 and "localhost"; any other name counts as off-loopback."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


class _Group(BaseModel):
    model_config = ConfigDict(extra="forbid", validate_default=True)


class ServerSettings(_Group):
    """Where the server listens and whom it serves."""

    host: Annotated[str, Flag("--host")] = Field("127.0.0.1", description="Address to bind; off-loopback needs a token")
    port: Annotated[int, Flag("--port")] = Field(
        8000, ge=0, le=65535, description="TCP port to bind; 0 picks a free one"
    )
    token: Annotated[SecretStr | None, Flag("--token")] = Field(
        None, description=f"Bearer token that guards driving, at least {MIN_TOKEN_LENGTH} characters"
    )
    allowed_hosts: Annotated[list[str], Flag("--allowed-host", "HOST[:PORT]")] = Field(
        default_factory=list,
        description=(
            "More Host names the server answers to, besides 127.0.0.1, localhost and [::1] with the bound "
            "port and the bound host (--host): 'name' (with the bound port, or none as a reverse proxy sends "
            "it) or 'name:port'; no wildcards"
        ),
    )
    allowed_origins: Annotated[list[str], Flag("--allowed-origin", "SCHEME://HOST[:PORT]")] = Field(
        default_factory=list,
        description=(
            "More web page origins ('http://host[:port]' or 'https://host[:port]') that may open the WebSockets "
            "and send requests that change things; the server's own origins (any allowed host, http or "
            "https) need no entry"
        ),
    )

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

    @field_validator("token")
    @classmethod
    def _strong_token(cls, value: SecretStr | None) -> SecretStr | None:
        if value is not None and len(value.get_secret_value()) < MIN_TOKEN_LENGTH:
            raise ValueError(f"token must have at least {MIN_TOKEN_LENGTH} characters; choose a longer one")
        return value

    @model_validator(mode="after")
    def _token_off_loopback(self) -> ServerSettings:
        if not is_loopback(self.host) and self.token is None:
            raise ValueError(
                f"refusing to bind {self.host!r} (not loopback) without a token: "
                "pass --token or set ARCHIMEDE_TOKEN, or bind 127.0.0.1"
            )
        return self

    @property
    def token_value(self) -> str | None:
        return None if self.token is None else self.token.get_secret_value()

    nice: Annotated[int, Flag("--nice")] = Field(
        -10, ge=-20, le=19,
        description="Niceness the server asks for at start, so the control loop does not wait for other "
        "programs' CPU (app.priority); lowering it needs root or CAP_SYS_NICE, else the server keeps its own",
    )

    def public_url(self, port: int | None = None) -> str:
        """The URL a person opens (the bound port when `port` is given)."""
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"http://{host}:{self.port if port is None else port}/"


class RoverSettings(_Group):
    """What is driven: the backend, the wheels it has, and a simulation in its shadow."""

    backend: Annotated[BackendName, Flag("--backend")] = Field("sim", description="Which rover to drive")
    wheel_set: Annotated[WheelSetName | None, Flag("--wheel-set")] = Field(
        None, description="Archimede wheel set; default: the soil's setup (B: high grousers), else low grousers"
    )
    shadow_sim: Annotated[bool, Flag("--shadow-sim")] = Field(
        False, description="Run the simulation alongside the real rover for comparison"
    )


def _readable_soil_file(path: Path | None) -> Path | None:
    """The soil file, read once here so that a bad one refuses the start naming its field."""
    if path is not None:
        load_soil_file(path)
    return path


class SimSettings(_Group):
    """The simulated world (backend sim, or the shadow simulation)."""

    terrain: Annotated[TerrainName, Flag("--terrain")] = Field(
        "flat", description="Simulated terrain, for backend sim"
    )
    slope_deg: Annotated[float, Flag("--slope")] = Field(
        0.0, ge=0.0, le=30.0, description="Incline slope [deg], for terrain incline"
    )
    slope_heading_deg: float = Field(0.0, ge=-180.0, le=180.0, description="Uphill direction [deg], CCW from +x")
    soil: Annotated[GroundName, Flag("--soil")] = Field(
        "hard",
        description="Simulated ground: hard, tephra, eac1a, or a setup of the paper: A is tephra with low "
        "grousers, B is EAC-1A with high grousers",
    )
    seed: Annotated[int, Flag("--seed")] = Field(
        0, ge=0, description="Seed of the rough heightfield and the soil variation"
    )
    soil_file: Annotated[Path | None, AfterValidator(_readable_soil_file), Flag("--soil-file", "FILE")] = Field(
        None,
        description="Simulated ground from a soil file (TOML, see `archimede soil show tephra`) instead of --soil",
    )
    link_delay_s: Annotated[float, Flag("--link-delay", "SECONDS")] = Field(
        0.0,
        ge=0.0,
        le=MAX_LINK_DELAY,
        description="Delay each way between the app and the simulator, a slow link such as the Moon's (about "
        "1.3 s) [s]; 0: none",
    )

    @model_validator(mode="after")
    def _one_soil(self) -> SimSettings:
        # Both would leave the operator guessing which ground the rover is on.
        if self.soil_file is not None and "soil" in self.model_fields_set:
            raise ValueError("give --soil or --soil-file, not both")
        return self

    def ground(self):
        """What the simulation is given as its soil: the soil file's Soil, else the soil's name."""
        return self.soil if self.soil_file is None else load_soil_file(self.soil_file)


class LinkSettings(_Group):
    """The real rover's link (backend rover)."""

    rover_url: Annotated[str | None, Flag("--rover-url")] = Field(
        None, description="rosbridge WebSocket URL of the real rover, for backend rover"
    )
    rover_config: Annotated[Path | None, Flag("--rover-config")] = Field(
        None, description="rover_link configuration file (TOML or JSON), for backend rover"
    )


class RecordingSettings(_Group):
    """The session recordings."""

    recordings_dir: Annotated[Path, Flag("--recordings")] = Field(
        Path("recordings"),
        description="Directory of the session recordings (MCAP); a relative path is from the working directory",
    )


class FoxgloveSettings(_Group):
    """The live Foxglove WebSocket server (off unless a port is given): the recording's channels
    live, and a /cmd_vel Twist that drives under the web page's rules (app.foxglove)."""

    foxglove_port: Annotated[int | None, Flag("--foxglove-port")] = Field(
        None,
        ge=0,
        le=65535,
        description="TCP port of the Foxglove WebSocket server on the bound host; 0 picks a free one "
        "(announced at start); none: no Foxglove server",
    )
    foxglove_allowed_origins: Annotated[list[str], Flag("--foxglove-allowed-origin", "SCHEME://HOST[:PORT]")] = Field(
        default_factory=list,
        description="More web page origins that may open the Foxglove socket, such as https://app.foxglove.dev "
        "(Foxglove's web app); the allowed_origins entries count too",
    )
    foxglove_rate_hz: float = Field(
        30.0, ge=1.0, le=400.0, description="Rate of the live Foxglove messages, at most the control rate [Hz]"
    )

    @field_validator("foxglove_allowed_origins", mode="before")
    @classmethod
    def _comma_separated(cls, value: object) -> object:
        return [part for part in value.split(",") if part.strip()] if isinstance(value, str) else value

    @field_validator("foxglove_allowed_origins")
    @classmethod
    def _valid_origins(cls, value: list[str]) -> list[str]:
        return list(dict.fromkeys(normalize_origin(entry) for entry in value))


class Settings(BaseSettings):
    """Everything `archimede serve` needs, one nested model per concern. Each field is named
    once outside Python (ARCHIMEDE_<NAME>, a flat TOML key or keyword): see the module doc."""

    model_config = SettingsConfigDict(extra="forbid", validate_default=True)

    config_file: Annotated[Path | None, Flag("--config")] = Field(
        None, description="TOML file with more settings, as flat keys or [group] tables; env and flags override it"
    )
    server: ServerSettings = Field(default_factory=ServerSettings)
    control: ControlConfig = Field(default_factory=ControlConfig)
    traces: TraceConfig = Field(default_factory=TraceConfig)
    rover: RoverSettings = Field(default_factory=RoverSettings)
    sim: SimSettings = Field(default_factory=SimSettings)
    link: LinkSettings = Field(default_factory=LinkSettings)
    recording: RecordingSettings = Field(default_factory=RecordingSettings)
    foxglove: FoxgloveSettings = Field(default_factory=FoxgloveSettings)

    @classmethod
    def settings_customise_sources(cls, settings_cls, init_settings, env_settings, dotenv_settings, file_secret_settings):
        # The config file is named by a flag or a variable, so it is read after those are known.
        config_file = init_settings.init_kwargs.get("config_file") or os.environ.get(f"{ENV_PREFIX}CONFIG_FILE")
        sources: list[PydanticBaseSettingsSource] = [_Nested(settings_cls, init_settings), _FlatEnv(settings_cls)]
        if config_file:
            path = Path(config_file)
            if not path.is_file():
                raise ValueError(f"config file {str(path)!r} does not exist; pass an existing TOML file")
            sources.append(_Nested(settings_cls, TomlConfigSettingsSource(settings_cls, toml_file=path)))
        return tuple(sources)

    @model_validator(mode="after")
    def _link_delay_for_the_simulator(self) -> Settings:
        if self.sim.link_delay_s > 0.0 and self.rover.backend != "sim":
            raise ValueError(
                "link_delay_s delays the link to the simulator; the real rover's delay is measured on its link: "
                "drop --link-delay or use --backend sim"
            )
        return self

    @model_validator(mode="after")
    def _wheel_set_of_the_setup(self) -> Settings:
        fixed = SETUP_WHEEL_SET.get(self.sim.soil)
        if self.rover.wheel_set is None:
            # A copy: a RoverSettings passed in may be shared with other settings.
            self.rover = self.rover.model_copy(update={"wheel_set": fixed or "low_grousers"})
        elif fixed is not None and self.rover.wheel_set != fixed:
            raise ValueError(
                f"soil {self.sim.soil!r} is the paper's setup with {fixed}; drop wheel_set or use soil tephra/eac1a"
            )
        return self


#: The groups of Settings by name, in the order they are declared.
GROUPS: Mapping[str, type[BaseModel]] = {
    name: field.annotation for name, field in Settings.model_fields.items() if name != "config_file"
}
#: Each field's group, by the field's name (names are unique across the groups).
GROUP_OF: Mapping[str, str] = {name: group for group, model in GROUPS.items() for name in model.model_fields}


#: The options of fields declared below app (control.config), which cannot name a Flag.
_LOWER_FLAGS = {"mode": Flag("--mode")}


def flag_of(name: str, field: FieldInfo) -> Flag | None:
    """The `archimede serve` option of the settings field `name`, None if it has none."""
    marked = next((item for item in field.metadata if isinstance(item, Flag)), None)
    return marked if marked is not None else _LOWER_FLAGS.get(name)


def fields() -> Iterator[tuple[str | None, str, FieldInfo]]:
    """(group name or None for a top-level field, field name, field) of every setting, in
    declaration order."""
    yield None, "config_file", Settings.model_fields["config_file"]
    for group, model in GROUPS.items():
        for name, field in model.model_fields.items():
            yield group, name, field


def nest(values: Mapping[str, Any]) -> dict[str, Any]:
    """Settings input with flat field names (`port`, in any case as pydantic-settings matches
    them) moved into their group (`server`); group tables, `config_file` and unknown keys (which
    validation refuses by name) pass through. ValueError for a field given both flat and in its
    group's table."""
    nested: dict[str, Any] = {}
    flat: dict[str, dict[str, Any]] = {}
    for key, value in values.items():
        name = key.lower()
        group = GROUP_OF.get(name)
        if group is None:
            nested[key] = value
        else:
            flat.setdefault(group, {})[name] = value
    for group, leaves in flat.items():
        table = nested.get(group, {})
        if isinstance(table, BaseModel):
            table = table.model_dump()
        if not isinstance(table, Mapping):
            continue  # validation names the group as malformed; the flat keys add nothing to that
        twice = sorted(leaves.keys() & table.keys())
        if twice:
            raise ValueError(f"{', '.join(twice)} given twice, flat and in [{group}]; keep one")
        nested[group] = {**table, **leaves}
    return nested


class _Nested(PydanticBaseSettingsSource):
    """Another source (init keywords, the TOML file) with its flat field names nested."""

    def __init__(self, settings_cls: type[BaseSettings], inner: PydanticBaseSettingsSource) -> None:
        super().__init__(settings_cls)
        self._inner = inner

    def get_field_value(self, field: FieldInfo, field_name: str) -> tuple[Any, str, bool]:
        return None, field_name, False  # __call__ reads the inner source whole

    def __call__(self) -> dict[str, Any]:
        return nest(self._inner())


class _FlatEnv(PydanticBaseSettingsSource):
    """ARCHIMEDE_<NAME> for every field name, matched in any case as pydantic-settings does.
    Values stay strings: validation converts them (lists are comma-separated)."""

    def get_field_value(self, field: FieldInfo, field_name: str) -> tuple[Any, str, bool]:
        return None, field_name, False  # __call__ reads the environment whole

    def __call__(self) -> dict[str, Any]:
        environment = {key.lower(): value for key, value in os.environ.items()}
        prefix = ENV_PREFIX.lower()
        return nest(
            {name: environment[prefix + name] for _, name, _ in fields() if prefix + name in environment}
        )
