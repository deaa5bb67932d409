"""Ground materials and the wheel-soil slip model (Janosi-Hanamoto).

Coulomb contact friction alone gives no slope slip: a wheel either grips (tan sigma < mu) or the
rover slides. A driven wheel on loose soil instead slips by a fraction that grows with the thrust
it has to develop. The simulator therefore keeps PyBullet's rigid contact for support and
sliding, and adds a slip model on top (STACK_NOTES.md):

1. the net traction the driven wheels develop, F = sum(tau_i * sign(omega_i)) / r (driving
   only: a net braking force counts as 0), plus the compaction resistance they push against,
   R = f_rr * sum(N_i);
2. the traction ratio rho = (F + R) / sum(F_max_i) with each wheel's thrust limit
   F_max_i = eta_g * (c * A + N_i * tan(phi)), contact area A = b * L. The wheels share one
   ratio (equal mobilisation, as identical wheels reach in steady state): with four
   velocity-controlled wheels on rigid contacts the simulator's split of the torque between
   them is statically indeterminate and jumps between the axles from step to step, while the
   total is well defined;
3. slip s from the Janosi-Hanamoto shear relation averaged over the contact length L,

       rho = 1 - (K / (s L)) * (1 - exp(-s L / K)),

   solved for s (monotonic in s; table inverse). Its inputs, the net drive force and the
   normal forces, are low-pass filtered first (SimConfig.slip_time_constant);
4. the wheel is rolled at omega * (1 - s) while its encoder reports omega, so odometry
   overestimates the distance the way a real rover's does on loose soil.

Units: SI (Pa, m, N, rad). A wheel's contact length follows from the static sinkage z:
L = r * acos(1 - z / r) (arc from the entry point to the bottom of the wheel).

## Parameter table (one place; every number has its source)

| soil | c [Pa] | phi [deg] | K [m] | z [m] | f_rr | mu_contact | cv | l_v [m] |
|---|---|---|---|---|---|---|---|---|
| hard: dry concrete / lab floor | - | - | - | 0 | 0 | 0.9 | - | - |
| tephra: coarse tephra / lava gravel, grains 1-5 mm (setup A) | 0 | 38 | 0.010 | 0.006 | 0.05 | tan(phi) | 0.08 | 0.15 |
| eac1a: EAC-1A lunar regolith simulant (setup B) | 1420 | 40 | 0.0178 | 0.015 | 0.06 | tan(phi) | 0.05 | 0.20 |

cv and l_v: a prepared sandbox is not uniform. The thrust limit of each wheel is scaled by a
seeded, smooth random field of the ground position, 1 + cv * g(x, y), with g of unit variance
and correlation length about l_v (clipped to 0.5 .. 1.5); this spreads the slip samples of a
run the way repeated runs in a real sandbox scatter. Same seed, same field.

| wheel set | grouser height h_g [m] (reference; the model uses eta_g) | thrust factor eta_g |
|---|---|---|
| low_grousers (setup A, r = 0.085 m) | 0.005 | 1.00 |
| high_grousers (setup B, r = 0.093 m) | 0.013 | 1.15 |

Sources and status of each value (see also `Soil.sources`):
- Janosi-Hanamoto relation: Z. Janosi, B. Hanamoto, "The analytical determination of drawbar
  pull as a function of slip for tracked vehicles in deformable soils", 1st ISTVS conference,
  Turin, 1961; averaged over the contact patch as in J. Y. Wong, *Theory of Ground Vehicles*.
- EAC-1A cohesion 1.42 +- 0.45 kPa: direct shear tests on unmodified EAC-1A reported in
  "Rheological Lunar Regolith Simulants" (arXiv, 2025). EAC-1A itself: Engelschioen et al.,
  "EAC-1A: A novel large-volume lunar regolith simulant", Sci. Rep. 10, 5473 (2020).
- EAC-1A friction angle 40 deg: assumed, within the range measured for basaltic lunar simulants
  (JSC-1A direct shear 30-70 deg with density, Iai & Luna, J. Aerosp. Eng. 2011).
- EAC-1A shear modulus K = 1.78 cm: the classic "lunar soil" value from the Bekker/Wong tables,
  used because EAC-1A is a lunar-soil analogue (assumption; not measured on EAC-1A).
- Tephra gravel: cohesion 0 (dry coarse gravel has no true cohesion, assumption); friction
  angle 38 deg (typical of dry angular volcanic gravel, assumption); K = 1.0 cm (assumption,
  coarse grains interlock with the grousers at small shear displacement).
- Static sinkages, rolling-resistance coefficients f_rr, grouser heights and thrust factors:
  assumed. Grouser heights follow from the paper's two wheel diameters (170 vs 186 mm: if the
  rims are equal, the high grousers stand 8 mm taller). Together with the sinkages they set the
  slope at which slip grows; they were chosen so the model's slip curve is of the magnitude the
  STACK_NOTES prototype and the paper's trend show (slip growing markedly with slope, tens of
  percent at 20 deg), not fitted to the paper's data, which could not be retrieved.
- Strength variability cv, l_v: assumed (coarse gravel less uniform than the fine simulant).
- Hard ground: contact friction 0.9 (rubber-like tread on concrete, assumption), no slip model.
"""

from __future__ import annotations

import dataclasses
import math
from types import MappingProxyType

import numpy as np

from kinematics.geometry import ARCHIMEDE_WHEEL_RADIUS

#: Highest slip the model returns [-]; beyond it the wheel digs in, which this model does not
#: cover, and the encoder scale 1 / (1 - s) would blow up.
MAX_SLIP = 0.95
#: Below this normal force [N] a wheel counts as off the ground (no slip, it spins freely).
MIN_NORMAL_FORCE = 0.5
#: Number of random plane waves summed for the strength field, and its clip range [-].
_FIELD_WAVES = 24
_FIELD_CLIP = (0.5, 1.5)
#: Resolution of the tabulated inverse of the Janosi-Hanamoto relation (samples over s in [0, 1]).
_TABLE_SIZE = 2001


@dataclasses.dataclass(frozen=True)
class SoilParameter:
    """One numeric soil parameter: unit, what it is, and the interval the simulator can run
    (low, high; each end open or closed). The one home of these bounds: Soil checks them, the
    soil files (sim.soil_file) and the API's soil model (app.api, PUT /api/sim/soil) read them."""

    unit: str
    description: str
    low: float
    high: float
    low_open: bool = False
    high_open: bool = False
    #: True: rigid ground (no slip model) may leave it at 0.
    rigid_zero: bool = False

    def contains(self, value: float) -> bool:
        above_low = value > self.low if self.low_open else value >= self.low
        below_high = value < self.high if self.high_open else value <= self.high
        return math.isfinite(value) and above_low and below_high

    def interval(self, scale: float = 1.0) -> str:
        """The interval as text, e.g. "[0.0001, 1]" (scale: shown in other units, e.g. degrees)."""
        low, high = self.low * scale, self.high * scale
        return f"{'(' if self.low_open else '['}{low:g}, {high:g}{')' if self.high_open else ']'}"

    def schema(self) -> dict[str, float]:
        """The bounds as pydantic Field keywords (gt/ge, lt/le)."""
        return {"gt" if self.low_open else "ge": self.low, "lt" if self.high_open else "le": self.high}


#: Largest wheel radius of the rover's wheel sets [m] (an edited rover keeps its set's wheels),
#: the radius the contact-length bounds below are worked out for.
_MAX_WHEEL_RADIUS = max(ARCHIMEDE_WHEEL_RADIUS.values())
#: Longest contact patch any soil can give [m]: the arc L = r acos(1 - z / r) at z >= r.
_MAX_CONTACT_LENGTH = _MAX_WHEEL_RADIUS * math.pi / 2.0

#: The numeric parameters of a Soil, in the soil file's order, with the bounds the slip model
#: runs within (the rest of a Soil is its name, label, deformable flag and sources). Why each:
#: - contact_friction [0.01, 2]: PyBullet's Coulomb mu; at 0 nothing drives, and no tread on any
#:   ground has mu above 2 (ice is about 0.02).
#: - cohesion [0, 1e6] Pa: c * A adds to the thrust limit; a weak rock's cohesion, far beyond any soil.
#: - friction_angle [1, 85] deg: the thrust limit is N tan(phi). As phi -> 0 a cohesionless soil's
#:   limit goes to 0 and the traction ratio to infinity (inf once tan(phi) N underflows); as
#:   phi -> 90 deg tan(phi) diverges. Real soils lie within 20-55 deg.
#: - shear_modulus [1e-4, 1] m: the slip table samples rho(s) at s steps of 1 / (_TABLE_SIZE - 1);
#:   its first step must not jump past the curve, s L / K <= 1 at the longest patch, so K >=
#:   _MAX_CONTACT_LENGTH / 2000 = 7.3e-5 m (as K -> 0, L / K overflows and rho(0) = 0 * inf is NaN).
#:   Above 1 m, L / K < 0.15 and the wheel reaches full slip at a traction ratio under 0.07.
#: - sinkage [1e-4, 0.5] m: the contact length L = r acos(1 - z / r); as z -> 0, L -> 0, the
#:   table rho(s) is all zeros (not invertible) and the contact area c * A vanishes. At 0.1 mm,
#:   L is 4 mm, L / K >= 4e-3 with the largest K; beyond r the patch stops growing (z is clipped).
#: - rolling_resistance [0, 1]: compaction resistance per unit normal load.
#: - strength_cv [0, 0.5]: the strength field 1 + cv g is clipped to [0.5, 1.5].
#: - variability_length [1e-3, 10] m: the field's wavenumbers are 2 pi / l_v; as l_v -> 0 they
#:   overflow and cos(inf) is NaN. Below 1 mm (a grain of the gravel) the field is noise from one
#:   contact point to the next, a correlation length that means nothing.
SOIL_PARAMETERS: MappingProxyType[str, SoilParameter] = MappingProxyType(
    {
        "contact_friction": SoilParameter("-", "Coulomb friction coefficient of the wheel contact", 0.01, 2.0),
        "cohesion": SoilParameter("Pa", "soil cohesion c", 0.0, 1.0e6),
        "friction_angle": SoilParameter(
            "rad", "internal friction angle phi", math.radians(1.0), math.radians(85.0), rigid_zero=True
        ),
        "shear_modulus": SoilParameter("m", "Janosi-Hanamoto shear deformation modulus K", 1.0e-4, 1.0, rigid_zero=True),
        "sinkage": SoilParameter("m", "static wheel sinkage z (sets the contact length)", 1.0e-4, 0.5, rigid_zero=True),
        "rolling_resistance": SoilParameter("-", "compaction resistance per unit normal load f_rr", 0.0, 1.0),
        "strength_cv": SoilParameter("-", "coefficient of variation of the thrust limit over the ground", 0.0, 0.5),
        "variability_length": SoilParameter("m", "correlation length of that variation", 1.0e-3, 10.0, rigid_zero=True),
    }
)


def soil_value_problem(name: str, value: float, deformable: bool = True) -> str | None:
    """Why `value` cannot be soil parameter `name` (SOIL_PARAMETERS), naming it; None when it can.
    Rigid ground may leave the slip parameters (rigid_zero) at 0."""
    parameter = SOIL_PARAMETERS[name]
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return f"{name} must be a number, got {type(value).__name__} {value!r}"
    if not math.isfinite(value):
        return f"{name} must be finite, got {value!r}"
    if not deformable and parameter.rigid_zero and value == 0.0:
        return None
    if parameter.contains(value):
        return None
    unit = "" if parameter.unit == "-" else f" {parameter.unit}"
    scale, unit = (180.0 / math.pi, " deg") if name == "friction_angle" else (1.0, unit)
    return f"{name} must be in {parameter.interval(scale)}{unit}, got {value * scale:g}{unit}"


@dataclasses.dataclass(frozen=True)
class Soil:
    """A ground material.

    contact_friction: Coulomb friction coefficient of the wheel contact [-] (PyBullet's
        lateralFriction of the ground; the wheels are set to 1 so the product is this value).
    cohesion: c [Pa]; friction_angle: phi [rad]; shear_modulus: Janosi-Hanamoto K [m];
    sinkage: static wheel sinkage z [m] (sets the contact length); rolling_resistance: f_rr,
    compaction resistance per unit normal load [-]; strength_cv: coefficient of variation of the
    thrust limit over the ground [-]; variability_length: its correlation length [m].
    deformable False means rigid ground: no slip model at all.
    Every number must lie within its SOIL_PARAMETERS bounds (ValueError naming the field);
    rigid ground may leave the slip parameters at 0.
    """

    name: str
    label: str
    deformable: bool
    contact_friction: float
    cohesion: float = 0.0
    friction_angle: float = 0.0
    shear_modulus: float = 0.0
    sinkage: float = 0.0
    rolling_resistance: float = 0.0
    strength_cv: float = 0.0
    variability_length: float = 0.2
    sources: MappingProxyType = dataclasses.field(default_factory=lambda: MappingProxyType({}))

    def __post_init__(self) -> None:
        for name in SOIL_PARAMETERS:
            problem = soil_value_problem(name, getattr(self, name), self.deformable)
            if problem is not None:
                raise ValueError(f"soil {self.name!r}: {problem}")


@dataclasses.dataclass(frozen=True)
class Grousers:
    """A wheel set's grousers: height [m] (for reference) and thrust factor eta_g [-] on the
    soil's thrust limit (taller grousers engage more soil)."""

    height: float
    thrust_factor: float


SOILS: MappingProxyType[str, Soil] = MappingProxyType(
    {
        "hard": Soil(
            name="hard",
            label="hard ground (concrete)",
            deformable=False,
            contact_friction=0.9,
            sources=MappingProxyType({"contact_friction": "assumed: rubber-like tread on concrete"}),
        ),
        "tephra": Soil(
            name="tephra",
            label="tephra / lava gravel, grains 1-5 mm (setup A)",
            deformable=True,
            contact_friction=math.tan(math.radians(38.0)),
            cohesion=0.0,
            friction_angle=math.radians(38.0),
            shear_modulus=0.010,
            sinkage=0.006,
            rolling_resistance=0.05,
            strength_cv=0.08,
            variability_length=0.15,
            sources=MappingProxyType(
                {
                    "cohesion": "assumed: dry coarse gravel has no true cohesion",
                    "friction_angle": "assumed: typical dry angular volcanic gravel",
                    "shear_modulus": "assumed: coarse grains, small shear displacement",
                    "sinkage": "assumed",
                    "rolling_resistance": "assumed",
                    "strength_cv": "assumed",
                }
            ),
        ),
        "eac1a": Soil(
            name="eac1a",
            label="EAC-1A lunar regolith simulant (setup B)",
            deformable=True,
            contact_friction=math.tan(math.radians(40.0)),
            cohesion=1420.0,
            friction_angle=math.radians(40.0),
            shear_modulus=0.0178,
            sinkage=0.015,
            rolling_resistance=0.06,
            strength_cv=0.05,
            variability_length=0.20,
            sources=MappingProxyType(
                {
                    "cohesion": "measured: direct shear on EAC-1A, 1.42 +- 0.45 kPa (arXiv 2025)",
                    "friction_angle": "assumed: range of basaltic lunar simulants (Iai & Luna 2011)",
                    "shear_modulus": "literature: Bekker/Wong lunar soil K = 1.78 cm",
                    "sinkage": "assumed",
                    "rolling_resistance": "assumed",
                    "strength_cv": "assumed",
                }
            ),
        ),
    }
)

GROUSERS: MappingProxyType[str, Grousers] = MappingProxyType(
    {
        "low_grousers": Grousers(height=0.005, thrust_factor=1.00),
        "high_grousers": Grousers(height=0.013, thrust_factor=1.15),
    }
)

#: The paper's two test setups: soil and wheel set.
SETUPS: MappingProxyType[str, tuple[str, str]] = MappingProxyType(
    {"A": ("tephra", "low_grousers"), "B": ("eac1a", "high_grousers")}
)


#: Every name resolve_ground takes, in the order the settings and CLIs list them: the rigid ground,
#: the paper's setups (a soil with its wheel set), then the bare soils, which take either wheel set.
GROUNDS: tuple[str, ...] = (
    *(name for name, soil in SOILS.items() if not soil.deformable),
    *SETUPS,
    *(name for name, soil in SOILS.items() if soil.deformable),
)


def resolve_ground(soil: str | Soil, wheel_set: str | None = None) -> tuple[Soil, str]:
    """Soil and wheel set for a soil or setup name, or a Soil (from a soil file, sim.soil_file).

    soil: a SOILS key ("hard", "tephra", "eac1a"), a setup ("A", "B") or a Soil. wheel_set None
    takes the setup's wheels ("hard", the bare soils and a Soil default to "low_grousers").
    """
    if isinstance(soil, Soil):
        chosen = wheel_set or "low_grousers"
        if chosen not in GROUSERS:
            raise ValueError(f"wheel_set must be one of {sorted(GROUSERS)}, got {wheel_set!r}")
        return soil, chosen
    if soil in SETUPS:
        soil_name, setup_wheels = SETUPS[soil]
        if wheel_set is not None and wheel_set != setup_wheels:
            raise ValueError(
                f"setup {soil} uses {setup_wheels}, got wheel_set={wheel_set!r}; pass the soil name "
                f"{soil_name!r} to combine it with other wheels"
            )
        return SOILS[soil_name], setup_wheels
    if soil not in SOILS:
        raise ValueError(f"soil must be one of {sorted(SOILS) + sorted(SETUPS)}, got {soil!r}")
    chosen = wheel_set or "low_grousers"
    if chosen not in GROUSERS:
        raise ValueError(f"wheel_set must be one of {sorted(GROUSERS)}, got {wheel_set!r}")
    return SOILS[soil], chosen


def janosi_hanamoto(slip: np.ndarray, contact_length: float, shear_modulus: float) -> np.ndarray:
    """Mean shear stress over the contact patch as a fraction of its maximum, for slip s in [0, 1]."""
    s = np.asarray(slip, dtype=float)
    a = s * (contact_length / shear_modulus)
    safe = np.where(a > 1e-9, a, 1.0)
    # Series 1 - (1 - e^-a)/a ~ a/2 for tiny a avoids 0/0 at s = 0.
    return np.where(a > 1e-9, 1.0 - (1.0 - np.exp(-safe)) / safe, a / 2.0)


class StrengthField:
    """Seeded smooth random multiplier of the soil strength over the ground plane.

    g(x, y) = sqrt(2 / M) * sum_m cos(k_m . (x, y) + phase_m), M random plane waves whose
    wavenumbers |k| ~ 2 pi / l_v in random directions; unit variance, correlation length ~ l_v.
    """

    def __init__(self, cv: float, length: float, seed: int) -> None:
        rng = np.random.default_rng(seed)
        angle = rng.uniform(0.0, 2.0 * math.pi, _FIELD_WAVES)
        magnitude = (2.0 * math.pi / length) * rng.uniform(0.5, 1.5, _FIELD_WAVES)
        self._k = np.stack([magnitude * np.cos(angle), magnitude * np.sin(angle)])  # (2, M)
        self._phase = rng.uniform(0.0, 2.0 * math.pi, _FIELD_WAVES)
        # The gain folded into the sum over the waves: one matrix-vector product instead of a
        # sum and a scaling (the simulator evaluates the field at 48 Hz for four points, where
        # numpy's per-call cost is the whole cost). `@` keeps the GIL at these sizes; np.dot of
        # 1-D arrays releases it, which starves SimBackend's neighbours (sim/NOTES.md).
        self._gains = np.full(_FIELD_WAVES, cv * math.sqrt(2.0 / _FIELD_WAVES))

    def _deviation(self, xy) -> np.ndarray:
        """cv * g at ground points xy (k, 2) [m], before the clip."""
        return np.cos(np.asarray(xy, dtype=float) @ self._k + self._phase) @ self._gains

    def __call__(self, xy: np.ndarray) -> np.ndarray:
        """Multipliers (k,) [-] at ground points xy (k, 2) [m]."""
        return np.minimum(np.maximum(1.0 + self._deviation(xy), _FIELD_CLIP[0]), _FIELD_CLIP[1])

    def at(self, points) -> list[float]:
        """The same multipliers as __call__, as Python floats, for a few points [(x, y), ...] [m]."""
        low, high = _FIELD_CLIP
        return [min(max(1.0 + d, low), high) for d in self._deviation(points).tolist()]


class SlipModel:
    """Janosi-Hanamoto slip for one soil and wheel set, vectorised over the four wheels.

    wheel_radius r [m] and wheel_width b [m] set the contact patch (L from the soil's sinkage);
    seed picks the soil's strength field.
    """

    def __init__(self, soil: Soil, wheel_set: str, wheel_radius: float, wheel_width: float, seed: int = 0) -> None:
        if not soil.deformable:
            raise ValueError(f"soil {soil.name!r} is rigid: it has no slip model")
        if wheel_set not in GROUSERS:
            raise ValueError(f"wheel_set must be one of {sorted(GROUSERS)}, got {wheel_set!r}")
        if not (wheel_radius > 0 and wheel_width > 0):
            raise ValueError(f"wheel_radius and wheel_width must be > 0 [m], got {wheel_radius}, {wheel_width}")
        self.soil = soil
        self.grousers = GROUSERS[wheel_set]
        self.wheel_radius = float(wheel_radius)
        self.contact_length = wheel_radius * math.acos(1.0 - min(soil.sinkage, wheel_radius) / wheel_radius)
        self.contact_area = wheel_width * self.contact_length
        slips = np.linspace(0.0, 1.0, _TABLE_SIZE)
        self._table_slip = slips
        self._table_ratio = janosi_hanamoto(slips, self.contact_length, soil.shear_modulus)
        self._tan_phi = math.tan(soil.friction_angle)
        self.strength = StrengthField(soil.strength_cv, soil.variability_length, seed) if soil.strength_cv > 0 else None

    @property
    def max_ratio(self) -> float:
        """Traction ratio at which the wheel reaches full slip [-]."""
        return float(self._table_ratio[-1])

    def thrust_limit(self, normal_force: np.ndarray, contact_xy: np.ndarray | None = None) -> np.ndarray:
        """F_max [N] per wheel for normal forces N [N], at ground points contact_xy (k, 2) [m]
        (None: the soil's mean strength)."""
        n = np.asarray(normal_force, dtype=float)
        limit = self.grousers.thrust_factor * (self.soil.cohesion * self.contact_area + n * self._tan_phi)
        if self.strength is not None and contact_xy is not None:
            limit = limit * self.strength(contact_xy)
        return limit

    def traction_ratio(self, drive_force: float, normal_forces, contact_xy=None) -> float:
        """rho [-] of the wheels on the ground: net driving force [N] (driving only, < 0 counts
        as 0) plus their compaction resistance, over the sum of their thrust limits.

        normal_forces [N]: the loaded, rolling wheels' normal forces; contact_xy (k, 2) [m]:
        where they touch the ground (None: mean strength).
        """
        # Python floats over the (at most four) wheels: the simulator calls this at 48 Hz, and
        # numpy's per-call cost on 4-element arrays was most of the slip model's time. Same
        # operations in the same order as thrust_limit, so the same values.
        normals = [float(v) for v in normal_forces]
        demand = max(float(drive_force), 0.0) + self.soil.rolling_resistance * sum(normals)
        eta, cohesion_force, tan_phi = self.grousers.thrust_factor, self.soil.cohesion * self.contact_area, self._tan_phi
        limits = [eta * (cohesion_force + n * tan_phi) for n in normals]
        if self.strength is not None and contact_xy is not None:
            limits = [limit * g for limit, g in zip(limits, self.strength.at(contact_xy), strict=False)]
        return demand / sum(limits)

    def slip(self, traction_ratio: float | np.ndarray) -> float | np.ndarray:
        """Steady-state slip s [-] in [0, MAX_SLIP] for traction ratios rho [-] (a float for a float)."""
        if isinstance(traction_ratio, float):  # the simulator's case: one ratio for all wheels
            return min(float(np.interp(traction_ratio, self._table_ratio, self._table_slip)), MAX_SLIP)
        rho = np.asarray(traction_ratio, dtype=float)
        return np.minimum(np.interp(rho, self._table_ratio, self._table_slip), MAX_SLIP)
