"""The ICR picture as Foxglove SceneUpdates (/archimede/regions), and the robot description
(/robot_description): one builder for the live Foxglove server (app.foxglove_live) and the
recorder (recording.writer), so a live session and its recording show the same picture, and the
same picture as the viser scene: the pieces and the look are description.drawing and
description.style, which app.scene draws from too.

Encoding: the Foxglove SDK's own SceneUpdate type and schema (foxglove.messages, protobuf on
the wire), which Foxglove's 3D panel reads live and from an MCAP file alike.

Frames: every entity is in base_link (BODY_FRAME, the child frame of /tf and the URDF's root
link), frame-locked, on the rover ground plane: base_link moved down by the height of the
differential pivot above flat ground (description.robot.pivot_height). Points [m] in the body
frame, x forward, y left. Entities have fixed ids, so each update replaces the one before:

- "regions": the mode's admissible ICR set (fills, line-shaped sets, points, heading fans);
  metadata names the mode;
- "icr": the commanded and projected ICR (a ball on a pin and a ring on the ground each, as in
  the viser scene), and the segment between them (its last line); absent at infinity or beyond ICR_DRAW_LIMIT;
- "axles": each wheel's axle line, ending where it passes the projected ICR (all four meet
  there once the wheels are steered about it), short stubs while translating;
- "wheel_velocity": each wheel's contact velocity, one second of travel (none when standing).
"""

from __future__ import annotations

import math

import numpy as np
from foxglove.messages import (
    ArrowPrimitive,
    Color,
    KeyValuePair,
    LinePrimitive,
    LinePrimitiveLineType,
    Point3,
    Pose,
    Quaternion,
    SceneEntity,
    SceneUpdate,
    SpherePrimitive,
    Timestamp,
    TriangleListPrimitive,
    Vector3,
)

from backend.state import RoverState
from description.drawing import (
    RegionLines,
    RegionMesh,
    RegionPoint,
    axle_segments,
    finite_icr,
    region_parts,
    wheel_arrows,
)
from description.robot import generate_urdf, pivot_height
from description.style import (
    AXLE_COLOUR,
    AXLE_THICKNESS,
    ICR_COMMANDED_COLOUR,
    ICR_MARKER_RADIUS,
    ICR_PIN_HEIGHT,
    ICR_PIN_THICKNESS,
    ICR_PROJECTED_COLOUR,
    ICR_PROJECTION_THICKNESS,
    ICR_RING_RADII,
    LIFT_LINES,
    LIFT_MARKERS,
    REGION_COLOURS,
    REGION_LINE_THICKNESS,
    REGION_OPACITY,
    REGION_POINT_RADIUS,
    WHEEL_ARROW_COLOUR,
    WHEEL_ARROW_HEAD_LENGTH,
    WHEEL_ARROW_HEAD_RADIUS,
    WHEEL_ARROW_SHAFT_RADIUS,
)
from kinematics import RoverGeometry

from .cdr import encode_string
from .schemas import BODY_FRAME

#: Everything is sent again this often [s of RoverState.time], changed or not: the live server
#: keeps no last message for a client that subscribes later, and a recording opened in the
#: middle needs a recent picture.
SCENE_REPEAT_S = 1.0
#: The overlays (ICRs, axles, arrows) change with every measured tick; they are sent at most
#: this often [Hz], the viser scene's rate.
OVERLAY_RATE_HZ = 30.0
#: Resolution at which a change of the overlays counts [m, rad, rad/s]: far below what shows.
CHANGE_RESOLUTION = 1e-3
#: Commanded and projected ICRs closer than this are one point: no segment between them [m].
SAME_POINT = 1e-6
#: Points of an ICR marker's ring on the ground.
RING_POINTS = 24


def robot_description(geometry: RoverGeometry) -> bytes:
    """The /robot_description message: the URDF of `geometry` (description.robot) as CDR."""
    return encode_string(generate_urdf(geometry))


def _colour(rgb: tuple[int, int, int], alpha: float = 1.0) -> Color:
    return Color(r=rgb[0] / 255.0, g=rgb[1] / 255.0, b=rgb[2] / 255.0, a=alpha)


def _points(array) -> list[Point3]:
    return [Point3(x=float(p[0]), y=float(p[1]), z=float(p[2])) for p in np.asarray(array).reshape(-1, 3)]


def _at(x: float, y: float, z: float, yaw: float = 0.0) -> Pose:
    return Pose(position=Vector3(x=x, y=y, z=z), orientation=Quaternion(z=math.sin(0.5 * yaw), w=math.cos(0.5 * yaw)))


def _sphere(x: float, y: float, z: float, radius: float, colour: Color) -> SpherePrimitive:
    size = Vector3(x=2.0 * radius, y=2.0 * radius, z=2.0 * radius)
    return SpherePrimitive(pose=_at(x, y, z), size=size, color=colour)


def _lift(points_2d, z: float) -> np.ndarray:
    points = np.asarray(points_2d, dtype=float)
    return np.concatenate([points, np.full(points.shape[:-1] + (1,), z)], axis=-1)


class SceneBuilder:
    """The SceneUpdates of one rover; a mode's region primitives are built once and kept."""

    def __init__(self, geometry: RoverGeometry) -> None:
        self._geometry = geometry
        self._wheel_xy = np.asarray(geometry.wheel_positions, dtype=float)
        self._ground_z = -pivot_height(geometry.wheel_radius)  # the ground plane in base_link [m]
        self._ground = _at(0.0, 0.0, self._ground_z)
        self._origin = _at(0.0, 0.0, 0.0)  # a pose on every primitive: an absent one is not identity in protobuf
        self._cache: dict[str, tuple[list, list, list]] = {}
        # The viser scene's ring (an annulus mesh) as a closed line as wide as the annulus: the
        # same look in 24 points instead of 144 triangle corners, at the overlays' 30 Hz.
        inner, outer = (r * ICR_MARKER_RADIUS for r in ICR_RING_RADII)
        angles = np.linspace(0.0, 2.0 * math.pi, RING_POINTS, endpoint=False)
        middle = 0.5 * (inner + outer)
        self._ring = np.stack([middle * np.cos(angles), middle * np.sin(angles), np.full_like(angles, LIFT_LINES)], axis=1)
        self._ring_width = outer - inner

    def _entity(self, entity_id: str, stamp_ns: int, **primitives) -> SceneEntity:
        return SceneEntity(
            timestamp=Timestamp(*divmod(stamp_ns, 1_000_000_000)),
            frame_id=BODY_FRAME,
            id=entity_id,
            frame_locked=True,
            **primitives,
        )

    def _region_primitives(self, mode: str) -> tuple[list, list, list]:
        if mode in self._cache:
            return self._cache[mode]
        triangles, lines, spheres = [], [], []
        for part in region_parts(mode, self._geometry):
            if isinstance(part, RegionMesh):
                points = _points(part.vertices[part.faces.reshape(-1)])
                triangles.append(TriangleListPrimitive(pose=self._ground, points=points, color=_colour(part.colour, REGION_OPACITY)))
            elif isinstance(part, RegionLines):
                lines.append(LinePrimitive(
                    type=LinePrimitiveLineType.LineList, pose=self._ground, thickness=REGION_LINE_THICKNESS,
                    points=_points(part.segments), color=_colour(part.colour),
                ))
            elif isinstance(part, RegionPoint):
                x, y = (float(v) for v in part.position)
                spheres.append(_sphere(x, y, self._ground_z + LIFT_LINES, REGION_POINT_RADIUS, _colour(REGION_COLOURS["inner"])))
        self._cache[mode] = (triangles, lines, spheres)
        return self._cache[mode]

    def regions(self, mode: str, stamp_ns: int) -> SceneEntity:
        """The admissible ICR set of `mode` (ValueError for an unknown mode)."""
        triangles, lines, spheres = self._region_primitives(mode)
        return self._entity(
            "regions", stamp_ns, metadata=[KeyValuePair(key="mode", value=mode)],
            triangles=triangles, lines=lines, spheres=spheres,
        )

    def icrs(self, commanded: tuple[float, float] | None, projected: tuple[float, float] | None, stamp_ns: int) -> SceneEntity:
        """The commanded and projected ICR [m] (None: not drawn) and the segment between them."""
        spheres, lines = [], []
        for icr, rgb in ((commanded, ICR_COMMANDED_COLOUR), (projected, ICR_PROJECTED_COLOUR)):
            if icr is None:
                continue
            colour = _colour(rgb)
            x, y = icr
            spheres.append(_sphere(x, y, self._ground_z + ICR_PIN_HEIGHT, ICR_MARKER_RADIUS, colour))
            pin = _points([[x, y, self._ground_z], [x, y, self._ground_z + ICR_PIN_HEIGHT]])
            lines.append(LinePrimitive(
                type=LinePrimitiveLineType.LineList, pose=self._origin, thickness=ICR_PIN_THICKNESS, points=pin, color=colour,
            ))
            lines.append(LinePrimitive(
                type=LinePrimitiveLineType.LineLoop, pose=self._origin, thickness=self._ring_width,
                points=_points(self._ring + (x, y, self._ground_z)), color=colour,
            ))
        if commanded is not None and projected is not None and math.dist(commanded, projected) > SAME_POINT:
            segment = _points(_lift([commanded, projected], self._ground_z + LIFT_LINES))
            lines.append(LinePrimitive(
                type=LinePrimitiveLineType.LineList, pose=self._origin, thickness=ICR_PROJECTION_THICKNESS, points=segment,
                color=_colour(ICR_COMMANDED_COLOUR),
            ))
        return self._entity("icr", stamp_ns, spheres=spheres, lines=lines)

    def axles(self, steer, projected: tuple[float, float] | None, stamp_ns: int) -> SceneEntity:
        """Each wheel's axle line for the steering angles `steer` (4,) [rad]."""
        icr = None if projected is None else np.asarray(projected, dtype=float)
        segments = axle_segments(self._wheel_xy, np.asarray(steer, dtype=float), icr)
        line = LinePrimitive(
            type=LinePrimitiveLineType.LineList, pose=self._ground, thickness=AXLE_THICKNESS,
            points=_points(_lift(segments, LIFT_LINES)), color=_colour(AXLE_COLOUR),
        )
        return self._entity("axles", stamp_ns, lines=[line])

    def wheel_velocity(self, steer, speed, stamp_ns: int) -> SceneEntity:
        """Each wheel's contact velocity arrow for `steer` (4,) [rad] and `speed` (4,) [rad/s]."""
        arrows = wheel_arrows(self._wheel_xy, steer, speed, self._geometry.wheel_radius)
        primitives = []
        for tail, tip in [] if arrows is None else arrows:
            dx, dy = tip - tail
            length = math.hypot(dx, dy)
            head = min(WHEEL_ARROW_HEAD_LENGTH, length)
            primitives.append(ArrowPrimitive(
                pose=_at(float(tail[0]), float(tail[1]), self._ground_z + LIFT_MARKERS, math.atan2(dy, dx)),
                shaft_length=length - head,
                shaft_diameter=2.0 * WHEEL_ARROW_SHAFT_RADIUS,
                head_length=head,
                head_diameter=2.0 * WHEEL_ARROW_HEAD_RADIUS,
                color=_colour(WHEEL_ARROW_COLOUR),
            ))
        return self._entity("wheel_velocity", stamp_ns, arrows=primitives)


def _rounded(values) -> tuple:
    return tuple(round(float(v) / CHANGE_RESOLUTION) for v in values)


class SceneStream:
    """Decides which SceneUpdates a stream of RoverStates needs, and builds them: the regions on a
    mode change, the overlays when they change (at most OVERLAY_RATE_HZ), everything again every
    SCENE_REPEAT_S and after resend(). Times are RoverState.time [s], so a recording's picture
    does not depend on how fast it was written. One thread at a time (the caller's)."""

    def __init__(self, geometry: RoverGeometry, repeat_s: float = SCENE_REPEAT_S, overlay_rate_hz: float = OVERLAY_RATE_HZ) -> None:
        if not (repeat_s > 0 and overlay_rate_hz > 0):
            raise ValueError(f"repeat_s [s] and overlay_rate_hz [Hz] must be positive, got {repeat_s!r}, {overlay_rate_hz!r}")
        self.builder = SceneBuilder(geometry)
        self._repeat_s = float(repeat_s)
        self._overlay_period = 1.0 / overlay_rate_hz
        self._mode: str | None = None
        self._overlay_key: tuple | None = None
        self._repeat_at = -math.inf
        self._overlay_at = -math.inf
        self._last_time = -math.inf

    def resend(self) -> None:
        """Send everything with the next state (a client has just subscribed)."""
        self._repeat_at = -math.inf

    def update(self, state: RoverState, stamp_ns: int) -> bytes | None:
        """The encoded SceneUpdate to log with `state` at `stamp_ns` [ns], or None when nothing
        changed. A state whose mode is unknown draws no regions (and raises nothing)."""
        t = float(state.time)
        if t < self._last_time:  # the clock went back (a new session in the same stream)
            self._repeat_at = self._overlay_at = -math.inf
        self._last_time = t
        repeat = t - self._repeat_at >= self._repeat_s
        entities = []
        if repeat or state.mode != self._mode:
            try:
                entities.append(self.builder.regions(state.mode, stamp_ns))
            except ValueError:
                pass
            self._mode = state.mode
        commanded, projected = finite_icr(state.icr_commanded), finite_icr(state.icr)
        wheels = state.wheels if len(state.wheels) == 4 else ()
        steer = [w.steer for w in wheels] or [0.0] * 4
        speed = [w.speed for w in wheels] or [0.0] * 4
        key = (commanded and _rounded(commanded), projected and _rounded(projected), _rounded(steer), _rounded(speed))
        if repeat or (key != self._overlay_key and t - self._overlay_at >= self._overlay_period):
            entities += [
                self.builder.icrs(commanded, projected, stamp_ns),
                self.builder.axles(steer, projected, stamp_ns),
                self.builder.wheel_velocity(steer, speed, stamp_ns),
            ]
            self._overlay_key, self._overlay_at = key, t
        if repeat:
            self._repeat_at = t
        return SceneUpdate(entities=entities).encode() if entities else None
