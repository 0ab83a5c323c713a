"""Round trips through the project's simulator (ray-traced, noisy, as-built rig): the
reconstruction and calibration meet an independent implementation of the physics here."""

import sys
from pathlib import Path

import numpy as np
import pytest

from spectralgrasp.cube.calibration import calibrate_geometry, load_calibration
from spectralgrasp.cube.radiometry import calibration_from_scan
from spectralgrasp.cube.reconstruct import StreamingReconstructor, reconstruct
from spectralgrasp.cube.scanfile import read_scan, write_scan
from spectralgrasp.devices import sim_prism
from spectralgrasp.sim import targets

sys.path.insert(0, str(Path(__file__).parent))
from _same import assert_same  # noqa: E402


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
    frames = np.stack(
        [cal.reflectance(panel_scan.frames[k], panel_scan.motor_angle_rad[k]) for k in range(panel_scan.n_frames)]
    )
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
    s = sim_prism.simulate_scan(
        targets.FlatPanel(reflectance=0.5), seed=4, quick=True, drop_rate=0.05, duplicate_rate=0.05
    )
    cube = reconstruct(s)
    assert cube.attrs["duplicates_dropped"] > 0
    ok = cube.valid
    assert ok.mean() > 0.85
    np.testing.assert_allclose(cube.reflectance[ok].mean(), 0.5, rtol=0.01)
    assert np.isnan(cube.reflectance[~ok]).all()


def test_simulated_scan_file_round_trip_keeps_every_field(panel_scan, tmp_path):
    """What the simulator writes is what a reader gets: every field, compared with the object
    written (not with another object made from the file), and the cube made through the file is
    the cube made in memory (a lost white_reflectance would scale it by the panel's ~0.95)."""
    assert panel_scan.white_reflectance is not None and panel_scan.frame_id is not None
    write_scan(tmp_path / "panel.h5", panel_scan)
    back = read_scan(tmp_path / "panel.h5")
    assert_same(back, panel_scan)
    a, b = reconstruct(back, bands=slice(2, 20)), reconstruct(panel_scan, bands=slice(2, 20))
    np.testing.assert_array_equal(a.reflectance, b.reflectance)


def test_streaming_buffer_holds_each_pushed_frame_and_finalize_uses_the_given_references(panel_scan):
    """`push` copies the frame, angle and time into slot n of the preallocated buffer; `finalize`
    calibrates with the dark/white given to the constructor (its own calibration object, not the
    scan's): the cube equals batch reconstruction of the same scan."""
    s = panel_scan
    st = StreamingReconstructor(
        s.geometry,
        s.wavelength_nm,
        s.dark,
        s.white,
        s.saturation_dn,
        white_motor_angle_rad=s.white_motor_angle_rad,
        white_reflectance=s.white_reflectance,
    )
    buffer = st._frames
    frame = np.empty_like(s.frames[0])
    for k in range(s.n_frames):
        frame[...] = s.frames[k]
        st.push(frame, float(s.motor_angle_rad[k]), float(s.timestamp_s[k]))
        frame[...] = 0  # the caller reuses its frame memory: the buffer must hold a copy
    assert st._frames is buffer and st.n_frames == s.n_frames  # no reallocation while streaming
    np.testing.assert_array_equal(buffer[: s.n_frames], s.frames)
    np.testing.assert_array_equal(st._angle[: s.n_frames], s.motor_angle_rad)
    np.testing.assert_array_equal(st._time[: s.n_frames], s.timestamp_s)
    view = st.to_scan()
    assert np.shares_memory(view.frames, buffer) and view.n_frames == s.n_frames
    stream = st.finalize(bands=slice(2, 20))
    batch = reconstruct(s, bands=slice(2, 20))
    np.testing.assert_array_equal(stream.reflectance, batch.reflectance)
    np.testing.assert_array_equal(stream.valid, batch.valid)
    # reset starts the next sweep in the same buffer
    st.reset()
    st.push(s.frames[5], float(s.motor_angle_rad[5]), 1.0)
    assert st.n_frames == 1 and st._frames is buffer
    np.testing.assert_array_equal(buffer[0], s.frames[5])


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
    assert (
        abs(cal.geometry.optical_center_px - truth["optical_center_px"])
        < abs(scan.geometry.optical_center_px - truth["optical_center_px"]) / 3
    )
    cal.save(tmp_path / "cal.json")
    assert load_calibration(tmp_path / "cal.json").geometry == cal.geometry


def test_gaps_are_where_the_camera_counter_skipped():
    """The camera's frame counter, not the angles, says which frames were lost: rows are gaps
    exactly where two or more consecutive frames are missing (one lost frame is bridged, the reconstruction's
    tolerance of 2.5 angle steps), and nowhere else."""
    from spectralgrasp.cube.reconstruct import assemble_raw

    s = sim_prism.simulate_scan(
        targets.FlatPanel(reflectance=0.5), seed=11, quick=True, drop_rate=0.08, duplicate_rate=0.03
    )
    ids, first = np.unique(s.frame_id, return_index=True)  # duplicates share their id
    angle = s.motor_angle_rad[first]
    missing = np.setdiff1d(np.arange(ids[0], ids[-1] + 1), ids)
    assert missing.size >= 3 and np.unique(s.frame_id).size < s.n_frames
    # runs of consecutive missing ids; the frames on both sides of a run bound its angle span
    runs = np.split(missing, np.flatnonzero(np.diff(missing) > 1) + 1)
    spans = [(angle[ids == r[0] - 1][0], angle[ids == r[-1] + 1][0]) for r in runs if r.size >= 2]
    assert spans, "seed should give at least one run of two lost frames"
    raw = assemble_raw(s)
    expect = np.zeros(raw.theta_rad.size, bool)
    for a, b in spans:
        lo, hi = min(a, b), max(a, b)
        expect |= (raw.theta_rad > lo) & (raw.theta_rad < hi)
    gap_rows = raw.masks["gap"].any(axis=1)
    inside = (raw.theta_rad > angle.min()) & (raw.theta_rad < angle.max())
    np.testing.assert_array_equal(gap_rows[inside], expect[inside])
    assert np.isnan(raw.reflectance[gap_rows]).all()


@pytest.mark.slow
def test_flat_panel_full_vnir_sensor():
    """The acceptance round trip on the full 448 x 512 VNIR sensor (not the high-SNR quick
    camera): every band's mean within 1 % of the panel, every row's within 3 % (the 32-bin white
    sweep cannot follow the lamp's steep falloff at the sweep ends: ~2 % there)."""
    s = sim_prism.simulate_scan(targets.FlatPanel(reflectance=0.5), seed=5)
    cube = reconstruct(s)
    assert cube.shape == (871, 512, 448) and cube.valid.mean() > 0.98
    r = cube.reflectance[cube.valid]
    np.testing.assert_allclose(r.mean(axis=0), 0.5, rtol=0.01)
    np.testing.assert_allclose(np.nanmean(cube.reflectance, axis=(1, 2)), 0.5, rtol=0.03)
    # the noise is the sensor's: largest in the blue (weak halogen, low QE), smallest mid-band
    sd = r.std(axis=0)
    assert sd[0] > 2 * sd[200] and sd.max() < 0.1
