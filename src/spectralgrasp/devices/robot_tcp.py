"""`TcpRobot`: a 6-axis arm behind the cell's `Robot` interface, over a streaming ASCII protocol (SGARM/1).

Industrial arms offer a streaming interface for external motion control (joint set-points every
few ms, state back at the same rate: UR's RTDE, KUKA's RSI, ABB's EGM, Fanuc's stream motion).
SGARM/1 is that pattern in the style of SGSERVO/1 (devices/servo_tcp.py): small enough for a
bridge on the controller's side to implement in a page. `devices.fake_robot_controller` is a
complete implementation on loopback.

Wire format: ASCII lines terminated by LF (a CR before it is ignored), decimal numbers, radians,
seconds, millimetres. Every command except SET gets exactly one reply, `OK <VERB> ...` or
`ERR <code> <text>`; the client waits for it before the next command. SET is streamed: no reply,
its outcome shows in the state. While streaming is on the controller pushes STATE lines.

| Command             | Reply                                  | Meaning                                     |
|---------------------|----------------------------------------|---------------------------------------------|
| `PING`              | `OK PONG SGARM/1 <n_joints>`           | liveness, protocol version, joint count     |
| `INFO`              | `OK INFO <model> <firmware>`           | identity (two words without spaces)         |
| `LIMITS`            | `OK LIMITS <q_min x6> <q_max x6> <v_max x6>` | joint position / speed limits         |
| `STREAM ON` / `OFF` | `OK STREAM ON/OFF <rate_hz>`           | start/stop the state stream                 |
| `SET <q1> .. <q6>`  | (none)                                 | joint set-point; send at the stream rate    |
| `ESTOP`             | `OK ESTOP`                             | software e-stop: hold, ignore set-points    |
| `RESET`             | `OK RESET`                             | clear a fault; the arm holds where it is    |
| `FAULT`             | `OK FAULT <code> <text>` / `OK FAULT 0`| the active fault and why                    |
| (pushed)            | `STATE <t_s> <q x6> <dq x6> <x_mm> <y_mm> <z_mm> <fault_code>` | 100 Hz state |

Fault codes in STATE: `0` none, `LIMIT` (set-point outside the joint limits), `SPEED` (set-point
step faster than the joint's speed limit), `ESTOP`, or a controller's own (drive faults). In a
fault the controller holds the arm and ignores SET until RESET. ERR codes: 1 unknown command,
2 wrong arguments, 3 not a finite number, 6 line too long.

Safety stays on the controller: it enforces the limits whatever the client sends. The driver
adds a timeout on everything: no state for `state_timeout_s` -> DeviceTimeout from
get_observation(); after any link failure every call raises DeviceError until connect().
`move_to()` streams a straight joint-space ramp at 100 Hz and raises if the arm does not reach
the goal in time (a blocked joint, a fault).
"""

from __future__ import annotations

import math
import threading
import time

import numpy as np

from spectralgrasp.devices.line_client import LineClient
from spectralgrasp.devices.robot import RobotAction, RobotObservation
from spectralgrasp.errors import DeviceError, DeviceTimeout, FieldError

PROTOCOL = "SGARM/1"
N_JOINTS = 6
_MAX_LINE_BYTES = 512
_STATE_FIELDS = 1 + N_JOINTS * 2 + 3 + 1


class TcpRobot(LineClient):
    """Robot over SGARM/1 on TCP. Thread-safe; use as a context manager."""

    _protocol, _max_line_bytes, _reader_name = PROTOCOL, _MAX_LINE_BYTES, "robot-tcp-reader"

    joint_names: tuple[str, ...] = tuple(f"J{i + 1}" for i in range(N_JOINTS))

    def __init__(
        self,
        host: str,
        port: int,
        timeout_s: float = 0.5,
        *,
        state_timeout_s: float = 0.1,
        goal_tol_rad: float = math.radians(0.1),
    ):
        if not (isinstance(port, int) and 0 < port < 65536):
            raise FieldError("TcpRobot", "port", f"{port!r} is not a TCP port", "pass an int in 1..65535")
        if not timeout_s > 0 or not state_timeout_s > 0:
            raise FieldError("TcpRobot", "timeout_s", "timeouts must be > 0", "e.g. timeout_s=0.5")
        self._init_link(host, port, timeout_s, f"robot {host}:{port}", threading.Lock())
        self.state_timeout_s = float(state_timeout_s)
        self.goal_tol_rad = float(goal_tol_rad)
        self.model = self.firmware = ""
        self.stream_rate_hz = 100.0
        self.q_min_rad = self.q_max_rad = self.v_max_rad_s = np.zeros(N_JOINTS)
        self._state: RobotObservation | None = None
        self._state_time = -math.inf

    # --- connection ------------------------------------------------------------------------------
    def connect(self) -> None:
        """Open the link, check the protocol, read identity and limits, start the state stream."""
        self.disconnect()
        fix = (
            f"check that the arm's controller runs the SGARM/1 bridge and listens on {self.host}:{self.port} "
            "(for a test: uv run python -m spectralgrasp.devices.fake_robot_controller --port 0)"
        )
        self._open_link(fix)
        try:
            words = self._command("PING")
            if words[2:] != [PROTOCOL, str(N_JOINTS)]:
                raise DeviceError(
                    self.device,
                    f"PING answered {' '.join(words)!r}, expected 'OK PONG {PROTOCOL} {N_JOINTS}'",
                    "the peer does not speak SGARM/1 for a 6-axis arm",
                )
            info = self._command("INFO")
            self.model, self.firmware = (info[2], info[3]) if len(info) == 4 else (" ".join(info[2:]), "")
            lim = self._numbers(self._command("LIMITS"), 3 * N_JOINTS, "LIMITS")
            self.q_min_rad, self.q_max_rad = lim[:N_JOINTS], lim[N_JOINTS : 2 * N_JOINTS]
            self.v_max_rad_s = lim[2 * N_JOINTS :]
            if np.any(self.q_min_rad >= self.q_max_rad) or np.any(self.v_max_rad_s <= 0):
                raise DeviceError(
                    self.device,
                    "LIMITS are inconsistent (q_min >= q_max or v_max <= 0)",
                    "check the controller's joint limit configuration",
                )
            self.stream_rate_hz = float(self._numbers(self._command("STREAM ON"), 1, "STREAM ON")[0])
            self.get_observation()  # the first state proves the stream runs
        except BaseException:
            self.disconnect()
            raise

    # --- Robot -----------------------------------------------------------------------------------
    def get_observation(self) -> RobotObservation:
        """The newest state; DeviceTimeout if none arrived within state_timeout_s."""
        deadline = time.monotonic() + self.state_timeout_s
        while True:
            self._raise_fault()
            with self._state_lock:
                state, age = self._state, time.monotonic() - self._state_time
            if state is not None and age <= self.state_timeout_s:
                return state
            if time.monotonic() > deadline:
                raise DeviceTimeout(
                    self.device,
                    f"no state from the controller for {age:.3f} s (limit {self.state_timeout_s} s)"
                    if state
                    else f"no state from the controller within {self.state_timeout_s} s",
                    "check the controller and the network; the arm holds without set-points",
                )
            time.sleep(0.001)

    def send_action(self, action: RobotAction) -> None:
        """Stream one joint set-point (no reply; the controller enforces its limits)."""
        q = np.asarray(action.joint_positions_rad, dtype=np.float64)
        if q.shape != (N_JOINTS,) or not np.all(np.isfinite(q)):
            raise FieldError(
                "RobotAction",
                "joint_positions_rad",
                f"expected {N_JOINTS} finite angles, got {q!r}",
                "pass a (6,) float array in radians",
            )
        self._send("SET " + " ".join(f"{v:.9f}" for v in q))

    # --- extras ----------------------------------------------------------------------------------
    def estop(self) -> RobotObservation:
        """Software e-stop: the controller holds the arm and ignores set-points until reset()."""
        self._command("ESTOP")
        return self._state_after(time.monotonic())

    def reset(self) -> RobotObservation:
        """Clear the controller's fault; returns the first state sent after it (so no stale fault)."""
        self._command("RESET")
        return self._state_after(time.monotonic())

    def _state_after(self, t: float) -> RobotObservation:
        """The first state received after monotonic time t (the controller answered before it)."""
        deadline = t + self.state_timeout_s + 1.0 / self.stream_rate_hz
        while True:
            obs = self.get_observation()
            with self._state_lock:
                fresh = self._state_time > t
            if fresh:
                return obs
            if time.monotonic() > deadline:
                raise DeviceTimeout(self.device, "no state after the command", "check the controller's stream")
            time.sleep(0.001)

    def fault_reason(self) -> str:
        words = self._command("FAULT")
        return "" if words[2:] == ["0"] else " ".join(words[2:])

    def move_to(self, q_goal_rad, speed_fraction: float = 0.5, timeout_s: float = 10.0) -> RobotObservation:
        """Stream a straight joint-space ramp to `q_goal_rad` at `speed_fraction` of the slowest joint's
        limit, then wait until within goal_tol_rad. DeviceError if the controller faults on the way,
        DeviceTimeout if the goal is not reached in time."""
        goal = np.asarray(q_goal_rad, dtype=np.float64)
        if goal.shape != (N_JOINTS,) or not np.all(np.isfinite(goal)):
            raise FieldError("TcpRobot.move_to", "q_goal_rad", f"expected {N_JOINTS} finite angles", "a (6,) array")
        if not 0 < speed_fraction <= 1:
            raise FieldError("TcpRobot.move_to", "speed_fraction", f"{speed_fraction} not in (0, 1]", "e.g. 0.5")
        start = self.get_observation().joint_positions_rad
        duration = float(np.max(np.abs(goal - start) / (speed_fraction * self.v_max_rad_s)))
        period = 1.0 / self.stream_rate_hz
        n = max(1, math.ceil(duration / period))
        t_next = time.monotonic()
        deadline = t_next + timeout_s
        for k in range(1, n + 1):
            self._check_motion_fault()
            self.send_action(RobotAction(start + (goal - start) * (k / n)))
            t_next += period
            time.sleep(max(0.0, t_next - time.monotonic()))
        while True:
            obs = self.get_observation()
            self._check_motion_fault(obs)
            err = np.abs(obs.joint_positions_rad - goal)
            if np.all(err <= self.goal_tol_rad):
                return obs
            if time.monotonic() > deadline:
                j = int(np.argmax(err))
                raise DeviceTimeout(
                    self.device,
                    f"goal not reached within {timeout_s} s: {self.joint_names[j]} is "
                    f"{err[j]:.4f} rad off (tolerance {self.goal_tol_rad:.4f})",
                    "check for a collision or a blocked joint; then reset() and retry",
                )
            self.send_action(RobotAction(goal))  # keep the stream alive while waiting
            time.sleep(period)

    # --- internals -------------------------------------------------------------------------------
    def _check_motion_fault(self, obs: RobotObservation | None = None) -> None:
        obs = obs or self.get_observation()
        if obs.in_fault:
            reason = self.fault_reason() or obs.fault_reason
            raise DeviceError(
                self.device,
                f"controller stopped the arm: {reason}",
                "fix the cause, then reset() (an ESTOP needs the operator)",
            )

    def _reset_stream_state(self) -> None:
        self._state = None

    def _refused(self, line: str, reply: str, words: list[str]) -> DeviceError:
        return DeviceError(
            self.device, f"controller refused {line!r}: {reply}", "see the ERR codes in devices/robot_tcp.py"
        )

    def _numbers(self, words: list[str], n: int, what: str) -> np.ndarray:
        try:
            x = np.array([float(w) for w in words[-n:]]) if len(words) >= 2 + n else None
        except ValueError:
            x = None
        if x is None or not np.all(np.isfinite(x)):
            self._fail(
                DeviceError, f"malformed {what} reply {' '.join(words)!r}", "check that the controller speaks SGARM/1"
            )
        return x

    def _on_push(self, line: str) -> bool:
        if line.startswith("STATE "):
            parts = line.split()
            try:
                nums = np.array([float(p) for p in parts[1:_STATE_FIELDS]])
                ok = len(parts) == _STATE_FIELDS + 1 and np.all(np.isfinite(nums))
            except ValueError:
                ok = False
            if ok:
                code = parts[-1]
                obs = RobotObservation(
                    joint_positions_rad=nums[1 : 1 + N_JOINTS],
                    joint_velocities_rad_s=nums[1 + N_JOINTS : 1 + 2 * N_JOINTS],
                    tool_xyz_mm=nums[1 + 2 * N_JOINTS :],
                    timestamp_s=float(nums[0]),
                    in_fault=code != "0",
                    fault_reason="" if code == "0" else code,
                )
                with self._state_lock:
                    self._state, self._state_time = obs, time.monotonic()
                return True
        return False
