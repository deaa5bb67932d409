"""API routers, one module per concern; each router carries its own prefix and tags."""

from . import drive, estop, health, kinematics, preview, state, teleop

ROUTERS = (health.router, state.router, drive.router, estop.router, kinematics.router, preview.router, teleop.router)
