"""AravisLineCamera against Aravis' fake GigE Vision camera (arv-fake-gv-camera-0.8) on loopback.

Where Aravis or the fake camera is not installed these tests skip and say why (`make setup`
installs them on Debian/Ubuntu); the pure functions are tested everywhere.
"""

from __future__ import annotations

import shutil
import subprocess
import time

import numpy as np
import pytest

from spectralgrasp.devices.camera_aravis import AravisLineCamera, aravis_module, unwrap_frame_id
from spectralgrasp.devices.protocols import LineCamera
from spectralgrasp.errors import DeviceError, DeviceTimeout, FieldError

FAKE = "arv-fake-gv-camera-0.8"
BANDS, WIDTH = 16, 64
WL = np.linspace(400.0, 1000.0, BANDS)


def _why_no_aravis() -> str | None:
    try:
        aravis_module()
    except DeviceError as e:
        return str(e)
    if shutil.which(FAKE) is None:
        return f"{FAKE} not on PATH (Debian package aravis-tools; run `make setup`)"
    return None


WHY = _why_no_aravis()
needs_aravis = pytest.mark.skipif(WHY is not None, reason=f"Aravis unavailable: {WHY}")


@pytest.fixture(scope="module")
def fake_camera():
    """One fake GigE camera on 127.0.0.1 (its control port 3956 is fixed: one at a time)."""
    proc = subprocess.Popen(
        [FAKE, "-i", "127.0.0.1", "-s", "SGTEST"], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True
    )
    Aravis = aravis_module()
    deadline = time.monotonic() + 10
    while True:
        if proc.poll() is not None:
            pytest.fail(f"{FAKE} exited: {proc.stdout.read().strip()} (is another fake camera on 127.0.0.1?)")
        try:
            Aravis.Camera.new("127.0.0.1")
            break
        except Exception:  # noqa: BLE001 - not up yet
            if time.monotonic() > deadline:
                proc.kill()
                pytest.fail(f"{FAKE} did not answer on 127.0.0.1 within 10 s")
            time.sleep(0.1)
    yield "127.0.0.1"
    proc.terminate()
    proc.wait(10)
    proc.stdout.close()


def _camera(address, **kw):
    kw = {"wavelength_nm": WL, "pixel_format": "Mono16", "region": (0, 0, WIDTH, BANDS), **kw}
    return AravisLineCamera(address, **kw)


@needs_aravis
def test_grabs_frames_with_shape_format_ids_and_timestamps(fake_camera):
    rate_hz = 200.0
    cam = _camera(fake_camera)
    with cam:
        assert isinstance(cam, LineCamera)
        assert cam.width_px == WIDTH and cam.saturation_dn == 65535
        # The fake's brightness scales with log10(exposure / 10 ms): at 1 ms its ramp is all zeros.
        cam.configure(exposure_s=0.004, line_rate_hz=rate_hz)
        cam.start()
        frames = [cam.grab(1.0) for _ in range(150)]
        cam.stop()
    assert len(frames) == 150
    for f in frames:
        assert f.data.shape == (BANDS, WIDTH) and f.data.dtype == np.uint16
    ids = np.array([f.frame_id for f in frames])
    assert np.all(np.diff(ids) >= 1)  # unwrapped: never backwards, even across the 16-bit wrap
    assert ids[-1] > 65535  # the fake starts its 16-bit block ids at 65400: this run crossed the wrap
    assert np.mean(np.diff(ids) == 1) > 0.9  # loopback, tiny frames: drops are rare
    ts = np.array([f.timestamp_s for f in frames])
    period = np.median(np.diff(ts) / np.diff(ids))
    assert period == pytest.approx(1 / rate_hz, rel=0.2)
    assert all(f.data.max() > 0 for f in frames)
    assert len({f.data.tobytes() for f in frames}) > 100  # the fake's ramp moves per frame: real data, not one buffer


@needs_aravis
def test_host_timestamps_are_on_the_monotonic_clock_and_mono8_is_widened(fake_camera):
    with _camera(fake_camera, pixel_format="Mono8", timestamp="host", timestamp_offset_s=5.0) as cam:
        assert cam.saturation_dn == 255
        cam.configure(exposure_s=0.002, line_rate_hz=100.0)
        cam.start()
        t0 = time.monotonic()
        f = cam.grab(1.0)
        t1 = time.monotonic()
        cam.stop()
    assert f.data.dtype == np.uint16 and 0 < f.data.max() <= 255
    # received between t0 - one period and t1, plus half the exposure, plus the offset
    assert t0 - 0.05 + 5.0 < f.timestamp_s < t1 + 0.01 + 5.0


@needs_aravis
def test_identity_and_refusals(fake_camera):
    with _camera(fake_camera) as cam:
        info = cam.identify()
        assert info["vendor"] == "Aravis" and info["model"] == "Fake" and info["serial"] == "SGTEST"
        assert info["firmware"]
        assert isinstance(cam.read_bootstrap_register(), int)  # a register read that reaches the camera
        with pytest.raises(FieldError, match="exposure_s.*line period"):
            cam.configure(exposure_s=0.02, line_rate_hz=100.0)
        with pytest.raises(DeviceError, match="line rate 5000.0 Hz outside"):
            cam.configure(exposure_s=1e-4, line_rate_hz=5000.0)
        with pytest.raises(DeviceError, match="before start"):
            cam.grab()
        cam.configure(exposure_s=0.001, line_rate_hz=2.0)  # one frame every 0.5 s
        cam.start()
        cam.grab(2.0)
        cam.grab(2.0)  # the first may have been timed by the old rate; from here on the next is 0.5 s away
        with pytest.raises(DeviceTimeout, match="no frame within 0.2 s"):
            cam.grab(0.2)
        cam.stop()
    with _camera(fake_camera, region=(0, 0, WIDTH, 8), wavelength_nm=WL[:8]):
        pass  # leaves the camera at 8 rows
    with pytest.raises(FieldError, match="16 wavelengths for a 8-row image"):
        AravisLineCamera(fake_camera, wavelength_nm=WL, pixel_format="Mono16").connect()  # no region given
    with pytest.raises(DeviceError, match="pixel format Mono12 not offered.*Mono16"):
        _camera(fake_camera, pixel_format="Mono12").connect()


def test_frame_id_unwrap():
    assert unwrap_frame_id(7, None, None) == 7
    assert unwrap_frame_id(65535, 65534, 100) == 101
    assert unwrap_frame_id(1, 65535, 101) == 102  # 16-bit GigE Vision ids skip 0
    assert unwrap_frame_id(3, 65534, 100) == 104  # a dropped frame across the wrap is still a gap
    assert unwrap_frame_id(5, 5, 9) == 9  # duplicate
    assert unwrap_frame_id(70000, 69999, 1) == 2  # 64-bit ids just count


def test_configuration_refusals_need_no_camera():
    with pytest.raises(FieldError, match="wavelength_nm"):
        AravisLineCamera(None, wavelength_nm=[500.0, 400.0])
    with pytest.raises(FieldError, match="pixel_format.*Mono12"):
        AravisLineCamera(None, wavelength_nm=WL, pixel_format="Mono12Packed")
    with pytest.raises(FieldError, match="region.*height 8 != 16"):
        AravisLineCamera(None, wavelength_nm=WL, region=(0, 0, 64, 8))
    with pytest.raises(FieldError, match="timestamp"):
        AravisLineCamera(None, wavelength_nm=WL, timestamp="ptp")
    with pytest.raises(DeviceError, match="not connected"):
        _ = AravisLineCamera(None, wavelength_nm=WL).width_px


class _NoStage:
    def prepare(self, kind):  # a real rig would close the shutter / place the white panel here
        self.last = kind


@needs_aravis
def test_acquire_scan_with_the_aravis_camera_and_the_tcp_servo(fake_camera):
    """The PRISM acquisition on real drivers: GigE frames, SGSERVO/1 encoder, host clock bridged."""
    from spectralgrasp.cube.geometry import PrismGeometry
    from spectralgrasp.devices.acquisition import AcquisitionConfig, acquire_scan
    from spectralgrasp.devices.fake_servo_server import FakeServoServer
    from spectralgrasp.devices.servo_tcp import TcpScanServo

    geometry = PrismGeometry(width_px=WIDTH, optical_center_px=(WIDTH - 1) / 2, rows=200)
    config = AcquisitionConfig(speed_rpm=3.0, exposure_s=0.003, n_dark=4, n_white=4, white_mode="static")
    with FakeServoServer(lifetime_s=60.0) as srv, TcpScanServo("127.0.0.1", srv.port) as servo:
        offset_s = servo.clock_offset_s()  # controller clock - host monotonic clock
        # 512 buffers (~0.6 s at this line rate): a busy test machine must not make the camera drop frames
        with _camera(fake_camera, timestamp="host", timestamp_offset_s=offset_s, n_buffers=512) as cam:
            scan = acquire_scan(cam, servo, _NoStage(), geometry, config)
    lo, hi = geometry.theta_range_rad
    sweep_s = (hi - lo) / config.speed_rad_s
    rate_hz = config.line_rate_hz(geometry)
    assert scan.frames.shape[1:] == (BANDS, WIDTH) and scan.dark.shape == (4, BANDS, WIDTH)
    assert scan.n_frames > 0.8 * sweep_s * rate_hz, (scan.n_frames, sweep_s * rate_hz)
    # every frame's angle came from the controller's encoder at the frame's time, so angles follow time
    assert np.all(np.diff(scan.timestamp_s) > 0), np.diff(scan.timestamp_s).min()
    assert np.all(np.diff(scan.motor_angle_rad) < 0), np.diff(scan.motor_angle_rad).max()
    slope = np.polyfit(scan.timestamp_s, scan.motor_angle_rad, 1)[0]
    assert slope == pytest.approx(-config.speed_rad_s, rel=0.05), (slope, scan.n_frames)
    assert scan.metadata["frame_id_first"] == int(scan.frame_id[0])


@needs_aravis
@pytest.mark.parametrize("clock", ["servo", "device"])
def test_hw_scan_on_the_configured_loopback_rig(fake_camera, tmp_path, clock):
    """`spectralgrasp hw scan CONFIG`: the configured camera and servo -> a raw scan file that reads back;
    with the fake camera's own clock (not the servo's) it refuses and says why."""
    from typer.testing import CliRunner

    from spectralgrasp.cli.main import app
    from spectralgrasp.cube.scanfile import read_scan
    from spectralgrasp.devices.fake_servo_server import FakeServoServer

    with FakeServoServer(lifetime_s=60.0) as srv:
        cfg = tmp_path / "rig.toml"
        cfg.write_text(f"""
[camera]
kind = "aravis"
device = "{fake_camera}"
pixel_format = "Mono16"
region = [0, 0, {WIDTH}, {BANDS}]
wavelength_range_nm = [400.0, 1000.0]
timestamp = "{clock}"
[servo]
kind = "tcp"
host = "127.0.0.1"
port = {srv.port}
[prism]
working_height_mm = 400.0
rows = 200
exposure_s = 0.003
n_dark = 3
n_white = 3
""")
        out = tmp_path / "scan.h5"
        res = CliRunner().invoke(app, ["hw", "scan", str(cfg), "-o", str(out)], input="\n\n\n")
    text = " ".join(res.output.split())
    assert "Cover the lens" in text and "white reference panel" in text and "put the scene" in text
    if clock == "servo":
        assert res.exit_code == 0, text
        scan = read_scan(out)
        assert scan.geometry.working_height_mm == 400.0 and scan.width == WIDTH and scan.n_bands == BANDS
        assert scan.metadata["camera_identity"]["model"] == "Fake" and scan.dark.shape[0] == 3
    else:  # the fake camera's clock is not the servo's: no frame has an angle
        assert res.exit_code == 2 and "the clocks differ" in text and not out.exists()
