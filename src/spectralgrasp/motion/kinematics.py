"""Inverse kinematics for a downward suction tool, with mink (differential IK as a QP, daqp).

Why differential IK and not a closed form: the MZ04 has a spherical wrist and a closed form exists,
but the project prefers a maintained library over a hand-written solver, and mink gives joint limits
as QP constraints for free. One `solve` is a damped Gauss-Newton iteration: each step solves the QP
    min |J dq + e|^2 + mu |dq|^2   s.t. joint limits (mink.ConfigurationLimit), |dq_i| <= step cap
with e the 6-D pose error of the "tool" site (mink.FrameTask), until the tool is within `tol_mm`
and `tol_rad` of the target. The step cap (mink.VelocityLimit with dt = 1) keeps a far target from
flinging the arm across branches; the damping only shapes the steps, not the fixed point, so a
converged answer is exact to the tolerance.

The target is a tool-centre point (mm, robot base frame) with the tool's z axis straight down and its
x axis at `yaw_rad` about the base z (the cup is round; yaw only keeps J6 where we want it). The
answer's posture (elbow, wrist flip) is the one the iteration reaches from `q_init`: seed from the
previous sample along a trajectory and the branch stays put. A seed that stalls (a far one, the
iteration running into a joint limit) gets one retry from the ready pose turned about J1 to face
the target (the arm is planar about J1, so that seed is on the right side of the base).

Before iterating, cheap checks say why a target cannot work, so the caller can skip it with a reason:
not finite; outside the cell's workspace box (`Workspace`); wrist centre beyond the arm's reach or
inside the shoulder's dead zone. A target that passes them and still does not converge (a joint limit
in the way) is reported as such, with the residual error.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from spectralgrasp.errors import FieldError
from spectralgrasp.motion.arm import (
    DEFAULT_TOOL_LENGTH_MM,
    FLANGE_MM,
    JOINT_LIMITS_RAD,
    JOINT_NAMES,
    REACH_MM,
    SHOULDER_HEIGHT_MM,
    arm_model,
)

# The ready pose: upper arm vertical (J2 = +90 deg), forearm horizontal, wrist bent so the tool
# points down (J5 = -90 deg), 400 mm in front of the base. A good seed for table work.
READY_Q_RAD = np.deg2rad(np.array([0.0, 90.0, 0.0, 0.0, -90.0, 0.0]))


@dataclass(frozen=True)
class Workspace:
    """The box (robot base frame, mm) the tool centre may visit, and a minimal reach radius that
    keeps the wrist out of the column above the base (where J1 is singular)."""

    x_mm: tuple[float, float] = (-600.0, 600.0)
    y_mm: tuple[float, float] = (-600.0, 600.0)
    z_mm: tuple[float, float] = (-300.0, 700.0)
    min_radius_mm: float = 120.0  # horizontal distance of the tool from the J1 axis

    def violation(self, p_mm: np.ndarray) -> str:
        """Empty string if p is inside, else which bound it breaks."""
        for axis, (lo, hi), v in zip("xyz", (self.x_mm, self.y_mm, self.z_mm), p_mm):
            if v < lo or v > hi:
                return f"{axis} = {v:.1f} mm is outside the workspace [{lo:.0f}, {hi:.0f}] mm"
        r = math.hypot(p_mm[0], p_mm[1])
        if r < self.min_radius_mm:
            return (
                f"{r:.1f} mm from the J1 axis, closer than the workspace's {self.min_radius_mm:.0f} mm "
                f"(the wrist would pass over the base column)"
            )
        return ""


DEFAULT_WORKSPACE = Workspace()


@dataclass(frozen=True)
class IKResult:
    """q: joint angles J1..J6 (rad); ok: the tool is at the target within tolerance and q within the
    joint limits; reason: why not ('' when ok); error_mm / error_rad: the remaining tool position and
    orientation error; iterations: solver steps taken."""

    q: np.ndarray
    ok: bool
    reason: str
    error_mm: float
    error_rad: float = 0.0
    iterations: int = 0


def tool_down_rotation(yaw_rad: float) -> np.ndarray:
    """Rotation (base frame) of a tool whose z axis points straight down and whose x axis is at
    `yaw_rad` about the base z."""
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    # Columns: tool x = (c, s, 0), tool y = z cross x, tool z = (0, 0, -1).
    return np.array([[c, s, 0.0], [s, -c, 0.0], [0.0, 0.0, -1.0]])


def reach_violation(target_xyz_mm: np.ndarray, tool_length_mm: float) -> str:
    """Why a downward tool at this point is out of the arm's geometric reach ('' if it may be in).

    With the tool straight down the wrist centre sits tool_length + 72 mm above the tool centre; it
    must lie within 260 + |(25, 280)| mm of the shoulder (J2 axis, 340 mm up) and farther than the
    elbow can fold (||(25, 280)| - 260| plus a margin)."""
    wrist = np.asarray(target_xyz_mm, float) + np.array([0.0, 0.0, tool_length_mm + FLANGE_MM])
    dist = float(np.linalg.norm(wrist - np.array([0.0, 0.0, SHOULDER_HEIGHT_MM])))
    if dist > REACH_MM:
        return (
            f"beyond reach: the wrist centre would be {dist:.1f} mm from the shoulder, the arm "
            f"reaches {REACH_MM:.1f} mm"
        )
    fold_mm = abs(math.hypot(25.0, 280.0) - 260.0) + 40.0  # links cannot fold onto each other
    if dist < fold_mm:
        return f"too close to the shoulder: wrist centre {dist:.1f} mm from it (at least {fold_mm:.0f} mm)"
    return ""


def azimuth_seed(target_xyz_mm, yaw_rad: float = 0.0) -> np.ndarray:
    """The ready pose turned about J1 to face the target, J6 turned to keep the tool's yaw."""
    theta = math.atan2(target_xyz_mm[1], target_xyz_mm[0])
    q = READY_Q_RAD.copy()
    q[0] = theta
    # At the ready pose the tool x axis is at yaw J1 - J6.
    q[5] = math.remainder(theta - yaw_rad, 2 * math.pi)
    return np.clip(q, JOINT_LIMITS_RAD[:, 0] + 1e-6, JOINT_LIMITS_RAD[:, 1] - 1e-6)


class DownwardIK:
    """IK of the arm alone (its world frame is the robot base frame) for a downward tool.

    Holds a mink Configuration and tasks; reuse one instance (building it costs a model compile).
    Not thread-safe: one instance per thread."""

    def __init__(
        self,
        tool_length_mm: float = DEFAULT_TOOL_LENGTH_MM,
        workspace: Workspace = DEFAULT_WORKSPACE,
        step_cap_rad: float = 0.5,
        damping: float = 1e-6,
    ):
        import mink

        self.tool_length_mm = float(tool_length_mm)
        self.workspace = workspace
        self.model = arm_model(tool_length_mm)
        self._mink = mink
        self.configuration = mink.Configuration(self.model)
        self.task = mink.FrameTask("tool", "site", position_cost=1.0, orientation_cost=1.0, lm_damping=1e-6)
        self.limits = [
            mink.ConfigurationLimit(self.model, gain=0.95),
            mink.VelocityLimit(self.model, {n: step_cap_rad for n in JOINT_NAMES}),
        ]
        self.damping = damping
        self._site = self.model.site("tool").id

    def forward(self, q_rad) -> tuple[np.ndarray, np.ndarray]:
        """Tool centre (mm) and rotation of the tool site at joint angles q (MuJoCo FK)."""
        self.configuration.update(np.asarray(q_rad, float))
        d = self.configuration.data
        return d.site_xpos[self._site] * 1000.0, d.site_xmat[self._site].reshape(3, 3).copy()

    def _errors(self, p_mm: np.ndarray, R: np.ndarray) -> tuple[float, float]:
        d = self.configuration.data
        pos = float(np.linalg.norm(d.site_xpos[self._site] * 1000.0 - p_mm))
        Rc = d.site_xmat[self._site].reshape(3, 3)
        cos_angle = (np.trace(R.T @ Rc) - 1.0) / 2.0
        return pos, math.acos(min(1.0, max(-1.0, cos_angle)))

    def solve(
        self,
        target_xyz_mm,
        yaw_rad: float = 0.0,
        q_init=None,
        tol_mm: float = 0.01,
        tol_rad: float = 1e-4,
        max_iters: int = 60,
    ) -> IKResult:
        """Joint angles putting the tool centre at `target_xyz_mm` (base frame), tool down, yaw
        `yaw_rad`, starting from `q_init` (default: the ready pose turned to face the target); if
        that seed stalls, once more from the latter."""
        p = np.asarray(target_xyz_mm, dtype=float).reshape(-1)
        if p.shape != (3,) or not np.all(np.isfinite(p)):
            return IKResult(
                READY_Q_RAD.copy(), False, f"target {target_xyz_mm!r} is not a finite (x, y, z) in mm", math.inf
            )
        q0 = azimuth_seed(p, yaw_rad) if q_init is None else np.asarray(q_init, dtype=float).reshape(-1)
        if q0.shape != (6,) or not np.all(np.isfinite(q0)):
            raise FieldError(
                "motion.kinematics.DownwardIK.solve",
                "q_init",
                f"q_init: expected 6 finite joint angles in rad, got {q_init!r}",
            )
        for reason in (self.workspace.violation(p), reach_violation(p, self.tool_length_mm)):
            if reason:
                return IKResult(q0.copy(), False, reason, math.inf)
        first = self._iterate(p, yaw_rad, q0, tol_mm, tol_rad, max_iters)
        if first.ok or q_init is None:
            return first
        # A far seed can stall on a joint limit; the arm is planar about J1, so the ready posture
        # turned towards the target is a seed on the right side of the base.
        retry = self._iterate(p, yaw_rad, azimuth_seed(p, yaw_rad), tol_mm, tol_rad, max_iters)
        return retry if retry.ok or retry.error_mm < first.error_mm else first

    def _iterate(self, p, yaw_rad, q0, tol_mm, tol_rad, max_iters) -> IKResult:
        # mink's limits assume a start inside them: clip the seed (a hair inside).
        q = np.clip(q0, JOINT_LIMITS_RAD[:, 0] + 1e-6, JOINT_LIMITS_RAD[:, 1] - 1e-6)
        mink = self._mink
        R = tool_down_rotation(yaw_rad)
        self.task.set_target(mink.SE3.from_rotation_and_translation(mink.SO3.from_matrix(R), p / 1000.0))
        self.configuration.update(q)
        err_mm, err_rad = self._errors(p, R)
        it = 0
        while (err_mm > tol_mm or err_rad > tol_rad) and it < max_iters:
            try:
                v = mink.solve_ik(
                    self.configuration, [self.task], 1.0, "daqp", damping=self.damping, limits=self.limits
                )
            except mink.NoSolutionFound:
                break
            self.configuration.integrate_inplace(v, 1.0)
            err_mm, err_rad = self._errors(p, R)
            it += 1
        q = self.configuration.q.copy()
        if err_mm <= tol_mm and err_rad <= tol_rad:
            return IKResult(q, True, "", err_mm, err_rad, it)
        at_limit = [
            JOINT_NAMES[i] for i in range(6) if min(q[i] - JOINT_LIMITS_RAD[i, 0], JOINT_LIMITS_RAD[i, 1] - q[i]) < 1e-3
        ]
        why = f" ({', '.join(at_limit)} at the joint limit)" if at_limit else ""
        return IKResult(
            q,
            False,
            f"no joint solution reached{why}: {err_mm:.2f} mm / {math.degrees(err_rad):.2f} deg short after {it} steps",
            err_mm,
            err_rad,
            it,
        )


@lru_cache(maxsize=4)
def _solver(tool_length_mm: float, workspace: Workspace) -> DownwardIK:
    return DownwardIK(tool_length_mm, workspace)


def solve_ik(
    target_xyz_mm,
    yaw_rad: float = 0.0,
    q_init=None,
    *,
    tool_length_mm: float = DEFAULT_TOOL_LENGTH_MM,
    workspace: Workspace = DEFAULT_WORKSPACE,
    tol_mm: float = 0.01,
    max_iters: int = 60,
) -> IKResult:
    """IK for a downward tool: joint angles (rad, J1..J6) that put the tool centre at `target_xyz_mm`
    (robot base frame, mm) with yaw `yaw_rad`, seeded from `q_init` (default: the ready pose turned
    to face the target).

    Never raises for an unreachable target: returns `ok=False` and a `reason` (outside the
    workspace, beyond reach, joint limit in the way). Uses one cached solver per tool length and
    workspace (not thread-safe; build a `DownwardIK` per thread)."""
    return _solver(float(tool_length_mm), workspace).solve(
        target_xyz_mm, yaw_rad, q_init, tol_mm=tol_mm, max_iters=max_iters
    )


def forward_tool_mm(q_rad, *, tool_length_mm: float = DEFAULT_TOOL_LENGTH_MM) -> np.ndarray:
    """Tool centre (mm, base frame) at joint angles q (MuJoCo forward kinematics of the arm model)."""
    return _solver(float(tool_length_mm), DEFAULT_WORKSPACE).forward(q_rad)[0]


__all__ = [
    "DEFAULT_WORKSPACE",
    "DownwardIK",
    "azimuth_seed",
    "IKResult",
    "READY_Q_RAD",
    "Workspace",
    "forward_tool_mm",
    "reach_violation",
    "solve_ik",
    "tool_down_rotation",
]
