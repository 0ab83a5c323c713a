"""Radiometric calibration: gain, dead/hot elements, saturation, per-angle white."""

import numpy as np
import pytest

from spectralgrasp.cube.radiometry import (
    RadiometryOptions,
    bad_pixel_replacement,
    calibrate_radiometry,
    dead_elements,
    saturated,
)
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
    white[:, 2, 7] = dark[:, 2, 7] + 400  # 14 % of the row median: below the 20 % threshold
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
    loose = dead_elements(
        dark.mean(0).astype(np.float32),
        white.mean(0, keepdims=True).astype(np.float32),
        4095,
        RadiometryOptions(dead_fraction=0.1),
    )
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


# --- the contract, from the mutation run's survivors (docs/mutation.md) -------------------------


def _sweep_refs(angles, bands=3, width=6):
    """A white sweep whose level differs per bin, per band and per pixel (so a mixed-up index shows)."""
    n = len(angles)
    level = (
        1000.0
        + 150.0 * np.arange(n)[:, None, None]
        + 40.0 * np.arange(bands)[None, :, None]
        + 7.0 * np.arange(width)[None, None, :]
    )
    dark = np.full((2, bands, width), 100, np.uint16) + np.arange(bands, dtype=np.uint16)[None, :, None]
    return dark, (100 + level).astype(np.uint16)


def test_calibration_arrays_have_the_documented_dtypes():
    # RadiometricCalibration's docstring: float32 references (a float64 sweep white of 871 bins
    # doubles the memory), float64 angles, float32 gain and reflectance (the kernel's types).
    dark, white = _refs()
    angles = np.linspace(0.2, 0.6, white.shape[0]).astype(np.float32)
    for kw in (
        {},
        {"white_motor_angle_rad": angles},
        {"white_motor_angle_rad": np.r_[angles[:3], angles[:2]]},
        {"white_reflectance": np.full(4, 0.99, np.float64)},
    ):
        cal = calibrate_radiometry(dark, white, 4095, **kw)
        assert cal.dark_dn.dtype == np.float32 and cal.white_dn.dtype == np.float32
        assert cal.white_reflectance.dtype == np.float32
        if cal.white_angle_rad is not None:
            assert cal.white_angle_rad.dtype == np.float64
        assert cal.gain_table().dtype == np.float32
        theta = None if cal.white_angle_rad is None else 0.4
        assert cal.reflectance(white[0], theta).dtype == np.float32
        rep = cal.replacement()
        assert rep.lo_px.dtype == rep.hi_px.dtype == rep.cols.dtype == rep.band_start.dtype == np.int64
        assert rep.w.dtype == np.float32


def test_a_band_subset_gets_the_gain_and_replacement_of_those_bands():
    dark, white = _sweep_refs([0.3, 0.5, 0.7], bands=5)
    white[:, 1, 2] = dark[0, 1, 2]  # dead in band 1 only
    white[:, 3, 4] = dark[0, 3, 4]  # and in band 3
    cal = calibrate_radiometry(dark, white, 4095, white_motor_angle_rad=np.array([0.3, 0.5, 0.7]))
    full = cal.gain_table()
    assert full.shape == (3, 5, 6)
    for bands in (slice(1, 4), slice(-2, None), slice(0, 5, 2)):
        np.testing.assert_array_equal(cal.gain_table(bands), full[:, bands])
        np.testing.assert_array_equal(cal.replacement(bands).lo_px, bad_pixel_replacement(cal.dead[bands]).lo_px)
        np.testing.assert_array_equal(cal.replacement(bands).cols, bad_pixel_replacement(cal.dead[bands]).cols)
    rep = cal.replacement()
    np.testing.assert_array_equal(rep.lo_px, bad_pixel_replacement(cal.dead).lo_px)
    assert rep.n_replaced == 2


def test_gain_and_replacement_tables_are_computed_once_per_band_set():
    dark, white = _refs(bands=5)
    white[:, 2, 7] = dark[:, 2, 7]
    cal = calibrate_radiometry(dark, white, 4095)
    a = cal.gain_table(slice(1, 3))
    assert cal.gain_table(slice(1, 3)) is a  # the reconstruction asks once per call: no recompute
    b = cal.gain_table(slice(2, 4))
    np.testing.assert_array_equal(b, cal.gain_table()[:, 2:4])  # a new band set, its own table
    r = cal.replacement(slice(1, 3))
    assert cal.replacement(slice(1, 3)) is r and r.n_replaced == 1
    assert cal.replacement(slice(3, 5)).n_replaced == 0


def test_gain_below_the_sweep_extrapolates_the_first_two_bins_by_at_most_one_spacing():
    bands, width = 2, 8
    angles = np.array([0.3, 0.5, 0.9])  # uneven spacing: the first bins are 0.2 apart
    levels = np.array([3000.0, 2000.0, 1000.0])
    white = (100 + levels[:, None, None] * np.ones((1, bands, width))).astype(np.uint16)
    dark = np.full((2, bands, width), 100, np.uint16)
    cal = calibrate_radiometry(dark, white, 4095, white_motor_angle_rad=angles)
    g0, g1 = 1 / 3000, 1 / 2000
    np.testing.assert_allclose(cal.gain(0.3), g0, rtol=1e-6)
    np.testing.assert_allclose(cal.gain(0.2), 1.5 * g0 - 0.5 * g1, rtol=1e-6)  # half a spacing out
    np.testing.assert_allclose(cal.gain(0.1), 2 * g0 - g1, rtol=1e-6)  # one spacing out: the limit
    np.testing.assert_allclose(cal.gain(-1.0), 2 * g0 - g1, rtol=1e-6)
    lo, hi, w = cal.white_weights(np.array([-1.0, 0.2, 0.4, 0.9, 2.0]))
    np.testing.assert_array_equal(lo, [0, 0, 0, 1, 1])
    np.testing.assert_array_equal(hi, [1, 1, 1, 2, 2])
    np.testing.assert_allclose(w, [-1.0, -0.5, 0.5, 1.0, 2.0], rtol=1e-6)  # beyond 0.9: one spacing (0.4)


def test_reflectance_with_a_sweep_white_uses_the_gain_at_the_given_angle():
    dark, white = _sweep_refs([0.3, 0.5, 0.7])
    cal = calibrate_radiometry(dark, white, 4095, white_motor_angle_rad=np.array([0.3, 0.5, 0.7]))
    raw = white[1]  # the white of the middle bin: reflectance 1 there, not at the other bins
    np.testing.assert_allclose(cal.reflectance(raw, 0.5), 1.0, rtol=1e-5)
    assert np.all(cal.reflectance(raw, 0.3) > 1.02)
    with pytest.raises(CalibrationError, match="motor angle"):
        cal.reflectance(raw)


def test_two_white_bins_make_a_sweep_and_one_angle_a_static_white():
    dark, white = _sweep_refs([0.3, 0.5])
    cal = calibrate_radiometry(dark, white, 4095, white_motor_angle_rad=np.array([0.5, 0.3]))
    assert cal.per_angle and cal.white_dn.shape[0] == 2
    np.testing.assert_array_equal(cal.white_angle_rad, [0.3, 0.5])
    np.testing.assert_allclose(cal.white_dn, white[::-1])  # sorted by angle
    # one band only: still a sweep (the frames are the first axis)
    cal1 = calibrate_radiometry(dark[:, :1], white[:, :1], 4095, white_motor_angle_rad=np.array([0.5, 0.3]))
    assert cal1.per_angle and cal1.white_dn.shape == (2, 1, 6)
    # every white frame at the same angle: a static white (their mean), no angle table
    same = calibrate_radiometry(dark, white, 4095, white_motor_angle_rad=np.array([0.4, 0.4]))
    assert same.white_angle_rad is None and not same.per_angle
    np.testing.assert_allclose(same.white_dn[0], white.mean(axis=0), rtol=1e-6)


def test_one_reference_frame_each_is_enough_and_none_is_refused():
    dark, white = _refs(n=1)
    cal = calibrate_radiometry(dark, white, 4095)
    np.testing.assert_array_equal(cal.dark_dn, dark[0])
    for d, w in ((dark[:0], white), (dark, white[:0])):
        with pytest.raises(CalibrationError, match="at least one reference frame"):
            calibrate_radiometry(d, w, 4095)


def test_reference_errors_name_what_is_wrong():
    dark, white = _refs()
    with pytest.raises(CalibrationError, match="must be 5 finite angles"):
        calibrate_radiometry(dark, white, 4095, white_motor_angle_rad=np.array([0.1, 0.2, 0.3]))
    with pytest.raises(CalibrationError, match="white_reflectance must be 4 positive"):
        calibrate_radiometry(dark, white, 4095, white_reflectance=np.array([0.9, 0.9, 0.9]))  # 3 for 4 bands
    with pytest.raises(CalibrationError, match=r"bands, width"):
        bad_pixel_replacement(np.zeros(5, dtype=bool))


def test_dead_thresholds_are_relative_to_each_rows_own_signal_and_dark_level():
    # Row 0: dark 100; row 1: dark 1000 (a row with a larger offset). White - dark = 2000 DN in both.
    bands, width, sat = 2, 10, 4100
    dark = np.zeros((1, bands, width), np.float32)
    dark[:, 0], dark[:, 1] = 100, 1000
    white = dark + 2000
    opts = RadiometryOptions(dead_fraction=0.25)  # exact in binary: thresholds at 500 DN of signal
    white[:, 0, 1] = dark[:, 0, 1] + 500  # exactly at the threshold: kept ("below" is dead)
    white[:, 0, 2] = dark[:, 0, 2] + 499  # just below it: dead
    white[:, 1, 3] = dark[:, 1, 3] + 600  # 30 % of the signal with a high dark level: kept
    # hot: dark above the row's median dark by more than 1/4 of (saturation - median dark)
    dark[:, 0, 5] = 100 + 1000  # row 0: exactly 0.25 * (4100 - 100): kept
    dark[:, 0, 6] = 100 + 1001  # just above: hot
    dark[:, 1, 7] = 1000 + 800  # row 1: 0.25 * 3100 = 775 < 800: hot
    dark[:, 1, 8] = 1000 + 770  # below 775: kept
    white[:, :, 5:9] = dark[:, :, 5:9] + 2000
    dead = dead_elements(dark[0], white, sat, opts)
    expect = np.zeros((bands, width), bool)
    expect[0, 2] = expect[0, 6] = expect[1, 7] = True
    np.testing.assert_array_equal(dead, expect)
    # calibrate_radiometry and calibration_from_scan pass their options on
    cal = calibrate_radiometry(dark.astype(np.uint16), white.astype(np.uint16), sat, options=opts)
    np.testing.assert_array_equal(cal.dead, expect)
    strict = calibrate_radiometry(
        dark.astype(np.uint16), white.astype(np.uint16), sat, options=RadiometryOptions(dead_fraction=0.26)
    )
    assert strict.dead[0, 1] and not cal.dead[0, 1]


def test_calibration_from_scan_uses_the_scans_references_and_the_options():
    from spectralgrasp.cube.geometry import PrismGeometry
    from spectralgrasp.cube.radiometry import calibration_from_scan
    from spectralgrasp.cube.scanfile import RawScan

    g = PrismGeometry(width_px=8, rows=4)
    dark = np.full((2, 3, 8), 100, np.uint16)
    white = np.full((2, 3, 8), 2100, np.uint16)
    white[:, 1, 4] = 100 + 450  # 22.5 % of the signal: dead at dead_fraction 0.25, kept at 0.2
    rho = np.array([0.9, 0.8, 0.7])
    scan = RawScan(
        frames=np.full((4, 3, 8), 1000, np.uint16),
        motor_angle_rad=np.linspace(0.3, 0.4, 4),
        timestamp_s=np.linspace(0, 1, 4),
        wavelength_nm=np.array([500.0, 600, 700]),
        dark=dark,
        white=white,
        geometry=g,
        saturation_dn=4000,
        white_reflectance=rho,
    )
    cal = calibration_from_scan(scan)
    assert cal.saturation_dn == 4000 and not cal.dead.any()
    np.testing.assert_allclose(cal.white_reflectance, rho, rtol=1e-6)
    assert calibration_from_scan(scan, RadiometryOptions(dead_fraction=0.25)).dead.sum() == 1


def test_half_the_elements_dead_is_accepted_more_is_refused_with_the_share():
    dark, white = _refs(bands=2, width=8)
    white[:, 0, :] = dark[:, 0, :]  # one of two rows dead: exactly 50 %
    cal = calibrate_radiometry(dark, white, 4095)
    assert cal.dead.mean() == 0.5
    white[:, 1, :2] = dark[:, 1, :2]  # 10 of 16: 62.5 % -> "62 %"
    with pytest.raises(CalibrationError, match=r"fields 'white' and 'dark': 62 % of the sensor elements"):
        calibrate_radiometry(dark, white, 4095)


def test_replacement_accepts_any_array_of_truth_values():
    dead = np.array([[0, 1, 0, 0, 1, 0]])
    a, b = bad_pixel_replacement(dead), bad_pixel_replacement(dead.astype(bool))
    for f in ("lo_px", "hi_px", "w", "band_start", "cols", "column_state"):
        np.testing.assert_array_equal(getattr(a, f), getattr(b, f))
    np.testing.assert_array_equal(a.lo_px[0], [0, 0, 2, 3, 3, 5])
    np.testing.assert_array_equal(a.hi_px[0], [0, 2, 2, 3, 5, 5])
