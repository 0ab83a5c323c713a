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
    g = PrismGeometry(
        facets=10,
        circumradius_mm=51.5,
        camera_axis_height_mm=-36.0,
        camera_distance_mm=152.0,
        working_height_mm=351.0,
        nadir_pixel_mm=0.61,
        width_px=w,
        optical_center_px=w / 2 - 0.3,
        rows=n,
        theta_offset_rad=1e-3,
        radial_k1=-0.02,
    )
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
        target={
            "kind": "dot_grid",
            "rows": 2,
            "cols": 3,
            "pitch_mm": 10.0,
            "dot_diameter_mm": 3.0,
            "center_mm": [0, 0],
        },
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
    return Cube(
        refl,
        np.linspace(-5, 5, w),
        np.linspace(-3, 4, h),
        np.linspace(450, 900, b),
        valid,
        masks={"gap": ~valid},
        attrs={"model": "exact"},
    )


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
    c.x_mm = c.x_mm**3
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


# --- corrected-cube file: the rules and the details the README documents -----------------------


def _cube_error(path, field, problem, fix=False) -> CubeFormatError:
    import re

    with pytest.raises(CubeFormatError) as info:
        read_cube(path)
    e = info.value
    assert (e.source, e.field) == (str(path), field)
    assert re.search(problem, e.problem), e.problem
    assert bool(e.fix) == fix, e.fix
    return e


def test_cube_read_errors_name_the_file_and_the_field(tmp_path):
    import h5py

    write_scan(tmp_path / "raw.h5", _scan())
    e = _cube_error(tmp_path / "raw.h5", "reflectance", "raw scan", fix=True)
    assert e.fix == f"run `spectralgrasp reconstruct {tmp_path / 'raw.h5'} -o cube.h5` first"
    for name in ("reflectance", "x_mm", "y_mm", "wavelength_nm", "valid"):
        write_cube(tmp_path / "c.h5", _cube())
        with h5py.File(tmp_path / "c.h5", "r+") as h5:
            del h5[name]
            if name == "reflectance":
                del h5["masks"]  # and nothing that looks like a raw scan either
        _cube_error(tmp_path / "c.h5", name, "^dataset missing$")
    (tmp_path / "e.h5").write_bytes(b"")
    _cube_error(tmp_path / "e.h5", "(file)", "is empty")


def test_cube_without_masks_or_provenance_reads_with_none(tmp_path):
    import h5py

    c = _cube()
    c.masks, c.attrs = {}, {}
    write_cube(tmp_path / "c.h5", c)
    with h5py.File(tmp_path / "c.h5", "r+") as h5:
        del h5.attrs["provenance"]
        assert "masks" not in h5
    r = read_cube(tmp_path / "c.h5")
    assert r.masks == {} and r.attrs == {}


def test_cube_writer_marks_the_format_chunks_by_row_and_compresses_on_request(tmp_path):
    from pathlib import Path

    import h5py

    c = _cube()
    c.attrs = {"source_scan": Path("/data/s.h5"), "n": np.int64(3)}  # written as text, as JSON can
    write_cube(tmp_path / "a.h5", c)
    write_cube(tmp_path / "b.h5", c, compression="lzf")
    with h5py.File(tmp_path / "a.h5") as a, h5py.File(tmp_path / "b.h5") as b:
        assert a.attrs["format"] == "spectralgrasp.corrected_cube" and a.attrs["format_version"] == 1
        assert a["reflectance"].chunks == (1, 10, 5) and a["reflectance"].compression is None
        assert b["reflectance"].compression == "lzf"
        assert a["masks/gap"].dtype == np.bool_
    assert read_cube(tmp_path / "b.h5").attrs == {"source_scan": "/data/s.h5", "n": "3"}


def test_cube_validate_names_each_broken_rule():
    import re

    def invalid(field, problem, **kw):
        c = _cube()
        for k, v in kw.items():
            setattr(c, k, v)
        with pytest.raises(CubeFormatError) as info:
            c.validate()
        assert (info.value.source, info.value.field) == ("cube", field)
        assert re.search(problem, info.value.problem), info.value.problem
        assert info.value.fix == ""

    invalid("reflectance", r"\(H, W, bands\)", reflectance=np.zeros((8, 10), np.float32))
    invalid("reflectance", "float32, got float64", reflectance=np.zeros((8, 10, 5)))
    invalid("x_mm", r"shape \(10,\)", x_mm=np.arange(9.0))
    invalid("y_mm", r"shape \(8,\)", y_mm=np.arange(9.0))
    invalid("wavelength_nm", r"shape \(5,\)", wavelength_nm=np.arange(4.0))
    invalid("wavelength_nm", "strictly increasing", wavelength_nm=np.array([450.0, 500, 500, 600, 700]))
    invalid("y_mm", "strictly increasing", y_mm=np.r_[np.arange(7.0), np.nan])
    invalid("x_mm", "not uniform", x_mm=np.r_[np.arange(9.0), 9.5])
    c = _cube(h=3, w=2)
    for k, v in {"x_mm": np.array([1.0, 0.0]), "y_mm": np.array([0.0, 1.0, 3.0])}.items():
        setattr(c, k, v)
        with pytest.raises(CubeFormatError) as info:  # a 2-point axis must increase; 3 points be uniform
            c.validate()
        assert info.value.field == k
        c = _cube(h=3, w=2)
    # the uniformity tolerance is 1e-6 of the spacing, and at least 1e-6 mm
    y = np.arange(8) * 5.0
    ok = _cube()
    ok.y_mm = y + np.r_[0, 2e-6, 0, 0, 0, 0, 0, 0]  # 5 mm spacing: 2e-6 is within 5e-6
    ok.validate()
    invalid("y_mm", "not uniform", y_mm=0.1 * np.arange(8) + np.r_[0, 0.75e-6, 0, 0, 0, 0, 0, 0])  # spread 1.5e-6
    invalid("valid", r"bool \(8, 10\)", valid=np.ones((8, 10), np.uint8))
    invalid("valid", r"bool \(8, 10\)", valid=np.ones((8, 9), bool))
    invalid("masks/gap", r"bool \(8, 10\)", masks={"gap": np.ones((8, 9), bool)})
    invalid("masks/gap", r"bool \(8, 10\)", masks={"gap": np.ones((8, 10), np.uint8)})


def test_cube_validate_edge_grids():
    """A one-pixel row or a one-band cube is valid (no spacing to check), as is a two-point
    axis of any spacing, and a uniform grid whose spacing has float rounding."""
    Cube(
        np.zeros((1, 1, 1), np.float32), np.array([0.0]), np.array([0.0]), np.array([500.0]), np.ones((1, 1), bool)
    ).validate()
    Cube(
        np.zeros((2, 2, 1), np.float32),
        np.array([0.0, 7.0]),
        np.array([-1.0, 0.5]),
        np.array([500.0]),
        np.ones((2, 2), bool),
    ).validate()
    x = 0.1 * np.arange(400) - 20.0 + 1e-12 * np.sin(np.arange(400))
    Cube(np.zeros((1, 400, 1), np.float32), x, np.array([0.0]), np.array([500.0]), np.ones((1, 400), bool)).validate()


def test_envi_header_has_the_wavelengths_and_the_metric_grid(tmp_path):
    import spectral.io.envi as envi

    c = _cube()
    hdr, img = export_envi(c, tmp_path / "c.hdr")
    assert (hdr, img) == (tmp_path / "c.hdr", tmp_path / "c.img")
    meta = envi.open(str(hdr)).metadata
    assert meta["interleave"] == "bip" and meta["wavelength units"] == "nm"
    np.testing.assert_allclose([float(w) for w in meta["wavelength"]], c.wavelength_nm, atol=1e-4)
    mi = meta["map info"]
    assert mi[0] == "Arbitrary" and mi[1:3] == ["1", "1"] and mi[7] == "0" and mi[-1] == "units=Millimeters"
    np.testing.assert_allclose([float(v) for v in mi[3:7]], [c.x_mm[0], c.y_mm[0], c.pixel_mm[1], c.pixel_mm[0]])
    with pytest.raises(CubeFormatError) as info:
        export_envi(c, tmp_path / "c.envi")
    assert info.value.field == "(path)" and ".hdr" in info.value.problem
    assert sorted(p.name for p in tmp_path.iterdir()) == ["c.hdr", "c.img"]


def test_envi_import_without_map_info_or_with_a_given_mask(tmp_path):
    c = _cube()
    hdr, _ = export_envi(c, tmp_path / "c.hdr")
    mask = np.zeros_like(c.valid)
    mask[3, 3] = True
    r = import_envi(hdr, valid=mask)
    np.testing.assert_array_equal(r.valid, mask)
    assert r.attrs == {"source": str(hdr)}
    text = hdr.read_text()
    hdr.write_text("\n".join(ln for ln in text.splitlines() if not ln.startswith("map info")) + "\n")
    r = import_envi(hdr)
    np.testing.assert_array_equal(r.x_mm, np.arange(10.0))  # pixel units from 0 when the grid is unknown
    np.testing.assert_array_equal(r.y_mm, np.arange(8.0))
    np.testing.assert_array_equal(r.valid, c.valid)  # from the finite values
    hdr.write_text("\n".join(ln for ln in text.splitlines() if not ln.startswith("wavelength")) + "\n")
    with pytest.raises(CubeFormatError) as info:
        import_envi(hdr)
    assert info.value.field == "wavelength"


def test_pseudo_rgb_picks_bands_scales_each_channel_and_applies_gamma():
    h, w = 4, 6
    refl = np.zeros((h, w, 3), np.float32)
    wl = np.array([460.0, 550.0, 640.0])
    ramp = np.linspace(0.2, 0.6, w, dtype=np.float32)
    refl[:, :, 2] = ramp  # red band: a ramp along x
    refl[:, :, 1] = 0.5
    refl[:, :, 1][0, 0] = 0.1  # green: one dark pixel, which is invalid (and must not set the scale)
    refl[:, :, 0] = ramp[::-1]  # blue: the reverse ramp
    valid = np.ones((h, w), bool)
    valid[0, 0] = False
    c = Cube(refl, np.arange(w, dtype=float), np.arange(h, dtype=float), wl, valid)
    img = pseudo_rgb(c)
    expect = ((ramp - 0.2) / 0.4) ** (1 / 2.2) * 255 + 0.5
    np.testing.assert_array_equal(img[1, :, 0], expect.astype(np.uint8))  # R from 640 nm, min-max, gamma
    np.testing.assert_array_equal(img[1, :, 2], expect[::-1].astype(np.uint8))  # B from 460 nm
    assert np.all(img[1:, :, 1] == 0)  # a flat channel (its one dark pixel is invalid) stays dark
    assert np.all(img[0, 0] == 0)
    linear = pseudo_rgb(c, gamma=1.0)
    np.testing.assert_array_equal(linear[1, :, 0], ((ramp - 0.2) / 0.4 * 255 + 0.5).astype(np.uint8))
    by_index = pseudo_rgb(c, band_indices=(2, 1, 0))
    np.testing.assert_array_equal(by_index, img)
    with pytest.raises(ValueError, match=r"\[3\] outside 0..2"):
        pseudo_rgb(c, band_indices=(3, 1, 0))
    with pytest.raises(ValueError, match=r"\[-1\]"):
        pseudo_rgb(c, band_indices=(2, 1, -1))
    c.valid[:] = False
    assert not pseudo_rgb(c).any()  # nothing valid: black, no error


def test_cube_errors_name_the_step_or_the_file(tmp_path):
    import h5py

    bad = _cube()
    bad.x_mm = bad.x_mm[:-1]
    for step, call in (
        ("write_cube", lambda: write_cube(tmp_path / "c.h5", bad)),
        ("export_envi", lambda: export_envi(bad, tmp_path / "c.hdr")),
        ("cube", bad.validate),
    ):
        with pytest.raises(CubeFormatError) as info:
            call()
        assert (info.value.source, info.value.field) == (step, "x_mm")
    write_cube(tmp_path / "c.h5", _cube())
    with h5py.File(tmp_path / "c.h5", "r+") as h5:
        del h5["y_mm"]
        h5["y_mm"] = np.arange(9.0)
    with pytest.raises(CubeFormatError) as info:
        read_cube(tmp_path / "c.h5")
    assert (info.value.source, info.value.field) == (str(tmp_path / "c.h5"), "y_mm")
    with pytest.raises(CubeFormatError) as info:
        export_envi(_cube(), tmp_path / "c.envi")
    assert info.value.source == str(tmp_path / "c.envi") and info.value.problem == "ENVI header must end in .hdr"


def test_pseudo_rgb_draws_the_other_channels_when_one_band_has_no_valid_value():
    refl = np.full((3, 4, 3), 0.5, np.float32)
    refl[:, :, 1] = np.linspace(0.1, 0.9, 4)
    refl[:, :, 2] = np.nan  # the red band (640 nm) is NaN everywhere
    c = Cube(refl, np.arange(4.0), np.arange(3.0), np.array([460.0, 550.0, 640.0]), np.ones((3, 4), bool))
    img = pseudo_rgb(c)
    assert np.all(img[:, :, 0] == 0) and img[:, :, 1].max() == 255 and img[:, :, 1].min() == 0


def test_pseudo_rgb_stretches_from_the_minimum_to_the_maximum():
    v = np.arange(100, dtype=np.float32) / 99  # 100 distinct values: any other percentile moves the ends
    c = Cube(
        np.repeat(v[None, :, None], 3, axis=2),
        np.arange(100.0),
        np.array([0.0]),
        np.array([460.0, 550.0, 640.0]),
        np.ones((1, 100), bool),
    )
    img = pseudo_rgb(c, gamma=1.0)
    np.testing.assert_array_equal(img[0, :, 0], (v * 255 + 0.5).astype(np.uint8))


def test_envi_import_of_a_foreign_float64_cube_and_its_errors(tmp_path):
    import spectral.io.envi as envi

    c = _cube()
    data = np.nan_to_num(c.reflectance).astype(np.float64)
    envi.save_image(
        str(tmp_path / "f.hdr"),
        data,
        dtype=np.float64,
        interleave="bsq",
        force=True,
        ext=".img",
        metadata={"wavelength": [str(w) for w in c.wavelength_nm]},
    )
    r = import_envi(tmp_path / "f.hdr")
    assert r.reflectance.dtype == np.float32 and r.valid.all()
    np.testing.assert_allclose(r.reflectance, data.astype(np.float32))
    (tmp_path / "f.img").write_bytes(b"\0" * 10)
    with pytest.raises(CubeFormatError) as info:
        import_envi(tmp_path / "f.hdr")
    assert (info.value.source, info.value.field) == (str(tmp_path / "f.hdr"), "(file)")
    assert info.value.problem.startswith("not a readable ENVI image (")
    hdr, _ = export_envi(c, tmp_path / "c.hdr")
    hdr.write_text(hdr.read_text().replace("wavelength = {", "wavelength = {x, "))
    with pytest.raises(CubeFormatError) as info:
        import_envi(hdr)
    assert (info.value.source, info.value.field) == (str(hdr), "wavelength")
    assert info.value.problem == "missing or not numeric in the header"


def test_envi_export_overwrites_leftovers_of_an_interrupted_export(tmp_path):
    (tmp_path / ".c.part.hdr").write_text("stale")
    (tmp_path / ".c.part.img").write_bytes(b"stale")
    hdr, img = export_envi(_cube(), tmp_path / "c.hdr")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["c.hdr", "c.img"]
    np.testing.assert_array_equal(np.isnan(import_envi(hdr).reflectance), np.isnan(_cube().reflectance))


def test_envi_import_of_an_invalid_cube_names_the_header(tmp_path):
    hdr, _ = export_envi(_cube(), tmp_path / "c.hdr")
    text = hdr.read_text()
    start = text.index("wavelength = {")
    end = text.index("}", start)
    hdr.write_text(text[:start] + "wavelength = {900, 800, 700, 600, 500" + text[end:])
    with pytest.raises(CubeFormatError) as info:
        import_envi(hdr)
    assert (info.value.source, info.value.field) == (str(hdr), "wavelength_nm")


# --- the new readers' error paths, from the mutation run (docs/mutation.md) ---------------------


def _flip_in(path, name, offset=2):
    """Flip one bit of the first stored chunk of dataset `name` (under its Fletcher-32 checksum)."""
    import h5py

    with h5py.File(path) as h5:
        pos = h5[name].id.get_chunk_info(0).byte_offset + offset
    data = bytearray(Path(path).read_bytes())
    data[pos] ^= 0x04
    Path(path).write_bytes(bytes(data))


def test_cube_read_errors_for_each_malformed_part(tmp_path):
    import h5py

    p = tmp_path / "c.h5"

    def fresh():
        write_cube(p, _cube())
        return h5py.File(p, "r+")

    with fresh() as h5:
        del h5["x_mm"]
        h5.create_group("x_mm")
    _cube_error(p, "x_mm", r"^is a group, expected a dataset$")
    with fresh() as h5:
        del h5["masks"]
        h5["masks"] = np.zeros(3)
    _cube_error(p, "masks", r"^is a dataset, expected a group of bool masks$")
    with fresh() as h5:
        h5.attrs["provenance"] = "{not json"
    e = _cube_error(p, "provenance", r"^not valid JSON \(", fix=True)
    assert e.fix == "rewrite the attribute as a JSON object"
    with fresh() as h5:
        h5.attrs["provenance"] = "[1, 2]"
    _cube_error(p, "provenance", r"^is a JSON list, expected an object$")
    with fresh() as h5:
        del h5["y_mm"]
        h5["y_mm"] = 3.0
    _cube_error(p, "y_mm", r"^is a scalar, expected an array$")
    # every dataset is checksummed: a flipped bit in any of them is refused, naming it
    for name in ("reflectance", "x_mm", "masks/gap"):
        write_cube(p, _cube())
        _flip_in(p, name)
        e = _cube_error(p, name, r"^checksum mismatch", fix=True)
        assert e.fix.startswith("copy the file again")


def test_cube_attributes_are_checksummed_too(tmp_path):
    """The 1.10 format checksums the object headers that hold the provenance: a flipped bit in its
    text is refused, not read back as another value."""
    p = tmp_path / "c.h5"
    write_cube(p, _cube())
    data = bytearray(p.read_bytes())
    pos = bytes(data).find(b'"exact"')
    assert pos > 0
    data[pos + 1] ^= 0x01  # "exact" -> "dxact"
    p.write_bytes(bytes(data))
    with pytest.raises(CubeFormatError) as info:
        read_cube(p)
    assert info.value.source == str(p)


def test_damaged_structure_is_named_with_the_file(tmp_path, monkeypatch):
    from spectralgrasp.cube import cubefile, scanfile

    write_cube(tmp_path / "c.h5", _cube())
    write_scan(tmp_path / "s.h5", _scan())

    def broken(src):
        raise KeyError("unable to open object (bad object header)")

    monkeypatch.setattr(cubefile, "_read_cube", broken)  # h5py raises several types for structural damage
    e = _cube_error(tmp_path / "c.h5", "(file)", r"^damaged HDF5 structure \(KeyError: ", fix=True)
    assert e.fix == "copy the file again from its source, or reconstruct it again"
    monkeypatch.setattr(scanfile, "_read_scan", broken)
    with pytest.raises(ScanFormatError) as info:
        read_scan(tmp_path / "s.h5")
    e = info.value
    assert (e.source, e.field) == (str(tmp_path / "s.h5"), "(file)")
    assert e.problem.startswith("damaged HDF5 structure (KeyError: ")
    assert e.fix == "copy the file again from its source, or re-record the scan"


def test_cube_axes_are_numbers():
    c = _cube()
    Cube(c.reflectance, np.arange(10), np.arange(8), np.arange(450, 455), c.valid).validate()  # integers are fine
    with pytest.raises(CubeFormatError) as info:
        Cube(c.reflectance, np.array(list("abcdefghij")), c.y_mm, c.wavelength_nm, c.valid).validate()
    assert info.value.field == "x_mm"
