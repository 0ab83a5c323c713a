"""A loopback Modbus relay board for tests and trials: pymodbus' own server, RTU framing over TCP.

Serial-to-Ethernet gateways forward RTU frames unchanged over a TCP socket ("RTU over TCP"), so
this server is on the wire exactly what `devices.suction_modbus` sees behind such a gateway: the
same frames, CRC and exception responses as an RS-485 relay board would send. Run it by hand:

    uv run python -m spectralgrasp.devices.fake_modbus_relay --port 0
    uv run spectralgrasp hw suction on --modbus rtu+tcp://127.0.0.1:PORT

The board: `n_coils` coils (relays) from address 0, all off at start, one Modbus device id
(default 1), device identification (function 43/14: vendor, product code, revision) like boards
that report it. Requests for another device id are not answered (as on an RS-485 bus, where
nobody else has that address), so the client times out.

Faults (`--fault`), each on every coil request, so a test sees the failure its name says:
- `silent`: never answers (a dead board behind a live gateway) -> the client times out;
- `exception`: answers with Modbus exception 4, SERVER DEVICE FAILURE;
- `drop`: closes the TCP connection instead of answering (gateway reboot, cable pulled);
- `stuck`: acknowledges writes but the coil keeps its state (a relay output that is not driven),
  so only the read-back notices.

In-process (`FakeRelay`, for tests and the loopback cell rig, cell.hil), a `RelayState` is shared
with the server while it runs: the fault can change mid-run, `exception_on_write` answers the n-th
coil write with exception 4 (a board that fails once, mid-pick), `on_coil` is told of every write
the board accepts (the loopback rig switches the MuJoCo cup's valve with it) and `read_inputs`
gives the discrete inputs' live values (function 2: the cup's part-present switch wired to input 0).

It binds to loopback only and stops itself after `--lifetime-s` so a forgotten one cannot linger.
It prints `listening on 127.0.0.1:PORT` once it accepts connections. With `--serial TTY` it serves
RTU on a serial port instead (the tests use a pseudo-terminal pair as a null-modem cable;
Linux pseudo-terminals refuse parity bits, so that test runs 8N1).
"""

from __future__ import annotations

import argparse
import asyncio
import logging
import threading
from dataclasses import dataclass
from typing import Any, Callable, Literal, Sequence

from pymodbus import FramerType
from pymodbus.constants import ExcCodes
from pymodbus.pdu.device import ModbusDeviceIdentification
from pymodbus.server import ModbusSerialServer, ModbusTcpServer
from pymodbus.simulator import DataType, SimData, SimDevice

from spectralgrasp.errors import FieldError

Fault = Literal["none", "silent", "exception", "drop", "stuck"]
FAULTS: tuple[str, ...] = ("none", "silent", "exception", "drop", "stuck")
_LOOPBACK = ("127.0.0.1", "localhost")
_WRITE_CODES = (5, 15)  # write single coil, write multiple coils
IDENTITY = {"VendorName": "SpectralGrasp", "ProductCode": "FAKE-RELAY-8", "MajorMinorRevision": "1.0"}


_READ_INPUTS = 2  # read discrete inputs


@dataclass
class RelayState:
    """What an in-process relay shares with the code that runs it (module docstring). Mutable on
    purpose: it is the board's live state, read by the server on every request."""

    fault: str = "none"
    exception_on_write: int | None = None  # answer the n-th coil write (1-based) with exception 4
    on_coil: Callable[[int, bool], None] | None = None  # (coil address, value) after an accepted write
    read_inputs: Callable[[], Sequence[bool]] | None = None  # discrete inputs from address 0
    writes: int = 0  # coil writes received
    port: int | None = None  # set once the server listens
    _server: Any = None
    _loop: Any = None


async def serve(
    port: int = 0,
    host: str = "127.0.0.1",
    device_id: int = 1,
    n_coils: int = 8,
    fault: Fault = "none",
    lifetime_s: float = 300.0,
    serial_port: str | None = None,
    parity: str = "E",
    state: RelayState | None = None,
    announce: bool = True,
) -> None:
    """Serve on loopback TCP (RTU framing), or on `serial_port` (a tty: RTU as on RS-485, 38400 baud)."""
    if host not in _LOOPBACK:
        raise FieldError(
            "devices.fake_modbus_relay.serve",
            "host",
            f"the fake relay binds to loopback only, got host={host!r} (use 127.0.0.1)",
        )
    state = state if state is not None else RelayState(fault=fault)
    if state.fault not in FAULTS:
        raise FieldError(
            "devices.fake_modbus_relay.serve", "fault", f"unknown fault {state.fault!r}; one of {', '.join(FAULTS)}"
        )
    server: ModbusTcpServer | None = None

    async def action(function_code, start_address, address, count, current_registers, set_values):
        fault = state.fault
        writing = function_code in _WRITE_CODES and set_values is not None
        if writing:
            state.writes += 1
            if state.writes == state.exception_on_write:
                return ExcCodes.DEVICE_FAILURE
        if function_code == _READ_INPUTS and state.read_inputs is not None and fault == "none":
            bits = list(state.read_inputs())
            for a in range(address, address + count):  # as pymodbus' bit block reads them back
                r, b = a - start_address, a % 16
                if 0 <= r < len(current_registers):
                    on = a < len(bits) and bool(bits[a])
                    current_registers[r] = (
                        (current_registers[r] | (1 << b)) if on else (current_registers[r] & ~(1 << b))
                    )
        if writing and fault == "none" and state.on_coil is not None:
            for i, v in enumerate(set_values):
                state.on_coil(address + i, bool(v))
        if fault == "silent":
            await asyncio.sleep(lifetime_s)  # the answer never comes while anyone waits for it
        elif fault == "exception":
            return ExcCodes.DEVICE_FAILURE
        elif fault == "drop":
            for conn in list(server.active_connections.values()):
                conn.close()
        elif fault == "stuck" and function_code in _WRITE_CODES and set_values is not None:
            # The write is acknowledged but the output keeps its state: make the update a no-op.
            set_values[:] = list(current_registers[address - start_address : address - start_address + count])
        return None

    identity = ModbusDeviceIdentification(info_name=IDENTITY)
    # Non-shared blocks (coils, discrete inputs, holding, input registers): one bit per coil address.
    device = SimDevice(
        id=device_id,
        identity=identity,
        action=action,
        simdata=(
            [SimData(0, count=n_coils, values=False, datatype=DataType.BITS)],
            [SimData(0, count=1, values=False, datatype=DataType.BITS)],
            [SimData(0, count=1, values=0, datatype=DataType.REGISTERS)],
            [SimData(0, count=1, values=0, datatype=DataType.REGISTERS)],
        ),
    )

    async def nobody(*_args):  # id 0 stands for every other id: on a bus nobody answers those
        await asyncio.sleep(lifetime_s)

    others = SimDevice(id=0, action=nobody, simdata=[SimData(0, count=1, values=0, datatype=DataType.REGISTERS)])
    if serial_port is None:
        server = ModbusTcpServer([device, others], framer=FramerType.RTU, address=(host, port), identity=identity)
        await server.serve_forever(background=True)
        bound = server.transport.sockets[0].getsockname()
        where = f"{bound[0]}:{bound[1]}"
        state._server, state._loop, state.port = server, asyncio.get_running_loop(), int(bound[1])
    else:
        server = ModbusSerialServer(
            [device, others], framer=FramerType.RTU, port=serial_port, baudrate=38400, parity=parity, identity=identity
        )
        await server.serve_forever(background=True)
        where = serial_port
    if announce:
        print(f"listening on {where} (device id {device_id}, {n_coils} coils, fault {state.fault})", flush=True)
    try:
        await asyncio.wait_for(server.serving, timeout=lifetime_s)
    except asyncio.TimeoutError:
        pass
    finally:
        await server.shutdown()


class FakeRelay:
    """The relay served from a thread of this process (RTU over TCP on loopback); a context manager.

    `state` (RelayState) is the board's live state: change its fault, or hook its coil and inputs."""

    def __init__(
        self,
        state: RelayState | None = None,
        device_id: int = 1,
        n_coils: int = 8,
        lifetime_s: float = 300.0,
        port: int = 0,
    ):
        self.state = state if state is not None else RelayState()
        self._port = port
        self._args = dict(device_id=device_id, n_coils=n_coils, lifetime_s=lifetime_s, state=self.state, announce=False)
        self._thread: threading.Thread | None = None
        self._error: BaseException | None = None

    @property
    def url(self) -> str:
        return f"rtu+tcp://127.0.0.1:{self.state.port}"

    def start(self) -> "FakeRelay":
        logging.getLogger("pymodbus").setLevel(logging.CRITICAL)  # injected faults are not server errors

        def run() -> None:
            try:
                asyncio.run(serve(self._port, **self._args))
            except BaseException as e:  # noqa: BLE001 -- reported by start()
                self._error = e

        self._thread = threading.Thread(target=run, daemon=True, name="fake-relay")
        self._thread.start()
        while self.state.port is None and self._thread.is_alive():
            self._thread.join(0.01)
        if self.state.port is None:
            raise RuntimeError(f"the fake relay did not start: {self._error!r}")
        return self

    def stop(self) -> None:
        server, loop = self.state._server, self.state._loop
        if server is not None and loop is not None and self._thread is not None and self._thread.is_alive():
            try:
                asyncio.run_coroutine_threadsafe(server.shutdown(), loop).result(5.0)
            except Exception:  # noqa: BLE001 -- already shutting down
                pass
            self._thread.join(5.0)

    def __enter__(self) -> "FakeRelay":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description="Fake Modbus relay board (RTU framing over TCP, loopback).")
    p.add_argument("--port", type=int, default=0, help="TCP port (0: pick a free one)")
    p.add_argument("--device-id", type=int, default=1)
    p.add_argument("--coils", type=int, default=8)
    p.add_argument("--fault", choices=FAULTS, default="none")
    p.add_argument("--lifetime-s", type=float, default=300.0)
    p.add_argument("--serial", default=None, help="serve on this tty instead of TCP (RTU, 38400 baud)")
    p.add_argument("--parity", choices=("N", "E", "O"), default="E", help="serial parity (pseudo-terminals: N)")
    a = p.parse_args(argv)
    logging.getLogger("pymodbus").setLevel(logging.CRITICAL)  # injected faults are not server errors
    asyncio.run(
        serve(
            a.port,
            device_id=a.device_id,
            n_coils=a.coils,
            fault=a.fault,
            lifetime_s=a.lifetime_s,
            serial_port=a.serial,
            parity=a.parity,
        )
    )


if __name__ == "__main__":  # pragma: no cover
    main()
