"""TcpScanServo against the loopback fake controller (devices.fake_servo_server)."""

import math
import socket
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from spectralgrasp.cube.geometry import PrismGeometry
from spectralgrasp.devices.acquisition import AcquisitionConfig, record_sweep
from spectralgrasp.devices.fake_servo_server import FakeServoConfig, FakeServoServer, Faults
from spectralgrasp.devices.protocols import Frame, LineCamera, ScanServo
from spectralgrasp.devices.servo_tcp import TcpScanServo
from spectralgrasp.errors import DeviceError, DeviceTimeout, FieldError

LO, HI = PrismGeometry().theta_range_rad


@pytest.fixture
def server():
    with FakeServoServer(lifetime_s=30.0) as srv:
        yield srv


@pytest.fixture
def servo(server):
    with TcpScanServo("127.0.0.1", server.port, timeout_s=1.0) as s:
        yield s


class HostClockCamera:
    """A minimal free-running LineCamera: software timestamps on time.monotonic(), converted to the
    controller's clock with a known offset (the 'one clock' rule of devices/protocols.py)."""

    wavelength_nm = np.array([500.0, 600.0])
    width_px = 4
    saturation_dn = 4095

    def __init__(self, offset_s: float):
        self.offset_s = offset_s
        self.rate_hz = 100.0
        self.exposure_s = 0.001
        self._t0 = None
        self._k = 0

    def connect(self): ...

    def disconnect(self): ...

    def configure(self, exposure_s, line_rate_hz):
        self.exposure_s, self.rate_hz = exposure_s, line_rate_hz

    def start(self):
        self._t0, self._k = time.monotonic(), 0

    def stop(self):
        self._t0 = None

    def grab(self, timeout_s=1.0):
        if self._t0 is None:
            raise DeviceError("camera", "grab() before start()")
        t_end = self._t0 + (self._k + 1) / self.rate_hz  # frame k is read out at the end of its period
        wait = t_end - time.monotonic()
        if wait > 0:
            time.sleep(wait)
        k, self._k = self._k, self._k + 1
        mid = t_end - 0.5 * self.exposure_s
        return Frame(np.full((2, 4), k % 4096, np.uint16), mid + self.offset_s, k)


def test_driver_and_test_camera_satisfy_the_protocols():
    assert isinstance(TcpScanServo("127.0.0.1", 9), ScanServo)
    assert isinstance(HostClockCamera(0.0), LineCamera)


def test_move_to_reaches_the_angle(servo, server):
    for target in (HI + math.radians(1.0), LO):
        servo.move_to(target, timeout_s=3.0)
        s = servo.read_angle()
        assert abs(s.angle_rad - target) <= math.radians(0.01)
        assert abs(server.true_angle_rad(s.timestamp_s) - target) <= math.radians(0.01)
        assert not servo.is_moving()


def test_sweep_streams_monotonic_angles_at_the_stream_rate(servo, server):
    servo.move_to(HI, timeout_s=3.0)
    servo.encoder_samples()
    stop = HI - 0.3
    servo.start_sweep(stop, 1.0)  # 0.3 s
    t0 = time.monotonic()
    samples = []
    while servo.is_moving():
        samples += servo.encoder_samples()
        assert time.monotonic() - t0 < 3.0, "sweep never ended"
        time.sleep(0.002)
    wall_s = time.monotonic() - t0
    samples += servo.encoder_samples()
    t = np.array([s.timestamp_s for s in samples])
    a = np.array([s.angle_rad for s in samples])
    rate = server.config.stream_rate_hz
    assert servo.stream_rate_hz == rate
    np.testing.assert_allclose(np.diff(t), 1.0 / rate, atol=2e-6)  # no gap, no repeat, fixed rate
    assert 0.8 * wall_s * rate < len(samples) < 1.2 * wall_s * rate + 50  # streamed in real time
    # Samples before the SWEEP started may still show the move's last settling (within 0.01 deg).
    during = t >= servo.motion_start_s
    assert during.sum() > 0.25 * rate and np.all(np.abs(a[~during] - HI) <= math.radians(0.01))
    assert np.all(np.diff(a[during]) <= 0) and a[during][0] - a[-1] > 0.29  # monotonic through the sweep
    assert abs(servo.read_angle().angle_rad - stop) <= math.radians(0.01)
    assert not servo.is_moving()


def test_record_sweep_with_the_tcp_servo_and_a_host_clock_camera(servo, server):
    geometry = PrismGeometry(rows=200)
    config = AcquisitionConfig(speed_rpm=15.0)  # 0.4 s facet at 500 lines/s: fast test
    camera = HostClockCamera(servo.clock_offset_s())
    frames, angle, ts, ids = record_sweep(camera, servo, geometry, config)
    lo, hi = geometry.theta_range_rad
    margin = config.run_in_rad + 1e-4
    assert frames.shape[1:] == (2, 4) and len(frames) == len(angle) == len(ts) == len(ids)
    assert np.all((angle >= lo - margin) & (angle <= hi + margin))
    assert angle.min() < lo + 0.01 and angle.max() > hi - 0.01  # the whole facet was seen
    during = ts >= servo.motion_start_s  # earlier frames see the run-in move's last settling
    assert np.all(np.diff(angle[during]) < 0) and during.sum() > 0.9 * geometry.rows  # sweeps down
    assert 0.9 * geometry.rows < len(frames) < 1.5 * geometry.rows
    # Each frame's angle is the shaft's true angle at that instant: the clocks line up (an
    # offset error of dt would show as speed * dt = 1.6 mrad per ms).
    truth = np.array([server.true_angle_rad(t) for t in ts])
    assert np.max(np.abs(angle - truth)) < 5e-4


def test_clock_offset_estimate_matches_the_controller_clock(servo, server):
    true_offset = server.clock_s() - time.monotonic()
    assert abs(servo.clock_offset_s() - true_offset) < 2e-3
    assert abs(true_offset) > 100  # the fake controller's clock is not the host's


def test_refused_connection_names_the_address_and_the_fix():
    with socket.socket() as s:  # a port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    with pytest.raises(DeviceError, match=f"127.0.0.1:{port}: connection refused.*fix:") as e:
        TcpScanServo("127.0.0.1", port, timeout_s=0.5).connect()
    assert not isinstance(e.value, DeviceTimeout)


def test_late_reply_is_a_timeout_naming_the_command_then_the_link_needs_reconnecting(servo, server):
    servo.timeout_s = 0.2
    server.set_faults(reply_delay_s=0.5)
    with pytest.raises(DeviceTimeout, match="no reply to STATUS within 0.2 s"):
        servo.read_angle()
    with pytest.raises(DeviceError, match="out of sync after STATUS"):
        servo.encoder_samples()
    server.set_faults(reply_delay_s=0.0)
    servo.connect()
    servo.move_to(HI, timeout_s=3.0)


def test_err_reply_carries_the_controllers_code_and_text(servo):
    with pytest.raises(DeviceError, match=r"refused 'MOVE .*ERR 4 theta .* outside the limits"):
        servo.move_to(HI + math.radians(3.0))  # past the facet's +-2 deg limits
    with pytest.raises(DeviceError, match="ERR 5 speed"):
        servo.start_sweep(LO, 100.0)
    assert LO < servo.read_angle().angle_rad < HI  # an ERR does not break the link


def test_garbage_is_quoted_in_the_error(servo, server):
    server.set_faults(garbage_replies=True)
    with pytest.raises(DeviceError, match=r"malformed line from the controller: b'\\x15#~\?.*GARBAGE") as e:
        servo.read_angle()
    assert not isinstance(e.value, DeviceTimeout)
    with pytest.raises(DeviceError, match="malformed line"):  # and stays failed until reconnected
        servo.is_moving()


def test_dropped_connection_mid_sweep_is_a_device_error():
    with FakeServoServer(faults=Faults(drop_after_lines=200), lifetime_s=30.0) as srv:
        with TcpScanServo("127.0.0.1", srv.port) as servo:
            servo.start_sweep(LO, 0.1)  # ~6 s: the drop (~0.2 s of stream) comes mid-sweep
            t0 = time.monotonic()
            with pytest.raises(DeviceError, match="connection closed by the controller during a motion"):
                while time.monotonic() - t0 < 3.0:
                    servo.is_moving()
                    servo.encoder_samples()
            assert time.monotonic() - t0 < 1.0


def test_stalled_servo_times_out_naming_the_move():
    with FakeServoServer(faults=Faults(stall=True), lifetime_s=30.0) as srv:
        with TcpScanServo("127.0.0.1", srv.port) as servo:
            with pytest.raises(DeviceTimeout, match=r"MOVE 0\.7.* not in position within 0.3 s.*stalled"):
                servo.move_to(0.7, timeout_s=0.3)
            assert not servo.is_moving()  # the driver stopped the drive


def test_bad_arguments_and_unconnected_use_raise_typed_errors(servo):
    with pytest.raises(FieldError, match="speed_rad_s"):
        servo.start_sweep(LO, -1.0)
    with pytest.raises(FieldError, match="theta_rad"):
        servo.move_to(float("nan"))
    with pytest.raises(FieldError, match="port"):
        TcpScanServo("127.0.0.1", 70000)
    with pytest.raises(DeviceError, match="not connected.*connect"):
        TcpScanServo("127.0.0.1", 9).read_angle()


def test_commands_from_several_threads_while_streaming(servo):
    errors = []

    def worker():
        try:
            for _ in range(100):
                s = servo.read_angle()
                assert LO < s.angle_rad < HI
        except Exception as e:  # noqa: BLE001 - collected and re-raised below
            errors.append(e)

    threads = [threading.Thread(target=worker) for _ in range(3)]
    for th in threads:
        th.start()
    for th in threads:
        th.join(10)
    assert not errors
    assert len(servo.encoder_samples()) > 0


def test_fake_encoder_noise_and_quantisation():
    cfg = FakeServoConfig(encoder_noise_rad=1e-4, encoder_counts_per_rev=2**16)
    with FakeServoServer(config=cfg, lifetime_s=30.0) as srv, TcpScanServo("127.0.0.1", srv.port) as servo:
        time.sleep(0.15)
        a = np.array([s.angle_rad for s in servo.encoder_samples()])
    counts = a / (2 * math.pi / 2**16)
    np.testing.assert_allclose(counts, np.round(counts), atol=1e-3)
    assert 5e-5 < a.std() < 2e-4


def test_fake_server_is_loopback_only_and_bounded_in_time():
    with pytest.raises(ValueError, match="loopback"):
        FakeServoServer(host="0.0.0.0")
    with FakeServoServer(lifetime_s=0.3) as srv:
        servo = TcpScanServo("127.0.0.1", srv.port)
        servo.connect()
        time.sleep(0.5)
        with pytest.raises(DeviceError, match="closed by the controller"):
            servo.read_angle()
        servo.disconnect()
        with pytest.raises(DeviceError, match="refused"):
            servo.connect()


def test_fake_server_runs_from_the_command_line():
    proc = subprocess.Popen(
        [sys.executable, "-m", "spectralgrasp.devices.fake_servo_server", "--port", "0", "--lifetime-s", "20"],
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        line = proc.stdout.readline()
        port = int(line.split("127.0.0.1:")[1].split()[0])
        with TcpScanServo("127.0.0.1", port) as servo:
            assert LO < servo.read_angle().angle_rad < HI
    finally:
        proc.terminate()
        proc.wait(10)
        proc.stdout.close()
