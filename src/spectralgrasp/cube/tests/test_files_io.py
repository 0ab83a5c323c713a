"""Raw-scan and corrected-cube files: round trips, ENVI, pictures, atomic writes."""

import dataclasses
import sys
from pathlib import Path

import numpy as np
import pytest

from spectralgrasp.cube.cubefile import Cube, export_envi, import_envi, pseudo_rgb, read_cube, save_png, write_cube
from spectralgrasp.cube.geometry import PrismGeometry
from spectralgrasp.cube.scanfile import RawScan, read_scan, write_scan
from spectralgrasp.errors import CubeFormatError, ScanFormatError

sys.path.insert(0, str(Path(__file__).parent))
from _same import assert_same  # noqa: E402


def _scan(n=20, b=6, w=16, seed=0) -> RawScan:
    rng = np.random.default_rng(seed)
    # Every geometry field off its default, so a reader that fell back to a default would differ.
    g = PrismGeometry(facets=10, circumradius_mm=51.5, camera_axis_height_mm=-36.0, camera_distance_mm=152.0,
                      working_height_mm=351.0, nadir_pixel_mm=0.61, width_px=w, optical_center_px=w / 2 - 0.3,
                      rows=n, theta_offset_rad=1e-3, radial_k1=-0.02)
    assert all(getattr(g, f.name) != f.default for f in dataclasses.fields(g) if f.name != "facets")
    lo, hi = g.theta_range_rad
    return RawScan(
        frames=rng.integers(100, 4000, (n, b, w), dtype=np.uint16),
        motor_angle_rad=np.linspace(hi, lo, n),
        timestamp_s=np.linspace(0, 2, n),
        wavelength_nm=np.linspace(400, 1000, b),
        dark=rng.integers(50, 60, (3, b, w), dtype=np.uint16),
        white=rng.integers(3000, 3500, (4, b, w), dtype=np.uint16),
        geometry=g,
        saturation_dn=4000,
        white_motor_angle_rad=np.linspace(hi, lo, 4),
        white_reflectance=np.linspace(0.95, 0.98, b),
        frame_id=np.arange(n, dtype=np.int64) * 2 + 7,
        target={"kind": "dot_grid", "rows": 2, "cols": 3, "pitch_mm": 10.0, "dot_diameter_mm": 3.0, "center_mm": [0, 0]},
        metadata={"camera": "test"},
    )


def test_scan_round_trip_keeps_every_field(tmp_path):
    s = _scan()
    # every optional field is set, so each one is exercised by the round trip
    assert all(getattr(s, f.name) is not None for f in dataclasses.fields(s))
    assert s.saturation_dn != RawScan.__dataclass_fields__["saturation_dn"].default
    write_scan(tmp_path / "s.h5", s)
    r = read_scan(tmp_path / "s.h5")
    compared = assert_same(r, s)
    assert {"white_reflectance", "frame_id", "white_motor_angle_rad", "geometry"} <= set(compared)


def test_scan_round_trip_without_the_optional_fields(tmp_path):
    s = _scan()
    s.white_motor_angle_rad = s.white_reflectance = s.frame_id = s.target = None
    s.metadata = {}
    write_scan(tmp_path / "s.h5", s)
    assert_same(read_scan(tmp_path / "s.h5"), s)  # the reader invents nothing


def test_scan_validation_names_the_field():
    s = _scan()
    s.motor_angle_rad = np.degrees(s.motor_angle_rad)  # degrees instead of radians
    with pytest.raises(ScanFormatError, match="motor_angle_rad.*degrees"):
        s.validate()
    s = _scan()
    s.frames = s.frames.astype(np.float32)
    with pytest.raises(ScanFormatError, match="'frames'.*uint16"):
        s.validate()


def test_failed_write_leaves_no_file(tmp_path):
    s = _scan()
    s.timestamp_s = s.timestamp_s[:-1]
    with pytest.raises(ScanFormatError, match="timestamp_s"):
        write_scan(tmp_path / "bad.h5", s)
    assert list(tmp_path.iterdir()) == []


def _cube(h=8, w=10, b=5) -> Cube:
    rng = np.random.default_rng(1)
    refl = rng.uniform(0, 1, (h, w, b)).astype(np.float32)
    valid = np.ones((h, w), bool)
    valid[0, :3] = False
    refl[~valid] = np.nan
    return Cube(refl, np.linspace(-5, 5, w), np.linspace(-3, 4, h), np.linspace(450, 900, b), valid,
                masks={"gap": ~valid}, attrs={"model": "exact"})


def test_cube_round_trip_keeps_every_field(tmp_path):
    c = _cube()
    c.masks["saturated"] = np.zeros_like(c.valid)
    c.masks["saturated"][2, 4] = True
    c.attrs.update({"bands": [1, 6], "geometry": {"rows": 8}, "calibration": None})
    write_cube(tmp_path / "c.h5", c)
    r = read_cube(tmp_path / "c.h5")
    assert set(assert_same(r, c)) == {f.name for f in dataclasses.fields(Cube)}


def test_cube_rejects_non_uniform_grid():
    c = _cube()
    c.x_mm = c.x_mm ** 3
    with pytest.raises(CubeFormatError, match="x_mm"):
        c.validate()


def test_envi_round_trip(tmp_path):
    c = _cube()
    hdr, img = export_envi(c, tmp_path / "c.hdr")
    assert hdr.exists() and img.exists()
    r = import_envi(hdr)
    np.testing.assert_array_equal(np.isnan(r.reflectance), np.isnan(c.reflectance))
    np.testing.assert_allclose(r.reflectance[c.valid], c.reflectance[c.valid])
    np.testing.assert_allclose(r.x_mm, c.x_mm)
    np.testing.assert_allclose(r.y_mm, c.y_mm)
    np.testing.assert_allclose(r.wavelength_nm, c.wavelength_nm, atol=1e-3)
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []


def test_envi_truncated_file_is_a_clear_error(tmp_path):
    hdr, img = export_envi(_cube(), tmp_path / "c.hdr")
    img.write_bytes(img.read_bytes()[:100])
    with pytest.raises(CubeFormatError, match="ENVI"):
        import_envi(hdr)


def test_pseudo_rgb(tmp_path):
    c = _cube()
    img = pseudo_rgb(c)
    assert img.shape == (8, 10, 3) and img.dtype == np.uint8
    assert np.all(img[0, :3] == 0)  # invalid pixels black
    assert img.max() == 255
    save_png(tmp_path / "p.png", img)
    from PIL import Image

    assert Image.open(tmp_path / "p.png").size == (10, 8)


def test_written_files_get_the_usual_permissions(tmp_path):
    import os

    write_scan(tmp_path / "s.h5", _scan())
    mask = os.umask(0)
    os.umask(mask)
    assert (tmp_path / "s.h5").stat().st_mode & 0o777 == 0o666 & ~mask
