"""Objects: one segment + its pixels' class probabilities -> a labelled piece with a pose.

The paper aggregates pixel labels per object ("PCA" clustering) and the public release took the
mean of contour points, which breaks when a mask has several contours. Here an object is the set
of its pixels, whatever its topology (several parts, holes): its class scores come from the segment's
*interior* (rim pixels mix cloth and table or two cloths; they are used only when the interior is
too small) -- the object-level model on the interior's mean (reflectance, or MNF features) where
the classifier has one (perception/object_model.py: black cloth is told apart from its mean
spectrum, not from its pixels' votes), else the mean of the pixel probabilities -- and

* confidence = the top class score; below `min_confidence` (or with too few classified pixels)
  the object **abstains** (label None, with the reason) instead of guessing;
* a segment whose pixels clearly hold two materials -- two spatially coherent regions of
  different argmax class, each at least `split_min_mm2` and `split_min_fraction` of it (a heap
  the segmenter could not cut) -- is **split** along the class map, not averaged;
* pose: centroid, principal axes (eigenvectors of the covariance of the pixel positions, mm),
  bounding box, all in the table frame;
* covered: a piece partly under another is seen as a region whose convex hull reaches into its
  neighbour (its hidden part is missing), while the piece on top keeps its own convex outline.
  For each pair of touching segments the one whose hull overlaps the other more (by at least
  `covered_min_mm2`) is taken to lie underneath.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from spectralgrasp.datasets.interiors import INTERIOR_EROSION_PX
from spectralgrasp.errors import FieldError
from spectralgrasp.perception.types import DetectedObject, PixelProbabilities


@dataclass(frozen=True)
class ObjectConfig:
    """Parameters of the object stage (chosen before any test split was looked at)."""

    min_confidence: float = 0.6  # mean top-class probability below this -> abstain
    min_classified_px: int = 30  # fewer classified pixels -> abstain ("too few pixels")
    interior_erosion_px: int = INTERIOR_EROSION_PX  # aggregate over the segment minus a rim this wide
    split_min_fraction: float = 0.2  # a second material must hold this share of the segment...
    split_min_mm2: float = 300.0  # ...and a coherent region this large (a 5 cm piece is ~2500 mm^2)
    split_smooth_px: float = 2.0  # class maps are smoothed this much before the split
    covered_min_mm2: float = 40.0  # hull overlap that makes a neighbour "on top"

    def __post_init__(self) -> None:
        if not 0.0 <= self.min_confidence <= 1.0:
            raise FieldError("ObjectConfig", "min_confidence", f"must be in [0, 1], got {self.min_confidence}")


@dataclass(frozen=True)
class Grid:
    """The cube's metric grid: pixel (i, j) is the table point (x_mm[j], y_mm[i])."""

    x_mm: np.ndarray
    y_mm: np.ndarray

    @classmethod
    def of(cls, cube) -> "Grid":
        return cls(np.asarray(cube.x_mm, np.float64), np.asarray(cube.y_mm, np.float64))

    @property
    def dx_mm(self) -> float:
        return float(self.x_mm[1] - self.x_mm[0]) if self.x_mm.size > 1 else 1.0

    @property
    def dy_mm(self) -> float:
        return float(self.y_mm[1] - self.y_mm[0]) if self.y_mm.size > 1 else 1.0

    @property
    def pixel_area_mm2(self) -> float:
        return abs(self.dx_mm * self.dy_mm)


def pose_of_mask(mask: np.ndarray, grid: Grid) -> dict:
    """Area, centroid, principal axes and bbox of a mask (any number of parts), in mm."""
    r, c = np.nonzero(mask)
    x, y = grid.x_mm[c], grid.y_mm[r]
    cx, cy = float(x.mean()), float(y.mean())
    if r.size >= 2:
        cov = np.cov(np.stack([x - cx, y - cy]))
        w, v = np.linalg.eigh(cov)
        major = v[:, 1]
        angle = float(np.arctan2(major[1], major[0]))
        # an axis has no direction: report it in (-pi/2, pi/2]
        if angle <= -np.pi / 2:
            angle += np.pi
        elif angle > np.pi / 2:
            angle -= np.pi
        lengths = (4.0 * float(np.sqrt(max(w[1], 0.0))), 4.0 * float(np.sqrt(max(w[0], 0.0))))  # +-2 sigma
    else:
        angle, lengths = 0.0, (0.0, 0.0)
    hx, hy = abs(grid.dx_mm) / 2, abs(grid.dy_mm) / 2
    return {
        "area_mm2": float(r.size * grid.pixel_area_mm2),
        "centroid_mm": (cx, cy),
        "axes_rad": angle,
        "axis_lengths_mm": lengths,
        "bbox_mm": (float(x.min() - hx), float(y.min() - hy), float(x.max() + hx), float(y.max() + hy)),
    }


def _window(mask: np.ndarray, pad: int = 0) -> tuple[slice, slice]:
    r = np.flatnonzero(mask.any(axis=1))
    c = np.flatnonzero(mask.any(axis=0))
    if r.size == 0:
        return slice(0, 0), slice(0, 0)
    return (
        slice(max(r[0] - pad, 0), min(r[-1] + pad + 1, mask.shape[0])),
        slice(max(c[0] - pad, 0), min(c[-1] + pad + 1, mask.shape[1])),
    )


def masked_sum(values: np.ndarray, use: np.ndarray) -> tuple[np.ndarray, int]:
    """(sum over the pixels in `use` (H, W) of `values` (H, W, k), as float64 (k,); their count).
    Row by row, `use_row @ values_row`: float32 products within a row (<= W terms), float64 across."""
    w = use.astype(values.dtype)
    total = np.zeros(values.shape[-1], np.float64)
    for r in np.flatnonzero(use.any(axis=1)):
        total += w[r] @ values[r]
    return total, int(use.sum())


def aggregate(
    probs: PixelProbabilities, mask: np.ndarray, cfg: ObjectConfig, window: tuple[slice, slice] | None = None
) -> tuple[np.ndarray, int]:
    """(mean class probabilities (C,), pixels used) over the interior of `mask` where classified."""
    from scipy.ndimage import binary_erosion

    win = window if window is not None else _window(mask, 1)
    m = mask[win]
    pm = probs.mask[win]
    use = m & pm
    if cfg.interior_erosion_px > 0:
        inner = binary_erosion(np.pad(m, 1), iterations=cfg.interior_erosion_px)[1:-1, 1:-1] & pm
        if inner.sum() >= cfg.min_classified_px:
            use = inner
    n = int(use.sum())
    if n == 0:
        return np.full(len(probs.labels), np.nan), 0
    src = probs.object_input()
    if src is not None:
        # the piece's mean spectrum, then one decision (perception/object_model.py: why). The sum
        # is one small matrix-vector product per row of the window (the 448-band spectra of a piece
        # are ~10 MB: no gathered copy; ~4x faster); the finite test runs per pixel only when the
        # sum says some value is not finite.
        total, n_used = masked_sum(src[win], use)
        if not np.all(np.isfinite(total)):
            f = src[win][use]
            f = f[np.isfinite(f).all(axis=1)]
            total, n_used = f.sum(axis=0, dtype=np.float64), f.shape[0]
        if n_used == 0:
            return np.full(len(probs.labels), np.nan), 0
        return np.asarray(probs.object_model.predict_proba(total / n_used), np.float64), int(n_used)
    p = probs.probabilities[win][use].astype(np.float64)
    p = p[np.isfinite(p).all(axis=1)]
    if p.shape[0] == 0:
        return np.full(len(probs.labels), np.nan), 0
    return p.mean(axis=0), int(p.shape[0])


def split_mixed(labels: np.ndarray, probs: PixelProbabilities, grid: Grid, cfg: ObjectConfig) -> np.ndarray:
    """Split segments whose pixels clearly hold two (or more) materials; returns new labels
    (split parts get fresh ids after the largest)."""
    from scipy.ndimage import distance_transform_edt, gaussian_filter
    from skimage.measure import label as cc_label

    out = labels.copy()
    next_id = int(labels.max()) + 1
    min_px = cfg.split_min_mm2 / grid.pixel_area_mm2
    C = len(probs.labels)
    if C < 2:
        return out
    from scipy.ndimage import find_objects

    for k_obj, sl in enumerate(find_objects(labels)):
        if sl is None:
            continue
        sid = k_obj + 1
        r0, r1, c0, c1 = sl[0].start, sl[0].stop, sl[1].start, sl[1].stop
        sub = labels[r0:r1, c0:c1] == sid
        cm = sub & probs.mask[r0:r1, c0:c1]
        if cm.sum() < 2 * min_px:
            continue
        P = np.nan_to_num(probs.probabilities[r0:r1, c0:c1].astype(np.float32))
        # cheap pre-check: do at least two classes win a real share of the pixels?
        votes = np.bincount(np.argmax(P[cm], -1), minlength=C)
        strong = np.flatnonzero(votes >= cfg.split_min_fraction * cm.sum())
        if strong.size < 2:
            continue
        w = cm.astype(np.float32)
        den = gaussian_filter(w, cfg.split_smooth_px) + 1e-6
        sm = np.stack([gaussian_filter(P[..., k] * w, cfg.split_smooth_px) / den for k in strong], -1)
        cls = np.where(sub, strong[np.argmax(sm, -1)], -1)
        keep = np.zeros(sub.shape, np.int32)
        k_region = 0
        classes = []
        for k in np.unique(cls[cls >= 0]):
            if (cls == k).sum() < cfg.split_min_fraction * sub.sum():
                continue
            comp = cc_label(cls == k, connectivity=1)
            sizes = np.bincount(comp.ravel())[1:]
            for lab_id in np.flatnonzero(sizes >= min_px) + 1:
                k_region += 1
                keep[comp == lab_id] = k_region
                classes.append(k)
        if len(set(classes)) < 2:
            continue
        # every other pixel of the segment goes to the nearest kept region
        _, (ir, ic) = distance_transform_edt(keep == 0, return_indices=True)
        assign = keep[ir, ic]
        # disconnected leftovers of one class become separate connected parts
        parts = cc_label(np.where(sub, assign, 0), connectivity=1)
        for q, pid in enumerate(np.unique(parts[parts > 0])):
            target = sid if q == 0 else next_id
            if q > 0:
                next_id += 1
            region = parts == pid
            out[r0:r1, c0:c1][region] = target
    return out


def covered_flags(labels: np.ndarray, grid: Grid, cfg: ObjectConfig) -> dict[int, tuple[int, ...]]:
    """{segment id: ids of the touching segments that lie on it} (convex-hull test, module docstring)."""
    from skimage.morphology import convex_hull_image

    ids = [int(i) for i in np.unique(labels[labels > 0])]
    on_top: dict[int, list[int]] = {i: [] for i in ids}
    if len(ids) < 2:
        return {i: () for i in ids}
    pairs = set()
    for a, b in ((labels[:, :-1], labels[:, 1:]), (labels[:-1, :], labels[1:, :])):
        m = (a != b) & (a > 0) & (b > 0)
        for p, q in np.unique(np.stack([np.minimum(a[m], b[m]), np.maximum(a[m], b[m])], 1), axis=0):
            pairs.add((int(p), int(q)))
    hulls: dict[int, tuple[tuple[int, int], np.ndarray]] = {}
    area_px = cfg.covered_min_mm2 / grid.pixel_area_mm2

    from scipy.ndimage import find_objects

    boxes = find_objects(labels)

    def hull(i: int):
        if i not in hulls:
            sl = boxes[i - 1]
            r0, c0 = sl[0].start, sl[1].start
            hulls[i] = ((r0, c0), convex_hull_image(labels[sl] == i))
        return hulls[i]

    def overlap(i: int, j: int) -> int:
        (r0, c0), h = hull(i)
        win = labels[r0 : r0 + h.shape[0], c0 : c0 + h.shape[1]] == j
        return int((h & win).sum())

    for i, j in pairs:
        oi, oj = overlap(i, j), overlap(j, i)  # oi: i's hull reaching into j -> i is under j
        if oi >= area_px and oi > 2 * oj:
            on_top[i].append(j)
        elif oj >= area_px and oj > 2 * oi:
            on_top[j].append(i)
    return {i: tuple(sorted(v)) for i, v in on_top.items()}


def detect_objects(
    labels: np.ndarray, probs: PixelProbabilities, grid: Grid, cfg: ObjectConfig = ObjectConfig()
) -> tuple[list[DetectedObject], np.ndarray]:
    """Objects of a segmentation (after splitting mixed segments) -> (objects, final labels)."""
    if labels.shape != probs.mask.shape:
        raise FieldError(
            "detect_objects",
            "labels",
            f"shape {labels.shape} differs from the probabilities' {probs.mask.shape}",
            "segment and classify the same cube",
        )
    labels = split_mixed(labels, probs, grid, cfg)
    covers = covered_flags(labels, grid, cfg)
    from scipy.ndimage import find_objects

    out = []
    for k_obj, sl in enumerate(find_objects(labels)):
        if sl is None:
            continue
        sid = k_obj + 1
        m = np.zeros(labels.shape, bool)
        m[sl] = labels[sl] == sid
        scores, n = aggregate(probs, m, cfg, sl)
        pose = pose_of_mask(m[sl], Grid(grid.x_mm[sl[1]], grid.y_mm[sl[0]]))
        class_scores = {lab: float(s) for lab, s in zip(probs.labels, scores)} if n else {}
        if n < cfg.min_classified_px:
            label, conf, reason = None, 0.0, f"abstained: only {n} classified pixels (need {cfg.min_classified_px})"
        else:
            k = int(np.argmax(scores))
            conf = float(scores[k])
            if conf < cfg.min_confidence:
                label, reason = (
                    None,
                    (f"abstained: confidence {conf:.2f} below {cfg.min_confidence:.2f} (best guess {probs.labels[k]})"),
                )
            else:
                label, reason = probs.labels[k], ""
        on_me = covers.get(sid, ())
        out.append(
            DetectedObject(
                object_id=sid,
                label=label,
                confidence=conf,
                class_scores=class_scores,
                mask=m,
                covered=bool(on_me),
                reason=reason,
                covered_by=on_me,
                n_pixels=n,
                **pose,
            )
        )
    return out, labels


def with_suction(obj: DetectedObject, candidates, reason: str) -> DetectedObject:
    """The object with its ranked suction candidates (and the reason when there are none)."""
    r = obj.reason
    if reason:
        r = f"{r}; {reason}" if r else reason
    return replace(obj, suction=tuple(candidates), reason=r)


__all__ = [
    "ObjectConfig",
    "Grid",
    "pose_of_mask",
    "aggregate",
    "split_mixed",
    "covered_flags",
    "detect_objects",
    "with_suction",
]
