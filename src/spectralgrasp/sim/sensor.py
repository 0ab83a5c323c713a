"""The camera's sensor and spectrograph: photons -> electrons -> noisy DN (12 bit for the presets).

Chain for one sensor element (band b, column u), per frame:

  signal_e  = K_b x t_exp x PRNU_bu x sum_s w_s R_s(b)       (w: per sub-ray weights from optics,
                                                               R_s(b): scene reflectance seen by
                                                               sub-ray s, SRF-weighted; see below)
  mean_e    = signal_e + dark_current x t_exp
  e         = mean_e + sqrt(mean_e + read_noise^2) x z,  z ~ N(0, 1)
  DN        = round(min(e, full_well) / gain + black_level + DSNU_bu), clipped to [0, 2^bits - 1]
  dead / hot elements read 0 / 2^bits - 1 whatever the light.

Shot noise uses the Gaussian approximation of the Poisson distribution (variance = mean), for
speed; it is accurate wherever shot noise matters (tens of electrons and more - below that the
13 e- read noise dominates). z comes from a counter-based generator (SplitMix64 hash of seed,
frame id, band and column, mapped through the inverse normal CDF: a 4096-entry table of exact
quantiles with linear interpolation - branch-free, so the loop vectorises; see `_quantile_table`), so a
frame's noise does not depend on how the work is split across threads: a seed reproduces a scan bit
for bit.

K_b, the electrons per second from a Lambertian reflectance of 1 at the table origin, on axis:

  K_b = integral E(l) / pi x rho_facet x pi tau / (4 N^2) x A_elem x QE(l) x SRF_b(l) x l / (h c) dl

with E the lamp's spectral irradiance (illumination.py), tau the optics' transmission, N the
f-number, A_elem = pitch^2 x slit width (the element's etendue in the image plane), and SRF_b a
Gaussian of the camera's FWHM whose area is the band step (sum over bands of SRF_b(l) = 1: a
contiguous spectrograph loses no light between rows).

Scene spectra are asked at a *render grid* (default spacing = the SRF's FWHM) and treated as piecewise
linear between its nodes; each band's value is that piecewise-linear spectrum integrated against
SRF_b x E x QE x l (the photon-weighted response), so the SRF acts on the scene spectrum, not only
on the lamp. Measured against a 0.1 nm render grid (VNIR preset), for a Gaussian absorption band the
error is 0.8 % of the band's depth at 40 nm FWHM, 2.8 % at 20 nm and 6.7 % at 10 nm: fine for
textile and Spectralon spectra (features tens of nm wide); pass a finer `spectral_step_nm` for
sharper spectra.

Sources: QE anchors 60 % at 550 nm and 8 % at 900 nm, full well 13.5 ke-, read noise 13 e-,
dark current 125 e-/s at 25 C, PRNU < 1 % (docs/reference-data.md, CMV4000 datasheet v7); the rest of the
QE curve's shape (front-illuminated Si CMOS with micro-lenses: rising from ~30 % at 400 nm, falling
smoothly into the NIR) and the InGaAs curve are assumed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np
from scipy.interpolate import PchipInterpolator
from scipy.special import ndtri

from spectralgrasp.errors import FieldError
from spectralgrasp.sim.illumination import C_LIGHT, H_PLANCK, Illumination
from spectralgrasp.sim.rig import AsBuiltRig, CameraSpec

# Quantum efficiency x fill factor. Si CMOS: 550 nm and 900 nm anchors from docs/reference-data.md
# (CMV4000 class); the other points shape a smooth curve through them (assumed).
_QE_SI_CMOS = np.array(
    [
        (350.0, 0.10),
        (400.0, 0.30),
        (450.0, 0.46),
        (500.0, 0.56),
        (550.0, 0.60),
        (600.0, 0.58),
        (650.0, 0.52),
        (700.0, 0.43),
        (750.0, 0.32),
        (800.0, 0.22),
        (850.0, 0.14),
        (900.0, 0.08),
        (950.0, 0.045),
        (1000.0, 0.02),
        (1050.0, 0.008),
        (1100.0, 0.001),
    ]
)
# InGaAs (assumed, typical of standard 0.9-1.7 um detectors).
_QE_INGAAS = np.array(
    [
        (800.0, 0.0),
        (850.0, 0.05),
        (900.0, 0.35),
        (950.0, 0.68),
        (1000.0, 0.76),
        (1100.0, 0.80),
        (1300.0, 0.82),
        (1500.0, 0.80),
        (1600.0, 0.72),
        (1650.0, 0.55),
        (1700.0, 0.20),
        (1750.0, 0.02),
        (1800.0, 0.0),
    ]
)


def quantum_efficiency(wavelength_nm: np.ndarray, model: str = "si_cmos") -> np.ndarray:
    """QE x fill factor at the wavelengths (monotone cubic through the anchors, 0 outside)."""
    table = _QE_SI_CMOS if model == "si_cmos" else _QE_INGAAS
    wl = np.asarray(wavelength_nm, dtype=np.float64)
    qe = PchipInterpolator(table[:, 0], table[:, 1], extrapolate=False)(wl)
    return np.clip(np.nan_to_num(qe, nan=0.0), 0.0, 1.0)


def render_wavelengths(camera: CameraSpec, step_nm: float | None = None) -> np.ndarray:
    """The wavelengths at which scene spectra are asked: spacing <= step (default: the FWHM)."""
    wl = camera.wavelength_nm
    step = camera.fwhm_nm if step_nm is None else float(step_nm)
    if step <= camera.band_step_nm or wl.size < 3:
        return wl.copy()
    n = int(math.ceil((wl[-1] - wl[0]) / step)) + 1
    return np.linspace(wl[0], wl[-1], n)


@dataclass(frozen=True)
class SpectralResponse:
    """Per band: electrons/s for R = 1 (`k_e_per_s`) and the render-node weights (sparse rows)."""

    k_e_per_s: np.ndarray  # float64 (bands,)
    node_index: np.ndarray  # int64 (bands, K): render-grid nodes each band reads
    node_weight: np.ndarray  # float32 (bands, K): weights, summing to 1 per band
    render_wavelength_nm: np.ndarray  # float64 (nodes,)


def spectral_response(
    rig: AsBuiltRig, illumination: Illumination, render_wl: np.ndarray, fine_step_nm: float = 0.1
) -> SpectralResponse:
    """K_b and the SRF weights over the render grid (module docstring)."""
    cam = rig.camera
    wl_b = cam.wavelength_nm
    sigma = cam.fwhm_nm / (2.0 * math.sqrt(2.0 * math.log(2.0)))
    lam = np.arange(wl_b[0] - 5 * sigma, wl_b[-1] + 5 * sigma + fine_step_nm, fine_step_nm)
    photon_w = (
        illumination.spectral_irradiance_w_m2_nm(lam)
        * quantum_efficiency(lam, cam.qe_model)
        * lam
        * 1e-9
        / (H_PLANCK * C_LIGHT)
    )  # electrons / (s m^2 nm) per unit etendue factor
    a_elem_m2 = (cam.pixel_pitch_um * 1e-6) ** 2 * cam.slit_width_px
    optics = rig.facet_reflectivity * cam.optics_transmission / (4.0 * rig.lens.f_number**2)
    srf = (cam.band_step_nm / (sigma * math.sqrt(2 * math.pi))) * np.exp(
        -0.5 * ((lam[None, :] - wl_b[:, None]) / sigma) ** 2
    )
    resp = srf * photon_w[None, :]  # (bands, fine)
    k = resp.sum(axis=1) * fine_step_nm * a_elem_m2 * optics
    # Hat functions of the render nodes on the fine grid (flat beyond the end nodes).
    nodes = np.asarray(render_wl, dtype=np.float64)
    hats = np.empty((nodes.size, lam.size))
    for j in range(nodes.size):
        e = np.zeros(nodes.size)
        e[j] = 1.0
        hats[j] = np.interp(lam, nodes, e)
    w = resp @ hats.T  # (bands, nodes)
    w /= np.maximum(w.sum(axis=1, keepdims=True), 1e-300)
    w[w < 1e-5] = 0.0
    w /= w.sum(axis=1, keepdims=True)
    kmax = int((w > 0).sum(axis=1).max())
    idx = np.zeros((wl_b.size, kmax), dtype=np.int64)
    wt = np.zeros((wl_b.size, kmax), dtype=np.float32)
    for b in range(wl_b.size):
        nz = np.flatnonzero(w[b])
        idx[b, : nz.size] = nz
        wt[b, : nz.size] = w[b, nz]
    return SpectralResponse(k_e_per_s=k, node_index=idx, node_weight=wt, render_wavelength_nm=nodes)


@dataclass
class SensorModel:
    """A camera unit: its constants and fixed-pattern noise (from `camera.unit_seed`)."""

    camera: CameraSpec
    prnu: np.ndarray  # float32 (bands, width), mean 1
    dsnu_dn: np.ndarray  # float32 (bands, width)
    stuck_dn: np.ndarray  # int32 (bands, width): -1 working, else the DN it always reads

    @classmethod
    def for_camera(cls, camera: CameraSpec) -> "SensorModel":
        rng = np.random.default_rng(np.random.SeedSequence([camera.unit_seed, 0x5E25]))
        shape = (camera.n_bands, camera.width_px)
        prnu = (1.0 + camera.prnu_frac * rng.standard_normal(shape)).astype(np.float32)
        dsnu = (camera.dsnu_dn * rng.standard_normal(shape)).astype(np.float32)
        stuck = np.full(shape, -1, dtype=np.int32)
        n_bad = min(camera.n_dead + camera.n_hot, stuck.size)
        bad = rng.choice(stuck.size, size=n_bad, replace=False)
        stuck.flat[bad[: min(camera.n_dead, n_bad)]] = 0
        stuck.flat[bad[min(camera.n_dead, n_bad) :]] = camera.saturation_dn
        return cls(camera=camera, prnu=prnu, dsnu_dn=dsnu, stuck_dn=stuck)

    def expected_dark_dn(self) -> np.ndarray:
        """Mean dark frame (bands, width) without noise: black level + DSNU (+ dark current)."""
        c = self.camera
        dark_e = c.dark_current_e_s * (c.default_exposure_s or 0.0)
        out = c.black_level_dn + self.dsnu_dn + dark_e / c.gain_e_per_dn
        return np.where(self.stuck_dn >= 0, self.stuck_dn, out)

    def expose(
        self,
        reflectance: np.ndarray,
        weights: np.ndarray,
        response: SpectralResponse,
        exposure_s: float,
        noise_seed: int,
        frame_ids: np.ndarray,
        uniform: bool = False,
    ) -> np.ndarray:
        """Frames (n, bands, width) uint16 from sub-ray reflectances and weights.

        reflectance: float32 (n * width * S, nodes) - sub-ray s of pixel u of frame f at row
        (f * width + u) * S + s - or (1, nodes) with uniform=True (one spectrum everywhere).
        weights: float32 (n, width, S): each sub-ray's share of the pixel's light (0 for a miss).
        """
        c = self.camera
        n, w, s = weights.shape
        if w != c.width_px:
            raise FieldError(
                "sim.sensor.SensorModel.expose", "weights", f"weights width {w} != camera width {c.width_px}"
            )
        out = np.empty((n, c.n_bands, c.width_px), dtype=np.uint16)
        if n == 0:
            return out
        _expose_kernel(
            np.ascontiguousarray(reflectance, dtype=np.float32),
            bool(uniform),
            np.ascontiguousarray(weights, dtype=np.float32),
            response.node_index,
            response.node_weight,
            (response.k_e_per_s * exposure_s).astype(np.float64),
            self.prnu,
            self.dsnu_dn,
            self.stuck_dn,
            float(c.dark_current_e_s * exposure_s),
            float(c.read_noise_e),
            float(c.gain_e_per_dn),
            float(c.black_level_dn),
            float(c.full_well_e),
            int(c.saturation_dn),
            np.uint64(noise_seed & 0xFFFFFFFFFFFFFFFF),
            np.ascontiguousarray(frame_ids, dtype=np.int64),
            QUANTILE_TABLE,
            out,
        )
        return out


def white_peak_fraction(
    rig: AsBuiltRig, illumination: Illumination, exposure_s: float, panel_reflectance: float = 0.99
) -> float:
    """Brightest band's signal at the table origin as a fraction of full well (exposure check)."""
    resp = spectral_response(rig, illumination, rig.camera.wavelength_nm)
    return float(resp.k_e_per_s.max() * exposure_s * panel_reflectance / rig.camera.full_well_e)


def auto_exposure_s(rig: AsBuiltRig, illumination: Illumination, target_fraction: float = 0.7) -> float:
    """The camera's default exposure, or (if None) the one putting a 99 % panel at `target_fraction`
    of full well in the brightest band at the table origin, rounded down to 1 us."""
    if rig.camera.default_exposure_s is not None:
        return float(rig.camera.default_exposure_s)
    per_s = white_peak_fraction(rig, illumination, 1.0)
    return max(math.floor(target_fraction / per_s * 1e6) * 1e-6, 1e-6)


# --- the numba kernel ------------------------------------------------------------------------------

_N_QUANTILE = 4096


def _quantile_table(n: int = _N_QUANTILE) -> np.ndarray:
    """Standard-normal quantiles at p = i / n (i = 0..n) for linear interpolation.

    The two infinite end points are replaced so that each outermost cell's segment has the
    tail's exact conditional mean, E[Z | Z < z_1] = -phi(z_1) n: the interpolated distribution then
    keeps the mean exactly and the variance within 1e-4, with tails reaching ~3.9 sigma
    (probability beyond: 5e-5).
    """
    q = ndtri(np.arange(n + 1) / n)
    z1 = q[1]
    cond_mean = -math.exp(-0.5 * z1 * z1) / math.sqrt(2 * math.pi) * n
    q[0] = 2.0 * cond_mean - z1
    q[n] = -q[0]
    return q


QUANTILE_TABLE = _quantile_table()


@numba.njit(cache=True, inline="always")
def splitmix64(x):
    z = x + np.uint64(0x9E3779B97F4A7C15)
    z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
    z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    return z ^ (z >> np.uint64(31))


@numba.njit(cache=True, inline="always")
def normal_from_bits(h, table):
    """A standard normal deviate from 64 random bits: inverse CDF by table (branch-free, so the
    loop vectorises). Top 12 bits pick the cell, the next 32 the position inside it."""
    i = np.int64(h >> np.uint64(52))
    t = np.float64((h >> np.uint64(20)) & np.uint64(0xFFFFFFFF)) * (1.0 / 4294967296.0)
    return table[i] + t * (table[i + 1] - table[i])


@numba.njit(cache=True)
def _noisy_row(
    out_row, band, kb, prnu_row, dsnu_row, dark_e, read2, full_well, inv_gain, black, sat_f, seed, row0, table
):
    """One band of one frame: electrons -> noisy, clipped DN (branch-free, so it vectorises)."""
    golden = np.uint64(0x9E3779B97F4A7C15)
    for u in range(band.size):
        mean_e = band[u] * kb * prnu_row[u] + dark_e
        h = splitmix64(seed ^ ((row0 + np.uint64(u)) * golden))
        e = min(mean_e + math.sqrt(mean_e + read2) * normal_from_bits(h, table), full_well)
        dn = math.floor(e * inv_gain + black + dsnu_row[u] + 0.5)
        out_row[u] = np.uint16(min(max(dn, 0.0), sat_f))


@numba.njit(parallel=True, cache=True, fastmath=False)
def _expose_kernel(
    refl,
    uniform,
    weights,
    node_index,
    node_weight,
    k_e,
    prnu,
    dsnu,
    stuck,
    dark_e,
    read_e,
    gain,
    black,
    full_well,
    sat,
    seed,
    frame_ids,
    table,
    out,
):
    n, width, n_sub = weights.shape
    n_bands = out.shape[1]
    n_nodes = refl.shape[1]
    n_k = node_index.shape[1]
    read2 = read_e * read_e
    inv_gain = 1.0 / gain
    sat_f = np.float64(sat)
    for f in numba.prange(n):
        band = np.empty(width, dtype=np.float64)
        wsum = np.zeros(width, dtype=np.float64)
        # Light reaching each pixel, per render node: sum over its sub-rays. Node-major layout
        # (nodes, width) so that the band loop below reads contiguous columns.
        acc = np.zeros((1 if uniform else n_nodes, width), dtype=np.float32)
        if uniform:
            # One spectrum everywhere: a band's value is (sum of the pixel's weights) x (SRF-weighted R).
            for u in range(width):
                for s in range(n_sub):
                    wsum[u] += weights[f, u, s]
        else:
            for u in range(width):
                base = (f * width + u) * n_sub
                for s in range(n_sub):
                    ws = weights[f, u, s]
                    if ws != 0.0:
                        for r in range(n_nodes):
                            acc[r, u] += ws * refl[base + s, r]
        fid = np.uint64(frame_ids[f])
        for b in range(n_bands):
            if uniform:
                rb = 0.0
                for k in range(n_k):
                    rb += node_weight[b, k] * refl[0, node_index[b, k]]
                for u in range(width):
                    band[u] = wsum[u] * rb
            else:
                band[:] = 0.0
                for k in range(n_k):  # SRF-weighted sum over the render nodes
                    wk = node_weight[b, k]
                    ik = node_index[b, k]
                    for u in range(width):
                        band[u] += wk * acc[ik, u]
            row0 = (fid * np.uint64(n_bands) + np.uint64(b)) * np.uint64(width)
            _noisy_row(
                out[f, b],
                band,
                k_e[b],
                prnu[b],
                dsnu[b],
                dark_e,
                read2,
                full_well,
                inv_gain,
                black,
                sat_f,
                seed,
                row0,
                table,
            )
            for u in range(width):
                if stuck[b, u] >= 0:
                    out[f, b, u] = stuck[b, u]
