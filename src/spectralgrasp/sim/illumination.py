"""Halogen illumination of the table: Planck spectrum x smooth spatial falloff.

Spectrum: a quartz-halogen lamp is close to a grey body at its filament temperature
(docs/reference-data.md: 2800-3400 K, Planck curve, peak near 0.9-1 um, weak blue). The default is
3000 K. Two lamps at 45 deg incidence on either side of the slit (docs/reference-data.md: "two lamps at
45 deg is a common rig"; placed here at -x and +x, beyond the two ends of the slit - assumed,
a placement at -y/+y would be as plausible) give the spatial falloff: irradiance = sum over lamps of
beam(off-axis angle) x cos(incidence) / r^2 (inverse-square law + Lambert's cosine law), with a
reflector beam profile cos^m of the angle off the lamp's aim (assumed m = 2: a broad flood).

Lamps are placed in the TABLE frame (they stand on the table, so moving the table with respect to the
camera, as the resolution experiment does, does not move the light on the scene).

Absolute level: `center_irradiance_w_m2` is the total (all wavelengths) irradiance both lamps give at
the table-frame origin. Assumed 1500 W/m^2 (two ~300 W halogen floods at 0.5 m); it is the
operator's choice that, with the VNIR preset's default 2 ms exposure, puts a 99 % white panel at
~70 % of full scale in the brightest band (see sensor.white_peak_fraction) - set like lamp wattage
and distance on a real rig, not tuned to any result.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np

# CODATA exact constants.
H_PLANCK = 6.62607015e-34  # J s
C_LIGHT = 2.99792458e8  # m / s
K_BOLTZMANN = 1.380649e-23  # J / K
SIGMA_SB = 5.670374419e-8  # W m^-2 K^-4


def planck_radiance_w_m2_sr_nm(wavelength_nm: np.ndarray, temperature_k: float) -> np.ndarray:
    """Spectral radiance of a black body, W m^-2 sr^-1 nm^-1 (Planck's law)."""
    lam = np.asarray(wavelength_nm, dtype=np.float64) * 1e-9
    x = H_PLANCK * C_LIGHT / (lam * K_BOLTZMANN * temperature_k)
    b_per_m = 2.0 * H_PLANCK * C_LIGHT**2 / lam**5 / np.expm1(x)
    return b_per_m * 1e-9


@dataclass(frozen=True)
class Lamp:
    position_mm: tuple[float, float, float]  # table frame
    aim_mm: tuple[float, float, float] = (0.0, 0.0, 0.0)
    beam_exponent: int = 2  # cos^m beam profile off the aim (assumed broad flood reflector)


def _two_lamps(distance_mm: float = 500.0, incidence_deg: float = 45.0) -> tuple[Lamp, Lamp]:
    s, c = math.sin(math.radians(incidence_deg)), math.cos(math.radians(incidence_deg))
    return (Lamp((-distance_mm * s, 0.0, distance_mm * c)), Lamp((distance_mm * s, 0.0, distance_mm * c)))


@dataclass(frozen=True)
class Illumination:
    temperature_k: float = 3000.0
    lamps: tuple[Lamp, ...] = _two_lamps()
    center_irradiance_w_m2: float = 1500.0

    def spectral_irradiance_w_m2_nm(self, wavelength_nm: np.ndarray) -> np.ndarray:
        """Spectral irradiance at the table-frame origin, W m^-2 nm^-1.

        The Planck shape normalised so that its integral over all wavelengths is the total
        irradiance: E(lambda) = E_total x pi B(lambda, T) / (sigma T^4).
        """
        b = planck_radiance_w_m2_sr_nm(wavelength_nm, self.temperature_k)
        return self.center_irradiance_w_m2 * math.pi * b / (SIGMA_SB * self.temperature_k**4)

    def _lamp_array(self) -> np.ndarray:
        rows = []
        for lamp in self.lamps:
            aim = np.subtract(lamp.aim_mm, lamp.position_mm)
            rows.append([*lamp.position_mm, *(aim / np.linalg.norm(aim)), lamp.beam_exponent])
        return np.array(rows, dtype=np.float64).reshape(-1, 7)

    def relative_irradiance(self, x_mm: np.ndarray, y_mm: np.ndarray) -> np.ndarray:
        """Irradiance at table points relative to the origin's (1 at x = y = 0), float32."""
        x, y = (np.ascontiguousarray(a, dtype=np.float64) for a in np.broadcast_arrays(x_mm, y_mm))
        lamps = self._lamp_array()
        ref = np.empty(1)
        _irradiance_kernel(np.zeros(1), np.zeros(1), lamps, 1.0, ref)
        out = np.empty(x.size)
        _irradiance_kernel(x.ravel(), y.ravel(), lamps, 1.0 / ref[0], out)
        return out.reshape(x.shape).astype(np.float32)


@numba.njit(parallel=True, cache=True)
def _irradiance_kernel(x, y, lamps, scale, out):
    """Sum over lamps of beam(off-axis) x cos(incidence) / r^2 at table points (table normal +z)."""
    for i in numba.prange(x.size):
        total = 0.0
        for k in range(lamps.shape[0]):
            dx, dy, dz = lamps[k, 0] - x[i], lamps[k, 1] - y[i], lamps[k, 2]  # point -> lamp
            r2 = dx * dx + dy * dy + dz * dz
            r = math.sqrt(r2)
            cos_inc = max(dz / r, 0.0)
            cos_off = max(-(dx * lamps[k, 3] + dy * lamps[k, 4] + dz * lamps[k, 5]) / r, 0.0)
            beam = 1.0
            for _ in range(int(lamps[k, 6])):  # cos^m with integer m (pow() would dominate the cost)
                beam *= cos_off
            total += beam * cos_inc / r2
        out[i] = total * scale
