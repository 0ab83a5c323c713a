"""Test helpers: synthetic raw scans made by an independent 3-D vector ray trace.

Not the project's simulator (devices/sim_prism.py) and not the reconstruction's closed-form
model: each pixel's ray is reflected off the rotated facet plane with vectors and intersected
with the table plane. The table frame is fixed to the *nominal* rig (origin below the nominal
nadir reflection point), so a rig built with errors sees the target displaced the way a real
one would.
"""

from __future__ import annotations

import math

import numpy as np

from spectralgrasp.cube.geometry import PrismGeometry
from spectralgrasp.cube.scanfile import RawScan


def trace(g_true: PrismGeometry, g_nominal: PrismGeometry, theta_reported: np.ndarray, u: np.ndarray):
    """Table (x, y) in mm seen by pixel u at encoder reading theta (broadcast together)."""
    theta_reported, u = np.broadcast_arrays(np.asarray(theta_reported, float), np.asarray(u, float))
    n = g_true.facets
    psi = -(theta_reported + g_true.theta_offset_rad + math.pi / n)
    nrm = np.stack([np.zeros_like(psi), np.cos(psi), np.sin(psi)], axis=-1)
    apothem = g_true.circumradius_mm * math.cos(math.pi / n)
    origin = np.array([0.0, g_true.camera_distance_mm, g_true.camera_axis_height_mm])
    # Lens: tan(field angle) per pixel = pitch / focal length, written via the nominal nadir
    # footprint over the true nadir ray length (what nadir_pixel_mm means).
    psi0 = -math.pi / 4
    y_m0_true = (apothem - g_true.camera_axis_height_mm * math.sin(psi0)) / math.cos(psi0)
    l0 = g_true.camera_distance_mm - y_m0_true + g_true.working_height_mm
    t = (u - g_true.optical_center_px) * g_true.nadir_pixel_mm / l0
    tan_a = t * (1.0 + g_true.radial_k1 * t * t)
    d = np.stack([tan_a, -np.ones_like(tan_a), np.zeros_like(tan_a)], axis=-1)
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    s = (apothem - nrm @ origin) / np.sum(d * nrm, axis=-1)
    p = origin + s[..., None] * d
    r = d - 2.0 * np.sum(d * nrm, axis=-1, keepdims=True) * nrm
    z_table = g_true.camera_axis_height_mm - g_true.working_height_mm
    q = p + ((z_table - p[..., 2]) / r[..., 2])[..., None] * r
    y_m0_nom = (apothem - g_nominal.camera_axis_height_mm * math.sin(psi0)) / math.cos(psi0)
    return q[..., 0], q[..., 1] - y_m0_nom


def dot_grid_reflectance(target: dict, fg: float = 0.8, bg: float = 0.05, edge_mm: float = 0.5):
    """Reflectance function of a dot grid: discs with a linear edge ramp (anti-aliased)."""
    rows, cols, pitch = target["rows"], target["cols"], target["pitch_mm"]
    rad = target["dot_diameter_mm"] / 2
    cx, cy = target["center_mm"]

    def f(x, y):
        gx = (x - cx) / pitch + (cols - 1) / 2
        gy = (y - cy) / pitch + (rows - 1) / 2
        ix = np.clip(np.rint(gx), 0, cols - 1)
        iy = np.clip(np.rint(gy), 0, rows - 1)
        dist = np.hypot((gx - ix) * pitch, (gy - iy) * pitch)
        cover = np.clip(0.5 - (dist - rad) / edge_mm, 0.0, 1.0)
        return bg + (fg - bg) * cover

    return f


def make_scan(
    reflectance,
    g_true: PrismGeometry | None = None,
    g_nominal: PrismGeometry | None = None,
    n_bands: int = 6,
    n_frames: int | None = None,
    supersample: int = 3,
    noise_dn: float = 0.0,
    seed: int = 0,
    dark_dn: float = 100.0,
    white_dn: float = 3100.0,
    run_in_steps: float = 2.0,
    target: dict | None = None,
) -> RawScan:
    """Render a raw scan: raw = dark + R (white - dark) (+ Gaussian noise), uint16.

    Each (frame, pixel) averages supersample^2 rays over its pixel width and angle step.
    """
    g_nominal = g_nominal or PrismGeometry(width_px=64, rows=120)
    g_true = g_true or g_nominal
    rng = np.random.default_rng(seed)
    n = n_frames or g_nominal.rows
    lo, hi = g_nominal.theta_range_rad
    step = (hi - lo) / (n - 1)
    theta = np.linspace(hi + run_in_steps * step, lo - run_in_steps * step, n + int(2 * run_in_steps))
    w = g_nominal.width_px
    sub = (np.arange(supersample) + 0.5) / supersample - 0.5
    acc = np.zeros((theta.size, w))
    for a in sub:
        for b in sub:
            x, y = trace(g_true, g_nominal, theta[:, None] + a * step, np.arange(w)[None, :] + b)
            acc += reflectance(x, y)
    refl = acc / supersample**2  # (frames, width)
    span = white_dn - dark_dn
    raw = dark_dn + refl[:, None, :] * span * np.ones((1, n_bands, 1))
    if noise_dn > 0:
        raw = raw + rng.normal(0.0, noise_dn, raw.shape)
    frames = np.clip(np.rint(raw), 0, 65535).astype(np.uint16)
    dark = np.full((4, n_bands, w), dark_dn, dtype=np.uint16)
    white = np.full((4, n_bands, w), white_dn, dtype=np.uint16)
    return RawScan(
        frames=frames,
        motor_angle_rad=theta,
        timestamp_s=np.linspace(0.0, 2.0, theta.size),
        wavelength_nm=np.linspace(450.0, 900.0, n_bands),
        dark=dark,
        white=white,
        geometry=g_nominal,
        target=target,
    )
