"""The Archimede robot description (URDF, primitive geometry), generated from RoverGeometry.

One file per wheel set is checked in beside this module (`archimede_low_grousers.urdf`,
`archimede_high_grousers.urdf`); PyBullet and the viser scene both load that same file through
`urdf_path()`. Regenerate after a geometry change with `python -m description.robot`; a test
checks the files against `generate_urdf()`.

Frames (REP-103, x forward, y left, z up): `base_link` sits on the differential pivot, at the
body's centre. Each side leg (`left_leg` carries FL and RL, `right_leg` FR and RR) pivots about
the body's lateral (y) axis through `{left,right}_bogie_joint`; the simulator couples the two
pivots with a gear constraint so that one leg pitches up when the other pitches down. Each leg
end carries a steering joint `{fl,fr,rl,rr}_steer_joint` (vertical axis through the wheel
centre, the real asymmetric limits) and a drive joint `{fl,fr,rl,rr}_wheel_joint` (continuous,
about the wheel's y axis: a positive rate rolls the wheel along its steering direction).

Geometry is primitive: boxes for the body, beams and steering units, cylinders for the wheels
(visual). Collision shapes are the body box and one sphere of the wheel radius per wheel (see
the comment at the wheel collision for why not the cylinder).

From the paper (ROVER_MODEL.md section 1): wheel positions, wheel radius per set, steering
limits, body mass 1.61 kg, leg mass 1.58 kg (leg + two steering units + two wheels), height
0.35 m (setup A wheels), servo torque 4.1 N m and speed 4.8 rad/s. Assumed here (not in the
paper): the split of a leg's mass between beam, steering units and wheels, the wheel width, the
body and beam boxes, and the bogie travel.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from pathlib import Path

from backend.interface import WHEEL_NAMES
from kinematics.geometry import (
    ARCHIMEDE_BODY_MASS,
    ARCHIMEDE_HEIGHT,
    ARCHIMEDE_LEG_MASS,
    ARCHIMEDE_SERVO_TORQUE,
    ARCHIMEDE_WHEEL_RADIUS,
    RoverGeometry,
)

#: The Archimede wheel sets, setup A's first: the one list of their names, for the URDF files,
#: the settings' and CLIs' choices and the checks (the keys of kinematics' wheel-radius table).
WHEEL_SETS: tuple[str, ...] = tuple(ARCHIMEDE_WHEEL_RADIUS)

#: Wheel width [m] (assumed; the paper gives diameters only).
WHEEL_WIDTH = 0.060
#: Mass of one wheel with its drive servo and hub [kg] (assumed split of the paper's leg mass).
WHEEL_MASS = 0.25
#: Mass of one steering unit: servo, bracket and fork [kg] (assumed split).
STEER_UNIT_MASS = 0.15
#: Leg beam mass [kg]: what is left of the paper's 1.58 kg leg after two wheels and two steering units.
LEG_BEAM_MASS = ARCHIMEDE_LEG_MASS - 2.0 * (WHEEL_MASS + STEER_UNIT_MASS)
#: Body box [m] (x, y, z), assumed; its top reaches the paper's 0.35 m height with setup A wheels.
BODY_SIZE = (0.300, 0.200, 0.130)
#: Leg beam cross-section [m] (assumed).
BEAM_SECTION = 0.040
#: Steering-unit box [m] (x, y, z), assumed, hung below the beam end.
STEER_UNIT_SIZE = (0.050, 0.050, 0.080)
#: Bogie travel each way [rad] (assumed).
BOGIE_LIMIT = 0.35
#: Vertical drop from the bogie pivot to the wheel centres [m], chosen so that the body top sits
#: at ARCHIMEDE_HEIGHT above flat ground with the setup A wheels.
LEG_DROP = ARCHIMEDE_HEIGHT - BODY_SIZE[2] / 2.0 - ARCHIMEDE_WHEEL_RADIUS["low_grousers"]

_COLOURS = {
    "body": "0.80 0.80 0.78 1",
    "leg": "0.25 0.27 0.30 1",
    "steer": "0.10 0.35 0.75 1",
    "wheel": "0.08 0.08 0.08 1",
}


def urdf_path(wheel_set: str = "low_grousers") -> Path:
    """The checked-in URDF for a wheel set ("low_grousers" setup A, "high_grousers" setup B)."""
    if wheel_set not in WHEEL_SETS:
        raise ValueError(f"wheel_set must be one of {list(WHEEL_SETS)}, got {wheel_set!r}")
    return Path(__file__).parent / f"archimede_{wheel_set}.urdf"


def pivot_height(wheel_radius: float) -> float:
    """Height of base_link (the bogie pivot) above flat ground with the legs level [m]."""
    return wheel_radius + LEG_DROP


def footprint_radius(geometry: RoverGeometry) -> float:
    """How far the rover reaches from base_link in the ground plane [m]: its farthest wheel
    contact centre plus the wheel radius (a wheel may steer to any heading). A terrain's
    pose_extent(footprint) keeps a reset rover wholly on the ground with it."""
    reach = max(math.hypot(float(x), float(y)) for x, y in geometry.wheel_positions)
    return reach + float(geometry.wheel_radius)


def _fmt(*values: float) -> str:
    # Fixed precision keeps the generated file byte-stable across platforms.
    return " ".join(f"{v:.7f}".rstrip("0").rstrip(".") if v != 0 else "0" for v in values)


def _box_inertia(mass: float, size: tuple[float, float, float]) -> tuple[float, float, float]:
    x, y, z = size
    return (mass * (y * y + z * z) / 12.0, mass * (x * x + z * z) / 12.0, mass * (x * x + y * y) / 12.0)


def _inertial(link: ET.Element, mass: float, diag: tuple[float, float, float], xyz=(0.0, 0.0, 0.0)) -> None:
    inertial = ET.SubElement(link, "inertial")
    ET.SubElement(inertial, "origin", xyz=_fmt(*xyz), rpy="0 0 0")
    ET.SubElement(inertial, "mass", value=_fmt(mass))
    ET.SubElement(
        inertial, "inertia", ixx=_fmt(diag[0]), ixy="0", ixz="0", iyy=_fmt(diag[1]), iyz="0", izz=_fmt(diag[2])
    )


def _shape(link: ET.Element, kind: str, geometry: dict, xyz, rpy=(0.0, 0.0, 0.0), colour: str | None = None) -> None:
    element = ET.SubElement(link, kind)
    ET.SubElement(element, "origin", xyz=_fmt(*xyz), rpy=_fmt(*rpy))
    geom = ET.SubElement(element, "geometry")
    (shape_name, attributes), = geometry.items()
    ET.SubElement(geom, shape_name, **attributes)
    if colour is not None:
        material = ET.SubElement(element, "material", name=colour)
        ET.SubElement(material, "color", rgba=_COLOURS[colour])


def _joint(robot: ET.Element, name: str, kind: str, parent: str, child: str, xyz, axis=None, limit=None) -> None:
    joint = ET.SubElement(robot, "joint", name=name, type=kind)
    ET.SubElement(joint, "parent", link=parent)
    ET.SubElement(joint, "child", link=child)
    ET.SubElement(joint, "origin", xyz=_fmt(*xyz), rpy="0 0 0")
    if axis is not None:
        ET.SubElement(joint, "axis", xyz=_fmt(*axis))
    if limit is not None:
        ET.SubElement(joint, "limit", **{k: _fmt(v) for k, v in limit.items()})
    if kind != "fixed":
        ET.SubElement(joint, "dynamics", damping="0", friction="0")


def generate_urdf(geometry: RoverGeometry, name: str | None = None) -> str:
    """The URDF text for a rover geometry (Archimede leg layout, primitive shapes).

    Wheels must be at (+-lx, +-ly) in order FL, FR, RL, RR, as RoverGeometry.from_dimensions
    places them; the left leg carries FL and RL, the right leg FR and RR.
    """
    positions = geometry.wheel_positions
    lx, ly = geometry.half_wheelbase, geometry.half_track
    expected = [[lx, ly], [lx, -ly], [-lx, ly], [-lx, -ly]]
    if not all(math.isclose(a, b, abs_tol=1e-9) for row, ref in zip(positions, expected, strict=False) for a, b in zip(row, ref, strict=False)):
        raise ValueError(
            f"wheel_positions must be a rectangle (+-lx, +-ly) in order FL, FR, RL, RR, got {positions.tolist()}"
        )
    radius = geometry.wheel_radius
    robot = ET.Element("robot", name=name or geometry.name)

    base = ET.SubElement(robot, "link", name="base_link")
    _inertial(base, ARCHIMEDE_BODY_MASS, _box_inertia(ARCHIMEDE_BODY_MASS, BODY_SIZE))
    box = {"box": {"size": _fmt(*BODY_SIZE)}}
    _shape(base, "visual", box, (0, 0, 0), colour="body")
    _shape(base, "collision", box, (0, 0, 0))

    beam_size = (2.0 * lx + BEAM_SECTION, BEAM_SECTION, BEAM_SECTION)
    steer_drop = BEAM_SECTION / 2.0
    wheel_drop = LEG_DROP - steer_drop
    for side, sign, wheels in (("left", 1.0, ("fl", "rl")), ("right", -1.0, ("fr", "rr"))):
        leg = ET.SubElement(robot, "link", name=f"{side}_leg")
        _inertial(leg, LEG_BEAM_MASS, _box_inertia(LEG_BEAM_MASS, beam_size))
        _shape(leg, "visual", {"box": {"size": _fmt(*beam_size)}}, (0, 0, 0), colour="leg")
        _joint(
            robot,
            f"{side}_bogie_joint",
            "revolute",
            "base_link",
            f"{side}_leg",
            (0.0, sign * ly, 0.0),
            axis=(0, 1, 0),
            limit={"lower": -BOGIE_LIMIT, "upper": BOGIE_LIMIT, "effort": 0.0, "velocity": 10.0},
        )
        for wheel in wheels:
            index = WHEEL_NAMES.index(wheel)
            x = positions[index, 0]
            steer = ET.SubElement(robot, "link", name=f"{wheel}_steer_link")
            unit_centre = (0.0, 0.0, -STEER_UNIT_SIZE[2] / 2.0)
            _inertial(steer, STEER_UNIT_MASS, _box_inertia(STEER_UNIT_MASS, STEER_UNIT_SIZE), unit_centre)
            _shape(steer, "visual", {"box": {"size": _fmt(*STEER_UNIT_SIZE)}}, unit_centre, colour="steer")
            low, high = geometry.steer_limits[index]
            _joint(
                robot,
                f"{wheel}_steer_joint",
                "revolute",
                f"{side}_leg",
                f"{wheel}_steer_link",
                (x, 0.0, -steer_drop),
                axis=(0, 0, 1),
                limit={"lower": low, "upper": high, "effort": ARCHIMEDE_SERVO_TORQUE, "velocity": geometry.max_steer_rate},
            )
            wheel_link = ET.SubElement(robot, "link", name=f"{wheel}_wheel_link")
            ixx = WHEEL_MASS * (3.0 * radius * radius + WHEEL_WIDTH * WHEEL_WIDTH) / 12.0
            # Link frame: y is the axle; inertia given in that frame.
            _inertial(wheel_link, WHEEL_MASS, (ixx, WHEEL_MASS * radius * radius / 2.0, ixx))
            cylinder = {"cylinder": {"radius": _fmt(radius), "length": _fmt(WHEEL_WIDTH)}}
            # URDF cylinders lie along z: roll them onto the y axle, or they are flat discs.
            _shape(wheel_link, "visual", cylinder, (0, 0, 0), rpy=(math.pi / 2.0, 0.0, 0.0), colour="wheel")
            # Collision: a sphere of the wheel radius. PyBullet's implicit cylinder touches a plane
            # at one tread edge only (the same world side for all four wheels), which skews the
            # wheel loads by 25 %; the sphere touches at the tread centre and rolls the same radius.
            _shape(wheel_link, "collision", {"sphere": {"radius": _fmt(radius)}}, (0, 0, 0))
            _joint(
                robot,
                f"{wheel}_wheel_joint",
                "continuous",
                f"{wheel}_steer_link",
                f"{wheel}_wheel_link",
                (0.0, 0.0, -wheel_drop),
                axis=(0, 1, 0),
                limit={"effort": ARCHIMEDE_SERVO_TORQUE, "velocity": geometry.max_wheel_speed},
            )
    ET.indent(robot, space="  ")
    return '<?xml version="1.0"?>\n' + ET.tostring(robot, encoding="unicode") + "\n"


def write_urdfs() -> list[Path]:
    """Regenerate the checked-in URDF files from RoverGeometry.archimede()."""
    written = []
    for wheel_set in WHEEL_SETS:
        path = urdf_path(wheel_set)
        path.write_text(generate_urdf(RoverGeometry.archimede(wheel_set), name=f"archimede_{wheel_set}"))
        written.append(path)
    return written


if __name__ == "__main__":
    for written_path in write_urdfs():
        print(written_path.name)
