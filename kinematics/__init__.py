"""The Archimede rover's kinematic model: geometry, drive modes, admissible ICRs (S+),
projection, inverse and forward kinematics, odometry and the steering-transition planner.

Conventions: REP-103 body frame (x forward, y left, z up); wheel order FL, FR, RL, RR; SI
units and radians; body twist [vx m/s, vy m/s, wz rad/s], CCW positive; steering angle delta_i
is the rolling direction (cos, sin) from +x, CCW positive; wheel speed omega_i [rad/s] positive
rolls along delta_i. Pure numpy (and shapely for the polygons); no I/O, no threads.
"""

from .geometry import RoverGeometry
from .modes import DRIVE_MODES, MODE_BY_ROS_NAME, Region, check_mode
from .odometry import Odometry, forward, integrate_se2
from .phases import ControllerConfig, ControlOutput, PhaseController
from .projection import POLICIES, check_policy
from .regions import Regions, regions
from .solve import Solution, admissible, solve
from .transition import plan_transition
from .turning import min_turn_radii, min_turn_radius, unreachable_mode_problem

__all__ = [
    "ControlOutput",
    "ControllerConfig",
    "DRIVE_MODES",
    "MODE_BY_ROS_NAME",
    "POLICIES",
    "Odometry",
    "PhaseController",
    "Region",
    "Regions",
    "RoverGeometry",
    "Solution",
    "admissible",
    "check_mode",
    "check_policy",
    "forward",
    "min_turn_radii",
    "min_turn_radius",
    "unreachable_mode_problem",
    "integrate_se2",
    "plan_transition",
    "regions",
    "solve",
]
