"""`AravisLineCamera`: a GenICam spectral line-scan camera (GigE Vision, USB3 Vision) through Aravis.

A push-broom spectral camera delivers, per line, one 2-D sensor image: one row per spectral band,
one column per spatial pixel (Specim FX10/FX17 and similar GigE cameras). So one GenICam image
buffer is one `Frame`, already in sensor layout (n_spectral_rows, width). Aravis
(https://github.com/AravisProject/aravis, LGPL) speaks GigE Vision and USB3 Vision and reads the
camera's GenICam XML, so this driver only uses the standard SFNC features (Width, Height,
OffsetX/Y, PixelFormat, ExposureTime, AcquisitionFrameRate) through Aravis' `Camera` API.

Python reaches Aravis through PyGObject (`gi.require_version("Aravis", "0.8")`); `make setup`
installs both (.ci/setup-aravis.sh). The import happens on `connect()`, so the rest of the
package works where Aravis is absent.

What GenICam does not standardise, and so comes from configuration:
- `wavelength_nm`: each spectral row's centre wavelength (vendors keep it in their own
  calibration file or vendor-specific features); its length must equal the image height;
- `region`: which sensor rows (bands) and columns to read, (offset_x, offset_y, width, height);
- the timestamp clock (see below).

Pixel formats: Mono8, Mono10, Mono12, Mono14, Mono16 (unpacked, little-endian; read as uint16).
Packed formats are refused: set the camera to an unpacked one. `saturation_dn` follows the bit
depth (Mono12: 4095) unless configured.

Timestamps (the clock rule of devices/protocols.py): `timestamp="device"` uses the camera's own
tick counter (Aravis converts it to ns), right for PTP-synchronised cameras; `timestamp="host"` uses
the time the host received the buffer, mapped onto `time.monotonic()`, right when the encoder is
converted to the host clock (TcpScanServo.clock_offset_s()). Either way `timestamp_offset_s` is
added, and half the exposure, because GenICam stamps the start of the exposure (assumed: SFNC
leaves the exact instant to the vendor; for a host stamp, transfer latency adds a bias that a
static offset calibrates out).

Frame ids: GigE Vision 1.x block ids are 16-bit and cycle through 1..65535 (0 is never used); they
are unwrapped into a monotonic count so a gap still means a dropped frame. Incomplete buffers
(lost packets) are not delivered: they are counted in `incomplete_frames` and show as a gap.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Sequence

import numpy as np

from spectralgrasp.devices.protocols import Frame
from spectralgrasp.errors import DeviceError, DeviceTimeout, FieldError

# Unpacked mono formats (PFNC names) -> bits per pixel of information.
MONO_BITS = {"Mono8": 8, "Mono10": 10, "Mono12": 12, "Mono14": 14, "Mono16": 16}
_GV1_BLOCK_ID_CYCLE = 0xFFFF  # 16-bit block ids 1..65535


def aravis_module():
    """Import Aravis 0.8 through PyGObject, or raise DeviceError saying how to install it."""
    try:
        import gi

        gi.require_version("Aravis", "0.8")
        from gi.repository import Aravis
    except (ImportError, ValueError) as e:
        raise DeviceError(
            "camera (Aravis)",
            f"Aravis 0.8 is not importable ({e})",
            "run `make setup` (Debian/Ubuntu: apt-get install gir1.2-aravis-0.8 python3-gi, "
            "then .ci/setup-aravis.sh links PyGObject into the venv)",
        ) from None
    return Aravis


def unwrap_frame_id(raw: int, last_raw: int | None, last_id: int | None) -> int:
    """Monotonic frame id from the camera's counter; 16-bit GigE Vision 1.x ids cycle 1..65535."""
    if last_raw is None or last_id is None:
        return int(raw)
    if raw <= _GV1_BLOCK_ID_CYCLE and last_raw <= _GV1_BLOCK_ID_CYCLE:
        return last_id + (raw - last_raw) % _GV1_BLOCK_ID_CYCLE
    return last_id + (raw - last_raw)  # 64-bit ids (GigE Vision 2 / USB3 Vision) do not wrap


class AravisLineCamera:
    """LineCamera over Aravis. `device`: an Aravis device id, IP address or serial (None: the first
    camera found). Use as a context manager. Thread-safe for one grabbing thread."""

    def __init__(
        self,
        device: str | None,
        *,
        wavelength_nm: Sequence[float],
        pixel_format: str = "Mono12",
        region: tuple[int, int, int, int] | None = None,
        timestamp: str = "device",
        timestamp_offset_s: float = 0.0,
        saturation_dn: int | None = None,
        n_buffers: int = 64,
    ):
        wl = np.asarray(wavelength_nm, dtype=np.float64)
        if wl.ndim != 1 or wl.size < 1 or not np.all(np.isfinite(wl)) or np.any(np.diff(wl) <= 0):
            raise FieldError(
                "AravisLineCamera",
                "wavelength_nm",
                "must be a non-empty, finite, strictly increasing list (one per spectral row)",
                "copy it from the camera's calibration sheet",
            )
        if pixel_format not in MONO_BITS:
            raise FieldError(
                "AravisLineCamera",
                "pixel_format",
                f"{pixel_format!r} is not an unpacked mono format",
                f"use one of {', '.join(MONO_BITS)}",
            )
        if region is not None and (
            len(region) != 4 or not all(isinstance(v, int) and v >= 0 for v in region) or region[2] < 1 or region[3] < 1
        ):
            raise FieldError(
                "AravisLineCamera",
                "region",
                f"{region!r} is not (offset_x, offset_y, width, height)",
                "pass four non-negative ints, width and height >= 1",
            )
        if region is not None and region[3] != wl.size:
            raise FieldError(
                "AravisLineCamera",
                "region",
                f"height {region[3]} != {wl.size} wavelengths",
                "read one sensor row per listed wavelength",
            )
        if timestamp not in ("device", "host"):
            raise FieldError(
                "AravisLineCamera",
                "timestamp",
                f"{timestamp!r} is not 'device' or 'host'",
                "device: the camera's (PTP) clock; host: the host's monotonic clock",
            )
        if not math.isfinite(timestamp_offset_s):
            raise FieldError("AravisLineCamera", "timestamp_offset_s", "must be finite", "e.g. 0.0")
        bits = MONO_BITS[pixel_format]
        sat = (1 << bits) - 1 if saturation_dn is None else saturation_dn
        if not (isinstance(sat, int) and 0 < sat < (1 << bits) + 1):
            raise FieldError(
                "AravisLineCamera",
                "saturation_dn",
                f"{saturation_dn!r} not in 1..{(1 << bits) - 1}",
                f"the {pixel_format} ceiling is {(1 << bits) - 1}",
            )
        self.device_name = device
        self.device = f"camera {device or '(first found)'}"
        self._wavelength_nm = wl
        self.pixel_format = pixel_format
        self.region = region
        self.timestamp = timestamp
        self.timestamp_offset_s = float(timestamp_offset_s)
        self._saturation_dn = int(sat)
        self.n_buffers = int(n_buffers)
        self._aravis = None
        self._camera = None
        self._stream = None
        self._shape: tuple[int, int] | None = None
        self._exposure_s = 0.0
        self._lock = threading.Lock()
        self._last_raw_id: int | None = None
        self._last_id: int | None = None
        self.incomplete_frames = 0

    # --- LineCamera ------------------------------------------------------------------------------
    @property
    def wavelength_nm(self) -> np.ndarray:
        return self._wavelength_nm

    @property
    def width_px(self) -> int:
        self._need_camera()
        return self._shape[1]

    @property
    def saturation_dn(self) -> int:
        return self._saturation_dn

    def connect(self) -> None:
        """Open the camera, set pixel format and region, and check they match the configuration."""
        self.disconnect()
        Aravis = aravis_module()
        self._aravis = Aravis
        try:
            cam = Aravis.Camera.new(self.device_name)
        except Exception as e:  # gi raises GLib.Error; its text says what Aravis could not do
            raise DeviceError(
                self.device,
                f"cannot open: {_gerror(e)}",
                "check the cable, power and IP settings; `arv-tool-0.8` lists the cameras it sees "
                "(GigE: the camera and the NIC must be on one subnet)",
            ) from None
        try:
            formats = list(cam.dup_available_pixel_formats_as_strings() or [])
            if self.pixel_format not in formats:
                raise DeviceError(
                    self.device,
                    f"pixel format {self.pixel_format} not offered (it offers {', '.join(formats) or 'none'})",
                    "set pixel_format to one it offers",
                )
            cam.set_pixel_format_from_string(self.pixel_format)
            if self.region is not None:
                cam.set_region(*self.region)
            _, _, width, height = cam.get_region()
        except DeviceError:
            raise
        except Exception as e:
            raise DeviceError(
                self.device,
                f"configuration refused: {_gerror(e)}",
                "check region against the sensor size and the camera's increments",
            ) from None
        if self.region is not None and (width, height) != tuple(self.region[2:]):
            raise DeviceError(
                self.device,
                f"asked for a {self.region[2]} x {self.region[3]} region, the camera set {width} x {height}",
                "use a width/height the camera's increments allow",
            )
        if height != self._wavelength_nm.size:
            raise FieldError(
                self.device,
                "wavelength_nm",
                f"{self._wavelength_nm.size} wavelengths for a {height}-row image",
                "set region's height to the number of bands, or fix the list",
            )
        self._camera, self._shape = cam, (int(height), int(width))
        self.device = f"camera {self.device_name or cam.get_device_id()}"

    def disconnect(self) -> None:
        self.stop()
        self._camera = None  # Aravis closes the device when the last reference goes

    def __enter__(self) -> "AravisLineCamera":
        self.connect()
        return self

    def __exit__(self, *exc) -> None:
        self.disconnect()

    def configure(self, exposure_s: float, line_rate_hz: float) -> None:
        cam = self._need_camera()
        if not (math.isfinite(line_rate_hz) and line_rate_hz > 0):
            raise FieldError(self.device, "line_rate_hz", f"{line_rate_hz!r} must be > 0", "e.g. 435")
        if not (math.isfinite(exposure_s) and 0 < exposure_s <= 1.0 / line_rate_hz):
            raise FieldError(
                self.device,
                "exposure_s",
                f"{exposure_s!r} s does not fit one line period ({1.0 / line_rate_hz:.6f} s at {line_rate_hz} Hz)",
                "shorten the exposure or the rate",
            )
        try:
            lo_us, hi_us = cam.get_exposure_time_bounds()
            lo_hz, hi_hz = cam.get_frame_rate_bounds()
            if not (lo_us <= exposure_s * 1e6 <= hi_us):
                raise DeviceError(
                    self.device,
                    f"exposure {exposure_s * 1e6:.1f} us outside the camera's {lo_us:.1f}..{hi_us:.1f} us",
                    "choose an exposure it supports",
                )
            if not (lo_hz <= line_rate_hz <= hi_hz):
                raise DeviceError(
                    self.device,
                    f"line rate {line_rate_hz:.1f} Hz outside the camera's {lo_hz:.1f}..{hi_hz:.1f} Hz",
                    "reduce the region, or slow the prism",
                )
            cam.set_exposure_time(exposure_s * 1e6)
            cam.set_frame_rate(line_rate_hz)
            got_hz = cam.get_frame_rate()
        except DeviceError:
            raise
        except Exception as e:
            raise DeviceError(
                self.device,
                f"exposure/line rate refused: {_gerror(e)}",
                "check the camera's trigger mode (free-running expected)",
            ) from None
        if abs(got_hz - line_rate_hz) > 0.01 * line_rate_hz:
            raise DeviceError(
                self.device,
                f"asked for {line_rate_hz:.2f} Hz, the camera runs at {got_hz:.2f} Hz",
                "the exposure or the link bandwidth limits the rate",
            )
        self._exposure_s = float(exposure_s)

    def start(self) -> None:
        cam = self._need_camera()
        Aravis = self._aravis
        self.stop()
        try:
            cam.set_acquisition_mode(Aravis.AcquisitionMode.CONTINUOUS)
            stream = cam.create_stream(None, None)
            size = cam.get_payload()
            for _ in range(self.n_buffers):
                stream.push_buffer(Aravis.Buffer.new_allocate(size))
            cam.start_acquisition()
        except Exception as e:
            raise DeviceError(
                self.device,
                f"cannot start acquisition: {_gerror(e)}",
                "another program may hold the camera's control channel: close it",
            ) from None
        with self._lock:
            self._stream = stream

    def grab(self, timeout_s: float = 1.0) -> Frame:
        """The next complete frame; DeviceTimeout if none within timeout_s (incomplete ones are skipped)."""
        with self._lock:
            stream = self._stream
        if stream is None:
            raise DeviceError(self.device, "grab() before start()", "call start() first")
        Aravis = self._aravis
        deadline = time.monotonic() + timeout_s
        while True:
            left_us = int(max(0.0, deadline - time.monotonic()) * 1e6)
            buf = stream.timeout_pop_buffer(max(1, left_us))
            if buf is None:
                raise DeviceTimeout(
                    self.device,
                    f"no frame within {timeout_s} s",
                    "check the trigger, the line rate, and (GigE) the packet size and NIC MTU",
                )
            try:
                if buf.get_status() != Aravis.BufferStatus.SUCCESS:
                    self.incomplete_frames += 1
                    if time.monotonic() > deadline:
                        raise DeviceTimeout(
                            self.device,
                            f"only incomplete frames within {timeout_s} s (last status {buf.get_status().value_nick})",
                            "lost packets: raise the NIC's receive buffers or lower the rate",
                        )
                    continue
                frame = self._to_frame(buf)
            finally:
                stream.push_buffer(buf)
            return frame

    def stop(self) -> None:
        with self._lock:
            stream, self._stream = self._stream, None
        if stream is not None and self._camera is not None:
            try:
                self._camera.stop_acquisition()
            except Exception:  # noqa: BLE001 - a camera gone mid-stop must not hide the original error
                pass

    # --- extras ----------------------------------------------------------------------------------
    def identify(self) -> dict[str, str]:
        """Vendor, model, serial and firmware as the camera reports them."""
        cam = self._need_camera()
        info = {
            "vendor": cam.get_vendor_name(),
            "model": cam.get_model_name(),
            "serial": cam.get_device_serial_number(),
            "device_id": cam.get_device_id(),
        }
        dev = cam.get_device()
        for feature in ("DeviceFirmwareVersion", "DeviceVersion"):
            try:
                info["firmware"] = dev.get_string_feature_value(feature)
                break
            except Exception:  # noqa: BLE001 - optional feature
                continue
        return {k: str(v) for k, v in info.items() if v is not None}

    def read_bootstrap_register(self) -> int:
        """Read register 0 (GigE Vision: the bootstrap version; USB3 Vision: the ABRM's GenCP version).
        Feature reads may be answered from Aravis' GenICam cache; this one always goes to the camera,
        so its round trip is the control channel's latency."""
        cam = self._need_camera()
        try:
            value = cam.get_device().read_register(0x0000)
        except Exception as e:
            raise DeviceError(
                self.device, f"cannot read register 0: {_gerror(e)}", "check the link; connect() again"
            ) from None
        return int(value[1] if isinstance(value, tuple) else value)

    def _to_frame(self, buf) -> Frame:
        h, w = self._shape
        fmt_ok = buf.get_image_width() == w and buf.get_image_height() == h
        dtype = np.uint8 if self.pixel_format == "Mono8" else np.dtype("<u2")
        raw = buf.get_data()
        if not fmt_ok or len(raw) < h * w * np.dtype(dtype).itemsize:
            raise DeviceError(
                self.device,
                f"buffer of {buf.get_image_width()} x {buf.get_image_height()} px, "
                f"{len(raw)} bytes, expected {w} x {h} {self.pixel_format}",
                "another program changed the camera's region: connect() again",
            )
        data = np.frombuffer(raw, dtype=dtype, count=h * w).reshape(h, w).astype(np.uint16)
        if self.timestamp == "device":
            t = buf.get_timestamp() * 1e-9
        else:  # host receive time (real-time clock, ns) onto time.monotonic()
            t = buf.get_system_timestamp() * 1e-9 - (time.time() - time.monotonic())
        raw_id = int(buf.get_frame_id())
        fid = unwrap_frame_id(raw_id, self._last_raw_id, self._last_id)
        self._last_raw_id, self._last_id = raw_id, fid
        return Frame(data=data, timestamp_s=t + 0.5 * self._exposure_s + self.timestamp_offset_s, frame_id=fid)

    def _need_camera(self):
        if self._camera is None:
            raise DeviceError(self.device, "not connected", "call connect() first")
        return self._camera


def _gerror(e: Exception) -> str:
    return getattr(e, "message", None) or str(e)
