"""Radiometric calibration: dark and white references -> reflectance, dead and saturated elements.

docs/reference-data.md ("Reference configuration", reflectance row): R = (raw - dark) / (white - dark), clipped
to [0, 2]. With a white panel of known reflectance rho(lambda) (`white_reflectance`, e.g. a
Spectralon grade, docs/reference-data.md "Illumination and references") the gain is
rho / (white - dark), so R is the scene's reflectance rather than its ratio to the panel.

The white reference is either *static* (frames of a panel at one motor angle, averaged) or a
*sweep* (the panel scanned like a scene, binned by angle: `white_motor_angle_rad`). A sweep
also captures how the lamps' light falls off over the table; the gain at an image row is then
interpolated linearly between the sweep's bins at that row's motor angle (see `gain_table`).

A sensor element (spectral row b, pixel u) is *dead* when its white - dark signal is too small
to divide by, or when its dark level is so high that it eats much of the dynamic range (a hot
pixel), or when the white reference itself saturated there. A raw value at or above
`saturation_dn` is *saturated*. A saturated value is lost (it depends on the scene): the
reconstruction marks the affected pixels invalid (NaN). A dead element is a fixed defect of the
sensor, so it is *replaced*, as push-broom cameras do (e.g. Specim's "bad pixel replacement"):
per frame, by linear interpolation between the nearest good elements of the same spectral row
(spatial neighbours u- and u+; the one that exists if only one does). `bad_pixel_replacement`
builds that table once per calibration; the reconstruction reads through it. A spectral row
with no good element at all cannot be replaced: its pixels stay invalid.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from spectralgrasp.cube.scanfile import RawScan
from spectralgrasp.errors import CalibrationError

REFLECTANCE_MIN = 0.0  # docs/reference-data.md: reflectance clipped to [0, 2]
REFLECTANCE_MAX = 2.0
# More unusable elements than this means the references themselves are wrong (lamps off, panel
# missing, white saturated), not a few bad pixels: refuse instead of writing an empty cube.
MAX_DEAD_FRACTION = 0.5


@dataclass(frozen=True)
class RadiometryOptions:
    """Thresholds for dead elements (all assumed: chosen to catch broken elements, not dim ones).

    - `dead_fraction`: an element whose white - dark is below this fraction of its spectral row's
      median over the pixels is dead. Lens vignetting dims the sensor's ends by well under 50 %,
      so 0.2 only catches elements that are broken, not dim.
    - `min_signal_dn`: and never divide by less than this many DN of white - dark (a 12-bit
      sensor's read noise is ~1-2 DN, docs/reference-data.md "Sensor noise model").
    - `hot_fraction`: a dark level above the row's median dark by more than this fraction of the
      remaining dynamic range (saturation - median dark) marks a hot element.
    """

    dead_fraction: float = 0.2
    min_signal_dn: float = 2.0
    hot_fraction: float = 0.25


@dataclass(frozen=True)
class RadiometricCalibration:
    """Dark and white references reduced to what the reconstruction needs (all bands).

    dark_dn            float32 (bands, width)            mean dark frame
    white_dn           float32 (n_white, bands, width)   mean white (n_white = 1) or the sweep's bins
    white_angle_rad    float64 (n_white,) increasing, or None for a static white
    white_reflectance  float32 (bands,)                  the panel's reflectance (default 1)
    dead               bool    (bands, width)            elements that cannot be calibrated
    saturation_dn      int
    """

    dark_dn: np.ndarray
    white_dn: np.ndarray
    white_angle_rad: np.ndarray | None
    white_reflectance: np.ndarray
    dead: np.ndarray
    saturation_dn: int

    @property
    def per_angle(self) -> bool:
        return self.white_angle_rad is not None and self.white_angle_rad.size > 1

    def gain_table(self, bands: np.ndarray | slice | None = None) -> np.ndarray:
        """rho / (white - dark) for each white bin, float32 (n_white, bands, width); 0 at dead
        elements (never inf). Between bins the reconstruction interpolates the gain linearly in
        angle, which equals interpolating the white to second order in the bin-to-bin change of
        the white (relative error <= delta^2 / 4: < 1e-3 for a 5 % change between bins)."""
        from spectralgrasp.cube.kernel import gain_table_kernel

        idx = np.arange(self.dark_dn.shape[0])[bands if bands is not None else slice(None)].astype(np.int64)
        key = idx.tobytes()
        cached = self._gain_cache.get(key)
        if cached is None:
            cached = np.empty((self.white_dn.shape[0], idx.size, self.dark_dn.shape[1]), dtype=np.float32)
            gain_table_kernel(self.white_dn, self.dark_dn, self.white_reflectance, self.dead, idx, cached)
            self._gain_cache.clear()  # keep one: a scan is reconstructed with one band set at a time
            self._gain_cache[key] = cached
        return cached

    @functools.cached_property
    def _gain_cache(self) -> dict:
        return {}

    def replacement(self, bands: np.ndarray | slice | None = None) -> "BadPixelReplacement":
        """The bad-pixel replacement table of the given spectral rows (cached, like gain_table)."""
        idx = np.arange(self.dark_dn.shape[0])[bands if bands is not None else slice(None)].astype(np.int64)
        key = idx.tobytes()
        cached = self._replacement_cache.get(key)
        if cached is None:
            cached = bad_pixel_replacement(self.dead[idx])
            self._replacement_cache.clear()
            self._replacement_cache[key] = cached
        return cached

    @functools.cached_property
    def _replacement_cache(self) -> dict:
        return {}

    def white_weights(self, theta_rad: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """For each angle: (k_lo, k_hi, w) with gain(theta) = (1 - w) gain[k_lo] + w gain[k_hi].

        Beyond the outermost bins (whose centres lie about half a bin inside the sweep) the
        first/last two bins are extrapolated linearly, by at most one bin spacing: the lamps'
        falloff is smooth, and holding the end bin would leave its slope in the edge rows.
        """
        theta = np.asarray(theta_rad, dtype=np.float64)
        if not self.per_angle:
            z = np.zeros(theta.shape, dtype=np.int64)
            return z, z.copy(), np.zeros(theta.shape, dtype=np.float32)
        a = self.white_angle_rad
        t = np.clip(np.nan_to_num(theta, nan=a[0]), a[0] - (a[1] - a[0]), a[-1] + (a[-1] - a[-2]))
        hi = np.clip(np.searchsorted(a, t, side="left"), 1, a.size - 1)
        lo = hi - 1
        w = (t - a[lo]) / (a[hi] - a[lo])  # < 0 or > 1 beyond the ends: linear extrapolation
        return lo.astype(np.int64), hi.astype(np.int64), w.astype(np.float32)

    def gain(self, theta_rad: float | None = None) -> np.ndarray:
        """The gain at one motor angle, float32 (bands, width), as the reconstruction uses it:
        interpolated between the white bins (static white: the one gain)."""
        table = self.gain_table(None)
        if not self.per_angle:
            return table[0]
        if theta_rad is None:
            raise CalibrationError("the white reference is a sweep: give the motor angle to calibrate at")
        lo, hi, w = self.white_weights(np.array([theta_rad]))
        return (1 - w[0]) * table[lo[0]] + w[0] * table[hi[0]]

    def reflectance(self, raw_dn: np.ndarray, theta_rad: float | None = None) -> np.ndarray:
        """Calibrate one frame or a stack (..., bands, width) at one motor angle: float32 reflectance,
        clipped to [0, 2], NaN at dead elements and saturated values (element by element: the
        bad-pixel replacement happens in the reconstruction)."""
        raw = np.asarray(raw_dn)
        r = (raw.astype(np.float32) - self.dark_dn) * self.gain(theta_rad)
        np.clip(r, REFLECTANCE_MIN, REFLECTANCE_MAX, out=r)
        r[np.broadcast_to(self.dead, r.shape) | saturated(raw, self.saturation_dn)] = np.nan
        return r


# Bits of `BadPixelReplacement.column_state` (0: every band of the column is a good element).
COLUMN_REPAIRED = 1  # some band's element is dead and replaced from its neighbours
COLUMN_DEAD = 2  # some band's element is dead and its whole spectral row has no good element


@dataclass(frozen=True)
class BadPixelReplacement:
    """Which elements replace each dead one, for a set of spectral rows (B of them).

    The value used at element (b, u) is (1 - w) value(b, lo) + w value(b, hi), per frame:

    lo_px, hi_px   int64   (B, width)  nearest good columns of the same row below / above u
                                       ((u, u) for a good element; (-1, -1): none in the row)
    w              float32 (B, width)  weight of hi_px, (u - lo) / (hi - lo); 0 with one neighbour
    band_start     int64   (B + 1,)    the dead elements of row b are cols[band_start[b]:band_start[b+1]]
    cols           int64   (K,)        (a sparse list, so the reconstruction touches only those)
    column_state   uint8   (width,)    COLUMN_REPAIRED | COLUMN_DEAD bits over the B rows
    """

    lo_px: np.ndarray
    hi_px: np.ndarray
    w: np.ndarray
    band_start: np.ndarray
    cols: np.ndarray
    column_state: np.ndarray

    @property
    def n_replaced(self) -> int:
        return int(self.cols.size)


def bad_pixel_replacement(dead: np.ndarray) -> BadPixelReplacement:
    """The replacement table for dead elements `dead` bool (B, width) (see BadPixelReplacement).

    Neighbours are searched along the spatial axis only: the spectral neighbours are other
    wavelengths, whose reflectance differs, while adjacent pixels of the same band see adjacent
    table points (the standard choice of push-broom cameras' bad-pixel replacement).
    """
    dead = np.asarray(dead, dtype=bool)
    if dead.ndim != 2:
        raise CalibrationError(f"dead elements must be (bands, width), got shape {dead.shape}")
    n_b, width = dead.shape
    col = np.broadcast_to(np.arange(width, dtype=np.int64), dead.shape)
    # Nearest good column at or below u (-1: none), at or above u (width: none).
    below = np.maximum.accumulate(np.where(dead, -1, col), axis=1)
    above = np.minimum.accumulate(np.where(dead, width, col)[:, ::-1], axis=1)[:, ::-1]
    has_lo, has_hi = below >= 0, above < width
    lo = np.where(has_lo, below, above)  # one side only: use it (w = 0)
    hi = np.where(has_hi, above, below)
    none = ~(has_lo | has_hi)  # the whole row is dead
    lo[none] = -1
    hi[none] = -1
    both = has_lo & has_hi & dead
    w = np.zeros(dead.shape, dtype=np.float64)
    w[both] = (col[both] - lo[both]) / (hi[both] - lo[both])
    bands, cols = np.nonzero(dead)  # row-major: sorted by band, then column
    band_start = np.searchsorted(bands, np.arange(n_b + 1)).astype(np.int64)
    state = (
        np.where((dead & ~none).any(axis=0), COLUMN_REPAIRED, 0) | np.where(none.any(axis=0), COLUMN_DEAD, 0)
    ).astype(np.uint8)
    return BadPixelReplacement(
        np.ascontiguousarray(lo, dtype=np.int64),
        np.ascontiguousarray(hi, dtype=np.int64),
        w.astype(np.float32),
        band_start,
        cols.astype(np.int64),
        state,
    )


def saturated(raw_dn: np.ndarray, saturation_dn: int) -> np.ndarray:
    """True where a raw value reached the sensor's ceiling (its true value is unknown)."""
    return np.asarray(raw_dn) >= saturation_dn


def dead_elements(
    dark_dn: np.ndarray, white_dn: np.ndarray, saturation_dn: int, options: RadiometryOptions = RadiometryOptions()
) -> np.ndarray:
    """bool (bands, width): elements that cannot be calibrated (see RadiometryOptions).

    `white_dn` is (n_white, bands, width); an element is dead if it fails in any white bin.
    """
    # One threshold per spectral row, from the row's median over the pixels of the mean white
    # (the lamps' falloff between bins is far smaller than the factor dead_fraction); an element
    # is weak if its dimmest bin is below it.
    row_median = np.median(white_dn.mean(axis=0) - dark_dn, axis=1)[:, None]
    threshold = np.maximum(options.min_signal_dn, options.dead_fraction * row_median)
    weak = white_dn.min(axis=0) - dark_dn < threshold
    white_sat = white_dn.max(axis=0) >= saturation_dn
    dark_median = np.median(dark_dn, axis=1, keepdims=True)
    hot = dark_dn - dark_median > options.hot_fraction * (saturation_dn - dark_median)
    return weak | white_sat | hot


def calibrate_radiometry(
    dark: np.ndarray,
    white: np.ndarray,
    saturation_dn: int,
    white_motor_angle_rad: np.ndarray | None = None,
    white_reflectance: np.ndarray | None = None,
    options: RadiometryOptions = RadiometryOptions(),
) -> RadiometricCalibration:
    """Reduce dark (n_refs, bands, width) and white (n_refs, bands, width) references.

    With `white_motor_angle_rad` (one angle per white frame) the white is kept per angle,
    sorted by angle, frames at the same angle averaged; otherwise the white frames are averaged.
    """
    dark = np.asarray(dark)
    white = np.asarray(white)
    if dark.ndim != 3 or white.ndim != 3 or dark.shape[1:] != white.shape[1:]:
        raise CalibrationError(f"dark {dark.shape} and white {white.shape} must both be (n_refs, bands, width)")
    if dark.shape[0] < 1 or white.shape[0] < 1:
        raise CalibrationError("dark and white need at least one reference frame each")
    bands = dark.shape[1]
    dark_dn = dark.mean(axis=0, dtype=np.float64).astype(np.float32)
    angle = None
    if white_motor_angle_rad is not None and white.shape[0] > 1:
        a = np.asarray(white_motor_angle_rad, dtype=np.float64)
        if a.shape != (white.shape[0],) or not np.all(np.isfinite(a)):
            raise CalibrationError(f"white_motor_angle_rad must be {white.shape[0]} finite angles, got shape {a.shape}")
        order = np.argsort(a, kind="stable")
        a = a[order]
        starts = np.flatnonzero(np.r_[True, np.diff(a) > 0])
        if starts.size == a.size:  # the usual case: one frame per angle bin
            white_dn = white[order].astype(np.float32)
        else:  # frames at the same angle are averaged
            sums = np.add.reduceat(white[order].astype(np.float64), starts, axis=0)
            white_dn = (sums / np.diff(np.r_[starts, a.size])[:, None, None]).astype(np.float32)
        if starts.size > 1:
            angle = a[starts]
        else:
            white_dn = white_dn[:1]
    else:
        white_dn = white.mean(axis=0, dtype=np.float64).astype(np.float32)[None]
    if white_reflectance is None:
        rho = np.ones(bands, dtype=np.float32)
    else:
        rho = np.asarray(white_reflectance, dtype=np.float32)
        if rho.shape != (bands,) or not np.all(np.isfinite(rho)) or np.any(rho <= 0):
            raise CalibrationError(f"white_reflectance must be {bands} positive finite values, got shape {rho.shape}")
    dead = dead_elements(dark_dn, white_dn, saturation_dn, options)
    if dead.mean() > MAX_DEAD_FRACTION:
        raise CalibrationError(
            f"fields 'white' and 'dark': {dead.mean() * 100:.0f} % of the sensor elements are unusable "
            "(white saturated, or white not brighter than dark); re-record the references with the panel "
            "in view, the lamps on and an exposure that keeps the white below saturation"
        )
    return RadiometricCalibration(dark_dn, white_dn, angle, rho, dead, int(saturation_dn))


def calibration_from_scan(scan: RawScan, options: RadiometryOptions = RadiometryOptions()) -> RadiometricCalibration:
    """The radiometric calibration carried by a raw scan's own references."""
    return calibrate_radiometry(
        scan.dark, scan.white, scan.saturation_dn, scan.white_motor_angle_rad, scan.white_reflectance, options
    )
