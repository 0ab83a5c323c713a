"""`spectralgrasp hw sort CONFIG`: the cell built from the hardware TOML, refusals that name the key and
the fix, and the loop on the drivers the file configures against the loopback rig."""

import json
import socket
from pathlib import Path

import pytest
from typer.testing import CliRunner

from spectralgrasp.cell.hardware import hardware_cell, robot_calibration
from spectralgrasp.cli.main import app
from spectralgrasp.devices.config import load_config, parse_config
from spectralgrasp.errors import FieldError
from spectralgrasp.world.scenes import make_scene

DOCS = Path(__file__).resolve().parents[4] / "docs"
runner = CliRunner()


def _real(**robot):
    return parse_config(
        {
            "suction": {"kind": "modbus", "url": "rtu+tcp://127.0.0.1:5021"},
            "robot": {"kind": "tcp", "host": "127.0.0.1", "port": 5030, **robot},
        },
        "hw.toml",
    )


def _enter(cfg, loopback=True):
    with hardware_cell(cfg, make_scene(seed=0, layout="discrete", n_pieces=1), loopback=loopback):
        pass


def test_a_real_arm_without_its_calibration_is_refused_naming_the_key_and_the_fix(tmp_path):
    with pytest.raises(
        FieldError,
        match=r"hw.toml: field 'robot.calibration': missing: a real arm needs the "
        r"camera-robot calibration.*spectralgrasp calibrate robot points.json -o robot.json",
    ):
        _enter(_real())
    with pytest.raises(FieldError, match=r"field 'robot.calibration': .*nowhere.json cannot be used"):
        robot_calibration(_real(calibration=str(tmp_path / "nowhere.json")))
    # the calibration is asked for before anything else about the real arm, --loopback or not
    with pytest.raises(FieldError, match="robot.calibration"):
        _enter(_real(), loopback=False)


def test_what_hw_sort_cannot_drive_yet_is_refused_with_the_reason(tmp_path):
    cal = tmp_path / "robot.json"
    assert (
        runner.invoke(app, ["calibrate", "robot", str(DOCS / "hardware.loopback-marks.json"), "-o", str(cal)]).exit_code
        == 0
    )
    with pytest.raises(FieldError, match="field 'robot.kind'.*run with --loopback"):
        _enter(_real(calibration=str(cal)), loopback=False)
    with pytest.raises(FieldError, match="field 'robot.host'.*loopback"):
        _enter(_real(calibration=str(cal), host="192.168.10.40"))
    mixed = parse_config(
        {"robot": {"kind": "tcp", "host": "127.0.0.1", "port": 5030, "calibration": str(cal)}}, "hw.toml"
    )
    with pytest.raises(FieldError, match="field 'suction.kind': a real robot with the simulated suction"):
        _enter(mixed)
    with pytest.raises(FieldError, match="field 'camera.kind': hw sort scans the simulated world"):
        _enter(load_config(DOCS / "hardware.example.toml"))


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_hw_sort_drives_the_configured_drivers_against_the_loopback_rig(tmp_path):
    cal = tmp_path / "robot.json"
    assert (
        runner.invoke(app, ["calibrate", "robot", str(DOCS / "hardware.loopback-marks.json"), "-o", str(cal)]).exit_code
        == 0
    )
    text = (DOCS / "hardware.loopback-cell.toml").read_text()
    cfg = tmp_path / "cell.toml"
    cfg.write_text(
        text.replace("5021", str(_free_port()))
        .replace("5030", str(_free_port()))
        .replace('"../out/robot.loopback.json"', '"robot.json"')
    )  # relative to the TOML's folder
    out = tmp_path / "sort.json"
    res = runner.invoke(
        app,
        [
            "hw", "sort", str(cfg), "--loopback", "--pieces", "2", "--seed", "1", "--time-scale", "4",
            "--json", str(out), "--record", str(tmp_path / "run.mcap"),
        ],
    )  # fmt: skip
    assert res.exit_code == 0, res.output
    d = json.loads(out.read_text())
    from spectralgrasp.records.reader import read_record

    log = read_record(tmp_path / "run.mcap")  # hw sort leaves a record replay reads
    assert log.complete and log.end is not None and len(log.picks) == d["picks"]
    assert d["devices"].startswith("TcpRobot (SGARM/1, 127.0.0.1:") and "ModbusSuctionCup (rtu+tcp://" in d["devices"]
    assert (
        d["success"] == 2
        and d["accounted_for"]
        and d["stop_reason"] == "nothing to pick: no pieces seen"
        and not d["faults"]
    )
    assert all(o["where"].startswith("bin:") for o in d["outcomes"])
