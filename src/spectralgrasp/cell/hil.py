"""The loopback hardware-in-the-loop rig: the sorting loop on the REAL drivers, the world simulated.

What is real here: `devices.robot_tcp.TcpRobot` (SGARM/1 over a TCP socket on loopback) and
`devices.suction_modbus.ModbusSuctionCup` (pymodbus, RTU frames over a TCP socket), with every
timeout, retry, read-back and error path they have on a cell, driven by the one executor
(cell.arm_executor.ArmExecutor) through the loop's guards (cell.safety.GuardedCell). What is
simulated: the other end of both sockets.

* `SimArmController`: devices.fake_robot_controller's SGARM/1 controller (its protocol, joint and
  speed limits, e-stop, faults, mute) whose arm IS the MuJoCo arm of the sim cell
  (cell.sim_robot.SimRobot: the MZ04-class arm the planner plans for), not its own first-order
  UR5e-like model: each servo tick sends the latest accepted set-point to the MuJoCo position
  servos (velocity feed-forward from the set-points' difference, as streaming controllers
  interpolate) and steps the physics one control period; the STATE it pushes is the MuJoCo arm's
  joints, the tool point in the base frame and the simulated clock. A stalled joint
  (`Faults.stall_joint`) keeps its set-point where the joint is.
  Its clock: with `lockstep` (default) it steps as soon as a set-point arrives, and on its own
  every `1 / (rate x time_scale)` s of wall time when none does (the world runs on while the
  client plans, waits, or has gone quiet); so a slow, loaded machine stretches wall time, never
  the simulated motion. `lockstep=False` runs a fixed wall-clock servo period instead, as a real
  controller does. The executor synchronises on the pushed states either way.
* `FakeRelay` (devices.fake_modbus_relay, in this process) whose coil switches the MuJoCo cup's
  valve and whose discrete input 0 is the cup's part-present switch.
* `LoopbackCell`: what the loop sees of this world. The devices are the drivers; the truth the
  loop's bookkeeping reads (where each piece is, what the cup held, the pieces still on the table
  for the next kinematic scan) is the simulation's, read under the lock the controller steps it
  with. Time is the simulated clock; `settle(s)` waits until the controller has advanced the world
  by s (nothing but the controller steps it).

Still simulated, so not tested by the rig: the arm's real dynamics and controller, the valve's
and the switch's timing, the camera (scans are the oracle's kinematic ones), and the
camera-robot calibration (the rig's is the layout's exact transform unless one is passed).
"""

from __future__ import annotations

import threading
import time
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any, Callable, Iterator

import numpy as np

from spectralgrasp.devices.fake_robot_controller import FakeArmConfig, FakeRobotController, Faults, _Arm, _Connection
from spectralgrasp.devices.robot import RobotAction
from spectralgrasp.errors import DeviceError, FieldError


class LoopbackCell:
    """The simulated world behind the loopback drivers, as the loop and the safety layer see it."""

    def __init__(self, raw, robot=None, calibration=None):
        self.raw = raw
        self.lock = threading.RLock()
        self.robot = robot  # the driver (TcpRobot); GuardedCell wraps it
        self.calibration = calibration  # motion.calibration.RobotCalibration, or None: the layout's

    # the world's fixed facts
    @property
    def layout(self):
        return self.raw.layout

    @property
    def sample_ids(self):
        return self.raw.sample_ids

    @property
    def scene0(self):
        return self.raw.scene0

    @property
    def cup_params(self):
        return self.raw.cup_params

    @property
    def tool_length_mm(self) -> float:
        return self.raw.tool_length_mm

    @property
    def control_dt_s(self) -> float:
        return self.raw.control_dt_s

    @property
    def tool(self) -> str:
        return self.raw.tool

    # time: the controller's (the simulated clock)
    @property
    def time_s(self) -> float:
        with self.lock:
            return self.raw.time_s

    def settle(self, seconds: float = 0.5, wall_timeout_s: float | None = None) -> None:
        """Wait until the controller has advanced the world by `seconds` of simulated time."""
        t_end = self.time_s + seconds
        deadline = time.monotonic() + (wall_timeout_s if wall_timeout_s is not None else 10.0 + 10.0 * seconds)
        while self.time_s < t_end - 1e-9:
            if time.monotonic() > deadline:
                raise DeviceError(
                    "loopback rig",
                    f"the simulated world did not advance {seconds:g} s",
                    "the SimArmController steps it: is it running?",
                )
            time.sleep(0.002)

    def control_step(self) -> None:
        raise DeviceError(
            "loopback rig",
            "control_step: the controller steps this world",
            "drive the arm through the executor (ArmExecutor), not the kinematic cup",
        )

    def move_cup_to(self, xyz_mm) -> None:
        raise DeviceError("loopback rig", "move_cup_to: the cup is on the arm", "drive the arm through ArmExecutor")

    # the valve (the relay's coil switches it) and the truth
    def set_suction(self, on: bool) -> None:
        with self.lock:
            self.raw.set_suction(on)

    @property
    def suction_on(self) -> bool:
        with self.lock:
            return self.raw.suction_on

    def part_present(self) -> bool:
        with self.lock:
            return self.raw.part_present()

    def held_ids(self) -> tuple[str, ...]:
        with self.lock:
            return self.raw.held_ids()

    def cup_face_mm(self) -> np.ndarray:
        with self.lock:
            return self.raw.cup_face_mm().copy()

    def where(self, sample_id: str) -> str:
        with self.lock:
            return self.raw.where(sample_id)

    def piece_states(self):
        with self.lock:
            return self.raw.piece_states()

    def piece_state(self, sample_id: str):
        with self.lock:
            return self.raw.piece_state(sample_id)

    def current_scene(self):
        with self.lock:
            return self.raw.current_scene()

    @property
    def tool_path_mm(self) -> list[np.ndarray]:
        with self.lock:
            return list(self.raw.tool_path_mm)


class _SimArm(_Arm):
    """The fake controller's arm state, kept by the MuJoCo arm (see the module docstring)."""

    def __init__(self, cfg: FakeArmConfig, world: LoopbackCell):
        super().__init__(cfg)
        self.world = world
        self.sim = world.raw.robot  # cell.sim_robot.SimRobot
        obs = self.sim.get_observation()
        self.q, self.dq = obs.joint_positions_rad.copy(), obs.joint_velocities_rad_s.copy()
        self.setpoint = self.q.copy()
        self.tool_mm = np.asarray(obs.tool_xyz_mm, float).copy()
        self.t_s = float(obs.timestamp_s)
        self._ff = np.zeros(6)
        self.new_setpoint = threading.Event()

    def command(self, sp: np.ndarray) -> None:
        with self.lock:
            before = self.setpoint.copy()
        super().command(sp)
        with self.lock:
            if not self.fault and self.setpoint is sp:
                self._ff = (sp - before) * self.cfg.state_hz
        self.new_setpoint.set()

    def step(self, dt: float, stall_joint: int | None) -> None:
        with self.lock:
            sp = self.setpoint.copy()
            ff = None if self.fault else self._ff.copy()
            self._ff = np.zeros(6)
            if stall_joint is not None:  # the blocked joint stays where it is
                sp[stall_joint] = self.q[stall_joint]
                if ff is not None:
                    ff[stall_joint] = 0.0
        with self.world.lock:
            try:
                self.sim.send_action(RobotAction(sp, ff))
            except DeviceError as e:
                self.set_fault(f"DRIVE {e}")
                self.sim.reset_fault()
            obs = self.sim.get_observation()
        with self.lock:
            self.q, self.dq = obs.joint_positions_rad.copy(), obs.joint_velocities_rad_s.copy()
            self.tool_mm, self.t_s = np.asarray(obs.tool_xyz_mm, float).copy(), float(obs.timestamp_s)

    def state_line(self) -> str:
        with self.lock:
            q, dq, xyz, t, fault = self.q, self.dq, self.tool_mm, self.t_s, self.fault
        code = fault.split()[0] if fault else "0"
        nums = " ".join(f"{v:.6f}" for v in (*q, *dq, *xyz))
        return f"STATE {t:.6f} {nums} {code}"


class _SimConnection(_Connection):
    def _stream(self) -> None:  # the servo loop pushes the state after each step
        self.closed.wait()


def mz04_arm_config(q_start_rad, rate_hz: float) -> FakeArmConfig:
    """The controller's limits: the MZ04-class arm's (motion.arm), as the planner knows them."""
    from spectralgrasp.motion.arm import JOINT_LIMITS_RAD, JOINT_SPEED_LIMITS_RAD_S

    return FakeArmConfig(
        q_min_rad=tuple(JOINT_LIMITS_RAD[:, 0]),
        q_max_rad=tuple(JOINT_LIMITS_RAD[:, 1]),
        v_max_rad_s=tuple(JOINT_SPEED_LIMITS_RAD_S),
        q_start_rad=tuple(float(v) for v in q_start_rad),
        loop_hz=rate_hz,
        state_hz=rate_hz,
        model="MZ04-class-MuJoCo",
        firmware="sim-1",
    )


class SimArmController(FakeRobotController):
    """SGARM/1 on loopback whose arm is the sim cell's MuJoCo arm (module docstring)."""

    _connection_class = _SimConnection

    def __init__(
        self,
        world: LoopbackCell,
        port: int = 0,
        faults: Faults = Faults(),
        lockstep: bool = True,
        time_scale: float = 1.0,
        lifetime_s: float = 300.0,
    ):
        if not time_scale > 0:
            raise FieldError("cell.hil.SimArmController", "time_scale", "SimArmController: time_scale must be > 0")
        rate = 1.0 / world.control_dt_s
        q0 = world.raw.robot.get_observation().joint_positions_rad
        super().__init__(port=port, config=mz04_arm_config(q0, rate), faults=faults, lifetime_s=lifetime_s)
        self.world, self.lockstep, self.time_scale = world, lockstep, float(time_scale)
        self.arm = _SimArm(self.config, world)

    def clock_s(self) -> float:
        return self.arm.t_s

    def _servo_loop(self) -> None:
        period_s = 1.0 / self.config.state_hz
        wall_s = period_s / self.time_scale
        next_t = time.monotonic()
        while not self._stopped.is_set():
            if self.lockstep:
                self.arm.new_setpoint.wait(wall_s)
                self.arm.new_setpoint.clear()
            else:
                next_t += wall_s
                self._stopped.wait(max(0.0, next_t - time.monotonic()))
            if self._stopped.is_set():
                return
            self.arm.step(period_s, self.faults.stall_joint)
            if self.faults.mute:
                continue
            line = self.arm.state_line()
            for c in self._live_connections():
                if c.streaming and not c.closed.is_set():
                    c.send(line)


@dataclass
class LoopbackRig:
    raw: Any  # the SimCell with the arm (truth; do not step it while the rig runs)
    world: LoopbackCell
    controller: SimArmController
    relay: Any  # devices.fake_modbus_relay.FakeRelay
    robot: Any  # devices.robot_tcp.TcpRobot
    cup: Any  # devices.suction_modbus.ModbusSuctionCup
    cell: Any  # cell.safety.GuardedCell: what run_sorting and Safety get
    executor: Any  # cell.arm_executor.ArmExecutor over the drivers


@contextmanager
def loopback_rig(
    scene,
    *,
    lockstep: bool = True,
    time_scale: float = 4.0,
    limits=None,
    calibration=None,
    state_timeout_s: float = 0.5,
    cup_timeout_s: float = 0.3,
    cup_retries: int = 1,
    faults: Faults = Faults(),
    robot_port: int = 0,
    relay_port: int = 0,
    open_robot: Callable[[int], Any] | None = None,
    open_cup: Callable[[str], Any] | None = None,
) -> Iterator[LoopbackRig]:
    """The rig of the module docstring around `scene`; yields a LoopbackRig, stops everything after.

    The controller listens on `robot_port`, the relay on `relay_port` (0: free ports). The drivers
    come from `open_robot(port)` / `open_cup(url)` (e.g. built from a hardware TOML by
    devices.check.open_device), by default a TcpRobot and a ModbusSuctionCup with the cup's
    part-present switch on input 0. Default timeouts are wider than a cell's (`state_timeout_s`
    0.5 s, the guard's robot call twice that) because the controller, the relay and the client
    share this process and a loaded machine."""
    from spectralgrasp.cell.arm_executor import ArmExecutor
    from spectralgrasp.cell.safety import GuardedCell, SafetyLimits
    from spectralgrasp.cell.sim_robot import arm_cell
    from spectralgrasp.devices.fake_modbus_relay import FakeRelay, RelayState
    from spectralgrasp.devices.robot_tcp import TcpRobot
    from spectralgrasp.devices.suction_modbus import ModbusSuctionCup

    limits = limits or SafetyLimits(
        robot_timeout_s=2 * state_timeout_s, suction_timeout_s=(1 + cup_retries) * cup_timeout_s + 0.5
    )
    open_robot = open_robot or (
        lambda port: TcpRobot("127.0.0.1", port, timeout_s=1.0, state_timeout_s=state_timeout_s)
    )
    open_cup = open_cup or (
        lambda url: ModbusSuctionCup(url, part_present_input=0, timeout_s=cup_timeout_s, retries=cup_retries)
    )
    raw = arm_cell(scene)
    raw.settle(0.2)
    world = LoopbackCell(raw, calibration=calibration)
    state = RelayState(read_inputs=lambda: [world.part_present()])
    with (
        SimArmController(world, port=robot_port, faults=faults, lockstep=lockstep, time_scale=time_scale) as ctl,
        FakeRelay(state, port=relay_port) as relay,
    ):
        robot = open_robot(ctl.port)
        cup = open_cup(relay.url)
        coil = int(getattr(cup, "coil", 0))
        state.on_coil = lambda a, v: world.set_suction(v) if a == coil else None  # the valve's coil
        robot.connect()
        world.robot = robot
        try:
            cell = GuardedCell(world, suction=cup, limits=limits)  # connects the cup
            ex = ArmExecutor(
                cell,
                cup=cell.suction,
                calibration=calibration,
                state_timeout_s=2 * float(getattr(robot, "state_timeout_s", state_timeout_s)),
                name="SGARM/1 arm (TcpRobot) + Modbus cup (loopback rig), LQT + IK",
            )
            yield LoopbackRig(raw, world, ctl, relay, robot, cup, cell, ex)
        finally:
            robot.disconnect()
            cup.disconnect()
