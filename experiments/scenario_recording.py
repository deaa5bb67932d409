"""A simulated scenario run as an MCAP recording in the app's own format.

`archimede scenario ... --record DIR` writes each run through recording.SessionRecorder, the
writer the app records its sessions with, so a simulated run and a real session go through the
same tools (recording.read_recording, `archimede report recording | gap`, `archimede calibrate`).

Each control tick of the run (experiments.scenarios.Tick, run_scenario(keep_ticks=True)) becomes
the RoverState the app's control loop would have published: the encoders, the goals sent, the
truth, and the wheel odometry the app runs (kinematics.Odometry, seeded at the first truth pose,
world frame). The session metadata says what was simulated: session "sim", source "scenario",
the scenario, terrain (its describe() dict), slope_deg and heading_deg, soil (name) and
soil_values (every soil parameter, sim.soil_file's fields), wheel_set, mode, wheel_speed
[rad/s] and the soil's seed. Units: SI, radians; world frame REP-103.
"""

from __future__ import annotations

import math
from pathlib import Path

from backend.interface import BackendHealth, BackendStatus, LinkState, TerrainInfo
from backend.report import published_status
from backend.state import Phase, RoverState, WheelState
from experiments.scenarios import ScenarioResult
from kinematics import Odometry, RoverGeometry
from recording import SessionRecorder
from recording.catalogue import NAME_PATTERN
from sim.soil_file import soil_values

_WHEELS = ("fl", "fr", "rl", "rr")


def scenario_meta(result: ScenarioResult) -> dict:
    """The session metadata of a scenario run's recording (see the module docstring)."""
    config = result.config
    terrain = config["terrain"]
    slope = terrain.get("slope_deg", 0.0) if terrain.get("kind") in ("flat", "incline") else None
    meta = {
        "session": "sim",
        "backend": "sim",
        "source": "scenario",
        "scenario": result.name,
        "terrain": terrain,
        "slope_deg": slope,
        "heading_deg": terrain.get("heading_deg", 0.0),
        "soil": config["soil_name"],
        "wheel_set": config["wheel_set"],
        "mode": config["mode"],
        "wheel_speed": config["wheel_speed"],
        "seed": 0,
    }
    if result.soil is not None:
        meta["soil_values"] = soil_values(result.soil)
    return meta


def scenario_states(result: ScenarioResult) -> list[RoverState]:
    """The run's ticks as the RoverStates the app's control loop would have published."""
    if not result.ticks:
        raise ValueError(f"scenario {result.name} kept no ticks: run it with keep_ticks=True to record it")
    config = result.config
    geometry = RoverGeometry.archimede(config["wheel_set"])
    limits = geometry.steer_limits
    health = BackendHealth("sim", LinkState.CONNECTED, True, True, False, "", 0.0)
    # The same published status the app's simulated backend reports (terrain, soil), so the
    # recording's link channel reads like a live simulated session's.
    status = BackendStatus.from_health(health, terrain=TerrainInfo.from_description(config["terrain"]),
                                       soil=config["soil_name"])
    backend = published_status(health, status, 0.0)
    odometry = Odometry(geometry)
    states = []
    distance = 0.0
    previous = None
    for tick in result.ticks:
        truth = tuple(float(v) for v in tick.truth_pose)
        if previous is None:
            odometry.reset((truth[0], truth[1], truth[5]))
            odometry.update(tick.steer, tick.wheel_angle)  # latch the encoders
        else:
            odometry.update(tick.steer, tick.wheel_angle)
            distance += math.hypot(truth[0] - previous[0], truth[1] - previous[1])
        previous = truth
        pose = tuple(float(v) for v in odometry.pose)
        wheels = tuple(
            WheelState(
                name=_WHEELS[k], steer=float(tick.steer[k]), steer_goal=float(tick.steer_goal[k]),
                speed=float(tick.wheel_rate[k]), speed_goal=float(tick.speed_goal[k]),
                angle=float(tick.wheel_angle[k]), steer_min=float(limits[k, 0]), steer_max=float(limits[k, 1]),
            )
            for k in range(4)
        )
        states.append(RoverState(
            time=float(tick.time), mode=tick.mode, policy="paper", phase=Phase(tick.phase), estop=False,
            lease_holder="scenario", command=tuple(float(v) for v in tick.target),
            twist=tuple(float(v) for v in tick.twist), admissible=True, icr_commanded=None, icr=None,
            truth_pose=truth, odometry_pose=pose, rover_odometry_pose=None, wheels=wheels, backend=backend,
            distance_travelled=distance, odometry_error=math.hypot(pose[0] - truth[0], pose[1] - truth[1]),
            trace_epoch=0, message="",
        ))
    return states


def write_scenario_recording(result: ScenarioResult, directory: Path, stem: str) -> Path:
    """Write the run as `directory`/`stem`.mcap with recording.SessionRecorder; its path.

    stem: letters, digits, '.', '_', '-' (a recording name, recording.NAME_PATTERN)."""
    name = f"{stem}.mcap"
    if not NAME_PATTERN.match(name):
        raise ValueError(f"recording stem {stem!r} must be letters, digits, '.', '_' or '-'")
    states = scenario_states(result)
    directory = Path(directory)
    geometry = RoverGeometry.archimede(result.config["wheel_set"])
    # The queue holds the whole run: record() never drops, and the recording is the run, whole.
    recorder = SessionRecorder(directory, geometry=geometry, queue_size=max(16, len(states) + 16), fsync=False)
    recorder.start(scenario_meta(result))
    for state in states:
        if not recorder.record(state):
            raise RuntimeError(f"the recorder refused a tick of {stem}: {recorder.status()}")
    info = recorder.stop()
    if info is None or recorder.status()["error"]:
        raise RuntimeError(f"the recording of {stem} failed: {recorder.status()['error']}")
    target = directory / name
    (directory / info.name).replace(target)
    return target
