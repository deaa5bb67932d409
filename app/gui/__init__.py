"""The viser side panel: RoverGui (drive controls, readouts, the odometry-error plot, the gap
to a shadow simulation), shared by every tab.

Modules: panel (RoverGui), scene_panel (ScenePanel, the viewer's "Scene and click-to-drive"
folder and each tab's click-to-drive line), whatif (WhatIfPanel), readouts (the markdown texts,
no viser), shadow (the gap to a shadow simulation), events (a GUI event's request to the control
loop, refused in that tab only).

This package stands above app.scene: it may use the scene's public surface; the scene imports
nothing of it (an import-linter contract in pyproject.toml).
Units: metres, radians, seconds in code; readouts show degrees where a person reads angles.
"""

from .events import call_port, source_of
from .panel import PLOT_MAX_POINTS, RoverGui
from .readouts import format_pose, format_shadow, format_status, format_wheels
from .scene_panel import PICK_READOUT_LABEL, SceneControls, ScenePanel, format_pick, scene_controls
from .shadow import has_shadow, rover_reference, shadow_divergence, shadow_pose

__all__ = [
    "PICK_READOUT_LABEL",
    "PLOT_MAX_POINTS",
    "RoverGui",
    "SceneControls",
    "ScenePanel",
    "call_port",
    "format_pick",
    "format_pose",
    "format_shadow",
    "format_status",
    "format_wheels",
    "has_shadow",
    "rover_reference",
    "scene_controls",
    "shadow_divergence",
    "shadow_pose",
    "source_of",
]
