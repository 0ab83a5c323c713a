"""`ModbusSuctionCup`: the Bernoulli cup's air valve on a Modbus RTU relay (coil), via pymodbus.

The release switched the cup's solenoid valve with a Modbus RTU relay board on RS-485: coil 0,
38400 baud, 8 data bits, even parity, 1 stop bit (8E1). The same board is often reached through
a serial-to-Ethernet gateway, which forwards the RTU frames (with their CRC) over TCP. So three
links, all named by one URL:

| URL                                                   | link                                     |
|-------------------------------------------------------|------------------------------------------|
| `serial:///dev/ttyUSB0?baudrate=38400&parity=E`       | RTU on a serial port (USB RS-485 adapter) |
| `rtu+tcp://HOST:PORT`                                 | RTU frames over TCP (serial gateway)     |
| `tcp://HOST:PORT`                                     | Modbus TCP (MBAP header, no CRC)         |

Serial query keys: `baudrate` (default 38400), `parity` (N, E, O; default E), `stopbits` (1, 2),
`bytesize` (7, 8). The device id (the board's address on the bus, 1..247) and the coil are
separate settings (`device_id`, `coil`), because one bus carries several boards.

Every write is checked by reading the coil back: a board that acknowledges but whose output is
not driven (or a wrong coil address that happens to exist) shows up as a mismatch, not as a
piece dropped later. `is_active()` always asks the board, never a cached value.

The cup's part-present switch (a pressure switch that closes when a piece rests on the net) is
read from one of the board's digital inputs where it is wired there (`part_present_input`,
function 2, read discrete inputs); without it `has_part_present` is False and the cell descends
to its stand-off instead of stopping on the switch, and has no dropped-piece watch.

Errors: no answer within `timeout_s` after `retries` repeats -> DeviceTimeout; a lost or refused
connection -> DeviceError; a Modbus exception response -> DeviceError naming the exception and
what usually causes it. Writing a coil is idempotent, so repeating a request is safe.
"""

from __future__ import annotations

import threading
import time
import urllib.parse
from dataclasses import dataclass

from pymodbus import FramerType
from pymodbus.client import ModbusSerialClient, ModbusTcpClient
from pymodbus.exceptions import ConnectionException, ModbusException, ModbusIOException

from spectralgrasp.errors import DeviceError, DeviceTimeout, FieldError

# Modbus exception codes (Modbus Application Protocol v1.1b3, section 7) and their usual cause here.
EXCEPTION_CODES = {
    1: ("ILLEGAL FUNCTION", "the device does not implement coils (function 1/5): is it a relay board?"),
    2: ("ILLEGAL DATA ADDRESS", "the coil does not exist on this board: check `coil` (0-based)"),
    3: ("ILLEGAL DATA VALUE", "the board refused the value: check its firmware"),
    4: ("SERVER DEVICE FAILURE", "the board reports an internal fault: power-cycle it"),
    5: ("ACKNOWLEDGE", "the board is busy with a long operation: retry later"),
    6: ("SERVER DEVICE BUSY", "the board is busy: retry later, or raise `retries`"),
    8: ("MEMORY PARITY ERROR", "the board's memory is faulty: replace it"),
    10: ("GATEWAY PATH UNAVAILABLE", "the gateway is misconfigured: check its serial settings"),
    11: (
        "GATEWAY TARGET FAILED TO RESPOND",
        "no board answered behind the gateway: check `device_id`, "
        "baud rate, parity and the RS-485 wiring (A/B, termination)",
    ),
}
_PARITIES = ("N", "E", "O")


@dataclass(frozen=True)
class ModbusLink:
    """Where the relay board is and how to talk to it (defaults: the release's 8E1 at 38400 baud)."""

    transport: str  # "serial", "rtu+tcp" or "tcp"
    address: str  # serial device path, or TCP host
    tcp_port: int = 502
    baudrate: int = 38400
    parity: str = "E"
    stopbits: int = 1
    bytesize: int = 8

    @property
    def url(self) -> str:
        if self.transport == "serial":
            return f"serial://{self.address}?baudrate={self.baudrate}&parity={self.parity}"
        return f"{self.transport}://{self.address}:{self.tcp_port}"


def parse_modbus_url(url: str, source: str = "modbus URL", field: str = "url") -> ModbusLink:
    """`serial:///dev/ttyUSB0?baudrate=38400&parity=E`, `rtu+tcp://HOST:PORT` or `tcp://HOST:PORT`."""
    fix = "use serial:///dev/ttyUSB0?baudrate=38400&parity=E, rtu+tcp://HOST:PORT or tcp://HOST:PORT"
    if not isinstance(url, str):
        raise FieldError(source, field, f"{url!r} is not a string", fix)
    try:
        u = urllib.parse.urlsplit(url)
        query = urllib.parse.parse_qs(u.query, strict_parsing=bool(u.query))
        tcp_port = u.port
        host = u.hostname
    except ValueError as e:
        raise FieldError(source, field, f"{url!r} is not a valid URL ({e})", fix) from None
    scheme = u.scheme.lower()
    if scheme == "serial":
        if not u.path or u.netloc:
            raise FieldError(source, field, f"{url!r} names no serial device (three slashes: serial:///dev/...)", fix)
        unknown = set(query) - {"baudrate", "parity", "stopbits", "bytesize"}
        if unknown:
            raise FieldError(
                source,
                field,
                f"unknown serial option(s) {sorted(unknown)} in {url!r}",
                "use baudrate, parity, stopbits, bytesize",
            )
        opts = {k: v[-1] for k, v in query.items()}

        def integer(key: str, default: int, allowed: range | tuple[int, ...]) -> int:
            allowed_text = (
                f"{allowed.start}..{allowed.stop - 1}" if isinstance(allowed, range) else ", ".join(map(str, allowed))
            )
            raw = opts.get(key, str(default))
            try:
                val = int(raw)
            except ValueError:
                val = None
            if val is None or val not in allowed:
                raise FieldError(source, f"{field}.{key}", f"{raw!r} is not one of {allowed_text}", fix)
            return val

        parity = opts.get("parity", "E").upper()
        if parity not in _PARITIES:
            raise FieldError(source, f"{field}.parity", f"{opts['parity']!r} is not N, E or O", "e.g. parity=E")
        return ModbusLink(
            "serial",
            u.path,
            baudrate=integer("baudrate", 38400, range(300, 4_000_001)),
            parity=parity,
            stopbits=integer("stopbits", 1, (1, 2)),
            bytesize=integer("bytesize", 8, (7, 8)),
        )
    if scheme in ("rtu+tcp", "tcp"):
        if not host:
            raise FieldError(source, field, f"{url!r} names no host", fix)
        if query or u.path not in ("", "/"):
            raise FieldError(source, field, f"{url!r}: a TCP link takes no path or options", fix)
        return ModbusLink(scheme, host, tcp_port=502 if tcp_port is None else tcp_port)
    raise FieldError(source, field, f"scheme {u.scheme!r} of {url!r} is not serial, rtu+tcp or tcp", fix)


class ModbusSuctionCup:
    """SuctionCup on one coil of a Modbus relay board. Thread-safe; use as a context manager.

    timeout_s: how long one request waits for its answer; retries: how often it is repeated
    before DeviceTimeout (so a dead board costs (1 + retries) x timeout_s).
    """

    def __init__(
        self,
        link: ModbusLink | str,
        *,
        device_id: int = 1,
        coil: int = 0,
        timeout_s: float = 0.5,
        retries: int = 2,
        part_present_input: int | None = None,
    ):
        self.link = parse_modbus_url(link) if isinstance(link, str) else link
        if not (isinstance(device_id, int) and 0 <= device_id <= 247):
            raise FieldError(
                "ModbusSuctionCup",
                "device_id",
                f"{device_id!r} is not a Modbus device id",
                "pass the board's address, an int in 1..247 (0 is broadcast, never answered)",
            )
        if not (isinstance(coil, int) and 0 <= coil <= 0xFFFF):
            raise FieldError(
                "ModbusSuctionCup",
                "coil",
                f"{coil!r} is not a coil address",
                "pass the 0-based coil address, an int in 0..65535 (the release: 0)",
            )
        if not (isinstance(timeout_s, (int, float)) and 0 < timeout_s <= 60):
            raise FieldError("ModbusSuctionCup", "timeout_s", f"{timeout_s!r} must be in (0, 60] s", "e.g. 0.5")
        if not (isinstance(retries, int) and 0 <= retries <= 10):
            raise FieldError("ModbusSuctionCup", "retries", f"{retries!r} must be an int in 0..10", "e.g. 2")
        if part_present_input is not None and not (
            isinstance(part_present_input, int) and 0 <= part_present_input <= 0xFFFF
        ):
            raise FieldError(
                "ModbusSuctionCup",
                "part_present_input",
                f"{part_present_input!r} is not an input address",
                "pass the 0-based discrete input the cup's pressure switch is wired to, or None",
            )
        self.device_id, self.coil = device_id, coil
        self.part_present_input = part_present_input
        self.timeout_s, self.retries = float(timeout_s), retries
        self.device = f"suction relay {self.link.url} (device id {device_id}, coil {coil})"
        self._client: ModbusSerialClient | ModbusTcpClient | None = None
        self._lock = threading.Lock()

    # --- connection ------------------------------------------------------------------------------
    def connect(self) -> None:
        """Open the link and read the coil once, so a board that does not answer fails here."""
        self.disconnect()
        ln = self.link
        if ln.transport == "serial":
            client = ModbusSerialClient(
                ln.address,
                framer=FramerType.RTU,
                baudrate=ln.baudrate,
                parity=ln.parity,
                stopbits=ln.stopbits,
                bytesize=ln.bytesize,
                timeout=self.timeout_s,
                retries=self.retries,
                reconnect_delay=0,
            )
            fix = (
                f"check that {ln.address} exists and is readable by this user (group dialout), "
                "and that the USB RS-485 adapter is plugged in"
            )
        else:
            framer = FramerType.RTU if ln.transport == "rtu+tcp" else FramerType.SOCKET
            client = ModbusTcpClient(
                ln.address,
                port=ln.tcp_port,
                framer=framer,
                timeout=self.timeout_s,
                retries=self.retries,
                reconnect_delay=0,
            )
            fix = (
                f"check that the gateway is powered and listening on {ln.address}:{ln.tcp_port} "
                "(for a test: uv run python -m spectralgrasp.devices.fake_modbus_relay --port 0)"
            )
        if not client.connect():
            client.close()
            raise DeviceError(self.device, "cannot open the link", fix)
        with self._lock:
            self._client = client
        try:
            self.is_active()
        except BaseException:
            self.disconnect()
            raise

    def disconnect(self) -> None:
        """Close the link; the coil keeps its state (the cell releases the cup before it disconnects)."""
        with self._lock:
            client, self._client = self._client, None
        if client is not None:
            client.close()

    def __enter__(self) -> "ModbusSuctionCup":
        self.connect()
        return self

    def __exit__(self, *exc) -> None:
        self.disconnect()

    # --- SuctionCup ------------------------------------------------------------------------------
    def activate(self) -> None:
        self._set(True)

    def release(self) -> None:
        self._set(False)

    def is_active(self) -> bool:
        r = self._request("read coil", lambda c: c.read_coils(self.coil, count=1, device_id=self.device_id))
        bits = getattr(r, "bits", None)
        if not bits:
            raise DeviceError(
                self.device,
                f"read coil answered without coil values ({r!r})",
                "check that the device is a relay board (function 1)",
            )
        return bool(bits[0])

    @property
    def has_part_present(self) -> bool:
        return self.part_present_input is not None

    def part_present(self) -> bool:
        """The cup's part-present switch, read from the board's discrete input (never cached)."""
        if self.part_present_input is None:
            raise DeviceError(
                self.device,
                "no part-present switch configured",
                "wire the cup's pressure switch to a digital input and set suction.part_present_input",
            )
        a = self.part_present_input
        r = self._request("read input", lambda c: c.read_discrete_inputs(a, count=1, device_id=self.device_id))
        bits = getattr(r, "bits", None)
        if not bits:
            raise DeviceError(
                self.device,
                f"read input answered without input values ({r!r})",
                "check that the board has digital inputs (function 2)",
            )
        return bool(bits[0])

    # --- extras ----------------------------------------------------------------------------------
    def identify(self) -> dict[str, str]:
        """Vendor, product code and revision (function 43/14), where the board reports them; {} if not."""
        try:
            r = self._request(
                "read device identification", lambda c: c.read_device_information(device_id=self.device_id)
            )
        except DeviceTimeout:
            raise
        except DeviceError:
            return {}  # many relay boards do not implement function 43: not an error
        names = {0: "vendor", 1: "product_code", 2: "revision"}
        info = getattr(r, "information", {}) or {}
        return {
            names[k]: (v.decode("ascii", "replace") if isinstance(v, bytes) else str(v))
            for k, v in info.items()
            if k in names
        }

    def _set(self, on: bool) -> None:
        state = "ON" if on else "OFF"
        self._request(f"write coil {state}", lambda c: c.write_coil(self.coil, on, device_id=self.device_id))
        if self.is_active() != on:
            raise DeviceError(
                self.device,
                f"coil reads back {'OFF' if on else 'ON'} after writing {state}",
                "check the relay's supply and output wiring, and that `coil` is the valve's coil",
            )

    def _request(self, what: str, call):
        with self._lock:
            client = self._client
            if client is None:
                raise DeviceError(self.device, f"not connected ({what})", "call connect() first")
            t0 = time.monotonic()
            try:
                r = call(client)
            except ModbusIOException:
                raise DeviceTimeout(
                    self.device,
                    f"no answer to {what} within {self.timeout_s} s "
                    f"x {1 + self.retries} tries ({time.monotonic() - t0:.2f} s)",
                    "check the board's power, device_id, baud rate and parity, and the RS-485 "
                    "wiring; raise timeout_s if the link is slow",
                ) from None
            except ConnectionException as e:
                raise DeviceError(
                    self.device,
                    f"connection lost during {what}: {e}",
                    "check the cable / gateway, then connect() again",
                ) from None
            except ModbusException as e:
                raise DeviceError(self.device, f"{what} failed: {e}", "check the link settings") from None
        if r.isError():
            code = getattr(r, "exception_code", None)
            name, fix = EXCEPTION_CODES.get(code, (f"exception code {code}", "see the board's manual"))
            raise DeviceError(self.device, f"{what} refused: Modbus exception {code} ({name})", fix)
        return r
