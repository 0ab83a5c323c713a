"""Malformed raw-scan files give a ScanFormatError that names the field (scanfile.read_scan)."""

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
    return RawScan(frames=rng.integers(100, 4000, (n, b, w), dtype=np.uint16),
                   motor_angle_rad=np.linspace(hi, lo, n), timestamp_s=np.linspace(0, 2, n),
                   wavelength_nm=np.linspace(400, 1000, b),
                   dark=np.full((2, b, w), 100, np.uint16), white=np.full((2, b, w), 3000, np.uint16), geometry=G)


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


@pytest.mark.parametrize("name, value, pattern", [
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
])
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
