"""A loopback stand-in for the PRISM's servo controller, speaking the SGSERVO/1 protocol.

The wire protocol is documented in `devices.servo_tcp` (the driver). This module simulates the
controller's side so the driver can be tested without hardware, and so a user can try the driver by
hand:

    uv run python -m spectralgrasp.devices.fake_servo_server --port 0

Simulated motor (closed form, so any past or present instant can be evaluated exactly):
- a setpoint ramps at the commanded speed towards the target (MOVE: `max_speed_rad_s`; SWEEP: the
  given speed); the shaft follows the setpoint with a first-order lag of time constant
  `lag_time_constant_s` (assumed 10 ms: a stiff position loop; the paper gives no figure);
- "moving" is reported until the setpoint has arrived and the shaft is within `in_position_rad`
  of the target (0.01 deg: the paper's "control accuracy of 0.01 degrees");
- position limits: one facet's theta range (PrismGeometry().theta_range_rad) +- 2 deg; a MOVE or
  SWEEP outside them is refused with ERR 4;
- optional encoder noise (Gaussian, rad rms) and quantisation (counts per prism revolution);
- the controller's clock is time.monotonic() - start + `clock_offset_s`: deliberately not the
  host's clock, so tests notice a driver that mixes clocks up;
- when the connection of the client that last commanded a motion closes, the motor stops (a
  controller's watchdog would do the same).

Fault injection (`Faults`, changeable while running with `set_faults`): `stall` (the shaft stops
where it is and never reaches a target), `drop_after_lines` (close each connection after it has been
sent that many lines), `garbage_replies` (answer commands with bytes that are not the protocol),
`reply_delay_s` (answer commands late; the encoder stream keeps flowing).

The server binds to loopback only, picks a free port by default, and stops itself after
`lifetime_s` so a forgotten one cannot linger.
"""

from __future__ import annotations

import argparse
import math
import threading
import time
from dataclasses import dataclass

import numpy as np

from spectralgrasp.cube.geometry import PrismGeometry
from spectralgrasp.devices.line_server import LineConnection, LineServer
from spectralgrasp.errors import FieldError

PROTOCOL = "SGSERVO/1"
_MAX_LINE_BYTES = 256  # no valid command is longer; a longer line is garbage, not a command
_GARBAGE = b"\x15#~?\xff\xfe GARBAGE %%\n"

_FACET_LO_RAD, _FACET_HI_RAD = PrismGeometry().theta_range_rad


@dataclass(frozen=True)
class FakeServoConfig:
    """The simulated controller (every number is an assumption unless its comment cites a source)."""

    theta_min_rad: float = _FACET_LO_RAD - math.radians(2.0)  # one facet +- 2 deg (task brief)
    theta_max_rad: float = _FACET_HI_RAD + math.radians(2.0)
    theta_start_rad: float = 0.5 * (_FACET_LO_RAD + _FACET_HI_RAD)  # parked at nadir
    max_speed_rad_s: float = 2 * math.pi * 30 / 60  # 30 rpm positioning speed, as devices/sim_prism
    lag_time_constant_s: float = 0.010
    in_position_rad: float = math.radians(0.01)  # paper: "control accuracy of 0.01 degrees"
    stream_rate_hz: float = 1000.0  # encoder stream (sim_prism uses 1 kHz too)
    encoder_noise_rad: float = 0.0
    encoder_counts_per_rev: int = 0  # 0: no quantisation; e.g. 2**20 for a 20-bit absolute encoder
    clock_offset_s: float = 1000.0
    seed: int = 0

    def __post_init__(self) -> None:
        if not self.theta_min_rad < self.theta_start_rad < self.theta_max_rad:
            raise FieldError(
                "devices.fake_servo_server.FakeServoConfig",
                "theta_min_rad",
                "FakeServoConfig: need theta_min_rad < theta_start_rad < theta_max_rad",
            )
        for name in ("max_speed_rad_s", "lag_time_constant_s", "in_position_rad", "stream_rate_hz"):
            if not getattr(self, name) > 0:
                raise FieldError(
                    "devices.fake_servo_server.FakeServoConfig",
                    "self",
                    f"FakeServoConfig: {name} must be > 0, got {getattr(self, name)}",
                )


@dataclass(frozen=True)
class Faults:
    stall: bool = False
    drop_after_lines: int | None = None
    garbage_replies: bool = False
    reply_delay_s: float = 0.0


@dataclass(frozen=True)
class _Segment:
    """Motion since a command at t0: setpoint ramps from s0 to target; shaft lags by tau."""

    t0: float
    s0: float
    theta0: float
    target: float
    speed: float
    stalled: bool

    @property
    def t1(self) -> float:  # when the setpoint arrives
        return self.t0 + abs(self.target - self.s0) / self.speed

    def state(self, t: float, tau: float) -> tuple[float, float]:
        """(setpoint, shaft angle) at t >= t0. Lag of a ramp: e' = -e/tau - v, e = shaft - setpoint."""
        v = math.copysign(self.speed, self.target - self.s0)
        dt = max(0.0, min(t, self.t1) - self.t0)
        sp = self.s0 + v * dt
        e = -v * tau + (self.theta0 - self.s0 + v * tau) * math.exp(-dt / tau)
        if t > self.t1:
            e *= math.exp(-(t - self.t1) / tau)
        theta = self.theta0 if self.stalled else sp + e
        return sp, theta


class _Motor:
    """The shared motor state: a short history of segments so past stream ticks stay exact."""

    def __init__(self, cfg: FakeServoConfig, clock):
        self.cfg = cfg
        self._clock = clock
        self._lock = threading.Lock()
        t = clock()
        self._segments = [_Segment(t, cfg.theta_start_rad, cfg.theta_start_rad, cfg.theta_start_rad, 1.0, False)]
        self._rng = np.random.default_rng(cfg.seed)

    def _segment_at(self, t: float) -> _Segment:
        for seg in reversed(self._segments):
            if seg.t0 <= t:
                return seg
        return self._segments[0]

    def true_state(self, t: float) -> tuple[float, float, bool]:
        """(setpoint, shaft angle, moving) at controller time t."""
        with self._lock:
            seg = self._segment_at(t)
        sp, theta = seg.state(t, self.cfg.lag_time_constant_s)
        moving = t < seg.t1 or abs(theta - seg.target) > self.cfg.in_position_rad
        return sp, theta, moving

    def command(self, target: float | None, speed: float, stall: bool) -> float:
        """Start a new segment now, from the current setpoint and shaft angle; returns its start time.
        target None: stop where the shaft is."""
        with self._lock:
            t = self._clock()
            sp, theta = self._segment_at(t).state(t, self.cfg.lag_time_constant_s)
            if stall or target is None:  # blocked shaft, or a stop: the setpoint restarts at the shaft
                sp = theta
            if target is None:
                target = theta
            self._segments.append(_Segment(t, sp, theta, target, speed, stall))
            del self._segments[:-64]  # stream ticks are at most a few ms old; 64 segments is plenty
        return t

    def stop(self) -> None:
        self.command(None, self.cfg.max_speed_rad_s, False)

    def measure(self, theta: float) -> float:
        """What the encoder reports for a true angle (noise, then quantisation)."""
        if self.cfg.encoder_noise_rad > 0:
            with self._lock:
                theta += float(self._rng.normal(0.0, self.cfg.encoder_noise_rad))
        if self.cfg.encoder_counts_per_rev > 0:
            step = 2 * math.pi / self.cfg.encoder_counts_per_rev
            theta = round(theta / step) * step
        return theta


class _Connection(LineConnection):
    """One client: a command thread and an encoder-stream thread writing to one socket."""

    server: "FakeServoServer"
    _recv_bytes = 4096
    _max_line_bytes = _MAX_LINE_BYTES
    _thread_names = ("fake-servo-cmd", "fake-servo-enc")

    def _on_line(self, raw: bytes) -> None:
        self._reply(self.server.handle(raw, self))

    def _on_too_long(self) -> None:
        self._reply("ERR 6 line too long")

    def _reply(self, text: str) -> None:
        faults = self.server.faults
        if faults.reply_delay_s > 0:
            time.sleep(faults.reply_delay_s)
        self.send_lines([_GARBAGE if faults.garbage_replies else (text + "\n").encode("ascii")])

    def _stream(self) -> None:
        """ENC lines on a fixed grid of the controller clock (t = k / rate): a late wake-up sends the
        missed ticks in one batch with their true times, like a controller's sample FIFO."""
        server, motor = self.server, self.server.motor
        period = 1.0 / server.config.stream_rate_hz
        k = math.floor(server.clock_s() / period) + 1
        while not self.closed.wait(max(0.0, k * period - server.clock_s())):
            now = server.clock_s()
            if not self.streaming:
                k = math.floor(now / period) + 1
                continue
            lines = []
            while k * period <= now:
                t = k * period
                lines.append(f"ENC {t:.6f} {motor.measure(motor.true_state(t)[1]):.9f}\n".encode("ascii"))
                k += 1
            self.send_lines(lines)


class FakeServoServer(LineServer):
    """A threaded TCP server simulating the servo controller; use as a context manager."""

    _connection_class = _Connection
    _accept_thread_name = "fake-servo-accept"

    def __init__(
        self,
        host: str = "127.0.0.1",
        port: int = 0,
        config: FakeServoConfig = FakeServoConfig(),
        faults: Faults = Faults(),
        lifetime_s: float = 300.0,
    ):
        self.config = config
        self.faults = faults
        self._t_start = time.monotonic()
        self.motor = _Motor(config, self.clock_s)
        super().__init__(host, port, lifetime_s)

    # --- the simulated controller ----------------------------------------------------------------
    def clock_s(self) -> float:
        """The controller's clock (what ENC and STATUS timestamps are on)."""
        return time.monotonic() - self._t_start + self.config.clock_offset_s

    def true_angle_rad(self, t_s: float) -> float:
        """The shaft's true angle at controller time t_s (no encoder noise): ground truth for tests."""
        return self.motor.true_state(t_s)[1]

    def _motion_owner_lost(self) -> None:  # watchdog: the commanding client is gone, so stop
        self.motor.stop()

    def handle(self, raw: bytes, conn: _Connection) -> str:
        """One command line -> one reply line (without the newline)."""
        nargs = {"PING": 0, "TIME": 0, "STATUS": 0, "STOP": 0, "MOVE": 1, "SWEEP": 2, "STREAM": 1}
        parsed = self._parse_command(raw, nargs)
        if isinstance(parsed, str):
            return parsed
        verb, args = parsed
        cfg = self.config
        if verb == "PING":
            return f"OK PONG {PROTOCOL}"
        if verb == "TIME":
            return f"OK TIME {self.clock_s():.6f}"
        if verb == "STATUS":
            t = self.clock_s()
            _, theta, moving = self.motor.true_state(t)
            return f"OK STATUS {int(moving)} {t:.6f} {self.motor.measure(theta):.9f}"
        if verb == "STOP":
            self.motion_owner = conn
            self.motor.stop()
            return "OK STOP"
        if verb == "STREAM":
            return self._stream_command(conn, args[0], cfg.stream_rate_hz)
        nums = self._parse_numbers(args)
        if isinstance(nums, str):
            return nums
        target = nums[0]
        if not cfg.theta_min_rad <= target <= cfg.theta_max_rad:
            return f"ERR 4 theta {target:.6f} rad outside the limits [{cfg.theta_min_rad:.6f}, {cfg.theta_max_rad:.6f}]"
        speed = cfg.max_speed_rad_s if verb == "MOVE" else nums[1]
        if not 0 < speed <= cfg.max_speed_rad_s:
            return f"ERR 5 speed {speed:g} rad/s outside (0, {cfg.max_speed_rad_s:.6f}]"
        self.motion_owner = conn
        t0 = self.motor.command(target, speed, self.faults.stall)
        return f"OK {verb} {t0:.6f}"


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description="Simulated PRISM servo controller (SGSERVO/1) on loopback.")
    ap.add_argument("--host", default="127.0.0.1", help="loopback address only")
    ap.add_argument("--port", type=int, default=0, help="0: let the OS pick a free port")
    ap.add_argument("--rate-hz", type=float, default=FakeServoConfig.stream_rate_hz, help="encoder stream rate")
    ap.add_argument("--noise-deg", type=float, default=0.0, help="encoder noise, deg rms")
    ap.add_argument("--lifetime-s", type=float, default=600.0, help="stop by itself after this long")
    a = ap.parse_args(argv)
    cfg = FakeServoConfig(stream_rate_hz=a.rate_hz, encoder_noise_rad=math.radians(a.noise_deg))
    with FakeServoServer(a.host, a.port, cfg, lifetime_s=a.lifetime_s) as srv:
        host, port = srv.address
        print(f"fake servo controller ({PROTOCOL}) listening on {host}:{port} for {a.lifetime_s:g} s", flush=True)
        try:
            srv.wait()
        except KeyboardInterrupt:
            pass


if __name__ == "__main__":
    main()
