"""The simulated PRISM: line camera, prism servo and stage on one simulated clock.

`SimulatedLineCamera`, `SimulatedServo` and `SimulatedStage` implement the protocols of
devices/protocols.py, so `devices.acquisition.acquire_scan` drives them exactly as it would drive
real hardware. `simulate_scan(scene, ...)` does that and returns the RawScan.

Physics lives in sim/: rays are traced through the as-built rig (sim.optics), lit by halogen lamps
(sim.illumination) and turned into noisy DN (sim.sensor). Frames are rendered in vectorised blocks
of `chunk_frames` when grab() needs them (the servo's trajectory is known in advance once a move is
commanded); grab() then hands them out and advances the clock.

Clock: every device reads `SimClock.now_s`. grab() advances it to the frame's delivery time,
move_to() by the move's duration; nothing else does, so simulated time is independent of wall time.

Imperfections (all seeded; assumed magnitudes where no source is given):
- servo: 0.01 deg positioning accuracy (docs/reference-data.md: "0.01 deg control accuracy"), 0.1 % speed error,
  0.3 % speed ripple at 5 Hz (gear mesh / motor cogging), finite acceleration (20 rad/s^2);
- encoder: 2^20 counts per prism revolution (a high-precision absolute encoder: 1.2 arcsec),
  0.001 deg rms noise, 1 kHz sample stream on the rig clock, zero offset from the as-built rig;
- camera: frame timestamps with 2 us rms jitter, dropped frames (default 0.5 %: the frame counter
  skips) and duplicated frames (default 0.2 %: the same frame delivered twice).
"""

from __future__ import annotations

import collections
import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import numba
import numpy as np

from spectralgrasp.cube.scanfile import RawScan
from spectralgrasp.devices.acquisition import AcquisitionConfig, References, acquire_scan
from spectralgrasp.devices.protocols import EncoderSample, Frame, ReferenceKind
from spectralgrasp.errors import DeviceError, DeviceTimeout
from spectralgrasp.sim import optics
from spectralgrasp.sim.illumination import Illumination
from spectralgrasp.sim.rig import QUICK, AsBuiltRig, CameraSpec, as_built, nominal_geometry
from spectralgrasp.sim.sensor import SensorModel, auto_exposure_s, render_wavelengths, spectral_response
from spectralgrasp.sim.targets import FlatPanel, spectralon_r90


class SimClock:
    """Simulated time shared by the devices of one simulated rig (seconds)."""

    def __init__(self, start_s: float = 0.0):
        self.now_s = float(start_s)

    def advance_to(self, t_s: float) -> None:
        self.now_s = max(self.now_s, float(t_s))


# --- servo ---------------------------------------------------------------------------------------


@dataclass(frozen=True)
class ServoParams:
    control_accuracy_rad: float = math.radians(0.01)  # docs/reference-data.md
    speed_error_frac: float = 0.001
    ripple_frac: float = 0.003
    ripple_hz: float = 5.0
    accel_rad_s2: float = 20.0
    max_speed_rad_s: float = 2 * math.pi * 30 / 60  # 30 rpm for positioning moves
    settle_s: float = 0.05
    encoder_counts_per_rev: int = 2**20
    encoder_noise_rad: float = math.radians(0.001)
    encoder_rate_hz: float = 1000.0


@dataclass(frozen=True)
class _Sweep:
    """A constant-speed move with trapezoidal accel/decel and a windowed speed ripple (true angles)."""

    t0: float
    theta0: float
    theta1: float
    speed: float
    accel: float
    ripple_frac: float
    ripple_hz: float
    ripple_phase: float

    @property
    def distance(self) -> float:
        return abs(self.theta1 - self.theta0)

    @property
    def _t_acc(self) -> float:
        return min(self.speed / self.accel, math.sqrt(self.distance / self.accel))

    @property
    def duration(self) -> float:
        ta = self._t_acc
        v = self.accel * ta
        cruise = (self.distance - self.accel * ta * ta) / v if v > 0 else 0.0
        return 2 * ta + max(cruise, 0.0)

    @property
    def t_end(self) -> float:
        return self.t0 + self.duration

    def angle(self, t: np.ndarray) -> np.ndarray:
        """True angle at times t (any shape)."""
        t = np.asarray(t, dtype=np.float64)
        out = np.empty(t.size)
        _sweep_angle(
            t.ravel(),
            self.t0,
            self.theta0,
            self.theta1,
            self._t_acc,
            self.duration,
            self.accel,
            self.ripple_frac,
            self.ripple_hz,
            self.ripple_phase,
            out,
        )
        return out.reshape(t.shape)


@numba.njit(cache=True)
def _sweep_angle(t, t0, theta0, theta1, t_acc, total, accel, ripple_frac, ripple_hz, ripple_phase, out):
    dist = abs(theta1 - theta0)
    sign = 1.0 if theta1 >= theta0 else -1.0
    v = accel * t_acc
    w = 2.0 * math.pi * ripple_hz
    for i in range(t.size):
        tc = min(max(t[i] - t0, 0.0), total)
        ta = min(tc, t_acc)
        s = 0.5 * accel * ta * ta  # accelerating
        s += v * min(max(tc - t_acc, 0.0), max(total - 2.0 * t_acc, 0.0))  # cruising
        td = min(max(tc - (total - t_acc), 0.0), t_acc)
        s += v * td - 0.5 * accel * td * td  # decelerating
        s = min(s, dist)
        if dist > 0.0 and ripple_frac > 0.0:
            window = 4.0 * (s / dist) * (1.0 - s / dist)  # 0 at both ends: end points stay exact
            s += ripple_frac * v / w * math.sin(w * tc + ripple_phase) * window
        out[i] = theta0 + sign * s


class SimulatedServo:
    """The prism's servo + encoder (ScanServo protocol). Angles: paper convention; the encoder
    reads true angle - rig.encoder_zero_offset_rad."""

    def __init__(
        self,
        clock: SimClock,
        rig: AsBuiltRig,
        rng: np.random.Generator,
        params: ServoParams = ServoParams(),
        start_theta_rad: float | None = None,
    ):
        self.clock, self.rig, self.params, self._rng = clock, rig, params, rng
        lo, hi = math.pi / 4 - 2 * math.pi / rig.facets, math.pi / 4
        theta = 0.5 * (lo + hi) if start_theta_rad is None else start_theta_rad
        self._traj = _Sweep(clock.now_s, theta, theta, 1.0, 1.0, 0.0, 1.0, 0.0)
        self._last_sample_t = clock.now_s
        self.version = 0  # bumped on every command: renderers drop frames drawn for an old trajectory
        self.connected = True

    # --- protocol ---
    def connect(self) -> None:
        self.connected = True

    def disconnect(self) -> None:
        self.connected = False

    def _check(self) -> None:
        if not self.connected:
            raise DeviceError("servo", "not connected", "call connect() first")

    def true_angle(self, t_s: np.ndarray | float) -> np.ndarray:
        return self._traj.angle(np.asarray(t_s, dtype=np.float64))

    def move_to(self, theta_rad: float, timeout_s: float = 10.0) -> None:
        self._check()
        p = self.params
        now = self.clock.now_s
        start = float(self.true_angle(now))
        target = theta_rad + self.rig.encoder_zero_offset_rad + self._rng.uniform(-1, 1) * p.control_accuracy_rad
        sweep = _Sweep(now, start, target, p.max_speed_rad_s, p.accel_rad_s2, 0.0, 1.0, 0.0)
        if sweep.duration + p.settle_s > timeout_s:
            raise DeviceTimeout(
                "servo",
                f"move to {theta_rad:.4f} rad needs {sweep.duration:.2f} s > timeout {timeout_s} s",
                "raise the timeout or the servo's speed",
            )
        self._traj = sweep
        self.version += 1
        self.clock.advance_to(sweep.t_end + p.settle_s)

    def start_sweep(self, theta_stop_rad: float, speed_rad_s: float) -> None:
        self._check()
        if not (speed_rad_s > 0 and math.isfinite(speed_rad_s)):
            raise DeviceError("servo", f"speed must be positive, got {speed_rad_s}", "pass rad/s > 0")
        p = self.params
        now = self.clock.now_s
        start = float(self.true_angle(now))
        target = theta_stop_rad + self.rig.encoder_zero_offset_rad
        speed = speed_rad_s * (1.0 + p.speed_error_frac)
        self._traj = _Sweep(
            now,
            start,
            target,
            speed,
            p.accel_rad_s2,
            p.ripple_frac,
            p.ripple_hz,
            float(self._rng.uniform(0, 2 * math.pi)),
        )
        self.version += 1

    @property
    def move_end_s(self) -> float:
        """When the current move (or sweep) ends on the rig clock."""
        return self._traj.t_end

    def is_moving(self) -> bool:
        return self.clock.now_s < self._traj.t_end

    def _read(self, t: np.ndarray) -> np.ndarray:
        p = self.params
        a = self.true_angle(t) - self.rig.encoder_zero_offset_rad
        a = a + p.encoder_noise_rad * self._rng.standard_normal(np.shape(a))
        q = 2 * math.pi / p.encoder_counts_per_rev
        return np.round(a / q) * q

    def encoder_samples(self) -> list[EncoderSample]:
        self._check()
        dt = 1.0 / self.params.encoder_rate_hz
        k0 = math.floor(self._last_sample_t / dt) + 1
        k1 = math.floor(self.clock.now_s / dt)
        self._last_sample_t = max(self._last_sample_t, k1 * dt)
        if k1 < k0:
            return []
        t = np.arange(k0, k1 + 1) * dt
        a = self._read(t)
        return [EncoderSample(float(ai), float(ti)) for ai, ti in zip(a, t)]

    def read_angle(self) -> EncoderSample:
        self._check()
        t = self.clock.now_s
        return EncoderSample(float(self._read(np.array([t]))[0]), t)


# --- stage ---------------------------------------------------------------------------------------


class SimulatedStage:
    """What the camera sees: shutter closed ("dark"), a Spectralon R90 panel filling the table
    ("white"), or the scene ("scene")."""

    def __init__(self, scene: Any):
        self.scene = scene
        self.white = FlatPanel(reflectance=spectralon_r90())
        self.kind: ReferenceKind = "scene"
        self.version = 0

    def prepare(self, kind: ReferenceKind) -> None:
        if kind not in ("dark", "white", "scene"):
            raise DeviceError("stage", f"unknown reference kind {kind!r}", "use 'dark', 'white' or 'scene'")
        self.kind = kind
        self.version += 1

    @property
    def current(self) -> Any | None:
        """The scene in view, None with the shutter closed."""
        return {"dark": None, "white": self.white, "scene": self.scene}[self.kind]


# --- camera --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class CameraParams:
    drop_rate: float = 0.005
    duplicate_rate: float = 0.002
    timestamp_jitter_s: float = 2e-6
    readout_s: float = 20e-6  # minimum gap between exposures (interleaved readout)
    start_latency_s: float = 1e-3
    chunk_frames: int = 64


class SimulatedLineCamera:
    """A free-running push-broom camera looking at the prism (LineCamera protocol)."""

    def __init__(
        self,
        clock: SimClock,
        rig: AsBuiltRig,
        servo: SimulatedServo,
        stage: SimulatedStage,
        seed_seq: np.random.SeedSequence,
        illumination: Illumination = Illumination(),
        supersampling: optics.Supersampling = optics.Supersampling(),
        params: CameraParams = CameraParams(),
        spectral_step_nm: float | None = None,
        white_supersampling: optics.Supersampling | None = None,
    ):
        self.clock, self.rig, self.servo, self.stage = clock, rig, servo, stage
        self.illumination, self.supersampling, self.params = illumination, supersampling, params
        # The white panel is uniform: its frames only need the light's smooth variation over a pixel
        # (falloff, vignetting, facet edges), which the default 2 x 2 sub-rays sample well.
        self.white_supersampling = white_supersampling or optics.Supersampling(
            min(supersampling.n_u, 2), min(supersampling.n_t, 2)
        )
        ss_events, ss_rays, ss_noise = seed_seq.spawn(3)
        self._rng_events = np.random.default_rng(ss_events)
        self._ray_seed = int(ss_rays.generate_state(1, dtype=np.uint64)[0])
        self._noise_seed = int(ss_noise.generate_state(1, dtype=np.uint64)[0])
        self.sensor = SensorModel.for_camera(rig.camera)
        self._render_wl = render_wavelengths(rig.camera, spectral_step_nm)
        self.response = spectral_response(rig, illumination, self._render_wl)
        self.default_exposure_s = auto_exposure_s(rig, illumination)
        self._exposure_s = self.default_exposure_s
        self._line_rate_hz = 100.0
        self._running = False
        self._next_id = 0
        self.connected = True
        self._buffer: collections.deque[Frame] = collections.deque()
        self.frames_rendered = 0

    # --- protocol ---
    @property
    def wavelength_nm(self) -> np.ndarray:
        return self.rig.camera.wavelength_nm

    @property
    def width_px(self) -> int:
        return self.rig.camera.width_px

    @property
    def saturation_dn(self) -> int:
        return self.rig.camera.saturation_dn

    def connect(self) -> None:
        self.connected = True

    def disconnect(self) -> None:
        self.connected = False
        self._running = False

    def configure(self, exposure_s: float, line_rate_hz: float) -> None:
        if not self.connected:
            raise DeviceError("camera", "not connected", "call connect() first")
        if not (exposure_s > 0 and line_rate_hz > 0):
            raise DeviceError("camera", f"exposure {exposure_s} s and line rate {line_rate_hz} Hz must be > 0")
        if exposure_s + self.params.readout_s > 1.0 / line_rate_hz:
            raise DeviceError(
                "camera",
                f"exposure {exposure_s * 1e3:.3f} ms does not fit a {line_rate_hz:.1f} Hz line period",
                f"use an exposure below {(1.0 / line_rate_hz - self.params.readout_s) * 1e3:.3f} ms",
            )
        self._exposure_s, self._line_rate_hz = float(exposure_s), float(line_rate_hz)

    def start(self) -> None:
        if not self.connected:
            raise DeviceError("camera", "not connected", "call connect() first")
        self._running = True
        self._t_first = self.clock.now_s + self.params.start_latency_s  # first exposure's start
        self._k_next = 0  # next exposure index since start; its frame id is _id0 + k
        self._id0 = self._next_id
        self._buffer.clear()
        self._versions = (self.servo.version, self.stage.version)

    def stop(self) -> None:
        self._running = False
        self._buffer.clear()

    def grab(self, timeout_s: float = 1.0) -> Frame:
        if not self._running:
            raise DeviceError("camera", "grab() while not acquiring", "call start() first")
        if (self.servo.version, self.stage.version) != self._versions:
            # The world changed under frames already drawn: re-render from the first undelivered one.
            self._versions = (self.servo.version, self.stage.version)
            if self._buffer:
                self._k_next = self._buffer[0].frame_id - self._id0
                self._next_id = self._buffer[0].frame_id
            self._buffer.clear()
        while not self._buffer:
            self._render_chunk()
        frame = self._buffer.popleft()
        period = 1.0 / self._line_rate_hz
        delivered = frame.timestamp_s + 0.5 * self._exposure_s + self.params.readout_s
        if delivered - self.clock.now_s > timeout_s + period:
            raise DeviceTimeout("camera", f"no frame within {timeout_s} s", "check the line rate")
        self.clock.advance_to(delivered)
        return frame

    # --- rendering ---
    def _render_chunk(self) -> None:
        p = self.params
        period = 1.0 / self._line_rate_hz
        n = p.chunk_frames
        end = self.servo.move_end_s
        if self._t_first + self._k_next * period < end:
            # Do not draw far beyond the end of the move: acquisition stops when the servo does.
            left = int(math.ceil((end - self._t_first) / period)) - self._k_next + 2
            n = max(1, min(n, left))
        k = self._k_next + np.arange(n)
        ids = self._id0 + k
        self._k_next += n
        self._next_id = int(ids[-1]) + 1
        t_mid = self._t_first + k * period + 0.5 * self._exposure_s
        u = self._rng_events.random(n)
        keep = u >= p.drop_rate
        dup = u > 1.0 - p.duplicate_rate
        stamps = t_mid + p.timestamp_jitter_s * self._rng_events.standard_normal(n)
        data = self.render(t_mid[keep], ids[keep])
        self.frames_rendered += int(keep.sum())
        for j, i in enumerate(np.flatnonzero(keep)):
            fr = Frame(data=data[j], timestamp_s=float(stamps[i]), frame_id=int(ids[i]))
            self._buffer.append(fr)
            if dup[i]:
                self._buffer.append(fr)

    def render(self, t_mid_s: np.ndarray, frame_ids: np.ndarray) -> np.ndarray:
        """Frames (n, bands, width) uint16 for exposures centred at `t_mid_s` (with noise)."""
        cam = self.rig.camera
        n = int(np.size(t_mid_s))
        scene = self.stage.current
        ss = self.white_supersampling if self.stage.kind == "white" else self.supersampling
        if scene is None or n == 0:  # shutter closed: dark current and noise only
            weights = np.zeros((n, cam.width_px, 1), dtype=np.float32)
            refl = np.zeros((1, self._render_wl.size), dtype=np.float32)
            return self.sensor.expose(
                refl, weights, self.response, self._exposure_s, self._noise_seed, frame_ids, uniform=True
            )
        rays = optics.draw_subrays(self.rig, ss, frame_ids, self._ray_seed)
        t = np.asarray(t_mid_s)[:, None, None] + rays.t_frac * self._exposure_s
        theta = self.servo.true_angle(t)
        hits = optics.trace(self.rig, theta.ravel(), rays.u_px.ravel(), rays.v_px.ravel(), rays.pupil_xy.reshape(-1, 2))
        x = np.where(hits.hit, hits.x_mm, 0.0)
        y = np.where(hits.hit, hits.y_mm, 0.0)
        w = (
            self.illumination.relative_irradiance(x, y)
            * optics.relative_illumination(self.rig, rays.u_px.ravel(), rays.v_px.ravel())
            * hits.hit
            / ss.n_sub
        )
        weights = w.astype(np.float32).reshape(n, cam.width_px, ss.n_sub)
        uniform = getattr(scene, "uniform_reflectance", None)
        if uniform is not None:
            refl = np.asarray(uniform(self._render_wl), dtype=np.float32)[None, :]
            return self.sensor.expose(
                refl, weights, self.response, self._exposure_s, self._noise_seed, frame_ids, uniform=True
            )
        refl = scene.reflectance_at(x, y, self._render_wl)
        return self.sensor.expose(refl, weights, self.response, self._exposure_s, self._noise_seed, frame_ids)

    def band_reflectance(self, spectrum: FlatPanel) -> np.ndarray:
        """A uniform panel's reflectance as each band sees it (the SRF-weighted render-node mean)."""
        r = spectrum.uniform_reflectance(self._render_wl).astype(np.float64)
        return (self.response.node_weight * r[self.response.node_index]).sum(axis=1)


# --- the bundle ----------------------------------------------------------------------------------


class SimulatedPrism:
    """Camera + servo + stage of one simulated rig, sharing a clock and a seed."""

    def __init__(
        self,
        scene: Any,
        rig: AsBuiltRig | None = None,
        camera: CameraSpec | None = None,
        seed: int = 0,
        illumination: Illumination = Illumination(),
        supersampling: optics.Supersampling = optics.Supersampling(),
        drop_rate: float = 0.005,
        duplicate_rate: float = 0.002,
        servo_params: ServoParams = ServoParams(),
        camera_params: CameraParams | None = None,
        spectral_step_nm: float | None = None,
        white_supersampling: optics.Supersampling | None = None,
    ):
        rig = rig if rig is not None else as_built()
        if camera is not None:
            rig = rig.with_camera(camera)
        self.rig = rig
        self.clock = SimClock()
        ss_servo, ss_camera = np.random.SeedSequence([int(seed), 0x9415]).spawn(2)
        self.servo = SimulatedServo(self.clock, rig, np.random.default_rng(ss_servo), servo_params)
        self.stage = SimulatedStage(scene)
        cp = camera_params or CameraParams()
        cp = dataclasses.replace(cp, drop_rate=float(drop_rate), duplicate_rate=float(duplicate_rate))
        self.camera = SimulatedLineCamera(
            self.clock,
            rig,
            self.servo,
            self.stage,
            ss_camera,
            illumination,
            supersampling,
            cp,
            spectral_step_nm,
            white_supersampling,
        )

    @property
    def geometry(self):
        """The nominal geometry a designer would write into the scan (no as-built errors)."""
        return nominal_geometry(self.rig)


def simulate_scan(
    scene: Any,
    seed: int = 0,
    working_height_mm: float | None = None,
    quick: bool = False,
    rig: AsBuiltRig | None = None,
    camera: CameraSpec | None = None,
    acquisition: AcquisitionConfig | None = None,
    references: References | None = None,
    **kw: Any,
) -> RawScan:
    """One simulated scan of `scene`: darks, a white-panel sweep, the scene sweep -> RawScan.

    Uses the as-built rig (`sim.rig.as_built()` unless `rig` is given) and writes the NOMINAL
    geometry into the scan, as a real user who has not calibrated would. `quick` uses the QUICK
    camera (24 bands x 64 px x 120 frames). Extra keywords go to SimulatedPrism (supersampling,
    drop_rate, duplicate_rate, illumination, ...). If the scene has a `calibration_target` dict it
    is stored as the scan's target. `references` from an earlier scan of the same rig, camera and
    seed (`scan_references(scan)`) skip the dark and white recording, as a cell does between scans.
    """
    rig = rig if rig is not None else as_built()
    if camera is None and quick:
        camera = QUICK
    if camera is not None:
        rig = rig.with_camera(camera)
    if working_height_mm is not None:
        rig = rig.at_working_height(working_height_mm)
    prism = SimulatedPrism(scene, rig=rig, seed=seed, **kw)
    geometry = prism.geometry
    config = acquisition or AcquisitionConfig(exposure_s=prism.camera.default_exposure_s)
    meta = {
        "simulator": "spectralgrasp.devices.sim_prism",
        "camera": rig.camera.name,
        "seed": int(seed),
        "supersampling": dataclasses.asdict(prism.camera.supersampling),
        "illumination_temperature_k": prism.camera.illumination.temperature_k,
        "white_panel": "Spectralon R90 (hylite reference/spectra/spectralon/R90.txt)",
        # The truth, for evaluating a calibration; calibration code must not read it.
        "sim_truth": prism.rig.truth_dict(),
    }
    scan = acquire_scan(prism.camera, prism.servo, prism.stage, geometry, config, metadata=meta, references=references)
    scan.white_reflectance = prism.camera.band_reflectance(prism.stage.white)
    target = getattr(scene, "calibration_target", None)
    if isinstance(target, dict):
        scan.target = dict(target)
    scan.metadata["frames_rendered"] = prism.camera.frames_rendered
    scan.metadata["sim_time_s"] = prism.clock.now_s
    return scan.validate("simulate_scan")


def scan_references(scan: RawScan) -> References:
    """The references of a scan, to reuse for the next scans of the same session."""
    return References(scan.dark, scan.white, scan.white_motor_angle_rad, scan.metadata.get("exposure_s"))
