"""Round trips through the project's simulator (ray-traced, noisy, as-built rig): the
reconstruction and calibration meet an independent implementation of the physics here."""

import numpy as np
import pytest

from spectralgrasp.cube.calibration import calibrate_geometry, load_calibration
from spectralgrasp.cube.radiometry import calibration_from_scan
from spectralgrasp.cube.reconstruct import StreamingReconstructor, reconstruct
from spectralgrasp.cube.scanfile import read_scan, write_scan

sim_prism = pytest.importorskip("spectralgrasp.devices.sim_prism")
targets = pytest.importorskip("spectralgrasp.sim.targets")


@pytest.fixture(scope="module")
def panel_scan():
    return sim_prism.simulate_scan(targets.FlatPanel(reflectance=0.5), seed=3, quick=True)


def test_flat_panel_comes_back_at_its_reflectance(panel_scan):
    cube = reconstruct(panel_scan)
    assert cube.valid.mean() > 0.9
    r = cube.reflectance[cube.valid]
    mean = r.mean(axis=0)
    np.testing.assert_allclose(mean, 0.5, rtol=0.01)  # every band within 1 %
    # The cube's scatter is the sensor noise, no more: compare with the per-frame calibrated
    # frames themselves (no resampling). Bilinear resampling averages neighbours, so it may only
    # lower the scatter (by at most 2x for independent noise).
    cal = calibration_from_scan(panel_scan)
    frames = np.stack([cal.reflectance(panel_scan.frames[k], panel_scan.motor_angle_rad[k])
                       for k in range(panel_scan.n_frames)])
    raw_std = np.nanstd(frames, axis=(0, 2))
    cube_std = r.std(axis=0)
    assert np.all(cube_std <= 1.05 * raw_std) and np.all(cube_std >= 0.45 * raw_std)


def test_flagged_pixels_are_nan_never_zero(panel_scan):
    cube = reconstruct(panel_scan)
    assert np.isnan(cube.reflectance[~cube.valid]).all()
    assert (cube.reflectance[cube.valid] > 0).all()
    cal = calibration_from_scan(panel_scan)
    # the simulated sensor's dead/hot elements are found and replaced (bad-pixel replacement):
    # the pixels that read them are marked repaired and stay valid, nothing is masked dead
    assert cal.dead.any()
    assert cube.masks["repaired"].any() and not cube.masks["dead"].any()
    assert cube.valid[cube.masks["repaired"]].all()


def test_dropped_and_duplicated_frames_from_the_simulator(panel_scan):
    s = sim_prism.simulate_scan(targets.FlatPanel(reflectance=0.5), seed=4, quick=True,
                                drop_rate=0.05, duplicate_rate=0.05)
    cube = reconstruct(s)
    assert cube.attrs["duplicates_dropped"] > 0
    ok = cube.valid
    assert ok.mean() > 0.85
    np.testing.assert_allclose(cube.reflectance[ok].mean(), 0.5, rtol=0.01)
    assert np.isnan(cube.reflectance[~ok]).all()


def test_file_round_trip_and_streaming_equal_batch(panel_scan, tmp_path):
    write_scan(tmp_path / "panel.h5", panel_scan)
    s = read_scan(tmp_path / "panel.h5")
    batch = reconstruct(s, bands=slice(2, 20))
    st = StreamingReconstructor(s.geometry, s.wavelength_nm, s.dark, s.white, s.saturation_dn,
                                white_motor_angle_rad=s.white_motor_angle_rad, white_reflectance=s.white_reflectance)
    for k in range(s.n_frames):
        st.push(s.frames[k], float(s.motor_angle_rad[k]), float(s.timestamp_s[k]))
    stream = st.finalize(bands=slice(2, 20))
    np.testing.assert_array_equal(stream.reflectance, batch.reflectance)
    np.testing.assert_array_equal(stream.valid, batch.valid)


def test_calibration_on_a_simulated_dot_grid(tmp_path):
    grid = targets.DotGrid(rows=9, cols=6, pitch_mm=50.0, dot_diameter_mm=24.0, center_mm=(0.0, 5.0))
    scan = sim_prism.simulate_scan(grid, seed=0, quick=True)
    assert scan.target["kind"] == "dot_grid"
    cal = calibrate_geometry(scan)
    assert cal.n_points >= 40
    assert cal.rms_residual_px < 0.3
    truth = scan.metadata["sim_truth"]
    # the well-determined parameters approach the as-built truth
    assert abs(cal.geometry.optical_center_px - truth["optical_center_px"]) < 0.3
    assert abs(cal.geometry.optical_center_px - truth["optical_center_px"]) < \
        abs(scan.geometry.optical_center_px - truth["optical_center_px"]) / 3
    cal.save(tmp_path / "cal.json")
    assert load_calibration(tmp_path / "cal.json").geometry == cal.geometry
