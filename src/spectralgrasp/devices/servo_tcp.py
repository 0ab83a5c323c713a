"""`TcpScanServo`: the PRISM's servo and encoder over a line-based ASCII protocol on TCP (SGSERVO/1).

Many servo controllers take ASCII commands over a socket; SGSERVO/1 is a small such command set
that a controller's firmware (or a bridge on a microcontroller / PLC) can implement in a page of
code. `devices.fake_servo_server` is a complete implementation on loopback.

Wire format: ASCII, one message per line, terminated by LF (a CR before it is ignored). The client
sends one command and waits for its reply before sending the next; every command gets exactly one
reply line, `OK <VERB> ...` or `ERR <code> <text>`. While streaming is on, the controller also
pushes `ENC` lines, which may arrive between a command and its reply. Numbers are decimal floats.

| Command                      | Reply                              | Meaning                              |
|------------------------------|------------------------------------|--------------------------------------|
| `PING`                       | `OK PONG SGSERVO/1`                | liveness + protocol version          |
| `TIME`                       | `OK TIME <t_s>`                    | the controller's clock now           |
| `MOVE <theta_rad>`           | `OK MOVE <t_s>`                    | start a positioning move             |
| `SWEEP <theta_stop_rad> <speed_rad_s>` | `OK SWEEP <t_s>`         | start a constant-speed move          |
| `STOP`                       | `OK STOP`                          | stop and hold where the shaft is     |
| `STATUS`                     | `OK STATUS <0/1> <t_s> <theta_rad>`| moving flag, encoder angle, its time |
| `STREAM ON` / `STREAM OFF`   | `OK STREAM ON/OFF <rate_hz>`       | start/stop the encoder stream        |
| (pushed while streaming)     | `ENC <t_s> <theta_rad>`            | one encoder sample, fixed rate       |

MOVE and SWEEP return at once; `<t_s>` in OK MOVE / OK SWEEP is when the controller started the
motion (its reply comes after that, so a STATUS sent next already reports it). `moving` is 1 until
the target is reached and the shaft is within the controller's in-position window. The stream rate
is the controller's (the fake one: 1 kHz, as the simulated encoder in devices/sim_prism).

| ERR code | Meaning                                                     |
|----------|-------------------------------------------------------------|
| 1        | unknown or non-ASCII command                                |
| 2        | wrong number or kind of arguments                           |
| 3        | an argument is not a finite number                          |
| 4        | theta outside the position limits (one facet +- a margin)   |
| 5        | speed not in (0, max speed]                                 |
| 6        | line too long (> 256 bytes)                                 |
| 7+       | controller-specific faults (drive fault, following error)   |

Angles: the paper's theta (radians, gamma = 3 pi/10 - 2 theta for a decagon), of the prism shaft,
i.e. after the 10:1 gearbox. The controller does the gearbox conversion (motor turns = 10 x prism
turns) and homes its encoder so that theta is in the paper's convention; a residual zero error is
the geometry's `theta_offset_rad`, found by calibration, not here.

Clock rule (devices/protocols.py): frame and encoder timestamps must be on one clock. `<t_s>` is
the controller's clock. Either trigger the camera from the controller (so frames are counted on
its clock, or latch the angle into Frame.encoder_angle_rad), or synchronise both to one clock
(PTP), or, for software-timestamped cameras, convert host times with `clock_offset_s()` (an
NTP-style estimate whose error is at most half the round-trip time: ~0.1 ms on a LAN, i.e.
~0.03 mrad of theta at 3 rpm).

The driver keeps one TCP connection; a reader thread splits incoming lines into replies and encoder
samples. After any link failure (refused, closed, garbage, a reply timeout) every call raises a
DeviceError until `connect()` is called again: a reply that came late could otherwise be taken as
the answer to the next command.
"""

from __future__ import annotations

import collections
import math
import threading
import time

from spectralgrasp.devices.line_client import LineClient
from spectralgrasp.devices.protocols import EncoderSample
from spectralgrasp.errors import DeviceError, DeviceTimeout, FieldError

PROTOCOL = "SGSERVO/1"
_MAX_LINE_BYTES = 256


class TcpScanServo(LineClient):
    """ScanServo over SGSERVO/1 on TCP. Thread-safe; use as a context manager.

    timeout_s: how long one command may wait for its reply (and the connect timeout).
    in_position_tol_rad: move_to() fails if the controller stops farther than this from the target
      (assumed: twice the paper's 0.01 deg control accuracy, so encoder noise does not fail a move).
    status_max_age_s: is_moving() re-asks the controller at most this often (its answer can be that
      old); record_sweep calls it once per frame, and a round trip per frame is wasted at 1 kHz.
    """

    _protocol, _max_line_bytes, _reader_name = PROTOCOL, _MAX_LINE_BYTES, "servo-tcp-reader"
    _bare_replies = ("OK", "ERR")

    def __init__(
        self,
        host: str,
        port: int,
        timeout_s: float = 1.0,
        *,
        poll_interval_s: float = 0.005,
        in_position_tol_rad: float = math.radians(0.02),
        status_max_age_s: float = 0.002,
        max_buffered_samples: int = 600_000,
    ):
        if not (isinstance(port, int) and 0 < port < 65536):
            raise FieldError("TcpScanServo", "port", f"{port!r} is not a TCP port", "pass an int in 1..65535")
        if not timeout_s > 0:
            raise FieldError("TcpScanServo", "timeout_s", f"{timeout_s!r} must be > 0", "pass e.g. 1.0")
        # one command in flight; RLock: move_to polls STATUS inside it
        self._init_link(host, port, timeout_s, f"servo {host}:{port}", threading.RLock())
        self.poll_interval_s = float(poll_interval_s)
        self.in_position_tol_rad = float(in_position_tol_rad)
        self.status_max_age_s = float(status_max_age_s)
        self._samples: collections.deque[EncoderSample] = collections.deque(maxlen=max_buffered_samples)
        self.dropped_samples = 0  # samples lost because nobody drained the buffer
        self._moving = False
        self._status_time = -math.inf
        self.stream_rate_hz: float | None = None
        self.motion_start_s: float | None = None  # controller time the last MOVE/SWEEP started

    # --- connection ------------------------------------------------------------------------------
    def connect(self) -> None:
        """Open the connection, check the protocol (PING) and start the encoder stream."""
        self.disconnect()
        fix = (
            f"check that the controller is powered, on the network and listening on {self.host}:{self.port} "
            "(for a test: uv run python -m spectralgrasp.devices.fake_servo_server --port 0)"
        )
        self._open_link(fix)
        try:
            words = self._command("PING")
            if words[1:] != ["PONG", PROTOCOL]:
                raise DeviceError(
                    self.device,
                    f"PING answered {' '.join(words)!r}, expected 'OK PONG {PROTOCOL}'",
                    "the peer does not speak SGSERVO/1: check the port",
                )
            self.stream_rate_hz = self._number(self._command("STREAM ON"), 3, "STREAM ON")
        except BaseException:
            self.disconnect()
            raise

    # --- ScanServo -------------------------------------------------------------------------------
    def move_to(self, theta_rad: float, timeout_s: float = 10.0) -> None:
        """Move and wait until in position; DeviceTimeout (after a STOP) if not there in time."""
        theta = self._finite("theta_rad", theta_rad)
        with self._cmd_lock:
            words = self._motion_command(f"MOVE {theta:.9f}")
            self.motion_start_s = self._number(words, 2, "MOVE")
            deadline = time.monotonic() + timeout_s
            while True:
                moving, sample = self._status()
                if not moving:
                    break
                if time.monotonic() > deadline:
                    self._motion_command("STOP")
                    raise DeviceTimeout(
                        self.device,
                        f"MOVE {theta:.6f} rad not in position within {timeout_s} s "
                        f"(stopped at {sample.angle_rad:.6f} rad)",
                        "check for a stalled or blocked prism, the drive's enable and its limits",
                    )
                time.sleep(self.poll_interval_s)
        if abs(sample.angle_rad - theta) > self.in_position_tol_rad:
            raise DeviceError(
                self.device,
                f"MOVE {theta:.6f} rad stopped at {sample.angle_rad:.6f} rad, "
                f"{abs(sample.angle_rad - theta):.2e} rad off (tolerance {self.in_position_tol_rad:.2e})",
                "check the controller's in-position window and tuning",
            )

    def start_sweep(self, theta_stop_rad: float, speed_rad_s: float) -> None:
        theta = self._finite("theta_stop_rad", theta_stop_rad)
        speed = self._finite("speed_rad_s", speed_rad_s)
        if speed <= 0:
            raise FieldError(
                "TcpScanServo.start_sweep",
                "speed_rad_s",
                f"{speed} must be > 0",
                "pass the speed's magnitude; the direction follows from theta_stop_rad",
            )
        with self._cmd_lock:
            words = self._motion_command(f"SWEEP {theta:.9f} {speed:.9f}")
            self.motion_start_s = self._number(words, 2, "SWEEP")
            with self._state_lock:  # the controller accepted: it is moving now
                self._moving, self._status_time = True, time.monotonic()

    def is_moving(self) -> bool:
        with self._state_lock:
            fresh = time.monotonic() - self._status_time < self.status_max_age_s
            moving = self._moving
        if fresh:
            self._raise_fault()
            return moving
        return self._status()[0]

    def encoder_samples(self) -> list[EncoderSample]:
        """Streamed samples since the last call (drains the buffer)."""
        self._raise_fault()
        with self._state_lock:
            out = list(self._samples)
            self._samples.clear()
        return out

    def read_angle(self) -> EncoderSample:
        return self._status()[1]

    # --- extras ----------------------------------------------------------------------------------
    def stop(self) -> None:
        self._motion_command("STOP")

    def controller_time_s(self) -> float:
        return self._number(self._command("TIME"), 2, "TIME")

    def clock_offset_s(self, n: int = 8) -> float:
        """controller clock - time.monotonic(), from the TIME round trip with the least delay."""
        best = (math.inf, 0.0)
        for _ in range(max(1, n)):
            t0 = time.monotonic()
            tc = self.controller_time_s()
            t1 = time.monotonic()
            best = min(best, (t1 - t0, tc - 0.5 * (t0 + t1)))
        return best[1]

    # --- internals -------------------------------------------------------------------------------
    def _motion_command(self, line: str) -> list[str]:
        """A command that changes the motion: a cached STATUS no longer holds."""
        with self._state_lock:
            self._status_time = -math.inf
        words = self._command(line)
        with self._state_lock:
            self._status_time = -math.inf
        return words

    def _status(self) -> tuple[bool, EncoderSample]:
        words = self._command("STATUS")
        if len(words) != 5 or words[2] not in ("0", "1"):
            self._fail(
                DeviceError,
                f"malformed STATUS reply {' '.join(words)!r}",
                "expected 'OK STATUS <0|1> <t_s> <theta_rad>'",
            )
        moving = words[2] == "1"
        sample = EncoderSample(angle_rad=self._number(words, 4, "STATUS"), timestamp_s=self._number(words, 3, "STATUS"))
        with self._state_lock:
            self._moving, self._status_time = moving, time.monotonic()
        return moving, sample

    def _reset_stream_state(self) -> None:
        self._samples.clear()

    def _refused(self, line: str, reply: str, words: list[str]) -> DeviceError:
        code = words[1] if len(words) > 1 else "?"
        text = " ".join(words[2:])
        return DeviceError(
            self.device,
            f"controller refused {line!r}: ERR {code} {text}",
            "see the ERR code table in devices/servo_tcp.py",
        )

    def _number(self, words: list[str], i: int, what: str) -> float:
        try:
            x = float(words[i])
        except (IndexError, ValueError):
            x = math.nan
        if not math.isfinite(x):
            self._fail(
                DeviceError,
                f"malformed {what} reply {' '.join(words)!r} (field {i})",
                "check the controller's firmware speaks SGSERVO/1",
            )
        return x

    @staticmethod
    def _finite(name: str, x: float) -> float:
        try:
            v = float(x)
        except (TypeError, ValueError):
            v = math.nan
        if not math.isfinite(v):
            raise FieldError(
                "TcpScanServo", name, f"{x!r} is not a finite number of radians (or rad/s)", "pass a finite float"
            )
        return v

    def _closed_detail(self) -> str:
        return " during a motion" if self._moving else ""

    def _too_long_problem(self, buf: bytes) -> str:
        return f"line longer than {_MAX_LINE_BYTES} bytes: {buf[:60]!r}..."

    def _on_push(self, line: str) -> bool:
        """One ENC line into the sample buffer; False if it is malformed."""
        if line.startswith("ENC "):
            parts = line.split()
            try:
                t, theta = float(parts[1]), float(parts[2])
                ok = len(parts) == 3 and math.isfinite(t) and math.isfinite(theta)
            except (IndexError, ValueError):
                ok = False
            if ok:
                with self._state_lock:
                    if len(self._samples) == self._samples.maxlen:
                        self.dropped_samples += 1
                    self._samples.append(EncoderSample(angle_rad=theta, timestamp_s=t))
                return True
        return False
