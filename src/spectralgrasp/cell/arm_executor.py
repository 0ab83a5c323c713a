"""`ArmExecutor`: one pick with a 6-axis arm, on any `Robot` and any `SuctionCup`, simulated or real.

The executor talks to two devices only through their protocols: the arm (devices/robot.py `Robot`:
get_observation / send_action) and the cup's valve (devices/protocols.py `SuctionCup`, plus the
cup's part-present switch where it has one). So the same code drives the MuJoCo arm
(cell.sim_robot.SimRobot + the sim cell's valve) and a real controller (devices.robot_tcp.TcpRobot +
devices.suction_modbus.ModbusSuctionCup); cell.hil runs the second against the first on loopback.

The pick (cell.pick's waypoints, planned by motion.trajectory: tool-down LQT at the controller's
rate, IK per sample, in the robot base frame -- the table -> base transform is the layout's in the
simulation, the fitted `spectralgrasp calibrate robot` file on a real cell):
(1) from where the tool is to the approach point above the target, the cup switched on on arrival;
(2) the gradual descent, streamed sample by sample (IK per sample, warm-started) and stopped the
    moment the cup's part-present switch reports a ply on the net (a cup without that switch
    descends to the stand-off);
(3) lift, transit over the bin, release (cup off), retreat.
An unreachable target is skipped with the planner's reason before the arm moves.

Streaming follows the controller's clock, as streaming interfaces want (UR RTDE, KUKA RSI, ABB EGM:
the client answers each state packet with the next set-point): after each set-point the executor
waits for a state newer than the last one it saw -- at once for the simulated arm, whose
send_action steps the physics; one control period for a real controller -- so set-points are
never sent faster than the controller consumes them, whatever this machine's load. Checks, each a
typed error the loop's safety layer (cell.safety) turns into its safe state:
* no new state within `state_timeout_s` of wall time -> DeviceTimeout (a hung controller or link);
* the controller reports a fault -> DeviceError with its reason;
* the tool more than `max_tracking_error_mm` from the planned point -> DeviceError ("does not reach
  its set-point": a stalled joint, a collision);
* at the end of each planned motion the tool must be within `goal_tol_mm` of its goal within
  `goal_timeout_s` of controller time (holding the last set-point) -> else DeviceTimeout;
* every call to a device that is not simulated in this process runs under cell.safety's
  timeouts (GuardedRobot / GuardedSuction wrap a raw driver; a GuardedCell's are used as they are).
Durations are on the controller's clock (the observations' timestamps).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from spectralgrasp.cell.layout import CellLayout
from spectralgrasp.cell.pick import PickExecution, PickSettings
from spectralgrasp.cell.safety import GuardedRobot, GuardedSuction, in_process
from spectralgrasp.cell.sim_cell import SimSuctionCup
from spectralgrasp.cell.streaming import fresh_observation, robot_name, with_vias
from spectralgrasp.devices.robot import RobotAction, RobotObservation
from spectralgrasp.errors import DeviceError, DeviceTimeout, MotionError


@dataclass
class ArmExecutor:
    """One pick (module docstring). `cell` gives the layout (bins, heights, field of view) and, in a
    simulation, the truth the loop's bookkeeping records (`held_ids`); the devices default to the
    cell's (`cell.robot`, its valve through `SimSuctionCup(cell)`, which on a GuardedCell goes through
    the guarded valve). `calibration` (motion.calibration.RobotCalibration, or the cell's
    `calibration` attribute): the table -> base transform; None: the layout's."""

    cell: Any
    settings: PickSettings = field(default_factory=PickSettings)
    descend_speed_mm_s: float = 40.0
    retreat_mm: float = 30.0
    name: str = "6-axis arm (MZ04 class), LQT + IK"
    robot: Any = None
    cup: Any = None
    calibration: Any = None
    tool_length_mm: float | None = None
    state_timeout_s: float = 0.5  # wall time for the next state after a set-point
    max_tracking_error_mm: float = 25.0  # tool vs planned point
    goal_tol_mm: float = 3.0  # tool vs the goal at the end of a planned motion
    goal_timeout_s: float = 0.5  # controller time to get there, holding the last set-point

    def __post_init__(self) -> None:
        from spectralgrasp.motion.arm import DEFAULT_TOOL_LENGTH_MM
        from spectralgrasp.motion.kinematics import DownwardIK

        self.layout: CellLayout = self.cell.layout
        if self.tool_length_mm is None:
            self.tool_length_mm = float(getattr(self.cell, "tool_length_mm", DEFAULT_TOOL_LENGTH_MM))
        robot = self.robot if self.robot is not None else self.cell.robot
        if robot is None:
            raise DeviceError("arm executor", "no robot", "pass robot=..., or a cell with an arm (arm_cell)")
        if not isinstance(robot, GuardedRobot) and not in_process(robot):
            robot = GuardedRobot(robot, tool_length_mm=self.tool_length_mm, name=robot_name(robot))
        self.robot = robot
        if self.cup is None:
            self.cup = SimSuctionCup(self.cell)
            self.cup.connect()
        if not isinstance(self.cup, GuardedSuction):
            self.cup = GuardedSuction(
                self.cup, name=robot_name(self.cup) if hasattr(self.cup, "device") else "suction cup"
            )
        if self.calibration is None:
            self.calibration = getattr(self.cell, "calibration", None)
        self.ik = DownwardIK(self.tool_length_mm)
        self._last: RobotObservation | None = None

    # -- frames -----------------------------------------------------------------------------------
    def to_base(self, xyz_table_mm) -> np.ndarray:
        if self.calibration is not None:
            return self.calibration.table_to_robot(xyz_table_mm)
        return self.layout.table_to_base(xyz_table_mm)

    def to_table(self, xyz_base_mm) -> np.ndarray:
        if self.calibration is not None:
            return self.calibration.robot_to_table(xyz_base_mm)
        return self.layout.base_to_table(xyz_base_mm)

    # -- the devices ------------------------------------------------------------------------------
    @property
    def rate_hz(self) -> float:
        return float(getattr(self.robot, "stream_rate_hz", None) or 1.0 / self.cell.control_dt_s)

    def _observe(self) -> RobotObservation:
        self._last = self.robot.get_observation()
        return self._last

    def _step(self, q, dq=None, target_base_mm=None, errors: list | None = None, path: list | None = None):
        """One set-point, then the next state; the checks of the module docstring."""
        self.robot.send_action(RobotAction(q, dq))
        obs = fresh_observation(self.robot, self._last.timestamp_s, self.state_timeout_s)
        self._last = obs
        if obs.in_fault:
            raise DeviceError(
                robot_name(self.robot),
                f"controller fault: {obs.fault_reason}",
                "see the fault; Safety resets it on resume",
            )
        if target_base_mm is not None:
            err = float(np.linalg.norm(obs.tool_xyz_mm - target_base_mm))
            if err > self.max_tracking_error_mm:
                raise DeviceError(
                    robot_name(self.robot),
                    f"the arm does not reach its set-point: tool {err:.1f} mm "
                    f"from the planned point (limit {self.max_tracking_error_mm:g} mm)",
                    "check for a stalled joint or a collision",
                )
            if errors is not None:
                errors.append(err)
        if path is not None:
            path.append(self.to_table(obs.tool_xyz_mm))
        return obs

    def _reach(self, q_goal, goal_base_mm, errors, path) -> None:
        """Hold the last set-point until the tool is within goal_tol_mm of the goal (controller time)."""
        t0 = self._last.timestamp_s
        while True:
            err = float(np.linalg.norm(self._last.tool_xyz_mm - goal_base_mm))
            if err <= self.goal_tol_mm:
                return
            if self._last.timestamp_s - t0 > self.goal_timeout_s:
                raise DeviceTimeout(
                    robot_name(self.robot),
                    f"goal not reached: tool {err:.1f} mm from "
                    f"{np.round(goal_base_mm, 1).tolist()} mm after {self.goal_timeout_s:g} s "
                    f"(tolerance {self.goal_tol_mm:g} mm)",
                    "check for a collision or a blocked joint",
                )
            self._step(q_goal, None, goal_base_mm, errors, path)

    def _cup(self, on: bool) -> None:
        self.cup.set(on)

    def _part_present(self) -> bool:
        return self.cup.has_part_present and self.cup.part_present()

    def _stream(self, traj, events, path, errors, on_tick: Callable[[float], None] | None = None) -> None:
        """Send a planned trajectory sample by sample; fire its cup events on time; end at its goal."""
        pending = sorted(events, key=lambda e: e.time_s)
        for k in range(traj.positions_rad.shape[0]):
            t = float(traj.time_from_start_s[k])
            while pending and pending[0].time_s <= t + 1e-9:
                self._cup(pending.pop(0).name == "cup_on")
            self._step(traj.positions_rad[k], traj.velocities_rad_s[k], traj.xyz_mm[k], errors, path)
            if on_tick is not None:
                on_tick(t)
        self._reach(traj.positions_rad[-1], traj.xyz_mm[-1], errors, path)
        for e in pending:
            self._cup(e.name == "cup_on")

    def _held(self) -> tuple[str, ...]:
        held = getattr(self.cell, "held_ids", None)
        return tuple(held()) if callable(held) else ()

    # -- the pick ---------------------------------------------------------------------------------
    def execute(self, cell, pick_xy_mm, bin_name, on_fov_exit=None) -> PickExecution:
        from spectralgrasp.motion.trajectory import plan_trajectory

        lay, s = self.layout, self.settings
        L = self.tool_length_mm
        obs0 = self._observe()
        t_start = obs0.timestamp_s
        q0 = obs0.joint_positions_rad
        here = np.asarray(obs0.tool_xyz_mm, float)
        x, y = pick_xy_mm
        zt = lay.transit_height_mm
        above = self.to_base((x, y, zt))
        approach = self.to_base((x, y, s.approach_mm))
        bx, by = lay.bin(bin_name).centre_mm
        zr = s.release_height_mm if s.release_height_mm is not None else zt
        rate = self.rate_hz
        try:
            W1 = with_vias([here, above]) + [approach]
            to_pick = plan_trajectory(
                np.array(W1), q_start=q0, events=((len(W1) - 1, "cup_on"),), ik=self.ik, tool_length_mm=L, rate_hz=rate
            )
            # the descent's end must be reachable too, and the place motion from there
            low = self.to_base((x, y, s.standoff_mm))
            r_low = self.ik.solve(low, 0.0, to_pick.positions_rad[-1])
            if not r_low.ok:
                raise MotionError(f"stand-off point {np.round(low, 1).tolist()} mm: {r_low.reason}")
        except MotionError as e:
            return PickExecution(False, f"unreachable: {e}")
        path: list[np.ndarray] = []
        errors: list[float] = []
        self._stream(to_pick, to_pick.events, path, errors)
        # gradual descent, streamed; stops when a ply is on the net
        self._cup(True)
        q = to_pick.positions_rad[-1]
        dt = 1.0 / rate
        n = max(1, int(math.ceil((s.approach_mm - s.standoff_mm) / (self.descend_speed_mm_s * dt))))
        for k in range(1, n + 1):
            z = s.approach_mm + (s.standoff_mm - s.approach_mm) * k / n
            target = self.to_base((x, y, z))
            r = self.ik.solve(target, 0.0, q, tol_mm=0.02)
            if not r.ok:
                break
            q = r.q
            self._step(q, None, target, errors, path)
            if self._part_present():
                break
        for _ in range(int(round(s.suction_dwell_s / dt))):
            self._step(q)
        here = np.asarray(self._last.tool_xyz_mm, float)
        lift = self.to_base((x, y, zt))
        over_bin = self.to_base((bx, by, zt))
        release = self.to_base((bx, by, zr))
        retreat = self.to_base((bx, by, zr + self.retreat_mm))
        W = [here] + with_vias([lift, over_bin]) + ([release] if zr != zt else []) + [retreat]
        i_rel = len(W) - 2
        dwell = np.zeros(len(W))
        dwell[i_rel] = s.release_dwell_s
        try:
            place = plan_trajectory(
                np.array(W),
                q_start=self._last.joint_positions_rad,
                dwell_s=dwell,
                events=((i_rel, "cup_off"),),
                ik=self.ik,
                tool_length_mm=L,
                rate_hz=rate,
            )
        except MotionError as e:  # the piece is on the cup already: let it go where it is
            self._cup(False)
            return PickExecution(
                False,
                f"unreachable (place): {e}",
                self._last.timestamp_s - t_start,
                None,
                self._held(),
                max(errors, default=0.0),
                np.asarray(path),
            )
        t_lift = float(place.waypoint_times_s[1])
        t_off = next(e.time_s for e in place.events if e.name == "cup_off")
        state: dict[str, Any] = {"carried": None, "fov_exit": None}

        def tick(t: float) -> None:
            if state["carried"] is None and t >= t_lift:
                state["carried"] = self._held()
            # the cup is on until its cup_off event (no valve read per period on a real bus)
            if state["fov_exit"] is None and t < t_off - 1e-9 and not lay.in_field_of_view(path[-1]):
                state["fov_exit"] = self._last.timestamp_s - t_start
                if on_fov_exit is not None:
                    on_fov_exit()

        self._stream(place, place.events, path, errors, tick)
        return PickExecution(
            True,
            "",
            self._last.timestamp_s - t_start,
            state["fov_exit"],
            state["carried"] or (),
            max(errors, default=0.0),
            np.asarray(path),
        )
