"""The simulated PRISM devices and simulate_scan."""

import dataclasses
import math
import sys
from pathlib import Path

import numpy as np
import pytest

from spectralgrasp.cube.geometry import PrismGeometry
from spectralgrasp.cube.scanfile import RawScan, read_scan, write_scan
from spectralgrasp.devices.acquisition import AcquisitionConfig, acquire_scan
from spectralgrasp.devices.protocols import Frame, LineCamera, ScanServo, ScanStage
from spectralgrasp.devices.sim_prism import SimulatedPrism, simulate_scan
from spectralgrasp.errors import DeviceError
from spectralgrasp.sim.rig import QUICK, VNIR, as_built, nominal_geometry
from spectralgrasp.sim.targets import DotGrid, FlatPanel

sys.path.insert(0, str(Path(__file__).parents[2] / "cube" / "tests"))
from _same import assert_same  # noqa: E402


@pytest.fixture(scope="module")
def quick_scan():
    return simulate_scan(DotGrid(), seed=4, quick=True)


def test_camera_and_stage_behave_as_the_protocols_say():
    """LineCamera: frames in sensor layout (spectral rows x width, uint16, at most the ceiling),
    one per line period on the rig clock with a counter that goes up by one; no frames once
    stopped. ScanStage: "dark" closes the shutter, "white" shows the panel."""
    p = SimulatedPrism(FlatPanel(0.5), camera=QUICK, seed=2, drop_rate=0.0, duplicate_rate=0.0)
    cam, stage = p.camera, p.stage
    assert isinstance(cam, LineCamera) and isinstance(stage, ScanStage)
    wl = cam.wavelength_nm
    assert wl.shape == (QUICK.n_bands,) and np.all(np.diff(wl) > 0) and cam.width_px == QUICK.width_px
    rate_hz = 0.5 / QUICK.default_exposure_s
    cam.connect()
    cam.configure(QUICK.default_exposure_s, rate_hz)

    def grab(kind, n=6):
        stage.prepare(kind)
        cam.start()
        frames = [cam.grab() for _ in range(n)]
        cam.stop()
        return frames

    white, dark = grab("white"), grab("dark")
    for f in white + dark:
        assert isinstance(f, Frame) and f.data.dtype == np.uint16
        assert f.data.shape == (QUICK.n_bands, QUICK.width_px) and f.data.max() <= cam.saturation_dn
    for frames in (white, dark):
        assert np.all(np.diff([f.frame_id for f in frames]) == 1)
        np.testing.assert_allclose(np.diff([f.timestamp_s for f in frames]), 1.0 / rate_hz, atol=1e-5)
    assert dark[0].frame_id > white[-1].frame_id  # the counter runs on across start/stop
    assert np.mean([f.data.mean() for f in white]) > 5 * np.mean([f.data.mean() for f in dark])
    with pytest.raises(DeviceError):
        cam.grab()  # stopped
    cam.disconnect()
    with pytest.raises(DeviceError, match="connect"):
        cam.configure(QUICK.default_exposure_s, rate_hz)


def test_servo_behaves_as_the_protocol_says():
    """ScanServo: move_to returns in position; start_sweep returns at once and the servo is moving
    until the sweep's end; encoder_samples drains (what was read is not read again)."""
    p = SimulatedPrism(FlatPanel(0.5), camera=QUICK, seed=2)
    servo = p.servo
    assert isinstance(servo, ScanServo)
    lo, hi = p.geometry.theta_range_rad
    servo.move_to(hi)
    assert not servo.is_moving() and abs(servo.read_angle().angle_rad - hi) < math.radians(0.012)
    servo.encoder_samples()
    t0 = p.clock.now_s
    servo.start_sweep(lo, 0.5)
    assert p.clock.now_s == t0 and servo.is_moving()  # returned at once
    assert servo.encoder_samples() == []  # no time has passed: nothing new
    p.clock.advance_to(t0 + 0.1)
    first = servo.encoder_samples()
    assert abs(len(first) - 100) <= 1  # 1 kHz encoder
    assert all(a.timestamp_s < b.timestamp_s for a, b in zip(first, first[1:]))
    assert first[-1].angle_rad < first[0].angle_rad  # towards theta_stop
    assert servo.encoder_samples() == []  # drained
    p.clock.advance_to(t0 + 0.2)
    second = servo.encoder_samples()
    assert second[0].timestamp_s > first[-1].timestamp_s and abs(len(second) - 100) <= 1
    p.clock.advance_to(servo.move_end_s + 0.01)
    assert not servo.is_moving() and abs(servo.read_angle().angle_rad - lo) < math.radians(0.01)


def test_scan_validates_and_carries_the_nominal_geometry(quick_scan, tmp_path):
    s = quick_scan
    assert isinstance(s, RawScan)
    s.validate()
    assert s.frames.shape[1:] == (QUICK.n_bands, QUICK.width_px)
    assert abs(s.n_frames - QUICK.image_rows) < 10  # one frame per row (+ run-in, - drops)
    rig = as_built().with_camera(QUICK)
    assert s.geometry == nominal_geometry(rig)  # nominal: no as-built errors written
    assert s.geometry.theta_offset_rad == 0.0 and s.geometry.radial_k1 == 0.0
    assert s.geometry.working_height_mm == 348.0
    assert s.target == DotGrid().calibration_target
    assert s.white_reflectance is not None and np.all((s.white_reflectance > 0.85) & (s.white_reflectance < 1))
    assert s.metadata["sim_truth"]["encoder_zero_offset_rad"] == pytest.approx(math.radians(0.12))
    assert s.frame_id is not None and np.all(np.diff(s.frame_id) >= 0)
    write_scan(tmp_path / "scan.h5", s)
    assert_same(read_scan(tmp_path / "scan.h5"), s)  # every field, against the scan written


def test_default_geometry_matches_prism_geometry_defaults():
    g = nominal_geometry(as_built())
    d = PrismGeometry()
    assert g.nadir_pixel_mm == pytest.approx(d.nadir_pixel_mm, rel=2e-4)
    for f in (
        "facets",
        "circumradius_mm",
        "camera_axis_height_mm",
        "camera_distance_mm",
        "working_height_mm",
        "width_px",
        "optical_center_px",
        "rows",
    ):
        assert getattr(g, f) == getattr(d, f), f


def test_scan_is_bit_reproducible_from_its_seed(quick_scan):
    again = simulate_scan(DotGrid(), seed=4, quick=True)
    assert_same(again, quick_scan)
    other = simulate_scan(DotGrid(), seed=5, quick=True)
    assert other.frames.shape != quick_scan.frames.shape or np.any(other.frames != quick_scan.frames)


def test_working_height_moves_the_table(quick_scan):
    s = simulate_scan(FlatPanel(0.5), seed=1, quick=True, working_height_mm=450.0)
    assert s.geometry.working_height_mm == 450.0
    assert s.geometry.nadir_pixel_mm == pytest.approx(
        quick_scan.geometry.nadir_pixel_mm * (103.0 + 450.0) / (103.0 + 348.0), rel=2e-3
    )


def _run_camera(p, n):
    p.stage.prepare("dark")  # cheap frames: only the dropped / duplicated bookkeeping matters here
    p.camera.configure(1e-4, 2000.0)
    p.camera.start()
    ids = [p.camera.grab().frame_id for _ in range(n)]
    p.camera.stop()
    return np.array(ids)


def test_dropped_and_duplicated_frames_happen_at_their_rates():
    p = SimulatedPrism(FlatPanel(0.5), camera=QUICK, seed=2, drop_rate=0.05, duplicate_rate=0.03)
    ids = _run_camera(p, 4000)
    step = np.diff(ids)
    dups = np.sum(step == 0)
    delivered = ids.size - dups
    dropped = np.sum(step[step > 1] - 1)
    exposed = delivered + dropped
    for count, rate, n in ((dropped, 0.05, exposed), (dups, 0.03, delivered)):
        sd = math.sqrt(n * rate * (1 - rate))
        assert abs(count - n * rate) < 4 * sd, (count, n * rate)
    clean = SimulatedPrism(FlatPanel(0.5), camera=QUICK, seed=2, drop_rate=0.0, duplicate_rate=0.0)
    assert np.all(np.diff(_run_camera(clean, 500)) == 1)


def test_duplicates_deliver_the_same_frame_twice():
    p = SimulatedPrism(FlatPanel(0.5), camera=QUICK, seed=3, drop_rate=0.0, duplicate_rate=0.2)
    p.camera.configure(1e-4, 2000.0)
    p.camera.start()
    frames = [p.camera.grab() for _ in range(60)]
    pairs = [(a, b) for a, b in zip(frames, frames[1:]) if a.frame_id == b.frame_id]
    assert pairs
    for a, b in pairs:
        assert a.timestamp_s == b.timestamp_s and np.array_equal(a.data, b.data)


def test_servo_sweeps_at_the_commanded_speed_and_the_encoder_reads_true_minus_offset():
    rig = as_built().with_camera(QUICK)
    p = SimulatedPrism(FlatPanel(0.5), rig=rig, seed=1)
    s = p.servo
    s.move_to(math.pi / 4 + 0.01)
    assert abs(s.read_angle().angle_rad - (math.pi / 4 + 0.01)) < math.radians(0.012)
    s.encoder_samples()
    speed = 3 * 2 * math.pi / 60
    s.start_sweep(math.pi / 20 - 0.01, speed)
    while s.is_moving():
        p.clock.advance_to(p.clock.now_s + 0.05)
    samples = s.encoder_samples()
    t = np.array([e.timestamp_s for e in samples])
    a = np.array([e.angle_rad for e in samples])
    mid = (a < math.pi / 4 - 0.02) & (a > math.pi / 20 + 0.02)
    fit = np.polyfit(t[mid], a[mid], 1)
    assert fit[0] == pytest.approx(-speed, rel=0.005)
    true = s.true_angle(t) - rig.encoder_zero_offset_rad
    assert np.abs(a - true).max() < math.radians(0.006)  # noise 0.001 deg rms + quantisation
    q = 2 * math.pi / 2**20
    np.testing.assert_allclose(a / q, np.round(a / q), atol=1e-6)
    assert abs(a[-1] - (math.pi / 20 - 0.01)) < math.radians(0.005)


def test_camera_and_stage_refuse_bad_settings():
    p = SimulatedPrism(FlatPanel(0.5), camera=QUICK)
    with pytest.raises(DeviceError, match="exposure"):
        p.camera.configure(0.01, 200.0)
    with pytest.raises(DeviceError):
        p.stage.prepare("grey")  # type: ignore[arg-type]
    with pytest.raises(DeviceError):
        p.camera.grab()  # not started
    p.servo.disconnect()
    with pytest.raises(DeviceError):
        p.servo.read_angle()


def test_acquire_scan_with_a_static_white_reference():
    p = SimulatedPrism(FlatPanel(0.3), camera=QUICK, seed=9)
    scan = acquire_scan(
        p.camera,
        p.servo,
        p.stage,
        p.geometry,
        AcquisitionConfig(white_mode="static", n_white=8, exposure_s=QUICK.default_exposure_s),
    )
    assert scan.white.shape == (8, QUICK.n_bands, QUICK.width_px)
    ok = p.camera.sensor.stuck_dn < 0
    # A 0.3 panel reads ~0.3 of the white reference above the dark level (at the same angle, nadir).
    mid = len(scan.frames) // 2
    ratio = (scan.frames[mid].astype(float) - scan.dark.mean(0))[ok] / (scan.white.mean(0) - scan.dark.mean(0))[ok]
    assert np.median(ratio) * np.median(p.camera.band_reflectance(p.stage.white)) == pytest.approx(0.3, rel=0.05)


@pytest.mark.slow
def test_full_vnir_scan_shape_and_time():
    import time

    t0 = time.perf_counter()
    s = simulate_scan(DotGrid(), seed=0)
    elapsed = time.perf_counter() - t0
    assert s.frames.shape[1:] == (VNIR.n_bands, VNIR.width_px)
    assert 860 < s.n_frames < 910
    assert elapsed < 30.0  # generous: the target is ~5 s on 2 idle cores


def test_custom_camera_gets_an_automatic_exposure():
    cam = dataclasses.replace(VNIR, n_bands=12, width_px=32, full_width_px=512, image_rows=40, default_exposure_s=None)
    s = simulate_scan(FlatPanel(0.99), seed=0, camera=cam)
    stuck_hot = cam.n_hot * s.white.shape[0]
    assert np.sum(s.white == cam.saturation_dn) <= stuck_hot  # only the hot elements read the ceiling
    assert np.percentile(s.white, 99.9) > 0.4 * cam.saturation_dn
    assert s.metadata["exposure_s"] < 0.002  # 12 wide bands collect more light than 448 narrow ones
