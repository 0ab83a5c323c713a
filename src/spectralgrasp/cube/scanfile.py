"""The raw scan: camera frames + encoder angles + dark/white references, and its HDF5 file.

File layout (HDF5, documented in docs/formats.md):

  frames                 uint16  (n_frames, n_spectral_rows, width)   sensor layout
  motor_angle_rad        float64 (n_frames,)   theta, paper convention (gamma = 3pi/10 - 2 theta)
  timestamp_s            float64 (n_frames,)
  wavelength_nm          float64 (n_spectral_rows,)
  dark                   uint16  (n_refs, n_spectral_rows, width)
  white                  uint16  (n_refs, n_spectral_rows, width)
  white_motor_angle_rad  float64 (n_refs,)    optional: the white reference is a sweep over a
                                              white panel; each reference frame's angle
  white_reflectance      float64 (n_spectral_rows,)  optional: the panel's own reflectance
  frame_id               int64   (n_frames,)  optional: the camera's frame counter (a skipped
                                              number is a dropped frame, a repeat a duplicate)
  attrs: the PrismGeometry fields (facets, circumradius_mm, working_height_mm, nadir_pixel_mm,
         optical_center_px, ...), saturation_dn, and free-form metadata (camera, exposure_s...);
         `target`: a calibration-target JSON string, when the scan is of a target.

Every dataset is written with HDF5's Fletcher-32 checksum per chunk, and the file in the HDF5 1.10
format, whose object headers (where the attributes live) carry checksums too: a flipped bit anywhere
is refused on reading, or falls in unused bytes (tested). Files written before, in the 1.8 format
without checksums, still read; reading needs HDF5 >= 1.10 (any h5py since 2017). Reading validates
everything, including that the geometry attributes are physically plausible, and raises
ScanFormatError naming the field and the fix.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from spectralgrasp.cube.geometry import PrismGeometry, implausible_field
from spectralgrasp.errors import CalibrationError, ScanFormatError
from spectralgrasp.util_io import HDF5_DAMAGE_ERRORS, atomic_path, checksummed_text, open_hdf5, read_dataset

FORMAT_NAME = "spectralgrasp.raw_scan"
FORMAT_VERSION = 1

# Angles more than this beyond the facet's range cannot be one facet sweep in the paper's
# convention: they mean degrees, another convention, or another facet.
ANGLE_RANGE_MARGIN_RAD = math.radians(1.0)


@dataclass
class RawScan:
    frames: np.ndarray
    motor_angle_rad: np.ndarray
    timestamp_s: np.ndarray
    wavelength_nm: np.ndarray
    dark: np.ndarray
    white: np.ndarray
    geometry: PrismGeometry = field(default_factory=PrismGeometry)
    saturation_dn: int = 4095
    white_motor_angle_rad: np.ndarray | None = None
    white_reflectance: np.ndarray | None = None
    frame_id: np.ndarray | None = None
    target: dict | None = None
    metadata: dict[str, Any] = field(default_factory=dict)

    @property
    def n_frames(self) -> int:
        return int(self.frames.shape[0])

    @property
    def n_bands(self) -> int:
        return int(self.frames.shape[1])

    @property
    def width(self) -> int:
        return int(self.frames.shape[2])

    def validate(self, source: str = "raw scan") -> "RawScan":
        """Check shapes, dtypes and values; raise ScanFormatError naming the first bad field."""
        err = lambda f, p, fix="": ScanFormatError(source, f, p, fix)  # noqa: E731
        bad_geometry = implausible_field(self.geometry)  # first: the angle checks below depend on it
        if bad_geometry is not None:
            raise err(
                bad_geometry[0],
                bad_geometry[1],
                "check the attribute's units (mm, rad) against the rig; "
                "a value this far off is a damaged file or a typo",
            )
        f = self.frames
        if not isinstance(f, np.ndarray) or f.ndim != 3:
            raise err(
                "frames",
                f"expected a 3-D array (n_frames, n_spectral_rows, width), got shape {getattr(f, 'shape', None)}",
            )
        if f.dtype != np.uint16:
            raise err("frames", f"expected dtype uint16, got {f.dtype}", "store raw sensor DN as uint16")
        n, b, w = f.shape
        if n < 2:
            raise err("frames", f"a sweep needs at least 2 frames, got {n}")
        if b < 1 or w < 1:
            raise err("frames", f"empty frame shape {f.shape}")
        for name, arr in (("motor_angle_rad", self.motor_angle_rad), ("timestamp_s", self.timestamp_s)):
            if arr.ndim != 1 or arr.shape[0] != n:
                raise err(name, f"expected shape ({n},) (one per frame), got {arr.shape}")
            if not np.issubdtype(arr.dtype, np.floating):
                raise err(name, f"expected float64, got {arr.dtype}")
            bad = np.flatnonzero(~np.isfinite(arr))
            if bad.size:
                raise err(
                    name,
                    f"{bad.size} non-finite values (first at frame {bad[0]})",
                    "drop those frames or re-read the encoder",
                )
        lo, hi = self.geometry.theta_range_rad
        lo_ok = lo - ANGLE_RANGE_MARGIN_RAD - self.geometry.theta_offset_rad
        hi_ok = hi + ANGLE_RANGE_MARGIN_RAD - self.geometry.theta_offset_rad
        out = np.flatnonzero((self.motor_angle_rad < lo_ok) | (self.motor_angle_rad > hi_ok))
        if out.size:
            a = self.motor_angle_rad[out[0]]
            raise err(
                "motor_angle_rad",
                f"{out.size} angles outside one facet sweep [{lo:.4f}, {hi:.4f}] rad "
                f"(first: frame {out[0]}, {a:.4f} rad = {math.degrees(a):.2f} deg)",
                "angles must be radians in the paper's convention (gamma = 3pi/10 - 2 theta); "
                "convert from degrees, or from the release's -45..-9 deg convention with theta = -angle",
            )
        wl = self.wavelength_nm
        if wl.ndim != 1 or wl.shape[0] != b or not np.issubdtype(wl.dtype, np.number):
            raise err(
                "wavelength_nm", f"expected shape ({b},) (one number per spectral row), got {wl.dtype} {wl.shape}"
            )
        if not np.all(np.isfinite(wl)) or np.any(np.diff(wl) <= 0):
            raise err("wavelength_nm", "must be finite and strictly increasing")
        for name, ref in (("dark", self.dark), ("white", self.white)):
            if not isinstance(ref, np.ndarray) or ref.ndim != 3 or ref.shape[1:] != (b, w):
                raise err(name, f"expected shape (n_refs, {b}, {w}), got {getattr(ref, 'shape', None)}")
            if ref.shape[0] < 1:
                raise err(name, "no reference frames", f"record {name} frames before the scan")
            if ref.dtype != np.uint16:
                raise err(name, f"expected dtype uint16, got {ref.dtype}")
        if self.white_motor_angle_rad is not None:
            wa = self.white_motor_angle_rad
            if wa.shape != (self.white.shape[0],) or not np.all(np.isfinite(wa)):
                raise err(
                    "white_motor_angle_rad", f"expected {self.white.shape[0]} finite angles, got shape {wa.shape}"
                )
        if self.white_reflectance is not None:
            wr = self.white_reflectance
            if wr.shape != (b,) or not np.all(np.isfinite(wr)) or np.any(wr <= 0):
                raise err("white_reflectance", f"expected {b} positive finite values, got shape {wr.shape}")
        if self.frame_id is not None:
            fid = self.frame_id
            if fid.shape != (n,) or not np.issubdtype(fid.dtype, np.integer):
                raise err("frame_id", f"expected {n} integers (one per frame), got {fid.dtype} {fid.shape}")
        if self.geometry.width_px != w:
            raise err(
                "width_px",
                f"geometry says {self.geometry.width_px} pixels but frames have {w}",
                "set the width_px attribute to the frame width",
            )
        if not (0 < self.saturation_dn <= 65535):
            raise err("saturation_dn", f"must be in 1..65535, got {self.saturation_dn}")
        return self


_REQUIRED = ("frames", "motor_angle_rad", "timestamp_s", "wavelength_nm", "dark", "white")
_OPTIONAL = ("white_motor_angle_rad", "white_reflectance", "frame_id")
_GEOMETRY_FIELDS = tuple(f.name for f in dataclasses.fields(PrismGeometry))
# The spec's minimum geometry attributes; the rest default to the reference configuration.
_REQUIRED_ATTRS = ("facets", "circumradius_mm", "working_height_mm", "nadir_pixel_mm", "optical_center_px")


def write_scan(path: str | os.PathLike, scan: RawScan, compression: str | None = None) -> None:
    """Write a raw scan to HDF5 atomically (temporary name, then rename)."""
    import h5py

    scan.validate("write_scan")
    with atomic_path(path) as tmp:
        with h5py.File(tmp, "w", libver=("v110", "latest")) as h5:
            h5.attrs["format"] = FORMAT_NAME
            h5.attrs["format_version"] = FORMAT_VERSION
            kw = {"compression": compression} if compression else {}
            h5.create_dataset("frames", data=scan.frames, chunks=(1,) + scan.frames.shape[1:], fletcher32=True, **kw)
            for name in _REQUIRED[1:]:
                h5.create_dataset(name, data=getattr(scan, name), fletcher32=True)
            for name in _OPTIONAL:
                v = getattr(scan, name)
                if v is not None:
                    h5.create_dataset(name, data=v, fletcher32=True)
            for k, v in scan.geometry.to_dict().items():
                h5.attrs[k] = v
            h5.attrs["saturation_dn"] = int(scan.saturation_dn)
            if scan.target is not None:
                h5.attrs["target"] = checksummed_text(json.dumps(scan.target))
            h5.attrs["metadata"] = checksummed_text(json.dumps(scan.metadata, default=str))


def read_scan(path: str | os.PathLike) -> RawScan:
    """Read and validate a raw scan file; ScanFormatError names the bad field."""
    src = str(path)
    try:
        return _read_scan(src)
    except ScanFormatError:
        raise
    except HDF5_DAMAGE_ERRORS as e:  # damaged HDF5 structure: h5py's error depends on where
        raise ScanFormatError(
            src,
            "(file)",
            f"damaged HDF5 structure ({type(e).__name__}: {e})",
            "copy the file again from its source, or re-record the scan",
        ) from None


def _read_scan(src: str) -> RawScan:
    import h5py

    with open_hdf5(src, ScanFormatError, "re-record the scan") as h5:
        missing = [n for n in _REQUIRED if n not in h5]
        if missing:
            raise ScanFormatError(
                src, missing[0], "dataset missing", f"a raw scan needs datasets {', '.join(_REQUIRED)}"
            )
        data: dict[str, Any] = {}
        for n in _REQUIRED + _OPTIONAL:
            if n in h5:
                obj = h5[n]
                if not isinstance(obj, h5py.Dataset):
                    raise ScanFormatError(src, n, "is a group, expected a dataset")
                data[n] = read_dataset(h5, n, ScanFormatError, src)
        if data["frames"].ndim != 3:
            raise ScanFormatError(
                src, "frames", f"expected 3-D (n_frames, n_spectral_rows, width), got shape {data['frames'].shape}"
            )
        missing_attrs = [a for a in _REQUIRED_ATTRS if a not in h5.attrs]
        if missing_attrs:
            raise ScanFormatError(
                src,
                missing_attrs[0],
                "geometry attribute missing",
                f"a raw scan needs attributes {', '.join(_REQUIRED_ATTRS)}",
            )
        geo_kw = {
            k: h5.attrs[k].item() if hasattr(h5.attrs[k], "item") else h5.attrs[k]
            for k in _GEOMETRY_FIELDS
            if k in h5.attrs
        }
        geo_kw.setdefault("width_px", int(data["frames"].shape[2]))
        try:
            geometry = PrismGeometry.from_dict(geo_kw)
        except (ValueError, TypeError, OverflowError, CalibrationError) as e:
            raise ScanFormatError(src, "geometry attributes", str(e)) from e
        target = None
        if "target" in h5.attrs:
            try:
                target = json.loads(h5.attrs["target"])
            except (TypeError, json.JSONDecodeError) as e:
                raise ScanFormatError(src, "target", f"not valid JSON ({e})") from e
        try:
            metadata = json.loads(h5.attrs["metadata"]) if "metadata" in h5.attrs else {}
        except (TypeError, json.JSONDecodeError) as e:
            raise ScanFormatError(
                src, "metadata", f"not valid JSON ({e})", "rewrite the attribute as a JSON object"
            ) from e
        try:
            sat = int(h5.attrs.get("saturation_dn", 4095))
        except (TypeError, ValueError) as e:
            raise ScanFormatError(
                src,
                "saturation_dn",
                f"not an integer ({h5.attrs['saturation_dn']!r})",
                "set it to the camera's DN ceiling, e.g. 4095 for 12 bit",
            ) from e
    scan = RawScan(
        frames=data["frames"],
        motor_angle_rad=np.asarray(data["motor_angle_rad"]),
        timestamp_s=np.asarray(data["timestamp_s"]),
        wavelength_nm=np.asarray(data["wavelength_nm"]),
        dark=data["dark"],
        white=data["white"],
        geometry=geometry,
        saturation_dn=sat,
        white_motor_angle_rad=data.get("white_motor_angle_rad"),
        white_reflectance=data.get("white_reflectance"),
        frame_id=data.get("frame_id"),
        target=target,
        metadata=metadata,
    )
    return scan.validate(src)
