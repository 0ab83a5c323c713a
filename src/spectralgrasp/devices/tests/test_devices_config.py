"""The hardware configuration (TOML) and `spectralgrasp hw check` against loopback devices."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from spectralgrasp.cli.main import app
from spectralgrasp.devices.check import check_devices
from spectralgrasp.devices.config import load_config, parse_config
from spectralgrasp.devices.fake_robot_controller import FakeRobotController
from spectralgrasp.devices.fake_servo_server import FakeServoServer
from spectralgrasp.devices.tests.test_devices_camera_aravis import WHY as NO_ARAVIS
from spectralgrasp.devices.tests.test_devices_camera_aravis import fake_camera  # noqa: F401 - fixture
from spectralgrasp.devices.tests.test_devices_suction_modbus import relay
from spectralgrasp.errors import FieldError

EXAMPLE = Path(__file__).resolve().parents[4] / "docs" / "hardware.example.toml"
runner = CliRunner()


def test_the_documented_example_is_valid():
    cfg = load_config(EXAMPLE)
    assert [d.kind for d in cfg.devices()] == ["aravis", "tcp", "modbus", "tcp"]
    assert cfg.suction.get("coil") == 0 and cfg.suction.get("retries") == 2
    assert cfg.camera.get("region") == [0, 0, 640, 224] and cfg.camera.get("timestamp") == "servo"
    assert cfg.prism["working_height_mm"] == 348.0 and cfg.prism["n_dark"] == 16  # given, and a default


def test_defaults_are_the_simulator():
    cfg = parse_config({})
    assert all(d.kind == "sim" for d in cfg.devices())
    cfg = parse_config({"suction": {"kind": "modbus", "url": "rtu+tcp://127.0.0.1:5020"}})
    assert (cfg.suction.get("device_id"), cfg.suction.get("coil"), cfg.suction.get("timeout_s")) == (1, 0, 0.5)


CAM = {"kind": "aravis", "region": [0, 0, 64, 16], "wavelength_range_nm": [400.0, 1000.0]}
SERVO = {"kind": "tcp", "host": "h", "port": 5020}


@pytest.mark.parametrize(
    "doc, key, text",
    [
        ({"camra": {}}, "camra", "did you mean 'camera'"),
        ({"suction": {"kind": "modbuss"}}, "suction.kind", "did you mean 'modbus'"),
        ({"suction": {"kind": "modbus"}}, "suction.url", "missing.*add url = "),
        ({"suction": {"kind": "modbus", "url": "rtu+tcp://h:1", "coill": 1}}, "suction.coill", "did you mean 'coil'"),
        (
            {"suction": {"kind": "modbus", "url": "rtu+tcp://h:1", "coil": True}},
            "suction.coil",
            "bool, expected an integer",
        ),
        ({"suction": {"kind": "modbus", "url": "rtu+tcp://h:1", "device_id": 0}}, "suction.device_id", "1..247"),
        ({"suction": {"kind": "modbus", "url": "http://h"}}, "suction.url", "scheme"),
        ({"suction": {"kind": "sim", "url": "rtu+tcp://h:1"}}, "suction.url", "belongs to another kind"),
        ({"suction": 3}, "suction", "expected a table"),
        ({"camera": CAM, "servo": {**SERVO, "port": 70000}}, "servo.port", "TCP port"),
        ({"camera": CAM, "servo": {**SERVO, "timeout_s": "1"}}, "servo.timeout_s", "str, expected"),
        ({"camera": CAM, "servo": {"kind": "tcp", "port": 1}}, "servo.host", "missing"),
        ({"camera": CAM}, "camera.kind", "simulated servo needs the simulated camera"),
        ({"servo": SERVO}, "servo.kind", "simulated camera needs the simulated servo"),
        ({"camera": {**CAM, "wavelength_nm": [1.0, 2.0]}, "servo": SERVO}, "camera.wavelength_nm", "exactly one"),
        ({"camera": {"kind": "aravis"}, "servo": SERVO}, "camera.wavelength_nm", "GenICam does not report"),
        (
            {"camera": {"kind": "aravis", "wavelength_range_nm": [400, 900]}, "servo": SERVO},
            "camera.region",
            "number of",
        ),
        (
            {"camera": {"kind": "aravis", "region": [0, 0, 4, 3], "wavelength_nm": [1.0, 2.0]}, "servo": SERVO},
            "camera.wavelength_nm",
            "2 wavelengths for a region 3 rows",
        ),
        ({"camera": {**CAM, "region": [0, 0, -4, 3]}, "servo": SERVO}, "camera.region", "non-negative"),
        ({"camera": {**CAM, "wavelength_range_nm": [900, 400]}, "servo": SERVO}, "camera.wavelength_range_nm", "first"),
        ({"camera": {**CAM, "pixel_format": "RGB8"}, "servo": SERVO}, "camera.pixel_format", "Mono12"),
        ({"camera": {"kind": "sim", "seed": -1}}, "camera.seed", "0.."),
        ({"prism": {"working_height_mm": 1e12}}, "prism.working_height_mm", "in \\(0, 10000\\]"),
        ({"prism": {"white_mode": "dynamic"}}, "prism.white_mode", "'static', 'sweep'"),
        ({"prism": {"heigth_mm": 3}}, "prism.heigth_mm", "unknown key in \\[prism\\]"),
        ({"prism": 5}, "prism", "expected a table"),
    ],
)
def test_each_mistake_names_its_key_and_the_fix(doc, key, text):
    with pytest.raises(FieldError, match=text) as e:
        parse_config(doc, "hw.toml")
    assert e.value.field == key
    assert e.value.fix


def test_file_errors(tmp_path):
    with pytest.raises(FieldError, match="does not exist"):
        load_config(tmp_path / "nope.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("[suction]\nkind = modbus\n")
    with pytest.raises(FieldError, match="not valid TOML.*line 2"):
        load_config(bad)
    bad.write_bytes(b"\xff\xfe[camera]")
    with pytest.raises(FieldError, match="TOML"):
        load_config(bad)
    with pytest.raises(FieldError, match="folder"):
        load_config(tmp_path)


def test_hw_check_reports_every_device_on_loopback(tmp_path, request):
    """Real drivers against their loopback peers: SGSERVO/1 fake controller, pymodbus relay, Aravis fake camera."""
    cam_address = request.getfixturevalue("fake_camera") if NO_ARAVIS is None else "127.0.0.1"
    with FakeServoServer(lifetime_s=60.0) as srv, relay() as url, FakeRobotController(lifetime_s=60.0) as arm:
        cfg = tmp_path / "hw.toml"
        cfg.write_text(f"""
[camera]
kind = "aravis"
device = "{cam_address}"
pixel_format = "Mono16"
region = [0, 0, 64, 16]
wavelength_range_nm = [400.0, 1000.0]
[servo]
kind = "tcp"
host = "127.0.0.1"
port = {srv.port}
[suction]
kind = "modbus"
url = "{url}"
coil = 3
[robot]
kind = "tcp"
host = "127.0.0.1"
port = {arm.port}
calibration = "robot.json"
""")
        from spectralgrasp.motion.calibration import RobotCalibration

        RobotCalibration(np.eye(3), np.zeros(3), 0.4, 0.7, 6).save(tmp_path / "robot.json")
        out = tmp_path / "report.json"
        res = runner.invoke(app, ["hw", "check", str(cfg), "--json", str(out)])
    reports = {r["section"]: r for r in json.loads(out.read_text())["devices"]}
    assert reports["servo"]["reachable"] and reports["servo"]["model"] == "SGSERVO/1 controller"
    assert "streaming at 1000 Hz" in reports["servo"]["detail"]
    assert reports["suction"]["reachable"] and reports["suction"]["model"] == "SpectralGrasp FAKE-RELAY-8"
    assert reports["suction"]["firmware"] == "1.0" and "coil is OFF" in reports["suction"]["detail"]
    robot = reports["robot"]
    assert robot["reachable"] and robot["model"] == "FAKE-ARM-6 (SGARM/1)" and robot["firmware"] == "1.0"
    assert "state at 100 Hz, no fault (not moved)" in robot["detail"]
    for r in (reports["servo"], reports["suction"], robot):
        assert 0 < r["latency_ms"] < 100
    # the calibration hw sort will load is checked too (a file over the tolerance is reported as not usable)
    assert reports["calibration"]["reachable"] and "RMS residual 0.40 mm" in reports["calibration"]["detail"]
    if NO_ARAVIS is None:
        assert res.exit_code == 0, res.output
        cam = reports["camera"]
        assert cam["reachable"] and cam["model"] == "Aravis Fake (serial SGTEST)" and cam["firmware"]
        assert cam["detail"].startswith("frame 16 bands x 64 px, 400-1000 nm") and cam["latency_ms"] > 0
    else:  # the report says why the camera cannot be used here
        assert res.exit_code == 1 and not reports["camera"]["reachable"]
        assert "Aravis 0.8 is not importable" in reports["camera"]["error"]
    assert "FAKE-RELAY-8" in res.output and "SGSERVO/1" in res.output and "SGARM/1" in res.output


def test_hw_check_unreachable_devices_say_why_and_exit_1(tmp_path):
    cfg = tmp_path / "hw.toml"
    cfg.write_text(
        '[camera]\nkind = "aravis"\ndevice = "192.0.2.1"\nregion = [0, 0, 8, 2]\n'
        "wavelength_nm = [500.0, 600.0]\n"
        '[servo]\nkind = "tcp"\nhost = "127.0.0.1"\nport = 9\ntimeout_s = 0.2\n'
        '[suction]\nkind = "modbus"\nurl = "rtu+tcp://127.0.0.1:9"\ntimeout_s = 0.2\n'
        '[robot]\nkind = "tcp"\nhost = "127.0.0.1"\nport = 9\n'
    )
    out = tmp_path / "report.json"
    res = runner.invoke(app, ["hw", "check", str(cfg), "--json", str(out)])
    assert res.exit_code == 1 and "NO" in res.output
    reports = {r["section"]: r for r in json.loads(out.read_text())["devices"]}
    assert not reports["servo"]["reachable"] and "refused" in reports["servo"]["error"]
    assert not reports["suction"]["reachable"] and "cannot open the link" in reports["suction"]["error"]
    assert not reports["robot"]["reachable"] and "refused" in reports["robot"]["error"]
    cam = reports["camera"]
    assert not cam["reachable"]
    if NO_ARAVIS is None:  # TEST-NET-1 address: nobody answers the discovery
        assert "cannot open" in cam["error"] and "arv-tool-0.8" in cam["error"]
    else:
        assert "Aravis 0.8 is not importable" in cam["error"]


def test_hw_check_rejects_an_invalid_configuration(tmp_path):
    cfg = tmp_path / "hw.toml"
    cfg.write_text('[suction]\nkind = "modbus"\nurl = "rtu+tcp://h:1"\ncoil = "zero"\n')
    res = runner.invoke(app, ["hw", "check", str(cfg)])
    assert res.exit_code == 2 and "suction.coil" in " ".join(res.output.split())


@pytest.mark.slow
def test_hw_check_on_the_simulator(tmp_path):
    cfg = tmp_path / "sim.toml"
    cfg.write_text('[camera]\nkind = "sim"\nquick = true\n')
    reports = {r.section: r for r in check_devices(load_config(cfg))}
    assert all(reports[s].reachable for s in ("camera", "servo", "suction"))
    assert "QUICK" in reports["camera"].model and reports["camera"].detail.startswith("frame 24 bands x 64 px")
    assert "encoder at" in reports["servo"].detail and reports["suction"].detail.startswith("coil is OFF")


@pytest.mark.slow
def test_hw_scan_on_the_simulator(tmp_path):
    from spectralgrasp.devices.check import acquire_configured_scan

    cfg = tmp_path / "sim.toml"
    cfg.write_text('[camera]\nkind = "sim"\nquick = true\n[prism]\nn_dark = 2\nn_white = 2\n')
    scan = acquire_configured_scan(load_config(cfg))
    assert scan.n_bands == 24 and scan.width == 64 and scan.dark.shape[0] == 2
    assert scan.metadata["camera"] == "sim: simulator"
