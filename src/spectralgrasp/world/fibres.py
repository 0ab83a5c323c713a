"""Undyed textile fibres: physical constants, intrinsic near-infrared absorption and scattering.

Everything here is per unit volume of (dry) fibre, in the Kubelka-Munk (KM) picture used by
`materials.py`: K = 2 * alpha (diffuse light travels on average twice the layer thickness per unit depth,
the standard KM relation, e.g. Kortuem, *Reflectance Spectroscopy*, 1969) and S from the fibre-air
interfaces.

Sources (abbreviations used in the comments):
  M&H   Morton & Hearle, *Physical Properties of Textile Fibres*, 4th ed. 2008 (densities, refractive
        indices, diameters; values recalled, rounded).
  RD    docs/reference-data.md (band positions after Workman & Weyer 2012; ASTM D1909 regain).
  W&W   Workman & Weyer, *Practical Guide and Spectral Atlas for Interpretive NIR Spectroscopy*, 2012.
  assumed: <reason>  -- a number chosen by us; its reason follows.

Band strengths are assumed throughout: NIR overtone intensity falls roughly tenfold per overtone order
(W&W, ch. 1), anchored to alpha ~ 0.5-1 /cm for the C-H 2nd overtone of bulk polymers (assumed: order of
magnitude of NIR absorbance of 1 cm polymer slabs).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class AbsorptionBand:
    """A Gaussian absorption band (in wavelength) of the dry fibre."""

    centre_nm: float
    sigma_nm: float
    alpha_per_cm: float  # peak absorption coefficient


@dataclass(frozen=True)
class FibreProps:
    """One pure fibre. Blends are in BLENDS."""

    name: str
    chemistry: str  # key into BANDS: "cellulose", "protein", "pet", "acetate"
    density_g_cm3: float
    refractive_index: float  # mean of the two birefringent indices
    diameter_um: float
    moisture_regain_pct: float  # ASTM D1909 commercial value
    dye_class: str  # default dye class for this fibre (see dyes.py)
    yellowing_alpha_400nm_per_cm: float  # natural blue absorption of the prepared fibre at 400 nm
    yellowing_decay_nm: float  # e-folding length of that absorption towards the red
    default_gloss: float  # flat specular reflectance added at the nominal geometry
    weave_contrast: float  # relative texture modulation a typical fabric shows (for scenes)


# fmt: off
FIBRE_PROPS: dict[str, FibreProps] = {
    # density, n: M&H. diameter: M&H typical. regain: RD (ASTM D1909).
    # yellowing: assumed -- bleached cotton near neutral, flax keeps ~2-3 % lignin (greyish-beige),
    #   wool yellow from tryptophan photo-products, degummed silk faintly cream, synthetics clear in VIS.
    # gloss: assumed -- triangular smooth silk filaments give the strongest sheen (the "silk sheen" of
    #   docs/reference-data.md); filament acetate (lining fabric) and PET less; staple fibres ~0.
    # weave_contrast: assumed -- slubby coarse linen yarns > fuzzy wool > cotton > smooth filaments.
    "linen": FibreProps("linen", "cellulose", 1.50, 1.56, 20.0, 12.0, "reactive",
                        8.0, 80.0, 0.0, 0.12),
    "cotton": FibreProps("cotton", "cellulose", 1.52, 1.55, 16.0, 8.5, "reactive",
                         2.0, 50.0, 0.0, 0.08),
    "viscose": FibreProps("viscose", "cellulose", 1.51, 1.53, 14.0, 11.0, "reactive",
                          1.5, 50.0, 0.005, 0.06),
    # lyocell regain 11.5 is marked unverified in RD.
    "lyocell": FibreProps("lyocell", "cellulose", 1.52, 1.54, 12.0, 11.5, "reactive",
                          1.5, 50.0, 0.005, 0.06),
    "wool": FibreProps("wool", "protein", 1.31, 1.55, 22.0, 13.6, "metal_complex",
                       15.0, 60.0, 0.0, 0.10),
    "silk": FibreProps("silk", "protein", 1.34, 1.56, 11.0, 11.0, "acid",
                       6.0, 50.0, 0.04, 0.05),
    # acetate regain: RD gives 6.0-6.5, midpoint taken.
    "acetate": FibreProps("acetate", "acetate", 1.32, 1.47, 18.0, 6.25, "disperse",
                          0.5, 30.0, 0.02, 0.04),
    "polyester": FibreProps("polyester", "pet", 1.38, 1.63, 14.0, 0.4, "disperse",
                            0.5, 30.0, 0.01, 0.05),
}

# Intimate blends: (component fibre, mass fraction). Each component keeps its own dye class
# (union dyeing: disperse for the PES/acetate part, reactive for the viscose part).
BLENDS: dict[str, tuple[tuple[str, float], ...]] = {
    "pes_viscose_50_50": (("polyester", 0.5), ("viscose", 0.5)),
    "acetate_viscose_10_90": (("acetate", 0.1), ("viscose", 0.9)),
}

# Intrinsic NIR bands of the dry polymer. Positions: RD (W&W, Schwanninger 2011); strengths and
# widths assumed (see module docstring; FWHM 50-100 nm is typical of NIR overtone bands, W&W).
BANDS: dict[str, tuple[AbsorptionBand, ...]] = {
    "cellulose": (
        AbsorptionBand(920.0, 25.0, 0.06),   # C-H 3rd overtone, RD 910-930 (unverified in RD)
        AbsorptionBand(1200.0, 30.0, 0.6),   # C-H 2nd overtone, RD
        AbsorptionBand(1490.0, 45.0, 8.0),   # O-H 1st overtone, RD; ~3 OH per glucose unit
        AbsorptionBand(1780.0, 40.0, 6.0),   # C-H 1st overtone, RD (its wing reaches 1700 nm)
    ),
    "protein": (
        AbsorptionBand(920.0, 25.0, 0.05),   # C-H 3rd overtone, RD (unverified in RD)
        AbsorptionBand(1200.0, 30.0, 0.5),   # C-H 2nd overtone (general C-H, W&W)
        AbsorptionBand(1515.0, 40.0, 7.0),   # N-H 1st overtone, RD 1510-1520
        AbsorptionBand(1685.0, 30.0, 5.0),   # protein band, RD 1685
    ),
    "pet": (
        AbsorptionBand(875.0, 15.0, 0.08),   # aromatic C-H 3rd overtone ~ 3/4 of 1140 nm (assumed:
                                             # overtone position scaling)
        AbsorptionBand(1140.0, 20.0, 0.8),   # aromatic C-H 2nd overtone, RD
        AbsorptionBand(1660.0, 20.0, 8.0),   # aromatic C-H 1st overtone, RD
        AbsorptionBand(1720.0, 25.0, 6.0),   # CH2 C-H 1st overtone, RD
    ),
    "acetate": (
        AbsorptionBand(920.0, 25.0, 0.06),   # C-H 3rd overtone, RD (unverified in RD)
        AbsorptionBand(1195.0, 30.0, 0.8),   # C-H 2nd overtone incl. acetyl CH3 (assumed position)
        AbsorptionBand(1490.0, 45.0, 1.6),   # O-H 1st overtone: cellulose value x 0.2 -- diacetate
                                             # (degree of substitution ~2.4) keeps ~0.6 of 3 OH
        AbsorptionBand(1695.0, 30.0, 5.0),   # acetyl CH3 1st overtone (assumed; RD: unverified)
    ),
}
# fmt: on

# assumed: residual flat absorption (impurities, finishes) so that white fibres stay below ~0.9 in NIR.
BASELINE_ALPHA_PER_CM = 0.1

# assumed: fraction of the diffuse interface reflection that redirects KM flux backwards.
_BACKSCATTER_FRACTION = 0.5


def fresnel_normal(n: float) -> float:
    """Normal-incidence Fresnel reflectance of a dielectric of index n in air ((n-1)/(n+1))^2."""
    return ((n - 1.0) / (n + 1.0)) ** 2


def diffuse_interface_reflectance(n: float) -> float:
    """Fresnel reflectance for diffuse incidence, approximated as 2.3 x the normal value.

    The factor reproduces Judd's (1942, J. Res. NBS 29:329) external diffuse value 0.092 at n = 1.5
    (0.04 x 2.3); adequate over n = 1.45-1.65.
    """
    return 2.3 * fresnel_normal(n)


def scattering_per_cm(props: FibreProps) -> float:
    """KM scattering coefficient S (1/cm of fibre): interface area per volume 4/d of cylinders times
    the diffuse interface reflectance times the back-scatter fraction.

    Spectrally flat: fibre diameters (10-25 um) are far above the wavelength (geometric optics).
    """
    d_cm = props.diameter_um * 1e-4
    return 4.0 / d_cm * diffuse_interface_reflectance(props.refractive_index) * _BACKSCATTER_FRACTION


def intrinsic_alpha_per_cm(props: FibreProps, wavelength_nm: np.ndarray) -> np.ndarray:
    """Absorption coefficient (1/cm) of the dry, undyed, prepared fibre."""
    wl = np.asarray(wavelength_nm, float)
    alpha = np.full(wl.shape, BASELINE_ALPHA_PER_CM)
    alpha += props.yellowing_alpha_400nm_per_cm * np.exp(-(wl - 400.0) / props.yellowing_decay_nm)
    for b in BANDS[props.chemistry]:
        alpha += b.alpha_per_cm * np.exp(-0.5 * ((wl - b.centre_nm) / b.sigma_nm) ** 2)
    return alpha


def components(fibre: str) -> tuple[tuple[str, float], ...]:
    """(pure fibre, mass fraction) pairs making up `fibre` (a pure fibre is its own single component)."""
    if fibre in BLENDS:
        return BLENDS[fibre]
    return ((fibre, 1.0),)


def volume_fractions(fibre: str) -> tuple[tuple[FibreProps, float], ...]:
    """Components of `fibre` with their volume fractions (mass fraction / density, normalised)."""
    comps = [(FIBRE_PROPS[name], m) for name, m in components(fibre)]
    vols = np.array([m / p.density_g_cm3 for p, m in comps])
    vols /= vols.sum()
    return tuple((p, float(v)) for (p, _), v in zip(comps, vols))


def weave_contrast(fibre: str) -> float:
    """Relative amplitude of weave/yarn texture for a typical fabric of `fibre` (0..1, for scenes)."""
    return float(sum(p.weave_contrast * v for p, v in volume_fractions(fibre)))


def default_gloss(fibre: str) -> float:
    """Flat specular reflectance added at the nominal viewing geometry (silk highest)."""
    return float(sum(p.default_gloss * v for p, v in volume_fractions(fibre)))


def nominal_regain_pct(fibre: str) -> float:
    """ASTM D1909 moisture regain of `fibre`; mass-weighted for blends."""
    return float(sum(FIBRE_PROPS[n].moisture_regain_pct * m for n, m in components(fibre)))
