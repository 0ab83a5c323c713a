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
* `ArmExecutor`: one pick with the arm. motion.trajectory plans tool-down LQT trajectories at 100 Hz
  with IK per sample in the robot base frame (the table -> base transform is the layout's; a real
  cell uses `spectralgrasp calibrate robot`): (1) from where the tool is to the approach point
  above the target, the cup switched on on arrival; (2) the gradual descent, streamed sample by
  sample (IK per sample, warm-started) and stopped the moment the cup's part-present switch reports
  a ply on the net; (3) lift, transit over the bin, release (cup off), retreat. The cup is driven
  through devices.protocols.SuctionCup (SimSuctionCup). An unreachable
  target is skipped with the planner's reason (errors.UnreachableError), before the arm moves.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from spectralgrasp.cell.cup import CupParams
from spectralgrasp.cell.layout import CellLayout
from spectralgrasp.cell.pick import PickExecution, PickSettings
from spectralgrasp.cell.robot import RobotAction, RobotObservation
from spectralgrasp.cell.sim_cell import SimCell, SimSuctionCup, cell_mjcf
from spectralgrasp.errors import DeviceError, MotionError
from spectralgrasp.world.scenes import TextileScene

ARM_PREFIX = "arm/"


def arm_cell(scene: TextileScene, layout: CellLayout | None = None, cup: CupParams | None = None,
             tool_length_mm: float | None = None) -> SimCell:
    """A SimCell with the arm attached and the cup on its tool (see the module docstring)."""
    import mujoco

    from spectralgrasp.motion.arm import DEFAULT_TOOL_LENGTH_MM, attach_arm

    layout = layout or CellLayout()
    cup = cup or CupParams()
    L = DEFAULT_TOOL_LENGTH_MM if tool_length_mm is None else float(tool_length_mm)
    spec = mujoco.MjSpec.from_string(cell_mjcf(scene, layout, cup, tool="arm"))
    yaw = layout.robot_base_yaw_rad
    attach_arm(spec, layout.robot_base_mm, (math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)), prefix=ARM_PREFIX,
               tool_length_mm=L)
    tool_body = spec.body(ARM_PREFIX + "tool")
    site = spec.site(ARM_PREFIX + "tool")
    # The cup frame: origin at the tool site, +z back up the tool (the site's z points out of the flange).
    body = tool_body.add_body(name="cup", pos=list(site.pos), quat=[0.0, 1.0, 0.0, 0.0])
    r, h = cup.radius_mm * 1e-3, cup.body_height_mm * 1e-3
    body.add_geom(name="cup_body", type=mujoco.mjtGeom.mjGEOM_CYLINDER, size=[r, h / 2, 0.0], pos=[0.0, 0.0, h / 2],
                  rgba=[0.8, 0.8, 0.85, 1.0], contype=2, conaffinity=2, mass=0.05)
    body.add_site(name="cup_face", pos=[0.0, 0.0, 0.0], size=[0.002, 0.002, 0.002])
    for p in scene.pieces:
        spec.add_equality(type=mujoco.mjtEq.mjEQ_WELD, name=f"w_{p.sample_id}", name1="cup", name2=f"p_{p.sample_id}",
                          objtype=mujoco.mjtObj.mjOBJ_BODY, active=False, solref=[0.004, 1.0])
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
    """The Robot interface (cell/robot.py) on the simulated arm."""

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
        return RobotObservation(d.qpos[self._qadr].copy(), d.qvel[self._dadr].copy(), self.tool_base_mm(),
                                float(d.time), bool(self._fault), self._fault)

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
    return [np.array([r * math.cos(ang_a + turn * k / (n + 1)), r * math.sin(ang_a + turn * k / (n + 1)), z])
            for k in range(1, n + 1)]


def _with_vias(points: list[np.ndarray]) -> list[np.ndarray]:
    out = [points[0]]
    for p in points[1:]:
        out += via_points(out[-1], p)
        out.append(p)
    return out


@dataclass
class ArmExecutor:
    """One pick with the simulated arm (module docstring)."""

    cell: SimCell
    settings: PickSettings = field(default_factory=PickSettings)
    descend_speed_mm_s: float = 40.0
    retreat_mm: float = 30.0
    name: str = "6-axis arm (MZ04 class), LQT + IK"

    def __post_init__(self) -> None:
        from spectralgrasp.motion.kinematics import DownwardIK

        self.robot: SimRobot = self.cell.robot
        self.layout: CellLayout = self.cell.layout
        # the cup through its device interface (devices.protocols.SuctionCup), as a real cell drives it
        self.cup = SimSuctionCup(self.cell)
        self.cup.connect()
        self.ik = DownwardIK(self.cell.tool_length_mm)

    def _stream(self, traj, t0: float, events, path, errors, on_tick=None) -> None:
        """Send a planned trajectory sample by sample; fire its cup events on time."""
        pending = sorted(events, key=lambda e: e.time_s)
        for k in range(traj.positions_rad.shape[0]):
            t = float(traj.time_from_start_s[k])
            while pending and pending[0].time_s <= t + 1e-9:
                self._cup(pending.pop(0).name == "cup_on")
            self.robot.send_action(RobotAction(traj.positions_rad[k], traj.velocities_rad_s[k]))
            obs = self.robot.get_observation()
            if obs.in_fault:
                raise DeviceError("simulated robot", obs.fault_reason)
            errors.append(float(np.linalg.norm(obs.tool_xyz_mm - traj.xyz_mm[k])))
            path.append(self.layout.base_to_table(obs.tool_xyz_mm))
            if on_tick is not None:
                on_tick(t)
        for e in pending:
            self._cup(e.name == "cup_on")

    def _cup(self, on: bool) -> None:
        self.cup.activate() if on else self.cup.release()

    def execute(self, cell, pick_xy_mm, bin_name, on_fov_exit=None) -> PickExecution:
        from spectralgrasp.motion.trajectory import TrajectoryEvent, plan_trajectory

        lay, s = self.layout, self.settings
        t_start = cell.time_s
        q0 = self.robot.get_observation().joint_positions_rad
        here = self.robot.tool_base_mm()
        x, y = pick_xy_mm
        zt = lay.transit_height_mm
        above = lay.table_to_base((x, y, zt))
        approach = lay.table_to_base((x, y, s.approach_mm))
        bx, by = lay.bin(bin_name).centre_mm
        zr = s.release_height_mm if s.release_height_mm is not None else zt
        try:
            W1 = _with_vias([here, above]) + [approach]
            to_pick = plan_trajectory(np.array(W1), q_start=q0, events=((len(W1) - 1, "cup_on"),), ik=self.ik,
                                      tool_length_mm=cell.tool_length_mm)
            # the descent's end must be reachable too, and the place motion from there
            low = lay.table_to_base((x, y, s.standoff_mm))
            r_low = self.ik.solve(low, 0.0, to_pick.positions_rad[-1])
            if not r_low.ok:
                raise MotionError(f"stand-off point {np.round(low, 1).tolist()} mm: {r_low.reason}")
        except MotionError as e:
            return PickExecution(False, f"unreachable: {e}")
        path: list[np.ndarray] = []
        errors: list[float] = []
        self._stream(to_pick, 0.0, to_pick.events, path, errors)
        # gradual descent, streamed; stops when a ply is on the net
        self._cup(True)
        q = to_pick.positions_rad[-1]
        dt = cell.control_dt_s
        n = max(1, int(math.ceil((s.approach_mm - s.standoff_mm) / (self.descend_speed_mm_s * dt))))
        for k in range(1, n + 1):
            z = s.approach_mm + (s.standoff_mm - s.approach_mm) * k / n
            target = lay.table_to_base((x, y, z))
            r = self.ik.solve(target, 0.0, q, tol_mm=0.02)
            if not r.ok:
                break
            q = r.q
            self.robot.send_action(RobotAction(q))
            obs = self.robot.get_observation()
            errors.append(float(np.linalg.norm(obs.tool_xyz_mm - target)))
            path.append(lay.base_to_table(obs.tool_xyz_mm))
            if self.cup.part_present():
                break
        for _ in range(int(round(s.suction_dwell_s / dt))):
            self.robot.send_action(RobotAction(q))
        here = self.robot.tool_base_mm()
        lift = lay.table_to_base((x, y, zt))
        over_bin = lay.table_to_base((bx, by, zt))
        release = lay.table_to_base((bx, by, zr))
        retreat = lay.table_to_base((bx, by, zr + self.retreat_mm))
        W = [here] + _with_vias([lift, over_bin]) + ([release] if zr != zt else []) + [retreat]
        i_rel = len(W) - 2
        dwell = np.zeros(len(W))
        dwell[i_rel] = s.release_dwell_s
        try:
            place = plan_trajectory(np.array(W), q_start=self.robot.get_observation().joint_positions_rad,
                                    dwell_s=dwell, events=((i_rel, "cup_off"),), ik=self.ik, tool_length_mm=cell.tool_length_mm)
        except MotionError as e:  # the piece is on the cup already: let it go where it is
            self._cup(False)
            return PickExecution(False, f"unreachable (place): {e}", cell.time_s - t_start, None, cell.held_ids(),
                                 max(errors, default=0.0), np.asarray(path))
        t_lift = float(place.waypoint_times_s[1])
        state = {"carried": None, "fov_exit": None}

        def tick(t: float) -> None:
            if state["carried"] is None and t >= t_lift:
                state["carried"] = cell.held_ids()
            if state["fov_exit"] is None and self.cup.is_active() and not lay.in_field_of_view(path[-1]):
                state["fov_exit"] = cell.time_s - t_start
                if on_fov_exit is not None:
                    on_fov_exit()

        self._stream(place, 0.0, place.events, path, errors, tick)
        return PickExecution(True, "", cell.time_s - t_start, state["fov_exit"], state["carried"] or (),
                             max(errors, default=0.0), np.asarray(path))
