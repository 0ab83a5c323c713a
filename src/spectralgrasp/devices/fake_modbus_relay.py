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

It binds to loopback only and stops itself after `--lifetime-s` so a forgotten one cannot linger.
It prints `listening on 127.0.0.1:PORT` once it accepts connections. With `--serial TTY` it serves
RTU on a serial port instead (the tests use a pseudo-terminal pair as a null-modem cable;
Linux pseudo-terminals refuse parity bits, so that test runs 8N1).
"""

from __future__ import annotations

import argparse
import asyncio
import logging
from typing import Literal

from pymodbus import FramerType
from pymodbus.constants import ExcCodes
from pymodbus.pdu.device import ModbusDeviceIdentification
from pymodbus.server import ModbusSerialServer, ModbusTcpServer
from pymodbus.simulator import DataType, SimData, SimDevice

Fault = Literal["none", "silent", "exception", "drop", "stuck"]
FAULTS: tuple[str, ...] = ("none", "silent", "exception", "drop", "stuck")
_LOOPBACK = ("127.0.0.1", "localhost")
_WRITE_CODES = (5, 15)  # write single coil, write multiple coils
IDENTITY = {"VendorName": "SpectralGrasp", "ProductCode": "FAKE-RELAY-8", "MajorMinorRevision": "1.0"}


async def serve(port: int = 0, host: str = "127.0.0.1", device_id: int = 1, n_coils: int = 8,
                fault: Fault = "none", lifetime_s: float = 300.0, serial_port: str | None = None,
                parity: str = "E") -> None:
    """Serve on loopback TCP (RTU framing), or on `serial_port` (a tty: RTU as on RS-485, 38400 baud)."""
    if host not in _LOOPBACK:
        raise ValueError(f"the fake relay binds to loopback only, got host={host!r} (use 127.0.0.1)")
    if fault not in FAULTS:
        raise ValueError(f"unknown fault {fault!r}; one of {', '.join(FAULTS)}")
    server: ModbusTcpServer | None = None

    async def action(function_code, start_address, address, count, current_registers, set_values):
        if fault == "silent":
            await asyncio.sleep(lifetime_s)  # the answer never comes while anyone waits for it
        elif fault == "exception":
            return ExcCodes.DEVICE_FAILURE
        elif fault == "drop":
            for conn in list(server.active_connections.values()):
                conn.close()
        elif fault == "stuck" and function_code in _WRITE_CODES and set_values is not None:
            # The write is acknowledged but the output keeps its state: make the update a no-op.
            set_values[:] = list(current_registers[address - start_address: address - start_address + count])
        return None

    identity = ModbusDeviceIdentification(info_name=IDENTITY)
    # Non-shared blocks (coils, discrete inputs, holding, input registers): one bit per coil address.
    device = SimDevice(id=device_id, identity=identity, action=action, simdata=(
        [SimData(0, count=n_coils, values=False, datatype=DataType.BITS)],
        [SimData(0, count=1, values=False, datatype=DataType.BITS)],
        [SimData(0, count=1, values=0, datatype=DataType.REGISTERS)],
        [SimData(0, count=1, values=0, datatype=DataType.REGISTERS)]))

    async def nobody(*_args):  # id 0 stands for every other id: on a bus nobody answers those
        await asyncio.sleep(lifetime_s)

    others = SimDevice(id=0, action=nobody, simdata=[SimData(0, count=1, values=0, datatype=DataType.REGISTERS)])
    if serial_port is None:
        server = ModbusTcpServer([device, others], framer=FramerType.RTU, address=(host, port), identity=identity)
        await server.serve_forever(background=True)
        bound = server.transport.sockets[0].getsockname()
        where = f"{bound[0]}:{bound[1]}"
    else:
        server = ModbusSerialServer([device, others], framer=FramerType.RTU, port=serial_port, baudrate=38400,
                                    parity=parity, identity=identity)
        await server.serve_forever(background=True)
        where = serial_port
    print(f"listening on {where} (device id {device_id}, {n_coils} coils, fault {fault})", flush=True)
    try:
        await asyncio.wait_for(server.serving, timeout=lifetime_s)
    except asyncio.TimeoutError:
        pass
    finally:
        await server.shutdown()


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
    asyncio.run(serve(a.port, device_id=a.device_id, n_coils=a.coils, fault=a.fault, lifetime_s=a.lifetime_s,
                      serial_port=a.serial, parity=a.parity))


if __name__ == "__main__":  # pragma: no cover
    main()
