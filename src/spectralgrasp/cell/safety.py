"""Faults end safe: a timeout on every device call, the cell's safe state, and resuming from it.

What can go wrong on a real cell, and where it is caught:

* a device that hangs (a Modbus relay that stops answering, a camera whose stream stalls): every
  device call goes through `call_with_timeout`, which runs it on the device's worker thread and
  raises `DeviceTimeout` naming the device and the call when it has not returned in time (the
  drivers have their own protocol timeouts; this is the backstop for a call that blocks anyway --
  the hung thread is abandoned, a new one serves the next call). A simulated device living in this
  process (its class says `in_process = True`: SimSuctionCup, SimRobot) cannot block on I/O and is called directly;
* a device that answers wrongly (a Modbus exception, a dropped link, a frame-drop or encoder
  check that fails): the drivers raise `DeviceError` / `StreamError`; the suction valve is read
  back after each switch (`GuardedSuction`);
* the arm (`GuardedRobot`, the controller's side of the robot link): a set-point whose tool point
  leaves the workspace box is refused before it is sent; a software e-stop refuses every
  set-point until it is cleared; a controller fault, or a tool that does not follow its set-point
  (tracking error over `max_tracking_error_mm`: a stalled joint, a collision), raises;
* the piece (`GuardedCell`): the cup's part-present switch going off with the valve still on,
  before the release, is a dropped piece.

Each raises a typed error out of the pick or the scan; `cell.loop.run_sorting(safety=...)` hands
it to `Safety.on_fault`, which puts the cell in its SAFE STATE -- (1) scan stopped (camera and
servo `stop()` where the scanner has them), (2) cup off (the valve released and read back),
(3) arm to the safe pose (the ready pose above the parking spot, out of the field of view) unless
the e-stop is engaged, in which case it stays where it stopped -- and returns the fault: where it
happened, the device, the error, the steps taken. The policy decides whether the loop resumes
(a transient device fault, up to `max_resumes` per run: clear the robot's fault, rescan, go on)
or stops with the cause as its stop reason (a workspace-limit fault is not resumed -- the same plan
would break the limit again; an e-stop is never resumed by software: an operator
clears it with `Safety.clear_estop()` and runs the loop again). Either way the loop's accounting
then gives every piece its outcome.
"""

from __future__ import annotations

import dataclasses
import math
import queue
import threading
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np

from spectralgrasp.cell.sim_cell import SimSuctionCup
from spectralgrasp.cell.streaming import stream_positions, with_vias
from spectralgrasp.devices.robot import RobotAction, RobotObservation
from spectralgrasp.errors import (
    DeviceError,
    DeviceTimeout,
    DroppedPieceError,
    EStopError,
    SpectralGraspError,
    WorkspaceError,
)


# -- timeouts ---------------------------------------------------------------------------------------
class DeviceWorker:
    """Runs one device's calls on its own thread so a call that blocks can be timed out."""

    def __init__(self, device: str):
        self.device = device
        self._q: queue.Queue | None = None

    def _start(self) -> None:
        q: queue.Queue = queue.Queue()

        def serve() -> None:
            while True:
                job = q.get()
                if job is None:
                    return
                fn, args, box, done = job
                try:
                    box["value"] = fn(*args)
                except BaseException as e:  # noqa: BLE001 -- handed back to the caller's thread
                    box["error"] = e
                done.set()

        threading.Thread(target=serve, name=f"device:{self.device}", daemon=True).start()
        self._q = q

    def call(self, what: str, fn: Callable, *args, timeout_s: float | None) -> Any:
        if timeout_s is None:
            return fn(*args)
        if self._q is None:
            self._start()
        box: dict[str, Any] = {}
        done = threading.Event()
        self._q.put((fn, args, box, done))
        if not done.wait(timeout_s):
            self._q = None  # abandon the hung thread; the next call gets a fresh one
            raise DeviceTimeout(
                self.device,
                f"{what} did not return within {timeout_s:g} s",
                "check the device's power and link; the cell went to its safe state",
            )
        if "error" in box:
            raise box["error"]
        return box.get("value")

    def close(self) -> None:
        if self._q is not None:
            self._q.put(None)
            self._q = None


_WORKERS: dict[str, DeviceWorker] = {}


def in_process(device_obj) -> bool:
    """A simulated device living in this process (no I/O, cannot hang): its calls run directly,
    without the worker thread's hand-off (~0.05 ms idle, milliseconds on a loaded machine, which at
    one part-present poll per 10 ms control period would dominate a simulated pick)."""
    return bool(getattr(device_obj, "in_process", False))


def call_with_timeout(device: str, what: str, fn: Callable, *args, timeout_s: float | None = 1.0) -> Any:
    """`fn(*args)` on `device`'s worker thread; DeviceTimeout if it has not returned in `timeout_s`
    (None: call directly)."""
    w = _WORKERS.get(device)
    if w is None:
        w = _WORKERS[device] = DeviceWorker(device)
    return w.call(what, fn, *args, timeout_s=timeout_s)


# -- guarded devices --------------------------------------------------------------------------------
@dataclass(frozen=True)
class SafetyLimits:
    suction_timeout_s: float = 0.5  # the release's relay answers in ~10 ms at 38400 baud
    robot_timeout_s: float = 0.1  # ten control periods of the 100 Hz stream
    scan_timeout_s: float = 120.0  # one sweep (2.4 s simulated; the simulator's wall time is longer)
    max_tracking_error_mm: float = 25.0  # tool vs its set-point (SimRobot's own fault threshold)
    max_resumes: int = 3  # transient faults resumed per run, then the run stops
    safe_speed_mm_s: float = 300.0  # kinematic cup's move to the safe pose


class GuardedSuction:
    """A SuctionCup with a timeout on every call and the valve read back after each switch."""

    def __init__(self, inner, name: str = "suction cup", timeout_s: float = 0.5):
        self.inner, self.name = inner, name
        self.timeout_s = None if in_process(inner) else timeout_s

    def _call(self, what: str, *args):
        return call_with_timeout(self.name, what, getattr(self.inner, what), *args, timeout_s=self.timeout_s)

    def connect(self) -> None:
        self._call("connect")

    def disconnect(self) -> None:
        self._call("disconnect")

    def set(self, on: bool) -> None:
        self._call("activate" if on else "release")
        state = bool(self._call("is_active"))
        if state != on:
            raise DeviceError(
                self.name,
                f"valve reads {'on' if state else 'off'} after it was switched {'on' if on else 'off'}",
                "check the relay's wiring and coil address",
            )

    def is_active(self) -> bool:
        return bool(self._call("is_active"))

    @property
    def has_part_present(self) -> bool:
        """Whether the cup has a part-present switch to read (a ModbusSuctionCup needs its input wired)."""
        return callable(getattr(self.inner, "part_present", None)) and bool(
            getattr(self.inner, "has_part_present", True)
        )

    def part_present(self) -> bool:
        return bool(self._call("part_present"))


class GuardedRobot:
    """The controller's checks in front of a Robot: workspace limits, software e-stop, faults, tracking.

    Implements the Robot protocol (devices/robot.py); everything else (tool_base_mm, reset_fault, ...)
    passes through to the robot it wraps.
    """

    def __init__(
        self,
        inner,
        workspace=None,
        tool_length_mm: float | None = None,
        limits: SafetyLimits = SafetyLimits(),
        name: str = "robot",
        watch: Callable[[], None] | None = None,
    ):
        from spectralgrasp.motion.arm import DEFAULT_TOOL_LENGTH_MM
        from spectralgrasp.motion.kinematics import DEFAULT_WORKSPACE

        self.inner = inner
        self.workspace = workspace or DEFAULT_WORKSPACE
        self.tool_length_mm = DEFAULT_TOOL_LENGTH_MM if tool_length_mm is None else tool_length_mm
        self.limits = limits
        self.name = name
        self.watch = watch
        self.estop_reason = ""
        self._timeout_s = None if in_process(inner) else limits.robot_timeout_s

    def __getattr__(self, item):
        return getattr(self.inner, item)

    @property
    def joint_names(self):
        return self.inner.joint_names

    def estop(self, reason: str = "software e-stop") -> None:
        self.estop_reason = reason or "software e-stop"

    def clear_estop(self) -> None:
        self.estop_reason = ""

    def connect(self) -> None:
        call_with_timeout(self.name, "connect", self.inner.connect, timeout_s=self._timeout_s and self._timeout_s * 10)

    def disconnect(self) -> None:
        call_with_timeout(
            self.name, "disconnect", self.inner.disconnect, timeout_s=self._timeout_s and self._timeout_s * 10
        )

    def get_observation(self) -> RobotObservation:
        return call_with_timeout(self.name, "get_observation", self.inner.get_observation, timeout_s=self._timeout_s)

    def check_setpoint(self, q_rad) -> np.ndarray:
        """The tool point (base frame, mm) of a set-point, or WorkspaceError / EStopError."""
        from spectralgrasp.motion.kinematics import forward_tool_mm

        if self.estop_reason:
            raise EStopError(
                self.name,
                f"e-stop engaged ({self.estop_reason}): set-point refused",
                "find the cause, then Safety.clear_estop() and resume",
            )
        p = forward_tool_mm(np.asarray(q_rad, float), tool_length_mm=self.tool_length_mm)
        why = self.workspace.violation(p)
        if why:
            raise WorkspaceError(
                self.name,
                f"set-point refused: tool at {np.round(p, 1).tolist()} mm, {why}",
                "plan inside the workspace limits (motion.kinematics.Workspace)",
            )
        return p

    def send_action(self, action: RobotAction) -> None:
        p = self.check_setpoint(action.joint_positions_rad)
        call_with_timeout(self.name, "send_action", self.inner.send_action, action, timeout_s=self._timeout_s)
        obs = self.get_observation()
        if obs.in_fault:
            raise DeviceError(
                self.name, f"controller fault: {obs.fault_reason}", "see the fault; Safety resets it on resume"
            )
        err = float(np.linalg.norm(np.asarray(obs.tool_xyz_mm) - p))
        if err > self.limits.max_tracking_error_mm:
            raise DeviceError(
                self.name,
                f"the arm does not reach its set-point: tool {err:.1f} mm from it "
                f"(limit {self.limits.max_tracking_error_mm:g} mm)",
                "check for a stalled joint or a collision",
            )
        if self.watch is not None:
            self.watch()


class GuardedCell:
    """The cell as the loop and the executors see it, with every device call guarded.

    Wraps a SimCell (or a real cell with the same methods): the cup valve through `GuardedSuction`
    (default: the simulated valve, cell.sim_cell.SimSuctionCup), the arm through `GuardedRobot`, the
    kinematic cup's moves through the same workspace and e-stop checks, and the dropped-piece
    watch on every control period. Everything else passes through.
    """

    def __init__(self, cell, suction=None, limits: SafetyLimits = SafetyLimits(), workspace=None):
        self.__dict__["_cell"] = cell
        self.limits = limits
        inner = suction if suction is not None else SimSuctionCup(cell)
        self.suction = GuardedSuction(inner, timeout_s=limits.suction_timeout_s)
        self.suction.connect()
        self._holding = False
        self.robot = None
        if getattr(cell, "robot", None) is not None:
            self.robot = GuardedRobot(
                cell.robot, workspace, getattr(cell, "tool_length_mm", None), limits, watch=self.check_hold
            )
        self._workspace = workspace
        self._estop = ""

    def __getattr__(self, item):
        return getattr(self.__dict__["_cell"], item)

    @property
    def raw(self):
        return self._cell

    @property
    def suction_on(self) -> bool:
        return self._cell.suction_on

    def set_suction(self, on: bool) -> None:
        self.suction.set(on)
        self._holding = False

    def part_present(self) -> bool:
        return self.suction.part_present()

    def check_hold(self) -> None:
        """Dropped-piece watch: the switch went off with the valve on, after a piece was held
        (no watch for a cup without a part-present switch)."""
        if not self._cell.suction_on or not self.suction.has_part_present:
            self._holding = False
            return
        present = self.part_present()
        if present:
            self._holding = True
        elif self._holding:
            self._holding = False
            raise DroppedPieceError(
                "suction cup",
                "the piece fell off the cup before the release (part-present switch off with the valve on)",
                "check the air supply and the cup's seal; the piece is accounted for where it fell",
            )

    def move_cup_to(self, xyz_mm) -> None:
        from spectralgrasp.motion.kinematics import DEFAULT_WORKSPACE

        # the kinematic cup has no arm: the workspace box holds, the base column's keep-out does not
        ws = dataclasses.replace(self._workspace or DEFAULT_WORKSPACE, min_radius_mm=0.0)
        if self.robot is None and getattr(self, "_estop", ""):
            raise EStopError("kinematic cup", f"e-stop engaged ({self._estop}): move refused", "Safety.clear_estop()")
        p = self._cell.layout.table_to_base(np.asarray(xyz_mm, float))
        why = ws.violation(p)
        if why:
            raise WorkspaceError("kinematic cup", f"move refused: {why}", "plan inside the workspace limits")
        self._cell.move_cup_to(xyz_mm)

    def control_step(self) -> None:
        self._cell.control_step()
        self.check_hold()


# -- the safe state ---------------------------------------------------------------------------------
def _reset_robot(robot) -> None:
    """Clear the arm's fault: SimRobot.reset_fault, or a controller's RESET (TcpRobot.reset)."""
    reset = getattr(robot, "reset_fault", None) or getattr(robot, "reset", None)
    if callable(reset):
        reset()


def _cause(e: BaseException) -> str:
    if isinstance(e, EStopError):
        return "e-stop"
    if isinstance(e, WorkspaceError):
        return "workspace limit"
    if isinstance(e, DroppedPieceError):
        return "dropped piece"
    if isinstance(e, DeviceTimeout):
        return "device timeout"
    if isinstance(e, DeviceError):
        return "device error"
    name = type(e).__name__
    if "unreachable" in str(e) or name == "UnreachableError":
        return "IK failure"
    return {"StreamError": "scan stream", "UnreachableError": "IK failure", "MotionError": "motion"}.get(name, name)


class Safety:
    """The safe-state procedure and the resume policy (module docstring)."""

    def __init__(
        self,
        cell: GuardedCell,
        scanner=None,
        limits: SafetyLimits | None = None,
        log: Callable[[dict], None] | None = None,
    ):
        self.cell = cell
        self.scanner = scanner
        self.limits = limits or cell.limits
        self.log = log
        self.faults: list[dict[str, Any]] = []
        self.resumes = 0
        self.state = "running"

    # -- the e-stop -------------------------------------------------------------------------------
    def estop(self, reason: str = "software e-stop") -> None:
        """Engage the software e-stop: the controller refuses the next set-point (the pick faults)."""
        if self.cell.robot is not None:
            self.cell.robot.estop(reason)
        self.cell._estop = reason

    def clear_estop(self) -> None:
        if self.cell.robot is not None:
            self.cell.robot.clear_estop()
        self.cell._estop = ""

    @property
    def estopped(self) -> bool:
        return bool(getattr(self.cell, "_estop", "")) or bool(
            self.cell.robot is not None and self.cell.robot.estop_reason
        )

    # -- the procedure ----------------------------------------------------------------------------
    def on_fault(self, error: BaseException, during: str, clock_s: float) -> dict[str, Any]:
        """Go to the safe state; return the fault (what, where, steps, safe, resumed)."""
        steps: list[str] = []
        raw = self.cell.raw
        # (1) scan stopped
        stop = getattr(self.scanner, "stop", None)
        if callable(stop):
            try:
                call_with_timeout("scanner", "stop", stop, timeout_s=self.limits.suction_timeout_s * 4)
                steps.append("scan stopped")
            except SpectralGraspError as e:
                steps.append(f"scan stop failed: {e}")
        else:
            steps.append("scan stopped (no sweep running: the loop scans between picks)")
        # (2) cup off, read back; one reconnect if the link dropped
        cup_off = False
        for attempt in range(2):
            try:
                if attempt:
                    self.cell.suction.connect()
                self.cell.suction.set(False)
                cup_off = True
                steps.append("cup off (valve read back off)" + (" after reconnecting" if attempt else ""))
                break
            except SpectralGraspError as e:
                steps.append(f"cup off failed: {e}")
        # (3) arm to the safe pose (held where it is under the e-stop)
        arm_ok = False
        if self.estopped:
            steps.append("arm held where it stopped (e-stop engaged)")
            arm_ok = True
        else:
            try:
                self._to_safe_pose()
                arm_ok = True
                steps.append("arm at the safe pose (ready, out of the field of view)")
            except SpectralGraspError as e:
                steps.append(f"arm stopped where it is: the move to the safe pose failed ({e})")
                arm_ok = True  # not moving is safe; the pose is reported
        raw.settle(0.3)
        self._holding_reset()
        safe = cup_off and arm_ok
        self.state = "safe" if safe else "unsafe"
        fault = {
            "clock_s": float(clock_s),
            "during": during,
            "device": getattr(error, "device", ""),
            "error": str(error),
            "cause": _cause(error),
            "steps": steps,
            "safe": safe,
            "resumed": False,
            "tool_mm": [round(float(v), 1) for v in raw.cup_face_mm()],
        }
        # a plan that broke the workspace limits breaks them again: like the e-stop, not resumed here
        if (
            safe
            and not self.estopped
            and not isinstance(error, WorkspaceError)
            and self.resumes < self.limits.max_resumes
        ):
            fault["resumed"] = self.resume()
        self.faults.append(fault)
        if self.log is not None:
            self.log(fault)
        return fault

    def _holding_reset(self) -> None:
        self.cell._holding = False

    def _to_safe_pose(self) -> None:
        raw = self.cell.raw
        lay = raw.layout
        safe = np.array([*lay.ready_xy_mm, lay.transit_height_mm])
        if self.cell.robot is None:  # the kinematic cup: straight up, then across
            from spectralgrasp.cell.pick import trapezoid

            here = raw.cup_face_mm().copy()
            up = np.array([here[0], here[1], max(here[2], lay.transit_height_mm)])
            for a, b in ((here, up), (up, safe)):
                for s in trapezoid(float(np.linalg.norm(b - a)), self.limits.safe_speed_mm_s, 2000.0, raw.control_dt_s):
                    self.cell.move_cup_to(a + s * (b - a))
                    raw.control_step()
            return
        from spectralgrasp.motion.trajectory import plan_trajectory

        robot = self.cell.robot
        _reset_robot(robot.inner)
        obs = robot.get_observation()
        here = np.asarray(obs.tool_xyz_mm, float)
        calibration = getattr(raw, "calibration", None)
        target = calibration.table_to_robot(safe) if calibration is not None else lay.table_to_base(safe)
        up = np.array([here[0], here[1], max(here[2], target[2])])
        pts = [here] + ([up] if up[2] - here[2] > 1.0 else []) + [target]
        W = with_vias(pts)
        if math.dist(W[0], W[-1]) < 1.0:
            return
        rate = float(getattr(robot, "stream_rate_hz", None) or 1.0 / raw.control_dt_s)
        traj = plan_trajectory(
            np.array(W), q_start=obs.joint_positions_rad, tool_length_mm=raw.tool_length_mm, rate_hz=rate
        )
        # one set-point per controller state, as the executor streams (a real controller would take a
        # burst of set-points as jumps and stop on its speed limit)
        stream_positions(robot, traj.positions_rad, traj.velocities_rad_s)

    def resume(self) -> bool:
        """Leave the safe state: robot fault reset, valve confirmed off; False if a check fails."""
        if self.estopped:
            return False
        try:
            if self.cell.robot is not None:
                _reset_robot(self.cell.robot.inner)
                if self.cell.robot.get_observation().in_fault:
                    return False
            if self.cell.suction.is_active():
                return False
        except SpectralGraspError:
            return False
        self.resumes += 1
        self.state = "running"
        return True
