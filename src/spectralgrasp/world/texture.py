"""Per-pixel appearance of a textile surface: weave texture, wrinkle shading and sheen.

The spectrum of a surface point is

    R(x, y, lambda) = D_s(lambda) * t(x, y) * m(x, y)  +  g_s * h(x, y)

with D_s the diffuse part of surface s's spectrum (the sample's reflectance minus its flat gloss),
g_s its flat specular (gloss) term (materials.py adds it as a spectrally flat term, Saunderson /
dielectric Fresnel), and three scalar fields, each with mean ~1:

* t - weave texture: a plain-weave checker sin(2 pi u/p) sin(2 pi v/p) of thread pitch p plus
  yarn irregularity (smooth value noise on a 2 mm lattice), amplitude = the fibre's weave_contrast
  (fibres.py). u, v are the piece's own frame, so the texture moves and turns with the piece.
* m - wrinkle shading: Lambertian shading of a wrinkle height field made of a few sinusoids; a
  slope facing the lamp is brighter. m = 1 + wrinkle_amplitude * slope (slope normalised to [-1, 1]).
* h - sheen: the specular term follows the same slopes with its own, larger contrast (a glossy
  filament fabric flashes on wrinkle flanks that mirror the lamp into the camera).

The factors multiply the diffuse part only: shading and texture change how much light enters and
leaves the fabric, not which wavelengths it absorbs, so the diffuse spectral *shape* of a sample is
kept and spectral-angle classifiers see only the additive sheen.

`shade_points` evaluates all of it for a batch of points in one numba pass (the simulator calls the
scene for ~0.5-2 M points per scan at up to 448 wavelengths).
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

# Yarn-irregularity lattice: spacing and size (covers +-48 mm around a piece's centre, enough for a
# 5 cm piece with jitter). assumed: 2 mm ~ a few yarn widths, the scale of slubs and thick places.
NOISE_SPACING_MM = 2.0
NOISE_LATTICE = 49
N_WRINKLE_WAVES = 3

# Columns of the per-surface parameter table `params` (float64, (n_surfaces, N_PARAMS)).
P_CX, P_CY, P_COS, P_SIN, P_PITCH, P_WEAVE, P_WRINKLE, P_SHEEN = range(8)
P_WAVES = 8  # then N_WRINKLE_WAVES x (kx, ky, phase, weight) in the table frame
N_PARAMS = P_WAVES + 4 * N_WRINKLE_WAVES


@njit(cache=True, inline="always")
def _smooth(t: float) -> float:
    return t * t * (3.0 - 2.0 * t)


@njit(cache=True, inline="always")
def _value_noise(lat: np.ndarray, u: float, v: float) -> float:
    """Smoothly interpolated lattice noise in [-1, 1]; constant beyond the lattice's edge."""
    n = lat.shape[0]
    half = 0.5 * (n - 1) * NOISE_SPACING_MM
    fu = min(max((u + half) / NOISE_SPACING_MM, 0.0), n - 1.000001)
    fv = min(max((v + half) / NOISE_SPACING_MM, 0.0), n - 1.000001)
    iu = int(fu)
    iv = int(fv)
    a = _smooth(fu - iu)
    b = _smooth(fv - iv)
    top = lat[iv, iu] * (1.0 - a) + lat[iv, iu + 1] * a
    bot = lat[iv + 1, iu] * (1.0 - a) + lat[iv + 1, iu + 1] * a
    return top * (1.0 - b) + bot * b


@njit(parallel=True, cache=True, fastmath=False)
def shade_points(
    x_mm: np.ndarray,
    y_mm: np.ndarray,
    raster: np.ndarray,
    raster_x0_mm: float,
    raster_y0_mm: float,
    raster_res_mm: float,
    diffuse: np.ndarray,
    gloss: np.ndarray,
    params: np.ndarray,
    lattices: np.ndarray,
    light_x: float,
    light_y: float,
    out: np.ndarray,
) -> None:
    """Fill `out` (n, n_wl) float32 with the reflectance of each point.

    raster: int16 (ny, nx) surface index per cell, -1 = table; cell (r, c) covers
    [x0 + c res, x0 + (c+1) res) x [y0 + r res, ...). diffuse: float32 (n_surf + 1, n_wl), the
    last row is the table. gloss: float64 (n_surf,). lattices: float32 (n_surf, L, L).
    """
    n = x_mm.shape[0]
    ny, nx = raster.shape
    n_wl = diffuse.shape[1]
    table = diffuse.shape[0] - 1
    two_pi = 2.0 * np.pi
    for i in prange(n):
        c = int(np.floor((x_mm[i] - raster_x0_mm) / raster_res_mm))
        r = int(np.floor((y_mm[i] - raster_y0_mm) / raster_res_mm))
        s = -1
        if 0 <= c < nx and 0 <= r < ny:
            s = raster[r, c]
        if s < 0:
            for k in range(n_wl):
                out[i, k] = diffuse[table, k]
            continue
        p = params[s]
        dx = x_mm[i] - p[P_CX]
        dy = y_mm[i] - p[P_CY]
        # piece frame: rotate the table-frame offset by -yaw
        u = p[P_COS] * dx + p[P_SIN] * dy
        v = -p[P_SIN] * dx + p[P_COS] * dy
        weave = np.sin(two_pi * u / p[P_PITCH]) * np.sin(two_pi * v / p[P_PITCH])
        yarn = _value_noise(lattices[s], u, v)
        t = 1.0 + p[P_WEAVE] * (0.5 * weave + 0.5 * yarn)
        slope = 0.0
        norm = 0.0
        for w in range(N_WRINKLE_WAVES):
            kx = p[P_WAVES + 4 * w]
            ky = p[P_WAVES + 4 * w + 1]
            ph = p[P_WAVES + 4 * w + 2]
            wt = p[P_WAVES + 4 * w + 3]
            kk = np.sqrt(kx * kx + ky * ky)
            # derivative of wt sin(k.d + ph) along the light direction
            slope += wt * (kx * light_x + ky * light_y) * np.cos(kx * dx + ky * dy + ph)
            norm += wt * kk
        if norm > 0.0:
            slope /= norm
        m = 1.0 + p[P_WRINKLE] * slope
        h = max(1.0 + p[P_SHEEN] * slope, 0.0)
        f = t * m
        g = gloss[s] * h
        for k in range(n_wl):
            out[i, k] = diffuse[s, k] * f + g


def empty_params(n_surfaces: int) -> np.ndarray:
    return np.zeros((n_surfaces, N_PARAMS), dtype=np.float64)


__all__ = ["shade_points", "empty_params", "N_PARAMS", "N_WRINKLE_WAVES", "NOISE_LATTICE"]
