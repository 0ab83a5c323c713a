"""RGB camera model: spectra under an illuminant -> white-balanced sRGB, with sensor noise.

Chain: reflectance x illuminant -> CIE 1931 2-degree XYZ -> linear sRGB (IEC 61966-2-1 matrix) ->
white balance on the illuminant (von Kries scaling in the camera's linear RGB, here taken to have the
sRGB primaries: assumed, as a real camera's raw space is close to but not equal to them) -> [noise in the
linear raw signal] -> sRGB transfer curve -> 8 bit.

Colour-matching functions: the multi-lobe piecewise-Gaussian fit of Wyman, Sloan & Shirley 2013,
"Simple Analytic Approximations to the CIE XYZ Color Matching Functions", JCGT 2(2):1-11, eq. 2
(error well below the variation between observers; no tabulated data needed).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from spectralgrasp.errors import FieldError

# Wyman, Sloan & Shirley 2013, eq. 2: (weight, mu_nm, sigma_left_nm, sigma_right_nm) per lobe.
_WSS_LOBES = {
    "x": ((1.056, 599.8, 37.9, 31.0), (0.362, 442.0, 16.0, 26.7), (-0.065, 501.1, 20.4, 26.2)),
    "y": ((0.821, 568.8, 46.9, 40.5), (0.286, 530.9, 16.3, 31.1)),
    "z": ((1.217, 437.0, 11.8, 36.0), (0.681, 459.0, 26.0, 13.8)),
}
CMF_RANGE_NM = (360.0, 830.0)  # CIE tabulation range; outside it the CMFs are taken as 0

# IEC 61966-2-1 (sRGB), XYZ (D65-relative) -> linear RGB.
XYZ_TO_LINEAR_SRGB = np.array([[3.2406, -1.5372, -0.4986], [-0.9689, 1.8758, 0.0415], [0.0557, -0.2040, 1.0570]])

# CODATA 2018 exact SI constants for Planck's law.
_H_J_S, _C_M_S, _KB_J_K = 6.62607015e-34, 299792458.0, 1.380649e-23


def cie_xyz_cmf(wavelength_nm: np.ndarray) -> np.ndarray:
    """CIE 1931 2-degree colour-matching functions (n_wl, 3) from the Wyman-Sloan-Shirley fit."""
    wl = np.asarray(wavelength_nm, float)
    out = np.zeros((wl.size, 3))
    for j, key in enumerate("xyz"):
        for w, mu, s_lo, s_hi in _WSS_LOBES[key]:
            sigma = np.where(wl < mu, s_lo, s_hi)
            out[:, j] += w * np.exp(-0.5 * ((wl - mu) / sigma) ** 2)
    inside = (wl >= CMF_RANGE_NM[0]) & (wl <= CMF_RANGE_NM[1])
    return out * inside[:, None]


def halogen_spectrum(wavelength_nm: np.ndarray, temperature_k: float = 3000.0) -> np.ndarray:
    """Relative spectral radiance of a blackbody at `temperature_k` (Planck's law), peak 1 in range.

    Quartz-halogen lamps run at 2800-3400 K (docs/reference-data.md); bulb and reflector transmission are
    not modelled.
    """
    if not temperature_k > 0:
        raise FieldError(
            "world.rgb_camera.halogen_spectrum", "temperature_k", f"temperature_k must be > 0, got {temperature_k}"
        )
    lam_m = np.asarray(wavelength_nm, float) * 1e-9
    if lam_m.size == 0 or np.any(lam_m <= 0):
        raise FieldError(
            "world.rgb_camera.halogen_spectrum", "wavelength_nm", "wavelength_nm must be non-empty and positive"
        )
    radiance = lam_m**-5 / np.expm1(_H_J_S * _C_M_S / (lam_m * _KB_J_K * temperature_k))
    return radiance / radiance.max()


def _integration_weights(wl: np.ndarray) -> np.ndarray:
    """Trapezoid weights (nm) for a possibly non-uniform wavelength grid."""
    if wl.size < 2:
        raise FieldError(
            "world.rgb_camera._integration_weights", "(argument)", "need at least two wavelengths to integrate"
        )
    d = np.diff(wl)
    if np.any(d <= 0):
        raise FieldError(
            "world.rgb_camera._integration_weights", "(argument)", "wavelength_nm must be strictly increasing"
        )
    w = np.zeros_like(wl)
    w[:-1] += d / 2
    w[1:] += d / 2
    return w


def spectra_to_linear_rgb_matrix(wavelength_nm: np.ndarray, illuminant: np.ndarray) -> np.ndarray:
    """(n_wl, 3) matrix M with reflectance @ M = white-balanced linear sRGB (a perfect white -> 1,1,1)."""
    wl = np.asarray(wavelength_nm, float)
    e = np.asarray(illuminant, float)
    if wl.ndim != 1 or e.shape != wl.shape:
        raise FieldError(
            "world.rgb_camera.spectra_to_linear_rgb_matrix",
            "wavelength_nm",
            f"wavelength_nm and illuminant must be 1-D of equal length; got {wl.shape} and {e.shape}",
        )
    if wl.min() > 420.0 or wl.max() < 680.0:
        raise FieldError(
            "world.rgb_camera.spectra_to_linear_rgb_matrix",
            "(argument)",
            f"an RGB camera needs the visible range covered (at least 420-680 nm); got {wl.min():g}-{wl.max():g} nm",
        )
    m_xyz = (_integration_weights(wl) * e)[:, None] * cie_xyz_cmf(wl)  # (n_wl, 3)
    m_rgb = m_xyz @ XYZ_TO_LINEAR_SRGB.T
    white = m_rgb.sum(axis=0)  # linear RGB of a perfect white under this illuminant
    if np.any(white <= 0):
        raise FieldError(
            "world.rgb_camera.spectra_to_linear_rgb_matrix",
            "illuminant",
            "the illuminant gives no signal in some channel; cannot white balance",
        )
    return m_rgb / white


def srgb_encode(linear: np.ndarray) -> np.ndarray:
    """IEC 61966-2-1 transfer curve, input clipped to [0, 1]."""
    c = np.clip(linear, 0.0, 1.0)
    return np.where(c <= 0.0031308, 12.92 * c, 1.055 * np.power(c, 1 / 2.4) - 0.055)


def spectra_to_srgb(reflectance: np.ndarray, wavelength_nm: np.ndarray, illuminant: np.ndarray) -> np.ndarray:
    """(..., n_wl) reflectance -> (..., 3) white-balanced, gamma-encoded sRGB in [0, 1], noise-free."""
    m = spectra_to_linear_rgb_matrix(wavelength_nm, illuminant)
    r = np.asarray(reflectance, float)
    if r.shape[-1] != m.shape[0]:
        raise FieldError(
            "world.rgb_camera.spectra_to_srgb",
            "reflectance",
            f"reflectance has {r.shape[-1]} bands, wavelength_nm {m.shape[0]}",
        )
    return srgb_encode(r @ m)


@dataclass(frozen=True)
class RgbCameraConfig:
    """Noise and exposure of the RGB camera. Defaults assumed: a typical machine-vision CMOS."""

    read_noise_dn: float = 0.6  # std of read noise in linear raw DN (of full_scale_dn)
    shot_noise: bool = True
    full_scale_dn: float = 255.0  # linear raw DN at saturation
    full_well_e: float = 10000.0  # electrons at full scale (CMV4000: 13.5 ke-, docs/reference-data.md)
    exposure_gain: float = 0.8  # a perfect white reaches this fraction of full scale
    prnu_pct: float = 0.5  # photo-response non-uniformity std (CMV4000 < 1 %, docs/reference-data.md)

    def __post_init__(self) -> None:
        for name in ("read_noise_dn", "prnu_pct"):
            if getattr(self, name) < 0:
                raise FieldError("world.rgb_camera.RgbCameraConfig", "(argument)", f"{name} must be >= 0")
        for name in ("full_scale_dn", "full_well_e", "exposure_gain"):
            if not getattr(self, name) > 0:
                raise FieldError("world.rgb_camera.RgbCameraConfig", "(argument)", f"{name} must be > 0")


def render_rgb(
    reflectance_image: np.ndarray,
    wavelength_nm: np.ndarray,
    illuminant: np.ndarray,
    rng: np.random.Generator,
    config: RgbCameraConfig | None = None,
) -> np.ndarray:
    """(H, W, n_wl) reflectance -> (H, W, 3) uint8 sRGB with shot, read and PRNU noise.

    Noise is added to the linear raw signal (as in a sensor); the sRGB curve is applied afterwards.
    A perfect white gives exposure_gain of full scale, so the white point is exposure_gain.
    """
    cfg = config or RgbCameraConfig()
    img = np.asarray(reflectance_image, float)
    if img.ndim != 3:
        raise FieldError(
            "world.rgb_camera.render_rgb",
            "reflectance_image",
            f"reflectance_image must be (H, W, n_wl); got shape {img.shape}",
        )
    m = spectra_to_linear_rgb_matrix(wavelength_nm, illuminant)
    if img.shape[-1] != m.shape[0]:
        raise FieldError(
            "world.rgb_camera.render_rgb",
            "reflectance_image",
            f"reflectance_image has {img.shape[-1]} bands, wavelength_nm {m.shape[0]}",
        )
    linear = np.clip(img @ m, 0.0, None) * cfg.exposure_gain  # fraction of full scale
    if cfg.prnu_pct:
        linear = linear * (1.0 + cfg.prnu_pct / 100.0 * rng.standard_normal(linear.shape))
    electrons = np.clip(linear, 0.0, None) * cfg.full_well_e
    if cfg.shot_noise:
        electrons = rng.poisson(electrons).astype(float)
    dn = electrons / cfg.full_well_e * cfg.full_scale_dn
    dn = dn + cfg.read_noise_dn * rng.standard_normal(dn.shape)
    raw = np.clip(np.round(dn), 0.0, cfg.full_scale_dn) / cfg.full_scale_dn
    out = srgb_encode(raw / cfg.exposure_gain)  # the camera's white point is a perfect white
    return np.round(out * 255.0).astype(np.uint8)
