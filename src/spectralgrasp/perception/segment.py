"""Segmentation: corrected cube -> instance label image (one id per piece of cloth on the table).

One small interface (`Segmenter.segment(cube) -> Segmentation`) with two backends:

* `SpectralSegmenter` (default, no weights). The table is one material, so it is modelled as one
  spectrum with a per-band noise scale: from a scan of the empty table (`TableModel.from_cube`), or
  estimated robustly from the scene itself (median / MAD over all valid pixels, re-estimated on the
  pixels that look like table; pieces cover well under half of the table in either layout). A pixel
  is foreground when its RMS robust z-distance from the table spectrum is large. Touching and
  overlapping pieces are then split where the *spectrum* changes: a watershed (scikit-image) on the
  gradient of brightness-normalised spectra, seeded by the flat interiors, followed by merging of
  adjacent regions whose mean spectra agree (a region adjacency graph) -- so a folded flap, which
  shows the back of the same cloth (same spectral shape, a little lighter), stays with its piece
  while a different cloth lying on it is cut off.
  Only `n_bands` bands (spread over the valid range) are read: segmentation is the cheap stage
  that decides which pixels the expensive classifier sees.
* `SamSegmenter`: Segment Anything (Kirillov et al. 2023, the paper's choice) on the pseudo-RGB, with
  a user-supplied checkpoint (no weights are shipped or downloaded), restricted to the foreground
  of the table model so that the table itself is never an object.

Labels: int32 (H, W), 0 = table / invalid, 1..n = segments. Masks in pixel [row, col] of the cube's grid.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any, Protocol

import numpy as np

from spectralgrasp.errors import FieldError

_EPS = 1e-6


@dataclass(frozen=True)
class Segmentation:
    """Instance label image of one cube."""

    labels: np.ndarray  # int32 (H, W): 0 background, 1..n segments
    foreground: np.ndarray  # bool (H, W): not table
    info: dict[str, Any] = field(default_factory=dict)  # backend diagnostics (thresholds, counts)

    @property
    def ids(self) -> np.ndarray:
        u = np.unique(self.labels)
        return u[u > 0]

    def masks(self) -> dict[int, np.ndarray]:
        return {int(i): self.labels == i for i in self.ids}


class Segmenter(Protocol):
    """Anything that turns a corrected cube into instance labels."""

    def segment(self, cube: Any) -> Segmentation: ...


# --- features ------------------------------------------------------------------------------------


def feature_bands(wavelength_nm: np.ndarray, n_bands: int, lo_nm: float = 420.0, hi_nm: float = 980.0) -> np.ndarray:
    """Indices of `n_bands` bands spread evenly over [lo, hi] nm (the noisy ends of a VNIR sensor
    left out); all bands when the cube has no more than that (e.g. an RGB image as a 3-band cube)."""
    wl = np.asarray(wavelength_nm, dtype=np.float64)
    if wl.size <= n_bands:
        return np.arange(wl.size)
    lo, hi = max(lo_nm, wl[0]), min(hi_nm, wl[-1])
    if hi <= lo:
        lo, hi = wl[0], wl[-1]
    idx = np.unique(np.searchsorted(wl, np.linspace(lo, hi, n_bands)).clip(0, wl.size - 1))
    return idx


def band_features(cube: Any, n_bands: int, smooth_px: float) -> tuple[np.ndarray, np.ndarray]:
    """(features float32 (H, W, K), valid bool (H, W)): a few bands, NaN-free, lightly smoothed
    (the weave texture and sensor noise are finer than any piece edge)."""
    idx = feature_bands(cube.wavelength_nm, n_bands)
    r = cube.reflectance
    if isinstance(r, np.ndarray) and r.dtype == np.float32 and r.flags.c_contiguous:
        from spectralgrasp.perception._segment_kernels import gather_bands

        h, w, b = r.shape
        f = np.empty((h, w, idx.size), np.float32)
        finite = np.empty((h, w), bool)
        gather_bands(r.reshape(h * w, b), idx.astype(np.int64), f.reshape(h * w, -1), finite.reshape(-1))
    else:
        f = np.asarray(np.take(r, idx, axis=2), np.float32)  # take copies: f is ours to fill
        finite = np.isfinite(f).all(axis=2)
    valid = cube.valid & finite
    if not valid.any():
        raise FieldError("segment", "valid", "the cube has no valid pixel", "check the scan and its reconstruction")
    at = np.flatnonzero(valid)
    fill = np.median(f.reshape(-1, f.shape[-1])[at[:: max(1, at.size // 20_000)]], axis=0)  # a subsample's median
    f[~valid] = fill
    if smooth_px > 0:
        f = gaussian_blur(f, smooth_px)
    return f, valid


BLUR_TRUNCATE = 2.5  # the kernel reaches 2.5 sigma (7 taps at sigma 1 px)


def gaussian_kernel(sigma_px: float, truncate: float = BLUR_TRUNCATE) -> np.ndarray:
    """The normalised 1-D Gaussian scipy.ndimage.gaussian_filter uses (radius int(truncate sigma + 0.5))."""
    r = int(truncate * sigma_px + 0.5)
    x = np.arange(-r, r + 1, dtype=np.float64)
    k = np.exp(-0.5 * (x / sigma_px) ** 2)
    return (k / k.sum()).astype(np.float32)


def gaussian_blur(f: np.ndarray, sigma_px: float) -> np.ndarray:
    """Blur every channel of (H, W, K) float32 over the image axes, edges replicated: the same
    filter as scipy.ndimage.gaussian_filter(sigma=(s, s, 0), mode="nearest", truncate=2.5), through
    OpenCV's separable filter, which takes the channels interleaved and is ~15x faster here
    (0.006 s vs 0.089 s for 871 x 512 x 12; equal to 3e-7)."""
    import cv2

    k = gaussian_kernel(sigma_px)
    if f.shape[-1] > 512:  # OpenCV's channel limit (CV_CN_MAX)
        return np.concatenate([gaussian_blur(f[..., i : i + 512], sigma_px) for i in range(0, f.shape[-1], 512)], -1)
    out = cv2.sepFilter2D(np.ascontiguousarray(f, np.float32), -1, k, k, borderType=cv2.BORDER_REPLICATE)
    return out.reshape(f.shape)  # OpenCV drops a single channel's axis


# --- the table model -----------------------------------------------------------------------------


@dataclass(frozen=True)
class TableModel:
    """The empty table as one spectrum (at the feature bands) with a robust per-band noise scale."""

    wavelength_nm: np.ndarray  # (K,) the feature bands
    mean: np.ndarray  # (K,)
    scale: np.ndarray  # (K,) robust standard deviation (1.4826 MAD), floored
    source: str = "scene"  # "scene" (estimated from the scan itself) or "empty_scan"

    def distance(self, features: np.ndarray) -> np.ndarray:
        """RMS robust z-distance of every pixel from the table spectrum, (H, W)."""
        z = (features - self.mean) / self.scale
        return np.sqrt(np.mean(z * z, axis=-1))

    @staticmethod
    def _robust(f: np.ndarray, floor: float) -> tuple[np.ndarray, np.ndarray]:
        med = np.median(f, axis=0)
        mad = 1.4826 * np.median(np.abs(f - med), axis=0)
        return med, np.maximum(mad, floor)

    @classmethod
    def estimate(
        cls,
        features: np.ndarray,
        valid: np.ndarray,
        wavelength_nm: np.ndarray,
        scale_floor: float = 0.003,
        iterations: int = 2,
        inlier_z: float = 3.0,
        max_pixels: int = 20_000,
        source: str = "scene",
    ) -> "TableModel":
        """Median / MAD over the valid pixels, then re-estimated on the pixels within `inlier_z`
        of that (so pieces, a minority, do not bias the table). Subsampled for speed."""
        at = np.flatnonzero(valid)
        if at.size > max_pixels:  # subsample before gathering (a copy of every pixel costs 20x more)
            at = at[np.linspace(0, at.size - 1, max_pixels).astype(np.int64)]
        f = features.reshape(-1, features.shape[-1])[at]
        med, scale = cls._robust(f, scale_floor)
        for _ in range(iterations):
            z = np.sqrt(np.mean(((f - med) / scale) ** 2, axis=-1))
            inl = f[z < inlier_z * max(float(np.median(z)), 1.0)]
            if inl.shape[0] < 100:
                break
            med, scale = cls._robust(inl, scale_floor)
        return cls(np.asarray(wavelength_nm, np.float64), med.astype(np.float32), scale.astype(np.float32), source)

    @classmethod
    def from_cube(cls, empty_table_cube: Any, n_bands: int = 12, smooth_px: float = 1.0) -> "TableModel":
        """The table model from a scan of the empty table (every valid pixel is table)."""
        f, valid = band_features(empty_table_cube, n_bands, smooth_px)
        idx = feature_bands(empty_table_cube.wavelength_nm, n_bands)
        return cls.estimate(
            f, valid, np.asarray(empty_table_cube.wavelength_nm)[idx], iterations=0, source="empty_scan"
        )


# --- the default segmenter ------------------------------------------------------------------------


@dataclass(frozen=True)
class SpectralSegmenterConfig:
    """Parameters of the default segmenter. Chosen on training-seed scenes, not on a test split."""

    n_bands: int = 12  # bands read from the cube
    smooth_px: float = 1.0  # Gaussian sigma before everything (weave and noise are finer)
    foreground_z: float = 8.0  # RMS robust z-distance from the table above which a pixel is cloth
    min_segment_mm2: float = 60.0  # smaller foreground blobs are lint, not pieces (a 5 cm piece is ~2500 mm^2)
    fill_holes_mm2: float = 20.0  # holes smaller than this inside a piece are noise, filled
    # Splitting: gradient of the brightness-normalised spectrum (shape) and of log brightness.
    brightness_weight: float = 0.25  # log-brightness step counts this much against a shape step
    marker_gradient: float = 2.5  # interior (seed) pixels: gradient below this x the foreground median
    marker_erosion_px: int = 2  # seeds keep off the boundary
    min_marker_mm2: float = 25.0  # smaller seeds are texture, not a piece
    # Merging adjacent regions whose mean spectra agree: spectral angle (deg) and brightness ratio.
    merge_angle_deg: float = 2.0
    merge_log_brightness: float = 0.35  # |log(b1 / b2)|: a flap's back face is ~15 % lighter
    # Two touching pieces of the same cloth have no spectral edge: a segment larger than one piece
    # can be is cut by shape (watershed on its distance transform). docs/reference-data.md: ~50 x 50 mm pieces; the
    # scene generator jitters sizes by 8 %, so one piece stays under ~3000 mm^2. None: never.
    max_piece_mm2: float | None = 3600.0
    shape_split_min_radius_mm: float = 12.0  # a part must hold a disk this large to be a piece
    # Segment k x k block means, then refine the rim on the cube's pixels (SpectralSegmenter.segment);
    # 1: every step on the cube's own pixels.
    downsample: int = 1

    def __post_init__(self) -> None:
        if self.downsample not in (1, 2, 3, 4):
            raise FieldError("SpectralSegmenterConfig", "downsample", f"must be 1 to 4, got {self.downsample}")
        for name in ("n_bands", "foreground_z", "min_segment_mm2", "marker_gradient", "merge_angle_deg"):
            if not getattr(self, name) > 0:
                raise FieldError("SpectralSegmenterConfig", name, f"must be > 0, got {getattr(self, name)}")


def _pixel_area_mm2(cube: Any) -> float:
    dy, dx = cube.pixel_mm
    return abs(dy * dx)


def _shape_features(f: np.ndarray, brightness_weight: float) -> tuple[np.ndarray, np.ndarray]:
    """(unit-norm spectra (H, W, K), log brightness (H, W))."""
    norm = np.linalg.norm(f, axis=-1)
    shape = f / np.maximum(norm, _EPS)[..., None]
    return shape, np.log(np.maximum(norm, _EPS)).astype(np.float32)


def _distance_and_shape(f: np.ndarray, table: TableModel) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(table.distance(f), *_shape_features(f)) in one compiled pass over the pixels (the numpy
    forms above are the reference; they agree to float32 rounding)."""
    from spectralgrasp.perception._segment_kernels import table_distance_and_shape

    h, w, k = f.shape
    f2 = np.ascontiguousarray(f, np.float32).reshape(h * w, k)
    dist, logb = np.empty((h, w), np.float32), np.empty((h, w), np.float32)
    shape = np.empty((h, w, k), np.float32)
    table_distance_and_shape(
        f2,
        np.ascontiguousarray(table.mean, np.float32),
        np.ascontiguousarray(table.scale, np.float32),
        _EPS,
        dist.reshape(-1),
        shape.reshape(h * w, k),
        logb.reshape(-1),
    )
    return dist, shape, logb


def _gradient(shape: np.ndarray, logb: np.ndarray, brightness_weight: float) -> np.ndarray:
    """Central differences (the features are already smoothed) of all channels at once: the
    shape channels are unit vectors, so their step is ~ the spectral angle in radians per pixel."""
    x = np.concatenate([shape, brightness_weight * logb[..., None]], axis=-1)
    g = np.zeros(logb.shape, np.float32)
    d = x[:, 2:] - x[:, :-2]
    g[:, 1:-1] += np.einsum("ijk,ijk->ij", d, d)
    d = x[2:] - x[:-2]
    g[1:-1] += np.einsum("ijk,ijk->ij", d, d)
    return 0.5 * np.sqrt(g)


def _region_means(labels: np.ndarray, shape: np.ndarray, logb: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(unit mean spectral shape (n + 1, K), mean log brightness (n + 1,)) per label; row 0 unused."""
    m = labels > 0
    lab = labels[m]
    n = int(labels.max()) + 1
    cnt = np.maximum(np.bincount(lab, minlength=n), 1).astype(np.float64)
    sh = shape[m]
    means = np.stack([np.bincount(lab, weights=sh[:, c], minlength=n) for c in range(sh.shape[1])], -1) / cnt[:, None]
    means /= np.maximum(np.linalg.norm(means, axis=-1, keepdims=True), _EPS)
    return means, np.bincount(lab, weights=logb[m], minlength=n) / cnt


def _adjacent_pairs(labels: np.ndarray) -> np.ndarray:
    """(P, 2) label pairs (a < b) that touch horizontally or vertically."""
    pairs = []
    for a, b in ((labels[:, :-1], labels[:, 1:]), (labels[:-1, :], labels[1:, :])):
        m = (a != b) & (a > 0) & (b > 0)
        pairs.append(np.stack([np.minimum(a[m], b[m]), np.maximum(a[m], b[m])], 1))
    p = np.concatenate(pairs)
    return np.unique(p, axis=0) if p.size else np.zeros((0, 2), np.int64)


def _merge_similar(labels: np.ndarray, shape: np.ndarray, logb: np.ndarray, cfg: SpectralSegmenterConfig) -> np.ndarray:
    """Merge adjacent regions whose mean spectral shape and brightness agree (union-find over
    the region adjacency graph; means recomputed after every merge round)."""
    ang_thr = np.deg2rad(cfg.merge_angle_deg)
    for _ in range(8):
        n = int(labels.max())
        if n < 2:
            return labels
        means, mb = _region_means(labels, shape, logb)
        pairs = _adjacent_pairs(labels)
        if pairs.size == 0:
            return labels
        i, j = pairs[:, 0], pairs[:, 1]
        ang = np.arccos(np.clip((means[i] * means[j]).sum(-1), -1.0, 1.0))
        ok = (ang < ang_thr) & (np.abs(mb[i] - mb[j]) < cfg.merge_log_brightness)
        if not ok.any():
            return labels
        parent = np.arange(n + 1)

        def find(x: int) -> int:
            while parent[x] != x:
                parent[x] = parent[parent[x]]
                x = parent[x]
            return x

        for a, b in pairs[ok]:
            ra, rb = find(int(a)), find(int(b))
            if ra != rb:
                parent[max(ra, rb)] = min(ra, rb)
        root = np.array([find(k) for k in range(n + 1)])
        _, dense = np.unique(root, return_inverse=True)
        labels = dense[labels].astype(np.int32)  # 0 stays 0 (root of 0 is 0, the smallest)
    return labels


def _refine_boundary(labels: np.ndarray, features: np.ndarray, table_mean: np.ndarray) -> np.ndarray:
    """Drop rim pixels that are less than half cloth: unmix each pixel next to the table as
    t + alpha (m - t) between the table spectrum t and its segment's mean m (the threshold on the
    distance from the table finds pixels that are only a little cloth; blur makes the rim wide)."""
    from scipy.ndimage import binary_dilation

    rim = (labels > 0) & binary_dilation(labels == 0, iterations=2)
    if not rim.any():
        return labels
    n = int(labels.max()) + 1
    lab = labels[rim]
    inner = (labels > 0) & ~rim
    cnt = np.maximum(np.bincount(labels[inner], minlength=n), 1)
    fi = features[inner]
    means = (
        np.stack([np.bincount(labels[inner], weights=fi[:, c], minlength=n) for c in range(fi.shape[1])], -1)
        / cnt[:, None]
    )
    d = means[lab] - table_mean
    alpha = ((features[rim] - table_mean) * d).sum(-1) / np.maximum((d * d).sum(-1), 1e-12)
    out = labels.copy()
    rr, cc = np.nonzero(rim)
    drop = alpha < 0.5
    out[rr[drop], cc[drop]] = 0
    return out


def _split_by_shape(labels: np.ndarray, pixel_mm: tuple[float, float], cfg: SpectralSegmenterConfig) -> np.ndarray:
    """Cut segments larger than one piece at the necks of their distance transform."""
    from scipy.ndimage import distance_transform_edt, find_objects
    from skimage.feature import peak_local_max
    from skimage.segmentation import watershed

    if cfg.max_piece_mm2 is None:
        return labels
    dy, dx = (abs(v) for v in pixel_mm)
    px_mm2 = dy * dx
    out = labels.copy()
    nxt = int(labels.max()) + 1
    for k, sl in enumerate(find_objects(labels)):
        if sl is None:
            continue
        m = labels[sl] == k + 1
        if m.sum() * px_mm2 <= cfg.max_piece_mm2:
            continue
        edt = distance_transform_edt(np.pad(m, 1), sampling=(dy, dx))[1:-1, 1:-1]
        sep = max(int(round(2 * cfg.shape_split_min_radius_mm / max(dy, dx))), 1)
        peaks = peak_local_max(
            edt,
            min_distance=sep,
            threshold_abs=cfg.shape_split_min_radius_mm,
            labels=m.astype(np.int32),
            exclude_border=False,
        )
        if len(peaks) < 2:
            continue
        markers = np.zeros(m.shape, np.int32)
        markers[tuple(peaks.T)] = np.arange(1, len(peaks) + 1)
        parts = watershed(-edt, markers, mask=m)
        win = out[sl]
        for q in range(2, len(peaks) + 1):
            win[parts == q] = nxt
            nxt += 1
    return out


def _relabel_sequential(labels: np.ndarray, min_px: int) -> np.ndarray:
    from skimage.segmentation import relabel_sequential

    ids, counts = np.unique(labels[labels > 0], return_counts=True)
    small = ids[counts < min_px]
    if small.size:
        labels = np.where(np.isin(labels, small), 0, labels)
    return relabel_sequential(labels)[0].astype(np.int32)


def foreground_mask(
    features: np.ndarray,
    valid: np.ndarray,
    table: TableModel,
    z_thr: float,
    min_px: int,
    hole_px: int,
    dist: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """(foreground bool (H, W), distance (H, W)): far from the table, cleaned of specks and pinholes.
    `dist`: `table.distance(features)` when the caller has it already."""
    from skimage.morphology import remove_small_holes, remove_small_objects

    if dist is None:
        dist = table.distance(features)
    fg = (dist > z_thr) & valid
    fg = remove_small_objects(fg, max_size=max(min_px - 1, 0))
    fg = remove_small_holes(fg, max_size=max(hole_px, 1)) & valid
    return fg, dist


@dataclass(frozen=True)
class SpectralSegmenter:
    """The default, weight-free segmenter (module docstring)."""

    config: SpectralSegmenterConfig = SpectralSegmenterConfig()
    table: TableModel | None = None  # from an empty-table scan; None: estimated from each scene

    def segment(self, cube: Any) -> Segmentation:
        cfg = self.config
        dy, dx = (abs(v) for v in cube.pixel_mm)
        idx = feature_bands(cube.wavelength_nm, cfg.n_bands)
        wl = np.asarray(cube.wavelength_nm)[idx]
        k = cfg.downsample
        if k == 1:
            f, valid = band_features(cube, cfg.n_bands, cfg.smooth_px)
            return _segment_features(f, valid, wl, (dy, dx), cfg, self.table)[0]
        # Coarse to fine: segment k x k block means (what a pixel k times larger would see, with
        # 1/k the noise), then bring the labels back to the cube's pixels and re-decide the rim
        # pixels there. The blur is scaled with the pixel.
        f_full, valid_full = band_features(cube, cfg.n_bands, 0.0)
        f, valid = block_mean(f_full, valid_full, k)
        if cfg.smooth_px / k > 0:
            f = gaussian_blur(f, cfg.smooth_px / k)
        table = self.table
        if table is not None:  # an empty-table scan's noise scale is per pixel: a block mean has 1/k of it
            table = TableModel(table.wavelength_nm, table.mean, (table.scale / k).astype(np.float32), table.source)
        coarse_cfg = replace(cfg, marker_erosion_px=max(int(round(cfg.marker_erosion_px / k)), 1), downsample=1)
        seg, table = _segment_features(f, valid, wl, (dy * k, dx * k), coarse_cfg, table)
        h, w = valid_full.shape
        labels = np.repeat(np.repeat(seg.labels, k, axis=0), k, axis=1)[:h, :w]
        labels = np.where(valid_full, labels, 0).astype(np.int32)
        if cfg.smooth_px > 0:
            f_full = gaussian_blur(f_full, cfg.smooth_px)
        labels = _refine_boundary(labels, f_full, table.mean)
        labels = _relabel_sequential(labels, max(int(round(cfg.min_segment_mm2 / (dy * dx))), 1))
        info = dict(seg.info, segments=int(labels.max()), downsample=k)
        return Segmentation(labels, labels > 0, info)


def block_mean(f: np.ndarray, valid: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    """(k x k block means (ceil(H/k), ceil(W/k), K), valid where every pixel of the block is valid);
    the last row / column of blocks repeats the edge pixels."""
    h, w, c = f.shape
    ph, pw = -h % k, -w % k
    if ph or pw:
        f = np.pad(f, ((0, ph), (0, pw), (0, 0)), mode="edge")
        valid = np.pad(valid, ((0, ph), (0, pw)), mode="edge")
    hb, wb = f.shape[0] // k, f.shape[1] // k
    out = np.zeros((hb, wb, c), np.float32)
    for i in range(k):  # k^2 strided adds: several times faster than a mean over the reshaped block axes
        for j in range(k):
            out += f[i::k, j::k]
    out *= np.float32(1.0 / (k * k))
    ok = valid.reshape(hb, k, wb, k).all(axis=(1, 3))
    return out, ok


def _segment_features(
    f: np.ndarray,
    valid: np.ndarray,
    wavelength_nm: np.ndarray,
    pixel_mm: tuple[float, float],
    cfg: SpectralSegmenterConfig,
    table: TableModel | None,
) -> tuple[Segmentation, TableModel]:
    """(segmentation, the table model used): the default segmenter on band features (H, W, K)
    whose pixels are `pixel_mm` (dy, dx)."""
    from scipy.ndimage import binary_erosion
    from skimage.measure import label as cc_label
    from skimage.segmentation import watershed

    px_mm2 = pixel_mm[0] * pixel_mm[1]
    if table is not None and table.mean.shape[0] != f.shape[-1]:
        raise FieldError(
            "SpectralSegmenter",
            "table",
            f"table model has {table.mean.shape[0]} bands, the cube gives {f.shape[-1]}",
            "build the table model from a scan with the same camera and bands",
        )
    if table is None:
        table = TableModel.estimate(f, valid, wavelength_nm)
    min_px = max(int(round(cfg.min_segment_mm2 / px_mm2)), 1)
    dist, shape, logb = _distance_and_shape(f, table)
    fg, _ = foreground_mask(f, valid, table, cfg.foreground_z, min_px, int(round(cfg.fill_holes_mm2 / px_mm2)), dist)
    if not fg.any():
        return Segmentation(np.zeros(fg.shape, np.int32), fg, {"table": table.source, "segments": 0}), table
    grad = _gradient(shape, logb, cfg.brightness_weight)
    g_ref = float(np.median(grad[fg]))
    seeds = fg & (grad < cfg.marker_gradient * g_ref)
    if cfg.marker_erosion_px > 0:
        seeds &= binary_erosion(fg, iterations=cfg.marker_erosion_px)
    markers = cc_label(seeds, connectivity=1)
    markers = _relabel_sequential(markers, max(int(round(cfg.min_marker_mm2 / px_mm2)), 1))
    labels = watershed(grad, markers, mask=fg).astype(np.int32)
    # foreground blobs that got no seed (small or all edge) are pieces of their own
    orphans = cc_label(fg & (labels == 0), connectivity=1)
    if orphans.max() > 0:
        labels = np.where(orphans > 0, orphans + labels.max(), labels).astype(np.int32)
    labels = _merge_similar(labels, shape, logb, cfg)  # merges only adjacent regions: still connected
    labels = _refine_boundary(labels, f, table.mean)
    labels = _split_by_shape(labels, pixel_mm, cfg)
    labels = _relabel_sequential(labels, min_px)
    info = {
        "table": table.source,
        "segments": int(labels.max()),
        "gradient_median": g_ref,
        "foreground_fraction": float(fg.mean()),
    }
    return Segmentation(labels, labels > 0, info), table


# --- Segment Anything -----------------------------------------------------------------------------


@dataclass(frozen=True)
class SamSegmenter:
    """Segment Anything's automatic mask generator on the cube's pseudo-RGB (the paper's choice).

    `model` is a `segment_anything.Sam` built by the caller (the CLI loads a checkpoint the user
    gives: `sam_model_registry["vit_b"](checkpoint=path)`; nothing is downloaded). SAM knows nothing
    of the table, so its masks are cut to the table model's foreground and masks that are mostly
    table are dropped; smaller masks are painted over larger ones (SAM proposes both a heap and
    its pieces; the pieces are what is picked). Foreground left without a mask becomes segments
    by connectivity, so no cloth is lost because SAM missed it.
    """

    model: Any
    points_per_side: int = 16
    pred_iou_thresh: float = 0.80
    stability_score_thresh: float = 0.90
    min_foreground_fraction: float = 0.5  # a mask less than this much cloth is table or shadow
    spectral: SpectralSegmenterConfig = SpectralSegmenterConfig()  # its table model and size limits
    table: TableModel | None = None

    def segment(self, cube: Any) -> Segmentation:
        from segment_anything import SamAutomaticMaskGenerator
        from skimage.measure import label as cc_label

        from spectralgrasp.cube.cubefile import pseudo_rgb

        cfg = self.spectral
        px_mm2 = _pixel_area_mm2(cube)
        f, valid = band_features(cube, cfg.n_bands, cfg.smooth_px)
        idx = feature_bands(cube.wavelength_nm, cfg.n_bands)
        table = self.table or TableModel.estimate(f, valid, np.asarray(cube.wavelength_nm)[idx])
        min_px = max(int(round(cfg.min_segment_mm2 / px_mm2)), 1)
        fg, _ = foreground_mask(f, valid, table, cfg.foreground_z, min_px, int(round(cfg.fill_holes_mm2 / px_mm2)))
        gen = SamAutomaticMaskGenerator(
            self.model,
            points_per_side=self.points_per_side,
            pred_iou_thresh=self.pred_iou_thresh,
            stability_score_thresh=self.stability_score_thresh,
        )
        proposals = gen.generate(pseudo_rgb(cube))
        labels = np.zeros(fg.shape, np.int32)
        kept = 0
        for prop in sorted(proposals, key=lambda d: -int(d["area"])):
            m = np.asarray(prop["segmentation"], bool)
            if m.shape != fg.shape or not m.any():
                continue
            inside = m & fg
            if inside.sum() < max(self.min_foreground_fraction * m.sum(), min_px):
                continue
            kept += 1
            labels[inside] = kept
        orphans = cc_label(fg & (labels == 0), connectivity=1)
        if orphans.max() > 0:
            labels = np.where(orphans > 0, orphans + labels.max(), labels).astype(np.int32)
        # a painted-over mask can fall apart: every connected part is its own segment
        labels = cc_label(labels, connectivity=1, background=0).astype(np.int32)
        labels = _refine_boundary(labels, f, table.mean)
        labels = _relabel_sequential(labels, min_px)
        return Segmentation(
            labels,
            labels > 0,
            {
                "table": table.source,
                "segments": int(labels.max()),
                "sam_proposals": len(proposals),
                "sam_kept": kept,
                "backend": "sam",
            },
        )


__all__ = [
    "Segmentation",
    "Segmenter",
    "TableModel",
    "SpectralSegmenter",
    "SpectralSegmenterConfig",
    "SamSegmenter",
    "band_features",
    "feature_bands",
    "foreground_mask",
]
