"""Malformed raw-scan files give a ScanFormatError that names the field (scanfile.read_scan)."""

import re

import h5py
import numpy as np
import pytest

from spectralgrasp.cube.geometry import PrismGeometry
from spectralgrasp.cube.scanfile import RawScan, read_scan, write_scan
from spectralgrasp.errors import ScanFormatError

G = PrismGeometry(width_px=16, rows=20)


def _scan(n=20, b=4, w=16) -> RawScan:
    lo, hi = G.theta_range_rad
    rng = np.random.default_rng(0)
    return RawScan(
        frames=rng.integers(100, 4000, (n, b, w), dtype=np.uint16),
        motor_angle_rad=np.linspace(hi, lo, n),
        timestamp_s=np.linspace(0, 2, n),
        wavelength_nm=np.linspace(400, 1000, b),
        dark=np.full((2, b, w), 100, np.uint16),
        white=np.full((2, b, w), 3000, np.uint16),
        geometry=G,
    )


@pytest.fixture
def good(tmp_path):
    p = tmp_path / "scan.h5"
    write_scan(p, _scan())
    return p


def _edit(path, name, value=None, delete=False, attr=False):
    with h5py.File(path, "r+") as h5:
        if attr:
            if delete:
                del h5.attrs[name]
            else:
                h5.attrs[name] = value
            return
        del h5[name]
        if not delete:
            h5.create_dataset(name, data=value)


def test_good_file_reads(good):
    assert read_scan(good).n_frames == 20


def _error(path, field, problem, fix=True) -> ScanFormatError:
    """read_scan(path) raises a ScanFormatError that names the file, the field exactly, the
    problem (regex) and, where the reader gives one, the fix (errors.py's promise)."""
    with pytest.raises(ScanFormatError) as info:
        read_scan(path)
    e = info.value
    assert e.source == str(path) and e.field == field, (e.source, e.field)
    assert re.search(problem, e.problem), e.problem
    assert bool(e.fix) == fix, e.fix
    assert str(path) in str(e) and f"'{field}'" in str(e)
    return e


def test_optional_attributes_take_their_documented_defaults(good):
    """width_px from the frames, saturation_dn 4095 (12 bit), metadata {} and target None when
    the file does not have them; the geometry comes back as plain Python numbers."""
    for name in ("width_px", "saturation_dn", "metadata"):
        _edit(good, name, delete=True, attr=True)
    s = read_scan(good)
    assert s.geometry.width_px == 16 and s.saturation_dn == 4095 and s.metadata == {} and s.target is None
    assert type(s.geometry.working_height_mm) is float and type(s.geometry.facets) is int
    assert type(s.saturation_dn) is int


def test_every_read_error_names_the_file_the_field_and_the_fix(good, tmp_path):
    e = _error(good.with_name("empty.h5"), "(file)", "does not exist", fix=False)
    (tmp_path / "empty.h5").write_bytes(b"")
    e = _error(tmp_path / "empty.h5", "(file)", "is empty")
    assert e.fix == "re-record the scan"
    _edit(good, "white", delete=True)
    e = _error(good, "white", "^dataset missing$")
    assert "frames, motor_angle_rad, timestamp_s, wavelength_nm, dark, white" in e.fix
    write_scan(good, _scan())
    _edit(good, "dark", delete=True)
    with h5py.File(good, "r+") as h5:
        h5.create_group("dark")
    _error(good, "dark", "is a group, expected a dataset", fix=False)
    write_scan(good, _scan())
    _edit(good, "frames", np.zeros((20, 16), np.uint16))
    _error(good, "frames", r"expected 3-D .*got shape \(20, 16\)", fix=False)
    write_scan(good, _scan())
    _edit(good, "nadir_pixel_mm", delete=True, attr=True)
    e = _error(good, "nadir_pixel_mm", "^geometry attribute missing$")
    assert "facets, circumradius_mm, working_height_mm, nadir_pixel_mm, optical_center_px" in e.fix
    write_scan(good, _scan())
    _edit(good, "working_height_mm", -5.0, attr=True)
    _error(good, "geometry attributes", "working_height_mm must be a positive", fix=False)
    write_scan(good, _scan())
    _edit(good, "target", "{not json", attr=True)
    _error(good, "target", "^not valid JSON", fix=False)
    write_scan(good, _scan())
    _edit(good, "metadata", "{not json", attr=True)
    e = _error(good, "metadata", "^not valid JSON")
    assert "JSON object" in e.fix
    write_scan(good, _scan())
    _edit(good, "saturation_dn", "lots", attr=True)
    e = _error(good, "saturation_dn", r"not an integer \('lots'\)")
    assert "4095" in e.fix


def test_empty_and_missing_and_garbage_files(tmp_path):
    (tmp_path / "empty.h5").write_bytes(b"")
    with pytest.raises(ScanFormatError, match="empty"):
        read_scan(tmp_path / "empty.h5")
    with pytest.raises(ScanFormatError, match="does not exist"):
        read_scan(tmp_path / "nope.h5")
    (tmp_path / "junk.h5").write_bytes(b"not an hdf5 file at all" * 10)
    with pytest.raises(ScanFormatError, match="HDF5"):
        read_scan(tmp_path / "junk.h5")


@pytest.mark.parametrize("name", ["frames", "motor_angle_rad", "timestamp_s", "wavelength_nm", "dark", "white"])
def test_missing_dataset_is_named(good, name):
    _edit(good, name, delete=True)
    with pytest.raises(ScanFormatError, match=f"'{name}'.*missing"):
        read_scan(good)


@pytest.mark.parametrize(
    "name, value, pattern",
    [
        ("frames", np.zeros((20, 16), np.uint16), "frames.*3-D"),
        ("frames", np.zeros((20, 4, 16), np.float32), "frames.*uint16"),
        ("frames", np.zeros((20, 4, 12), np.uint16), "dark.*expected shape .n_refs, 4, 12"),  # refs no longer fit
        ("motor_angle_rad", np.linspace(0.7, 0.2, 19), "motor_angle_rad.*shape"),
        ("motor_angle_rad", np.arange(20, dtype=np.int64), "motor_angle_rad.*float"),
        ("timestamp_s", np.zeros((20, 2)), "timestamp_s.*shape"),
        ("wavelength_nm", np.linspace(400, 1000, 5), "wavelength_nm.*shape"),
        ("wavelength_nm", np.linspace(1000, 400, 4), "wavelength_nm.*increasing"),
        ("dark", np.zeros((2, 4, 15), np.uint16), "dark.*shape"),
        ("white", np.zeros((2, 4, 16), np.float64), "white.*uint16"),
        ("white", np.zeros((0, 4, 16), np.uint16), "white.*no reference"),
    ],
)
def test_wrong_shapes_and_dtypes_are_named(good, name, value, pattern):
    _edit(good, name, value)
    with pytest.raises(ScanFormatError, match=pattern):
        read_scan(good)


def test_nan_angles_are_named(good):
    a = np.linspace(*G.theta_range_rad[::-1], 20)
    a[7] = np.nan
    _edit(good, "motor_angle_rad", a)
    with pytest.raises(ScanFormatError, match="motor_angle_rad.*non-finite.*frame 7"):
        read_scan(good)


def test_angles_outside_the_facet_are_named(good):
    a = np.linspace(*G.theta_range_rad[::-1], 20)
    a[3] = 1.2  # beyond pi/4 + 1 deg
    _edit(good, "motor_angle_rad", a)
    with pytest.raises(ScanFormatError, match="motor_angle_rad.*outside.*frame 3"):
        read_scan(good)
    _edit(good, "motor_angle_rad", np.degrees(a))  # degrees
    with pytest.raises(ScanFormatError, match="degrees"):
        read_scan(good)


def test_missing_geometry_attribute_is_named(good):
    _edit(good, "working_height_mm", delete=True, attr=True)
    with pytest.raises(ScanFormatError, match="working_height_mm"):
        read_scan(good)


def test_bad_geometry_value_is_named(good):
    _edit(good, "working_height_mm", -5.0, attr=True)
    with pytest.raises(ScanFormatError, match="working_height_mm"):
        read_scan(good)


def test_bad_target_json_is_named(good):
    _edit(good, "target", "{not json", attr=True)
    with pytest.raises(ScanFormatError, match="target"):
        read_scan(good)


def test_a_single_frame_is_not_a_sweep(good):
    _edit(good, "frames", np.zeros((1, 4, 16), np.uint16))
    _edit(good, "motor_angle_rad", np.array([0.5]))
    _edit(good, "timestamp_s", np.array([0.0]))
    with pytest.raises(ScanFormatError, match="frames.*at least 2"):
        read_scan(good)


def test_group_instead_of_dataset(good):
    with h5py.File(good, "r+") as h5:
        del h5["dark"]
        h5.create_group("dark")
    with pytest.raises(ScanFormatError, match="'dark'.*group"):
        read_scan(good)


def test_unknown_geometry_attribute_is_ignored_but_known_ones_kept(good):
    _edit(good, "theta_offset_rad", 0.001, attr=True)
    _edit(good, "lens_serial_number", "ABC-123", attr=True)  # not a geometry field: ignored
    scan = read_scan(good)
    assert scan.geometry.theta_offset_rad == pytest.approx(0.001)
    assert not hasattr(scan.geometry, "lens_serial_number")


def test_bad_metadata_json_is_named(good):
    _edit(good, "metadata", "{not json", attr=True)
    with pytest.raises(ScanFormatError, match="metadata"):
        read_scan(good)


def test_bad_saturation_attribute_is_named(good):
    _edit(good, "saturation_dn", "lots", attr=True)
    with pytest.raises(ScanFormatError, match="saturation_dn"):
        read_scan(good)


def test_a_validation_error_read_from_a_file_names_the_file(good):
    _edit(good, "wavelength_nm", np.linspace(1000, 400, 4))
    _error(good, "wavelength_nm", "strictly increasing", fix=False)


# --- RawScan.validate: each rule, at its boundary ---------------------------------------------


def _invalid(scan, field, problem, fix=None):
    with pytest.raises(ScanFormatError) as info:
        scan.validate()
    e = info.value
    assert (e.source, e.field) == ("raw scan", field)  # the default source names the object
    assert re.search(problem, e.problem), e.problem
    if fix is not None:
        assert re.search(fix, e.fix), e.fix
    else:
        assert e.fix == ""


def test_validate_accepts_the_smallest_valid_scan():
    """2 frames, 1 band, 1 pixel, 1 reference frame each: the minimum the rules allow."""
    g = PrismGeometry(width_px=1, rows=20)
    lo, hi = g.theta_range_rad
    RawScan(
        np.zeros((2, 1, 1), np.uint16),
        np.array([hi, lo]),
        np.array([0.0, 1.0]),
        np.array([500.0]),
        np.zeros((1, 1, 1), np.uint16),
        np.ones((1, 1, 1), np.uint16),
        geometry=g,
    ).validate()
    s = _scan()
    s.wavelength_nm = 400 + 0.5 * np.arange(4)  # bands 0.5 nm apart are fine
    s.validate()


def test_validate_names_each_broken_rule():
    def broken(**kw):
        s = _scan()
        for k, v in kw.items():
            setattr(s, k, v)
        return s

    _invalid(broken(frames=np.zeros((20, 16), np.uint16)), "frames", r"3-D .*got shape \(20, 16\)")
    _invalid(broken(frames=np.zeros((20, 4, 16), np.int32)), "frames", "uint16, got int32", fix="uint16")
    s = broken(frames=np.zeros((1, 4, 16), np.uint16), motor_angle_rad=np.array([0.5]), timestamp_s=np.zeros(1))
    _invalid(s, "frames", "at least 2 frames, got 1")
    _invalid(broken(frames=np.zeros((20, 0, 16), np.uint16)), "frames", r"empty frame shape")
    _invalid(broken(timestamp_s=np.zeros(19)), "timestamp_s", r"shape \(20,\)")
    _invalid(broken(timestamp_s=np.arange(20)), "timestamp_s", "float64, got int64")
    a = np.linspace(*G.theta_range_rad[::-1], 20)
    a[4] = np.inf
    _invalid(broken(motor_angle_rad=a), "motor_angle_rad", "1 non-finite values .first at frame 4", fix="re-read")
    _invalid(broken(wavelength_nm=np.linspace(400, 1000, 5)), "wavelength_nm", r"shape \(4,\)")
    _invalid(broken(wavelength_nm=np.array([400.0, 500.0, 500.0, 600.0])), "wavelength_nm", "strictly increasing")
    _invalid(broken(dark=np.zeros((2, 4, 15), np.uint16)), "dark", r"shape \(n_refs, 4, 16\), got \(2, 4, 15\)")
    _invalid(broken(white=np.zeros((0, 4, 16), np.uint16)), "white", "no reference frames", fix="record white")
    _invalid(broken(dark=np.zeros((2, 4, 16), np.int16)), "dark", "uint16")
    _invalid(broken(white_motor_angle_rad=np.linspace(0.7, 0.2, 3)), "white_motor_angle_rad", "expected 2 finite")
    _invalid(broken(white_motor_angle_rad=np.array([0.5, np.nan])), "white_motor_angle_rad", "expected 2 finite")
    for wr in (
        np.full(3, 0.9),
        np.array([0.9, np.nan, 0.9, 0.9]),
        np.array([0.9, 0.0, 0.9, 0.9]),
        np.array([0.9, -0.1, 0.9, 0.9]),
    ):
        _invalid(broken(white_reflectance=wr), "white_reflectance", "expected 4 positive finite")
    _invalid(broken(frame_id=np.arange(19)), "frame_id", "expected 20 integers")
    _invalid(broken(frame_id=np.arange(20.0)), "frame_id", "expected 20 integers")
    _invalid(broken(saturation_dn=0), "saturation_dn", "1..65535")
    _invalid(
        broken(geometry=PrismGeometry(width_px=17, rows=20)), "width_px", "17 pixels but frames have 16", fix="width_px"
    )


def test_write_scan_refuses_an_invalid_scan_naming_itself(tmp_path):
    s = _scan()
    s.timestamp_s = np.zeros(19)
    with pytest.raises(ScanFormatError) as info:
        write_scan(tmp_path / "s.h5", s)
    assert (info.value.source, info.value.field) == ("write_scan", "timestamp_s")


def test_angle_range_follows_the_encoder_offset():
    """Reported angles are true minus the encoder offset: a sweep reported with an offset of
    +3 deg is accepted where it lies, shifted down by 3 deg, and refused 3 deg up; angles exactly
    on the 1-degree margin are accepted."""
    import math

    from spectralgrasp.cube.scanfile import ANGLE_RANGE_MARGIN_RAD

    off = math.radians(3.0)
    g = PrismGeometry(width_px=16, rows=20, theta_offset_rad=off)
    lo, hi = g.theta_range_rad
    s = _scan()
    s.geometry = g
    s.motor_angle_rad = np.linspace(hi, lo, 20) - off
    s.validate()
    s.motor_angle_rad[[0, -1]] = hi + ANGLE_RANGE_MARGIN_RAD - off, lo - ANGLE_RANGE_MARGIN_RAD - off
    s.validate()
    s.motor_angle_rad = np.linspace(hi, lo, 20) + off
    _invalid(s, "motor_angle_rad", "outside one facet sweep", fix="radians")
    s.motor_angle_rad = np.linspace(hi, lo, 20) - 3 * off
    _invalid(s, "motor_angle_rad", "outside one facet sweep", fix="radians")


def test_the_writer_marks_the_format_and_chunks_one_frame_at_a_time(tmp_path):
    """The file says what it is (format name and version, README), frames are chunked one frame
    per chunk (a reader streams frames without decompressing others), compression is what was
    asked, and metadata values JSON cannot hold are written as text."""
    from pathlib import Path

    s = _scan()
    s.metadata = {"camera": "sim", "exposure_s": np.float32(0.5), "dir": Path("/data")}
    write_scan(tmp_path / "a.h5", s)
    write_scan(tmp_path / "b.h5", s, compression="gzip")
    with h5py.File(tmp_path / "a.h5") as a, h5py.File(tmp_path / "b.h5") as b:
        assert a.attrs["format"] == "spectralgrasp.raw_scan" and a.attrs["format_version"] == 1
        assert a["frames"].chunks == (1, 4, 16) and a["frames"].compression is None
        assert b["frames"].chunks == (1, 4, 16) and b["frames"].compression == "gzip"
    assert read_scan(tmp_path / "b.h5").metadata == {"camera": "sim", "exposure_s": "0.5", "dir": "/data"}


def test_saturation_ceiling_is_a_uint16_value():
    """The DN ceiling is in 1..65535 (the message's range), both ends included."""
    for ok in (1, 4095, 65535):
        s = _scan()
        s.saturation_dn = ok
        s.validate()
    for bad in (0, 65536):
        s = _scan()
        s.saturation_dn = bad
        _invalid(s, "saturation_dn", r"must be in 1\.\.65535")


# --- the new reader's checks, from the mutation run (docs/mutation.md) --------------------------


def _flip_in(path, name, offset=2):
    """Flip one bit of the first stored chunk of dataset `name` (under its Fletcher-32 checksum)."""
    with h5py.File(path) as h5:
        pos = h5[name].id.get_chunk_info(0).byte_offset + offset
    data = bytearray(path.read_bytes())
    data[pos] ^= 0x04
    path.write_bytes(bytes(data))


def test_every_dataset_of_a_scan_is_checksummed(tmp_path):
    p = tmp_path / "s.h5"
    s = _scan()
    s.white_reflectance = np.full(4, 0.98)
    for name in ("frames", "dark", "white_reflectance"):
        write_scan(p, s)
        _flip_in(p, name)
        e = _error(p, name, r"^checksum mismatch")
        assert e.fix.startswith("copy the file again")


def test_scan_attributes_are_checksummed_too(tmp_path):
    p = tmp_path / "s.h5"
    s = _scan()
    s.metadata = {"operator": "xyzzy"}
    write_scan(p, s)
    data = bytearray(p.read_bytes())
    pos = bytes(data).find(b"xyzzy")
    assert pos > 0
    data[pos] ^= 0x01
    p.write_bytes(bytes(data))
    with pytest.raises(ScanFormatError) as info:
        read_scan(p)
    assert info.value.source == str(p)


def test_implausible_rig_geometry_is_refused_with_the_fix(good):
    _edit(good, "circumradius_mm", 1e7, attr=True)
    e = _error(good, "circumradius_mm", r"not physically plausible")
    assert e.fix.startswith("check the attribute's units (mm, rad) against the rig")
    assert "damaged file or a typo" in e.fix


def test_text_wavelengths_are_refused(good):
    _edit(good, "wavelength_nm", np.array([b"a", b"b", b"c", b"d"]))
    _error(good, "wavelength_nm", r"one number per spectral row", fix=False)
