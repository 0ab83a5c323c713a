"""3-D ray tracing through the as-built PRISM: lens -> facet -> table.

Written from the physical description in `sim.rig` only; it does not use the reconstruction's
projection models (cube.geometry.PaperModel / ExactModel).

Per sub-ray:

1. *Lens* (thin lens, entrance pupil at the projection centre C). A sensor point (u, v) - u along
   the slit in pixels, v across it - gives the chief-ray tangents t = ((u - u0) p, v p) / f, with
   radial distortion t (1 + k1 |t|^2) (p: pitch, f: focal length, u0: true principal point). The
   ray starts at a point of the pupil disc (radius f / 2N) and aims at the point where the chief
   ray crosses the plane of focus (perpendicular to the optical axis at the focus distance), which
   is how a thin lens images: points off the plane of focus blur into the pupil's shape (defocus).
2. *Prism*: a regular n-gon (circumradius r, apothem a) about the x axis, rotated to the true
   motor angle theta (paper convention: facet 0's outward normal at psi = -(theta + pi/n) from +y
   towards +z; facet k at psi + 2 pi k / n). The ray enters the convex prism through the facet
   plane it crosses last among those it is entering (slab method); it reflects there,
   d' = d - 2 (d . n) n (Householder), as long as the hit lies within the prism's length.
3. *Table*: the reflected ray meets the (tilted) table plane. Points are returned in the TABLE
   frame (below).

Table frame (the origin is defined explicitly, from the as-built rig): the *principal ray* is the
ray from C along the camera's true optical axis (the ray through the principal point). The nadir
angle theta_n is the prism angle at which this ray, after reflection, has no y component (it goes
straight down in the y-z plane). The origin is where that reflected ray meets the table; x is the
rig's x axis projected onto the table plane, y = n_table x x (in the plane, towards the camera),
z = the table normal. For the nominal rig this is exactly cube.geometry's frame (origin below the
nadir reflection point y_m, at working_height_mm below the optical axis).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numba
import numpy as np
from scipy.optimize import brentq

from spectralgrasp.errors import FieldError
from spectralgrasp.sim.rig import AsBuiltRig
from spectralgrasp.sim.sensor import QUANTILE_TABLE, normal_from_bits, splitmix64


@dataclass(frozen=True)
class TableFrame:
    origin_mm: np.ndarray  # rig frame
    x_axis: np.ndarray
    y_axis: np.ndarray
    normal: np.ndarray
    theta_nadir_rad: float  # true prism angle at which the principal ray goes straight down
    nadir_distance_mm: float  # unfolded length of the principal ray at nadir (C -> facet -> table)


@dataclass
class Hits:
    """Where sub-rays land. Arrays are 1-D, one entry per ray."""

    x_mm: np.ndarray  # table frame (NaN where `hit` is False)
    y_mm: np.ndarray
    hit: np.ndarray  # bool: reflected by a facet and reached the table
    path_mm: np.ndarray  # unfolded length lens -> facet -> table
    facet: np.ndarray  # int: index of the facet hit (-1: missed the prism)


@numba.njit(parallel=True, cache=True)
def _trace_kernel(
    theta,
    u,
    v,
    pupil,
    rot,
    cam_c,
    pitch_over_f,
    u0,
    k1,
    s_f,
    pupil_r,
    n_facets,
    apothem,
    half_length,
    table_point,
    table_normal,
    out,
):
    """Per ray: lens -> prism -> table, rig frame. out[i] = (table point xyz, facet point xyz,
    reflected direction xyz, unfolded path length, facet index or -1 for a miss)."""
    step = 2.0 * math.pi / n_facets
    cs, ss = math.cos(step), math.sin(step)
    for i in numba.prange(theta.size):
        # 1. Lens: distorted chief-ray tangents, pupil point, ray towards the plane of focus.
        tx = (u[i] - u0) * pitch_over_f
        ty = v[i] * pitch_over_f
        scale = 1.0 + k1 * (tx * tx + ty * ty)
        tx *= scale
        ty *= scale
        px = pupil[i, 0] * pupil_r
        py = pupil[i, 1] * pupil_r
        cx, cy, cz = tx * s_f - px, ty * s_f - py, s_f  # camera frame
        dx = rot[0, 0] * cx + rot[0, 1] * cy + rot[0, 2] * cz
        dy = rot[1, 0] * cx + rot[1, 1] * cy + rot[1, 2] * cz
        dz = rot[2, 0] * cx + rot[2, 1] * cy + rot[2, 2] * cz
        norm = math.sqrt(dx * dx + dy * dy + dz * dz)
        dx, dy, dz = dx / norm, dy / norm, dz / norm
        ox = cam_c[0] + rot[0, 0] * px + rot[0, 1] * py
        oy = cam_c[1] + rot[1, 0] * px + rot[1, 1] * py
        oz = cam_c[2] + rot[2, 0] * px + rot[2, 1] * py
        # 2. Prism (slab method): entry = the last facet plane crossed among those being entered.
        psi = -(theta[i] + math.pi / n_facets)
        cn, sn = math.cos(psi), math.sin(psi)
        t_in, t_out, k_in, n_y, n_z = -math.inf, math.inf, -1, 0.0, 0.0
        for k in range(n_facets):
            dn = dy * cn + dz * sn
            if dn != 0.0:
                t = (apothem - (oy * cn + oz * sn)) / dn
                if dn < 0.0:
                    if t > t_in:
                        t_in, k_in, n_y, n_z = t, k, cn, sn
                elif t < t_out:
                    t_out = t
            cn, sn = cn * cs - sn * ss, sn * cs + cn * ss  # next facet's normal
        out[i, 10] = -1.0
        for j in range(10):
            out[i, j] = math.nan
        if k_in < 0 or not (0.0 < t_in <= t_out):
            continue
        hx, hy, hz = ox + t_in * dx, oy + t_in * dy, oz + t_in * dz
        if abs(hx) > half_length:
            continue
        # Householder reflection off the facet plane (normal (0, n_y, n_z)).
        dot = dy * n_y + dz * n_z
        rx, ry, rz = dx, dy - 2.0 * dot * n_y, dz - 2.0 * dot * n_z
        # 3. Table plane.
        denom = rx * table_normal[0] + ry * table_normal[1] + rz * table_normal[2]
        if denom >= 0.0:
            continue
        t2 = (
            (table_point[0] - hx) * table_normal[0]
            + (table_point[1] - hy) * table_normal[1]
            + (table_point[2] - hz) * table_normal[2]
        ) / denom
        if t2 <= 0.0:
            continue
        out[i, 0], out[i, 1], out[i, 2] = hx + t2 * rx, hy + t2 * ry, hz + t2 * rz
        out[i, 3], out[i, 4], out[i, 5] = hx, hy, hz
        out[i, 6], out[i, 7], out[i, 8] = rx, ry, rz
        out[i, 9] = t_in + t2
        out[i, 10] = k_in


def trace_rig(
    rig: AsBuiltRig,
    theta_rad: np.ndarray,
    u_px: np.ndarray,
    v_px: np.ndarray,
    pupil_xy: np.ndarray | None = None,
    focus_mm: float | None = None,
) -> np.ndarray:
    """Rays through the as-built rig in the rig frame: (N, 11) array, see `_trace_kernel`."""
    theta, u, v = (
        np.ascontiguousarray(a, dtype=np.float64).ravel() for a in np.broadcast_arrays(theta_rad, u_px, v_px)
    )
    n = theta.size
    pupil = np.zeros((n, 2)) if pupil_xy is None else np.ascontiguousarray(pupil_xy, dtype=np.float64).reshape(n, 2)
    s_f = focus_distance_mm(rig) if focus_mm is None else focus_mm
    out = np.empty((n, 11))
    _trace_kernel(
        theta,
        u,
        v,
        pupil,
        np.ascontiguousarray(rig.camera_rotation()),
        rig.camera_center_mm,
        rig.pixel_pitch_mm / rig.focal_length_mm,
        rig.optical_center_px,
        rig.lens.radial_k1,
        float(s_f),
        0.5 * rig.focal_length_mm / rig.lens.f_number,
        rig.facets,
        rig.apothem_mm,
        0.5 * rig.prism_length_mm,
        np.array([0.0, 0.0, rig.table_height_z_mm]),
        rig.table_normal(),
        out,
    )
    return out


@functools.lru_cache(maxsize=64)
def table_frame(rig: AsBuiltRig) -> TableFrame:
    """The as-built table frame (module docstring)."""
    lo, hi = math.pi / 4 - 2 * math.pi / rig.facets, math.pi / 4
    u0 = rig.optical_center_px

    def principal(theta: float) -> np.ndarray:  # focus is irrelevant for the chief ray
        return trace_rig(rig, np.array([theta]), np.array([u0]), np.array([0.0]), focus_mm=1000.0)[0]

    # Inside one facet's range the reflected principal ray turns monotonically from +y to -y
    # (at the range's ends it meets a vertex, so stay a little inside).
    inset = 0.1 * (hi - lo)
    theta_n = brentq(lambda t: principal(t)[7], lo + inset, hi - inset, xtol=1e-14)
    r = principal(theta_n)
    if r[10] < 0:
        raise FieldError(
            "sim.optics.table_frame",
            "rig",
            "the principal ray does not reach the table: rig parameters are implausible",
        )
    normal = rig.table_normal()
    x_axis = np.array([1.0, 0.0, 0.0]) - normal[0] * normal
    x_axis /= np.linalg.norm(x_axis)
    y_axis = np.cross(normal, x_axis)
    return TableFrame(r[0:3].copy(), x_axis, y_axis, normal, float(theta_n), float(r[9]))


def focus_distance_mm(rig: AsBuiltRig) -> float:
    """The lens's focus distance: given, or (default) the as-built nadir distance."""
    if rig.lens.focus_distance_mm is not None:
        return float(rig.lens.focus_distance_mm)
    return table_frame(rig).nadir_distance_mm


def sensor_tangents(rig: AsBuiltRig, u_px: np.ndarray, v_px: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Object-space tangents (tx, ty) of the chief rays through sensor points (radial distortion)."""
    pitch_over_f = rig.pixel_pitch_mm / rig.focal_length_mm
    tx = (np.asarray(u_px, dtype=np.float64) - rig.optical_center_px) * pitch_over_f
    ty = np.asarray(v_px, dtype=np.float64) * pitch_over_f
    scale = 1.0 + rig.lens.radial_k1 * (tx * tx + ty * ty)
    return tx * scale, ty * scale


def trace(
    rig: AsBuiltRig, theta_rad: np.ndarray, u_px: np.ndarray, v_px: np.ndarray, pupil_xy: np.ndarray | None = None
) -> Hits:
    """Trace sub-rays to the table; points in the table frame.

    theta_rad: TRUE prism angle per ray (N,); u_px, v_px: sensor point per ray (u: column,
    continuous, pixel centres at integers; v: across the slit, 0 at its centre); pupil_xy: (N, 2)
    points on the unit disc (scaled by the pupil radius f / 2N), None for chief rays.
    """
    r = trace_rig(rig, theta_rad, u_px, v_px, pupil_xy)
    frame = table_frame(rig)
    hit = r[:, 10] >= 0
    q = r[:, 0:3] - frame.origin_mm
    return Hits(x_mm=q @ frame.x_axis, y_mm=q @ frame.y_axis, hit=hit, path_mm=r[:, 9], facet=r[:, 10].astype(np.int64))


def relative_illumination(rig: AsBuiltRig, u_px: np.ndarray, v_px: np.ndarray) -> np.ndarray:
    """Natural vignetting cos^4 of the field angle (image-plane irradiance falloff of a lens)."""
    tx, ty = sensor_tangents(rig, u_px, v_px)
    return 1.0 / (1.0 + tx * tx + ty * ty) ** 2


# --- sub-ray sampling of a pixel's footprint ---------------------------------------------------------


@dataclass(frozen=True)
class Supersampling:
    """How a pixel's light is integrated, per frame: n_u x n_t sub-rays.

    n_u strata across the pixel along the slit, n_t strata over the exposure time (the prism turns
    during the exposure: motion blur along y). Each sub-ray also gets a stratified (Latin-hypercube)
    position across the slit width, a stratified point of the lens pupil (so defocus blur is traced,
    not assumed) and a Gaussian image-plane offset for lens aberrations + diffraction
    (sigma^2 = blur_sigma_px^2 + (0.42 lambda N / pitch)^2, the Airy core's Gaussian width at the
    camera's mid wavelength). Default 2 x 2: cheap, for textile scenes; the resolution experiment
    uses more.
    """

    n_u: int = 2
    n_t: int = 2

    def __post_init__(self) -> None:
        if self.n_u < 1 or self.n_t < 1:
            raise FieldError("Supersampling", "n_u/n_t", f"must be >= 1, got {self.n_u} x {self.n_t}")

    @property
    def n_sub(self) -> int:
        return self.n_u * self.n_t


@dataclass
class SubRays:
    """Sub-ray parameters for a block of frames: arrays (n_frames, width, n_sub)."""

    u_px: np.ndarray
    v_px: np.ndarray
    t_frac: np.ndarray  # time within the exposure, -0.5 .. 0.5 of it
    pupil_xy: np.ndarray  # (n_frames, width, n_sub, 2) on the unit disc


def draw_subrays(rig: AsBuiltRig, ss: Supersampling, frame_ids: np.ndarray, seed: int) -> SubRays:
    """Jittered stratified sub-ray positions for frames `frame_ids` of the rig's camera.

    Random numbers come from a counter-based stream per (seed, frame id, pixel), so a frame's rays
    do not depend on which other frames were rendered with it (e.g. after a dropped frame).
    """
    cam = rig.camera
    ids = np.ascontiguousarray(frame_ids, dtype=np.int64)
    shape = (ids.size, cam.width_px, ss.n_sub)
    lam_mm = 0.5 * (cam.wavelength_min_nm + cam.wavelength_max_nm) * 1e-6
    sigma_diff_px = 0.42 * lam_mm * rig.lens.f_number / rig.pixel_pitch_mm
    sigma = math.hypot(rig.lens.blur_sigma_px, sigma_diff_px)
    u, v, t = np.empty(shape), np.empty(shape), np.empty(shape)
    pupil = np.empty(shape + (2,))
    _subray_kernel(
        ids,
        cam.width_px,
        ss.n_u,
        ss.n_t,
        float(cam.slit_width_px),
        float(sigma),
        np.uint64(seed & 0xFFFFFFFFFFFFFFFF),
        QUANTILE_TABLE,
        u,
        v,
        t,
        pupil,
    )
    return SubRays(u_px=u, v_px=v, t_frac=t, pupil_xy=pupil)


@numba.njit(cache=True, inline="always")
def _uniform(h):
    return (np.float64(h >> np.uint64(11)) + 0.5) * (1.0 / 9007199254740992.0)


@numba.njit(parallel=True, cache=True)
def _subray_kernel(frame_ids, width, n_u, n_t, slit_px, sigma_px, seed, table, u_out, v_out, t_out, pupil_out):
    n_sub = n_u * n_t
    golden = np.uint64(0x9E3779B97F4A7C15)
    for f in numba.prange(frame_ids.size):
        perm = np.empty((3, n_sub), dtype=np.int64)
        h = np.empty(7, dtype=np.uint64)
        for u in range(width):
            # A SplitMix64 stream per (seed, frame id, pixel): state += golden, output = mix(state).
            state = splitmix64(seed ^ ((np.uint64(frame_ids[f]) * np.uint64(width) + np.uint64(u)) * golden))
            # Independent random permutations of the strata (Fisher-Yates) for v, pupil radius, pupil angle.
            for d in range(3):
                for s in range(n_sub):
                    perm[d, s] = s
                for s in range(n_sub - 1, 0, -1):
                    state += golden
                    j = np.int64(splitmix64(state) % np.uint64(s + 1))
                    perm[d, s], perm[d, j] = perm[d, j], perm[d, s]
            for s in range(n_sub):
                i_u, i_t = s // n_t, s % n_t
                for k in range(7):
                    state += golden
                    h[k] = splitmix64(state)
                u_out[f, u, s] = u + (i_u + _uniform(h[0])) / n_u - 0.5 + sigma_px * normal_from_bits(h[1], table)
                t_out[f, u, s] = (i_t + _uniform(h[2])) / n_t - 0.5
                v_out[f, u, s] = ((perm[0, s] + _uniform(h[3])) / n_sub - 0.5) * slit_px + sigma_px * normal_from_bits(
                    h[4], table
                )
                r = math.sqrt((perm[1, s] + _uniform(h[5])) / n_sub)  # uniform over the disc's area
                phi = 2.0 * math.pi * (perm[2, s] + _uniform(h[6])) / n_sub
                pupil_out[f, u, s, 0] = r * math.cos(phi)
                pupil_out[f, u, s, 1] = r * math.sin(phi)
