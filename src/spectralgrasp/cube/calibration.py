"""Geometric calibration: fit the ExactModel's parameters from a scan of a dot-grid target.

1. Assemble the raw reflectance image on the motor-angle grid (`assemble_raw`) and find the dots
   there (`dots.detect_dots`): sub-pixel centroids (theta, u) of what the sensor saw.
2. Match each dot to a node of the known grid: map it to the table with the current model and
   take the nearest node, if it is close (a fraction of the pitch) and no other dot claims it.
   First with the nominal model (after removing the median offset), then with the fitted one.
3. Fit the model's parameters with `scipy.optimize.least_squares` on the table-frame residuals
   model(theta_d, u_d) - (X, Y) in mm (robust loss, one round of outlier rejection).

Identifiability, checked with the Jacobian at the fit to the simulator's 13 x 9 dot grid on the
reference rig (871 x 512): working_height_mm and camera_axis_height_mm are 0.98 correlated (both
mostly scale y), nadir_pixel_mm and radial_k1 -0.9 (both scale x towards the edges), and
camera_distance_mm is weakly determined (~13 mm of parameter per mm of residual); the encoder
zero and the optical centre are well determined. So camera_axis_height_mm and
camera_distance_mm get a Gaussian prior around the nominal value (a CAD drawing / tape measure
knows them to a few mm), which also pins the working height.

The calibration file (JSON, written atomically) has exactly these top-level keys:
  format          "spectralgrasp.geometry_calibration"
  format_version  1
  model_name      "exact"
  geometry        the fitted PrismGeometry fields (PrismGeometry.to_dict())
  nominal_geometry the scan's nominal geometry the fit started from
  target          the dot-grid target JSON used
  fit             {"parameters": [...fitted names], "priors_sigma": {...}, "uncertainty": {...1-sigma},
                   "rms_residual_px", "rms_residual_mm", "max_residual_px", "n_points", "n_detected",
                   "n_rejected", "grid_pixel_mm": [dy, dx], "residual_px_percentiles": {...}}
  points          [[theta_rad, u_px, x_mm, y_mm, residual_x_mm, residual_y_mm], ...] the fitted dots
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
from dataclasses import dataclass, field

import numpy as np

from spectralgrasp.cube.dots import DotGridTarget, band_mean, detect_dots, parse_target
from spectralgrasp.cube.geometry import ExactModel, PrismGeometry, ProjectionModel, default_grid, implausible_field
from spectralgrasp.cube.reconstruct import assemble_raw
from spectralgrasp.cube.scanfile import RawScan
from spectralgrasp.errors import CalibrationError
from spectralgrasp.util_io import write_json

FORMAT_NAME = "spectralgrasp.geometry_calibration"
FORMAT_VERSION = 1
_TOP_KEYS = ("format", "format_version", "model_name", "geometry", "nominal_geometry", "target", "fit", "points")

# Parameters fitted by default, and the 1-sigma priors of the weakly identifiable ones (assumed:
# what a tape measure / the CAD drawing gives for the mount, and a generous bound on the barrel
# distortion of a C-mount lens at the field edge, |k1| t^2 ~ a few %).
DEFAULT_PARAMETERS = (
    "working_height_mm",
    "theta_offset_rad",
    "optical_center_px",
    "nadir_pixel_mm",
    "camera_axis_height_mm",
    "camera_distance_mm",
    "radial_k1",
)
DEFAULT_PRIOR_SIGMA = {"camera_axis_height_mm": 2.0, "camera_distance_mm": 5.0, "radial_k1": 0.5}
# Expected centroid noise (assumed, ~0.1 px of a 0.6 mm pixel): weights the data against the priors.
_POINT_SIGMA_MM = 0.06


@dataclass(frozen=True)
class CalibrationOptions:
    parameters: tuple[str, ...] = DEFAULT_PARAMETERS
    prior_sigma: dict = field(default_factory=lambda: dict(DEFAULT_PRIOR_SIGMA))
    match_radius_pitch: float = 0.3  # accept a dot within this fraction of the pitch of its node
    outlier_sigma: float = 5.0  # reject residuals beyond this many robust sigmas (after the first fit)
    min_points: int = 10  # fewer matched dots: CalibrationError
    detection_bands: int = 24  # at most this many bands are averaged for detection


@dataclass(frozen=True)
class GeometryCalibration:
    """A fitted projection model and how well it fits its target scan.

    Residuals are the fitted model's table position of each detected dot minus the dot's known
    position; `_px` figures are the Euclidean residual in pixels of the fitted model's default
    grid (x residual / grid dx, y residual / grid dy). These are training residuals: judge a
    calibration on another scan (experiments/geometry.py).
    """

    geometry: PrismGeometry
    model_name: str = "exact"
    rms_residual_px: float = math.nan
    rms_residual_mm: float = math.nan
    max_residual_px: float = math.nan
    n_points: int = 0
    n_detected: int = 0
    n_rejected: int = 0
    parameters: tuple[str, ...] = ()
    uncertainty: dict = field(default_factory=dict)
    prior_sigma: dict = field(default_factory=dict)
    grid_pixel_mm: tuple[float, float] = (math.nan, math.nan)
    residual_px_percentiles: dict = field(default_factory=dict)
    nominal_geometry: PrismGeometry | None = None
    target: dict | None = None
    points: np.ndarray = field(default_factory=lambda: np.empty((0, 6)))

    def model(self) -> ProjectionModel:
        if self.model_name != "exact":
            raise CalibrationError(f"unknown model_name {self.model_name!r} (this version writes 'exact')")
        return ExactModel(self.geometry)

    def to_dict(self) -> dict:
        return {
            "format": FORMAT_NAME,
            "format_version": FORMAT_VERSION,
            "model_name": self.model_name,
            "geometry": self.geometry.to_dict(),
            "nominal_geometry": self.nominal_geometry.to_dict() if self.nominal_geometry else None,
            "target": self.target,
            "fit": {
                "parameters": list(self.parameters),
                "priors_sigma": dict(self.prior_sigma),
                "uncertainty": dict(self.uncertainty),
                "rms_residual_px": self.rms_residual_px,
                "rms_residual_mm": self.rms_residual_mm,
                "max_residual_px": self.max_residual_px,
                "n_points": self.n_points,
                "n_detected": self.n_detected,
                "n_rejected": self.n_rejected,
                "grid_pixel_mm": list(self.grid_pixel_mm),
                "residual_px_percentiles": dict(self.residual_px_percentiles),
            },
            "points": np.asarray(self.points, dtype=np.float64).tolist(),
        }

    def save(self, path: str | os.PathLike) -> None:
        """Write the calibration JSON atomically (keys: module docstring)."""
        write_json(path, self.to_dict())


def load_calibration(path: str | os.PathLike) -> GeometryCalibration:
    """Read a calibration JSON; CalibrationError names what is wrong."""
    src = str(path)
    try:
        text = open(src, encoding="utf-8").read()
    except OSError as e:
        raise CalibrationError(f"{src}: cannot read the calibration file ({e})") from e
    except UnicodeDecodeError as e:
        raise CalibrationError(f"{src}: not a text (UTF-8 JSON) file ({e})") from e
    try:
        d = json.loads(text)
    except json.JSONDecodeError as e:
        raise CalibrationError(f"{src}: not valid JSON ({e})") from e
    return calibration_from_dict(d, src)


def calibration_from_dict(d: object, source: str = "calibration") -> GeometryCalibration:
    if not isinstance(d, dict):
        raise CalibrationError(f"{source}: expected a JSON object, got {type(d).__name__}")
    unknown = sorted(set(d) - set(_TOP_KEYS))
    if unknown:
        raise CalibrationError(f"{source}: unknown key(s) {unknown}; a calibration has keys {', '.join(_TOP_KEYS)}")
    for k in ("format", "format_version", "model_name", "geometry", "fit"):
        if k not in d:
            raise CalibrationError(
                f"{source}: key '{k}' missing (write the file with `spectralgrasp calibrate geometry`)"
            )
    if d["format"] != FORMAT_NAME:
        raise CalibrationError(f"{source}: key 'format' is {d['format']!r}, expected {FORMAT_NAME!r}")
    if d["format_version"] != FORMAT_VERSION:
        raise CalibrationError(
            f"{source}: format_version {d['format_version']!r} is not supported (this reads {FORMAT_VERSION})"
        )
    if d["model_name"] != "exact":
        raise CalibrationError(f"{source}: key 'model_name' is {d['model_name']!r}; only 'exact' is supported")

    def geometry(key: str) -> PrismGeometry | None:
        g = d.get(key)
        if g is None and key != "geometry":
            return None
        if not isinstance(g, dict):
            raise CalibrationError(f"{source}: key '{key}' must be an object of PrismGeometry fields")
        try:
            geo = PrismGeometry.from_dict(g)
        except CalibrationError as e:
            raise CalibrationError(f"{source}: key '{key}': {e}") from e
        except (TypeError, ValueError, OverflowError) as e:
            raise CalibrationError(f"{source}: key '{key}': {e}") from e
        bad = implausible_field(geo)
        if bad is not None:
            raise CalibrationError(
                f"{source}: key '{key}.{bad[0]}': {bad[1]} (a damaged file or a typo: "
                "recalibrate with `spectralgrasp calibrate geometry`)"
            )
        return geo

    fit = d["fit"]
    if not isinstance(fit, dict):
        raise CalibrationError(f"{source}: key 'fit' must be an object")
    target = d.get("target")
    if target is not None:
        parse_target(target, f"{source}: key 'target'")
    pts = d.get("points") or []
    try:
        points = np.asarray(pts, dtype=np.float64).reshape(-1, 6)
    except (TypeError, ValueError) as e:
        raise CalibrationError(f"{source}: key 'points' must be rows of 6 numbers ({e})") from e

    def num(key: str, default=math.nan):
        v = fit.get(key, default)
        if v is None or isinstance(v, bool) or not isinstance(v, (int, float)):
            raise CalibrationError(f"{source}: key 'fit.{key}' must be a number, got {v!r}")
        return v

    def count(key: str) -> int:
        v = num(key, 0)
        if not (math.isfinite(v) and v == int(v) and v >= 0):
            raise CalibrationError(f"{source}: key 'fit.{key}' must be a count (integer >= 0), got {v!r}")
        return int(v)

    def of_type(key: str, kind: type, default):
        v = fit.get(key, default)
        if not isinstance(v, kind):
            raise CalibrationError(
                f"{source}: key 'fit.{key}' must be a JSON {'object' if kind is dict else 'list'}, got {v!r}"
            )
        return v

    params = of_type("parameters", list, [])
    if not all(isinstance(p, str) for p in params):
        raise CalibrationError(f"{source}: key 'fit.parameters' must list parameter names, got {params!r}")
    grid = of_type("grid_pixel_mm", list, [math.nan, math.nan])
    if len(grid) != 2 or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in grid):
        raise CalibrationError(f"{source}: key 'fit.grid_pixel_mm' must be [dy, dx] in mm, got {grid!r}")

    return GeometryCalibration(
        geometry=geometry("geometry"),
        model_name=d["model_name"],
        rms_residual_px=float(num("rms_residual_px")),
        rms_residual_mm=float(num("rms_residual_mm")),
        max_residual_px=float(num("max_residual_px")),
        n_points=count("n_points"),
        n_detected=count("n_detected"),
        n_rejected=count("n_rejected"),
        parameters=tuple(params),
        uncertainty=dict(of_type("uncertainty", dict, {})),
        prior_sigma=dict(of_type("priors_sigma", dict, {})),
        grid_pixel_mm=(float(grid[0]), float(grid[1])),
        residual_px_percentiles=dict(of_type("residual_px_percentiles", dict, {})),
        nominal_geometry=geometry("nominal_geometry"),
        target=target,
        points=points,
    )


# --- detection in the raw image -----------------------------------------------------------------


@dataclass(frozen=True)
class RawDots:
    """Dots found in the raw motor-angle image: encoder angle and sensor column of each centroid."""

    theta_rad: np.ndarray
    u_px: np.ndarray
    n_components: int


def detection_bands(wavelength_nm: np.ndarray, max_bands: int) -> slice:
    """A slice of bands with good signal: 450-900 nm if the camera has them (halogen light is weak
    in the blue, docs/reference-data.md "Illumination"; silicon QE falls in the NIR), at most max_bands."""
    wl = np.asarray(wavelength_nm)
    inside = np.flatnonzero((wl >= 450.0) & (wl <= 900.0))
    lo, hi = (int(inside[0]), int(inside[-1]) + 1) if inside.size else (0, wl.size)
    step = max(1, math.ceil((hi - lo) / max_bands))
    return slice(lo, hi, step)


def detect_raw_dots(
    scan: RawScan, target: DotGridTarget, options: CalibrationOptions = CalibrationOptions()
) -> RawDots:
    """Dot centroids in the raw image, as (theta, u)."""
    g = scan.geometry
    raw = assemble_raw(scan, bands=detection_bands(scan.wavelength_nm, options.detection_bands))
    image = band_mean(raw.reflectance)
    # Expected dot area in raw pixels: largest at nadir (pixel footprint dx by 2 h step), about
    # half of that at the edges (the footprint grows by 1/cos and 1/cos^2 of gamma).
    row_mm = 2.0 * g.working_height_mm * g.theta_step_rad
    area_nadir = math.pi * (target.dot_diameter_mm / 2) ** 2 / (g.nadir_pixel_mm * row_mm)
    dots = detect_dots(image, min_area_px=max(2.0, 0.15 * area_nadir), max_area_px=3.0 * area_nadir + 9.0)
    theta = np.interp(dots.row, np.arange(raw.theta_rad.size), raw.theta_rad)
    return RawDots(theta, dots.col, dots.n_components)


# --- matching and fitting ---------------------------------------------------------------------


def _match(
    model: ProjectionModel,
    dots: RawDots,
    target: DotGridTarget,
    radius_mm: float,
    offset_mm: tuple[float, float] = (0.0, 0.0),
) -> tuple[np.ndarray, np.ndarray]:
    """(dot index, grid node index) pairs: nearest node within radius, one-to-one."""
    x = model.x_mm(dots.u_px, dots.theta_rad) - offset_mm[0]
    y = model.y_mm(dots.theta_rad) - offset_mm[1]
    node, dist = target.nearest_dot(x, y)
    ok = (node >= 0) & (dist <= radius_mm)
    # A node claimed by two dots is ambiguous: drop both.
    counts = np.bincount(node[ok], minlength=target.rows * target.cols)
    ok &= np.where(node >= 0, counts[np.maximum(node, 0)] == 1, False)
    return np.flatnonzero(ok), node[ok]


def _geometry_with(base: PrismGeometry, names: tuple[str, ...], p: np.ndarray) -> PrismGeometry:
    return dataclasses.replace(base, **{n: float(v) for n, v in zip(names, p)})


def _bounds(base: PrismGeometry, names: tuple[str, ...]) -> tuple[np.ndarray, np.ndarray]:
    """Physical bounds: keep every trial geometry valid (positive height and pixel size...)."""
    lo, hi = [], []
    for n in names:
        v = getattr(base, n)
        if n in ("working_height_mm", "nadir_pixel_mm", "camera_distance_mm"):
            lo.append(0.5 * v), hi.append(2.0 * v)
        elif n == "theta_offset_rad":
            lo.append(-math.radians(5)), hi.append(math.radians(5))
        elif n == "optical_center_px":
            lo.append(-0.5 * base.width_px), hi.append(1.5 * base.width_px)
        elif n == "camera_axis_height_mm":
            lo.append(v - 0.5 * base.circumradius_mm), hi.append(v + 0.5 * base.circumradius_mm)
        elif n == "radial_k1":
            lo.append(-5.0), hi.append(5.0)
        else:
            raise CalibrationError(f"parameter {n!r} cannot be fitted; choose from {DEFAULT_PARAMETERS}")
    return np.array(lo), np.array(hi)


def _fit(
    nominal: PrismGeometry,
    start: PrismGeometry,
    theta: np.ndarray,
    u: np.ndarray,
    xy_mm: np.ndarray,
    options: CalibrationOptions,
):
    from scipy.optimize import least_squares

    names = tuple(options.parameters)
    p_nom = np.array([getattr(nominal, n) for n in names])
    sig = np.array([options.prior_sigma.get(n, np.inf) for n in names], dtype=np.float64)
    has_prior = np.isfinite(sig)
    lo, hi = _bounds(nominal, names)
    p0 = np.clip([getattr(start, n) for n in names], lo + 1e-12 * np.abs(lo), hi - 1e-12 * np.abs(hi))
    # Parameters differ by orders of magnitude (rad vs mm): scale by a typical error size.
    scale = np.array(
        [
            {"theta_offset_rad": 1e-3, "nadir_pixel_mm": 1e-3 * nominal.nadir_pixel_mm, "radial_k1": 0.01}.get(n, 1.0)
            for n in names
        ]
    )

    def residuals(p):
        m = ExactModel(_geometry_with(nominal, names, p))
        r = np.concatenate([m.x_mm(u, theta) - xy_mm[:, 0], m.y_mm(theta) - xy_mm[:, 1]]) / _POINT_SIGMA_MM
        return np.concatenate([r, (p[has_prior] - p_nom[has_prior]) / sig[has_prior]])

    res = least_squares(residuals, p0, bounds=(lo, hi), x_scale=scale, loss="soft_l1", f_scale=3.0)
    g = _geometry_with(nominal, names, res.x)
    # 1-sigma uncertainty from the Gauss-Newton covariance, scaled by the data's own scatter.
    n_data = 2 * theta.size
    r = res.fun[:n_data] * _POINT_SIGMA_MM
    dof = max(1, n_data - len(names))
    s2 = float(np.sum(r**2) / dof) / _POINT_SIGMA_MM**2
    try:
        cov = np.linalg.pinv(res.jac.T @ res.jac) * max(s2, 1e-12)
        unc = {n: float(math.sqrt(max(cov[k, k], 0.0))) for k, n in enumerate(names)}
    except np.linalg.LinAlgError:
        unc = {n: math.nan for n in names}
    return g, unc


def _table_residuals(g: PrismGeometry, theta: np.ndarray, u: np.ndarray, xy_mm: np.ndarray) -> np.ndarray:
    m = ExactModel(g)
    return np.column_stack([m.x_mm(u, theta) - xy_mm[:, 0], m.y_mm(theta) - xy_mm[:, 1]])


def calibrate_geometry(
    scan: RawScan, target: dict | None = None, options: CalibrationOptions | None = None
) -> GeometryCalibration:
    """Fit the ExactModel from a raw scan of a dot grid (`target`: default the scan's own)."""
    options = options or CalibrationOptions()
    if target is None:
        if scan.target is None:
            raise CalibrationError(
                "no calibration target: the scan has no `target` attribute; pass the target JSON (--target FILE)"
            )
        target = scan.target
    tgt = parse_target(target)
    nominal = scan.geometry
    dots = detect_raw_dots(scan, tgt, options)
    need = max(options.min_points, len(options.parameters) + 2)
    if len(dots.theta_rad) < need:
        raise CalibrationError(
            f"only {len(dots.theta_rad)} usable dots detected ({dots.n_components} bright components before "
            f"the size/border filters); need at least {need}. Check that the target is in view, lit, "
            f"bright dots on a dark ground, and that dot_diameter_mm ({tgt.dot_diameter_mm}) is right"
        )
    # 1) nominal model, after removing the median offset (the encoder zero shifts everything).
    nom_model = ExactModel(nominal)
    idx, node = _match(nom_model, dots, tgt, 0.45 * tgt.pitch_mm)
    if idx.size == 0:
        raise CalibrationError(
            f"none of the {len(dots.theta_rad)} detected dots lies near a node of the target "
            f"grid ({tgt.rows} x {tgt.cols}, pitch {tgt.pitch_mm} mm, centre {tgt.center_mm}); "
            "check the target JSON"
        )
    pos = tgt.positions_mm()
    off = np.median(
        np.column_stack([nom_model.x_mm(dots.u_px[idx], dots.theta_rad[idx]), nom_model.y_mm(dots.theta_rad[idx])])
        - pos[node],
        axis=0,
    )
    radius = options.match_radius_pitch * tgt.pitch_mm
    idx, node = _match(nom_model, dots, tgt, radius, (float(off[0]), float(off[1])))
    geometry, unc = nominal, {}
    n_rejected = 0
    keep = np.ones(idx.size, dtype=bool)
    for it in range(4):
        if keep.sum() < need:
            raise CalibrationError(
                f"only {int(keep.sum())} of {len(dots.theta_rad)} detected dots matched the target grid "
                f"unambiguously (within {radius:.1f} mm of a node, one dot per node); need at least {need}. "
                "Check the target JSON's center_mm and pitch_mm"
            )
        i_k, n_k = idx[keep], node[keep]
        geometry, unc = _fit(nominal, geometry, dots.theta_rad[i_k], dots.u_px[i_k], pos[n_k], options)
        # re-match with the fitted model; then reject outliers of this fit
        new_idx, new_node = _match(ExactModel(geometry), dots, tgt, radius)
        res = _table_residuals(geometry, dots.theta_rad[new_idx], dots.u_px[new_idx], pos[new_node])
        e = np.hypot(res[:, 0], res[:, 1])
        sigma = 1.4826 * np.median(np.abs(e - np.median(e))) + 1e-6
        new_keep = e <= np.median(e) + options.outlier_sigma * max(sigma, _POINT_SIGMA_MM)
        stable = np.array_equal(new_idx, idx) and np.array_equal(new_keep, keep)
        idx, node, keep = new_idx, new_node, new_keep
        n_rejected = int((~keep).sum())
        if stable and it > 0:
            break
    i_k, n_k = idx[keep], node[keep]
    res = _table_residuals(geometry, dots.theta_rad[i_k], dots.u_px[i_k], pos[n_k])
    dy, dx = default_grid(ExactModel(geometry)).pixel_mm
    e_px = np.hypot(res[:, 0] / dx, res[:, 1] / dy)
    pts = np.column_stack([dots.theta_rad[i_k], dots.u_px[i_k], pos[n_k], res])
    return GeometryCalibration(
        geometry=geometry,
        model_name="exact",
        rms_residual_px=float(np.sqrt(np.mean(e_px**2))),
        rms_residual_mm=float(np.sqrt(np.mean(np.sum(res**2, axis=1)))),
        max_residual_px=float(e_px.max()),
        n_points=int(i_k.size),
        n_detected=len(dots.theta_rad),
        n_rejected=n_rejected,
        parameters=tuple(options.parameters),
        uncertainty=unc,
        prior_sigma=dict(options.prior_sigma),
        grid_pixel_mm=(dy, dx),
        residual_px_percentiles={str(q): float(np.percentile(e_px, q)) for q in (50, 90, 95, 99)},
        nominal_geometry=nominal,
        target=tgt.to_dict(),
        points=pts,
    )
