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

`calibrate` (what `spectralgrasp calibrate robot` runs) does not trust the pairs blindly:
* units: both point sets must have the same spread about their centroids (a rigid fit keeps
  distances); robot points in metres (0.001 x), inches (1/25.4) or any scale off by more than
  `MAX_SCALE_ERROR` are refused, naming the likely unit;
* handedness: a frame with one axis flipped fits a reflection far better than any rotation; that is
  refused (a rotation cannot represent it, so the fit would be silently wrong by tens of mm);
* outliers: a pair whose residual is more than `OUTLIER_FACTOR` x the median residual of the others
  (and over `OUTLIER_FLOOR_MM`) is dropped and named, one at a time, at most a third of the pairs;
* tolerance: the RMS residual of the pairs kept must be at most `max_rms_mm` (default
  `MAX_RMS_MM`), else the fit is refused. Loading a file checks its recorded residual against the
  same tolerance (`hw check`, `hw sort`).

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
MAX_RMS_MM = 2.0  # a suction point this far off still lands the 30 mm cup on a ~50 mm piece
MAX_SCALE_ERROR = 0.05  # the two spreads may differ by 5 % (touching noise on a small pattern)
OUTLIER_FACTOR = 5.0
OUTLIER_FLOOR_MM = 1.0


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

    def check(self, max_rms_mm: float = MAX_RMS_MM, source: str = "robot calibration") -> None:
        """Refuse a calibration whose recorded residual is over the tolerance."""
        if not np.isfinite(self.rms_residual_mm) or self.rms_residual_mm > max_rms_mm:
            raise CalibrationError(
                f"{source}: field 'rms_residual_mm': {self.rms_residual_mm:.2f} mm is over the tolerance "
                f"of {max_rms_mm:g} mm (fix: touch the marks again and run spectralgrasp calibrate robot)"
            )


def load_robot_calibration(path: str | os.PathLike, max_rms_mm: float | None = MAX_RMS_MM) -> RobotCalibration:
    """The calibration in `path`, checked against `max_rms_mm` (None: not checked)."""
    try:
        d = json.loads(open(path).read())
    except OSError as e:
        raise CalibrationError(f"{path}: cannot read the robot calibration ({e.strerror})") from e
    except json.JSONDecodeError as e:
        raise CalibrationError(f"{path}: not valid JSON ({e})") from e
    cal = RobotCalibration.from_dict(d, str(path))
    if max_rms_mm is not None:
        cal.check(max_rms_mm, str(path))
    return cal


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


def _spread(X: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.sum((X - X.mean(0)) ** 2, axis=1))))


_UNITS = ((1e-3, "metres"), (1e-2, "centimetres"), (1 / 25.4, "inches"), (1e3, "micrometres"))


def calibrate(
    table_mm, robot_mm, weights=None, max_rms_mm: float = MAX_RMS_MM, source: str = "points"
) -> tuple[RobotCalibration, list[int]]:
    """The checked fit (module docstring): (calibration of the pairs kept, indices of the outliers dropped)."""
    P = np.asarray(table_mm, float)
    Q = np.asarray(robot_mm, float)
    cal = fit_table_to_robot(P, Q, weights, source)  # shape, count, finiteness, collinearity
    if not (np.isfinite(max_rms_mm) and max_rms_mm > 0):
        raise CalibrationError(f"{source}: field 'max_rms_mm': must be a positive number of mm, got {max_rms_mm}")
    scale = _spread(Q) / _spread(P)
    if abs(scale - 1.0) > MAX_SCALE_ERROR:
        unit = min(_UNITS, key=lambda u: abs(np.log(scale / u[0])))
        likely = f"; the robot points look like {unit[1]}" if abs(np.log(scale / unit[0])) < 0.1 else ""
        raise CalibrationError(
            f"{source}: field 'robot_mm': its points spread {scale:.4g} x as far as the table points{likely} "
            "(a rigid fit keeps distances; fix: give both in millimetres)"
        )
    # handedness: the best orthogonal map (reflections allowed) against the best rotation
    cp, cq = P.mean(0), Q.mean(0)
    u, _, vt = np.linalg.svd((Q - cq).T @ (P - cp))
    if np.linalg.det(u @ vt) < 0:
        M = u @ vt
        mirrored_rms = float(np.sqrt(np.mean(np.sum(((P - cp) @ M.T - (Q - cq)) ** 2, axis=1))))
        if mirrored_rms < 0.5 * cal.rms_residual_mm and cal.rms_residual_mm > max_rms_mm:
            raise CalibrationError(
                f"{source}: field 'robot_mm': the pairs fit a mirrored frame (RMS {mirrored_rms:.2f} mm) far better "
                f"than any rotation ({cal.rms_residual_mm:.2f} mm): one axis is flipped (fix: check the robot "
                "frame's axes, or the order of x and y)"
            )
    keep = list(range(P.shape[0]))
    w = None if weights is None else np.asarray(weights, float)
    dropped: list[int] = []
    while len(keep) > 3 and len(dropped) < P.shape[0] // 3:
        assert cal.points is not None  # fit_table_to_robot always records them
        res = cal.points[:, 6]
        worst = int(np.argmax(res))
        others = np.delete(res, worst)
        if res[worst] <= max(OUTLIER_FACTOR * float(np.median(others)), OUTLIER_FLOOR_MM):
            break
        dropped.append(keep.pop(worst))
        cal = fit_table_to_robot(P[keep], Q[keep], None if w is None else w[keep], source)
    if cal.rms_residual_mm > max_rms_mm:
        raise CalibrationError(
            f"{source}: field 'robot_mm': RMS residual {cal.rms_residual_mm:.2f} mm over the tolerance of "
            f"{max_rms_mm:g} mm (worst pair {cal.max_residual_mm:.2f} mm"
            + (f", after dropping pairs {dropped}" if dropped else "")
            + "; fix: touch the marks again, or check that the pairs are in the same order)"
        )
    return cal, dropped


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
