"""SimWorld: the synchronous PyBullet simulation of the Archimede (no thread).
Longer than 500 lines because building, actuating, stepping and reading the world all act on
one physics client and the rover's joint indices it holds.

Fixed 240 Hz steps on a DIRECT client of its own, stepped only by `step()`: the same commands at
the same step indices give bitwise identical results (fresh world or after `reset()`).
Conventions: REP-103, wheel order FL, FR, RL, RR, SI units, radians; time is simulation time [s]
since the end of the last reset's settling.

Actuators are the XM430 servos: steering in position control (stall torque 4.1 N m, speed
4.8 rad/s, goals clamped to each joint's limits), drive wheels in velocity control (4.1 N m,
goals clamped to +-4.8 rad/s). On a deformable soil the drive goals pass through the
Janosi-Hanamoto slip model (sim/soils.py): the wheel rolls at omega * (1 - s) while its
encoder reports omega.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pybullet as p

from backend.interface import WHEEL_NAMES, Pose3D, Telemetry
from description.robot import WHEEL_WIDTH, footprint_radius, pivot_height, urdf_path
from description.terrain import FlatTerrain, HeightfieldTerrain, Terrain
from kinematics.geometry import ARCHIMEDE_SERVO_TORQUE, RoverGeometry
from kinematics.pose import checked_pose
from kinematics.rotations import quat_from_matrix, to_xyzw
from sim.sensors import Encoders, SensorConfig
from sim.soils import MIN_NORMAL_FORCE, SlipModel, Soil, resolve_ground
from sim.terrain import build_terrain

#: Physics step [s] (240 Hz), fixed.
DT = 1.0 / 240.0
#: Contacts with the ground farther from touching than this [m] are not solved (see reset()).
CONTACT_PROCESSING_THRESHOLD = 0.0
#: Gap between the wheels and the ground when the rover is placed [m].
SPAWN_CLEARANCE = 0.003
#: Below this goal [rad/s] a wheel counts as stopped (no slip, no compaction resistance).
STOPPED_WHEEL_SPEED = 1e-3
#: The slip model reads the contacts and sets the wheel motors every this many steps (48 Hz),
#: and at once when a drive goal changes. Its inputs are low-pass filtered over
#: slip_time_constant (0.1 s, about 24 steps), so sampling them at 48 Hz changes the slip by
#: far less than its scenario tolerances, and the model's Python work (about as long as a
#: physics step) is paid a fifth as often. Odd, so that the solver's period-2 swing of the
#: drive torque between the axles is not sampled at one phase only.
SLIP_UPDATE_STEPS = 5
#: Divergence check period [steps] and limits: a base speed [m/s] or position [m] beyond these
#: means the physics blew up.
DIVERGENCE_CHECK_STEPS = 24
DIVERGENCE_SPEED = 50.0
DIVERGENCE_POSITION = 1.0e3
#: A world is still (is_still) when its body moves slower than this [m/s, rad/s] and each wheel
#: turns slower than this [rad/s], and each steering joint is within STILL_STEER [rad] of its goal.
STILL_SPEED = 1e-3
STILL_STEER = 1e-3
#: A base this far below the terrain surface [m] has fallen off it (past a heightfield's edge).
FALL_DEPTH = 1.0
#: Gear-constraint strength tying the two bogie pivots [N m] and its position correction [-].
BOGIE_GEAR_FORCE = 200.0
BOGIE_GEAR_ERP = 0.2
#: Ratio of the bogie gear: in PyBullet's JOINT_GEAR, +1 makes the two joints turn in opposite
#: directions (measured; -1 makes them turn together, i.e. no differential).
BOGIE_GEAR_RATIO = 1.0
#: Solver iterations per step when SimConfig.solver_iterations is None. On planes the solver
#: converges in ~15 (level) to 35-62 (inclines) iterations. On the rough heightfield it stagnates
#: (residual ~5e-3 from iteration 10 to 50; ~300 reach PyBullet's threshold): iterations 31-50
#: moved a 2.1 m drive's end by 0.8-1.0 mm, its 50-iteration end being 1.8-11 mm from the
#: converged one (3 seeds), for a third of the step's cost.
SOLVER_ITERATIONS = 50
HEIGHTFIELD_SOLVER_ITERATIONS = 30
#: Steering servo position-loop gains (PyBullet POSITION_CONTROL, dimensionless).
STEER_POSITION_GAIN = 0.3
STEER_VELOCITY_GAIN = 1.0
_URDF_FLAGS = p.URDF_USE_IMPLICIT_CYLINDER | p.URDF_USE_INERTIA_FROM_FILE


class SimulationDiverged(RuntimeError):
    """The physics state went non-finite or absurd; the world needs a reset."""


@dataclasses.dataclass(frozen=True)
class SimConfig:
    """What to simulate.

    terrain: FlatTerrain(), InclineTerrain(slope, heading) or HeightfieldTerrain(seed, ...).
    soil: "hard", "tephra", "eac1a", a paper setup "A" (tephra, low grousers) / "B" (EAC-1A,
        high grousers), or a sim.soils.Soil (a soil file's). wheel_set: "low_grousers" |
        "high_grousers" | None (the setup's, else low grousers).
    sensors: the encoder model. start_pose: (x [m], y [m], yaw [rad]) in the world frame.
    solver_iterations: PyBullet constraint-solver iterations per step [-], 5..200; None (the
        default): SOLVER_ITERATIONS, or HEIGHTFIELD_SOLVER_ITERATIONS on a heightfield.
    settle_time: time the rover stands, wheels held, after a reset before time 0 [s], 0..5.
    slip_time_constant: low-pass time constant of the slip model's inputs (drive force, normal
        force) [s], 0.005..2.
    soil_seed: seed of the soil's strength field (sim/soils.py), an int.
    geometry, urdf: an edited rover (the wheel set's wheels) and the file generate_urdf wrote for it.
    """

    terrain: Terrain = FlatTerrain()
    soil: str | Soil = "hard"
    wheel_set: str | None = None
    sensors: SensorConfig = SensorConfig()
    start_pose: tuple[float, float, float] = (0.0, 0.0, 0.0)
    solver_iterations: int | None = None
    settle_time: float = 0.5
    slip_time_constant: float = 0.1
    soil_seed: int = 0
    geometry: RoverGeometry | None = None
    urdf: str | None = None

    def __post_init__(self) -> None:
        resolve_ground(self.soil, self.wheel_set)  # raises ValueError naming the choices
        if (self.geometry is None) != (self.urdf is None):
            raise ValueError("geometry and urdf go together: an edited rover needs the URDF generated for it")
        if checked_pose(self.start_pose, self.pose_extent, "the terrain's extent (start_pose)") is None:
            raise ValueError("start_pose must be (x [m], y [m], yaw [rad]), got None")
        if self.solver_iterations is not None and not (
            isinstance(self.solver_iterations, int) and 5 <= self.solver_iterations <= 200
        ):
            raise ValueError(f"solver_iterations must be an int in [5, 200] or None, got {self.solver_iterations!r}")
        if not (math.isfinite(self.settle_time) and 0.0 <= self.settle_time <= 5.0):
            raise ValueError(f"settle_time must be in [0, 5] s, got {self.settle_time!r}")
        if not isinstance(self.soil_seed, int):
            raise ValueError(f"soil_seed must be an int, got {self.soil_seed!r}")
        if not (math.isfinite(self.slip_time_constant) and 0.005 <= self.slip_time_constant <= 2.0):
            raise ValueError(f"slip_time_constant must be in [0.005, 2] s, got {self.slip_time_constant!r}")

    @property
    def iterations(self) -> int:
        """The solver iterations per step this config runs [-] (solver_iterations resolved)."""
        if self.solver_iterations is not None:
            return self.solver_iterations
        return HEIGHTFIELD_SOLVER_ITERATIONS if isinstance(self.terrain, HeightfieldTerrain) else SOLVER_ITERATIONS

    @property
    def pose_extent(self) -> float:
        """How far from the origin a pose may put the rover [m] (|x|, |y|): the terrain's extent
        for this rover's footprint (description.terrain, its one home)."""
        geometry = self.geometry if self.geometry is not None else RoverGeometry.archimede(self.ground[1])
        return self.terrain.pose_extent(footprint_radius(geometry))

    def checked_pose(self, pose) -> tuple[float, float, float] | None:
        """A reset pose (x [m], y [m], yaw [rad]) checked against pose_extent (None stays None);
        ValueError naming the coordinate and the bound."""
        return checked_pose(pose, self.pose_extent)

    @property
    def ground(self) -> tuple[Soil, str]:
        """(Soil, wheel set) after resolving setup names."""
        return resolve_ground(self.soil, self.wheel_set)

    def describe(self) -> dict:
        soil, wheel_set = self.ground
        return {"terrain": self.terrain.describe(), "soil": soil.name, "wheel_set": wheel_set}


@dataclasses.dataclass(frozen=True)
class SensorReading:
    """What the encoders report at `stamp` [s]: steer [rad], cumulative wheel_angle [rad], wheel_rate [rad/s]."""

    stamp: float
    steer: np.ndarray
    wheel_angle: np.ndarray
    wheel_rate: np.ndarray


@dataclasses.dataclass(frozen=True)
class TruthState:
    """Ground truth: pose (world), position and velocity (world) [m, m/s], twist (body frame)
    [m/s, rad/s], rotation R_world_body (3, 3)."""

    pose: Pose3D
    position: np.ndarray
    velocity_world: np.ndarray
    twist_body: np.ndarray  # [vx, vy, vz, wx, wy, wz]
    rotation: np.ndarray


class SimWorld:
    """The Archimede on a terrain, stepped synchronously.

    Use as a context manager or call `close()`. Not thread-safe: one thread owns it (SimBackend
    wraps it in its own thread).
    """

    def __init__(self, config: SimConfig | None = None) -> None:
        self.config = config if config is not None else SimConfig()
        self.soil, self.wheel_set = self.config.ground
        self.geometry = self.config.geometry if self.config.geometry is not None else RoverGeometry.archimede(self.wheel_set)
        self._urdf = self.config.urdf if self.config.urdf is not None else str(urdf_path(self.wheel_set))
        self._slip_model = self._slip_model_for(self.soil, self.config.soil_seed)
        self._encoders = Encoders(self.config.sensors)
        # The filter's gain per update of the slip model (one every SLIP_UPDATE_STEPS steps).
        update_period = SLIP_UPDATE_STEPS * DT
        self._alpha = update_period / (self.config.slip_time_constant + update_period)
        self._client = p.connect(p.DIRECT)
        if self._client < 0:
            raise RuntimeError("PyBullet could not open a DIRECT client")
        self._closed = False
        try:
            self.reset(self.config.start_pose)
        except Exception:
            self.close()
            raise

    # -- lifecycle ------------------------------------------------------------------------------
    def __enter__(self) -> SimWorld:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        """Disconnect the physics client. Idempotent."""
        if not self._closed:
            self._closed = True
            p.disconnect(physicsClientId=self._client)

    @property
    def client(self) -> int:
        """The PyBullet physics client id (pass it as physicsClientId)."""
        return self._client

    def set_soil(self, soil: Soil) -> None:
        """Simulate `soil` from the next reset() on, with the same wheel set and geometry."""
        self.config = dataclasses.replace(self.config, soil=soil, wheel_set=self.wheel_set)
        self.soil, _ = self.config.ground
        self._slip_model = self._slip_model_for(self.soil, self.config.soil_seed)

    def _slip_model_for(self, soil: Soil, seed: int) -> SlipModel | None:
        return SlipModel(soil, self.wheel_set, self.geometry.wheel_radius, WHEEL_WIDTH, seed=seed) if soil.deformable else None

    def reset(self, pose: tuple[float, float, float] | None = None) -> None:
        """Rebuild the world with the rover at pose (x [m], y [m], yaw [rad]) (default: the start pose), stopped.

        The rover stands for settle_time with its wheels held, then time and the encoders restart at 0.
        """
        x, y, yaw = self.config.checked_pose(self.config.start_pose if pose is None else pose)
        cid = self._client
        p.resetSimulation(physicsClientId=cid)
        p.setPhysicsEngineParameter(
            fixedTimeStep=DT, numSubSteps=0, numSolverIterations=self.config.iterations, physicsClientId=cid
        )
        p.setGravity(0.0, 0.0, -9.81, physicsClientId=cid)
        terrain = self.config.terrain
        self.ground_id = build_terrain(terrain, cid)
        # Only touching or penetrating contacts enter the solver (Bullet's default also solves
        # every speculative one within the breaking threshold). A wheel on a heightfield has up
        # to four contacts with neighbouring triangles, most of them up to 3 mm short of touching: solving
        # those doubled the step's cost and moved the end pose of a 4 s drive by < 0.5 mm.
        p.changeDynamics(
            self.ground_id, -1, lateralFriction=self.soil.contact_friction,
            contactProcessingThreshold=CONTACT_PROCESSING_THRESHOLD, physicsClientId=cid,
        )

        base_position, base_orientation = self._spawn_pose(x, y, yaw)
        self.rover_id = p.loadURDF(
            self._urdf, base_position, base_orientation, flags=_URDF_FLAGS, physicsClientId=cid
        )
        joints = {
            p.getJointInfo(self.rover_id, i, physicsClientId=cid)[1].decode(): i
            for i in range(p.getNumJoints(self.rover_id, physicsClientId=cid))
        }
        self.joint_index = joints
        self._wheel_joints = [joints[f"{w}_wheel_joint"] for w in WHEEL_NAMES]
        self._steer_joints = [joints[f"{w}_steer_joint"] for w in WHEEL_NAMES]
        self._bogie_joints = [joints["left_bogie_joint"], joints["right_bogie_joint"]]
        self._read_joints = self._wheel_joints + self._steer_joints
        self._wheel_link_slot = {link: i for i, link in enumerate(self._wheel_joints)}
        for joint in self._bogie_joints:
            p.setJointMotorControl2(self.rover_id, joint, p.VELOCITY_CONTROL, force=0.0, physicsClientId=cid)
        gear = p.createConstraint(
            self.rover_id, self._bogie_joints[0], self.rover_id, self._bogie_joints[1], p.JOINT_GEAR,
            (0, 1, 0), (0, 0, 0), (0, 0, 0), physicsClientId=cid,
        )
        p.changeConstraint(gear, gearRatio=BOGIE_GEAR_RATIO, maxForce=BOGIE_GEAR_FORCE, erp=BOGIE_GEAR_ERP, physicsClientId=cid)
        for link in self._wheel_joints:
            # Bullet multiplies the two friction coefficients: the ground carries the soil's.
            p.changeDynamics(self.rover_id, link, lateralFriction=1.0, physicsClientId=cid)

        # Every per-wheel state is built anew here, so a world that went non-finite once is
        # finite again after a reset (nothing of the last run's wheels is carried over).
        self._torque_cap = [ARCHIMEDE_SERVO_TORQUE] * 4
        self._steer_goal = np.zeros(4)
        self._speed_goal = np.zeros(4)
        self._slip = np.zeros(4)
        self._normal_force = [0.0, 0.0, 0.0, 0.0]  # filtered, per wheel [N]
        self._drive_force = 0.0
        self._traction_ratio = 0.0
        self._contact_xy = [(0.0, 0.0)] * 4  # where each wheel last touched the ground [m]
        self._torque = np.zeros(4)
        self._wheel_motor_dirty = True
        self._slip_countdown = 0
        self._clamped = 0
        self._apply_steer_goal()
        self._step_index = 0
        self._read_joint_states()
        self._last_wheel_q = self._wheel_q.copy()
        self._encoder_angle = np.zeros(4)
        self._encoder_rate = np.zeros(4)
        for _ in range(int(round(self.config.settle_time / DT))):
            self._step_once()
        self._step_index = 0
        self._encoder_angle[:] = 0.0
        self._encoders.reset()

    def _spawn_pose(self, x: float, y: float, yaw: float):
        terrain = self.config.terrain
        height = pivot_height(self.geometry.wheel_radius) + SPAWN_CLEARANCE
        # The base sits along the surface normal above its footprint: place the footprint so that
        # the base ends up at (x, y).
        normal = terrain.normal(x, y)
        foot_x, foot_y = x - normal[0] * height, y - normal[1] * height
        normal = terrain.normal(foot_x, foot_y)
        foot = np.array([foot_x, foot_y, terrain.height(foot_x, foot_y)])
        # Body x in the ground's tangent plane, straight above the heading: the body's ZYX yaw is then `yaw`.
        heading = np.array([math.cos(yaw), math.sin(yaw), 0.0])
        x_axis = heading + np.array([0.0, 0.0, -heading.dot(normal) / normal[2]])
        x_axis /= np.linalg.norm(x_axis)
        y_axis = np.cross(normal, x_axis)
        rotation = np.column_stack([x_axis, y_axis, normal])
        return tuple(foot + normal * height), to_xyzw(quat_from_matrix(rotation))

    # -- commands -------------------------------------------------------------------------------
    def command(self, steer, wheel_speed) -> None:
        """Set the servo goals: steer (4,) [rad] and wheel_speed (4,) [rad/s], positive rolls along the steer angle.

        Goals outside a joint's range or beyond the servo speed are clamped, as the servos'
        limit registers do (counted in `clamped_commands`). Non-finite goals raise ValueError.
        """
        steer = np.asarray(steer, dtype=float).reshape(-1)
        speed = np.asarray(wheel_speed, dtype=float).reshape(-1)
        if steer.shape != (4,) or speed.shape != (4,):
            raise ValueError(f"steer and wheel_speed must have 4 values (FL, FR, RL, RR), got {steer.shape}, {speed.shape}")
        if not (np.all(np.isfinite(steer)) and np.all(np.isfinite(speed))):
            raise ValueError(
                f"steer and wheel_speed must be finite, got {steer.tolist()}, {speed.tolist()}; send a stop instead"
            )
        limits = self.geometry.steer_limits
        cap = self.geometry.max_wheel_speed
        steer_c = np.clip(steer, limits[:, 0], limits[:, 1])
        speed_c = np.clip(speed, -cap, cap)
        if np.any(steer_c != steer) or np.any(speed_c != speed):
            self._clamped += 1
        if np.any(steer_c != self._steer_goal):
            self._steer_goal = steer_c
            self._apply_steer_goal()
        if np.any(speed_c != self._speed_goal):
            self._speed_goal = speed_c
            self._wheel_motor_dirty = True

    def stop_wheels(self) -> None:
        """Zero the drive goals; steering holds its goal."""
        if np.any(self._speed_goal != 0.0):
            self._speed_goal = np.zeros(4)
            self._wheel_motor_dirty = True

    def _apply_steer_goal(self) -> None:
        # setJointMotorControlArray has no maxVelocity: one call per joint to cap the servo rate.
        for joint, goal in zip(self._steer_joints, self._steer_goal, strict=False):
            p.setJointMotorControl2(
                self.rover_id, joint, p.POSITION_CONTROL, targetPosition=float(goal), force=ARCHIMEDE_SERVO_TORQUE,
                maxVelocity=self.geometry.max_steer_rate, positionGain=STEER_POSITION_GAIN,
                velocityGain=STEER_VELOCITY_GAIN, physicsClientId=self._client,
            )

    # -- stepping -------------------------------------------------------------------------------
    def step(self, steps: int = 1) -> None:
        """Advance `steps` fixed steps of DT. Raises SimulationDiverged if the physics blew up."""
        if self._closed:
            raise RuntimeError("this SimWorld is closed")
        for _ in range(steps):
            self._step_once()

    def _update_slip(self) -> None:
        # Python floats: numpy's per-call cost on 4-element arrays was most of this method's time.
        model = self._slip_model
        normal = [0.0, 0.0, 0.0, 0.0]
        where = self._contact_xy
        slots = self._wheel_link_slot
        for contact in p.getContactPoints(bodyA=self.rover_id, physicsClientId=self._client):
            slot = slots.get(contact[3])
            if slot is not None:
                normal[slot] += contact[9]
                where[slot] = contact[6][:2]
        goal = self._speed_goal.tolist()
        # With four velocity-controlled wheels on rigid contacts the torque split between them is
        # statically indeterminate (the solver moves it between the axles from step to step), but
        # the total is not: the model takes the rover's net drive force, shared in proportion to
        # each wheel's thrust limit (equal mobilisation, which identical wheels reach in steady
        # state). Inputs are low-pass filtered; the JH inverse of raw spikes would saturate.
        net_torque = sum(t if g > 0.0 else -t for t, g in zip(self._torque.tolist(), goal, strict=False) if g != 0.0)
        alpha, filtered = self._alpha, self._normal_force
        for i, n in enumerate(normal):
            filtered[i] += alpha * (n - filtered[i])
        self._drive_force += alpha * (net_torque / self.geometry.wheel_radius - self._drive_force)
        rolling = [i for i in range(4) if abs(goal[i]) > STOPPED_WHEEL_SPEED and filtered[i] > MIN_NORMAL_FORCE]
        self._traction_ratio = (
            model.traction_ratio(self._drive_force, [filtered[i] for i in rolling], [where[i] for i in rolling])
            if rolling else 0.0
        )
        slip = model.slip(self._traction_ratio) if rolling else 0.0
        slips = [slip if i in rolling else 0.0 for i in range(4)]
        self._slip = np.array(slips)
        p.setJointMotorControlArray(
            self.rover_id, self._wheel_joints, p.VELOCITY_CONTROL,
            targetVelocities=[g * (1.0 - s) for g, s in zip(goal, slips, strict=False)], forces=self._torque_cap,
            physicsClientId=self._client,
        )

    def _step_once(self) -> None:
        if self._slip_model is not None:
            if self._slip_countdown == 0 or self._wheel_motor_dirty:
                self._update_slip()
                self._slip_countdown = SLIP_UPDATE_STEPS
            self._slip_countdown -= 1
        elif self._wheel_motor_dirty:
            p.setJointMotorControlArray(
                self.rover_id, self._wheel_joints, p.VELOCITY_CONTROL, targetVelocities=self._speed_goal.tolist(),
                forces=self._torque_cap, physicsClientId=self._client,
            )
        self._wheel_motor_dirty = False
        p.stepSimulation(physicsClientId=self._client)
        self._step_index += 1
        self._read_joint_states()
        scale = 1.0 / (1.0 - self._slip)
        self._encoder_angle += (self._wheel_q - self._last_wheel_q) * scale
        self._encoder_rate = self._wheel_qd * scale
        self._last_wheel_q = self._wheel_q
        if self._step_index % DIVERGENCE_CHECK_STEPS == 0:
            self._check_divergence()

    def is_still(self) -> bool:
        """True when nothing would move if the world stepped on: no wheel is asked to turn, the
        steering sits on its goal, and the body and wheels are at rest (within STILL_SPEED)."""
        if np.any(self._speed_goal != 0.0) or np.any(np.abs(self._steer_q - self._steer_goal) > STILL_STEER):
            return False
        if np.any(np.abs(self._wheel_qd) > STILL_SPEED):
            return False
        velocity, angular = p.getBaseVelocity(self.rover_id, physicsClientId=self._client)
        return max(map(abs, velocity)) < STILL_SPEED and max(map(abs, angular)) < STILL_SPEED

    def rest(self, steps: int) -> None:
        """Let `steps` steps of time pass without stepping the physics: for a world that
        is_still(), where stepping would change nothing but the clock."""
        if steps < 0:
            raise ValueError(f"steps must be >= 0, got {steps!r}")
        self._step_index += steps

    def _read_joint_states(self) -> None:
        states = p.getJointStates(self.rover_id, self._read_joints, physicsClientId=self._client)
        values = np.array([s[:2] + (s[3],) for s in states])
        self._wheel_q = values[:4, 0]
        self._wheel_qd = values[:4, 1]
        self._torque = values[:4, 2]
        self._steer_q = values[4:, 0]

    def _check_divergence(self) -> None:
        position, _ = p.getBasePositionAndOrientation(self.rover_id, physicsClientId=self._client)
        velocity, _ = p.getBaseVelocity(self.rover_id, physicsClientId=self._client)
        pos = np.asarray(position)
        # math.hypot, not np.linalg.norm: BLAS releases the GIL, and a sim thread that drops and
        # retakes it every few steps starves the process's other threads (sim/NOTES.md).
        speed = math.hypot(*velocity)
        finite = bool(np.all(np.isfinite(pos))) and math.isfinite(speed)
        if not finite or np.max(np.abs(pos)) > DIVERGENCE_POSITION or speed > DIVERGENCE_SPEED:
            raise SimulationDiverged(
                f"physics diverged at step {self._step_index}: base position {pos.tolist()} m, speed "
                f"{speed:.3g} m/s; reset the simulation"
            )
        if pos[2] < self.config.terrain.height(pos[0], pos[1]) - FALL_DEPTH:
            raise SimulationDiverged(
                f"the rover fell below the ground at ({pos[0]:.2f}, {pos[1]:.2f}) m (off the edge of the "
                f"terrain?); reset the simulation"
            )

    # -- readings -------------------------------------------------------------------------------
    @property
    def step_index(self) -> int:
        """Steps since the end of the last reset's settling."""
        return self._step_index

    @property
    def time(self) -> float:
        """Simulation time since the end of the last reset's settling [s]."""
        return self._step_index * DT

    @property
    def clamped_commands(self) -> int:
        """How many commands since reset had goals outside the joint ranges or speed caps."""
        return self._clamped

    @property
    def slip(self) -> np.ndarray:
        """(4,) slip the soil model applies now [-] (zeros on rigid ground)."""
        return self._slip.copy()

    @property
    def steer_goal(self) -> np.ndarray:
        return self._steer_goal.copy()

    @property
    def wheel_speed_goal(self) -> np.ndarray:
        return self._speed_goal.copy()

    def sensors(self) -> SensorReading:
        """The encoders' readings now (see sim/sensors.py). Odometry must use only these."""
        steer, angle, rate = self._encoders.read(self._steer_q, self._encoder_angle, self._encoder_rate)
        return SensorReading(stamp=self.time, steer=steer, wheel_angle=angle, wheel_rate=rate)

    def joint_truth(self) -> dict[str, np.ndarray]:
        """Simulator-side values (not sensors): steer [rad], physical wheel rate [rad/s], drive
        torque [N m], slip [-], filtered wheel normal force [N] and traction ratio [-] of the slip
        model (zeros on rigid ground), bogie angles [rad] (left, right)."""
        bogie = p.getJointStates(self.rover_id, self._bogie_joints, physicsClientId=self._client)
        return {
            "steer": self._steer_q.copy(),
            "wheel_rate": self._wheel_qd.copy(),
            "torque": self._torque.copy(),
            "slip": self._slip.copy(),
            "normal_force": np.array(self._normal_force),
            "traction_ratio": np.array(self._traction_ratio),
            "bogie": np.array([bogie[0][0], bogie[1][0]]),
        }

    def truth(self) -> TruthState:
        """Ground truth of the body (base_link, the bogie pivot)."""
        cid = self._client
        position, orientation = p.getBasePositionAndOrientation(self.rover_id, physicsClientId=cid)
        velocity, angular = p.getBaseVelocity(self.rover_id, physicsClientId=cid)
        rotation = np.array(p.getMatrixFromQuaternion(orientation)).reshape(3, 3)
        roll, pitch, yaw = p.getEulerFromQuaternion(orientation)
        v_world = np.asarray(velocity)
        twist = np.concatenate([rotation.T @ v_world, rotation.T @ np.asarray(angular)])
        return TruthState(
            pose=Pose3D(position[0], position[1], position[2], roll, pitch, yaw),
            position=np.asarray(position),
            velocity_world=v_world,
            twist_body=twist,
            rotation=rotation,
        )

    def telemetry(self, received: float) -> Telemetry:
        """Sensors and truth as the backend interface's Telemetry; received: time.monotonic() [s]."""
        reading = self.sensors()
        truth = self.truth()
        return Telemetry(
            stamp=reading.stamp,
            received=received,
            steer=reading.steer,
            wheel_angle=reading.wheel_angle,
            wheel_rate=reading.wheel_rate,
            truth_pose=truth.pose,
            truth_twist=truth.twist_body,
        )
