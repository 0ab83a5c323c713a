"""Geometry of the PRISM imager: which table point each (motor angle, pixel) sees.

Frames and conventions (shared by the simulator, the reconstruction and the file formats):

*Rig frame*, mm: the prism axis is the x axis; z is up; y is horizontal, positive towards the
camera. The camera's projection centre is at (0, camera_distance_mm, camera_axis_height_mm), its
optical axis points along -y, horizontally, and its slit (the line of `width_px` pixels) is
parallel to x, so every pixel's ray lies in the plane z = camera_axis_height_mm.

*Prism*: a regular n-gon (n = `facets`) of circumradius r; facet planes lie at the apothem
a = r cos(pi/n) from the axis. In the paper's motor-angle convention the facet in use has its
outward normal at angle psi = -(theta + pi/n) from +y (towards +z). Reflection of the horizontal
ray then leaves at angle 2 psi, i.e. at the scanned angle gamma = pi/2 + 2 psi off the downward
vertical, which is the paper's gamma = 3 pi/10 - 2 theta for n = 10. One facet is used for
theta in [pi/4 - 2 pi/n, pi/4] = [pi/20, pi/4]; at both ends the ray meets a vertex.

*Table frame*, mm: origin at the nadir point (gamma = 0) on the table plane, which lies
`working_height_mm` below the optical axis; x along the slit (pixel column u increases with x),
y along the scan (increases with gamma), z up.

Two projection models map (theta, u) to table (x, y):

* `PaperModel` - the paper's formulas: y = h tan(gamma), x = (u - u0) dx k(theta),
  k = 1/cos(gamma). It neglects that the reflection point slides along the facet (by ~5 mm
  in the reference rig) and the camera-to-mirror distance.
* `ExactModel` - planar-mirror geometry in closed form: the reflection point on the line
  z = z_A, y_m = (a - z_A sin psi) / cos psi, then y = y_m - y_m(nadir) + h tan(gamma) and
  x = tan(alpha_u) * L(theta), with L = (c - y_m) + h / cos(gamma) the unfolded ray length in
  the y-z plane and tan(alpha_u) = t (1 + k1 t^2), t = (u - u0) dx / L(nadir). This is the
  model that geometric calibration fits.

All functions are vectorised over numpy arrays; angles are in radians.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Literal, Protocol

import numpy as np

from spectralgrasp.errors import CalibrationError, FieldError

# Reference configuration: docs/reference-data.md ("Reference configuration").
_R_MM = 73.5  # prism circumradius, docs/reference-data.md
# Nadir footprint of one pixel: a 38 deg lens (docs/reference-data.md: FX10 standard lens, unverified)
# over 512 binned pixels, at the unfolded nadir ray length of the reference rig (451.1 mm):
# 2 * 451.1 * tan(19 deg) / 512.
# h of the reference configuration: the paper's release, optical axis to table (docs/reference-data.md).
# The nominal geometry, the simulated rig and the cell's layout all default to it.
WORKING_HEIGHT_MM = 348.0
_NADIR_PIXEL_MM = 0.6067


@dataclass(frozen=True)
class PrismGeometry:
    """All parameters of the imager's geometry (defaults: the reference configuration)."""

    facets: int = 10
    circumradius_mm: float = _R_MM
    # Height of the camera's optical axis relative to the prism axis (docs/reference-data.md: -(sqrt 2 / 2) r).
    camera_axis_height_mm: float = -math.sqrt(2.0) / 2.0 * _R_MM
    # Horizontal distance from the lens' projection centre to the prism axis (assumed: the lens
    # sits ~80 mm in front of the facets, a compact mount; not given by the paper).
    camera_distance_mm: float = 150.0
    # h: from the optical axis (where it meets the facets) down to the table.
    working_height_mm: float = WORKING_HEIGHT_MM
    nadir_pixel_mm: float = _NADIR_PIXEL_MM  # dx: one pixel's footprint along x at gamma = 0
    width_px: int = 512  # spatial pixels per frame (after binning)
    optical_center_px: float = 255.5  # column u that sees x = 0
    rows: int = 871  # rows of the reconstructed image, one per motor-angle step
    # Encoder zero error ("facet phase"): the true angle is the reported angle + this offset.
    theta_offset_rad: float = 0.0
    radial_k1: float = 0.0  # lens radial distortion on tan(alpha), dimensionless

    def __post_init__(self) -> None:
        if self.facets < 3:
            raise FieldError("cube.geometry.PrismGeometry", "facets", f"facets must be >= 3, got {self.facets}")
        for name in ("circumradius_mm", "working_height_mm", "nadir_pixel_mm"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise FieldError(
                    "cube.geometry.PrismGeometry", "(argument)", f"{name} must be a positive finite number, got {v}"
                )
        if self.width_px < 1 or self.rows < 2:
            raise FieldError(
                "cube.geometry.PrismGeometry",
                "width_px",
                f"width_px >= 1 and rows >= 2 needed, got {self.width_px}, {self.rows}",
            )

    # --- derived quantities -------------------------------------------------------------
    @property
    def apothem_mm(self) -> float:
        return self.circumradius_mm * math.cos(math.pi / self.facets)

    @property
    def fov_rad(self) -> float:
        """Scanned field of view: 720 deg / n."""
        return 4.0 * math.pi / self.facets

    @property
    def theta_range_rad(self) -> tuple[float, float]:
        """Motor angles of one facet sweep, paper convention ([pi/20, pi/4] for a decagon)."""
        return (math.pi / 4 - 2 * math.pi / self.facets, math.pi / 4)

    @property
    def theta_nadir_rad(self) -> float:
        lo, hi = self.theta_range_rad
        return 0.5 * (lo + hi)

    @property
    def theta_step_rad(self) -> float:
        lo, hi = self.theta_range_rad
        return (hi - lo) / (self.rows - 1)

    def row_theta_rad(self) -> np.ndarray:
        """Motor angle of each raw-image row; row 0 is the smallest gamma (largest theta)."""
        lo, hi = self.theta_range_rad
        return np.linspace(hi, lo, self.rows)

    def gamma_rad(self, theta_rad: np.ndarray | float) -> np.ndarray:
        """Scanned angle gamma = pi/2 - 2 pi/n - 2 (theta + offset)  (= 3pi/10 - 2 theta)."""
        t = np.asarray(theta_rad, dtype=np.float64) + self.theta_offset_rad
        return math.pi / 2 - 2 * math.pi / self.facets - 2.0 * t

    def with_working_height(self, working_height_mm: float) -> "PrismGeometry":
        """Same rig and lens at another table height: dx scales with the unfolded ray length."""
        scale = (self.camera_distance_mm - _reflection_y(self, -math.pi / 4) + working_height_mm) / (
            self.camera_distance_mm - _reflection_y(self, -math.pi / 4) + self.working_height_mm
        )
        return dataclasses.replace(
            self, working_height_mm=working_height_mm, nadir_pixel_mm=self.nadir_pixel_mm * scale
        )

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> "PrismGeometry":
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = set(d) - names
        if unknown:
            raise CalibrationError(f"unknown geometry parameters {sorted(unknown)}; known: {sorted(names)}")
        kinds = {f.name: f.type for f in dataclasses.fields(cls)}
        out = {}
        for k, v in d.items():
            if kinds[k] in ("int", int):
                if not math.isfinite(float(v)) or float(v) != int(v):
                    raise CalibrationError(f"geometry parameter {k} must be an integer, got {v!r}")
                out[k] = int(v)
            else:
                out[k] = float(v)
        return cls(**out)


# What a PRISM-class imager can physically be (bench or sorting cell). A value outside is not another
# rig but a broken file: wrong units, a flipped bit, a typo. Generous on purpose: they refuse nonsense
# such as a 10^12 mm working height, not unusual rigs. (lo, hi, unit).
PLAUSIBLE_RANGES: dict[str, tuple[float, float, str]] = {
    "facets": (3, 64, ""),
    "circumradius_mm": (1.0, 2000.0, "mm"),
    "camera_axis_height_mm": (-2000.0, 2000.0, "mm"),
    "camera_distance_mm": (1.0, 10000.0, "mm"),
    "working_height_mm": (10.0, 10000.0, "mm"),
    "nadir_pixel_mm": (1e-4, 100.0, "mm"),
    "width_px": (1, 65535, "px"),
    "optical_center_px": (-65535, 131070, "px"),  # may lie off a small sensor (off-axis lens), not 10^6 px
    "rows": (2, 1_000_000, ""),
    "theta_offset_rad": (-0.5, 0.5, "rad"),
    "radial_k1": (-10.0, 10.0, ""),
}


def implausible_field(g: PrismGeometry) -> tuple[str, str] | None:
    """(field, problem with the plausible range) for the first implausible field of `g`, else None."""
    for name, (lo, hi, unit) in PLAUSIBLE_RANGES.items():
        v, u = getattr(g, name), f" {unit}" if unit else ""
        if not (math.isfinite(v) and lo <= v <= hi):
            return name, f"{v!r}{u} is not physically plausible (plausible: {lo:g} .. {hi:g}{u})"
    return None


def _reflection_y(g: PrismGeometry, psi: np.ndarray | float) -> np.ndarray:
    """y (rig frame) where the horizontal ray z = z_A meets the facet of outward normal psi."""
    psi = np.asarray(psi, dtype=np.float64)
    return (g.apothem_mm - g.camera_axis_height_mm * np.sin(psi)) / np.cos(psi)


class ProjectionModel(Protocol):
    """Maps motor angle and pixel column to table coordinates (mm), and back."""

    geometry: PrismGeometry
    name: str

    def y_mm(self, theta_rad: np.ndarray) -> np.ndarray: ...

    def x_mm(self, u_px: np.ndarray, theta_rad: np.ndarray) -> np.ndarray: ...

    def theta_for_y(self, y_mm: np.ndarray) -> np.ndarray: ...

    def u_for_x(self, x_mm: np.ndarray, theta_rad: np.ndarray) -> np.ndarray: ...

    def on_facet(self, theta_rad: np.ndarray, margin_mm: float = 0.0) -> np.ndarray:
        """bool: True where the camera's ray meets the facet in use (not beyond its vertex);
        margin_mm: the beam's half-height at the facet, which must be on the facet too."""
        ...


class _TabulatedInverse:
    """theta_for_y by interpolation in a dense table of y(theta) (y is monotonic in theta)."""

    _n_table = 8192

    def _build_table(self) -> None:
        lo, hi = self.geometry.theta_range_rad
        margin = 0.05 * (hi - lo)  # a little beyond the facet, for out-of-range queries
        theta = np.linspace(lo - margin, hi + margin, self._n_table)
        y = self.y_mm(theta)
        order = np.argsort(y)
        if np.any(np.diff(y[order]) <= 0):
            raise CalibrationError("y(theta) is not monotonic: geometry parameters are implausible")
        self._y_table, self._theta_table = y[order], theta[order]

    def theta_for_y(self, y_mm: np.ndarray) -> np.ndarray:
        if not hasattr(self, "_y_table"):
            self._build_table()
        y = np.asarray(y_mm, dtype=np.float64)
        out = np.interp(y, self._y_table, self._theta_table, left=np.nan, right=np.nan)
        return out


@dataclass
class PaperModel(_TabulatedInverse):
    """The paper's nominal formulas: y = h tan(gamma), x = (u - u0) dx k(theta)."""

    geometry: PrismGeometry
    name: str = "paper"

    def y_mm(self, theta_rad: np.ndarray) -> np.ndarray:
        return self.geometry.working_height_mm * np.tan(self.geometry.gamma_rad(theta_rad))

    def k(self, theta_rad: np.ndarray) -> np.ndarray:
        """Width scale k(theta) = sqrt(1 + 1/tan^2(pi/5 + 2 theta)) = 1/cos(gamma)."""
        return 1.0 / np.cos(self.geometry.gamma_rad(theta_rad))

    def x_mm(self, u_px: np.ndarray, theta_rad: np.ndarray) -> np.ndarray:
        g = self.geometry
        return (np.asarray(u_px, dtype=np.float64) - g.optical_center_px) * g.nadir_pixel_mm * self.k(theta_rad)

    def u_for_x(self, x_mm: np.ndarray, theta_rad: np.ndarray) -> np.ndarray:
        g = self.geometry
        return g.optical_center_px + np.asarray(x_mm, dtype=np.float64) / (g.nadir_pixel_mm * self.k(theta_rad))

    def on_facet(self, theta_rad: np.ndarray, margin_mm: float = 0.0) -> np.ndarray:
        """All True: the paper's formulas have no reflection point, hence no facet edge."""
        return np.ones(np.shape(theta_rad), dtype=bool)


@dataclass
class ExactModel(_TabulatedInverse):
    """Planar-mirror geometry with the sliding reflection point and the camera distance."""

    geometry: PrismGeometry
    name: str = "exact"

    def _psi(self, theta_rad: np.ndarray) -> np.ndarray:
        g = self.geometry
        return -(np.asarray(theta_rad, dtype=np.float64) + g.theta_offset_rad + math.pi / g.facets)

    def y_mm(self, theta_rad: np.ndarray) -> np.ndarray:
        g = self.geometry
        gamma = g.gamma_rad(theta_rad)
        return (
            _reflection_y(g, self._psi(theta_rad))
            - _reflection_y(g, -math.pi / 4)
            + g.working_height_mm * np.tan(gamma)
        )

    def facet_offset_mm(self, theta_rad: np.ndarray) -> np.ndarray:
        """Signed distance along the facet from its centre to the reflection point of the ray
        z = z_A: s = -y_m sin(psi) + z_A cos(psi) (the facet's centre a (cos psi, sin psi) is at
        s = 0), i.e. s = z_A / cos(psi) - a tan(psi)."""
        g = self.geometry
        psi = self._psi(theta_rad)
        return g.camera_axis_height_mm / np.cos(psi) - g.apothem_mm * np.tan(psi)

    def on_facet(self, theta_rad: np.ndarray, margin_mm: float = 0.0) -> np.ndarray:
        """True where the ray z = camera_axis_height_mm meets the facet in use within its chord:
        |s| <= r sin(pi/n) (half the facet's length). NaN angles give False.

        margin_mm (default 0: the chief ray only): half the height of the beam where it meets the
        facet (at most the lens's entrance pupil radius, f / 2N). A height offset dz moves the
        reflection point by dz / cos(psi) along the facet, so the whole beam is on the facet where
        |s| + margin_mm / |cos psi| <= r sin(pi/n); nearer the vertex part of the beam reaches the
        neighbouring facet and the pixel mixes in the far end of the table.

        The nominal sweep [pi/20, pi/4] ends exactly at the vertices, so a tolerance of
        _ON_FACET_TOL_MM absorbs rounding (theta_for_y's table: ~2e-9 rad, ~3e-7 mm along the facet).
        """
        if not (math.isfinite(margin_mm) and margin_mm >= 0):
            raise FieldError(
                "cube.geometry.ExactModel.on_facet",
                "margin_mm",
                f"margin_mm must be a finite number >= 0, got {margin_mm}",
            )
        g = self.geometry
        half_chord = g.circumradius_mm * math.sin(math.pi / g.facets)
        reach = np.abs(self.facet_offset_mm(theta_rad))
        if margin_mm > 0:
            reach = reach + margin_mm / np.abs(np.cos(self._psi(theta_rad)))
        with np.errstate(invalid="ignore"):
            return reach <= half_chord + _ON_FACET_TOL_MM

    def path_length_mm(self, theta_rad: np.ndarray) -> np.ndarray:
        """Unfolded length, in the y-z plane, of the ray from the lens to the table."""
        g = self.geometry
        gamma = g.gamma_rad(theta_rad)
        return (g.camera_distance_mm - _reflection_y(g, self._psi(theta_rad))) + g.working_height_mm / np.cos(gamma)

    @property
    def tan_per_px(self) -> float:
        """tan(alpha) per pixel near the optical centre: dx over the nadir ray length."""
        g = self.geometry
        l0 = g.camera_distance_mm - _reflection_y(g, -math.pi / 4) + g.working_height_mm
        if l0 <= 0:
            raise CalibrationError(f"camera_distance_mm={g.camera_distance_mm} puts the lens inside the prism")
        return g.nadir_pixel_mm / l0

    def x_mm(self, u_px: np.ndarray, theta_rad: np.ndarray) -> np.ndarray:
        g = self.geometry
        t = (np.asarray(u_px, dtype=np.float64) - g.optical_center_px) * self.tan_per_px
        return t * (1.0 + g.radial_k1 * t * t) * self.path_length_mm(theta_rad)

    def u_for_x(self, x_mm: np.ndarray, theta_rad: np.ndarray) -> np.ndarray:
        g = self.geometry
        tan_alpha = np.asarray(x_mm, dtype=np.float64) / self.path_length_mm(theta_rad)
        t = tan_alpha.copy()
        if g.radial_k1 != 0.0:
            for _ in range(6):  # Newton on t (1 + k1 t^2) = tan_alpha; converges in 3-4 steps
                f = t * (1.0 + g.radial_k1 * t * t) - tan_alpha
                t = t - f / (1.0 + 3.0 * g.radial_k1 * t * t)
        return g.optical_center_px + t / self.tan_per_px


# Rounding allowance of ExactModel.on_facet, mm along the facet (assumed: 0.1 um, far below any
# mechanical tolerance, far above float rounding; one row of 871 moves the point by ~50 um).
_ON_FACET_TOL_MM = 1e-4

ModelName = Literal["paper", "exact"]


def make_model(geometry: PrismGeometry, name: ModelName = "exact") -> ProjectionModel:
    if name == "paper":
        return PaperModel(geometry)
    if name == "exact":
        return ExactModel(geometry)
    raise FieldError(
        "cube.geometry.make_model", "name", f"unknown projection model {name!r}; choose 'paper' or 'exact'"
    )


@dataclass(frozen=True)
class MetricGrid:
    """A uniform table-frame grid: pixel (i, j) of a corrected cube is (x_mm[j], y_mm[i])."""

    x_mm: np.ndarray
    y_mm: np.ndarray

    @property
    def shape(self) -> tuple[int, int]:
        return (self.y_mm.size, self.x_mm.size)

    @property
    def pixel_mm(self) -> tuple[float, float]:
        """(dy, dx) spacing in mm."""
        return (float(self.y_mm[1] - self.y_mm[0]), float(self.x_mm[1] - self.x_mm[0]))


def default_grid(model: ProjectionModel, rows: int | None = None, cols: int | None = None) -> MetricGrid:
    """The default corrected grid: the full scan in y; in x the swath that every row sees.

    The swath is narrowest near nadir (the ray is shortest there), so x is limited to what the
    narrowest row covers: the corrected cube then has no unseen corners.
    """
    g = model.geometry
    rows = rows or g.rows
    cols = cols or g.width_px
    lo, hi = g.theta_range_rad
    y_ends = model.y_mm(np.array([lo, hi]))
    theta = np.linspace(lo, hi, 4 * g.rows) - g.theta_offset_rad
    x_first = model.x_mm(np.zeros_like(theta), theta)
    x_last = model.x_mm(np.full_like(theta, g.width_px - 1.0), theta)
    x_lo = np.minimum(x_first, x_last).max()
    x_hi = np.maximum(x_first, x_last).min()
    return MetricGrid(
        x_mm=np.linspace(x_lo, x_hi, cols),
        y_mm=np.linspace(y_ends.min(), y_ends.max(), rows),
    )
