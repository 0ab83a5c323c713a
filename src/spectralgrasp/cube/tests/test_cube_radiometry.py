"""Radiometric calibration: gain, dead/hot elements, saturation, per-angle white."""

import numpy as np
import pytest

from spectralgrasp.cube.radiometry import RadiometryOptions, calibrate_radiometry, dead_elements, saturated
from spectralgrasp.errors import CalibrationError


def _refs(bands=4, width=32, n=5, seed=0):
    rng = np.random.default_rng(seed)
    dark = rng.normal(100, 2, (n, bands, width)).round().astype(np.uint16)
    white = rng.normal(3000, 10, (n, bands, width)).round().astype(np.uint16)
    return dark, white


def test_gain_and_reflectance_formula():
    dark, white = _refs()
    cal = calibrate_radiometry(dark, white, 4095)
    d = dark.mean(axis=0)
    w = white.mean(axis=0)
    raw = np.rint(d + 0.37 * (w - d)).astype(np.uint16)
    r = cal.reflectance(raw)
    np.testing.assert_allclose(r, (raw - d) / (w - d), rtol=1e-5)
    np.testing.assert_allclose(r, 0.37, atol=1e-3)
    assert cal.white_angle_rad is None and not cal.per_angle


def test_white_reflectance_makes_it_absolute():
    dark, white = _refs()
    rho = np.array([0.99, 0.98, 0.5, 0.2])  # a grey panel grade
    cal = calibrate_radiometry(dark, white, 4095, white_reflectance=rho)
    raw = np.rint(white.mean(axis=0)).astype(np.uint16)
    np.testing.assert_allclose(np.nanmean(cal.reflectance(raw), axis=1), rho, rtol=2e-3)


def test_reflectance_is_clipped():
    dark, white = _refs()
    cal = calibrate_radiometry(dark, white, 65535)
    raw = np.zeros((4, 32), np.uint16)
    raw[:, :16] = 0  # below dark
    raw[:, 16:] = 20000  # ~ 6.7
    r = cal.reflectance(raw)
    assert (r[:, :16] == 0).all() and (r[:, 16:] == 2).all()


def test_dead_hot_and_saturated_white_elements():
    dark, white = _refs()
    white[:, 1, 3] = dark[:, 1, 3]  # no response
    white[:, 2, 7] = (dark[:, 2, 7] + 400)  # 14 % of the row median: below the 20 % threshold
    dark[:, 0, 9] = 2000  # hot: half the dynamic range in darkness
    white[:, 3, 11] = 4095  # the white itself saturated: gain unknown
    cal = calibrate_radiometry(dark, white, 4095)
    expect = np.zeros((4, 32), bool)
    expect[1, 3] = expect[2, 7] = expect[0, 9] = expect[3, 11] = True
    np.testing.assert_array_equal(cal.dead, expect)
    g = cal.gain()
    assert np.isfinite(g).all() and (g[expect] == 0).all()
    r = cal.reflectance(np.full((4, 32), 1500, np.uint16))
    np.testing.assert_array_equal(np.isnan(r), expect)
    # thresholds are options
    loose = dead_elements(dark.mean(0).astype(np.float32), white.mean(0, keepdims=True).astype(np.float32), 4095,
                          RadiometryOptions(dead_fraction=0.1))
    assert not loose[2, 7] and loose[1, 3]


def test_saturated_values():
    raw = np.array([[4094, 4095, 4096]], np.uint16)
    np.testing.assert_array_equal(saturated(raw, 4095), [[False, True, True]])
    dark, white = _refs(bands=1, width=3)
    cal = calibrate_radiometry(dark, white, 4095)
    assert np.isnan(cal.reflectance(raw)[0, 1:]).all() and np.isfinite(cal.reflectance(raw)[0, 0])


def test_per_angle_white_is_sorted_interpolated_and_repeats_averaged():
    bands, width = 2, 8
    angles = np.array([0.7, 0.3, 0.5, 0.5])  # unsorted, one angle twice
    levels = np.array([1000.0, 3000.0, 2000.0, 2200.0])
    white = (100 + levels[:, None, None] * np.ones((1, bands, width))).astype(np.uint16)
    dark = np.full((2, bands, width), 100, np.uint16)
    cal = calibrate_radiometry(dark, white, 4095, white_motor_angle_rad=angles)
    np.testing.assert_array_equal(cal.white_angle_rad, [0.3, 0.5, 0.7])
    np.testing.assert_allclose(cal.white_dn[:, 0, 0], [3100, 2200, 1100])
    # gain between bins: linear in angle between the bins' gains
    g = cal.gain(0.4)
    np.testing.assert_allclose(g, 0.5 / 3000 + 0.5 / 2100, rtol=1e-6)
    # beyond the sweep: the last two bins extrapolated, by at most one bin spacing (0.2 rad)
    g_end = cal.gain(0.8)
    np.testing.assert_allclose(g_end, -0.5 / 2100 + 1.5 / 1000, rtol=1e-6)
    np.testing.assert_allclose(cal.gain(1.5), cal.gain(0.9), rtol=1e-6)
    np.testing.assert_allclose(cal.gain(0.9), -1 / 2100 + 2 / 1000, rtol=1e-6)
    with pytest.raises(CalibrationError, match="motor angle"):
        cal.gain()


def test_bad_reference_shapes():
    dark, white = _refs()
    with pytest.raises(CalibrationError, match="dark"):
        calibrate_radiometry(dark[:, :2], white, 4095)
    with pytest.raises(CalibrationError, match="white_motor_angle_rad"):
        calibrate_radiometry(dark, white, 4095, white_motor_angle_rad=np.array([0.1, np.nan, 0.2, 0.3, 0.4]))
    with pytest.raises(CalibrationError, match="white_reflectance"):
        calibrate_radiometry(dark, white, 4095, white_reflectance=np.array([1.0, 0.0, 1.0, 1.0]))
