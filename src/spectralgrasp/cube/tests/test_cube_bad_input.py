"""Bad input to every file the imager reads: raw scans, cubes, ENVI headers, calibration and target JSON.

Property: whatever the bytes, a reader returns a valid object or raises the project's own typed
error (a SpectralGraspError subclass); never another exception, never a silently different result.
"""

from __future__ import annotations

import atexit
import json
import math
import os
import shutil
import tempfile
from pathlib import Path

import h5py
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from spectralgrasp.cube.calibration import calibration_from_dict, load_calibration
from spectralgrasp.cube.cubefile import Cube, export_envi, import_envi, read_cube, write_cube
from spectralgrasp.cube.dots import parse_target
from spectralgrasp.cube.geometry import PLAUSIBLE_RANGES, PrismGeometry
from spectralgrasp.cube.scanfile import RawScan, read_scan, write_scan
from spectralgrasp.errors import CalibrationError, CubeFormatError, ScanFormatError, SpectralGraspError

# A few dozen examples per property in the fast suite; the slow one below flips 2000 single bits.
FUZZ = settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
G = PrismGeometry(width_px=16, optical_center_px=7.5, rows=20)


def _scan() -> RawScan:
    n, b, w = 20, 4, 16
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
        frame_id=np.arange(n),
        metadata={"camera": "test"},
    )


def _cube() -> Cube:
    rng = np.random.default_rng(1)
    h, w, b = 6, 5, 3
    valid = rng.random((h, w)) > 0.2
    refl = rng.random((h, w, b)).astype(np.float32)
    refl[~valid] = np.nan
    return Cube(
        refl,
        np.arange(w) * 0.5,
        np.arange(h) * 0.5,
        np.array([500.0, 600.0, 700.0]),
        valid,
        masks={"gap": ~valid},
        attrs={"source_scan": "s.h5"},
    )


_DIR = Path(tempfile.mkdtemp(prefix="sg-bad-input-"))  # module-wide: hypothesis examples share the two files
atexit.register(shutil.rmtree, _DIR, ignore_errors=True)
SCAN_FILE, CUBE_FILE = _DIR / "scan.h5", _DIR / "cube.h5"
write_scan(SCAN_FILE, _scan())
write_cube(CUBE_FILE, _cube())
SCAN_BYTES, CUBE_BYTES = SCAN_FILE.read_bytes(), CUBE_FILE.read_bytes()


def _same_scan(a: RawScan, b: RawScan) -> bool:
    arrays = ("frames", "motor_angle_rad", "timestamp_s", "wavelength_nm", "dark", "white", "frame_id")
    return (
        all(np.array_equal(getattr(a, f), getattr(b, f)) for f in arrays)
        and a.geometry == b.geometry
        and a.metadata == b.metadata
        and a.saturation_dn == b.saturation_dn
        and a.target == b.target
    )


def _same_cube(a: Cube, b: Cube) -> bool:
    arrays = ("x_mm", "y_mm", "wavelength_nm", "valid")
    return (
        all(np.array_equal(getattr(a, f), getattr(b, f)) for f in arrays)
        and np.array_equal(a.reflectance, b.reflectance, equal_nan=True)
        and a.attrs == b.attrs
        and a.masks.keys() == b.masks.keys()
        and all(np.array_equal(a.masks[k], b.masks[k]) for k in a.masks)
    )


def _flipped(data: bytes, flips: list[tuple[int, int]]) -> Path:
    buf = bytearray(data)
    for pos, bit in flips:
        buf[pos % len(buf)] ^= 1 << bit
    fd, name = tempfile.mkstemp(suffix=".h5", dir=_DIR)
    with os.fdopen(fd, "wb") as f:
        f.write(buf)
    return Path(name)


FLIPS = st.lists(st.tuples(st.integers(0, 10**6), st.integers(0, 7)), min_size=1, max_size=3)


# --- checksums -------------------------------------------------------------------------------------


def _first_chunk_offset(path: Path, name: str) -> int:
    with h5py.File(path) as h5:
        return h5[name].id.get_chunk_info(0).byte_offset


def test_a_scan_with_flipped_data_bytes_is_refused(tmp_path):
    bad = tmp_path / "bad.h5"
    data = bytearray(SCAN_BYTES)
    data[_first_chunk_offset(SCAN_FILE, "frames") + 5] ^= 0x10  # one bit of one pixel of frame 0
    bad.write_bytes(data)
    with pytest.raises(ScanFormatError, match="'frames': checksum mismatch.*copy the file again") as e:
        read_scan(bad)
    assert e.value.field == "frames"


def test_a_cube_with_flipped_data_bytes_is_refused(tmp_path):
    bad = tmp_path / "bad.h5"
    data = bytearray(CUBE_BYTES)
    data[_first_chunk_offset(CUBE_FILE, "reflectance") + 2] ^= 0x01
    bad.write_bytes(data)
    with pytest.raises(CubeFormatError, match="'reflectance': checksum mismatch"):
        read_cube(bad)


def _write_like_before(path: Path, obj, datasets: dict[str, np.ndarray], attrs: dict) -> None:
    """The format as written before checksums: HDF5 1.8 layout, no filters."""
    with h5py.File(path, "w") as h5:
        for k, v in datasets.items():
            h5.create_dataset(k, data=v)
        for k, v in attrs.items():
            h5.attrs[k] = v


def test_older_files_without_checksums_still_read(tmp_path):
    s = _scan()
    old = tmp_path / "old_scan.h5"
    _write_like_before(
        old,
        s,
        {
            n: getattr(s, n)
            for n in ("frames", "motor_angle_rad", "timestamp_s", "wavelength_nm", "dark", "white", "frame_id")
        },
        {**s.geometry.to_dict(), "saturation_dn": 4095, "metadata": json.dumps(s.metadata)},
    )
    with h5py.File(old) as h5:
        assert h5["frames"].fletcher32 is False
    assert _same_scan(read_scan(old), s)
    c = _cube()
    old_cube = tmp_path / "old_cube.h5"
    _write_like_before(
        old_cube,
        c,
        {
            "reflectance": c.reflectance,
            "x_mm": c.x_mm,
            "y_mm": c.y_mm,
            "wavelength_nm": c.wavelength_nm,
            "valid": c.valid,
            "masks/gap": c.masks["gap"],
        },
        {"provenance": json.dumps(c.attrs)},
    )
    assert _same_cube(read_cube(old_cube), c)
    with h5py.File(SCAN_FILE) as h5:  # and new files do carry them
        assert all(h5[n].fletcher32 for n in h5)


@FUZZ
@given(FLIPS)
def test_any_bit_flip_in_a_scan_is_refused_or_harmless(flips):
    path = _flipped(SCAN_BYTES, flips)
    try:
        scan = read_scan(path)
    except ScanFormatError:
        return
    finally:
        path.unlink()
    assert _same_scan(scan, _scan())  # the flip fell in unused bytes: nothing changed


@FUZZ
@given(FLIPS)
def test_any_bit_flip_in_a_cube_is_refused_or_harmless(flips):
    path = _flipped(CUBE_BYTES, flips)
    try:
        cube = read_cube(path)
    except CubeFormatError:
        return
    finally:
        path.unlink()
    assert _same_cube(cube, _cube())


@pytest.mark.slow
@settings(max_examples=1000, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.integers(0, 10**6), st.integers(0, 7))
def test_every_single_bit_flip_is_refused_or_harmless_at_length(pos, bit):
    for data, reader, err, same, ref in (
        (SCAN_BYTES, read_scan, ScanFormatError, _same_scan, _scan()),
        (CUBE_BYTES, read_cube, CubeFormatError, _same_cube, _cube()),
    ):
        path = _flipped(data, [(pos, bit)])
        try:
            obj = reader(path)
        except err:
            continue
        finally:
            path.unlink()
        assert same(obj, ref)


@FUZZ
@given(st.binary(max_size=2048))
def test_arbitrary_bytes_are_not_a_scan_or_a_cube(data):
    path = _flipped(data or b"\0", [])
    try:
        for reader, err in ((read_scan, ScanFormatError), (read_cube, CubeFormatError)):
            with pytest.raises(err):
                reader(path)
    finally:
        path.unlink()


# --- attributes and datasets -----------------------------------------------------------------------

ATTR_VALUES = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(-(2**63), 2**63 - 1),
    st.booleans(),
    st.text(st.characters(exclude_characters="\0", exclude_categories=["Cs"]), max_size=20),  # HDF5 text is UTF-8
    st.binary(max_size=20).map(lambda b: b.replace(b"\0", b"")),
    st.lists(st.floats(allow_nan=False, width=32), min_size=0, max_size=4).map(np.array),
)


@FUZZ
@given(
    st.sampled_from(sorted(PLAUSIBLE_RANGES) + ["optical_center_px", "saturation_dn", "metadata", "target"]),
    ATTR_VALUES,
)
def test_any_attribute_value_reads_valid_or_is_a_scan_format_error(name, value):
    path = _flipped(SCAN_BYTES, [])
    try:
        with h5py.File(path, "r+") as h5:
            h5.attrs[name] = value
        try:
            scan = read_scan(path)
        except ScanFormatError:
            return
        for field, (lo, hi, _) in PLAUSIBLE_RANGES.items():
            assert lo <= getattr(scan.geometry, field) <= hi
    finally:
        path.unlink()


@pytest.mark.parametrize(
    "name, value, shown",
    [
        ("working_height_mm", 1e12, "1000000000000.0 mm is not physically plausible (plausible: 10 .. 10000 mm)"),
        ("nadir_pixel_mm", 1e-9, "plausible: 0.0001 .. 100 mm"),
        ("facets", 1000, "plausible: 3 .. 64"),
        ("theta_offset_rad", 3.0, "plausible: -0.5 .. 0.5 rad"),
        ("camera_distance_mm", float("nan"), "nan mm is not physically plausible"),
    ],
)
def test_physically_impossible_rig_attributes_are_refused_with_the_range(tmp_path, name, value, shown):
    path = tmp_path / "s.h5"
    path.write_bytes(SCAN_BYTES)
    with h5py.File(path, "r+") as h5:
        h5.attrs[name] = value
    with pytest.raises(ScanFormatError, match=f"'{name}': .*" + shown.replace("(", r"\(").replace(")", r"\)")):
        read_scan(path)


DATASET_VALUES = st.one_of(
    st.integers(0, 3)
    .flatmap(lambda nd: st.tuples(*[st.integers(0, 5)] * nd))
    .flatmap(
        lambda shape: st.sampled_from([np.uint16, np.float64, np.int8, np.bool_, np.float32]).map(
            lambda dt: np.zeros(shape, dtype=dt)
        )
    ),
    st.floats(),
    st.text(max_size=5).map(lambda t: np.bytes_(t.encode())),
)


@FUZZ
@given(
    st.sampled_from(
        [
            "frames",
            "motor_angle_rad",
            "timestamp_s",
            "wavelength_nm",
            "dark",
            "white",
            "frame_id",
            "white_motor_angle_rad",
            "white_reflectance",
        ]
    ),
    DATASET_VALUES,
)
def test_any_dataset_replaced_reads_valid_or_is_a_scan_format_error(name, value):
    path = _flipped(SCAN_BYTES, [])
    try:
        with h5py.File(path, "r+") as h5:
            if name in h5:
                del h5[name]
            h5.create_dataset(name, data=value)
        try:
            read_scan(path)
        except ScanFormatError:
            pass
    finally:
        path.unlink()


@FUZZ
@given(
    st.sampled_from(["reflectance", "x_mm", "y_mm", "wavelength_nm", "valid", "masks/gap", "masks"]),
    # no lone surrogates ("Cs"): HDF5 stores UTF-8, so no file can hold them (h5py refuses to write one)
    DATASET_VALUES,
    st.text(st.characters(exclude_characters="\0", exclude_categories=["Cs"]), max_size=30),
)
def test_any_cube_dataset_or_provenance_reads_valid_or_is_a_cube_format_error(name, value, provenance):
    path = _flipped(CUBE_BYTES, [])
    try:
        with h5py.File(path, "r+") as h5:
            if name in h5:
                del h5[name]
            h5.create_dataset(name, data=value)
            h5.attrs["provenance"] = provenance
        try:
            read_cube(path)
        except CubeFormatError:
            pass
    finally:
        path.unlink()


# --- ENVI headers ----------------------------------------------------------------------------------

ENVI_TEXT = st.text(st.characters(codec="ascii", exclude_categories=["Cs"]), max_size=300)


@FUZZ
@given(
    st.lists(
        st.tuples(
            st.sampled_from(
                [
                    "samples",
                    "lines",
                    "bands",
                    "data type",
                    "interleave",
                    "byte order",
                    "header offset",
                    "wavelength",
                    "map info",
                    "file type",
                ]
            ),
            ENVI_TEXT.filter(lambda t: "\n" not in t and "=" not in t),
        ),
        max_size=8,
    ),
    ENVI_TEXT,
)
def test_any_envi_header_reads_valid_or_is_a_typed_error(lines, tail):
    from spectralgrasp.datasets.loaders import load_envi

    d = Path(tempfile.mkdtemp(dir=_DIR))
    hdr = d / "c.hdr"
    hdr.write_text("ENVI\n" + "".join(f"{k} = {v}\n" for k, v in lines) + tail)
    (d / "c.img").write_bytes(np.arange(64, dtype=np.float32).tobytes())
    for read in (import_envi, lambda p: load_envi(p, labels=np.zeros((2, 2), np.int64))):
        try:
            read(hdr)
        except SpectralGraspError:
            pass


@FUZZ
@given(
    st.sampled_from(
        [
            "samples",
            "lines",
            "bands",
            "data type",
            "interleave",
            "header offset",
            "byte order",
            "wavelength",
            "map info",
        ]
    ),
    ENVI_TEXT.filter(lambda t: "\n" not in t),
)
def test_any_value_in_an_exported_envi_header_reads_valid_or_is_a_typed_error(key, value):
    from spectralgrasp.datasets.loaders import load_envi

    d = Path(tempfile.mkdtemp(dir=_DIR))
    hdr, _ = export_envi(_cube(), d / "c.hdr")
    lines = [ln if not ln.startswith(key + " ") else f"{key} = {value}" for ln in hdr.read_text().splitlines()]
    hdr.write_text("\n".join(lines) + "\n")
    for read in (import_envi, lambda p: load_envi(p, labels=np.zeros((6, 5), np.int64))):
        try:
            read(hdr)
        except SpectralGraspError:
            pass


@pytest.mark.parametrize("key", ["samples", "lines", "bands"])
def test_an_envi_header_with_an_empty_axis_is_a_typed_error_naming_it(key, tmp_path):
    """Found by the fuzz test above with --hypothesis-seed=0: Spectral Python raised a bare ValueError."""
    from spectralgrasp.datasets.loaders import load_envi

    hdr, _ = export_envi(_cube(), tmp_path / "c.hdr")
    hdr.write_text(
        "\n".join(ln if not ln.startswith(key + " ") else f"{key} = 0" for ln in hdr.read_text().splitlines()) + "\n"
    )
    for read in (import_envi, lambda p: load_envi(p, labels=np.zeros((6, 5), np.int64))):
        with pytest.raises(CubeFormatError, match=key):
            read(hdr)


# --- calibration and target JSON -------------------------------------------------------------------

JSON = st.recursive(
    st.none() | st.booleans() | st.integers(-(10**6), 10**6) | st.floats() | st.text(max_size=8),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=8), inner, max_size=4),
    max_leaves=12,
)


def _calibration_doc() -> dict:
    return {
        "format": "spectralgrasp.geometry_calibration",
        "format_version": 1,
        "model_name": "exact",
        "geometry": G.to_dict(),
        "nominal_geometry": G.to_dict(),
        "target": {
            "kind": "dot_grid",
            "rows": 3,
            "cols": 3,
            "pitch_mm": 10.0,
            "dot_diameter_mm": 4.0,
            "center_mm": [0.0, 0.0],
        },
        "fit": {
            "parameters": ["working_height_mm"],
            "priors_sigma": {},
            "uncertainty": {},
            "rms_residual_px": 0.1,
            "rms_residual_mm": 0.05,
            "max_residual_px": 0.3,
            "n_points": 9,
            "n_detected": 9,
            "n_rejected": 0,
            "grid_pixel_mm": [0.5, 0.5],
            "residual_px_percentiles": {},
        },
        "points": [[0, 0, 0, 0, 0, 0]],
    }


def _paths(doc, prefix=()):
    yield prefix
    if isinstance(doc, dict):
        for k, v in doc.items():
            yield from _paths(v, prefix + (k,))


CAL_PATHS = list(_paths(_calibration_doc()))[1:]


@FUZZ
@given(st.sampled_from(CAL_PATHS), JSON)
def test_any_value_anywhere_in_a_calibration_loads_valid_or_is_a_calibration_error(path, value):
    doc = _calibration_doc()
    node = doc
    for k in path[:-1]:
        node = node[k]
    node[path[-1]] = value
    try:
        cal = calibration_from_dict(json.loads(json.dumps(doc, allow_nan=True)))
    except CalibrationError:
        return
    for field, (lo, hi, _) in PLAUSIBLE_RANGES.items():
        assert lo <= getattr(cal.geometry, field) <= hi


@FUZZ
@given(JSON)
def test_any_json_document_is_a_calibration_or_a_calibration_error(doc):
    try:
        calibration_from_dict(doc)
    except CalibrationError:
        pass
    try:
        parse_target(doc)
    except CalibrationError:
        pass


@FUZZ
@given(st.sampled_from(["rows", "cols", "pitch_mm", "dot_diameter_mm", "center_mm", "kind"]), JSON)
def test_any_value_in_a_target_parses_or_is_a_calibration_error(key, value):
    doc = _calibration_doc()["target"]
    doc[key] = value
    try:
        t = parse_target(doc)
    except CalibrationError:
        return
    assert t.rows >= 1 and t.cols >= 1 and math.isfinite(t.pitch_mm)


@FUZZ
@given(st.binary(max_size=200))
def test_a_calibration_file_of_any_bytes_loads_or_is_a_calibration_error(data):
    path = _flipped(data, [])
    try:
        load_calibration(path)
    except CalibrationError:
        pass
    finally:
        path.unlink()


def test_a_calibration_with_an_impossible_height_says_the_range():
    doc = _calibration_doc()
    doc["geometry"]["working_height_mm"] = 1e12
    with pytest.raises(CalibrationError, match="working_height_mm.*plausible: 10 .. 10000 mm"):
        calibration_from_dict(doc)
