"""The simulated arm: the MZ04-class arm in the cell, the Robot interface, and the arm's pick.

* `arm_cell(scene)`: the cell's MJCF (cell.sim_cell) with motion.arm's MZ04-class arm attached at the
  layout's robot base pose, the Bernoulli cup mounted on its `tool` site (the cup face = the tool
  centre point), one weld per piece for the cup's hold. Arm bodies are gravity-compensated (what an
  industrial controller does) and driven by the arm's position actuators (motion.arm.position_command:
  PD on the tracking error with velocity feed-forward).
* `SimRobot`: devices-style Robot (lerobot's connect / get_observation / send_action / disconnect).
  `send_action` sets the joint set-points and advances the physics one control period (10 ms,
  100 Hz streaming, as industrial streaming interfaces take set-points); the observation reports
  joints, the tool centre in the ROBOT BASE frame, the simulated clock, and a fault when a set-point
  leaves the joint range or the tracking error exceeds `max_tracking_error_mm`.
* `ArmExecutor` (cell.arm_executor) runs one pick with the arm through the Robot and
  SuctionCup protocols only, so the same executor drives this arm and a real controller.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from spectralgrasp.cell.cup import CupParams
from spectralgrasp.cell.layout import CellLayout
from spectralgrasp.cell.sim_cell import SimCell, cell_mjcf
from spectralgrasp.devices.robot import RobotAction, RobotObservation
from spectralgrasp.errors import DeviceError
from spectralgrasp.world.scenes import TextileScene

ARM_PREFIX = "arm/"


def arm_cell(
    scene: TextileScene,
    layout: CellLayout | None = None,
    cup: CupParams | None = None,
    tool_length_mm: float | None = None,
) -> SimCell:
    """A SimCell with the arm attached and the cup on its tool (see the module docstring)."""
    import mujoco

    from spectralgrasp.motion.arm import DEFAULT_TOOL_LENGTH_MM, attach_arm

    layout = layout or CellLayout()
    cup = cup or CupParams()
    L = DEFAULT_TOOL_LENGTH_MM if tool_length_mm is None else float(tool_length_mm)
    spec = mujoco.MjSpec.from_string(cell_mjcf(scene, layout, cup, tool="arm"))
    yaw = layout.robot_base_yaw_rad
    attach_arm(
        spec,
        layout.robot_base_mm,
        (math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)),
        prefix=ARM_PREFIX,
        tool_length_mm=L,
    )
    tool_body = spec.body(ARM_PREFIX + "tool")
    site = spec.site(ARM_PREFIX + "tool")
    # The cup frame: origin at the tool site, +z back up the tool (the site's z points out of the flange).
    body = tool_body.add_body(name="cup", pos=list(site.pos), quat=[0.0, 1.0, 0.0, 0.0])
    r, h = cup.radius_mm * 1e-3, cup.body_height_mm * 1e-3
    body.add_geom(
        name="cup_body",
        type=mujoco.mjtGeom.mjGEOM_CYLINDER,
        size=[r, h / 2, 0.0],
        pos=[0.0, 0.0, h / 2],
        rgba=[0.8, 0.8, 0.85, 1.0],
        contype=2,
        conaffinity=2,
        mass=0.05,
    )
    body.add_site(name="cup_face", pos=[0.0, 0.0, 0.0], size=[0.002, 0.002, 0.002])
    for p in scene.pieces:
        spec.add_equality(
            type=mujoco.mjtEq.mjEQ_WELD,
            name=f"w_{p.sample_id}",
            name1="cup",
            name2=f"p_{p.sample_id}",
            objtype=mujoco.mjtObj.mjOBJ_BODY,
            active=False,
            solref=[0.004, 1.0],
        )
    for b in spec.bodies:
        if b.name.startswith(ARM_PREFIX) or b.name == "cup":
            b.gravcomp = 1.0
    model = spec.compile()
    cell = SimCell(scene, layout, cup, tool="arm", model=model)
    cell.tool_length_mm = L
    robot = SimRobot(cell)
    robot.connect()
    robot.reset_to_tool_point(layout.table_to_base((*layout.ready_xy_mm, layout.transit_height_mm)))
    cell.robot = robot
    return cell


@dataclass
class SimRobot:
    """The Robot interface (devices/robot.py) on the simulated arm."""

    in_process: ClassVar[bool] = True  # no I/O: cell.safety calls it directly, without a timeout thread
    cell: SimCell
    max_tracking_error_mm: float = 25.0
    joint_names: tuple[str, ...] = ("J1", "J2", "J3", "J4", "J5", "J6")
    _connected: bool = False
    _fault: str = ""
    last_command: np.ndarray | None = None

    def __post_init__(self) -> None:
        import mujoco

        m = self.cell.model
        self._jnt = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, ARM_PREFIX + n) for n in self.joint_names]
        self._act = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, ARM_PREFIX + n) for n in self.joint_names]
        if min(self._jnt) < 0 or min(self._act) < 0:
            raise DeviceError("simulated robot", "the cell model has no arm joints/actuators", "build it with arm_cell")
        self._qadr = np.array([m.jnt_qposadr[j] for j in self._jnt])
        self._dadr = np.array([m.jnt_dofadr[j] for j in self._jnt])
        self._range = np.array([m.jnt_range[j] for j in self._jnt])
        self._tool = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, ARM_PREFIX + "tool")

    def connect(self) -> None:
        self._connected = True

    def disconnect(self) -> None:
        self._connected = False

    def _check(self) -> None:
        if not self._connected:
            raise DeviceError("simulated robot", "not connected", "call connect() first")

    def tool_base_mm(self) -> np.ndarray:
        return self.cell.layout.table_to_base(self.cell.data.site_xpos[self._tool] * 1e3)

    def get_observation(self) -> RobotObservation:
        self._check()
        d = self.cell.data
        return RobotObservation(
            d.qpos[self._qadr].copy(),
            d.qvel[self._dadr].copy(),
            self.tool_base_mm(),
            float(d.time),
            bool(self._fault),
            self._fault,
        )

    def send_action(self, action: RobotAction) -> None:
        self._check()
        if self._fault:
            raise DeviceError("simulated robot", f"in fault: {self._fault}", "clear it with reset_fault()")
        q = np.asarray(action.joint_positions_rad, float)
        if q.shape != (6,) or not np.all(np.isfinite(q)):
            raise DeviceError("simulated robot", f"set-point must be 6 finite joint angles, got {q!r}")
        out = (q < self._range[:, 0] - 1e-6) | (q > self._range[:, 1] + 1e-6)
        if out.any():
            self._fault = f"set-point outside the range of {', '.join(np.array(self.joint_names)[out])}"
            return
        from spectralgrasp.motion.arm import position_command

        # PD on the tracking error with velocity feed-forward through MuJoCo's position servo
        self.cell.data.ctrl[self._act] = position_command(self.cell.model, q, action.joint_velocities_rad_s, ARM_PREFIX)
        self.last_command = q
        self.cell.control_step()

    def reset_fault(self) -> None:
        self._fault = ""

    def reset_to_tool_point(self, xyz_base_mm) -> None:
        """Put the arm (at rest) where the tool is at a point (base frame, tool down): sim set-up only."""
        import mujoco

        from spectralgrasp.motion.kinematics import solve_ik

        r = solve_ik(xyz_base_mm, tool_length_mm=self.cell.tool_length_mm)
        if not r.ok:
            raise DeviceError("simulated robot", f"start point {xyz_base_mm} unreachable: {r.reason}")
        d = self.cell.data
        d.qpos[self._qadr] = r.q
        d.qvel[self._dadr] = 0.0
        d.ctrl[self._act] = r.q
        self.last_command = r.q
        mujoco.mj_forward(self.cell.model, d)
