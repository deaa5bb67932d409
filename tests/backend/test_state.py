"""The phase names have one home: kinematics.phases.PHASES, which backend.state.Phase reads."""

from __future__ import annotations

import ast
import inspect

import kinematics.phases
from backend.state import Phase
from kinematics.phases import PHASES


def test_phase_is_the_controller_s_phases_and_the_loop_s_own():
    assert [phase.value for phase in Phase] == [*PHASES, "estop", "fault"]
    assert all(phase.name == phase.value.upper() for phase in Phase)


def phase_literals() -> set[str]:
    """Every string the controller assigns to or compares with a `.phase` attribute."""
    found: set[str] = set()
    for node in ast.walk(ast.parse(inspect.getsource(kinematics.phases))):
        if isinstance(node, ast.Assign) and any(
            isinstance(t, ast.Attribute) and t.attr == "phase" for t in node.targets
        ):
            values = [node.value]
        elif (
            isinstance(node, ast.Compare)
            and isinstance(node.left, ast.Attribute)
            and node.left.attr == "phase"
        ):
            values = node.comparators
        else:
            continue
        for value in values:
            found |= {
                c.value
                for c in ast.walk(value)
                if isinstance(c, ast.Constant) and isinstance(c.value, str)
            }
    return found


def test_the_controller_names_only_the_phases_it_declares():
    literals = phase_literals()
    assert literals >= {
        "idle",
        "drive",
        "resteer",
    }  # the walk finds the controller's phases
    assert literals <= set(PHASES), (
        f"phases the controller uses but PHASES does not list: {literals - set(PHASES)}"
    )
