"""`spectralgrasp hw ...`: talk to real hardware (check a configuration, scan, switch the suction relay)."""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Optional

import typer
from rich.console import Console

from spectralgrasp.cli.common import _fail, hw_app
from spectralgrasp.errors import SpectralGraspError


def _quiet_pymodbus() -> None:
    # pymodbus logs every timeout and lost connection itself; the typed error already says it once.
    logging.getLogger("pymodbus").setLevel(logging.CRITICAL)


@hw_app.command("suction")
def suction(
    state: str = typer.Argument(..., help="on or off."),
    modbus: str = typer.Option(
        ..., "--modbus", help="serial:///dev/ttyUSB0?baudrate=38400&parity=E, rtu+tcp://HOST:PORT or tcp://HOST:PORT."
    ),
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


@hw_app.command("check")
def check(
    config: Path = typer.Argument(..., help="Hardware configuration (TOML; see docs/hardware.md)."),
    json_path: Optional[Path] = typer.Option(None, "--json", help="Also write the reports here."),
) -> None:
    """Connect to each configured device (simulated ones too) and report model, firmware, latency.

    Exit status: 0 all reachable, 1 some device not reachable, 2 the configuration is invalid."""
    from rich.markup import escape
    from rich.table import Table

    from spectralgrasp.devices.check import check_devices
    from spectralgrasp.devices.config import load_config
    from spectralgrasp.util_io import write_json

    _quiet_pymodbus()
    try:
        cfg = load_config(config)
    except SpectralGraspError as e:
        _fail(e)
    reports = check_devices(cfg) + [_calibration_report(cfg)]
    table = Table(title=f"hardware check: {config}")
    for col in ("device", "kind", "where", "reachable", "model", "firmware", "latency", "found"):
        table.add_column(col)
    for r in reports:
        ok = {True: "[green]yes[/]", False: "[bold red]NO[/]", None: "-"}[r.reachable]
        lat = f"{r.latency_ms:.3f} ms" if r.latency_ms is not None else ""
        table.add_row(
            r.section,
            r.kind,
            escape(r.target),
            ok,
            escape(r.model),
            escape(r.firmware),
            lat,
            escape(r.error or r.detail),
        )
    Console(width=200).print(table)
    if json_path:
        write_json(json_path, {"config": str(config), "devices": [r.to_dict() for r in reports]})
    if any(r.reachable is False for r in reports):
        raise typer.Exit(1)


def _calibration_report(cfg):
    """hw check's row for the camera-robot calibration a real arm needs (what hw sort will load)."""
    from spectralgrasp.cell.hardware import robot_calibration
    from spectralgrasp.devices.check import DeviceReport

    where = str(cfg.robot.get("calibration") or "-")
    if cfg.robot.kind == "sim":
        return DeviceReport("calibration", "-", where, None, detail="simulated arm: none needed")
    try:
        cal = robot_calibration(cfg)
    except SpectralGraspError as e:
        return DeviceReport("calibration", "robot", where, False, error=str(e))
    return DeviceReport(
        "calibration",
        "robot",
        where,
        True,
        detail=f"{cal.n_points} pairs, RMS residual {cal.rms_residual_mm:.2f} mm, worst {cal.max_residual_mm:.2f} mm",
    )


@hw_app.command("scan")
def scan(
    config: Path = typer.Argument(..., help="Hardware configuration (TOML) naming the camera and the servo."),
    output: Path = typer.Option(..., "--output", "-o", help="Raw scan file to write (HDF5)."),
    prompt: bool = typer.Option(
        True, "--prompt/--no-prompt", help="Ask the operator to cover the lens / lay the white panel / place the scene."
    ),
) -> None:
    """Record dark and white references and one facet sweep on the configured rig; write the raw scan."""
    from spectralgrasp.cube.scanfile import write_scan
    from spectralgrasp.devices.check import OperatorStage, acquire_configured_scan
    from spectralgrasp.devices.config import load_config

    try:
        cfg = load_config(config)
        ask = (lambda text: typer.prompt(text, default="", show_default=False)) if prompt else None
        stage = OperatorStage(ask)
        raw = acquire_configured_scan(cfg, stage)
        write_scan(output, raw)
    except SpectralGraspError as e:
        _fail(e)
    typer.echo(f"wrote {output}: {raw.n_frames} frames x {raw.n_bands} bands x {raw.width} px")
