"""Tests of the RGB camera model."""

import numpy as np
import pytest

from spectralgrasp.world import materials as mat
from spectralgrasp.world.rgb_camera import RgbCameraConfig, cie_xyz_cmf, halogen_spectrum, render_rgb, spectra_to_srgb

WL = np.arange(400.0, 1000.0 + 1e-9, 2.0)
LAMP = halogen_spectrum(WL, 3000.0)


def test_cmf_fit_shape():
    wl = np.arange(360.0, 831.0)
    cmf = cie_xyz_cmf(wl)
    assert abs(wl[np.argmax(cmf[:, 1])] - 556) < 5  # y-bar peaks at 555 nm
    assert 0.95 < cmf[:, 1].max() < 1.05
    assert abs(cmf[:, 0].sum() / cmf[:, 1].sum() - 1.0) < 0.02  # equal-energy white: X = Y = Z
    assert abs(cmf[:, 2].sum() / cmf[:, 1].sum() - 1.0) < 0.03


def test_halogen_planck():
    wl = np.arange(400.0, 2000.0, 5.0)
    s = halogen_spectrum(wl, 3000.0)
    assert s.max() == pytest.approx(1.0)
    assert abs(wl[np.argmax(s)] - 2.8978e6 / 3000.0) < 10  # Wien: 966 nm
    assert halogen_spectrum(WL, 3200.0)[0] > halogen_spectrum(WL, 2800.0)[0]  # hotter = bluer


def test_flat_white_is_neutral():
    rgb = spectra_to_srgb(np.full(WL.size, 0.9), WL, LAMP)
    assert np.ptp(rgb) < 0.01 and rgb.min() > 0.9


def test_dye_colours():
    blue = spectra_to_srgb(mat.reflectance("cotton", "blue", WL), WL, LAMP)
    yellow = spectra_to_srgb(mat.reflectance("cotton", "yellow", WL), WL, LAMP)
    black = spectra_to_srgb(mat.reflectance("linen", "black", WL), WL, LAMP)
    assert blue[2] > blue[0] and blue[2] > blue[1]
    assert yellow[0] > yellow[2] and yellow[1] > yellow[2]
    assert black.max() < 0.3


def test_batch_shapes_and_determinism():
    cube = np.stack([mat.reflectance(f, d, WL) for f in mat.FIBRES for d in mat.DYES]).reshape(9, 4, -1)
    a = spectra_to_srgb(cube, WL, LAMP)
    assert a.shape == (9, 4, 3) and np.all((a >= 0) & (a <= 1))
    np.testing.assert_array_equal(a, spectra_to_srgb(cube, WL, LAMP))


def test_render_rgb_noise():
    img = np.broadcast_to(mat.reflectance("cotton", "white", WL), (32, 32, WL.size))
    cfg = RgbCameraConfig()
    out = render_rgb(img, WL, LAMP, np.random.default_rng(0), cfg)
    assert out.dtype == np.uint8 and out.shape == (32, 32, 3)
    assert out.std(axis=(0, 1)).max() > 0.3  # noise present
    np.testing.assert_array_equal(out, render_rgb(img, WL, LAMP, np.random.default_rng(0), cfg))
    quiet = RgbCameraConfig(read_noise_dn=0.0, shot_noise=False, prnu_pct=0.0)
    clean = render_rgb(img, WL, LAMP, np.random.default_rng(1), quiet)
    assert np.ptp(clean, axis=(0, 1)).max() == 0
    ref = np.round(spectra_to_srgb(img[0, 0], WL, LAMP) * 255)
    assert np.abs(clean[0, 0].astype(float) - ref).max() <= 3  # 8-bit linear quantisation


def test_bad_inputs():
    with pytest.raises(ValueError, match="visible"):
        swir = np.arange(900.0, 1700.0, 5.0)
        spectra_to_srgb(np.ones(swir.size), swir, np.ones(swir.size))
    with pytest.raises(ValueError, match="bands"):
        spectra_to_srgb(np.ones(10), WL, LAMP)
    with pytest.raises(ValueError, match="equal length"):
        spectra_to_srgb(np.ones(WL.size), WL, LAMP[:-1])
    with pytest.raises(ValueError, match="H, W"):
        render_rgb(np.ones((4, WL.size)), WL, LAMP, np.random.default_rng(0))
    with pytest.raises(ValueError):
        halogen_spectrum(WL, -5)
