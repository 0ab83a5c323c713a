"""Streaming set-points to an arm, and the paths they follow round its base.

Shared by the pick executor (cell.arm_executor) and the safe-state move (cell.safety), so neither
imports the other. `stream_positions` sends one set-point per controller state: after each it waits
for a state newer than the last one seen (at once for the simulated arm, whose send_action steps
the physics; one control period for a real controller), so set-points are never sent faster than
the controller consumes them, whatever this machine's load.
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np

from spectralgrasp.devices.robot import RobotAction, RobotObservation
from spectralgrasp.errors import DeviceError, DeviceTimeout


def via_points(a_mm: np.ndarray, b_mm: np.ndarray, min_radius_mm: float = 220.0) -> list[np.ndarray]:
    """Points to insert between a and b (base frame) so the tool keeps `min_radius_mm` from the J1 axis.

    A straight Cartesian line between two points on either side of the base passes over the base
    column, where a downward tool has no joint solution; going round it on an arc (points every
    ~35 deg at the larger of the two radii) is what a teach-pendant programmer would do.
    """
    a, b = np.asarray(a_mm, float), np.asarray(b_mm, float)
    d = b[:2] - a[:2]
    t = float(np.clip(-(a[:2] @ d) / max(d @ d, 1e-9), 0.0, 1.0))
    if np.linalg.norm(a[:2] + t * d) >= min_radius_mm:
        return []
    ang_a, ang_b = math.atan2(a[1], a[0]), math.atan2(b[1], b[0])
    turn = (ang_b - ang_a + math.pi) % (2 * math.pi) - math.pi
    r = max(np.hypot(*a[:2]), np.hypot(*b[:2]), min_radius_mm + 10.0)
    z = max(a[2], b[2])
    n = max(1, int(abs(turn) // math.radians(35.0)))
    return [
        np.array([r * math.cos(ang_a + turn * k / (n + 1)), r * math.sin(ang_a + turn * k / (n + 1)), z])
        for k in range(1, n + 1)
    ]


def with_vias(points: list[np.ndarray]) -> list[np.ndarray]:
    out = [points[0]]
    for p in points[1:]:
        out += via_points(out[-1], p)
        out.append(p)
    return out


def robot_name(robot: Any) -> str:
    return str(getattr(robot, "name", None) or getattr(robot, "device", None) or type(robot).__name__)


def fresh_observation(robot, after_s: float, timeout_s: float) -> RobotObservation:
    """The first observation stamped later than `after_s` (controller clock); DeviceTimeout if none
    comes within `timeout_s` of wall time."""
    deadline = time.monotonic() + timeout_s
    while True:
        obs = robot.get_observation()
        if obs.timestamp_s > after_s:
            return obs
        if time.monotonic() > deadline:
            raise DeviceTimeout(
                robot_name(robot),
                f"no new state within {timeout_s:g} s after a set-point "
                f"(last state at {obs.timestamp_s:.3f} s on the controller's clock)",
                "check the controller and the link; the arm holds without set-points",
            )
        time.sleep(0.0005)


def stream_positions(
    robot, positions_rad: np.ndarray, velocities_rad_s: np.ndarray | None = None, state_timeout_s: float = 0.5
) -> RobotObservation | None:
    """Send set-points one per controller state (see the module docstring); raise on a fault.
    The safe-state move (cell.safety) streams this way too."""
    obs = robot.get_observation()
    for k in range(len(positions_rad)):
        robot.send_action(RobotAction(positions_rad[k], None if velocities_rad_s is None else velocities_rad_s[k]))
        obs = fresh_observation(robot, obs.timestamp_s, state_timeout_s)
        if obs.in_fault:
            raise DeviceError(
                robot_name(robot), f"controller fault: {obs.fault_reason}", "see the fault; Safety resets it on resume"
            )
    return obs
