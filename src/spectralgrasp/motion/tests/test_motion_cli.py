"""`spectralgrasp trajectory` and `spectralgrasp calibrate robot` end to end."""

import json

import numpy as np
from typer.testing import CliRunner

from spectralgrasp.cli.main import app
from spectralgrasp.motion.trajectory import TRAJECTORY_FIELDS


def test_trajectory_command_writes_the_issue_json(tmp_path):
    wp = tmp_path / "waypoints.json"
    wp.write_text(json.dumps({"waypoints_mm": [[300, 0, 150], [350, 50, 40], [250, -150, 120]]}))
    out = tmp_path / "traj.json"
    res = CliRunner().invoke(app, ["trajectory", str(wp), "-o", str(out)])
    assert res.exit_code == 0, res.output
    doc = json.loads(out.read_text())
    assert tuple(doc) == TRAJECTORY_FIELDS
    n = len(doc["time_from_start_s"])
    assert doc["rate_hz"] == 100.0 and doc["joint_names"] == ["J1", "J2", "J3", "J4", "J5", "J6"]
    assert np.asarray(doc["xyz_mm"]).shape == (n, 3)
    assert np.asarray(doc["positions_rad"]).shape == (n, 6) == np.asarray(doc["velocities_rad_s"]).shape
    assert np.allclose(doc["xyz_mm"][-1], [250, -150, 120], atol=0.05)


def test_trajectory_command_names_the_unreachable_waypoint(tmp_path):
    wp = tmp_path / "waypoints.json"
    wp.write_text(json.dumps({"waypoints_mm": [[300, 0, 150], [350, 0, 100], [560, 0, -250]]}))
    res = CliRunner().invoke(app, ["trajectory", str(wp), "-o", str(tmp_path / "t.json")])
    assert res.exit_code == 2
    assert "waypoint 2 [560.0, 0.0, -250.0] mm is unreachable: beyond reach" in " ".join(res.output.split())
    assert not (tmp_path / "t.json").exists()
    wp.write_text(json.dumps({"points": []}))
    res = CliRunner().invoke(app, ["trajectory", str(wp), "-o", str(tmp_path / "t.json")])
    assert res.exit_code == 2 and "waypoints_mm" in res.output


def test_calibrate_robot_command(tmp_path):
    rng = np.random.default_rng(0)
    P = np.column_stack([rng.uniform(-200, 200, 8), rng.uniform(-150, 150, 8), np.zeros(8)])
    c, s = np.cos(np.pi), np.sin(np.pi)
    R = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])
    Q = P @ R.T + [450.0, 0.0, -20.0]
    pts = tmp_path / "points.json"
    pts.write_text(json.dumps({"table_mm": P.tolist(), "robot_mm": Q.tolist()}))
    out = tmp_path / "robot.json"
    res = CliRunner().invoke(app, ["calibrate", "robot", str(pts), "-o", str(out)])
    assert res.exit_code == 0, res.output
    doc = json.loads(out.read_text())
    assert np.allclose(doc["translation_mm"], [450.0, 0.0, -20.0], atol=1e-6) and doc["rms_residual_mm"] < 1e-6
    pts.write_text(json.dumps({"table_mm": P[:2].tolist(), "robot_mm": Q[:2].tolist()}))
    res = CliRunner().invoke(app, ["calibrate", "robot", str(pts), "-o", str(out)])
    assert res.exit_code == 2 and "at least 3" in res.output


def test_trajectory_options_are_checked_before_anything_is_planned(tmp_path):
    wp = tmp_path / "waypoints.json"
    wp.write_text(json.dumps({"waypoints_mm": [[300, 0, 150], [350, 50, 40]]}))
    out = tmp_path / "t.json"
    for option, value in (
        ("--max-speed-mm-s", "0"),
        ("--max-speed-mm-s", "nan"),
        ("--max-speed-mm-s", "-1000"),
        ("--max-accel-mm-s2", "inf"),
        ("--max-jerk-mm-s3", "-1"),
        ("--yaw-deg", "inf"),
        ("--tool-length-mm", "-5"),
    ):
        res = CliRunner().invoke(app, ["trajectory", str(wp), "-o", str(out), option, value])
        text = " ".join(res.output.split())
        assert res.exit_code == 2 and "Traceback" not in text, (option, value, text)
        assert "must be a finite number" in text, (option, value, text)
        assert not out.exists()


def test_trajectory_refuses_a_huge_file_and_an_output_inside_a_file(tmp_path):
    wp = tmp_path / "waypoints.json"
    wp.write_text(json.dumps({"waypoints_mm": [[300, 0, 150]] * 20_001}))
    res = CliRunner().invoke(app, ["trajectory", str(wp), "-o", str(tmp_path / "t.json")])
    assert res.exit_code == 2 and "--max-waypoints" in " ".join(res.output.split())
    wp.write_text(json.dumps({"waypoints_mm": [[300, 0, 150], [350, 50, 40]]}))
    res = CliRunner().invoke(app, ["trajectory", str(wp), "-o", str(wp / "t.json")])  # through a file
    assert res.exit_code == 2 and "is a file, not a folder" in " ".join(res.output.split())
