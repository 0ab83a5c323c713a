"""Dot-grid calibration targets: the target JSON, and finding the dots in an image.

Target JSON (docs/reference-data.md, "File formats"):
  {"kind": "dot_grid", "rows": R, "cols": C, "pitch_mm": P, "dot_diameter_mm": D, "center_mm": [x, y]}
dots bright on a dark ground, grid axes along the table's x and y; dot (r, c) is at
x = x0 + (c - (C - 1) / 2) P, y = y0 + (r - (R - 1) / 2) P.

Detection works on any 2-D image (the raw motor-angle image or a corrected cube, averaged over
bands): Otsu threshold, connected components, then an intensity-weighted centroid of each
component (background subtracted) over the component grown by a margin so the blurred edge
counts symmetrically. Components touching invalid (NaN) pixels or the image border, or of an
implausible size, are dropped: their centroids would be biased.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from spectralgrasp.errors import CalibrationError

_KEYS = ("kind", "rows", "cols", "pitch_mm", "dot_diameter_mm", "center_mm")


@dataclass(frozen=True)
class DotGridTarget:
    rows: int
    cols: int
    pitch_mm: float
    dot_diameter_mm: float
    center_mm: tuple[float, float]

    def positions_mm(self) -> np.ndarray:
        """(rows * cols, 2) dot centres (x, y) in mm, row-major (index = r * cols + c)."""
        c = (np.arange(self.cols) - (self.cols - 1) / 2) * self.pitch_mm + self.center_mm[0]
        r = (np.arange(self.rows) - (self.rows - 1) / 2) * self.pitch_mm + self.center_mm[1]
        xx, yy = np.meshgrid(c, r)
        return np.column_stack([xx.ravel(), yy.ravel()])

    def nearest_dot(self, x_mm: np.ndarray, y_mm: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Index of the nearest grid node (-1 if outside the grid) and the distance to it (mm)."""
        c = np.rint((np.asarray(x_mm) - self.center_mm[0]) / self.pitch_mm + (self.cols - 1) / 2).astype(np.int64)
        r = np.rint((np.asarray(y_mm) - self.center_mm[1]) / self.pitch_mm + (self.rows - 1) / 2).astype(np.int64)
        inside = (c >= 0) & (c < self.cols) & (r >= 0) & (r < self.rows)
        idx = np.where(inside, r * self.cols + c, -1)
        pos = self.positions_mm()
        safe = np.where(inside, idx, 0)
        dist = np.hypot(pos[safe, 0] - x_mm, pos[safe, 1] - y_mm)
        return idx, np.where(inside, dist, np.inf)

    def to_dict(self) -> dict:
        return {
            "kind": "dot_grid",
            "rows": self.rows,
            "cols": self.cols,
            "pitch_mm": self.pitch_mm,
            "dot_diameter_mm": self.dot_diameter_mm,
            "center_mm": [float(v) for v in self.center_mm],
        }


def parse_target(d: object, source: str = "target") -> DotGridTarget:
    """Validate a target JSON object; CalibrationError names the bad key and the fix."""
    if not isinstance(d, dict):
        raise CalibrationError(
            f'{source}: expected a JSON object like {{"kind": "dot_grid", "rows": 7, ...}}, got ' + type(d).__name__
        )
    if "kind" in d and d["kind"] != "dot_grid":
        raise CalibrationError(f"{source}: key 'kind' is {d['kind']!r}; only 'dot_grid' targets are supported")
    missing = [k for k in _KEYS if k not in d]
    if missing:
        raise CalibrationError(
            f"{source}: key '{missing[0]}' missing (a dot-grid target needs keys {', '.join(_KEYS)})"
        )
    unknown = sorted(set(d) - set(_KEYS))
    if unknown:
        raise CalibrationError(f"{source}: unknown key(s) {unknown}; a dot-grid target has keys {', '.join(_KEYS)}")
    out = {}
    for k in ("rows", "cols"):
        v = d[k]
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v != int(v) or v < 1:
            raise CalibrationError(f"{source}: key '{k}' must be a positive integer, got {v!r}")
        out[k] = int(v)
    for k in ("pitch_mm", "dot_diameter_mm"):
        v = d[k]
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not (math.isfinite(v) and v > 0):
            raise CalibrationError(f"{source}: key '{k}' must be a positive number (mm), got {v!r}")
        out[k] = float(v)
    if out["dot_diameter_mm"] >= out["pitch_mm"]:
        raise CalibrationError(
            f"{source}: key 'dot_diameter_mm' ({out['dot_diameter_mm']}) must be smaller "
            f"than 'pitch_mm' ({out['pitch_mm']}): the dots would touch"
        )
    c = d["center_mm"]
    if (
        not isinstance(c, (list, tuple))
        or len(c) != 2
        or not all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in c)
    ):
        raise CalibrationError(f"{source}: key 'center_mm' must be [x, y] in mm, got {c!r}")
    return DotGridTarget(out["rows"], out["cols"], out["pitch_mm"], out["dot_diameter_mm"], (float(c[0]), float(c[1])))


@dataclass(frozen=True)
class Dots:
    """Detected dots: sub-pixel centroids (row, col) in image pixels, and their areas."""

    row: np.ndarray
    col: np.ndarray
    area_px: np.ndarray
    n_components: int  # components found before the size / border filters
    threshold: float

    def __len__(self) -> int:
        return int(self.row.size)


def band_mean(reflectance: np.ndarray) -> np.ndarray:
    """(H, W, bands) -> (H, W) mean over bands; NaN where any band is NaN (invalid pixel)."""
    return reflectance.mean(axis=2, dtype=np.float64)


def detect_dots(
    image: np.ndarray, min_area_px: float = 4.0, max_area_px: float | None = None, margin_px: int = 2
) -> Dots:
    """Bright dots on a dark ground in a 2-D image (NaN = invalid); see the module docstring."""
    from scipy import ndimage
    from skimage.filters import threshold_otsu

    img = np.asarray(image, dtype=np.float64)
    if img.ndim != 2:
        raise CalibrationError(f"dot detection needs a 2-D image, got shape {img.shape}")
    finite = np.isfinite(img)
    if finite.sum() < 16:
        raise CalibrationError(f"only {int(finite.sum())} valid pixels in the image: nothing to detect dots in")
    vals = img[finite]
    if np.ptp(vals) <= 0:
        return Dots(np.empty(0), np.empty(0), np.empty(0), 0, float(vals[0]))
    thr = float(threshold_otsu(vals))
    background = float(np.median(vals[vals < thr])) if np.any(vals < thr) else float(vals.min())
    fg = finite & (img > thr)
    labels, n = ndimage.label(fg, structure=np.ones((3, 3), dtype=bool))
    if n == 0:
        return Dots(np.empty(0), np.empty(0), np.empty(0), 0, thr)
    # Grow each component by the margin without merging neighbours: each pixel of the margin
    # belongs to the nearest component (a Voronoi split by the distance transform).
    dist, (ir, ic) = ndimage.distance_transform_edt(labels == 0, return_indices=True)
    grown = np.where(dist <= margin_px, labels[ir, ic], 0)
    weights = np.where(finite, np.clip(img - background, 0.0, None), 0.0)
    index = np.arange(1, n + 1)
    area = ndimage.sum_labels(fg, labels, index)
    wsum = ndimage.sum_labels(weights, grown, index)
    rr, cc = np.indices(img.shape)
    r_c = ndimage.sum_labels(weights * rr, grown, index) / np.where(wsum > 0, wsum, 1.0)
    c_c = ndimage.sum_labels(weights * cc, grown, index) / np.where(wsum > 0, wsum, 1.0)
    # Reject: touching invalid pixels or the border (a cut dot's centroid is biased), bad size.
    bad_px = ~finite
    bad_px[0, :] = bad_px[-1, :] = bad_px[:, 0] = bad_px[:, -1] = True
    touches = ndimage.maximum(bad_px, grown, index).astype(bool)
    ok = ~touches & (area >= min_area_px) & (wsum > 0)
    if max_area_px is not None:
        ok &= area <= max_area_px
    return Dots(r_c[ok], c_c[ok], area[ok].astype(np.float64), int(n), thr)
