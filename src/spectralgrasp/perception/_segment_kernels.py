"""Compiled per-pixel passes of the default segmenter (numba), each one pass over the image.

Why compiled: the segmenter reads 12 of the cube's 448 bands and then computes, per pixel, a few
numbers from those 12 values. In numpy each of these is several full passes over (H, W, 12)
temporaries (subtract, divide, square, mean, norm, divide, log), and picking 12 bands out of a
1.8 kB pixel with `np.take` runs at ~10 ns per value; here each is one loop over the pixels, the
pixel's values in registers, spread over the cores. Same formulas as the numpy they replace; the
sums over 12 bands run in another order, so results agree to float32 rounding (~1e-7 relative),
which `tests/test_perception_segment.py` checks against the numpy forms.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange


@njit(parallel=True, cache=True, fastmath=False)
def gather_bands(spectra: np.ndarray, idx: np.ndarray, out: np.ndarray, finite: np.ndarray) -> None:
    """out[p, j] = spectra[p, idx[j]] (float32); finite[p] = all of pixel p's picked values are finite."""
    k = idx.size
    for p in prange(spectra.shape[0]):
        ok = True
        for j in range(k):
            v = spectra[p, idx[j]]
            out[p, j] = v
            if not math.isfinite(v):
                ok = False
        finite[p] = ok


@njit(parallel=True, cache=True, fastmath=False)
def table_distance_and_shape(
    f: np.ndarray,
    mean: np.ndarray,
    scale: np.ndarray,
    eps: float,
    dist: np.ndarray,
    shape: np.ndarray,
    logb: np.ndarray,
) -> None:
    """Per pixel of features f (n, K): dist = RMS of (f - mean) / scale over the bands (the table
    model's z-distance), shape = f / max(|f|, eps) (the unit spectrum), logb = log(max(|f|, eps))."""
    k = f.shape[1]
    for p in prange(f.shape[0]):
        zz = np.float32(0.0)
        nn = np.float32(0.0)
        for j in range(k):
            v = f[p, j]
            z = (v - mean[j]) / scale[j]
            zz += z * z
            nn += v * v
        dist[p] = math.sqrt(zz / np.float32(k))
        norm = max(np.float32(math.sqrt(nn)), np.float32(eps))
        for j in range(k):
            shape[p, j] = f[p, j] / norm
        logb[p] = math.log(norm)
