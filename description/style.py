"""What the ICR picture looks like: colours (RGB, 0-255), opacities, sizes [m] and the small
heights [m] that keep overlays from z-fighting the ground. One home for the look, read by the
region pieces (description.drawing), the viser scene (app.scene) and Foxglove's SceneUpdate
(recording.scene), so both viewers show the same picture."""

from __future__ import annotations

import math

#: Region fill colours by kind, and the translation-heading fans.
REGION_COLOURS = {"outer": (30, 100, 230), "inner": (0, 150, 120), "lateral": (230, 130, 0)}
HEADING_COLOUR = (140, 70, 210)
REGION_OPACITY = 0.45
#: Line-shaped sets and single points of a mode's set [m].
REGION_LINE_THICKNESS = 0.035
REGION_POINT_RADIUS = 0.045
#: Translation-heading fans: an annular sector around the rover [m].
HEADING_FAN_RADII = (0.55, 1.25)
#: Heading intervals narrower than this are drawn as lines, not sectors [rad].
HEADING_LINE_WIDTH = math.radians(1.0)

TERRAIN_COLOUR = (214, 196, 160)

ICR_COMMANDED_COLOUR = (225, 60, 50)
ICR_PROJECTED_COLOUR = (30, 170, 80)
ICR_TARGET_COLOUR = (250, 190, 0)
AXLE_COLOUR = (110, 110, 120)
WHEEL_ARROW_COLOUR = (30, 30, 35)
ODOMETRY_TRACE_COLOUR = (255, 120, 0)
TRUTH_TRACE_COLOUR = (35, 40, 55)
SHADOW_COLOUR = (215, 40, 200)
#: The shadow rover's ghost: a translucent box around the wheels, from the ground to base_link.
SHADOW_GHOST_OPACITY = 0.3
SHADOW_GHOST_WHEEL_WIDTH = 0.1  # [m], added to the track for the box width
SHADOW_AXES_LENGTH = 0.3  # [m]
#: The motion preview (app.scene.motion): the ghost where the held command takes the rover at
#: the horizon and its path; the predicted rover on a delayed link and its path from the
#: delayed one. Ghosts are low slabs over the rover's footprint.
PREVIEW_COLOUR = (0, 150, 220)
PREDICTED_COLOUR = (240, 150, 0)
PREVIEW_GHOST_OPACITY = 0.45
PREVIEW_GHOST_HEIGHT = 0.06  # [m]
PREVIEW_PATH_THICKNESS = 0.03
ICR_MARKER_RADIUS = 0.05
#: Line widths [m]: the commanded -> projected ICR segment, the axle lines, an ICR marker's pin.
ICR_PROJECTION_THICKNESS = 0.02
AXLE_THICKNESS = 0.012
ICR_PIN_THICKNESS = 0.012
#: An ICR marker's ring on the ground, radii as multiples of ICR_MARKER_RADIUS.
ICR_RING_RADII = (1.2, 2.0)
#: Wheel velocity arrows [m].
WHEEL_ARROW_SHAFT_RADIUS = 0.012
WHEEL_ARROW_HEAD_RADIUS = 0.03
WHEEL_ARROW_HEAD_LENGTH = 0.06
#: Height of the ball above an ICR marker's ground point [m].
ICR_PIN_HEIGHT = 0.25
#: Wheel arrow length per contact speed [s]: an arrow shows one second of travel.
WHEEL_ARROW_SECONDS = 1.0
#: Arrows shorter than this are hidden rather than drawn as a bare head [m].
WHEEL_ARROW_MIN_LENGTH = 0.01
TRACE_THICKNESS = 0.02

#: Heights above the rover ground plane that keep overlays from z-fighting the ground [m].
LIFT_REGIONS = 0.004
LIFT_LINES = 0.008
LIFT_MARKERS = 0.03
LIFT_TRACES = 0.012
