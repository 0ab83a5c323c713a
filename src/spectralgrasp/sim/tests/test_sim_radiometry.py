"""Illumination and sensor: Planck lamps, QE, SRF, noise, quantisation, saturation."""

import dataclasses
import math

import numpy as np
import pytest

from spectralgrasp.devices.sim_prism import SimulatedPrism
from spectralgrasp.sim import sensor
from spectralgrasp.sim.illumination import Illumination, planck_radiance_w_m2_sr_nm
from spectralgrasp.sim.rig import QUICK, VNIR, AsBuiltRig
from spectralgrasp.sim.targets import FlatPanel


def test_planck_peak_follows_wien():
    wl = np.linspace(300, 3000, 27001)
    for t in (2800.0, 3000.0, 3400.0):
        peak = wl[np.argmax(planck_radiance_w_m2_sr_nm(wl, t))]
        assert peak == pytest.approx(2.897771955e6 / t, abs=0.2)  # Wien: b / T, b in nm K


def test_lamp_falloff_is_smooth_and_peaks_near_the_centre():
    ill = Illumination()
    assert ill.relative_irradiance(np.array([0.0]), np.array([0.0]))[0] == pytest.approx(1.0)
    y = np.linspace(-250, 260, 200)
    e = ill.relative_irradiance(np.zeros_like(y), y)
    assert 0.4 < e.min() < 0.95 and e.max() <= 1.0 + 1e-6  # two lamps beside the slit: y ends get ~55 %
    assert np.all(np.abs(np.diff(e, 2)) < 1e-3)  # smooth


def test_qe_anchors_from_reference_data():
    qe = sensor.quantum_efficiency(np.array([550.0, 900.0]))
    np.testing.assert_allclose(qe, [0.60, 0.08], atol=1e-9)
    wl = np.linspace(400, 1000, 601)
    q = sensor.quantum_efficiency(wl)
    assert np.all(q > 0) and np.all(np.abs(np.diff(q, 2)) < 1e-3)


def test_srf_weights_preserve_a_flat_spectrum_and_blue_is_weak():
    rig = AsBuiltRig()
    resp = sensor.spectral_response(rig, Illumination(), sensor.render_wavelengths(VNIR))
    np.testing.assert_allclose(resp.node_weight.sum(axis=1), 1.0, rtol=1e-6)
    k = resp.k_e_per_s
    # Halogen x Si: weak blue (docs/reference-data.md: expect poor SNR below ~450 nm), peak in the red.
    assert k[0] < 0.1 * k.max()
    assert 600 < VNIR.wavelength_nm[np.argmax(k)] < 800


def test_normal_deviates_have_unit_variance_and_real_tails():
    import numba

    from spectralgrasp.sim.sensor import QUANTILE_TABLE, normal_from_bits, splitmix64

    @numba.njit
    def draw(n, seed):
        out = np.empty(n)
        for i in range(n):
            out[i] = normal_from_bits(
                splitmix64(np.uint64(seed) ^ np.uint64(i) * np.uint64(0x9E3779B97F4A7C15)), QUANTILE_TABLE
            )
        return out

    z = draw(2_000_000, 11)
    assert abs(z.mean()) < 0.003
    assert z.std() == pytest.approx(1.0, abs=0.002)
    tail = np.mean(np.abs(z) > 3.0)
    assert tail == pytest.approx(0.0026998, rel=0.08)


def _static_frames(camera, stage_kind, n, seed=0, scene=None, exposure_s=None):
    prism = SimulatedPrism(
        scene if scene is not None else FlatPanel(0.5),
        rig=AsBuiltRig(camera=camera),
        seed=seed,
        drop_rate=0.0,
        duplicate_rate=0.0,
    )
    prism.servo.move_to(math.radians(27.0))
    prism.stage.prepare(stage_kind)
    cam = prism.camera
    if exposure_s is not None:
        cam.configure(exposure_s, 100.0)
    cam.start()
    frames = np.stack([cam.grab().data for _ in range(n)]).astype(np.float64)
    cam.stop()
    return prism, frames


def test_dark_frames_sit_at_the_dark_level_with_read_noise():
    prism, frames = _static_frames(VNIR, "dark", 48)
    s = prism.camera.sensor
    ok = s.stuck_dn < 0
    mean = frames.mean(axis=0)
    assert np.abs(mean - s.expected_dark_dn())[ok].max() < 3.5  # 48 frames: 4 sigma of the mean is ~2.2 DN
    assert np.abs((mean - s.expected_dark_dn())[ok].mean()) < 0.05
    expect = math.sqrt(VNIR.read_noise_e**2 + VNIR.dark_current_e_s * VNIR.default_exposure_s) / VNIR.gain_e_per_dn
    assert frames.std(axis=0, ddof=1)[ok].mean() == pytest.approx(math.sqrt(expect**2 + 1 / 12), rel=0.02)
    # Stuck elements read what they are stuck at.
    assert np.all(frames[:, ~ok] == s.stuck_dn[~ok])


def test_white_panel_is_below_saturation_at_the_default_exposure():
    from spectralgrasp.sim.targets import spectralon_r90

    prism, frames = _static_frames(VNIR, "white", 3)
    ok = prism.camera.sensor.stuck_dn < 0
    peak = frames[:, ok].max()
    assert peak < VNIR.saturation_dn
    assert peak > 0.5 * VNIR.saturation_dn  # the operator's exposure uses the range
    # The SRF-weighted panel reflectance the scan records: Spectralon R90 is ~0.9-0.99.
    refl = prism.camera.band_reflectance(FlatPanel(spectralon_r90()))
    assert np.all((refl > 0.85) & (refl < 1.0))


def test_overexposure_saturates_at_the_dn_ceiling():
    cam = dataclasses.replace(QUICK, default_exposure_s=0.008)
    prism, frames = _static_frames(cam, "white", 2, exposure_s=0.008)
    assert frames.max() == cam.saturation_dn
    assert np.mean(frames == cam.saturation_dn) > 0.2


def test_shot_noise_variance_equals_signal_in_electrons():
    cam = dataclasses.replace(
        VNIR, n_bands=40, width_px=96, full_width_px=512, n_dead=0, n_hot=0, default_exposure_s=None
    )
    prism, frames = _static_frames(cam, "scene", 64, scene=FlatPanel(0.9))
    g = cam.gain_e_per_dn
    dark = prism.camera.sensor.expected_dark_dn()
    signal_e = (frames.mean(axis=0) - dark) * g
    var_e = frames.var(axis=0, ddof=1) * g * g - cam.read_noise_e**2 - g * g / 12.0
    ok = (signal_e > 500) & (signal_e < 0.9 * cam.full_well_e)
    assert ok.sum() > 1000
    slope = np.polyfit(signal_e[ok], var_e[ok], 1)[0]
    assert slope == pytest.approx(1.0, abs=0.05)  # Poisson: variance = mean (in electrons)


def test_noise_is_seeded_and_bit_reproducible():
    _, a = _static_frames(QUICK, "white", 4, seed=5)
    _, b = _static_frames(QUICK, "white", 4, seed=5)
    _, c = _static_frames(QUICK, "white", 4, seed=6)
    np.testing.assert_array_equal(a, b)
    assert np.any(a != c)
