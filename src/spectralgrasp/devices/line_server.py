"""`LineServer` / `LineConnection`: the loopback server scaffolding shared by the fake controllers.

devices.fake_servo_server (SGSERVO/1) and devices.fake_robot_controller (SGARM/1) simulate a
controller behind a line-based ASCII protocol on TCP. What they share lives here: the listener on
loopback with its accept loop and lifetime, one command thread and one stream thread per client,
splitting the client's bytes into lines (a line longer than the protocol allows is answered
`ERR 6 line too long`), the `drop_after_lines` fault, the watchdog (when the client that last
commanded a motion goes away, the server's `_motion_owner_lost` runs) and shutdown. A fake server
supplies its commands (`handle`), its stream and its motion model.
"""

from __future__ import annotations

import dataclasses
import math
import socket
import threading
import time
from typing import Self

from spectralgrasp.errors import FieldError


class LineConnection:
    """One client: a command thread (`_serve`) and a stream thread (`_stream`) writing to one socket."""

    _recv_bytes = 65536
    _max_line_bytes = 256
    _close_at_limit = True  # drop_after_lines: close right after the last allowed line (else: at the next)
    _thread_names = ("fake-line-cmd", "fake-line-stream")

    def __init__(self, server: "LineServer", sock: socket.socket):
        self.server, self.sock = server, sock
        self.streaming = False
        self.closed = threading.Event()
        self._send_lock = threading.Lock()
        self._lines_sent = 0
        self._threads = [
            threading.Thread(target=self._serve, daemon=True, name=self._thread_names[0]),
            threading.Thread(target=self._stream, daemon=True, name=self._thread_names[1]),
        ]
        for th in self._threads:
            th.start()

    def close(self) -> None:
        if self.closed.is_set():
            return
        self.closed.set()
        try:
            self.sock.shutdown(socket.SHUT_RDWR)
        except OSError:
            pass
        self.sock.close()
        if self.server.motion_owner is self:  # watchdog: the commanding client is gone
            self.server._motion_owner_lost()

    def join(self, timeout_s: float) -> None:
        for th in self._threads:
            if th is not threading.current_thread():
                th.join(timeout_s)

    def send_lines(self, lines: list[bytes]) -> None:
        """Send whole lines; honour the drop fault by closing after the allowed count."""
        with self._send_lock:
            if self.closed.is_set():
                return
            limit = self.server.faults.drop_after_lines
            drop = False
            if limit is not None:
                room = max(0, limit - self._lines_sent)
                if len(lines) > room or (self._close_at_limit and len(lines) >= room):
                    lines = lines[:room]
                    drop = True
            self._lines_sent += len(lines)
            try:
                if lines:
                    self.sock.sendall(b"".join(lines))
            except OSError:
                drop = True
        if drop:
            self.close()

    def _serve(self) -> None:
        buf = b""
        self.sock.settimeout(0.05)
        while not self.closed.is_set():
            try:
                chunk = self.sock.recv(self._recv_bytes)
            except socket.timeout:
                continue
            except OSError:
                break
            if not chunk:
                break
            buf += chunk
            while b"\n" in buf:
                raw, buf = buf.split(b"\n", 1)
                self._on_line(raw.rstrip(b"\r"))
            if len(buf) > self._max_line_bytes:
                buf = b""
                self._on_too_long()
        self.close()

    def _on_line(self, raw: bytes) -> None:
        raise NotImplementedError

    def _on_too_long(self) -> None:
        raise NotImplementedError

    def _stream(self) -> None:
        raise NotImplementedError


LOOPBACK_HOSTS = ("127.0.0.1", "::1", "localhost")


class LineServer:
    """A threaded TCP server on loopback; subclasses set `_connection_class` and implement `handle`."""

    _connection_class: type[LineConnection] = LineConnection
    _accept_thread_name = "fake-line-accept"

    def __init__(self, host: str, port: int, lifetime_s: float):
        if host not in LOOPBACK_HOSTS:  # a stand-in must never be reachable from the network
            raise FieldError(
                "devices.line_server.LineServer",
                "self",
                f"{type(self).__name__} binds to loopback only, got host={host!r} (use 127.0.0.1)",
            )
        self._lifetime_s = float(lifetime_s)
        self._listener = socket.create_server((host, port))
        self._listener.settimeout(0.05)
        self._stopped = threading.Event()
        self._connections: list[LineConnection] = []
        self.motion_owner: LineConnection | None = None  # the client whose commands the motion follows
        self._lock = threading.Lock()
        self._threads = [threading.Thread(target=self._accept, daemon=True, name=self._accept_thread_name)]

    # --- lifecycle -------------------------------------------------------------------------------
    @property
    def address(self) -> tuple[str, int]:
        host, port = self._listener.getsockname()[:2]
        return host, port

    @property
    def port(self) -> int:
        return self.address[1]

    def start(self) -> Self:
        for th in self._threads:
            th.start()
        return self

    def stop(self) -> None:
        self._stopped.set()
        for th in self._threads:
            if th.is_alive() and th is not threading.current_thread():
                th.join(2.0)
        self._listener.close()
        conns = self._live_connections()
        for c in conns:
            c.close()
        for c in conns:
            c.join(2.0)

    def wait(self) -> None:
        """Block until stopped (or the lifetime ends)."""
        while not self._stopped.wait(0.2):
            pass

    def __enter__(self) -> Self:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    def set_faults(self, **changes) -> None:
        self.faults = dataclasses.replace(self.faults, **changes)

    def drop_connections(self) -> None:
        for c in self._live_connections():
            c.close()

    # --- command parsing, for handle() ----------------------------------------------------------
    @staticmethod
    def _parse_command(raw: bytes, nargs: dict[str, int]) -> tuple[str, list[str]] | str:
        """A command line -> (VERB, args), or its ERR reply (1: not ASCII, empty or unknown; 2: the
        number of arguments is not nargs[VERB])."""
        try:
            words = raw.decode("ascii").split()
        except UnicodeDecodeError:
            return "ERR 1 command is not ASCII"
        if not words:
            return "ERR 1 empty command"
        verb, args = words[0].upper(), words[1:]
        if verb not in nargs:
            return f"ERR 1 unknown command {verb[:32]}"
        if len(args) != nargs[verb]:
            return f"ERR 2 {verb} takes {nargs[verb]} argument(s), got {len(args)}"
        return verb, args

    @staticmethod
    def _stream_command(conn: LineConnection, arg: str, rate_hz: float) -> str:
        """STREAM ON / OFF for this client."""
        mode = arg.upper()
        if mode not in ("ON", "OFF"):
            return f"ERR 2 STREAM takes ON or OFF, got {arg[:16]}"
        conn.streaming = mode == "ON"
        return f"OK STREAM {mode} {rate_hz:g}"

    @staticmethod
    def _parse_numbers(args: list[str]) -> list[float] | str:
        """Finite numbers, or the ERR 3 reply."""
        try:
            nums = [float(a) for a in args]
        except ValueError:
            return f"ERR 3 not a number: {' '.join(args)[:40]}"
        if not all(math.isfinite(x) for x in nums):
            return "ERR 3 numbers must be finite"
        return nums

    # --- internals -------------------------------------------------------------------------------
    def _motion_owner_lost(self) -> None:
        """The client that last commanded a motion has gone (watchdog)."""

    def _live_connections(self) -> list[LineConnection]:
        with self._lock:
            return list(self._connections)

    def _accept(self) -> None:
        deadline = time.monotonic() + self._lifetime_s
        while not self._stopped.is_set() and time.monotonic() < deadline:
            try:
                sock, _ = self._listener.accept()
            except socket.timeout:
                continue
            except OSError:
                break
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            with self._lock:
                self._connections = [c for c in self._connections if not c.closed.is_set()]
                self._connections.append(self._connection_class(self, sock))
        # Lifetime over (or stopped): close everything from here too, the listener first so that
        # new clients are refused rather than left waiting in the backlog.
        self._stopped.set()
        self._listener.close()
        for c in self._live_connections():
            c.close()
