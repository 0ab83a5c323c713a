"""The robot interface every arm implements, simulated (MuJoCo) or real (a controller link).

lerobot's shape: `connect / get_observation / send_action / disconnect`. An action is one
set-point of a 100 Hz stream; the controller tracks it. Joint order is the arm's J1..J6.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np


@dataclass(frozen=True)
class RobotObservation:
    joint_positions_rad: np.ndarray  # (6,)
    joint_velocities_rad_s: np.ndarray  # (6,)
    tool_xyz_mm: np.ndarray  # (3,) tool centre point in the robot base frame
    timestamp_s: float  # on the controller's clock
    in_fault: bool = False  # the controller stopped itself (limit, e-stop, lost stream)
    fault_reason: str = ""


@dataclass(frozen=True)
class RobotAction:
    """One set-point: joint positions (what industrial streaming interfaces take)."""

    joint_positions_rad: np.ndarray  # (6,)
    joint_velocities_rad_s: np.ndarray | None = None  # feed-forward, optional


@runtime_checkable
class Robot(Protocol):
    joint_names: tuple[str, ...]

    def connect(self) -> None: ...

    def get_observation(self) -> RobotObservation: ...

    def send_action(self, action: RobotAction) -> None:
        """Queue one set-point; the controller reaches it one control period later."""

    def disconnect(self) -> None: ...
