"""Test helpers: small synthetic corrected cubes drawn from masks (no simulator, no optics).

Each piece is a boolean mask with a material spectrum from world/materials.py, the table is the
world's table spectrum; a little per-pixel brightness texture and sensor-like noise are added,
and a 1-pixel box blur mixes spectra across edges like a real point spread function.
"""

from __future__ import annotations

import numpy as np

from spectralgrasp.cube.cubefile import Cube
from spectralgrasp.world import materials

WL = np.linspace(420.0, 980.0, 40)
PIXEL_MM = 0.6


def spectrum(name: str, wl: np.ndarray = WL) -> np.ndarray:
    fibre, dye = name.split("/")
    return materials.reflectance(fibre, dye, wl, materials.SampleVariation())


def disk(shape, centre_rc, radius_px) -> np.ndarray:
    r, c = np.ogrid[: shape[0], : shape[1]]
    return (r - centre_rc[0]) ** 2 + (c - centre_rc[1]) ** 2 <= radius_px**2


def rect(shape, r0, r1, c0, c1) -> np.ndarray:
    m = np.zeros(shape, bool)
    m[r0:r1, c0:c1] = True
    return m


def make_cube(
    shape, pieces, seed: int = 0, noise: float = 0.004, wl: np.ndarray = WL, brightness: dict[int, float] | None = None
) -> tuple[Cube, np.ndarray]:
    """pieces: list of (mask, material name), later ones on top -> (cube, instance image, -1 table)."""
    from scipy.ndimage import uniform_filter

    rng = np.random.default_rng(seed)
    h, w = shape
    inst = np.full(shape, -1, np.int32)
    refl = np.empty((h, w, wl.size), np.float32)
    refl[:] = materials.background_reflectance("table", wl)
    for k, (m, name) in enumerate(pieces):
        s = spectrum(name, wl) * (brightness or {}).get(k, 1.0)
        refl[m] = s
        inst[m] = k
    tex = 1.0 + 0.03 * rng.standard_normal((h, w, 1)).astype(np.float32)
    refl = uniform_filter(refl * tex, size=(3, 3, 1), mode="nearest")
    refl += noise * rng.standard_normal(refl.shape).astype(np.float32)
    x = (np.arange(w) - w / 2) * PIXEL_MM
    y = (np.arange(h) - h / 2) * PIXEL_MM
    cube = Cube(refl.astype(np.float32), x, y, wl.astype(np.float64), np.ones(shape, bool))
    return cube, inst


def iou(a: np.ndarray, b: np.ndarray) -> float:
    return float((a & b).sum() / max((a | b).sum(), 1))
