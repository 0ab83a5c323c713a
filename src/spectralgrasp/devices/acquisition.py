"""Record one facet sweep (frames + encoder angles) and the dark/white references."""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Literal

import numpy as np

from spectralgrasp.cube.geometry import PrismGeometry
from spectralgrasp.cube.scanfile import RawScan
from spectralgrasp.devices.protocols import Frame, LineCamera, ScanServo, ScanStage
from spectralgrasp.errors import DeviceError, DeviceTimeout


@dataclass(frozen=True)
class AcquisitionConfig:
    speed_rpm: float = 3.0  # prism speed (docs/reference-data.md: 3 rpm -> one facet in ~2 s)
    exposure_s: float = 0.002
    n_dark: int = 16
    n_white: int = 32  # static: frames averaged; sweep: angle bins the sweep is averaged into
    white_mode: Literal["static", "sweep"] = "sweep"  # sweep: a white panel scanned like a scene
    run_in_rad: float = math.radians(0.5)  # start this far before the facet, so the servo is at speed
    grab_timeout_s: float = 1.0
    sweep_timeout_s: float = 120.0  # wall-clock guard against a servo that never stops

    @property
    def speed_rad_s(self) -> float:
        return self.speed_rpm * 2 * math.pi / 60.0

    def line_rate_hz(self, geometry: PrismGeometry) -> float:
        """One frame per image row at this speed (871 rows in ~2 s -> ~435 lines/s)."""
        lo, hi = geometry.theta_range_rad
        return (geometry.rows - 1) / ((hi - lo) / self.speed_rad_s)


def bin_reference_sweep(frames: np.ndarray, angle_rad: np.ndarray, n_bins: int) -> tuple[np.ndarray, np.ndarray]:
    """Average a reference sweep into `n_bins` equal-count angle bins.

    The lamp's falloff over the table is smooth, so a few dozen bins describe it, and averaging
    ~30 frames a bin cuts the reference's own noise by ~5x (what a per-row white would add).
    """
    order = np.argsort(angle_rad, kind="stable")
    groups = np.array_split(order, min(n_bins, order.size))
    white = np.stack([np.rint(frames[g].mean(axis=0)) for g in groups]).astype(np.uint16)
    return white, np.array([angle_rad[g].mean() for g in groups])


def record_frames(camera: LineCamera, n: int, timeout_s: float = 1.0) -> np.ndarray:
    """`n` frames from a running camera, stacked (n, bands, width) uint16."""
    camera.start()
    try:
        out = [camera.grab(timeout_s).data for _ in range(n)]
    finally:
        camera.stop()
    return np.stack(out).astype(np.uint16, copy=False)


def record_sweep(
    camera: LineCamera, servo: ScanServo, geometry: PrismGeometry, config: AcquisitionConfig
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """One facet sweep: (frames, motor_angle_rad, timestamp_s, frame_id).

    The servo runs from just before the facet's largest theta down to just past its smallest,
    the camera free-runs, and each frame gets the encoder angle interpolated at its timestamp
    (or its latched angle). Nothing is dropped or reordered here: the reconstruction handles
    gaps, duplicates and jitter and marks what it cannot fill.
    """
    lo, hi = geometry.theta_range_rad
    camera.configure(config.exposure_s, config.line_rate_hz(geometry))
    servo.move_to(hi + config.run_in_rad)
    servo.encoder_samples()  # discard readings from the move
    frames: list[Frame] = []
    samples = []
    camera.start()
    try:
        servo.start_sweep(lo - config.run_in_rad, config.speed_rad_s)
        deadline = time.monotonic() + config.sweep_timeout_s
        while servo.is_moving():
            try:
                frames.append(camera.grab(config.grab_timeout_s))
            except DeviceTimeout:
                if not servo.is_moving():
                    break
                raise
            samples.extend(servo.encoder_samples())
            if time.monotonic() > deadline:
                raise DeviceTimeout(
                    "servo",
                    f"sweep did not finish within {config.sweep_timeout_s} s",
                    "check the servo's speed and limits, or raise AcquisitionConfig.sweep_timeout_s",
                )
    finally:
        camera.stop()
    samples.extend(servo.encoder_samples())
    if not frames:
        raise DeviceError("camera", "no frames during the sweep", "check the camera's trigger and line rate")
    ts = np.array([f.timestamp_s for f in frames], dtype=np.float64)
    angle = np.array([np.nan if f.encoder_angle_rad is None else f.encoder_angle_rad for f in frames])
    need = np.isnan(angle)
    if need.any():
        if len(samples) < 2:
            raise DeviceError("servo", "fewer than 2 encoder samples during the sweep", "check the encoder stream")
        et = np.array([s.timestamp_s for s in samples])
        ea = np.array([s.angle_rad for s in samples])
        order = np.argsort(et, kind="stable")
        angle[need] = np.interp(ts[need], et[order], ea[order], left=np.nan, right=np.nan)
    # Frames outside the encoder's time span have no angle. Select before stacking, so the
    # (large) frame stack is built once.
    keep = np.flatnonzero(np.isfinite(angle))
    if keep.size == 0:
        raise DeviceError(
            "camera",
            f"none of the {len(frames)} frames' timestamps ({ts.min():.3f}..{ts.max():.3f} s) "
            f"falls within the encoder's ({et.min():.3f}..{et.max():.3f} s): the clocks differ",
            "put frames and encoder on one clock: PTP, a trigger, or host timestamps with the "
            'servo\'s clock offset (camera timestamp = "servo" in the hardware configuration)',
        )
    data = np.stack([frames[k].data for k in keep]).astype(np.uint16, copy=False)
    ids = np.array([frames[k].frame_id for k in keep], dtype=np.int64)
    return data, angle[keep], ts[keep], ids


@dataclass(frozen=True)
class References:
    """Dark and white reference frames, recorded once per session and reused across scans.

    A sorting cell cannot lay a white panel over the table before every scan, so references are
    recorded at start-up (and whenever the lamps or exposure change) and passed to each scan.
    """

    dark: np.ndarray  # uint16 (n_dark, bands, width)
    white: np.ndarray  # uint16 (n_white, bands, width)
    white_motor_angle_rad: np.ndarray | None = None  # angle of each white bin (sweep mode)
    exposure_s: float | None = None


def acquire_references(
    camera: LineCamera,
    servo: ScanServo,
    stage: ScanStage,
    geometry: PrismGeometry,
    config: AcquisitionConfig = AcquisitionConfig(),
) -> References:
    """Dark frames (shutter closed), then the white reference: static at nadir, or a sweep."""
    camera.configure(config.exposure_s, config.line_rate_hz(geometry))
    stage.prepare("dark")
    dark = record_frames(camera, config.n_dark, config.grab_timeout_s)
    stage.prepare("white")
    white_angle = None
    if config.white_mode == "sweep":
        w_frames, w_angle, _, _ = record_sweep(camera, servo, geometry, config)
        white, white_angle = bin_reference_sweep(w_frames, w_angle, config.n_white)
    else:
        servo.move_to(geometry.theta_nadir_rad)
        white = record_frames(camera, config.n_white, config.grab_timeout_s)
    return References(dark, white, white_angle, config.exposure_s)


def acquire_scan(
    camera: LineCamera,
    servo: ScanServo,
    stage: ScanStage,
    geometry: PrismGeometry,
    config: AcquisitionConfig = AcquisitionConfig(),
    metadata: dict | None = None,
    references: References | None = None,
) -> RawScan:
    """The scene sweep -> RawScan, with `references` (recorded first if not given)."""
    if references is None:
        references = acquire_references(camera, servo, stage, geometry, config)
    elif references.exposure_s is not None and references.exposure_s != config.exposure_s:
        raise DeviceError(
            "camera",
            f"references were recorded at exposure {references.exposure_s} s, the scan uses {config.exposure_s} s",
            "record new references",
        )
    stage.prepare("scene")
    frames, angle, ts, ids = record_sweep(camera, servo, geometry, config)
    lo, hi = geometry.theta_range_rad
    # The run-in frames before/after the facet are kept only if within the file's margin.
    inside = (angle >= lo - config.run_in_rad) & (angle <= hi + config.run_in_rad)
    if not inside.all():  # copy the frames only when some must go
        frames, angle, ts, ids = frames[inside], angle[inside], ts[inside], ids[inside]
    meta = {
        "exposure_s": config.exposure_s,
        "speed_rpm": config.speed_rpm,
        "line_rate_hz": config.line_rate_hz(geometry),
        "frame_id_first": int(ids[0]) if ids.size else None,
        "white_mode": config.white_mode,
    }
    meta.update(metadata or {})
    return RawScan(
        frames=frames,
        motor_angle_rad=angle,
        timestamp_s=ts,
        wavelength_nm=np.asarray(camera.wavelength_nm, dtype=np.float64),
        dark=references.dark,
        white=references.white,
        geometry=geometry,
        saturation_dn=int(camera.saturation_dn),
        white_motor_angle_rad=references.white_motor_angle_rad,
        frame_id=ids,
        metadata=meta,
    ).validate("acquire_scan")
