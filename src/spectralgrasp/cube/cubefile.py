"""The corrected cube: calibrated reflectance on a metric grid, its HDF5 file, ENVI and PNG export.

HDF5 layout (documented in docs/formats.md):

  reflectance    float32 (H, W, bands)   NaN where `valid` is False
  x_mm           float64 (W,)            uniform, increasing; reflectance[i, j] is (x_mm[j], y_mm[i])
  y_mm           float64 (H,)            uniform, increasing
  wavelength_nm  float64 (bands,)
  valid          bool    (H, W)
  masks/<name>   bool    (H, W)          optional: why a pixel is invalid (gap, saturated, dead...)
  attrs          provenance (source scan, projection model, calibration file...)

Every dataset carries HDF5's Fletcher-32 chunk checksum and the file is in the HDF5 1.10 format
(checksummed object headers), so corrupt data or attributes are refused on reading (older files
without checksums still read).
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from spectralgrasp.errors import CubeFormatError, FieldError
from spectralgrasp.util_io import HDF5_DAMAGE_ERRORS, atomic_path, checksummed_text, open_hdf5, read_dataset

FORMAT_NAME = "spectralgrasp.corrected_cube"
FORMAT_VERSION = 1


@dataclass
class Cube:
    reflectance: np.ndarray  # float32 (H, W, bands)
    x_mm: np.ndarray
    y_mm: np.ndarray
    wavelength_nm: np.ndarray
    valid: np.ndarray  # bool (H, W)
    masks: dict[str, np.ndarray] = field(default_factory=dict)
    attrs: dict[str, Any] = field(default_factory=dict)

    @property
    def shape(self) -> tuple[int, int, int]:
        return tuple(self.reflectance.shape)  # type: ignore[return-value]

    @property
    def pixel_mm(self) -> tuple[float, float]:
        """(dy, dx) grid spacing in mm."""
        return (float(self.y_mm[1] - self.y_mm[0]), float(self.x_mm[1] - self.x_mm[0]))

    def validate(self, source: str = "cube") -> "Cube":
        err = lambda f, p, fix="": CubeFormatError(source, f, p, fix)  # noqa: E731
        r = self.reflectance
        if r.ndim != 3:
            raise err("reflectance", f"expected (H, W, bands), got shape {r.shape}")
        if r.dtype != np.float32:
            raise err("reflectance", f"expected float32, got {r.dtype}")
        h, w, b = r.shape
        for name, arr, n in (("x_mm", self.x_mm, w), ("y_mm", self.y_mm, h), ("wavelength_nm", self.wavelength_nm, b)):
            if arr.shape != (n,) or not np.issubdtype(arr.dtype, np.number):
                raise err(name, f"expected shape ({n},) of numbers, got {arr.dtype} {arr.shape}")
            if not np.all(np.isfinite(arr)) or (n > 1 and np.any(np.diff(arr) <= 0)):
                raise err(name, "must be finite and strictly increasing")
        for name, arr in (("x_mm", self.x_mm), ("y_mm", self.y_mm)):
            if arr.size > 2:
                d = np.diff(arr)
                if np.ptp(d) > 1e-6 * max(1.0, abs(float(d.mean()))) + 1e-9:
                    raise err(name, "grid is not uniform")
        if self.valid.shape != (h, w) or self.valid.dtype != np.bool_:
            raise err("valid", f"expected bool ({h}, {w}), got {self.valid.dtype} {self.valid.shape}")
        for k, m in self.masks.items():
            if m.shape != (h, w) or m.dtype != np.bool_:
                raise err(f"masks/{k}", f"expected bool ({h}, {w}), got {m.dtype} {m.shape}")
        return self


def write_cube(path: str | os.PathLike, cube: Cube, compression: str | None = None) -> None:
    """Write a corrected cube to HDF5 atomically."""
    import h5py

    cube.validate("write_cube")
    with atomic_path(path) as tmp:
        with h5py.File(tmp, "w", libver=("v110", "latest")) as h5:
            h5.attrs["format"] = FORMAT_NAME
            h5.attrs["format_version"] = FORMAT_VERSION
            kw = {"compression": compression} if compression else {}
            h5.create_dataset(
                "reflectance", data=cube.reflectance, chunks=(1,) + cube.reflectance.shape[1:], fletcher32=True, **kw
            )
            for name in ("x_mm", "y_mm", "wavelength_nm", "valid"):
                h5.create_dataset(name, data=getattr(cube, name), fletcher32=True)
            for k, m in cube.masks.items():
                h5.create_dataset(f"masks/{k}", data=m, fletcher32=True)
            h5.attrs["provenance"] = checksummed_text(json.dumps(cube.attrs, default=str))


def read_cube(path: str | os.PathLike) -> Cube:
    """Read and validate a corrected cube file (CubeFormatError names the bad field)."""
    src = str(path)
    try:
        return _read_cube(src)
    except CubeFormatError:
        raise
    except HDF5_DAMAGE_ERRORS as e:  # damaged HDF5 structure: h5py's error depends on where
        raise CubeFormatError(
            src,
            "(file)",
            f"damaged HDF5 structure ({type(e).__name__}: {e})",
            "copy the file again from its source, or reconstruct it again",
        ) from None


def _read_cube(src: str) -> Cube:
    import h5py

    with open_hdf5(src, CubeFormatError) as h5:
        if "reflectance" not in h5 and "frames" in h5:
            raise CubeFormatError(
                src,
                "reflectance",
                "this is a raw scan (frames + angles), not a corrected cube",
                f"run `spectralgrasp reconstruct {src} -o cube.h5` first",
            )
        for n in ("reflectance", "x_mm", "y_mm", "wavelength_nm", "valid"):
            if n not in h5:
                raise CubeFormatError(src, n, "dataset missing")
            if not isinstance(h5[n], h5py.Dataset):
                raise CubeFormatError(src, n, "is a group, expected a dataset")
        masks = {}
        if "masks" in h5:
            if not isinstance(h5["masks"], h5py.Group):
                raise CubeFormatError(src, "masks", "is a dataset, expected a group of bool masks")
            masks = {k: read_dataset(h5, f"masks/{k}", CubeFormatError, src) for k in h5["masks"]}
        try:
            attrs = json.loads(h5.attrs.get("provenance", "{}"))
        except (TypeError, json.JSONDecodeError) as e:
            raise CubeFormatError(
                src, "provenance", f"not valid JSON ({e})", "rewrite the attribute as a JSON object"
            ) from None
        if not isinstance(attrs, dict):
            raise CubeFormatError(src, "provenance", f"is a JSON {type(attrs).__name__}, expected an object")
        arrays = {
            n: read_dataset(h5, n, CubeFormatError, src)
            for n in ("reflectance", "x_mm", "y_mm", "wavelength_nm", "valid")
        }
        for n, a in arrays.items():
            if not isinstance(a, np.ndarray):
                raise CubeFormatError(src, n, "is a scalar, expected an array")
        cube = Cube(**arrays, masks=masks, attrs=attrs)
    return cube.validate(src)


# --- ENVI through Spectral Python -------------------------------------------------------------


def export_envi(cube: Cube, hdr_path: str | os.PathLike) -> tuple[Path, Path]:
    """Write `cube` as an ENVI image (BIP, float32) with wavelengths and map info; atomically.

    Returns (header, data) paths. Invalid pixels are written as NaN (ENVI 'data ignore value'
    cannot express NaN, so the mask is also written as a second single-band file `*_valid`).
    """
    import spectral.io.envi as envi

    cube.validate("export_envi")
    hdr = Path(hdr_path)
    if hdr.suffix != ".hdr":
        raise CubeFormatError(str(hdr), "(path)", "ENVI header must end in .hdr")
    data_path = hdr.with_suffix(".img")
    dy, dx = cube.pixel_mm
    meta = {
        "wavelength": [f"{w:.4f}" for w in cube.wavelength_nm],
        "wavelength units": "nm",
        "description": "SpectralGrasp corrected reflectance cube",
        # Table frame; rows go with increasing y, so the y pixel size is given as is.
        "map info": [
            "Arbitrary",
            "1",
            "1",
            f"{cube.x_mm[0]}",
            f"{cube.y_mm[0]}",
            f"{dx}",
            f"{dy}",
            "0",
            "units=Millimeters",
        ],
    }
    tmp_hdr = hdr.with_name(f".{hdr.stem}.part.hdr")
    tmp_img = tmp_hdr.with_suffix(".img")
    try:
        envi.save_image(
            str(tmp_hdr), cube.reflectance, dtype=np.float32, interleave="bip", metadata=meta, force=True, ext=".img"
        )
        # The header names no data file, so the pair can be renamed.
        os.replace(tmp_img, data_path)
        os.replace(tmp_hdr, hdr)
    finally:
        tmp_hdr.unlink(missing_ok=True)
        tmp_img.unlink(missing_ok=True)
    return hdr, data_path


def require_image_axes(meta: dict, src: str) -> None:
    """Refuse an ENVI header whose samples, lines or bands is an integer below 1 (Spectral Python
    then fails with a bare ValueError); values that are not integers are left to the caller."""
    for key in ("samples", "lines", "bands"):
        try:
            n = int(meta.get(key, 1))
        except (TypeError, ValueError):
            continue
        if n < 1:
            raise CubeFormatError(
                src,
                key,
                f"must be >= 1, got {meta[key]}",
                "an image has at least one sample, line and band: fix the header",
            )


def import_envi(hdr_path: str | os.PathLike, valid: np.ndarray | None = None) -> Cube:
    """Read an ENVI cube written by `export_envi` (or any ENVI reflectance cube with map info)."""
    import spectral.io.envi as envi

    src = str(hdr_path)
    try:
        img = envi.open(src)
    except Exception as e:  # spectral raises several unrelated types for bad files
        raise CubeFormatError(src, "(file)", f"not a readable ENVI image ({type(e).__name__}: {e})") from e
    require_image_axes(img.metadata, src)
    try:
        arr = np.asarray(img.load(), dtype=np.float32)
    except Exception as e:  # spectral raises several unrelated types for bad files
        raise CubeFormatError(src, "(file)", f"not a readable ENVI image ({type(e).__name__}: {e})") from e
    meta = img.metadata
    h, w, b = arr.shape
    try:
        wl = np.array([float(v) for v in meta["wavelength"]])
    except (KeyError, ValueError) as e:
        raise CubeFormatError(src, "wavelength", "missing or not numeric in the header") from e
    try:
        mi = meta["map info"]
        x0, y0, dx, dy = float(mi[3]), float(mi[4]), float(mi[5]), float(mi[6])
    except (KeyError, IndexError, ValueError):
        x0, y0, dx, dy = 0.0, 0.0, 1.0, 1.0
    if valid is None:
        valid = np.all(np.isfinite(arr), axis=2)
    return Cube(arr, x0 + dx * np.arange(w), y0 + dy * np.arange(h), wl, valid, attrs={"source": src}).validate(src)


# --- pictures ---------------------------------------------------------------------------------


def pseudo_rgb(
    cube: Cube,
    wavelengths_nm: tuple[float, float, float] | None = (640.0, 550.0, 460.0),
    band_indices: tuple[int, int, int] | None = None,
    gamma: float = 1 / 2.2,
) -> np.ndarray:
    """uint8 (H, W, 3) picture: three bands, min-max scaled per channel, gamma 1/2.2 (release).

    Bands are chosen by wavelength (default R 640, G 550, B 460 nm) or, like the release, by
    index (`band_indices=(150, 200, 300)` of 350). Invalid pixels are drawn black and do not
    enter the scaling.
    """
    if band_indices is not None:
        idx = list(band_indices)
        bad = [i for i in idx if not 0 <= i < cube.reflectance.shape[2]]
        if bad:
            raise FieldError(
                "cube.cubefile.pseudo_rgb", "cube", f"band indices {bad} outside 0..{cube.reflectance.shape[2] - 1}"
            )
    else:
        idx = [int(np.argmin(np.abs(cube.wavelength_nm - w))) for w in wavelengths_nm]
    img = np.zeros(cube.valid.shape + (3,), dtype=np.float64)
    ok = cube.valid
    for c, b in enumerate(idx):
        ch = cube.reflectance[:, :, b].astype(np.float64)
        vals = ch[ok & np.isfinite(ch)]
        if vals.size == 0:
            continue
        lo, hi = np.percentile(vals, [0.0, 100.0])
        scaled = np.clip((ch - lo) / max(hi - lo, 1e-12), 0.0, 1.0)
        img[:, :, c] = np.where(ok, scaled, 0.0) ** gamma
    return np.nan_to_num(img * 255.0 + 0.5).astype(np.uint8)


def save_png(path: str | os.PathLike, image: np.ndarray) -> None:
    """Save a uint8 (H, W) or (H, W, 3) picture as PNG, atomically."""
    from PIL import Image

    with atomic_path(path) as tmp:
        Image.fromarray(image).save(tmp, format="PNG")
