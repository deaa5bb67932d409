"""The soil model's bounds (sim.soils.SOIL_PARAMETERS): every value a Soil accepts keeps each term
of the slip model finite, and the values that made the physics go NaN (issue 20) are refused,
naming the field. The soil file, the API model and the calibration read the same bounds."""

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from description.robot import WHEEL_WIDTH
from experiments.calibration import FITTABLE, CalibrationError, calibrate
from kinematics.geometry import ARCHIMEDE_WHEEL_RADIUS
from sim.soils import (
    GROUSERS,
    MAX_SLIP,
    MIN_NORMAL_FORCE,
    SOIL_PARAMETERS,
    SOILS,
    SlipModel,
    Soil,
    soil_value_problem,
)
from sim.world import SimConfig, SimWorld

TEPHRA = SOILS["tephra"]


def _within(name: str) -> st.SearchStrategy[float]:
    """Any float a Soil accepts for parameter `name`, its edges included where they are closed."""
    bound = SOIL_PARAMETERS[name]
    return st.floats(bound.low, bound.high, exclude_min=bound.low_open, exclude_max=bound.high_open,
                     allow_nan=False, allow_infinity=False)


_soils = st.builds(
    lambda **values: Soil(name="any", label="any", deformable=True, **values),
    **{name: _within(name) for name in SOIL_PARAMETERS},
)


@pytest.mark.parametrize(
    ("name", "value"),
    [
        ("variability_length", 1e-310),  # issue 20: 2 pi / l_v overflowed, cos(inf) is NaN
        ("variability_length", 0.0),
        ("shear_modulus", 1e-310),  # L / K overflowed: rho(0) = 0 * inf
        ("shear_modulus", 1e-6),
        ("sinkage", 1e-300),  # no contact patch: rho(s) all zero, not invertible
        ("friction_angle", math.pi / 2),  # tan(phi) diverges
        ("friction_angle", 1e-300),  # a cohesionless soil's thrust limit underflows
        ("contact_friction", 5e-324),
        ("cohesion", 1e300),
        ("cohesion", math.inf),
        ("rolling_resistance", math.nan),
        ("strength_cv", -0.1),
        ("variability_length", 1e6),
    ],
)
def test_a_value_beyond_its_bound_is_refused_naming_the_field(name, value):
    with pytest.raises(ValueError, match=f"{name} must be"):
        dataclasses.replace(TEPHRA, **{name: value})
    assert soil_value_problem(name, value).startswith(f"{name} must be")


def test_the_refused_values_do_break_the_slip_model_unchecked():
    """Why the bounds exist: built past the Soil check, these soils give NaN where the bounded
    ones cannot (the strength field and the slip table are the terms that went non-finite)."""
    def unchecked(**change) -> Soil:
        soil = dataclasses.replace(TEPHRA)
        for name, value in change.items():
            object.__setattr__(soil, name, value)
        return soil

    radius = ARCHIMEDE_WHEEL_RADIUS["low_grousers"]
    with np.errstate(all="ignore"):
        tiny_field = SlipModel(unchecked(variability_length=1e-310), "low_grousers", radius, WHEEL_WIDTH)
        assert not np.all(np.isfinite(tiny_field.strength(np.array([[0.1, 0.2]]))))
        tiny_modulus = SlipModel(unchecked(shear_modulus=1e-310), "low_grousers", radius, WHEEL_WIDTH)
        assert not math.isfinite(tiny_modulus.slip(0.0))


def test_rigid_ground_may_leave_the_slip_parameters_at_zero_but_not_out_of_range():
    assert SOILS["hard"].shear_modulus == 0.0
    with pytest.raises(ValueError, match="contact_friction must be in"):
        dataclasses.replace(SOILS["hard"], contact_friction=0.0)
    with pytest.raises(ValueError, match="variability_length must be in"):
        dataclasses.replace(SOILS["hard"], variability_length=1e-310)


@settings(max_examples=80, deadline=None)
@given(soil=_soils, wheel_set=st.sampled_from(sorted(GROUSERS)), radius=st.sampled_from(sorted(ARCHIMEDE_WHEEL_RADIUS.values())))
def test_any_accepted_soil_gives_a_finite_slip_model(soil, wheel_set, radius):
    model = SlipModel(soil, wheel_set, radius, WHEEL_WIDTH, seed=3)
    assert math.isfinite(model.contact_length) and model.contact_length > 0
    assert 0.0 < model.max_ratio <= 1.0
    normals = [MIN_NORMAL_FORCE, 10.0, 40.0, 200.0]
    points = [(x, y) for x in (-50.0, 0.0, 50.0) for y in (-50.0, 50.0)][:4]
    for drive_force in (-50.0, 0.0, 1.0, 200.0):
        rho = model.traction_ratio(drive_force, normals, points)
        assert math.isfinite(rho) and rho >= 0.0
        slip = model.slip(rho)
        assert math.isfinite(slip) and 0.0 <= slip <= MAX_SLIP
    ratios = np.linspace(0.0, 10.0, 41)
    slips = model.slip(ratios)
    assert np.all(np.isfinite(slips)) and np.all(np.diff(slips) >= 0.0)
    if model.strength is not None:
        field = model.strength(np.array([[50.0, -50.0], [0.0, 0.0], [-50.0, 50.0]]))
        assert np.all(np.isfinite(field))


@settings(max_examples=8, deadline=None)
@given(soil=_soils)
def test_any_accepted_soil_drives_a_short_simulation_to_finite_readings(soil):
    with SimWorld(SimConfig(soil=soil, settle_time=0.1)) as world:
        world.command(np.full(4, 0.3), np.full(4, 4.0))
        world.step(72)  # 0.3 s
        reading, truth = world.sensors(), world.truth()
        joints = world.joint_truth()
        assert np.all(np.isfinite(reading.wheel_angle)) and np.all(np.isfinite(reading.wheel_rate))
        assert np.all(np.isfinite(truth.position)) and np.all(np.isfinite(truth.twist_body))
        assert np.all(np.isfinite(joints["slip"])) and np.isfinite(joints["traction_ratio"])


def test_the_calibrations_search_ranges_lie_within_the_bounds_and_wider_ones_are_refused():
    for name, (low, high) in FITTABLE.items():
        assert soil_value_problem(name, low) is None and soil_value_problem(name, high) is None, name
    with pytest.raises(CalibrationError, match="bounds of shear_modulus: shear_modulus must be in"):
        calibrate([object()], TEPHRA, ["shear_modulus"], bounds={"shear_modulus": (0.0, 0.1)})
