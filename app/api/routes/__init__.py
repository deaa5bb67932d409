"""API routers, one module per concern; each router carries its own prefix and tags."""

from . import description, drive, estop, health, kinematics, state, teleop

ROUTERS = (
    health.router, state.router, drive.router, estop.router, kinematics.router, teleop.router, description.router,
)
