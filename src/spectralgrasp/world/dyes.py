"""Dye classes and colours in Kubelka-Munk units (K/S per unit dye load on the nominal fabric).

A dyer dyes to a target *shade*, not to a fixed % on weight of fibre, so each colour is specified by the
K/S it reaches at its absorption maximum on the nominal fabric (SHADE_KS_AT_PEAK); the class sets where
its chromophores absorb and where it turns transparent in the near infrared (its NIR edge).

Band shapes: electronic absorption bands of dyes are close to Gaussian in wavenumber (energy), with
FWHM of a few thousand 1/cm (Christie, *Colour Chemistry*, 2nd ed. 2015, ch. 2). Dye names and their
absorption maxima are recalled Colour Index / literature values (marked "recalled").

NIR edge: organic dyes have no electronic absorption beyond their longest-wavelength band, so dyed
fibres regain the undyed fibre's NIR reflectance past an edge. docs/reference-data.md gives ~750-800 nm
for "many organic blacks" (unverified) and asks for a per-class parameter; the per-class values below
are assumed, placed by the chromophore sizes of each class (small disperse molecules absorb bluest,
broad 1:2 metal complexes and vat/sulphur blacks reach furthest).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from spectralgrasp.errors import FieldError


@dataclass(frozen=True)
class DyeClass:
    name: str
    nir_edge_nm: float  # where a full black of this class has fallen to K/S = 1 (turns transparent)
    edge_width_nm: float  # logistic width of the absorption fall
    blue_peak_nm: float
    yellow_peak_nm: float
    band_fwhm_per_cm: float  # wavenumber FWHM of one chromophore band
    note: str


# fmt: off
DYE_CLASSES: dict[str, DyeClass] = {
    "reactive": DyeClass("reactive", 750.0, 20.0, 592.0, 419.0, 4500.0,
                         "cellulose; blue: Reactive Blue 19 ~592 nm, yellow: Reactive Yellow 145 "
                         "~419 nm, black: Reactive Black 5 (~597 nm) shaded with orange/yellow "
                         "(recalled); edge assumed"),
    "acid": DyeClass("acid", 770.0, 20.0, 600.0, 427.0, 4500.0,
                     "silk/wool; Acid Blue 25 ~600 nm, Acid Yellow 23 ~427 nm, black: Acid Black 1 "
                     "~618 nm (recalled); edge assumed"),
    "metal_complex": DyeClass("metal_complex", 800.0, 30.0, 595.0, 430.0, 6000.0,
                              "wool; 1:2 Cr/Co complexes (e.g. Acid Black 194): broader bands "
                              "(assumed FWHM) reaching further red; edge assumed"),
    "disperse": DyeClass("disperse", 730.0, 20.0, 610.0, 435.0, 4000.0,
                         "acetate/PET; small molecules, Disperse Blue 56 ~610 nm, Disperse Yellow "
                         "54 ~435 nm (recalled); black = navy+orange+yellow mixture; edge assumed"),
    "vat": DyeClass("vat", 850.0, 35.0, 610.0, 430.0, 5000.0,
                    "cellulose option (not a default); large fused-ring chromophores; edge assumed"),
    "sulphur": DyeClass("sulphur", 900.0, 50.0, 620.0, 430.0, 6000.0,
                        "cellulose option (not a default); Sulphur Black 1 absorbs far into the red; "
                        "edge assumed"),
}
# fmt: on

CARBON_BLACK = "carbon_black"  # pigment (dope-dyed / pigment-printed): black only, no NIR edge

# assumed: "jet black" K/S 30 gives body reflectance R_inf ~1.6 %; with the surface term this lands
# at 2-5 % (docs/reference-data.md "black ~ 2-5 %", unverified). Blue/yellow: medium-deep shades.
SHADE_KS_AT_PEAK = {"black": 30.0, "blue": 8.0, "yellow": 6.0}

# assumed: hue of mixed blacks = navy main dye + orange + yellow shading dyes; the plateau dips to
# 0.75 of its maximum between bands (blacks are never perfectly neutral).
_BLACK_ORANGE_NM = 490.0
_BLACK_MIX = (0.5, 0.25, 0.25)  # navy, orange, yellow weights
_BLACK_PLATEAU_FLOOR = 0.75

# Carbon black: absorption Angstrom exponent ~1 (Bond & Bergstrom 2006, Aerosol Sci. Tech. 40:27).
CARBON_ANGSTROM_EXPONENT = 1.0

# Optical brightener (stilbene type): absorption max ~350 nm, absorbs <= 420 nm, emits 430-480 nm
# (docs/reference-data.md). Peak K/S, band width and fluorescence gain assumed. The gain is an *apparent*
# reflectance under the cell's halogen lamps (weak UV); under D65 it would be several times larger.
OBA_PEAK_NM = 350.0
OBA_FWHM_PER_CM = 4000.0
OBA_KS_AT_PEAK = 1.0
OBA_EMISSION_PEAK_NM = 445.0
OBA_EMISSION_SIGMA_NM = 18.0
OBA_FLUORESCENCE_GAIN = 0.05


# assumed: dye bands are skewed -- a steep low-energy (red) edge, the vibronic progression on the
# high-energy side (Christie 2015, ch. 2) -- so the red half-width is this fraction of the blue one.
BAND_RED_SIDE_RATIO = 0.6


def wavenumber_band(wavelength_nm: np.ndarray, peak_nm: float, fwhm_per_cm: float) -> np.ndarray:
    """Skewed Gaussian absorption band in wavenumber, peak 1 at `peak_nm`.

    `fwhm_per_cm` sets the high-energy half; the red half is BAND_RED_SIDE_RATIO as wide.
    """
    nu = 1e7 / np.asarray(wavelength_nm, float)
    nu0 = 1e7 / peak_nm
    sigma = fwhm_per_cm / 2.3548 * np.where(nu < nu0, BAND_RED_SIDE_RATIO, 1.0)
    return np.exp(-0.5 * ((nu - nu0) / sigma) ** 2)


def nir_edge(wavelength_nm: np.ndarray, edge_nm: float, width_nm: float) -> np.ndarray:
    """1 below the edge, 0 beyond it: logistic fall of an organic dye's absorption.

    `edge_nm` is where the *black* shade (K/S 30 at the plateau) has fallen to K/S = 1, i.e. where a
    black fabric visibly turns transparent; the logistic centre therefore lies width x ln(29) bluer.
    """
    centre_nm = edge_nm - width_nm * np.log(SHADE_KS_AT_PEAK["black"] - 1.0)
    return 1.0 / (1.0 + np.exp((np.asarray(wavelength_nm, float) - centre_nm) / width_nm))


def dye_ks(dye: str, dye_class: str, wavelength_nm: np.ndarray, edge_shift_nm: float = 0.0) -> np.ndarray:
    """K/S added by `dye` of `dye_class` at unit dye load on the nominal fabric ("white": brightener)."""
    wl = np.asarray(wavelength_nm, float)
    if dye == "white":
        return OBA_KS_AT_PEAK * wavenumber_band(wl, OBA_PEAK_NM, OBA_FWHM_PER_CM)
    if dye_class == CARBON_BLACK:
        if dye != "black":
            raise FieldError(
                "world.dyes.dye_ks", "dye", "carbon_black is a black pigment; it applies to dye 'black' only"
            )
        return SHADE_KS_AT_PEAK["black"] * (550.0 / wl) ** CARBON_ANGSTROM_EXPONENT
    cls = DYE_CLASSES[dye_class]
    edge = nir_edge(wl, cls.nir_edge_nm + edge_shift_nm, cls.edge_width_nm)
    if dye == "black":
        peaks = (cls.blue_peak_nm, _BLACK_ORANGE_NM, cls.yellow_peak_nm)
        mix = sum(w * wavenumber_band(wl, p, cls.band_fwhm_per_cm) for w, p in zip(_BLACK_MIX, peaks))
        plateau = _BLACK_PLATEAU_FLOOR + (1.0 - _BLACK_PLATEAU_FLOOR) * mix / max(_BLACK_MIX)
        return SHADE_KS_AT_PEAK["black"] * np.minimum(plateau, 1.0) * edge
    peak = cls.blue_peak_nm if dye == "blue" else cls.yellow_peak_nm
    return SHADE_KS_AT_PEAK[dye] * wavenumber_band(wl, peak, cls.band_fwhm_per_cm) * edge


def brightener_gain(wavelength_nm: np.ndarray) -> np.ndarray:
    """Apparent reflectance added by brightener fluorescence (430-480 nm), at unit load."""
    wl = np.asarray(wavelength_nm, float)
    return OBA_FLUORESCENCE_GAIN * np.exp(-0.5 * ((wl - OBA_EMISSION_PEAK_NM) / OBA_EMISSION_SIGMA_NM) ** 2)
