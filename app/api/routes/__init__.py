"""API routers, one module per concern; each router carries its own prefix and tags."""

from . import description, drive, estop, health, kinematics, preview, state, teleop, whatif

ROUTERS = (
    health.router, state.router, drive.router, estop.router, kinematics.router, whatif.router, preview.router,
    teleop.router, description.router,
)
