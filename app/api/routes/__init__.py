"""API routers, one module per concern; each router carries its own prefix and tags.

ROUTERS is the one registry: app.server includes every router listed here, in this order, and
walks them for its 405s. A router left out of it is served by nothing.
"""

from app import relay

from . import (
    analysis,
    calibration,
    description,
    drive,
    estop,
    health,
    kinematics,
    preview,
    recordings,
    replay,
    state,
    teleop,
    whatif,
)

ROUTERS = (
    health.router,
    state.router,
    drive.router,
    estop.router,
    kinematics.router,
    whatif.router,
    preview.router,
    teleop.router,
    description.router,
    recordings.router,
    analysis.router,
    calibration.router,
    calibration.soil_router,
    replay.router,
    relay.router,
)
