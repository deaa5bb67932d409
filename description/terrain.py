"""Terrains: flat ground, an inclined plane, a seeded rough heightfield.

World frame: REP-103, z up; metres and radians. Each terrain is a frozen spec (picklable,
comparable) that answers height / surface-normal queries analytically, so the simulator can
place the rover on the ground without ray casts, and that describes itself as a plain dict
(`describe()`; as backend.interface.TerrainInfo, `terrain_info()`, in a backend's status) from
which the viewer draws the same ground (`heightfield_from_info()` rebuilds its heights). The
simulator builds its PyBullet bodies from these specs (sim.terrain.build_terrain).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from backend.interface import TerrainInfo
from kinematics.rotations import Quaternion, quat_from_rpy

#: Largest slope the inclined plane accepts [rad] (30 deg, the issue's range).
MAX_SLOPE = math.radians(30.0)
#: How far from the origin a reset may put the rover on the flat and inclined planes [m] (|x|,
#: |y|). The planes are unbounded in the simulator, which calls a base beyond 1000 m diverged
#: (sim.world.DIVERGENCE_POSITION): from 50 m a rover at its top speed (0.4 m/s) drives for
#: over half an hour before it gets there, and at 30 deg the plane is 29 m up, well inside what
#: the solver and the viewer's ground (app.scene draws its grid over this extent) handle.
PLANE_EXTENT = 50.0


@dataclasses.dataclass(frozen=True)
class FlatTerrain:
    """Flat, level ground at z = 0."""

    kind = "flat"

    def height(self, x: float, y: float) -> float:
        return 0.0

    def normal(self, x: float, y: float) -> np.ndarray:
        return np.array([0.0, 0.0, 1.0])

    def pose_extent(self, footprint: float = 0.0) -> float:
        """How far from the origin [m] (|x|, |y|) a reset may place a rover: PLANE_EXTENT."""
        return PLANE_EXTENT

    def describe(self) -> dict:
        return {"kind": self.kind}


@dataclasses.dataclass(frozen=True)
class InclineTerrain:
    """An infinite inclined plane through the origin.

    slope: sigma [rad], 0 .. 30 deg. heading: direction of steepest ascent in the world frame
    [rad], CCW from +x (0: the ground rises towards +x).
    """

    slope: float
    heading: float = 0.0

    kind = "incline"

    def __post_init__(self) -> None:
        if not (math.isfinite(self.slope) and 0.0 <= self.slope <= MAX_SLOPE + 1e-12):
            raise ValueError(
                f"slope must be in [0, {math.degrees(MAX_SLOPE):.0f}] deg (radians), got {self.slope!r} rad; "
                "pass math.radians(deg)"
            )
        if not math.isfinite(self.heading):
            raise ValueError(f"heading must be a finite angle [rad], got {self.heading!r}")

    @property
    def uphill(self) -> np.ndarray:
        """Unit vector up the slope, in the world frame."""
        c, s = math.cos(self.slope), math.sin(self.slope)
        return np.array([c * math.cos(self.heading), c * math.sin(self.heading), s])

    def height(self, x: float, y: float) -> float:
        return math.tan(self.slope) * (x * math.cos(self.heading) + y * math.sin(self.heading))

    def normal(self, x: float, y: float) -> np.ndarray:
        s = math.sin(self.slope)
        return np.array([-s * math.cos(self.heading), -s * math.sin(self.heading), math.cos(self.slope)])

    def orientation(self) -> Quaternion:
        """Quaternion (w, x, y, z) turning the world z axis into the plane normal: a turn to the
        heading, then the slope pitched down about the turned y axis."""
        return quat_from_rpy(0.0, -self.slope, self.heading)

    def pose_extent(self, footprint: float = 0.0) -> float:
        """How far from the origin [m] (|x|, |y|) a reset may place a rover: PLANE_EXTENT."""
        return PLANE_EXTENT

    def describe(self) -> dict:
        return {"kind": self.kind, "slope_deg": math.degrees(self.slope), "heading_deg": math.degrees(self.heading)}


@dataclasses.dataclass(frozen=True)
class HeightfieldTerrain:
    """A seeded rough heightfield, centred on the origin, with a level pad where the rover starts.

    size: grid points per side; spacing: grid step [m]; rms_height: RMS height [m];
    correlation_length: Gaussian correlation length of the roughness [m]; flat_radius: radius of
    the level start pad around the origin [m]; seed: RNG seed (same seed, same terrain).
    """

    seed: int = 0
    size: int = 256
    spacing: float = 0.05
    rms_height: float = 0.02
    correlation_length: float = 0.25
    flat_radius: float = 0.8

    kind = "heightfield"

    def __post_init__(self) -> None:
        if not (isinstance(self.size, int) and 16 <= self.size <= 1024):
            raise ValueError(f"size must be an int number of grid points in [16, 1024], got {self.size!r}")
        for name in ("spacing", "correlation_length"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a positive length [m], got {value!r}")
        if not (math.isfinite(self.rms_height) and 0 <= self.rms_height <= 0.2):
            raise ValueError(f"rms_height must be in [0, 0.2] m, got {self.rms_height!r}")
        if not (math.isfinite(self.flat_radius) and self.flat_radius >= 0):
            raise ValueError(f"flat_radius must be >= 0 m, got {self.flat_radius!r}")
        object.__setattr__(self, "_heights", None)

    @property
    def extent(self) -> float:
        """Side length of the field [m]."""
        return (self.size - 1) * self.spacing

    def pose_extent(self, footprint: float = 0.0) -> float:
        """How far from the origin [m] (|x|, |y|) a reset may place a rover whose wheels reach
        `footprint` [m] from its base: the whole rover on the field (past its edge it falls, and
        the simulator reports it lost). Never below 0: the origin, on the level pad, always fits."""
        return max(self.extent / 2.0 - footprint, 0.0)

    def heights(self) -> np.ndarray:
        """(size, size) heights [m], index [ix, iy] at x = (ix - (size-1)/2) * spacing (same for y)."""
        cached = self._heights  # type: ignore[attr-defined]
        if cached is not None:
            return cached
        rng = np.random.default_rng(self.seed)
        noise = rng.standard_normal((self.size, self.size))
        freq = np.fft.fftfreq(self.size, d=self.spacing)
        kx, ky = np.meshgrid(freq, freq, indexing="ij")
        # Gaussian spectrum: smooth bumps of about the correlation length.
        spectrum = np.exp(-((math.pi * self.correlation_length) ** 2) * (kx**2 + ky**2))
        field = np.real(np.fft.ifft2(np.fft.fft2(noise) * spectrum))
        std = float(np.std(field))
        field = field * (self.rms_height / std) if std > 0 else field * 0.0
        axis = (np.arange(self.size) - (self.size - 1) / 2.0) * self.spacing
        gx, gy = np.meshgrid(axis, axis, indexing="ij")
        radius = np.hypot(gx, gy)
        # Smooth blend from the level pad to the full roughness over one correlation length.
        blend = np.clip((radius - self.flat_radius) / self.correlation_length, 0.0, 1.0)
        blend = blend * blend * (3.0 - 2.0 * blend)
        field = field * blend
        field.setflags(write=False)
        object.__setattr__(self, "_heights", field)
        return field

    def _grid(self, x: float, y: float) -> tuple[int, int, float, float]:
        half = (self.size - 1) / 2.0
        fx = min(max(x / self.spacing + half, 0.0), self.size - 1.000001)
        fy = min(max(y / self.spacing + half, 0.0), self.size - 1.000001)
        ix, iy = int(fx), int(fy)
        return ix, iy, fx - ix, fy - iy

    def height(self, x: float, y: float) -> float:
        h = self.heights()
        ix, iy, tx, ty = self._grid(x, y)
        return float(
            h[ix, iy] * (1 - tx) * (1 - ty)
            + h[ix + 1, iy] * tx * (1 - ty)
            + h[ix, iy + 1] * (1 - tx) * ty
            + h[ix + 1, iy + 1] * tx * ty
        )

    def normal(self, x: float, y: float) -> np.ndarray:
        d = self.spacing
        gx = (self.height(x + d, y) - self.height(x - d, y)) / (2 * d)
        gy = (self.height(x, y + d) - self.height(x, y - d)) / (2 * d)
        n = np.array([-gx, -gy, 1.0])
        return n / np.linalg.norm(n)

    def describe(self) -> dict:
        return {
            "kind": self.kind,
            "seed": self.seed,
            "size": self.size,
            "spacing_m": self.spacing,
            "extent_m": self.extent,
            "rms_height_m": self.rms_height,
            "correlation_length_m": self.correlation_length,
            "flat_radius_m": self.flat_radius,
        }

    @classmethod
    def from_description(cls, description: dict) -> HeightfieldTerrain:
        """The terrain describe() described (the viewer rebuilds the same heights from it);
        keys a description lacks take the defaults."""
        if description.get("kind", cls.kind) != cls.kind:
            raise ValueError(f"not a heightfield description: kind {description.get('kind')!r}")
        default = cls()
        return cls(
            seed=int(description.get("seed", default.seed)),
            size=int(description.get("size", default.size)),
            spacing=float(description.get("spacing_m", default.spacing)),
            rms_height=float(description.get("rms_height_m", default.rms_height)),
            correlation_length=float(description.get("correlation_length_m", default.correlation_length)),
            flat_radius=float(description.get("flat_radius_m", default.flat_radius)),
        )


Terrain = FlatTerrain | InclineTerrain | HeightfieldTerrain
#: The terrain names make_terrain takes, in the order the settings and CLIs list them.
TERRAIN_KINDS: tuple[str, ...] = tuple(t.kind for t in (FlatTerrain, InclineTerrain, HeightfieldTerrain))


def make_terrain(kind: str, *, slope_deg: float = 0.0, heading_deg: float = 0.0, seed: int = 0) -> Terrain:
    """A terrain by name, for CLIs and settings: "flat", "incline" (slope_deg, heading_deg), "heightfield" (seed)."""
    if kind == "flat":
        return FlatTerrain()
    if kind == "incline":
        return InclineTerrain(slope=math.radians(slope_deg), heading=math.radians(heading_deg))
    if kind == "heightfield":
        return HeightfieldTerrain(seed=seed)
    raise ValueError(f"terrain must be one of {list(TERRAIN_KINDS)}, got {kind!r}")


def terrain_info(terrain: Terrain) -> TerrainInfo:
    """The terrain as a backend reports it (BackendStatus.terrain): its describe() as plain data."""
    return TerrainInfo.from_description(terrain.describe())


def heightfield_from_info(info: TerrainInfo) -> HeightfieldTerrain:
    """The heightfield a TerrainInfo of kind "heightfield" describes (ValueError for other kinds)."""
    return HeightfieldTerrain.from_description(info.as_description())
