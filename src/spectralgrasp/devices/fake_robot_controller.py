"""A loopback stand-in for the arm's controller, speaking SGARM/1 (protocol: devices.robot_tcp).

    uv run python -m spectralgrasp.devices.fake_robot_controller --port 0

Simulated arm (all assumed; the paper gives no arm model): six revolute joints with UR5e-like
Denavit-Hartenberg parameters (for the tool position in the state) and limits; a servo loop at
`loop_hz` where each joint follows the streamed set-point with a first-order lag of
`lag_time_constant_s`, its speed clamped to the joint's limit.

What the controller enforces, as industrial controllers do, whatever the client sends:
- joint limits: a set-point outside [q_min, q_max] -> fault `LIMIT`, the arm holds where it is;
- speed limits: a set-point that implies more than v_max x `speed_margin` from the previous one
  (over one stream period) -> fault `SPEED`;
- a software e-stop (`ESTOP`) -> fault `ESTOP`, the arm holds; set-points are ignored while in
  fault, until `RESET`;
- a lost stream: the commanding client's connection closes -> the arm holds (watchdog).

Fault injection (`Faults`, changeable while running): `mute` (no replies and no state: a hung
controller), `drop_after_lines` (close each connection after sending that many lines),
`stall_joint` (that joint is blocked and stays where it is: the goal is never reached),
`spurious_fault` (enter this fault code at once, as a drive fault would).

Binds to loopback only and stops itself after `lifetime_s`.
"""

from __future__ import annotations

import argparse
import math
import threading
import time
from dataclasses import dataclass

import numpy as np

from spectralgrasp.devices.line_server import LineConnection, LineServer
from spectralgrasp.errors import FieldError

PROTOCOL = "SGARM/1"
N_JOINTS = 6
_MAX_LINE_BYTES = 512

# UR5e-like DH (a, d, alpha) in mm / rad: a plausible 6-axis arm for the tool position (assumed).
DH_A_MM = (0.0, -425.0, -392.2, 0.0, 0.0, 0.0)
DH_D_MM = (162.5, 0.0, 0.0, 133.3, 99.7, 99.6)
DH_ALPHA_RAD = (math.pi / 2, 0.0, 0.0, math.pi / 2, -math.pi / 2, 0.0)


def forward_kinematics_mm(q: np.ndarray) -> np.ndarray:
    """Tool flange position (mm) in the base frame, standard DH."""
    T = np.eye(4)
    for a, d, al, th in zip(DH_A_MM, DH_D_MM, DH_ALPHA_RAD, q):
        ct, st, ca, sa = math.cos(th), math.sin(th), math.cos(al), math.sin(al)
        T = T @ np.array(
            [[ct, -st * ca, st * sa, a * ct], [st, ct * ca, -ct * sa, a * st], [0.0, sa, ca, d], [0.0, 0.0, 0.0, 1.0]]
        )
    return T[:3, 3].copy()


@dataclass(frozen=True)
class FakeArmConfig:
    q_min_rad: tuple[float, ...] = (-2 * math.pi,) * 6
    q_max_rad: tuple[float, ...] = (2 * math.pi,) * 6
    v_max_rad_s: tuple[float, ...] = (math.pi,) * 3 + (2 * math.pi,) * 3  # UR5e-like: 180 / 360 deg/s
    q_start_rad: tuple[float, ...] = (0.0, -math.pi / 2, math.pi / 2, -math.pi / 2, -math.pi / 2, 0.0)
    loop_hz: float = 500.0
    state_hz: float = 100.0
    lag_time_constant_s: float = 0.02
    speed_margin: float = 1.5  # a set-point step up to 1.5 x v_max x period is accepted (jitter)
    model: str = "FAKE-ARM-6"
    firmware: str = "1.0"

    def __post_init__(self) -> None:
        for name in ("q_min_rad", "q_max_rad", "v_max_rad_s", "q_start_rad"):
            if len(getattr(self, name)) != N_JOINTS:
                raise FieldError(
                    "devices.fake_robot_controller.FakeArmConfig",
                    "(argument)",
                    f"FakeArmConfig: {name} needs {N_JOINTS} values",
                )
        if not all(lo < s < hi for lo, s, hi in zip(self.q_min_rad, self.q_start_rad, self.q_max_rad)):
            raise FieldError(
                "devices.fake_robot_controller.FakeArmConfig",
                "(argument)",
                "FakeArmConfig: need q_min < q_start < q_max for every joint",
            )


@dataclass(frozen=True)
class Faults:
    mute: bool = False
    drop_after_lines: int | None = None
    stall_joint: int | None = None
    spurious_fault: str | None = None


class _Arm:
    """Joint state, set-point and fault, advanced by the servo loop."""

    def __init__(self, cfg: FakeArmConfig):
        self.cfg = cfg
        self.lock = threading.Lock()
        self.q = np.array(cfg.q_start_rad, dtype=np.float64)
        self.dq = np.zeros(N_JOINTS)
        self.setpoint = self.q.copy()
        self.fault = ""  # "" or "CODE text"
        self.q_min, self.q_max = np.array(cfg.q_min_rad), np.array(cfg.q_max_rad)
        self.v_max = np.array(cfg.v_max_rad_s)

    def step(self, dt: float, stall_joint: int | None) -> None:
        with self.lock:
            target = self.q if self.fault else self.setpoint
            v = np.clip((target - self.q) / self.cfg.lag_time_constant_s, -self.v_max, self.v_max)
            if stall_joint is not None:
                v[stall_joint] = 0.0
            self.q = self.q + v * dt
            self.dq = v

    def set_fault(self, text: str) -> None:
        with self.lock:
            if not self.fault:
                self.fault = text
                self.setpoint = self.q.copy()

    def command(self, sp: np.ndarray) -> None:
        """Accept or refuse one streamed set-point (limits, speed); refused -> fault."""
        with self.lock:
            if self.fault:
                return
            out = np.flatnonzero((sp < self.q_min) | (sp > self.q_max))
            if out.size:
                j = int(out[0])
                self.fault = (
                    f"LIMIT J{j + 1} set-point {sp[j]:.4f} rad outside [{self.q_min[j]:.4f}, {self.q_max[j]:.4f}]"
                )
                self.setpoint = self.q.copy()
                return
            step = np.abs(sp - self.setpoint)
            allowed = self.v_max * self.cfg.speed_margin / self.cfg.state_hz
            fast = np.flatnonzero(step > allowed)
            if fast.size:
                j = int(fast[0])
                self.fault = (
                    f"SPEED J{j + 1} set-point jumps {step[j]:.4f} rad in one period "
                    f"(max {allowed[j]:.4f} at {self.v_max[j]:.3f} rad/s)"
                )
                self.setpoint = self.q.copy()
                return
            self.setpoint = sp

    def snapshot(self) -> tuple[np.ndarray, np.ndarray, str]:
        with self.lock:
            return self.q.copy(), self.dq.copy(), self.fault


class _Connection(LineConnection):
    server: "FakeRobotController"
    _max_line_bytes = _MAX_LINE_BYTES
    _close_at_limit = False
    _thread_names = ("fake-arm-cmd", "fake-arm-state")

    def send(self, text: str) -> None:
        self.send_lines([(text + "\n").encode("ascii")])

    def _on_line(self, raw: bytes) -> None:
        reply = self.server.handle(raw, self)
        if reply is not None and not self.server.faults.mute:
            self.send(reply)

    def _on_too_long(self) -> None:
        self.send("ERR 6 line too long")

    def _stream(self) -> None:
        period = 1.0 / self.server.config.state_hz
        next_t = time.monotonic()
        while not self.closed.wait(max(0.0, next_t - time.monotonic())):
            next_t += period
            if not self.streaming or self.server.faults.mute:
                continue
            q, dq, fault = self.server.arm.snapshot()
            xyz = forward_kinematics_mm(q)
            code = fault.split()[0] if fault else "0"
            nums = " ".join(f"{v:.6f}" for v in (*q, *dq, *xyz))
            self.send(f"STATE {self.server.clock_s():.6f} {nums} {code}")


class FakeRobotController(LineServer):
    """A threaded TCP server simulating the arm's controller; use as a context manager."""

    _connection_class = _Connection
    _accept_thread_name = "fake-arm-accept"

    def __init__(
        self,
        host: str = "127.0.0.1",
        port: int = 0,
        config: FakeArmConfig = FakeArmConfig(),
        faults: Faults = Faults(),
        lifetime_s: float = 300.0,
    ):
        self.config, self.faults = config, faults
        self.arm = _Arm(config)
        self._t_start = time.monotonic()
        super().__init__(host, port, lifetime_s)
        self.setpoints_received = 0
        self._threads.append(threading.Thread(target=self._servo_loop, daemon=True, name="fake-arm-loop"))

    def set_faults(self, **changes) -> None:
        super().set_faults(**changes)
        if self.faults.spurious_fault:
            self.arm.set_fault(f"{self.faults.spurious_fault} injected drive fault")

    def clock_s(self) -> float:
        return time.monotonic() - self._t_start

    def _servo_loop(self) -> None:
        dt = 1.0 / self.config.loop_hz
        while not self._stopped.wait(dt):
            self.arm.step(dt, self.faults.stall_joint)

    def _motion_owner_lost(self) -> None:  # watchdog: the commanding client is gone, hold
        with self.arm.lock:
            self.arm.setpoint = self.arm.q.copy()

    def handle(self, raw: bytes, conn: _Connection) -> str | None:
        """One line -> its reply (None: SET, which is streamed without a reply)."""
        nargs = {"PING": 0, "INFO": 0, "LIMITS": 0, "STREAM": 1, "SET": N_JOINTS, "ESTOP": 0, "RESET": 0, "FAULT": 0}
        parsed = self._parse_command(raw, nargs)
        if isinstance(parsed, str):
            return parsed
        verb, args = parsed
        cfg = self.config
        if verb == "PING":
            return f"OK PONG {PROTOCOL} {N_JOINTS}"
        if verb == "INFO":
            return f"OK INFO {cfg.model} {cfg.firmware}"
        if verb == "LIMITS":
            nums = (*cfg.q_min_rad, *cfg.q_max_rad, *cfg.v_max_rad_s)
            return "OK LIMITS " + " ".join(f"{v:.9f}" for v in nums)
        if verb == "STREAM":
            return self._stream_command(conn, args[0], cfg.state_hz)
        if verb == "ESTOP":
            self.arm.set_fault("ESTOP software e-stop")
            return "OK ESTOP"
        if verb == "RESET":
            with self.arm.lock:
                self.arm.fault = ""
                self.arm.setpoint = self.arm.q.copy()
            if self.faults.spurious_fault:
                self.arm.set_fault(f"{self.faults.spurious_fault} injected drive fault")
            return "OK RESET"
        if verb == "FAULT":
            fault = self.arm.snapshot()[2]
            return f"OK FAULT {fault}" if fault else "OK FAULT 0"
        nums = self._parse_numbers(args)  # SET
        if isinstance(nums, str):
            return nums
        sp = np.array(nums)
        self.motion_owner = conn
        self.setpoints_received += 1
        self.arm.command(sp)
        return None


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description="Simulated arm controller (SGARM/1) on loopback.")
    ap.add_argument("--port", type=int, default=0)
    ap.add_argument("--lifetime-s", type=float, default=600.0)
    a = ap.parse_args(argv)
    with FakeRobotController(port=a.port, lifetime_s=a.lifetime_s) as srv:
        print(f"fake arm controller ({PROTOCOL}) listening on 127.0.0.1:{srv.port} for {a.lifetime_s:g} s", flush=True)
        try:
            srv.wait()
        except KeyboardInterrupt:
            pass


if __name__ == "__main__":  # pragma: no cover
    main()
