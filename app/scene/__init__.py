"""The rover's 3-D scene in viser: the URDF model, the mode's admissible ICRs, the ICRs, traces.

Frames: the world frame is the backend's `odom` frame (REP-103, z up). Everything that belongs to
the rover's kinematics (regions, ICRs, axle lines, wheel velocity arrows) is drawn in the rover's
ground plane: the body frame moved down by the base height, so on a slope it lies on the slope.
Units: metres and radians throughout.

Scene nodes, built once and updated in place:
    /ground/grid, /ground/terrain        ground reference and optional height field
    /rover                               base_link pose (truth, else odometry); URDF below it
    /regions/<mode>/...                  admissible ICR set of the current mode
    /icr/commanded, /icr/projected       requested and achieved ICR, /icr/projection between them
    /icr/axles                           each wheel's axle line, meeting at the ICR when steered
    /icr/target, /icr/target_snapped     the ground point picked by a click and where it snaps
    /wheels/velocity                     wheel contact velocity arrows
    /traces/odometry, /traces/truth,     chunked polylines, cleared on `trace_epoch` changes
    /traces/shadow                       (shadow: the shadow simulation's base_link track)
    /shadow                              ghost of the shadow simulation's rover (only with one)
    /preview/ghost, /preview/path,       the motion preview of the held command or the picked
    /preview/pause                       ICR (app.scene.motion), and its re-steer pause
    /predicted/ghost, /predicted/path    on a delayed link: the rover where a command sent now
                                         takes effect, and the path from the delayed rover

The shadow simulation (`serve --backend rover --shadow-sim`) reports its pose in the backend
status: state.backend_facts.shadow.pose, a Pose3D (x, y, z [m], roll, pitch, yaw [rad]) or None.

Click-to-drive: a click on the ground sets the picked ICR (one for all tabs, like the rover);
the viewer's folder (app.gui.scene_panel, which may use this package; this package imports no
GUI) drives about it while its button is held; a click that misses the ground is told to that tab.

Modules: rover_scene (RoverScene, the thin composition of the parts below and the surface the
runtime and the viewer's folder use), rover_model (the URDF and its joints; joints: the joint
frames in closed form), ground (grid and height field), regions (the mode's admissible set),
icr_markers (ICRs, axle lines, wheel arrows), traces (chunked polylines), shadow (the shadow
simulation's ghost), picking (the picked ICR and driving about it), camera (tabs' cameras),
sent (what a part last sent), geometry (pure numpy: ground plane, click rays, the height-field
mesh), lighting (the lights, no environment map, the rover's matte materials: why, in its
docstring), motion (MotionOverlay, the preview and predictive-display nodes), whatif (the
what-if overlay). The ICR
picture's geometry (polygon fills, fans, axle lines, wheel arrows, a mode's drawable pieces) and
its look are description.drawing and description.style, which Foxglove's SceneUpdate
(recording.scene) draws from too, so both viewers show the same picture.
"""

from description.drawing import annular_sector, axle_segments, region_parts, triangulate_polygon

from .geometry import (
    GroundFrame,
    heightfield_mesh,
    pick_icr,
    ray_plane_intersection,
    world_to_ground,
)
from .rover_scene import RoverScene

__all__ = [
    "GroundFrame",
    "RoverScene",
    "annular_sector",
    "axle_segments",
    "heightfield_mesh",
    "pick_icr",
    "ray_plane_intersection",
    "region_parts",
    "triangulate_polygon",
    "world_to_ground",
]
