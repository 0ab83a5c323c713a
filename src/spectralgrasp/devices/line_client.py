"""`LineClient`: the TCP line-protocol client machinery shared by the SGSERVO/1 and SGARM/1 drivers.

Both protocols (documented in devices.servo_tcp and devices.robot_tcp) are ASCII lines over one TCP
connection: the client sends one command and waits for its one reply (`OK <VERB> ...` or
`ERR <code> <text>`), while the controller pushes stream lines (ENC, STATE) in between. This base
class keeps the connection, a reader thread that splits incoming lines into replies and pushed
messages, the request/reply with its timeout, and the sticky link fault: after any link failure
every call raises until connect() is called again (a late reply could otherwise be taken as the
answer to the next command). A driver supplies its protocol's name, line limit, its pushed
messages (`_on_push`) and how a refusal reads (`_refused`).
"""

from __future__ import annotations

import queue
import socket
import threading
from typing import Self

from spectralgrasp.errors import DeviceError, DeviceTimeout


class LineClient:
    """Base of the line-protocol drivers; subclasses call `_init_link` in __init__ and
    `_open_link` at the start of connect()."""

    _protocol: str = ""  # e.g. "SGSERVO/1", for messages
    _max_line_bytes: int = 256
    _reader_name: str = "line-tcp-reader"
    _bare_replies: tuple[str, ...] = ()  # reply lines accepted without arguments ("OK", "ERR")

    def _init_link(self, host: str, port: int, timeout_s: float, device: str, cmd_lock) -> None:
        self.host, self.port = host, port
        self.timeout_s = float(timeout_s)
        self.device = device
        self._sock: socket.socket | None = None
        self._reader: threading.Thread | None = None
        self._replies: queue.Queue = queue.Queue()
        self._cmd_lock = cmd_lock
        self._state_lock = threading.Lock()
        self._fault: tuple[type[DeviceError], str, str] | None = None
        self._closing = False

    # --- hooks -----------------------------------------------------------------------------------
    def _reset_stream_state(self) -> None:
        """Called with _state_lock held when a new connection opens."""

    def _on_push(self, line: str) -> bool:
        """Handle one pushed (non-reply) line; False if it is malformed."""
        return False

    def _closed_detail(self) -> str:
        """Appended to 'connection closed by the controller' (called with _state_lock held)."""
        return ""

    def _too_long_problem(self, buf: bytes) -> str:
        return f"line longer than {self._max_line_bytes} bytes"

    def _refused(self, line: str, reply: str, words: list[str]) -> DeviceError:
        raise NotImplementedError

    # --- connection ------------------------------------------------------------------------------
    def _open_link(self, fix: str) -> None:
        try:
            sock = socket.create_connection((self.host, self.port), timeout=self.timeout_s)
        except ConnectionRefusedError:
            raise DeviceError(self.device, "connection refused", fix) from None
        except socket.timeout:
            raise DeviceTimeout(self.device, f"no TCP connection within {self.timeout_s} s", fix) from None
        except OSError as e:
            raise DeviceError(self.device, f"cannot connect: {e}", fix) from None
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)  # small commands, answer fast
        sock.settimeout(None)  # the reader blocks; disconnect() wakes it by shutting the socket
        with self._state_lock:
            self._sock, self._fault, self._closing = sock, None, False
            self._reset_stream_state()
        self._replies = queue.Queue()
        self._reader = threading.Thread(target=self._read_loop, args=(sock,), daemon=True, name=self._reader_name)
        self._reader.start()

    def disconnect(self) -> None:
        with self._state_lock:
            sock, self._sock = self._sock, None
            self._closing = True
        if sock is not None:
            try:
                sock.shutdown(socket.SHUT_RDWR)
            except OSError:
                pass
            sock.close()
        if self._reader is not None and self._reader is not threading.current_thread():
            self._reader.join(2.0)
        self._reader = None

    def __enter__(self) -> Self:
        self.connect()
        return self

    def __exit__(self, *exc) -> None:
        self.disconnect()

    # --- request / reply -------------------------------------------------------------------------
    def _send(self, line: str) -> None:
        """Send one line that gets no reply."""
        with self._cmd_lock:
            self._write(line, line.split()[0])

    def _write(self, line: str, what: str) -> None:
        """Send one line (the caller holds _cmd_lock); `what` names it when not connected."""
        self._raise_fault()
        sock = self._sock
        if sock is None:
            raise DeviceError(self.device, f"not connected ({what})", "call connect() first")
        try:
            sock.sendall((line + "\n").encode("ascii"))
        except OSError as e:
            self._fail(
                DeviceError, f"sending {line.split()[0]} failed: {e}", "check the connection, then connect() again"
            )

    def _command(self, line: str) -> list[str]:
        """Send one command, wait for its reply; returns the reply's words (starting 'OK', VERB)."""
        verb = line.split()[0]
        with self._cmd_lock:
            self._write(line, f"command {verb}")
            try:
                reply = self._replies.get(timeout=self.timeout_s)
            except queue.Empty:
                # A late reply would be read as the next command's answer: the link is unusable now.
                self._set_fault(DeviceError, f"link out of sync after {verb} timed out", "call connect() again")
                raise DeviceTimeout(
                    self.device,
                    f"no reply to {verb} within {self.timeout_s} s",
                    "check that the controller is running; raise timeout_s if it is slow",
                ) from None
            if reply is None:  # the reader hit a fault
                self._raise_fault()
            words = reply.split()
            if words[0] == "ERR":
                raise self._refused(line, reply, words)
            if len(words) < 2 or words[0] != "OK" or words[1] != (verb if verb != "PING" else "PONG"):
                self._fail(
                    DeviceError, f"reply {reply!r} does not answer {verb}", "the link is out of sync: connect() again"
                )
            return words

    # --- the sticky link fault -------------------------------------------------------------------
    def _set_fault(self, kind: type[DeviceError], problem: str, fix: str) -> None:
        with self._state_lock:
            if self._fault is None:
                self._fault = (kind, problem, fix)
        self._replies.put(None)  # wake a waiting command

    def _fail(self, kind: type[DeviceError], problem: str, fix: str) -> None:
        self._set_fault(kind, problem, fix)
        self._raise_fault()

    def _raise_fault(self) -> None:
        with self._state_lock:
            fault = self._fault
        if fault is not None:
            kind, problem, fix = fault
            raise kind(self.device, problem, fix)

    # --- the reader thread -----------------------------------------------------------------------
    def _read_loop(self, sock: socket.socket) -> None:
        buf = b""
        while True:
            try:
                chunk = sock.recv(65536)
            except OSError:
                chunk = b""
            if not chunk:
                with self._state_lock:
                    closing, detail = self._closing or self._sock is not sock, self._closed_detail()
                if not closing:
                    self._set_fault(
                        DeviceError,
                        f"connection closed by the controller{detail}",
                        "check the cable and the controller, then connect() again",
                    )
                return
            buf += chunk
            *lines, buf = buf.split(b"\n")
            for raw in lines:
                if not self._dispatch(raw.rstrip(b"\r")):
                    return
            if len(buf) > self._max_line_bytes:
                self._set_fault(
                    DeviceError,
                    self._too_long_problem(buf),
                    f"the peer does not speak {self._protocol}: check the port",
                )
                return

    def _dispatch(self, raw: bytes) -> bool:
        """Route one line; False (after setting the fault) if it is not the protocol."""
        try:
            line = raw.decode("ascii")
        except UnicodeDecodeError:
            line = None
        if line is not None:
            if line.startswith("OK ") or line.startswith("ERR ") or line in self._bare_replies:
                self._replies.put(line)
                return True
            if self._on_push(line):
                return True
        self._set_fault(
            DeviceError,
            f"malformed line from the controller: {raw[:80]!r}",
            f"the peer does not speak {self._protocol}: check the port and the firmware",
        )
        return False
