"""Motion commands: `spectralgrasp trajectory` and `spectralgrasp calibrate robot`.

spectralgrasp trajectory waypoints.json -o traj.json
    waypoints.json: {"waypoints_mm": [[x, y, z], ...]}, robot base frame, tool pointing down;
    the first waypoint is where the tool starts. traj.json: rate_hz, time_from_start_s (N),
    xyz_mm (N x 3), joint_names, positions_rad (N x 6), velocities_rad_s (N x 6).
spectralgrasp calibrate robot points.json -o robot.json
    points.json: {"table_mm": [[x, y, z], ...], "robot_mm": [[x, y, z], ...], "weights": [...]}
    (the same marks in the imager's table frame and touched by the robot's tool centre in its
    base frame, row by row; weights optional). robot.json: see motion/calibration.py.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import typer

from spectralgrasp.cli.common import _fail, app, calibrate_app
from spectralgrasp.errors import FieldError, SpectralGraspError
from spectralgrasp.motion.calibration import MAX_RMS_MM


def _read_json(path: Path, what: str) -> dict:
    try:
        return json.loads(path.read_text())
    except OSError as e:
        raise FieldError(str(path), "(file)", f"cannot read the {what} ({e.strerror})") from e
    except json.JSONDecodeError as e:
        raise FieldError(str(path), "(file)", f"not valid JSON ({e})") from e


MAX_WAYPOINTS = 10_000


def _check_number(option: str, value: float, positive: bool = False) -> None:
    if not math.isfinite(value) or (positive and value <= 0):
        raise FieldError(
            "trajectory", option, f"must be a finite number{' > 0' if positive else ''}, got {value}", "give a number"
        )


@app.command()
def trajectory(
    waypoints_file: Path = typer.Argument(
        ..., help='JSON with "waypoints_mm": a list of x, y, z points (mm, robot base frame, tool down).'
    ),
    output: Path = typer.Option(..., "--output", "-o", help="Trajectory JSON to write."),
    yaw_deg: float = typer.Option(0.0, help="Tool yaw about the base z (the tool points down)."),
    tool_length_mm: float = typer.Option(100.0, help="Flange face to the cup's face."),
    max_speed_mm_s: float = typer.Option(1000.0, help="Tool speed limit."),
    max_accel_mm_s2: float = typer.Option(5000.0, help="Tool acceleration limit."),
    max_jerk_mm_s3: float = typer.Option(100000.0, help="Tool jerk limit."),
    max_waypoints: int = typer.Option(MAX_WAYPOINTS, help="Refuse files with more waypoints than this."),
) -> None:
    """Sparse waypoints -> LQT (100 Hz) -> IK per sample -> ROS-style joint trajectory."""

    import numpy as np

    from spectralgrasp.motion.timing import CartesianLimits
    from spectralgrasp.motion.trajectory import plan_trajectory
    from spectralgrasp.util_io import write_json

    try:
        doc = _read_json(waypoints_file, "waypoints")
        if not isinstance(doc, dict) or "waypoints_mm" not in doc:
            raise FieldError(
                str(waypoints_file),
                "waypoints_mm",
                "missing",
                '{"waypoints_mm": [[x, y, z], ...]} in mm, robot base frame',
            )
        try:
            W = np.asarray(doc["waypoints_mm"], dtype=float)
        except (TypeError, ValueError) as e:
            raise FieldError(str(waypoints_file), "waypoints_mm", f"not a list of [x, y, z] numbers ({e})") from e
        if W.ndim != 2 or W.shape[1] != 3 or W.shape[0] < 2:
            raise FieldError(
                str(waypoints_file), "waypoints_mm", f"expected at least two [x, y, z] points, got shape {W.shape}"
            )
        if W.shape[0] > max_waypoints:
            raise FieldError(
                str(waypoints_file),
                "waypoints_mm",
                f"{W.shape[0]} waypoints, more than --max-waypoints {max_waypoints} (a pick has about ten; "
                "planning grows with the path: this many would run for hours)",
                "split the path, or raise --max-waypoints if it is meant",
            )
        _check_number("--yaw-deg", yaw_deg)
        _check_number("--tool-length-mm", tool_length_mm, positive=True)
        limits = CartesianLimits(max_speed_mm_s, max_accel_mm_s2, max_jerk_mm_s3)
        traj = plan_trajectory(W, yaw_rad=math.radians(yaw_deg), tool_length_mm=tool_length_mm, cartesian_limits=limits)
        write_json(output, traj.to_dict())
    except (SpectralGraspError, ValueError, OSError) as e:
        _fail(e)
    cr, jr = traj.cartesian_report, traj.joint_report
    typer.echo(
        f"wrote {output}: {traj.time_from_start_s.size} samples at {traj.rate_hz:.0f} Hz, "
        f"{traj.duration_s:.2f} s; peak tool speed {cr.peak['velocity']:.0f} mm/s; "
        f"joints at {max(jr.ratio.values()) * 100:.0f} % of their limits"
        + (
            f"; slowed down for a limit between waypoints {list(traj.retimed_segments)}"
            if traj.retimed_segments
            else ""
        )
    )


@calibrate_app.command("robot")
def calibrate_robot(
    points_file: Path = typer.Argument(
        ..., help='JSON with "table_mm" and "robot_mm": the same marks as lists of x, y, z (mm).'
    ),
    output: Path = typer.Option(..., "--output", "-o", help="Robot calibration JSON to write."),
    max_rms_mm: float = typer.Option(
        MAX_RMS_MM, help="Refuse the fit when the RMS residual of the pairs kept is over this (mm)."
    ),
) -> None:
    """Fit the table-frame -> robot-base transform (Kabsch) from point pairs, checked: units, handedness,
    outliers dropped and named, the residual within --max-rms-mm; report the residual of every pair."""
    from spectralgrasp.motion.calibration import calibrate, parse_points

    try:
        P, Q, w = parse_points(_read_json(points_file, "points"), str(points_file))
        cal, dropped = calibrate(P, Q, w, max_rms_mm=max_rms_mm, source=str(points_file))
        cal.save(output)
    except (SpectralGraspError, ValueError) as e:
        _fail(e)
    kept = [i for i in range(P.shape[0]) if i not in dropped]
    for i, row in zip(kept, cal.points):
        typer.echo(f"  pair {i}: residual {row[6]:.3f} mm")
    for i in dropped:
        typer.echo(f"  pair {i}: dropped as an outlier")
    typer.echo(
        f"wrote {output}: {cal.n_points} pairs kept of {P.shape[0]}, RMS residual {cal.rms_residual_mm:.3f} mm, "
        f"worst {cal.max_residual_mm:.3f} mm (tolerance {max_rms_mm:g} mm)"
    )
