"""A piece's interior: its visible pixels minus a rim, and the mean spectrum over it.

The rim is where a piece's pixels mix with the table or a neighbour (the line-spread of the optics,
the segmentation's edge), so the object stage drops it before it aggregates a piece, and the object
model is fitted on the same interiors. Both live here so that the training tables (datasets.pieces,
perception.train) and the object stage cannot drift apart.
"""

from __future__ import annotations

import numpy as np
from scipy.ndimage import binary_erosion, find_objects

MIN_INTERIOR_PX = 200  # a training piece with fewer interior pixels is a sliver: its mean is noise
INTERIOR_EROSION_PX = (
    2  # the rim the object stage drops (the default of perception.objects.ObjectConfig.interior_erosion_px)
)


def _interiors(instances: np.ndarray, min_px: int):
    """(instance, window, interior mask in the window) of every instance >= 0 of `instances` with at
    least `min_px` pixels left after the object stage's rim (INTERIOR_EROSION_PX) is taken off."""
    shifted = np.asarray(instances).astype(np.int64) + 1  # find_objects wants labels >= 1
    shifted[shifted < 1] = 0
    for i, sl in enumerate(find_objects(shifted)):
        if sl is None:  # index i holds label i + 1, i.e. instance i
            continue
        sl = tuple(slice(max(s.start - 1, 0), s.stop + 1) for s in sl)
        m = shifted[sl] == i + 1
        inner = binary_erosion(np.pad(m, 1), iterations=INTERIOR_EROSION_PX)[1:-1, 1:-1]
        if inner.sum() >= min_px:
            yield i, sl, inner


def _interior_values(values: np.ndarray, instances: np.ndarray, min_px: int):
    """(instance, window, interior mask, its finite values (n, k)) of every instance of `instances`
    whose interior holds at least `min_px` pixels with finite values."""
    for i, sl, inner in _interiors(instances, min_px):
        v = values[sl][inner]
        v = v[np.isfinite(v).all(axis=1)]
        if v.shape[0] >= min_px:
            yield i, sl, inner, v


def piece_means(
    features: np.ndarray, instances: np.ndarray, targets: np.ndarray, min_px: int = MIN_INTERIOR_PX
) -> tuple[np.ndarray, np.ndarray]:
    """(mean features (n, k), class (n,)) of every labelled piece of one image: the mean over its
    visible pixels minus a rim of INTERIOR_EROSION_PX (as the object stage aggregates), pieces with
    fewer than `min_px` such pixels left out. `targets` >= 0 marks the labelled pixels (their class)."""
    rows, ys = [], []
    for _, sl, inner, f in _interior_values(features, np.where(targets >= 0, instances, -1), min_px):
        rows.append(f.astype(np.float64).mean(axis=0))
        ys.append(int(np.bincount(targets[sl][inner]).argmax()))
    k = features.shape[-1]
    return (np.array(rows).reshape(-1, k), np.array(ys, np.int64))


def interior_means(
    values: np.ndarray, instances: np.ndarray, min_px: int = MIN_INTERIOR_PX
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(mean values (n, k), instance id (n,), pixels used (n,)) of every instance >= 0 of
    `instances` (H, W): the mean of `values` (H, W, k) over its interior (as piece_means), over
    the finite pixels; instances with fewer than `min_px` of them left out. E.g. the mean
    reflectance of every labelled piece of a scene, for fitting a "log_reflectance" model."""
    rows, ids, counts = [], [], []
    for i, _, _, v in _interior_values(values, instances, min_px):
        rows.append(v.astype(np.float64).mean(axis=0))
        ids.append(i)
        counts.append(v.shape[0])
    k = values.shape[-1]
    return np.array(rows).reshape(-1, k), np.array(ids, np.int64), np.array(counts, np.int64)
