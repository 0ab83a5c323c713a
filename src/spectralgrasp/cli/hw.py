"""`spectralgrasp hw ...`: talk to real hardware (switch the suction relay, check a configuration)."""

from __future__ import annotations

import logging

import typer

from spectralgrasp.cli.common import _fail, hw_app
from spectralgrasp.errors import SpectralGraspError


def _quiet_pymodbus() -> None:
    # pymodbus logs every timeout and lost connection itself; the typed error already says it once.
    logging.getLogger("pymodbus").setLevel(logging.CRITICAL)


@hw_app.command("suction")
def suction(
    state: str = typer.Argument(..., help="on or off."),
    modbus: str = typer.Option(..., "--modbus", help="serial:///dev/ttyUSB0?baudrate=38400&parity=E, "
                                                     "rtu+tcp://HOST:PORT or tcp://HOST:PORT."),
    device_id: int = typer.Option(1, "--device-id", help="The relay board's Modbus address (1..247)."),
    coil: int = typer.Option(0, "--coil", help="The valve's coil (0-based; the release used 0)."),
    timeout_s: float = typer.Option(0.5, "--timeout-s", help="Seconds to wait for each answer."),
) -> None:
    """Switch the suction cup's valve on or off and print the coil as read back from the board."""
    from spectralgrasp.devices.suction_modbus import ModbusSuctionCup

    if state.lower() not in ("on", "off"):
        raise typer.BadParameter(f"STATE must be on or off, got {state!r}")
    _quiet_pymodbus()
    try:
        with ModbusSuctionCup(modbus, device_id=device_id, coil=coil, timeout_s=timeout_s) as cup:
            cup.activate() if state.lower() == "on" else cup.release()
            active = cup.is_active()
    except SpectralGraspError as e:
        _fail(e)
    typer.echo(f"{cup.device}: coil is {'ON' if active else 'OFF'} (read back)")
