"""Build the drivers a hardware configuration names, and check each device: `spectralgrasp hw check`.

For each device the check connects, asks it who it is (model, firmware, where the protocol has a
way to say so), times a few request/reply round trips that reach the device itself (the median is
the latency reported), reads one harmless value (a frame, the encoder angle, the coil state) and
disconnects. It never moves the prism or the arm, nor switches the valve. Simulated devices go through the same
calls, so a configuration can be tried before the hardware is there.
"""

from __future__ import annotations

import statistics
import time
from dataclasses import asdict, dataclass
from importlib.metadata import PackageNotFoundError, version
from typing import Any, Callable

import numpy as np

from spectralgrasp.devices.config import DeviceConfig, HardwareConfig
from spectralgrasp.errors import DeviceError, FieldError, SpectralGraspError

LATENCY_SAMPLES = 5


@dataclass(frozen=True)
class DeviceReport:
    section: str  # camera, servo, suction, robot
    kind: str  # sim, aravis, tcp, modbus
    target: str  # where it was looked for
    reachable: bool | None  # None: not checked here (said why in detail)
    model: str = ""
    firmware: str = ""
    latency_ms: float | None = None  # median request/reply round trip
    detail: str = ""
    error: str = ""

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def _package_version() -> str:
    try:
        return version("spectralgrasp")
    except PackageNotFoundError:  # running from a source tree without metadata
        return "source"


def make_sim_prism(camera: DeviceConfig):
    """The simulated PRISM of a `camera.kind = "sim"` section, looking at a flat grey panel."""
    from spectralgrasp.devices.sim_prism import SimulatedPrism
    from spectralgrasp.sim.rig import QUICK, as_built
    from spectralgrasp.sim.targets import FlatPanel

    rig = as_built()
    if camera.get("quick"):
        rig = rig.with_camera(QUICK)
    return SimulatedPrism(FlatPanel(reflectance=0.5), rig=rig, seed=int(camera.get("seed") or 0))


def camera_wavelengths_nm(cfg: DeviceConfig) -> np.ndarray:
    if cfg.get("wavelength_nm") is not None:
        return np.asarray(cfg.get("wavelength_nm"), dtype=np.float64)
    first, last = cfg.get("wavelength_range_nm")
    return np.linspace(float(first), float(last), int(cfg.get("region")[3]))


def open_device(cfg: DeviceConfig, sim_prism=None):
    """The driver object for one validated section (not connected). Sim camera/servo come from
    `sim_prism` (one SimulatedPrism for both; made here if not given)."""
    if cfg.section in ("camera", "servo") and cfg.kind == "sim":
        prism = sim_prism if sim_prism is not None else make_sim_prism(cfg)
        return prism.camera if cfg.section == "camera" else prism.servo
    if (cfg.section, cfg.kind) == ("camera", "aravis"):
        from spectralgrasp.devices.camera_aravis import AravisLineCamera

        region = cfg.get("region")
        return AravisLineCamera(
            cfg.get("device"),
            wavelength_nm=camera_wavelengths_nm(cfg),
            pixel_format=cfg.get("pixel_format"),
            region=tuple(region) if region else None,
            timestamp="host" if cfg.get("timestamp") == "servo" else cfg.get("timestamp"),
            timestamp_offset_s=float(cfg.get("timestamp_offset_s")),
            saturation_dn=cfg.get("saturation_dn"),
        )
    if (cfg.section, cfg.kind) == ("servo", "tcp"):
        from spectralgrasp.devices.servo_tcp import TcpScanServo

        return TcpScanServo(cfg.get("host"), cfg.get("port"), timeout_s=float(cfg.get("timeout_s")))
    if (cfg.section, cfg.kind) == ("suction", "modbus"):
        from spectralgrasp.devices.suction_modbus import ModbusSuctionCup

        return ModbusSuctionCup(
            cfg.get("url"),
            device_id=cfg.get("device_id"),
            coil=cfg.get("coil"),
            timeout_s=float(cfg.get("timeout_s")),
            retries=cfg.get("retries"),
            part_present_input=cfg.get("part_present_input"),
        )
    if (cfg.section, cfg.kind) == ("robot", "tcp"):
        from spectralgrasp.devices.robot_tcp import TcpRobot

        return TcpRobot(
            cfg.get("host"),
            cfg.get("port"),
            timeout_s=float(cfg.get("timeout_s")),
            state_timeout_s=float(cfg.get("state_timeout_s")),
        )
    if (cfg.section, cfg.kind) == ("suction", "sim"):
        from spectralgrasp.devices.sim_suction import SimulatedSuctionCup

        return SimulatedSuctionCup()
    raise FieldError(
        "devices.check.open_device", "cfg", f"no driver for {cfg.section}.kind = {cfg.kind!r}"
    )  # config validation rules this out


def _target(cfg: DeviceConfig) -> str:
    s = cfg.settings
    if cfg.kind == "sim":
        return "simulator"
    if cfg.kind == "aravis":
        return s.get("device") or "(first camera found)"
    if cfg.kind == "modbus":
        return f"{s['url']} id {s['device_id']} coil {s['coil']}"
    return f"{s.get('host')}:{s.get('port')}"


def _latency_ms(call: Callable[[], Any]) -> float:
    times = []
    for _ in range(LATENCY_SAMPLES):
        t0 = time.perf_counter()
        call()
        times.append(time.perf_counter() - t0)
    return 1e3 * statistics.median(times)


def _check_camera(cfg: DeviceConfig, cam) -> dict[str, Any]:
    cam.connect()
    try:
        if cfg.kind == "sim":
            model, firmware = f"simulated PRISM camera: {cam.rig.camera.name}", f"spectralgrasp {_package_version()}"
            latency = _latency_ms(lambda: cam.width_px)
        else:
            info = cam.identify()
            model = " ".join(v for v in (info.get("vendor"), info.get("model")) if v)
            model += f" (serial {info['serial']})" if info.get("serial") else ""
            firmware = info.get("firmware", "")
            latency = _latency_ms(cam.read_bootstrap_register)  # uncached: goes to the camera
        # The simulator knows the exposure that fills its sensor; for a real camera 2 ms is a guess that
        # only has to give a frame (the detail line shows how full it is).
        cam.configure(exposure_s=float(getattr(cam, "default_exposure_s", 0.002)), line_rate_hz=100.0)
        cam.start()
        try:
            frame = cam.grab(2.0)
        finally:
            cam.stop()
        wl = np.asarray(cam.wavelength_nm)
        detail = (
            f"frame {frame.data.shape[0]} bands x {frame.data.shape[1]} px, {wl[0]:.0f}-{wl[-1]:.0f} nm, "
            f"max {int(frame.data.max())} of {cam.saturation_dn} DN"
        )
    finally:
        cam.disconnect()
    return {"model": model, "firmware": firmware, "latency_ms": latency, "detail": detail}


def _check_servo(cfg: DeviceConfig, servo) -> dict[str, Any]:
    servo.connect()
    try:
        if cfg.kind == "sim":
            model, firmware = "simulated PRISM servo + encoder", f"spectralgrasp {_package_version()}"
            latency = _latency_ms(servo.read_angle)
            detail = f"encoder at {servo.read_angle().angle_rad:.5f} rad"
        else:
            from spectralgrasp.devices.servo_tcp import PROTOCOL

            model, firmware = f"{PROTOCOL} controller", "not reported by SGSERVO/1"
            latency = _latency_ms(servo.controller_time_s)
            detail = f"encoder at {servo.read_angle().angle_rad:.5f} rad, streaming at {servo.stream_rate_hz:g} Hz"
    finally:
        servo.disconnect()
    return {"model": model, "firmware": firmware, "latency_ms": latency, "detail": detail}


def _check_suction(cfg: DeviceConfig, cup) -> dict[str, Any]:
    cup.connect()
    try:
        info = cup.identify()
        model = (
            " ".join(v for v in (info.get("vendor"), info.get("product_code")) if v)
            or "relay board (does not report its identity: Modbus function 43 unsupported)"
        )
        firmware = info.get("revision", "")
        latency = _latency_ms(cup.is_active)
        detail = f"coil is {'ON' if cup.is_active() else 'OFF'} (left as it was)"
    finally:
        cup.disconnect()
    return {"model": model, "firmware": firmware, "latency_ms": latency, "detail": detail}


def _check_robot(cfg: DeviceConfig, robot) -> dict[str, Any]:
    robot.connect()
    try:
        from spectralgrasp.devices.robot_tcp import PROTOCOL

        latency = _latency_ms(robot.fault_reason)
        obs = robot.get_observation()
        fault = robot.fault_reason()
        q = ", ".join(f"{v:.3f}" for v in obs.joint_positions_rad)
        detail = (
            f"joints [{q}] rad, state at {robot.stream_rate_hz:g} Hz, "
            f"{'FAULT ' + fault if fault else 'no fault'} (not moved)"
        )
        return {
            "model": f"{robot.model} ({PROTOCOL})",
            "firmware": robot.firmware,
            "latency_ms": latency,
            "detail": detail,
        }
    finally:
        robot.disconnect()


def check_device(cfg: DeviceConfig, sim_prism=None) -> DeviceReport:
    """Connect to one device and report; a failure is reported (with its fix), not raised."""
    target = _target(cfg)
    if (cfg.section, cfg.kind) == ("robot", "sim"):
        return DeviceReport(
            "robot",
            cfg.kind,
            target,
            None,
            detail="the simulated arm is built by the sorting cell from its scene; nothing to connect to",
        )
    try:
        dev = open_device(cfg, sim_prism)
        check = {"camera": _check_camera, "servo": _check_servo, "suction": _check_suction, "robot": _check_robot}
        found = check[cfg.section](cfg, dev)
    except SpectralGraspError as e:
        return DeviceReport(cfg.section, cfg.kind, target, False, error=str(e))
    return DeviceReport(cfg.section, cfg.kind, target, True, **found)


def check_devices(config: HardwareConfig) -> list[DeviceReport]:
    prism = make_sim_prism(config.camera) if config.camera.kind == "sim" else None
    return [check_device(d, prism) for d in config.devices()]


# --- a scan on the configured rig (`spectralgrasp hw scan`) --------------------------------------

_GEOMETRY_KEYS = (
    "facets",
    "circumradius_mm",
    "camera_axis_height_mm",
    "camera_distance_mm",
    "working_height_mm",
    "nadir_pixel_mm",
    "optical_center_px",
    "rows",
)


def prism_geometry(config: HardwareConfig, width_px: int):
    """The nominal geometry of [prism] (defaults: the reference rig) for a camera `width_px` wide."""
    import dataclasses

    from spectralgrasp.cube.geometry import PrismGeometry, implausible_field
    from spectralgrasp.errors import FieldError

    kw = {k: config.prism[k] for k in _GEOMETRY_KEYS if k in config.prism}
    kw.setdefault("optical_center_px", 0.5 * (width_px - 1))
    try:
        g = dataclasses.replace(PrismGeometry(), width_px=int(width_px), **kw)
    except ValueError as e:
        raise FieldError(config.source, "prism", str(e), "fix the geometry in [prism]") from None
    bad = implausible_field(g)
    if bad is not None:
        raise FieldError(config.source, f"prism.{bad[0]}", bad[1], "check the units against the rig's drawing")
    return g


def acquisition_config(config: HardwareConfig):
    from spectralgrasp.devices.acquisition import AcquisitionConfig

    p = config.prism
    return AcquisitionConfig(
        speed_rpm=float(p["speed_rpm"]),
        exposure_s=float(p["exposure_s"]),
        n_dark=int(p["n_dark"]),
        n_white=int(p["n_white"]),
        white_mode=p["white_mode"],
    )


class OperatorStage:
    """ScanStage of a real rig without motorised shutter or panel: asks the operator (or, with
    `ask=None`, assumes it is done, e.g. for loopback stand-ins or a rig that does it itself)."""

    PROMPTS = {
        "dark": "Cover the lens (or close the shutter) for the dark reference",
        "white": "Lay the white reference panel under the scanner",
        "scene": "Remove the panel and put the scene on the table",
    }

    def __init__(self, ask: Callable[[str], Any] | None = None):
        self.ask = ask
        self.prepared: list[str] = []

    def prepare(self, kind: str) -> None:
        if self.ask is not None:
            self.ask(f"{self.PROMPTS[kind]}, then press Enter")
        self.prepared.append(kind)


def acquire_configured_scan(config: HardwareConfig, stage=None):
    """Dark + white references and one scene sweep on the configured camera and servo -> RawScan."""
    from spectralgrasp.devices.acquisition import acquire_scan

    prism = make_sim_prism(config.camera) if config.camera.kind == "sim" else None
    camera, servo = open_device(config.camera, prism), open_device(config.servo, prism)
    if prism is not None:
        stage = prism.stage  # the simulator's panel/scene swapper
    stage = stage if stage is not None else OperatorStage()
    camera.connect()
    try:
        servo.connect()
        try:
            if config.camera.get("timestamp") == "servo":  # host stamps onto the controller's clock
                if not hasattr(servo, "clock_offset_s"):
                    raise DeviceError(servo.device, "cannot tell its clock offset", 'use camera timestamp "device"')
                camera.timestamp_offset_s += servo.clock_offset_s()
            acq = acquisition_config(config)
            if prism is not None:  # the simulator knows the exposure that fills its sensor
                import dataclasses

                acq = dataclasses.replace(acq, exposure_s=prism.camera.default_exposure_s)
            geometry = prism.geometry if prism is not None else prism_geometry(config, camera.width_px)
            meta = {
                "hardware_config": config.source,
                "camera": f"{config.camera.kind}: {_target(config.camera)}",
                "servo": f"{config.servo.kind}: {_target(config.servo)}",
            }
            if hasattr(camera, "identify"):
                meta["camera_identity"] = camera.identify()
            return acquire_scan(camera, servo, stage, geometry, acq, metadata=meta)
        finally:
            servo.disconnect()
    finally:
        camera.disconnect()
