"""Absorption of water held in textile fibres (the moisture bands at 730/970/1200/1450 nm).

The absorption coefficient of liquid water is tabulated at anchor wavelengths and interpolated
log-linearly (absorption spans 6 decades over 380-1720 nm, so linear interpolation of log(alpha)
keeps band shapes smooth).

Source of the table: Hale & Querry 1973, Appl. Opt. 12:555 (imaginary index k -> alpha = 4 pi k / lambda)
above 700 nm and Pope & Fry 1997, Appl. Opt. 36:8710 below; values recalled from those tables and
rounded, so treat them as +-20 % (approximate, not re-checked against the printed tables).
Band positions agree with docs/reference-data.md (water: 730, 970, 1450 nm).

Water sorbed in fibres is mostly hydrogen-bonded ("bound") water whose bands sit slightly to the red:
docs/reference-data.md lists bound water at 985 and 1460 nm against 970 and 1450 nm for liquid water, so the
liquid table is shifted by BOUND_WATER_SHIFT_NM.
"""

from __future__ import annotations

import numpy as np

# (wavelength nm, alpha of liquid water in 1/cm); sources in the module docstring.
_LIQUID_WATER_ALPHA_PER_CM = np.array(
    [
        (360.0, 0.00010),
        (400.0, 0.000066),
        (420.0, 0.000045),  # Pope & Fry minimum near 418 nm
        (450.0, 0.000092),
        (500.0, 0.00020),
        (550.0, 0.00057),
        (600.0, 0.0022),
        (650.0, 0.0034),
        (700.0, 0.0065),
        (725.0, 0.015),
        (745.0, 0.028),  # 4th-overtone-region O-H band ("730 nm" band)
        (760.0, 0.026),
        (800.0, 0.020),
        (850.0, 0.043),
        (900.0, 0.068),
        (940.0, 0.27),
        (970.0, 0.45),  # 2nd overtone O-H stretch
        (1000.0, 0.36),
        (1050.0, 0.14),
        (1100.0, 0.17),
        (1130.0, 0.35),
        (1160.0, 0.85),
        (1195.0, 1.10),  # O-H stretch + bend combination
        (1250.0, 1.05),
        (1300.0, 1.30),
        (1350.0, 3.0),
        (1380.0, 6.0),
        (1400.0, 12.0),
        (1430.0, 23.0),
        (1450.0, 29.0),  # 1st overtone O-H stretch
        (1470.0, 27.0),
        (1500.0, 21.0),
        (1550.0, 10.0),
        (1600.0, 6.7),
        (1650.0, 5.5),
        (1700.0, 8.5),
        (1750.0, 12.0),
    ]
)

BOUND_WATER_SHIFT_NM = 12.0  # docs/reference-data.md: bound water 985/1460 vs liquid 970/1450 nm
WATER_DENSITY_G_CM3 = 1.0


def liquid_water_alpha_per_cm(wavelength_nm: np.ndarray) -> np.ndarray:
    """Absorption coefficient of liquid water (1/cm) at `wavelength_nm`."""
    wl, alpha = _LIQUID_WATER_ALPHA_PER_CM.T
    return np.exp(np.interp(np.asarray(wavelength_nm, float), wl, np.log(alpha)))


def bound_water_alpha_per_cm(wavelength_nm: np.ndarray) -> np.ndarray:
    """Absorption coefficient (1/cm) of water sorbed in fibres: the liquid table red-shifted."""
    return liquid_water_alpha_per_cm(np.asarray(wavelength_nm, float) - BOUND_WATER_SHIFT_NM)


def water_volume_fraction(regain_pct: float, fibre_density_g_cm3: float) -> float:
    """Volume fraction of water in the swollen fibre for a moisture regain (mass water / mass dry fibre)."""
    v_water_per_v_fibre = regain_pct / 100.0 * fibre_density_g_cm3 / WATER_DENSITY_G_CM3
    return v_water_per_v_fibre / (1.0 + v_water_per_v_fibre)
