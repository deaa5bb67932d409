"""A soil as a TOML file: every parameter of sim.soils.Soil (the slip and soil model), with units.

    name = "my_sandbox"                  # letters, digits, '.', '_', '-'
    label = "our sandbox, wet"           # free text (default: the name)
    deformable = true                    # false: rigid ground, no slip model
    contact_friction = 0.78              # Coulomb friction of the wheel contact [-], 0.01 .. 2
    cohesion = 0.0                       # c [Pa], 0 .. 1e6
    friction_angle = 0.6632251157578453  # phi [rad] (or friction_angle_deg [deg]), 1 .. 85 deg
    shear_modulus = 0.01                 # Janosi-Hanamoto K [m], 1e-4 .. 1
    sinkage = 0.006                      # static sinkage z [m], 1e-4 .. 0.5
    rolling_resistance = 0.05            # compaction resistance per normal load f_rr [-], 0 .. 1
    strength_cv = 0.08                   # strength variation over the ground [-], 0 .. 0.5
    variability_length = 0.15            # its correlation length [m], 1e-3 .. 10
    [sources]                            # optional: where each value comes from
    cohesion = "assumed"

The keys are Soil's field names; the friction angle may be given in degrees instead
(friction_angle_deg, not both). The bounds are sim.soils.SOIL_PARAMETERS', the span in which
every term of the slip model stays finite and meaningful (that table says why each). On rigid ground (deformable = false) the slip parameters may be
0. soil_toml(soil) writes such a file (`archimede soil show NAME`); load_soil_file(path) reads
it back to an equal Soil. A bad file raises SoilFileError (a ValueError) naming the field and
what is wrong: unknown, missing, wrong type, out of range, non-finite.
"""

from __future__ import annotations

import math
import re
import tomllib
from pathlib import Path
from types import MappingProxyType
from typing import Any

from sim.soils import SOIL_PARAMETERS, Soil, soil_value_problem

#: A soil's name: it names files and appears in recordings.
NAME_PATTERN = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]{0,63}$")

#: Numeric field -> its unit, description and bounds (sim.soils.SOIL_PARAMETERS, their one home:
#: the interval the simulator can run). On rigid ground the slip parameters may also be 0.
NUMBERS = SOIL_PARAMETERS
FIELDS = ("name", "label", "deformable", *NUMBERS, "sources")
_REQUIRED = ("name", "deformable", *NUMBERS)


class SoilFileError(ValueError):
    """A soil file is not valid; the message names the file, the field and the fix."""


def _fail(source: str, message: str) -> SoilFileError:
    return SoilFileError(f"soil file {source}: {message}")


def _number(source: str, key: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise _fail(source, f"{key} must be a number, got {type(value).__name__} {value!r}")
    if not math.isfinite(value):
        raise _fail(source, f"{key} must be finite, got {value!r}")
    return float(value)


def _check_range(source: str, key: str, value: float, deformable: bool) -> None:
    problem = soil_value_problem(key, value, deformable)
    if problem is not None:
        raise _fail(source, problem)


def soil_from_mapping(data: dict[str, Any], source: str = "<soil>") -> Soil:
    """A Soil from a parsed soil file (a dict as tomllib gives it). SoilFileError names the field."""
    if not isinstance(data, dict):
        raise _fail(source, f"expected a table of soil fields, got {type(data).__name__}")
    data = dict(data)
    if "friction_angle_deg" in data:
        if "friction_angle" in data:
            raise _fail(source, "give friction_angle [rad] or friction_angle_deg [deg], not both")
        degrees = _number(source, "friction_angle_deg", data.pop("friction_angle_deg"))
        data["friction_angle"] = math.radians(degrees)
    unknown = sorted(set(data) - set(FIELDS))
    if unknown:
        raise _fail(source, f"unknown field(s) {', '.join(unknown)}; a soil file has {', '.join(FIELDS)}")
    missing = [key for key in _REQUIRED if key not in data]
    if missing:
        raise _fail(source, f"missing field(s) {', '.join(missing)} (see `archimede soil show tephra` for a full file)")
    name = data["name"]
    if not isinstance(name, str) or not NAME_PATTERN.match(name):
        raise _fail(source, f"name must be 1-64 letters, digits, '.', '_' or '-', got {name!r}")
    label = data.get("label", name)
    if not isinstance(label, str):
        raise _fail(source, f"label must be a string, got {type(label).__name__} {label!r}")
    deformable = data["deformable"]
    if not isinstance(deformable, bool):
        raise _fail(source, f"deformable must be true or false, got {deformable!r}")
    values = {key: _number(source, key, data[key]) for key in NUMBERS}
    for key, value in values.items():
        _check_range(source, key, value, deformable)
    sources = data.get("sources", {})
    if not isinstance(sources, dict):
        raise _fail(source, "sources must be a table of field = \"where the value comes from\" strings")
    for key, text in sources.items():
        if key not in NUMBERS:
            raise _fail(source, f"sources.{key} names no soil parameter; expected some of {', '.join(NUMBERS)}")
        if not isinstance(text, str):
            raise _fail(source, f"sources.{key} must be a string (where the value comes from), got {text!r}")
    try:
        return Soil(name=name, label=label, deformable=deformable, sources=MappingProxyType(dict(sources)), **values)
    except ValueError as error:  # the model's own cross-checks
        raise _fail(source, str(error)) from None


def parse_soil(text: str, source: str = "<soil>") -> Soil:
    """A Soil from a soil file's text. SoilFileError names the field (or the TOML error)."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as error:
        raise _fail(source, f"not valid TOML: {error}") from None
    return soil_from_mapping(data, source)


def load_soil_file(path: Path | str) -> Soil:
    """Read a soil file. SoilFileError for a bad one, FileNotFoundError-like SoilFileError when
    it does not exist (a ValueError either way, so every caller reports it as bad input)."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as error:
        raise SoilFileError(f"cannot read soil file {path}: {error.strerror or error}") from None
    return parse_soil(text, str(path))


def soil_values(soil: Soil) -> dict[str, Any]:
    """A Soil as plain data (JSON- and pickle-ready): the soil file's fields, SI units."""
    return {
        "name": soil.name, "label": soil.label, "deformable": soil.deformable,
        **{key: float(getattr(soil, key)) for key in NUMBERS}, "sources": dict(soil.sources),
    }


def _toml_string(text: str) -> str:
    """A TOML basic string: quotes and backslashes escaped, control characters as \\uXXXX."""
    out = []
    for char in text:
        if char in '"\\':
            out.append("\\" + char)
        elif ord(char) < 0x20 or ord(char) == 0x7F:
            out.append(f"\\u{ord(char):04x}")
        else:
            out.append(char)
    return '"' + "".join(out) + '"'


def soil_toml(soil: Soil, header: str | None = None) -> str:
    """The soil file of `soil`: every field, with its unit in a comment; repr floats so that
    load_soil_file gives back an equal Soil. header: comment lines to put first."""
    lines = [f"# {line}" if line else "#" for line in (header or "").splitlines()]
    lines.append("# An Archimede soil (sim.soil_file): every parameter of the slip and soil model, SI units.")
    lines.append(f"name = {_toml_string(soil.name)}")
    lines.append(f"label = {_toml_string(soil.label)}")
    lines.append(f"deformable = {'true' if soil.deformable else 'false'}")
    for key, parameter in NUMBERS.items():
        value = float(getattr(soil, key))
        note = f"{parameter.description} [{parameter.unit}]"
        if key == "friction_angle":
            note += f" = {math.degrees(value):.6g} deg"
        lines.append(f"{key} = {value!r}  # {note}")
    if soil.sources:
        lines.append("")
        lines.append("[sources]")
        for key, text in soil.sources.items():
            lines.append(f"{key} = {_toml_string(text)}")
    return "\n".join(lines) + "\n"
