"""API models, split by role: *In for what clients send, *Out for what the server answers.

Units are in every field description. Conventions: REP-103 body frame (x forward, y left, z up),
wheel order FL, FR, RL, RR, SI units, radians, counter-clockwise positive.
"""

from __future__ import annotations

from typing import Annotated, Any, ClassVar, Literal, Union, get_args

from pydantic import BaseModel, ConfigDict, Field

from app.settings import BackendName
from backend.interface import WHEEL_NAMES, LinkState
from backend.state import Phase
from control import MAX_DRIVE_DURATION
from control.config import API_MAX_LINEAR_SPEED, API_MAX_YAW_RATE
from description.terrain import PLANE_EXTENT
from kinematics import DRIVE_MODES, POLICIES, Region
from recording import NAME_PATTERN as _RECORDING_FILE_NAME

#: Largest WebSocket text frame the teleop endpoint accepts [bytes].
MAX_TELEOP_FRAME = 4096

# The closed sets, each built from its one home so the schema lists exactly what the server takes.
DriveModeName = Literal[tuple(DRIVE_MODES)]  # type: ignore[valid-type]
PolicyName = Literal[tuple(POLICIES)]  # type: ignore[valid-type]
PhaseName = Literal[tuple(phase.value for phase in Phase)]  # type: ignore[valid-type]
LinkName = Literal[tuple(link.value for link in LinkState)]  # type: ignore[valid-type]
WheelName = Literal[tuple(WHEEL_NAMES)]  # type: ignore[valid-type]
RegionName = Literal[tuple(region.name.lower() for region in Region)]  # type: ignore[valid-type]

#: What recording.recording_path accepts as a recording name, as one pattern for the schema:
#: its NAME_PATTERN (anchored at both ends: OpenAPI patterns are searched) and no "..", a rule it
#: states in code. test_openapi_contract checks that the two agree.
RECORDING_NAME_PATTERN = r"^(?!.*\.\.)" + _RECORDING_FILE_NAME.pattern.removeprefix("^")


class _In(BaseModel):
    """Client input: no coercion from strings or booleans, no NaN or infinity, no unknown fields."""

    model_config = ConfigDict(strict=True, extra="forbid", allow_inf_nan=False)


class _Out(BaseModel):
    model_config = ConfigDict(extra="forbid")


VxIn = Annotated[
    float, Field(ge=-API_MAX_LINEAR_SPEED, le=API_MAX_LINEAR_SPEED, description="vx [m/s], forward +")
]
VyIn = Annotated[float, Field(ge=-API_MAX_LINEAR_SPEED, le=API_MAX_LINEAR_SPEED, description="vy [m/s], left +")]
WzIn = Annotated[float, Field(ge=-API_MAX_YAW_RATE, le=API_MAX_YAW_RATE, description="wz [rad/s], counter-clockwise +")]


# ------------------------------------------------------------------------------------------ inputs
#: The one bound on the twist that JSON Schema cannot state (it is a disc, not a box).
DISC_RULE = (
    f"|(vx, vy)| must not exceed {API_MAX_LINEAR_SPEED} m/s (422 otherwise): the schema bounds vx and vy "
    "each on its own"
)


class DriveCommandIn(_In):
    __doc__ = f"""A body-twist request held for `duration`; scaled down into the operator speed
    limits. {DISC_RULE}."""

    vx: VxIn = 0.0
    vy: VyIn = 0.0
    wz: WzIn = 0.0
    duration: float | None = Field(
        None,
        gt=0.0,
        le=MAX_DRIVE_DURATION,
        description=f"How long the request holds [s], at most {MAX_DRIVE_DURATION}; default the watchdog period",
    )


class ModeIn(_In):
    mode: DriveModeName = Field(description="Drive mode name (GET /api/mode lists them)")
    policy: PolicyName | None = Field(
        None, description="ICR projection policy: paper (nearest ICR, wz kept) or twist (nearest twist)"
    )


class SpeedLimitsIn(_In):
    max_linear: float = Field(gt=0.0, le=API_MAX_LINEAR_SPEED, description="Limit on |(vx, vy)| [m/s]")
    max_angular: float = Field(gt=0.0, le=API_MAX_YAW_RATE, description="Limit on |wz| [rad/s]")


#: What bounds a reset pose (the models' descriptions say it; JSON Schema states the outer bound).
EXTENT_RULE = (
    f"within ±{PLANE_EXTENT:g} m (the planes' extent); on a heightfield within the field less the rover's reach, "
    "422 naming the bound beyond it"
)


class ResetIn(_In):
    """Where to put the rover back (world frame); send no body for the start pose."""

    # The planes' extent bounds every reset (description.terrain, its one home); a heightfield's
    # is smaller and depends on the terrain served: the backend refuses beyond it (a 422 naming it).
    x: float = Field(ge=-PLANE_EXTENT, le=PLANE_EXTENT, description=f"x [m]; {EXTENT_RULE}")
    y: float = Field(ge=-PLANE_EXTENT, le=PLANE_EXTENT, description=f"y [m]; {EXTENT_RULE}")
    yaw: float = Field(ge=-3.1416, le=3.1416, description="yaw [rad], counter-clockwise +")


class SolveIn(_In):
    __doc__ = f"""A twist to solve in a drive mode (kinematics only, nothing moves). {DISC_RULE}."""

    mode: DriveModeName = Field(description="Drive mode name")
    vx: VxIn = 0.0
    vy: VyIn = 0.0
    wz: WzIn = 0.0
    policy: PolicyName = Field("paper", description="ICR projection policy")
    current_steer: list[Annotated[float, Field(ge=-3.2, le=3.2)]] | None = Field(
        None, min_length=4, max_length=4, description="Present steering angles FL, FR, RL, RR [rad]; default zeros"
    )


# ------------------------------------------------------------------------------ WebSocket messages
class _TeleopIn(_In):
    """A client -> server frame of WS /api/teleop, tagged by its `type` Literal. A watch-only
    client (no token, when one is set) is refused the messages that need the token."""

    needs_token: ClassVar[bool] = True


class DriveMsg(_TeleopIn):
    """Sent at >= 10 Hz while a drive control is held; each holds for the watchdog period."""

    type: Literal["drive"]
    vx: VxIn
    vy: VyIn
    wz: WzIn


class TakeControlMsg(_TeleopIn):
    """Take the control lease (also renews it: the lease ends after its timeout of silence)."""

    type: Literal["take_control"]


class ReleaseControlMsg(_TeleopIn):
    type: Literal["release_control"]
    needs_token: ClassVar[bool] = False  # giving the lease up is always allowed


class ModeMsg(_TeleopIn):
    type: Literal["mode"]
    mode: DriveModeName = Field(description="Drive mode name")
    policy: PolicyName | None = None


class EStopMsg(_TeleopIn):
    """Latch the e-stop (any client, no token needed)."""

    type: Literal["estop"]
    needs_token: ClassVar[bool] = False


class EStopReleaseMsg(_TeleopIn):
    type: Literal["estop_release"]
    generation: int = Field(
        ge=0, description="Required: the estop_generation the operator saw; a press after it keeps the latch"
    )


class ArmMsg(_TeleopIn):
    type: Literal["arm"]


#: Every client -> server teleop message: the one list; the tags are the models' own `type`.
TELEOP_MESSAGES: tuple[type[_TeleopIn], ...] = (
    DriveMsg, TakeControlMsg, ReleaseControlMsg, ModeMsg, EStopMsg, EStopReleaseMsg, ArmMsg,
)
# Union over a tuple built at run time: `X | Y` cannot be spelled from it (hence noqa: UP007).
TeleopMsg = Annotated[Union[TELEOP_MESSAGES], Field(discriminator="type")]  # type: ignore[valid-type]  # noqa: UP007


def message_tag(model: type[_TeleopIn]) -> str:
    """The `type` tag a teleop message model takes (its one-value Literal)."""
    (tag,) = get_args(model.model_fields["type"].annotation)
    return tag


#: The teleop message tags, in TELEOP_MESSAGES' order (for the refusal of an unknown one).
TELEOP_TYPES = tuple(message_tag(model) for model in TELEOP_MESSAGES)


# ----------------------------------------------------------------------------------------- outputs
class TwistOut(_Out):
    vx: float = Field(description="vx [m/s], forward +")
    vy: float = Field(description="vy [m/s], left +")
    wz: float = Field(description="wz [rad/s], counter-clockwise +")


class PointOut(_Out):
    x: float = Field(description="x [m], body frame, forward +")
    y: float = Field(description="y [m], body frame, left +")


class Pose2DOut(_Out):
    x: float = Field(description="x [m], world frame")
    y: float = Field(description="y [m], world frame")
    yaw: float = Field(description="yaw [rad], counter-clockwise + from world x")


class Pose3DOut(_Out):
    x: float = Field(description="x [m], world frame")
    y: float = Field(description="y [m], world frame")
    z: float = Field(description="z [m], world frame, up +")
    roll: float = Field(description="roll [rad] (ZYX)")
    pitch: float = Field(description="pitch [rad] (ZYX)")
    yaw: float = Field(description="yaw [rad] (ZYX)")


class WheelOut(_Out):
    name: WheelName
    steer: float = Field(description="Measured steering angle [rad], CCW + from body x")
    steer_goal: float = Field(description="Commanded steering angle [rad]")
    speed: float = Field(description="Measured wheel rate [rad/s], + rolls along the steer angle")
    speed_goal: float = Field(description="Commanded wheel rate [rad/s]")
    angle: float = Field(description="Cumulative wheel angle from the encoder [rad]")
    steer_min: float = Field(description="Lower steering limit [rad]")
    steer_max: float = Field(description="Upper steering limit [rad]")


class BackendStatusOut(_Out):
    name: str
    link: LinkName
    healthy: bool
    armed: bool
    requires_arming: bool
    message: str
    telemetry_age: float | None = Field(description="Age of the newest telemetry [s]")
    details: dict


class RoverStateOut(_Out):
    """One control-loop snapshot (GET /api/state, and the WebSocket "state" frames)."""

    time: float = Field(description="Seconds since the control loop started [s]")
    mode: DriveModeName
    policy: PolicyName
    phase: PhaseName
    estop: bool
    estop_generation: int = Field(
        ge=0, description="E-stops latched so far; pass it to a release so that it cannot clear a later press"
    )
    lease_holder: str | None = Field(description="Client that holds control, e.g. ws:3 or rest:127.0.0.1")
    command: TwistOut = Field(description="Requested twist after the speed limits (zero when none is fresh)")
    twist: TwistOut = Field(description="Achieved twist after projection, desaturation and the transition phase")
    admissible: bool = Field(description="The request was feasible in the mode as given")
    icr_commanded: PointOut | None = Field(description="ICR of the request [m, body frame]; null at infinity")
    icr: PointOut | None = Field(description="ICR of the achieved motion [m, body frame]; null at infinity")
    truth_pose: Pose3DOut | None = Field(description="Ground truth where the backend knows it")
    odometry_pose: Pose2DOut = Field(description="Least-squares wheel odometry")
    rover_odometry_pose: Pose2DOut | None = Field(description="The rover's own odometry, where published")
    wheels: list[WheelOut] = Field(min_length=4, max_length=4, description="FL, FR, RL, RR")
    backend: BackendStatusOut
    distance_travelled: float = Field(description="Path length since the last reset [m]")
    odometry_error: float | None = Field(description="|odometry - truth| in the plane [m]; null without truth")
    trace_epoch: int = Field(description="Increments when the traces are cleared or the rover is reset")
    message: str = Field(description="What the operator must know (e-stop, fault, re-arm); empty when fine")
    predicted_pose: Pose2DOut | None = Field(
        None,
        description="Where the rover will be when a command sent now takes effect, odom frame: the newest "
        "telemetry's odometry pose advanced through the commands still in flight on a delayed link (the "
        "odometry pose when the link has no delay)",
    )
    link_delay: float | None = Field(
        None, description="One-way delay of the link to the rover [s], where known (--link-delay, or half the "
        "rover link's measured round trip)"
    )


class HealthOut(_Out):
    status: Literal["ok", "degraded"] = Field(description="ok: loop running and backend healthy")
    phase: PhaseName
    backend: str
    backend_healthy: bool
    control_loop_running: bool
    message: str


class DriveModeOut(_Out):
    name: DriveModeName
    label: str
    inputs: list[str] = Field(description="Twist components that matter: vx, vy, wz")
    ros_name: str
    description: str


class ModeOut(_Out):
    mode: DriveModeName
    policy: PolicyName
    modes: list[DriveModeOut]


class CommandAcceptedOut(_Out):
    accepted: bool
    command: TwistOut = Field(description="The request after the operator speed limits")
    duration: float = Field(description="How long it holds [s]")
    lease_holder: str | None


class EStopOut(_Out):
    estop: bool
    generation: int = Field(ge=0, description="E-stops latched so far (the state's estop_generation)")
    phase: PhaseName
    message: str


class SpeedLimitsOut(_Out):
    max_linear: float = Field(description="Limit on |(vx, vy)| [m/s]")
    max_angular: float = Field(description="Limit on |wz| [rad/s]")


class InfoOut(_Out):
    """Static facts a client needs: geometry, modes, limits, rates, whether driving needs a token."""

    geometry: dict
    modes: list[DriveModeOut]
    policies: list[PolicyName]
    speed_limits: SpeedLimitsOut
    api_max_linear_speed: float = Field(description="Hard bound on |(vx, vy)| the API accepts [m/s]")
    api_max_yaw_rate: float = Field(description="Hard bound on |wz| the API accepts [rad/s]")
    control_rate_hz: float
    state_rate_hz: float
    watchdog_s: float = Field(description="Drive input lapses after this [s]; send at >= 10 Hz")
    lease_timeout_s: float = Field(description="The lease ends after this silence [s]")
    token_required: bool
    backend: BackendName
    viser_path: str = Field(description="Where the 3-D viewer is served")


class RegionPolygonOut(_Out):
    kind: Literal["outer", "inner", "lateral"]
    region: RegionName
    exterior: list[list[float]] = Field(description="Ring of [x, y] points [m, body frame]")
    holes: list[list[list[float]]]


class RegionsOut(_Out):
    mode: DriveModeName
    extent: float = Field(description="Shapes are clipped to |x|, |y| <= extent [m]")
    polygons: list[RegionPolygonOut]
    segments: list[list[list[float]]] = Field(description="Line pieces [[x, y], [x, y]] [m]")
    points: list[list[float]] = Field(description="Isolated admissible ICRs [x, y] [m]")
    headings: list[list[float]] = Field(description="Admissible translation headings [lo, hi] [rad], mod pi")
    heading_bands: list[str]


class SolveOut(_Out):
    mode: DriveModeName
    policy: PolicyName
    twist: TwistOut = Field(description="Achieved twist after projection and desaturation")
    icr_commanded: PointOut | None
    icr: PointOut | None
    steer: list[float] = Field(description="Steering goals FL, FR, RL, RR [rad]")
    wheel_speed: list[float] = Field(description="Wheel speed goals FL, FR, RL, RR [rad/s]")
    admissible: bool
    scale: float = Field(description="Desaturation factor in (0, 1]")
    region: RegionName


class TraceOut(_Out):
    t: list[float] = Field(description="Sample times [s since the loop started]")
    x: list[float] = Field(description="x [m], world frame")
    y: list[float] = Field(description="y [m], world frame")


class TracesOut(_Out):
    epoch: int = Field(description="trace_epoch these samples belong to")
    truth: TraceOut
    odometry: TraceOut


class TimingOut(_Out):
    p50: float | None
    p99: float | None
    p999: float | None = Field(None, description="99.9th percentile")
    max: float | None


class CollectorOut(_Out):
    """app.collector's settings; per generation 0, 1, 2: collections since start-up, longest [s]."""

    frozen_objects: int
    thresholds: list[int]
    switch_interval_s: float
    collections: list[int]
    longest_pause_s: list[float]


class DiagnosticsOut(_Out):
    rate_hz: float
    window_ticks: int = Field(description="How many recent ticks the timing statistics cover")
    period_s: float
    ticks: int
    overruns: int
    errors: int
    lateness_s: TimingOut = Field(description="Tick start minus its schedule [s]")
    compute_s: TimingOut = Field(description="Time spent in one tick [s]")
    teleop_clients: int
    viser_clients: int
    collector: CollectorOut | None = Field(None, description="The server's garbage collector (null before start-up ends)")
    niceness: int = Field(description="The server's niceness, its threads' (lower runs first; see --nice)")


class AcceptedOut(_Out):
    """A request the control loop will apply at its next tick."""

    accepted: bool


class FieldErrorOut(_Out):
    """One way a request failed validation (pydantic's error, as FastAPI reports it)."""

    type: str = Field(description="Error kind, e.g. missing, literal_error, less_than_equal")
    loc: list[str | int] = Field(description="Where: body, query, header or path, then the field path")
    msg: str = Field(description="What is wrong, for people")
    input: Any = Field(None, description="The value refused (non-finite numbers as null)")
    ctx: dict[str, Any] | None = Field(None, description="The rule's parameters, e.g. {\"le\": 1.0}")


class ErrorOut(_Out):
    """Every error answer of the API, the Host/Origin guard and the body limit has this shape."""

    detail: str | list[FieldErrorOut] = Field(
        description="A sentence naming the problem and the fix; for a request that does not match "
        "the schema (422), the list of fields that failed"
    )


class PreviewOut(_Out):
    """GET /api/preview: the motion a request would make, after projection, desaturation and the
    re-steer pause, without moving anything."""

    mode: DriveModeName = Field(description="The drive mode previewed")
    resteer_s: float = Field(
        ge=0.0, description="Time from now until the wheels drive the new motion (stop, re-steer, confirm) [s]; 0 "
        "when the rover drives straight into it"
    )
    reason: str = Field(description="Why it re-steers (mode_switch, steering_jump, crosses_excluded_region); empty when not")
    twist: TwistOut = Field(description="The twist driven at the end of the horizon, after projection and desaturation")
    poses: list[Annotated[list[float], Field(min_length=4, max_length=4)]] = Field(
        description="[t s, x m, y m, yaw rad] in the rover's body frame now (x forward, y left), t from now to "
        "the horizon"
    )
