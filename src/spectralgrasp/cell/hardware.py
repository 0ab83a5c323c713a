"""The sorting cell built from a hardware TOML (devices/config.py): which arm and which valve the loop drives.

`spectralgrasp hw sort CONFIG` runs the sorting loop with the executor (cell.arm_executor) on the
devices the file names, under the safety layer (cell.safety). What a configuration may ask for:

* robot and suction both `sim`: the simulated arm and cup (what `experiment sorting` uses);
* robot `tcp` (SGARM/1) and suction `modbus`: the real drivers. A real arm is refused without its
  camera-robot calibration (`robot.calibration`, the file `spectralgrasp calibrate robot` writes):
  perception's suction points are in the imager's table frame and only that transform puts them
  in the arm's base frame; the layout's nominal transform is right only in the simulation.

The loop's scans, its perception (the oracle, cell.oracle) and its account of where each piece
ended all come from the simulated world here: the real camera -> cube -> perception -> loop path,
and an account of the pieces from the scans rather than from simulation truth, are not wired yet.
So the real drivers run against the loopback rig (cell.hil, `loopback=True`): the command starts
the SGARM/1 controller whose arm is the MuJoCo arm, and the Modbus relay whose coil is the MuJoCo
cup, on the host and ports the file names (loopback only), and connects the drivers as the file
configures them. Without `loopback`, a real robot is refused with that reason. A mixed file (a real
valve on the simulated arm, or the reverse) is refused too: the rig simulates both ends together.
The camera and the servo must be `sim` (the kinematic scans are the simulated world's).
"""

from __future__ import annotations

import urllib.parse
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterator

from spectralgrasp.devices.config import HardwareConfig
from spectralgrasp.errors import CalibrationError, FieldError

_LOOPBACK = ("127.0.0.1", "localhost", "::1")


@dataclass
class HardwareCell:
    cell: Any  # cell.safety.GuardedCell: what run_sorting and Safety get
    executor: Any  # cell.arm_executor.ArmExecutor
    description: str  # what drives what, for the summary
    rig: Any = None  # cell.hil.LoopbackRig when the drivers run against it


def robot_calibration(cfg: HardwareConfig):
    """The table -> robot base calibration a real arm needs (None for the simulated arm).
    FieldError naming `robot.calibration` when it is missing or cannot be read, with the fix."""
    from spectralgrasp.motion.calibration import load_robot_calibration

    if cfg.robot.kind == "sim":
        return None
    fix = (
        "fit it from touched marks: spectralgrasp calibrate robot points.json -o robot.json, then add "
        'calibration = "robot.json" under [robot] '
        '(see docs/hardware.md, "Running the sorting loop on real hardware")'
    )
    name = cfg.robot.get("calibration")
    if not name:
        raise FieldError(
            cfg.source,
            "robot.calibration",
            "missing: a real arm needs the camera-robot calibration "
            "(imager table frame -> robot base) to reach the points perception reports",
            fix,
        )
    path = Path(name)
    if not path.is_absolute() and cfg.source != "(defaults)":
        path = Path(cfg.source).parent / path
    try:
        return load_robot_calibration(path)
    except CalibrationError as e:
        raise FieldError(cfg.source, "robot.calibration", f"{path} cannot be used: {e}", fix) from None


def _check_kinds(cfg: HardwareConfig) -> None:
    if cfg.camera.kind != "sim" or cfg.servo.kind != "sim":
        raise FieldError(
            cfg.source,
            "camera.kind",
            "hw sort scans the simulated world (the oracle's kinematic "
            "scans); a real camera's cubes are not wired into the loop yet",
            'set camera.kind and servo.kind to "sim" (scan with spectralgrasp hw scan meanwhile)',
        )
    if (cfg.robot.kind == "sim") != (cfg.suction.kind == "sim"):
        real, sim = ("robot", "suction") if cfg.robot.kind != "sim" else ("suction", "robot")
        raise FieldError(
            cfg.source,
            f"{sim}.kind",
            f"a real {real} with the simulated {sim}: one cell drives both "
            "(the loopback rig simulates both ends together)",
            'make both "sim", or both real drivers',
        )


def _check_loopback(cfg: HardwareConfig, loopback: bool) -> None:
    if cfg.robot.kind == "sim":
        return
    if not loopback:
        raise FieldError(
            cfg.source,
            "robot.kind",
            "the sorting loop's scans, perception and account of the pieces "
            "come from the simulated world, so a real arm cannot sort real pieces with it yet",
            "run with --loopback to drive these drivers against the simulated cell (docs/hardware.md)",
        )
    if cfg.robot.get("host") not in _LOOPBACK:
        raise FieldError(
            cfg.source,
            "robot.host",
            f"{cfg.robot.get('host')!r}: --loopback serves the rig's controller on this machine only",
            'host = "127.0.0.1"',
        )
    u = urllib.parse.urlsplit(cfg.suction.get("url"))
    if u.scheme != "rtu+tcp" or u.hostname not in _LOOPBACK or not u.port:
        raise FieldError(
            cfg.source,
            "suction.url",
            f"{cfg.suction.get('url')!r}: --loopback serves the rig's relay as RTU over TCP on this machine",
            'url = "rtu+tcp://127.0.0.1:5021"',
        )


@contextmanager
def hardware_cell(
    cfg: HardwareConfig, scene, *, loopback: bool = False, time_scale: float = 1.0
) -> Iterator[HardwareCell]:
    """The cell (guarded) and the executor the configuration asks for, around `scene` (module docstring)."""
    from spectralgrasp.cell.arm_executor import ArmExecutor
    from spectralgrasp.cell.safety import GuardedCell, SafetyLimits

    _check_kinds(cfg)
    calibration = robot_calibration(cfg)  # before anything else about a real arm: the key and the fix
    _check_loopback(cfg, loopback)
    if cfg.robot.kind == "sim":
        from spectralgrasp.cell.sim_robot import arm_cell

        raw = arm_cell(scene)
        raw.settle(0.2)
        cell = GuardedCell(raw)
        yield HardwareCell(cell, ArmExecutor(cell), "simulated arm (MuJoCo, MZ04 class) + simulated cup")
        return
    from spectralgrasp.cell.hil import loopback_rig
    from spectralgrasp.devices.check import open_device

    r, s = cfg.robot, cfg.suction
    # the guard's timeouts are backstops behind the drivers' own: a little longer than theirs
    limits = SafetyLimits(
        robot_timeout_s=2 * float(r.get("state_timeout_s")) + 0.1,
        suction_timeout_s=(1 + int(s.get("retries"))) * float(s.get("timeout_s")) + 0.5,
    )
    with loopback_rig(
        scene,
        time_scale=time_scale,
        limits=limits,
        calibration=calibration,
        robot_port=int(r.get("port")),
        relay_port=urllib.parse.urlsplit(s.get("url")).port,
        open_robot=lambda port: open_device(r),
        open_cup=lambda url: open_device(s),
    ) as rig:
        yield HardwareCell(
            rig.cell,
            rig.executor,
            f"TcpRobot (SGARM/1, {r.get('host')}:{r.get('port')}) + "
            f"ModbusSuctionCup ({s.get('url')}), against the loopback rig (MuJoCo arm and cup)",
            rig,
        )
