"""The paper's experiments in simulation (ROVER_MODEL.md section 8), as a Python API.
Longer than 500 lines because the six experiments share one drive loop and read best together.

Flat ground: the 20 deg crab line, the quarter circle of R = 1.5 m, the S-path of two 1.5 m
arcs, the square driven with forward and lateral legs without turning. Incline: the uphill slip
test at a slope for one wheel speed (`uphill`), and the sweep over slopes, wheel speeds and the
two setups (`run_slip_sweep`).

Each run drives the synchronous SimWorld through PhaseController (kinematics.solve and
plan_transition, stop -> re-steer -> confirm -> drive), feeds kinematics.Odometry from the
sensor readings only, and records the truth beside it. Segments of a path end when the
odometry (what the rover knows) has covered their length, as a script on the real rover would.
A run may name the drive mode (any mode in which every leg of the path is admissible as
designed, see path_modes) and the wheel set (where the soil is not a setup that fixes it).
The figures of merit come from experiments.metrics, the project's one home of that code.

Frames: positions are in the terrain's plane frame, the ground "unrolled": on flat ground the
world x, y; on the incline, x along the uphill direction and y across it, both in the slope
plane (planar odometry accumulates along-slope distance, ROVER_MODEL.md section 7).
Units: m, s, rad; slip as a fraction in the data, percent in the summaries.

    from experiments.scenarios import run_scenario
    result = run_scenario("quarter_circle", soil="hard")
    result.metrics["end_error_pct"], result.series["truth_x"]
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence

import numpy as np

from description.robot import WHEEL_SETS
from description.terrain import FlatTerrain, InclineTerrain, Terrain
from experiments import metrics as figures
from kinematics import DRIVE_MODES, Odometry, RoverGeometry, integrate_se2, solve
from kinematics import check_mode as check_drive_mode
from kinematics.phases import ControllerConfig, PhaseController
from sim.sensors import SensorConfig
from sim.soils import Soil, resolve_ground
from sim.world import DT, SimConfig, SimWorld

#: Physics steps per control tick (240 Hz / 2 = 120 Hz control).
TICK_STEPS = 2
#: Default drive-wheel speed of the flat paths [rad/s] (body speed = this * r).
DEFAULT_WHEEL_SPEED = 2.5
#: The uphill test's two wheel speeds [rad/s] (the paper's omega1, omega2 could not be retrieved).
SLIP_WHEEL_SPEEDS = (1.5, 3.0)
#: The uphill test's slopes [deg].
SLIP_SLOPES_DEG = (5.0, 10.0, 15.0, 20.0)
#: Driving time of one uphill run [s] and the start-up transient left out of the slip statistics [s].
UPHILL_DURATION = 6.0
SLIP_SKIP = figures.SLIP_SKIP
#: Slip is measured over windows of this length [s] while driving (experiments.metrics' default).
SLIP_WINDOW = figures.SLIP_WINDOW
#: Windows in which the odometry moved less than this [m] carry no slip sample.
SLIP_MIN_DISTANCE = figures.SLIP_MIN_DISTANCE
#: Time the rover must stand still at the end of a run before the end point is taken [s].
END_SETTLE = 0.25
#: Spacing of the sampled nominal path [m].
NOMINAL_STEP = 0.01
#: Radius of the paper's arcs [m], side of the square [m], length of the crab line [m].
ARC_RADIUS = 1.5
SQUARE_SIDE = 1.0
CRAB_LENGTH = 2.0
CRAB_HEADING = math.radians(20.0)

FLAT_PATHS = ("crab_line", "quarter_circle", "s_path", "square")
SCENARIO_NAMES = FLAT_PATHS + ("uphill",)


@dataclasses.dataclass(frozen=True)
class Segment:
    """One leg of a path: drive `mode` at the body twist direction (vx, vy, wz) per unit body
    speed [-, -, 1/m], for `length` metres of odometry distance or `duration` seconds of driving."""

    mode: str
    direction: tuple[float, float, float]
    length: float | None = None
    duration: float | None = None


@dataclasses.dataclass(frozen=True)
class Tick:
    """One control tick as the rover's control loop saw it, before the command went out: time
    [s], the encoders (steer [rad], wheel_angle [rad], wheel_rate [rad/s], each (4,)), the goals
    sent (steer_goal [rad], speed_goal [rad/s]), the twist they realise and the target twist
    [vx m/s, vy m/s, wz rad/s], phase and drive mode, and the truth (x, y, z, roll, pitch, yaw)
    in the world frame [m, rad]. What a scenario's recording is made of (scenario_recording)."""

    time: float
    steer: np.ndarray
    wheel_angle: np.ndarray
    wheel_rate: np.ndarray
    steer_goal: np.ndarray
    speed_goal: np.ndarray
    twist: np.ndarray
    target: np.ndarray
    phase: str
    mode: str
    truth_pose: tuple[float, float, float, float, float, float]


@dataclasses.dataclass
class ScenarioResult:
    """One run: `metrics` (JSON-ready numbers), `series` (equal-length arrays per control tick),
    `nominal` (M, 2) nominal path [m] in the plane frame, `config` (what was run), `ticks` (the
    run tick by tick, with keep_ticks=True; else None), `soil` (the Soil that was simulated)."""

    name: str
    config: dict
    metrics: dict
    series: dict[str, np.ndarray]
    nominal: np.ndarray
    ticks: list[Tick] | None = None
    soil: Soil | None = None

    def summary(self) -> dict:
        return {"name": self.name, "config": self.config, "metrics": self.metrics}


@dataclasses.dataclass
class SlipSweepResult:
    """The uphill slip test over setups, slopes and wheel speeds: one row per run in `table`
    (setup, soil, wheel_set, slope_deg, wheel_speed, slip median / q1 / q3 / IQR [%]) and the runs."""

    table: list[dict]
    runs: list[ScenarioResult]

    def summary(self) -> dict:
        return {"name": "slip", "table": self.table}


# -- paths ------------------------------------------------------------------------------------
def path_segments(
    name: str, length_scale: float = 1.0, duration: float = UPHILL_DURATION, mode: str | None = None
) -> list[Segment]:
    """The segments of a named path (length_scale shortens the flat paths for quick runs);
    mode, if given, replaces the drive mode of every segment (unchecked: see check_mode)."""
    segments = _segments(name, length_scale, duration)
    return segments if mode is None else [dataclasses.replace(s, mode=mode) for s in segments]


def _segments(name: str, length_scale: float, duration: float) -> list[Segment]:
    k = length_scale
    arc = 0.5 * math.pi * ARC_RADIUS * k
    if name == "crab_line":
        return [Segment("parallel", (math.cos(CRAB_HEADING), math.sin(CRAB_HEADING), 0.0), length=CRAB_LENGTH * k)]
    if name == "quarter_circle":
        return [Segment("symmetric_ackermann", (1.0, 0.0, 1.0 / ARC_RADIUS), length=arc)]
    if name == "s_path":
        return [
            Segment("symmetric_ackermann", (1.0, 0.0, 1.0 / ARC_RADIUS), length=arc),
            Segment("symmetric_ackermann", (1.0, 0.0, -1.0 / ARC_RADIUS), length=arc),
        ]
    if name == "square":
        side = SQUARE_SIDE * k
        return [
            Segment("parallel", (1.0, 0.0, 0.0), length=side),
            Segment("parallel", (0.0, 1.0, 0.0), length=side),
            Segment("parallel", (-1.0, 0.0, 0.0), length=side),
            Segment("parallel", (0.0, -1.0, 0.0), length=side),
        ]
    if name == "uphill":
        return [Segment("symmetric_ackermann", (1.0, 0.0, 0.0), duration=duration)]
    raise ValueError(f"unknown scenario {name!r}; expected one of {list(SCENARIO_NAMES)}")


def _segment_twist(segment: Segment, speed: float) -> np.ndarray:
    """The segment's target body twist [vx m/s, vy m/s, wz rad/s] at body speed `speed` [m/s]."""
    direction = np.asarray(segment.direction, dtype=float)
    return direction * (speed / math.hypot(direction[0], direction[1]))


def path_modes(name: str, geometry: RoverGeometry | None = None, speed: float = 0.2) -> list[str]:
    """The drive modes (kinematics.DRIVE_MODES order) in which every leg of path `name` is
    admissible as designed, i.e. driven without projecting its ICR elsewhere; speed: body speed
    [m/s] (the legs' directions are what matters). E.g. quarter_circle: symmetric_ackermann,
    outer_ackermann, general_ackermann; square: parallel, general_ackermann."""
    geometry = geometry if geometry is not None else RoverGeometry.archimede()
    targets = np.array([_segment_twist(s, speed) for s in _segments(name, 1.0, UPHILL_DURATION)])
    return [mode for mode in DRIVE_MODES if bool(np.all(solve(mode, targets, geometry).admissible))]


def check_mode(name: str, mode: str, geometry: RoverGeometry | None = None, speed: float = 0.2) -> str:
    """`mode` if path `name` can be driven in it as designed, else ValueError naming the modes that can."""
    try:
        check_drive_mode(mode)
    except ValueError as error:
        raise ValueError(f"mode must be one of kinematics.DRIVE_MODES: {error}") from None
    allowed = path_modes(name, geometry, speed)
    if mode not in allowed:
        raise ValueError(
            f"{name} cannot be driven in mode {mode!r}: the mode would project its legs onto another path; "
            f"use one of {allowed}"
        )
    return mode


def nominal_path(segments: Sequence[Segment], speed: float, start=(0.0, 0.0, 0.0)) -> np.ndarray:
    """(M, 2) points [m] of the commanded path from `start` (x, y, yaw) at body speed `speed` [m/s]."""
    pose = np.asarray(start, dtype=float)
    points = [pose[:2].copy()]
    for segment in segments:
        direction = np.asarray(segment.direction, dtype=float)
        unit_length = math.hypot(direction[0], direction[1])
        length = segment.length if segment.length is not None else speed * segment.duration
        samples = max(2, int(math.ceil(length / NOMINAL_STEP)))
        step = direction * (length / unit_length / samples)
        for _ in range(samples):
            pose = integrate_se2(pose, step)
            points.append(pose[:2].copy())
    return np.array(points)


# -- the plane frame --------------------------------------------------------------------------
class _PlaneFrame:
    """Maps world positions into the terrain's plane (see the module docstring)."""

    def __init__(self, terrain: Terrain, origin: np.ndarray) -> None:
        if isinstance(terrain, InclineTerrain):
            # x along the uphill direction, y across it, whatever the rover's heading.
            normal, e_x = terrain.normal(0.0, 0.0), terrain.uphill
        else:
            normal, e_x = np.array([0.0, 0.0, 1.0]), np.array([1.0, 0.0, 0.0])
        self.e_x = e_x
        self.e_y = np.cross(normal, e_x)
        self.origin = np.asarray(origin, dtype=float)

    def xy(self, position: np.ndarray) -> tuple[float, float]:
        d = np.asarray(position) - self.origin
        return float(d @ self.e_x), float(d @ self.e_y)

    def yaw(self, orientation_matrix: np.ndarray) -> float:
        body_x = orientation_matrix[:, 0]
        return math.atan2(float(body_x @ self.e_y), float(body_x @ self.e_x))


# -- one run ----------------------------------------------------------------------------------
def run_scenario(
    name: str,
    *,
    soil: str | Soil = "hard",
    wheel_speed: float | None = None,
    slope_deg: float | None = None,
    heading_deg: float = 0.0,
    sensors: SensorConfig | None = None,
    length_scale: float = 1.0,
    duration: float = UPHILL_DURATION,
    solver_iterations: int = 50,
    controller: ControllerConfig | None = None,
    mode: str | None = None,
    wheel_set: str | None = None,
    progress: Callable[[float], None] | None = None,
    keep_ticks: bool = False,
) -> ScenarioResult:
    """Run one scenario and return its metrics and time series.

    name: "crab_line", "quarter_circle", "s_path", "square" (flat ground) or "uphill" (incline
    at slope_deg [deg], 0..30, rising towards heading_deg [deg]; driven uphill for `duration`
    [s]). soil: "hard", "A", "B", "tephra", "eac1a" (sim.soils), or a sim.soils.Soil (a
    soil file's, sim.soil_file). wheel_speed: nominal drive-wheel
    speed [rad/s], 0 < w <= 4.8; the body speed is w * r (default 2.5 rad/s on the flat paths,
    1.5 rad/s uphill). length_scale: shortens the flat paths (0 < k <= 1) for quick tests.
    mode: the drive mode of every leg (kinematics.DRIVE_MODES name), one of path_modes(name),
    e.g. quarter_circle in "general_ackermann", uphill in "parallel"; None: the path's own
    (crab_line, square: parallel; quarter_circle, s_path, uphill: symmetric_ackermann).
    wheel_set: "low_grousers" | "high_grousers" | None (the setup's; low grousers otherwise);
    setups "A" and "B" fix their wheels, so another wheel set with them is a ValueError.
    progress: called with the fraction done (0..1) now and then. keep_ticks: keep every
    control tick in result.ticks (what experiments.scenario_recording writes as a recording).
    """
    if name not in SCENARIO_NAMES:
        raise ValueError(f"unknown scenario {name!r}; expected one of {list(SCENARIO_NAMES)}")
    if wheel_set is not None and wheel_set not in WHEEL_SETS:
        raise ValueError(f"wheel_set must be one of {list(WHEEL_SETS)} or None (the soil's), got {wheel_set!r}")
    _, wheels = resolve_ground(soil, wheel_set)  # ValueError naming the soils, or the setup's wheels
    if mode is not None:
        check_mode(name, mode, RoverGeometry.archimede(wheels))
    segments = path_segments(
        name, length_scale=_check_scale(length_scale), duration=_check_duration(duration), mode=mode
    )
    if name == "uphill":
        if slope_deg is None:
            raise ValueError("the uphill scenario needs slope_deg [deg], 0..30")
        terrain: Terrain = InclineTerrain(slope=math.radians(slope_deg), heading=math.radians(heading_deg))
        start = (0.0, 0.0, math.radians(heading_deg))
        default_speed = SLIP_WHEEL_SPEEDS[0]
    else:
        if slope_deg not in (None, 0, 0.0):
            raise ValueError(f"{name} is a flat-ground path; slope_deg must be None or 0, got {slope_deg!r}")
        terrain = FlatTerrain()
        start = (0.0, 0.0, 0.0)
        default_speed = DEFAULT_WHEEL_SPEED
    config = SimConfig(
        terrain=terrain, soil=soil, wheel_set=wheel_set, sensors=sensors if sensors is not None else SensorConfig(),
        start_pose=start, solver_iterations=solver_iterations,
    )
    omega = default_speed if wheel_speed is None else float(wheel_speed)
    with SimWorld(config) as world:
        cap = world.geometry.max_wheel_speed
        if not (math.isfinite(omega) and 0.0 < omega <= cap):
            raise ValueError(f"wheel_speed must be in (0, {cap}] rad/s, got {wheel_speed!r}")
        speed = omega * world.geometry.wheel_radius
        run = _Run(world, PhaseController(world.geometry, segments[0].mode, controller), terrain, keep_ticks)
        run.drive(segments, speed, progress)
        series = run.series()
    nominal = nominal_path(segments, speed, start=(0.0, 0.0, 0.0))
    metrics = _metrics(series, nominal, skip=SLIP_SKIP if name == "uphill" else 0.0)
    metrics.update(
        nominal_length=float(sum(_segment_length(s, speed) for s in segments)),
        resteers=run.controller.resteers,
        timed_out=run.timed_out,
        duration=float(series["t"][-1]) if len(series["t"]) else 0.0,
    )
    soil_obj, wheels = config.ground
    info = {
        "scenario": name,
        "soil": soil if isinstance(soil, str) else soil.name,
        "soil_name": soil_obj.name,
        "wheel_set": wheels,
        "terrain": terrain.describe(),
        "mode": segments[0].mode,
        "wheel_speed": omega,
        "body_speed": speed,
        "length_scale": length_scale,
        "sensors": dataclasses.asdict(config.sensors),
        "solver_iterations": solver_iterations,
    }
    if progress is not None:
        progress(1.0)
    return ScenarioResult(name=name, config=info, metrics=metrics, series=series, nominal=nominal,
                          ticks=run.ticks, soil=soil_obj)


def _check_scale(length_scale: float) -> float:
    if not (math.isfinite(length_scale) and 0.0 < length_scale <= 1.0):
        raise ValueError(f"length_scale must be in (0, 1], got {length_scale!r}")
    return length_scale


def _check_duration(duration: float) -> float:
    if not (math.isfinite(duration) and SLIP_SKIP < duration <= 120.0):
        raise ValueError(f"duration must be in ({SLIP_SKIP}, 120] s, got {duration!r}")
    return duration


def _segment_length(segment: Segment, speed: float) -> float:
    return segment.length if segment.length is not None else speed * segment.duration


class _Run:
    """Drives one world tick by tick and records the series."""

    def __init__(self, world: SimWorld, controller: PhaseController, terrain: Terrain, keep_ticks: bool = False) -> None:
        self.world = world
        self.ticks: list[Tick] | None = [] if keep_ticks else None
        self.controller = controller
        self.dt = TICK_STEPS * DT
        truth = world.truth()
        self.frame = _PlaneFrame(terrain, truth.position)
        yaw0 = self.frame.yaw(truth.rotation)
        self.odometry = Odometry(world.geometry)
        self.odometry.reset((0.0, 0.0, yaw0))
        self.timed_out = False
        self._rows: list[tuple] = []
        self._phases: list[str] = []
        self._last = self.world.sensors()
        self.odometry.update(self._last.steer, self._last.wheel_angle)

    def tick(self, target: np.ndarray) -> None:
        world = self.world
        reading = self._last
        out = self.controller.update(target, reading.steer, reading.wheel_rate, world.time, self.dt)
        if self.ticks is not None:
            self.ticks.append(Tick(
                time=world.time, steer=reading.steer, wheel_angle=reading.wheel_angle, wheel_rate=reading.wheel_rate,
                steer_goal=np.array(out.steer, dtype=float), speed_goal=np.array(out.wheel_speed, dtype=float),
                twist=np.array(out.twist, dtype=float), target=np.array(target, dtype=float), phase=out.phase,
                mode=self.controller.mode, truth_pose=world.truth().pose.as_tuple(),
            ))
        world.command(out.steer, out.wheel_speed)
        world.step(TICK_STEPS)
        reading = world.sensors()
        self._last = reading
        pose = self.odometry.update(reading.steer, reading.wheel_angle).pose
        truth = world.truth()
        x, y = self.frame.xy(truth.position)
        yaw = self.frame.yaw(truth.rotation)
        slip = world.slip
        self._rows.append(
            (world.time, x, y, yaw, *truth.position, pose[0], pose[1], pose[2], self.odometry.distance,
             *out.twist, *target, float(np.mean(slip)), *reading.wheel_rate)
        )
        self._phases.append(out.phase)

    def drive(self, segments: Sequence[Segment], speed: float, progress: Callable[[float], None] | None) -> None:
        total = sum(_segment_length(s, speed) for s in segments)
        done = 0.0
        config = self.controller.config
        for segment in segments:
            self.controller.set_mode(segment.mode)
            target = _segment_twist(segment, speed)
            length = _segment_length(segment, speed)
            # Ramp-down distance at the controller's limits, so the rover stops near the length.
            ramp_time = max(speed / config.linear_accel, abs(target[2]) / config.yaw_accel)
            braking = 0.5 * speed * ramp_time
            deadline = self.world.time + 3.0 * length / speed + 10.0
            start_distance = self.odometry.distance
            drive_time = 0.0
            while self.world.time < deadline:
                if segment.length is not None:
                    if self.odometry.distance - start_distance >= length - braking:
                        break
                elif drive_time >= segment.duration:
                    break
                self.tick(target)
                if self.controller.phase == "drive":
                    drive_time += self.dt
                if progress is not None and len(self._rows) % 240 == 0:
                    progress(min(done + (self.odometry.distance - start_distance), total) / total)
            else:
                self.timed_out = True
            done += length
            self._come_to_rest()
        self._come_to_rest(END_SETTLE)

    def _come_to_rest(self, settle: float = 0.0) -> None:
        zero = np.zeros(3)
        threshold = self.controller.config.stopped_wheel_rate
        deadline = self.world.time + 10.0
        still_since = None
        while self.world.time < deadline:
            self.tick(zero)
            at_rest = self.controller.stopped and np.max(np.abs(self._last.wheel_rate)) <= threshold
            if not at_rest:
                still_since = None
                continue
            still_since = self.world.time if still_since is None else still_since
            if self.world.time - still_since >= settle:
                return
        self.timed_out = True

    def series(self) -> dict[str, np.ndarray]:
        columns = (
            "t", "truth_x", "truth_y", "truth_yaw", "world_x", "world_y", "world_z", "odo_x", "odo_y", "odo_yaw",
            "odo_distance", "cmd_vx", "cmd_vy", "cmd_wz", "target_vx", "target_vy", "target_wz", "slip_model",
            "rate_fl", "rate_fr", "rate_rl", "rate_rr",
        )
        data = np.array(self._rows, dtype=float).reshape(-1, len(columns))
        out = {name: data[:, i].copy() for i, name in enumerate(columns)}
        out["phase"] = np.array(self._phases, dtype="<U8")
        return out


# -- metrics ----------------------------------------------------------------------------------
def _metrics(series: dict[str, np.ndarray], nominal: np.ndarray, skip: float) -> dict:
    """The figures of merit (experiments.metrics) of one run's series against its nominal path."""
    truth_xy = np.column_stack([series["truth_x"], series["truth_y"]])
    odo_xy = np.column_stack([series["odo_x"], series["odo_y"]])
    end = figures.endpoint_error(odo_xy, truth_xy)
    deviation = figures.path_deviation(truth_xy, nominal)
    slip = figures.slip_statistics(slip_samples(series, skip=skip))
    heading_error = float(figures.wrap_angle(series["odo_yaw"][-1] - series["truth_yaw"][-1]))
    return {
        "path_length": end["path_length_m"],
        "end_error_m": end["error_m"],
        "end_error_pct": end["error_pct"],
        "heading_error_deg": math.degrees(heading_error),
        "deviation_rms": deviation["rms"],
        "deviation_max": deviation["max"],
        "slip_median_pct": slip["median_pct"],
        "slip_q1_pct": slip["q1_pct"],
        "slip_q3_pct": slip["q3_pct"],
        "slip_iqr_pct": slip["iqr_pct"],
        "slip_samples": slip["n"],
    }


def slip_samples(series: dict[str, np.ndarray], skip: float = 0.0, window: float = SLIP_WINDOW) -> np.ndarray:
    """Slip fractions s = 1 - (true distance) / (odometry distance) over windows of `window` [s]
    while driving, leaving out the first `skip` [s] of each drive phase (experiments.metrics.slip_samples).

    The true distance is the 3D chord of the body's path (along the slope on an incline), the
    odometry's the planar chord of its estimate, which is along-slope distance too.
    """
    world = np.column_stack([series["world_x"], series["world_y"], series["world_z"]])
    odo = np.column_stack([series["odo_x"], series["odo_y"]])
    return figures.slip_samples(
        series["t"], world, odo, series["phase"] == "drive", skip=skip, window=window, min_distance=SLIP_MIN_DISTANCE
    )


# -- the slip sweep ---------------------------------------------------------------------------
def run_slip_sweep(
    setups: Sequence[str] = ("A", "B"),
    slopes_deg: Sequence[float] = SLIP_SLOPES_DEG,
    wheel_speeds: Sequence[float] = SLIP_WHEEL_SPEEDS,
    *,
    duration: float = UPHILL_DURATION,
    sensors: SensorConfig | None = None,
    solver_iterations: int = 50,
    mode: str | None = None,
    wheel_set: str | None = None,
    on_run: Callable[[ScenarioResult], None] | None = None,
    keep_ticks: bool = False,
) -> SlipSweepResult:
    """The uphill slip test for each setup ("A", "B", any soil name, or a sim.soils.Soil), slope
    [deg] and wheel speed [rad/s]; mode, wheel_set and keep_ticks as in run_scenario; on_run is
    called after each run (progress bars, recordings)."""
    if not setups or not slopes_deg or not wheel_speeds:
        raise ValueError("setups, slopes_deg and wheel_speeds must each name at least one value")
    table, runs = [], []
    for setup in setups:
        for omega in wheel_speeds:
            for slope in slopes_deg:
                result = run_scenario(
                    "uphill", soil=setup, wheel_speed=omega, slope_deg=slope, duration=duration, sensors=sensors,
                    solver_iterations=solver_iterations, mode=mode, wheel_set=wheel_set, keep_ticks=keep_ticks,
                )
                m = result.metrics
                table.append(
                    {
                        "setup": setup if isinstance(setup, str) else setup.name,
                        "soil": result.config["soil_name"],
                        "wheel_set": result.config["wheel_set"],
                        "slope_deg": float(slope),
                        "wheel_speed": float(omega),
                        "slip_median_pct": m["slip_median_pct"],
                        "slip_q1_pct": m["slip_q1_pct"],
                        "slip_q3_pct": m["slip_q3_pct"],
                        "slip_iqr_pct": m["slip_iqr_pct"],
                        "end_error_pct": m["end_error_pct"],
                        "path_length": m["path_length"],
                    }
                )
                runs.append(result)
                if on_run is not None:
                    on_run(result)
    return SlipSweepResult(table=table, runs=runs)
