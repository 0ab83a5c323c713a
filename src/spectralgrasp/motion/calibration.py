"""Camera-robot calibration: the rigid transform from the imager's table frame to the robot base.

Perception reports suction points in the table frame (origin at the PRISM's nadir point on the
table, x along the slit, y along the scan, z up, mm); the arm needs them in its base frame. With
n >= 3 non-collinear points known in both frames (the robot touches marks the imager sees, or the
imager sees a target the robot placed), the best rigid transform in the least-squares sense,
    p_robot ~ R p_table + t,
is the Kabsch solution: centre both point sets, find the rotation that best aligns them, then
t = mean(p_robot) - R mean(p_table). The rotation comes from scipy's
`Rotation.align_vectors` (an SVD, with the reflection case handled); the fit is rigid (no scale),
since both frames are in millimetres. Coplanar points (all on the table) are enough; collinear
ones are not (the rotation about their line is free) and are refused.

The residual (RMS and worst distance between R p_table + t and p_robot) says how well the pairs
agree: with independent noise sigma per axis on the pairs' difference, the expected RMS distance is
sigma * sqrt(3 - 6/n) (3n numbers, 6 fitted); a residual far above that means a mismatched pair.

The file (JSON, written atomically) has:
  format "spectralgrasp.robot_calibration", format_version 1,
  rotation_matrix (3 x 3), translation_mm (3), quaternion_xyzw (4),
  rms_residual_mm, max_residual_mm, n_points,
  points: [[x_table, y_table, z_table, x_robot, y_robot, z_robot, residual_mm], ...]
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass

import numpy as np

from spectralgrasp.errors import CalibrationError
from spectralgrasp.util_io import write_json

FORMAT_NAME = "spectralgrasp.robot_calibration"
FORMAT_VERSION = 1


@dataclass(frozen=True)
class RobotCalibration:
    """p_robot = rotation @ p_table + translation_mm (mm), with the fit's residuals."""

    rotation: np.ndarray  # (3, 3)
    translation_mm: np.ndarray  # (3,)
    rms_residual_mm: float = 0.0
    max_residual_mm: float = 0.0
    n_points: int = 0
    points: np.ndarray | None = None  # (n, 7): table xyz, robot xyz, residual

    def table_to_robot(self, p_table_mm) -> np.ndarray:
        p = np.asarray(p_table_mm, float)
        return p @ self.rotation.T + self.translation_mm

    def robot_to_table(self, p_robot_mm) -> np.ndarray:
        p = np.asarray(p_robot_mm, float)
        return (p - self.translation_mm) @ self.rotation

    def to_dict(self) -> dict:
        from scipy.spatial.transform import Rotation

        return {
            "format": FORMAT_NAME,
            "format_version": FORMAT_VERSION,
            "rotation_matrix": self.rotation.tolist(),
            "translation_mm": self.translation_mm.tolist(),
            "quaternion_xyzw": Rotation.from_matrix(self.rotation).as_quat().tolist(),
            "rms_residual_mm": float(self.rms_residual_mm),
            "max_residual_mm": float(self.max_residual_mm),
            "n_points": int(self.n_points),
            "points": [] if self.points is None else np.round(self.points, 6).tolist(),
        }

    @classmethod
    def from_dict(cls, d: dict, source: str = "robot calibration") -> "RobotCalibration":
        if d.get("format") != FORMAT_NAME:
            raise CalibrationError(
                f"{source}: field 'format': expected {FORMAT_NAME!r}, got {d.get('format')!r} "
                "(fix: write it with `spectralgrasp calibrate robot`)"
            )
        try:
            R = np.asarray(d["rotation_matrix"], float)
            t = np.asarray(d["translation_mm"], float)
        except KeyError as e:
            raise CalibrationError(f"{source}: field '{e.args[0]}': missing") from e
        if (
            R.shape != (3, 3)
            or t.shape != (3,)
            or not np.allclose(R @ R.T, np.eye(3), atol=1e-6)
            or np.linalg.det(R) < 0
        ):
            raise CalibrationError(
                f"{source}: field 'rotation_matrix' / 'translation_mm': not a 3 x 3 rotation and a 3-vector"
            )
        pts = np.asarray(d.get("points") or np.zeros((0, 7)), float).reshape(-1, 7)
        return cls(
            R,
            t,
            float(d.get("rms_residual_mm", 0.0)),
            float(d.get("max_residual_mm", 0.0)),
            int(d.get("n_points", pts.shape[0])),
            pts,
        )

    def save(self, path: str | os.PathLike) -> None:
        write_json(path, self.to_dict())


def load_robot_calibration(path: str | os.PathLike) -> RobotCalibration:
    try:
        d = json.loads(open(path).read())
    except OSError as e:
        raise CalibrationError(f"{path}: cannot read the robot calibration ({e.strerror})") from e
    except json.JSONDecodeError as e:
        raise CalibrationError(f"{path}: not valid JSON ({e})") from e
    return RobotCalibration.from_dict(d, str(path))


def fit_table_to_robot(table_mm, robot_mm, weights=None, source: str = "points") -> RobotCalibration:
    """Kabsch fit of p_robot = R p_table + t from paired points (n, 3) each, optional weights (n,)."""
    from scipy.spatial.transform import Rotation

    P = np.asarray(table_mm, float)
    Q = np.asarray(robot_mm, float)
    if P.ndim != 2 or P.shape[1] != 3 or Q.shape != P.shape:
        raise CalibrationError(
            f"{source}: field 'table_mm' / 'robot_mm': expected two lists of the same number of "
            f"[x, y, z] points, got shapes {P.shape} and {Q.shape}"
        )
    if P.shape[0] < 3:
        raise CalibrationError(
            f"{source}: field 'table_mm': {P.shape[0]} point pairs; at least 3 non-collinear "
            "are needed (fix: touch more marks)"
        )
    if not (np.all(np.isfinite(P)) and np.all(np.isfinite(Q))):
        raise CalibrationError(f"{source}: field 'table_mm' / 'robot_mm': every coordinate must be a finite number")
    w = np.ones(P.shape[0]) if weights is None else np.asarray(weights, float)
    if w.shape != (P.shape[0],) or np.any(w < 0) or w.sum() <= 0:
        raise CalibrationError(f"{source}: field 'weights': expected {P.shape[0]} non-negative numbers")
    cp = (w[:, None] * P).sum(0) / w.sum()
    cq = (w[:, None] * Q).sum(0) / w.sum()
    sv = np.linalg.svd(P - cp, compute_uv=False)
    if sv[0] <= 0 or sv[1] < 1e-3 * sv[0]:
        raise CalibrationError(
            f"{source}: field 'table_mm': the points are (nearly) collinear, so the rotation about "
            "their line is undetermined (fix: add points off that line)"
        )
    rot, _ = Rotation.align_vectors(Q - cq, P - cp, weights=w)
    R = rot.as_matrix()
    t = cq - R @ cp
    res = np.linalg.norm(P @ R.T + t - Q, axis=1)
    return RobotCalibration(
        R, t, float(np.sqrt(np.mean(res**2))), float(res.max()), int(P.shape[0]), np.column_stack([P, Q, res])
    )


def parse_points(d: dict, source: str = "points.json") -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """The points file: {"table_mm": [[x, y, z], ...], "robot_mm": [[x, y, z], ...], "weights": [...]?}:
    the same marks in the table frame (imager) and in the robot base frame (touched with the tool
    centre), row by row; weights optional."""
    if not isinstance(d, dict) or "table_mm" not in d or "robot_mm" not in d:
        raise CalibrationError(
            f"{source}: fields 'table_mm' and 'robot_mm' are required: "
            '{"table_mm": [[x, y, z], ...], "robot_mm": [[x, y, z], ...]}'
        )
    try:
        P = np.asarray(d["table_mm"], float)
        Q = np.asarray(d["robot_mm"], float)
        w = None if d.get("weights") is None else np.asarray(d["weights"], float)
    except (TypeError, ValueError) as e:
        raise CalibrationError(f"{source}: field 'table_mm' / 'robot_mm': not lists of numbers ({e})") from e
    return P, Q, w
