"""The Archimede rover's kinematic model: geometry, drive modes, admissible ICRs (S+),
projection, inverse and forward kinematics, odometry and the steering-transition planner.

Conventions: REP-103 body frame (x forward, y left, z up); wheel order FL, FR, RL, RR; SI
units and radians; body twist [vx m/s, vy m/s, wz rad/s], CCW positive; steering angle delta_i
is the rolling direction (cos, sin) from +x, CCW positive; wheel speed omega_i [rad/s] positive
rolls along delta_i. Pure numpy (and shapely for the polygons); no I/O, no threads.
"""

from .geometry import RoverGeometry, archimede_steer_limits, default_geometry
from .modes import DRIVE_MODES, MODE_BY_ROS_NAME, DriveMode, Region, check_mode, get_mode
from .odometry import Odometry, OdometryStep, forward, integrate_se2
from .phases import ControlOutput, ControllerConfig, PhaseController
from .projection import POLICIES, check_policy
from .regions import RegionPolygon, Regions, regions
from .sets import translation_intervals
from .solve import Solution, admissible, icr_of, solve
from .turning import min_turn_radii, min_turn_radius, unreachable_mode_problem
from .transition import STEER_JUMP_THRESHOLD, TransitionPlan, plan_transition, regions_joined

__all__ = [
    "ControlOutput",
    "ControllerConfig",
    "DRIVE_MODES",
    "MODE_BY_ROS_NAME",
    "POLICIES",
    "STEER_JUMP_THRESHOLD",
    "DriveMode",
    "Odometry",
    "PhaseController",
    "OdometryStep",
    "Region",
    "RegionPolygon",
    "Regions",
    "RoverGeometry",
    "Solution",
    "TransitionPlan",
    "admissible",
    "archimede_steer_limits",
    "check_mode",
    "check_policy",
    "default_geometry",
    "forward",
    "get_mode",
    "icr_of",
    "min_turn_radii",
    "min_turn_radius",
    "unreachable_mode_problem",
    "integrate_se2",
    "plan_transition",
    "regions",
    "regions_joined",
    "solve",
    "translation_intervals",
]
