"""Reflectance spectra of dyed textiles (380-1720 nm), built from fibre and dye physics.

Mixing model (Kubelka-Munk, opaque layer):

* Each fibre component c of a fabric has absorption K_c = 2 (alpha_fibre + v_w alpha_water) + K_dye,c
  and scattering S_c (fibres.py). alpha_fibre holds the dry polymer's overtone bands and natural
  yellowing; v_w is the volume fraction of sorbed water from the moisture regain (water.py).
* Dyes (dyes.py) add K/S additively (single-constant KM, the basis of instrumental colour matching;
  Nobbs 1985, Rev. Prog. Coloration 15:66): K_dye,c = (K/S)_dye x S_nominal,c x dye_load. The dye amount
  is fixed by dyeing the nominal fabric to shade, so a more strongly scattering sample (fibre_density>1)
  looks lighter, as it should.
* Intimate blends: K and S are volume-weighted over components (Duncan's two-constant mixing, Duncan
  1940, Proc. Phys. Soc. 52:390), each component carrying its own dye class.
* R_inf = 1 + K/S - sqrt((K/S)^2 + 2 K/S) (KM, infinitely thick layer: several plies or a folded piece;
  thin-fabric transmission to the table is not modelled).
* Surface (Saunderson 1942, JOSA 32:727): R = f_s k1 + (1-k1)(1-k2) R_inf / (1 - k2 R_inf), k1 the
  Fresnel reflectance of the fibre index, k2 = 0.6 the internal diffuse reflectance (Saunderson's value,
  commonly 0.4-0.6), f_s = 0.5 (assumed: rough fibre surfaces send about half their front-surface
  reflection into a near-normal camera).
* Gloss (silk sheen): a spectrally flat specular term added to R (dielectric Fresnel is flat).
* Whites: optical brightener absorption (K/S, <= 420 nm) plus fluorescence as apparent reflectance gain.
* Soiling: areal (linear) mixture with a measured soil spectrum: soil sits in patches far larger than
  the fibre scattering length.

All spectra are deterministic functions of (fibre, dye, wavelengths, SampleVariation).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from spectralgrasp.errors import FieldError
from spectralgrasp.world import background, dyes, fibres, water
from spectralgrasp.world.background import background_reflectance, spectralon_reflectance
from spectralgrasp.world.fibres import default_gloss, weave_contrast

__all__ = [
    "WAVELENGTH_NM",
    "FIBRES",
    "DYES",
    "CLASS_NAMES",
    "SampleVariation",
    "Difficulty",
    "DIFFICULTY",
    "material_id",
    "reflectance",
    "sample_variation",
    "background_reflectance",
    "spectralon_reflectance",
    "weave_contrast",
    "default_gloss",
    "dye_class_of",
    "fibre_props",
]

WAVELENGTH_NM = np.arange(380.0, 1720.0 + 1e-9, 2.0)  # native grid of the library
WL_MIN_NM, WL_MAX_NM = 380.0, 1720.0

FIBRES = (
    "linen",
    "wool",
    "silk",
    "acetate",
    "polyester",
    "cotton",
    "lyocell",
    "pes_viscose_50_50",
    "acetate_viscose_10_90",
)
DYES = ("black", "white", "blue", "yellow")
CLASS_NAMES = tuple(f"{f}/{d}" for f in FIBRES for d in DYES)

SAUNDERSON_K2 = 0.6  # Saunderson 1942
SURFACE_FRACTION_SEEN = 0.5  # assumed, see module docstring


@dataclass(frozen=True)
class SampleVariation:
    """One physical sample (one piece of cloth). Defaults = the nominal sample."""

    dye_load: float = 1.0  # multiplier on dye (and brightener) concentration
    fibre_density: float = 1.0  # multiplier on scattering S
    moisture_regain_pct: float | None = None  # None = fibre's ASTM D1909 value (x moisture_scale)
    moisture_scale: float = 1.0  # multiplier on the ASTM regain (used when moisture_regain_pct is None)
    soiling: float = 0.0  # 0..1 areal fraction covered by grey-brown soil
    gloss: float | None = None  # absolute flat specular term; None = fibre default x gloss_scale
    gloss_scale: float = 1.0
    nir_edge_shift_nm: float = 0.0  # shift of the dye's NIR transmission edge (recipe within a class)
    dye_class: str | None = None  # override the fibre's dye class ("carbon_black": black only)

    def __post_init__(self) -> None:
        for name in ("dye_load", "moisture_scale", "gloss_scale"):
            if not getattr(self, name) >= 0.0:
                raise FieldError(
                    "world.materials.SampleVariation", "self", f"{name} must be >= 0, got {getattr(self, name)}"
                )
        if not self.fibre_density > 0.0:
            raise FieldError(
                "world.materials.SampleVariation",
                "fibre_density",
                f"fibre_density must be > 0, got {self.fibre_density}",
            )
        if not 0.0 <= self.soiling <= 1.0:
            raise FieldError(
                "world.materials.SampleVariation", "soiling", f"soiling must be in [0, 1], got {self.soiling}"
            )
        if self.moisture_regain_pct is not None and not self.moisture_regain_pct >= 0.0:
            raise FieldError(
                "world.materials.SampleVariation", "moisture_regain_pct", "moisture_regain_pct must be >= 0"
            )
        if self.gloss is not None and not 0.0 <= self.gloss <= 1.0:
            raise FieldError("world.materials.SampleVariation", "gloss", "gloss must be in [0, 1]")
        valid = (*dyes.DYE_CLASSES, dyes.CARBON_BLACK)
        if self.dye_class is not None and self.dye_class not in valid:
            raise FieldError(
                "world.materials.SampleVariation",
                "dye_class",
                f"unknown dye_class {self.dye_class!r}; choose one of {list(valid)}",
            )


@dataclass(frozen=True)
class Difficulty:
    """Spread of SampleVariation across physical samples. Log-std = std of the natural log of a
    multiplier. All values assumed (reasons in DIFFICULTY); none is tuned to any result."""

    dye_load_log_std: float
    fibre_density_log_std: float
    moisture_log_std: float
    soiling_probability: float  # chance that a sample is soiled at all
    soiling_max: float  # soiled samples: fraction uniform in [0, soiling_max]
    gloss_log_std: float
    nir_edge_std_nm: float
    carbon_black_probability: float = 0.0  # chance a sample's black is a carbon-black pigment


DIFFICULTY: dict[str, Difficulty] = {
    # near-identical samples: lab swatches from one dye lot, conditioned together
    "easy": Difficulty(0.03, 0.03, 0.03, 0.0, 0.0, 0.1, 2.0),
    # assumed: dye strength +-15 % between lots/recipes (shade tolerance within a lot is ~5 %);
    # scattering +-10 % from yarn/construction/finish; regain +-15 % over 45-65 % RH workshop air
    # (docs/reference-data.md: trade vs equilibrium regain differ by up to 40 %); 20 % of waste pieces
    # soiled up to 15 % cover; gloss varies x/1.6 with drape and finish; NIR edge +-10 nm between black
    # recipes of one class. Carbon-black pigment not drawn (variant option only).
    "realistic": Difficulty(0.15, 0.10, 0.15, 0.2, 0.15, 0.5, 10.0),
}


def _check_names(fibre: str, dye: str) -> None:
    if fibre not in FIBRES:
        raise FieldError(
            "world.materials._check_names", "fibre", f"unknown fibre {fibre!r}; choose one of {list(FIBRES)}"
        )
    if dye not in DYES:
        raise FieldError("world.materials._check_names", "dye", f"unknown dye {dye!r}; choose one of {list(DYES)}")


def material_id(fibre: str, dye: str) -> int:
    """Stable index of (fibre, dye) into CLASS_NAMES."""
    _check_names(fibre, dye)
    return FIBRES.index(fibre) * len(DYES) + DYES.index(dye)


def fibre_props(fibre: str) -> tuple[tuple[fibres.FibreProps, float], ...]:
    """Physical properties of `fibre`'s components with their volume fractions (blends: several)."""
    _check_names(fibre, DYES[0])
    return fibres.volume_fractions(fibre)


def dye_class_of(fibre: str) -> tuple[str, ...]:
    """Default dye class of each component of `fibre` (cellulose: reactive, wool: metal-complex,
    silk: acid, acetate/PET: disperse)."""
    return tuple(p.dye_class for p, _ in fibre_props(fibre))


def _as_wavelengths(wavelength_nm: np.ndarray) -> np.ndarray:
    wl = np.asarray(wavelength_nm, dtype=float)
    if wl.ndim != 1 or wl.size == 0 or not np.all(np.isfinite(wl)):
        raise FieldError(
            "world.materials._as_wavelengths",
            "wavelength_nm",
            "wavelength_nm must be a non-empty 1-D array of finite values",
        )
    if wl.min() < WL_MIN_NM or wl.max() > WL_MAX_NM:
        raise FieldError(
            "world.materials._as_wavelengths",
            "(argument)",
            f"the material library covers {WL_MIN_NM:g}-{WL_MAX_NM:g} nm; got {wl.min():g}-{wl.max():g} nm",
        )
    return wl


@dataclass(frozen=True)
class _Component:
    phi: float  # volume fraction
    k_fibre: np.ndarray  # 2 alpha_fibre (1/cm)
    k_water_per_vw: np.ndarray  # 2 alpha_water (1/cm), times water volume fraction later
    s_nominal: float
    density_g_cm3: float
    regain_pct: float
    k1: float
    dye_class: str


@functools.lru_cache(maxsize=64)
def _components(fibre: str, wl_key: bytes) -> tuple[_Component, ...]:
    wl = np.frombuffer(wl_key, dtype=float)
    aw = 2.0 * water.bound_water_alpha_per_cm(wl)
    return tuple(
        _Component(
            phi,
            2.0 * fibres.intrinsic_alpha_per_cm(p, wl),
            aw,
            fibres.scattering_per_cm(p),
            p.density_g_cm3,
            p.moisture_regain_pct,
            fibres.fresnel_normal(p.refractive_index),
            p.dye_class,
        )
        for p, phi in fibres.volume_fractions(fibre)
    )


@functools.lru_cache(maxsize=256)
def _dye_ks(dye: str, dye_class: str, wl_key: bytes, edge_shift_nm: float) -> np.ndarray:
    return dyes.dye_ks(dye, dye_class, np.frombuffer(wl_key, dtype=float), edge_shift_nm)


@functools.lru_cache(maxsize=64)
def _additive_terms(wl_key: bytes) -> tuple[np.ndarray, np.ndarray]:
    wl = np.frombuffer(wl_key, dtype=float)
    return dyes.brightener_gain(wl), background.soil_reflectance(wl)


def reflectance(
    fibre: str, dye: str, wavelength_nm: np.ndarray, variation: SampleVariation | None = None
) -> np.ndarray:
    """Reflectance factor (n_wl,) float64 in [0, 1] of `fibre` dyed `dye` (model: module docstring)."""
    _check_names(fibre, dye)
    wl = _as_wavelengths(wavelength_nm)
    v = variation or SampleVariation()
    key = np.ascontiguousarray(wl).tobytes()
    comps = _components(fibre, key)
    nominal_regain = fibres.nominal_regain_pct(fibre)
    regain_scale = (
        v.moisture_regain_pct / nominal_regain
        if v.moisture_regain_pct is not None and nominal_regain > 0
        else v.moisture_scale
    )
    # A carbon-black override only concerns blacks; other colours keep their fibre's dye class.
    override = v.dye_class if (v.dye_class != dyes.CARBON_BLACK or dye == "black") else None

    k_mix = np.zeros_like(wl)
    s_mix = 0.0
    k1 = 0.0
    for c in comps:
        vw = water.water_volume_fraction(c.regain_pct * regain_scale, c.density_g_cm3)
        k = c.k_fibre + vw * c.k_water_per_vw
        ks_dye = _dye_ks(dye, override or c.dye_class, key, float(v.nir_edge_shift_nm))
        k = k + ks_dye * (c.s_nominal * v.dye_load)
        k_mix += c.phi * k
        s_mix += c.phi * c.s_nominal * v.fibre_density
        k1 += c.phi * c.k1

    ks = k_mix / s_mix
    r_inf = 1.0 + ks - np.sqrt(ks * (ks + 2.0))
    r = SURFACE_FRACTION_SEEN * k1 + (1 - k1) * (1 - SAUNDERSON_K2) * r_inf / (1 - SAUNDERSON_K2 * r_inf)
    gain, soil = _additive_terms(key)
    if dye == "white":
        r = r + v.dye_load * gain
    r = r + (v.gloss if v.gloss is not None else default_gloss(fibre) * v.gloss_scale)
    if v.soiling:
        r = (1.0 - v.soiling) * r + v.soiling * soil
    return np.clip(r, 0.0, 1.0)


def sample_variation(rng: np.random.Generator, difficulty: str | Difficulty = "realistic") -> SampleVariation:
    """Draw one physical sample's variation. Always draws the same count of numbers (reproducible)."""
    if isinstance(difficulty, str):
        if difficulty not in DIFFICULTY:
            raise FieldError(
                "world.materials.sample_variation",
                "difficulty",
                f"unknown difficulty {difficulty!r}; choose one of {list(DIFFICULTY)}",
            )
        difficulty = DIFFICULTY[difficulty]
    d = difficulty
    z = rng.standard_normal(5)
    u = rng.random(3)
    return SampleVariation(
        dye_load=float(np.exp(d.dye_load_log_std * z[0])),
        fibre_density=float(np.exp(d.fibre_density_log_std * z[1])),
        moisture_scale=float(np.exp(d.moisture_log_std * z[2])),
        gloss_scale=float(np.exp(d.gloss_log_std * z[3])),
        nir_edge_shift_nm=float(d.nir_edge_std_nm * z[4]),
        soiling=float(u[1] * d.soiling_max) if u[0] < d.soiling_probability else 0.0,
        dye_class=dyes.CARBON_BLACK if u[2] < d.carbon_black_probability else None,
    )
