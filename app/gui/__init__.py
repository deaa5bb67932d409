"""The viser side panel: RoverGui (drive controls, readouts, the odometry-error plot, the gap
to a shadow simulation), shared by every tab.

Modules: panel (RoverGui), readouts (the markdown texts, no viser), shadow (reading the shadow
simulation's report from a RoverState and the gap to it), events (a GUI event's request to the
control loop, refused in that tab only; the scene's folder uses it too).
Units: metres, radians, seconds in code; readouts show degrees where a person reads angles.
"""

from .events import call_port, source_of
from .panel import PLOT_MAX_POINTS, RoverGui
from .readouts import format_pose, format_shadow, format_status, format_wheels
from .shadow import has_shadow, rover_reference, shadow_divergence, shadow_pose

__all__ = [
    "PLOT_MAX_POINTS",
    "RoverGui",
    "call_port",
    "format_pose",
    "format_shadow",
    "format_status",
    "format_wheels",
    "has_shadow",
    "rover_reference",
    "shadow_divergence",
    "shadow_pose",
    "source_of",
]
