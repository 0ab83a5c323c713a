"""Frames + encoder angles -> calibrated reflectance, on the motor-angle grid or a metric grid.

Two outputs (paper, "Hyperspectral Image Reconstruction" and "Distortion Correction"):

* `assemble_raw(scan)` - the paper's reconstructed image before distortion correction: one
  row per nominal motor angle (`geometry.row_theta_rad()`, 871 rows), one column per sensor pixel.
* `reconstruct(scan, model, grid)` - the corrected cube: for every point (x_mm[j], y_mm[i]) of
  a uniform table-frame grid, the model gives the motor angle theta_i = theta_for_y(y_i) and
  the sensor column u_ij = u_for_x(x_j, theta_i); the value is interpolated bilinearly in
  (theta, u) from the frames.

Frames -> rows: frames are sorted by encoder angle (so out-of-order delivery does not matter)
and a frame whose angle is within `duplicate_tolerance_steps` of the previous one is dropped
(the same frame delivered twice). A row is interpolated linearly between the two frames that
bracket its angle if they are at most `gap_tolerance_steps` angle steps apart; otherwise the
row is a gap: NaN and `valid` False, never zeros (docs/reference-data.md, "Known weaknesses": unfilled rows left
at zero). Masks say why a pixel is invalid: gap, saturated, dead (an element that could not be
replaced), outside, off_facet (see below); and `repaired`, which does NOT make a pixel invalid:
it used a dead sensor element, replaced by interpolating its good neighbours along the slit in
the same band (radiometry.bad_pixel_replacement).

Facet edge: at the ends of a sweep the camera's ray can meet the prism beyond the facet in use
(across its vertex, when the rig is built with a camera height or encoder offset): that row sees
the far end of the table through the neighbouring facet. Rows whose motor angle is off the facet
according to the model (`ProjectionModel.on_facet`) are invalid, `off_facet`.

`StreamingReconstructor` takes frames one at a time during the sweep (a copy into a
preallocated buffer) and gives the batch result at the end.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numba
import numpy as np

from spectralgrasp.cube import kernel as _k
from spectralgrasp.cube.cubefile import Cube
from spectralgrasp.cube.geometry import ExactModel, MetricGrid, PrismGeometry, ProjectionModel, default_grid
from spectralgrasp.cube.radiometry import (
    RadiometricCalibration,
    RadiometryOptions,
    calibrate_radiometry,
    calibration_from_scan,
)
from spectralgrasp.cube.scanfile import RawScan
from spectralgrasp.errors import FieldError, StreamError


@dataclass(frozen=True)
class ReconstructOptions:
    """How frames are turned into rows (assumed values, in units of the angle step).

    The angle step is the larger of the nominal one (`geometry.theta_step_rad`: one frame per
    image row) and the median spacing of the frames (a camera run slower than one line per row
    is interpolated as such; only *local* holes count as gaps).

    - `gap_tolerance_steps`: rows are interpolated across at most this spacing; 2.5 bridges one
      dropped frame (spacing 2) but not two in a row (spacing 3).
    - `duplicate_tolerance_steps`: frames closer in angle than this are the same line twice.
    - `edge_tolerance_steps`: rows beyond the first/last frame by at most this much take that
      frame's value (the sweep's ends); further out they are gaps.
    - `facet_margin_mm`: rows are off_facet unless the beam's half-height this far around the
      chief ray also meets the facet in use (`ExactModel.on_facet`). 0 (default): the chief ray
      decides. A lens of aperture f / N sends a beam up to f / 2N high (~2 mm for an 8 mm f/2
      lens), and rows within that of a vertex mix in the neighbouring facet's view (the far end
      of the table) in proportion; a margin up to f / 2N masks them at the cost of rows.
    """

    gap_tolerance_steps: float = 2.5
    duplicate_tolerance_steps: float = 0.05
    edge_tolerance_steps: float = 0.5
    facet_margin_mm: float = 0.0
    radiometry: RadiometryOptions = field(default_factory=RadiometryOptions)


@dataclass
class RawImage:
    """The reflectance image on the motor-angle grid (before distortion correction).

    reflectance  float32 (rows, width, bands), NaN where `valid` is False
    theta_rad    float64 (rows,)   motor angle of each row (row 0: largest theta, smallest gamma)
    u_px         float64 (width,)  sensor column of each column (0 .. width - 1)
    """

    reflectance: np.ndarray
    theta_rad: np.ndarray
    u_px: np.ndarray
    wavelength_nm: np.ndarray
    valid: np.ndarray
    masks: dict[str, np.ndarray] = field(default_factory=dict)
    attrs: dict = field(default_factory=dict)


@dataclass(frozen=True)
class FrameOrder:
    """Frames sorted by angle with duplicates removed: frame `index[k]` is at `angle_rad[k]`."""

    index: np.ndarray  # int64, into the scan's frames
    angle_rad: np.ndarray  # float64, strictly increasing
    step_rad: float  # the angle step that the tolerances are measured in
    n_duplicates: int


def order_frames(
    motor_angle_rad: np.ndarray, geometry: PrismGeometry, options: ReconstructOptions = ReconstructOptions()
) -> FrameOrder:
    """Sort frames by angle and drop repeats (see ReconstructOptions)."""
    angle = np.asarray(motor_angle_rad, dtype=np.float64)
    if angle.ndim != 1 or angle.size < 2:
        raise StreamError(f"a sweep needs at least 2 frames with angles, got {angle.size}")
    bad = np.flatnonzero(~np.isfinite(angle))
    if bad.size:
        raise StreamError(
            f"{bad.size} frames have non-finite motor angles (first: frame {bad[0]}); drop them or re-read the encoder"
        )
    order = np.argsort(angle, kind="stable")
    a = angle[order]
    dup_tol = options.duplicate_tolerance_steps * geometry.theta_step_rad
    keep = np.ones(a.size, dtype=bool)
    # Compare with the last *kept* angle, so a run of near-identical angles collapses to one frame.
    d = np.diff(a)
    if np.any(d <= dup_tol):
        last = a[0]
        for k in range(1, a.size):
            if a[k] - last <= dup_tol:
                keep[k] = False
            else:
                last = a[k]
    order, a = order[keep], a[keep]
    if a.size < 2:
        raise StreamError("all frames have the same motor angle: the prism did not move")
    step = max(geometry.theta_step_rad, float(np.median(np.diff(a))))
    return FrameOrder(order.astype(np.int64), a, step, int((~keep).sum()))


_SNAP_STEPS = 1e-6


def bracket_rows(
    theta_rad: np.ndarray, frames: FrameOrder, options: ReconstructOptions = ReconstructOptions()
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """For each row angle: (f_lo, f_hi, w, flag), frame indices into the scan, weight of f_hi.

    flag is FLAG_OUTSIDE for rows with no angle (NaN: off the facet) and FLAG_GAP for rows whose
    bracketing frames are too far apart or that lie beyond the sweep's first/last frame.
    """
    theta = np.asarray(theta_rad, dtype=np.float64)
    a, idx = frames.angle_rad, frames.index
    n = a.size
    flag = np.zeros(theta.shape, dtype=np.uint8)
    finite = np.isfinite(theta)
    t = np.where(finite, theta, a[0])
    hi = np.clip(np.searchsorted(a, t, side="left"), 1, n - 1)
    lo = hi - 1
    spacing = a[hi] - a[lo]
    w = np.clip((t - a[lo]) / spacing, 0.0, 1.0)
    gap = spacing > options.gap_tolerance_steps * frames.step_rad
    # A row at a frame's angle (to float rounding) is that frame, whatever the spacing around it.
    snap = _SNAP_STEPS * frames.step_rad
    at_lo, at_hi = np.abs(t - a[lo]) <= snap, np.abs(a[hi] - t) <= snap
    hi = np.where(at_lo, lo, hi)
    lo = np.where(at_hi & ~at_lo, hi, lo)
    w = np.where(at_lo | at_hi, 0.0, w)
    gap &= ~(at_lo | at_hi)
    edge = options.edge_tolerance_steps * frames.step_rad
    below, above = t < a[0], t > a[-1]
    gap |= (below & (a[0] - t > edge)) | (above & (t - a[-1] > edge))
    flag[gap] = _k.FLAG_GAP
    flag[~finite] = _k.FLAG_OUTSIDE
    return idx[lo], idx[hi], w.astype(np.float32), flag


def _band_index(n_bands: int, bands: slice | None) -> np.ndarray:
    if bands is not None and not isinstance(bands, slice):
        raise FieldError(
            "cube.reconstruct._band_index",
            "bands",
            f"bands must be a slice of sensor rows (e.g. slice(49, 399)), got {bands!r}",
        )
    idx = np.arange(n_bands)[bands if bands is not None else slice(None)]
    if idx.size == 0:
        raise FieldError("cube.reconstruct._band_index", "bands", f"bands={bands} selects no band of {n_bands}")
    if np.any(np.diff(idx) <= 0):
        raise FieldError(
            "cube.reconstruct._band_index",
            "bands",
            f"bands={bands} must select sensor rows in increasing wavelength order (positive step)",
        )
    return idx.astype(np.int64)


def _run(
    frames: np.ndarray,
    motor_angle_rad: np.ndarray,
    geometry: PrismGeometry,
    cal: RadiometricCalibration,
    theta_rows: np.ndarray,
    u: np.ndarray,
    band_idx: np.ndarray,
    options: ReconstructOptions,
    on_facet: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray, dict]:
    """Shared by every path: frames + per-row angles + per-pixel columns -> (out, flags, info).

    on_facet: bool per row (None: all); rows with a finite angle that is off the facet are
    flagged off_facet."""
    n, _, width = frames.shape
    if width < 2:
        raise StreamError(f"frames are {width} pixel wide; interpolation along the slit needs at least 2")
    if motor_angle_rad.shape != (n,):
        raise StreamError(f"{motor_angle_rad.shape[0]} angles for {n} frames")
    if cal.dark_dn.shape != frames.shape[1:]:
        raise StreamError(
            f"radiometric calibration is for frames {cal.dark_dn.shape}, the scan's are {frames.shape[1:]}"
        )
    order = order_frames(motor_angle_rad, geometry, options)
    f_lo, f_hi, w_f, row_flag = bracket_rows(theta_rows, order, options)
    if on_facet is not None:
        off = np.isfinite(theta_rows) & ~np.asarray(on_facet, dtype=bool)
        row_flag[off] |= _k.FLAG_OFF_FACET
    k_lo, k_hi, w_k = cal.white_weights(theta_rows)
    dark = np.ascontiguousarray(cal.dark_dn[band_idx])
    gain = cal.gain_table(band_idx)
    rep = cal.replacement(band_idx)
    h, w = u.shape
    out = np.empty((h, w, band_idx.size), dtype=np.float32)
    flags = np.empty((h, w), dtype=np.uint8)
    _k.reconstruct_kernel(
        np.ascontiguousarray(frames),
        band_idx,
        dark,
        gain,
        cal.per_angle,
        f_lo,
        f_hi,
        w_f,
        k_lo,
        k_hi,
        w_k,
        row_flag,
        np.ascontiguousarray(u, dtype=np.float64),
        rep.lo_px,
        rep.hi_px,
        rep.w,
        rep.band_start,
        rep.cols,
        rep.column_state,
        int(cal.saturation_dn),
        numba.get_num_threads(),
        out,
        flags,
    )
    info = {
        "frames_used": int(order.index.size),
        "duplicates_dropped": order.n_duplicates,
        "gap_rows": int(((row_flag & _k.FLAG_GAP) != 0).sum()),
        "off_facet_rows": int(((row_flag & _k.FLAG_OFF_FACET) != 0).sum()),
        "replaced_elements": rep.n_replaced,
        "white": "sweep" if cal.per_angle else "static",
        "angle_step_rad": order.step_rad,
    }
    return out, flags, info


def _masks(flags: np.ndarray) -> dict[str, np.ndarray]:
    return {name: (flags & bit) != 0 for name, bit in _k.FLAG_NAMES.items()}


def _valid(flags: np.ndarray) -> np.ndarray:
    return (flags & _k.FLAG_INVALID) == 0


def reconstruct(
    scan: RawScan,
    model: ProjectionModel | None = None,
    grid: MetricGrid | None = None,
    bands: slice | None = None,
    options: ReconstructOptions | None = None,
    calibration: RadiometricCalibration | None = None,
) -> Cube:
    """Raw scan -> distortion-corrected reflectance cube on a metric grid (see module docstring).

    model: default ExactModel(scan.geometry); grid: default `default_grid(model)`;
    bands: sensor rows to keep (e.g. slice(49, 399), the release's 350 channels);
    calibration: radiometry, default the scan's own dark/white references.
    """
    options = options or ReconstructOptions()
    scan.validate("reconstruct")
    model = model if model is not None else ExactModel(scan.geometry)
    grid = grid if grid is not None else default_grid(model)
    cal = calibration if calibration is not None else calibration_from_scan(scan, options.radiometry)
    band_idx = _band_index(scan.n_bands, bands)
    theta = model.theta_for_y(grid.y_mm)
    # NaN rows give NaN columns; the kernel marks them outside via the row flag.
    u = model.u_for_x(grid.x_mm[None, :], theta[:, None])
    out, flags, info = _run(
        scan.frames,
        scan.motor_angle_rad,
        scan.geometry,
        cal,
        theta,
        u,
        band_idx,
        options,
        on_facet=model.on_facet(theta, options.facet_margin_mm),
    )
    attrs = {
        "projection_model": model.name,
        "geometry": model.geometry.to_dict(),
        "bands": [int(band_idx[0]), int(band_idx[-1]) + 1],
        **info,
    }
    return Cube(
        out,
        grid.x_mm.copy(),
        grid.y_mm.copy(),
        scan.wavelength_nm[band_idx].astype(np.float64),
        _valid(flags),
        masks=_masks(flags),
        attrs=attrs,
    )


def assemble_raw(
    scan: RawScan,
    bands: slice | None = None,
    options: ReconstructOptions | None = None,
    calibration: RadiometricCalibration | None = None,
) -> RawImage:
    """Raw scan -> reflectance on the motor-angle grid: rows = geometry.row_theta_rad(), columns =
    sensor pixels (the paper's reconstructed image, before distortion correction).

    Rows off the facet by the scan's geometry (ExactModel.on_facet) are flagged off_facet: none
    for a nominal geometry, whose rows span exactly one facet."""
    options = options or ReconstructOptions()
    scan.validate("assemble_raw")
    cal = calibration if calibration is not None else calibration_from_scan(scan, options.radiometry)
    band_idx = _band_index(scan.n_bands, bands)
    theta = scan.geometry.row_theta_rad()
    u_px = np.arange(scan.width, dtype=np.float64)
    u = np.broadcast_to(u_px, (theta.size, scan.width))
    out, flags, info = _run(
        scan.frames,
        scan.motor_angle_rad,
        scan.geometry,
        cal,
        theta,
        u,
        band_idx,
        options,
        on_facet=ExactModel(scan.geometry).on_facet(theta, options.facet_margin_mm),
    )
    return RawImage(
        out,
        theta,
        u_px,
        scan.wavelength_nm[band_idx].astype(np.float64),
        _valid(flags),
        masks=_masks(flags),
        attrs={"bands": [int(band_idx[0]), int(band_idx[-1]) + 1], **info},
    )


class StreamingReconstructor:
    """Collect frames during the sweep, reconstruct at the end; same cube as `reconstruct`.

    `push` only copies the frame into a preallocated buffer (O(1), no allocation), so it keeps up
    with the camera; all the work happens in `finalize`, in the same kernel as the batch path.
    """

    def __init__(
        self,
        geometry: PrismGeometry,
        wavelength_nm: np.ndarray,
        dark: np.ndarray,
        white: np.ndarray,
        saturation_dn: int = 4095,
        white_motor_angle_rad: np.ndarray | None = None,
        white_reflectance: np.ndarray | None = None,
        capacity: int | None = None,
        options: ReconstructOptions | None = None,
    ):
        self.geometry = geometry
        self.wavelength_nm = np.asarray(wavelength_nm, dtype=np.float64)
        self.options = options or ReconstructOptions()
        self.calibration = calibrate_radiometry(
            dark, white, saturation_dn, white_motor_angle_rad, white_reflectance, self.options.radiometry
        )
        bands, width = self.calibration.dark_dn.shape
        if self.wavelength_nm.shape != (bands,):
            raise StreamError(f"{self.wavelength_nm.size} wavelengths for {bands} spectral rows")
        # Default: room for a sweep with run-in and some jitter (2x the image rows).
        self.capacity = int(capacity) if capacity is not None else 2 * geometry.rows
        if self.capacity < 2:
            raise StreamError(f"capacity must be >= 2 frames, got {self.capacity}")
        self._frames = np.empty((self.capacity, bands, width), dtype=np.uint16)
        self._angle = np.empty(self.capacity, dtype=np.float64)
        self._time = np.empty(self.capacity, dtype=np.float64)
        self._dark, self._white = np.asarray(dark), np.asarray(white)
        self._white_angle, self._white_refl, self._sat = white_motor_angle_rad, white_reflectance, int(saturation_dn)
        self.n_frames = 0

    def push(self, frame_data: np.ndarray, motor_angle_rad: float, timestamp_s: float) -> None:
        """Store one frame (n_spectral_rows, width) uint16 with its encoder angle."""
        if self.n_frames >= self.capacity:
            raise StreamError(
                f"stream buffer full ({self.capacity} frames)",
            )
        if frame_data.shape != self._frames.shape[1:]:
            raise StreamError(f"frame shape {frame_data.shape}, expected {self._frames.shape[1:]}")
        if not math.isfinite(motor_angle_rad):
            raise StreamError(f"frame {self.n_frames}: motor angle is {motor_angle_rad}; re-read the encoder")
        self._frames[self.n_frames] = frame_data
        self._angle[self.n_frames] = motor_angle_rad
        self._time[self.n_frames] = timestamp_s
        self.n_frames += 1

    def reset(self) -> None:
        """Start a new sweep with the same references (the buffer is reused)."""
        self.n_frames = 0

    def to_scan(self) -> RawScan:
        """The frames so far as a RawScan (views into the buffer, not copies)."""
        n = self.n_frames
        return RawScan(
            self._frames[:n],
            self._angle[:n],
            self._time[:n],
            self.wavelength_nm,
            self._dark,
            self._white,
            geometry=self.geometry,
            saturation_dn=self._sat,
            white_motor_angle_rad=self._white_angle,
            white_reflectance=self._white_refl,
        )

    def finalize(
        self, model: ProjectionModel | None = None, grid: MetricGrid | None = None, bands: slice | None = None
    ) -> Cube:
        if self.n_frames < 2:
            raise StreamError(f"only {self.n_frames} frames pushed; a sweep needs at least 2")
        return reconstruct(
            self.to_scan(), model=model, grid=grid, bands=bands, options=self.options, calibration=self.calibration
        )
