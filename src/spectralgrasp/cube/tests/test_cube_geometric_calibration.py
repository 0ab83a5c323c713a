"""Geometric calibration from a dot-grid scan rendered by an independent ray trace."""

import dataclasses
import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest

from spectralgrasp.cube.calibration import (
    CalibrationOptions,
    GeometryCalibration,
    calibrate_geometry,
    detect_raw_dots,
    load_calibration,
)
from spectralgrasp.cube.dots import parse_target
from spectralgrasp.cube.geometry import ExactModel, PrismGeometry
from spectralgrasp.errors import CalibrationError

sys.path.insert(0, str(Path(__file__).parent))
from _prism_synth import dot_grid_reflectance, make_scan  # noqa: E402

W = 96
NOMINAL = PrismGeometry(width_px=W, rows=160, nadir_pixel_mm=0.6067 * 512 / W, optical_center_px=(W - 1) / 2)
# An as-built rig: the errors the calibration has to find (magnitudes like sim/rig.py's defaults).
TRUE = dataclasses.replace(
    NOMINAL,
    working_height_mm=349.5,
    theta_offset_rad=math.radians(0.12),
    optical_center_px=NOMINAL.optical_center_px + 1.4 * W / 512,
    nadir_pixel_mm=NOMINAL.nadir_pixel_mm * 1.005,
    camera_axis_height_mm=NOMINAL.camera_axis_height_mm + 0.3,
    radial_k1=-0.08,
)
TARGET = {"kind": "dot_grid", "rows": 15, "cols": 9, "pitch_mm": 32.0, "dot_diameter_mm": 12.0, "center_mm": [0.0, 0.0]}


@pytest.fixture(scope="module")
def cal_scan():
    return make_scan(dot_grid_reflectance(TARGET), TRUE, NOMINAL, n_bands=3, noise_dn=8.0, target=TARGET)


@pytest.fixture(scope="module")
def cal(cal_scan):
    return calibrate_geometry(cal_scan)


def _errors_mm(geometry, scan, target):
    """Position error of each dot of `scan`, located with `geometry`'s model (no refit)."""
    t = parse_target(target)
    dots = detect_raw_dots(scan, t)
    m = ExactModel(geometry)
    x, y = m.x_mm(dots.u_px, dots.theta_rad), m.y_mm(dots.theta_rad)
    node, dist = t.nearest_dot(x, y)
    return dist[node >= 0]


def test_fit_recovers_the_identifiable_parameters(cal):
    g = cal.geometry
    assert cal.n_points >= 100 and cal.rms_residual_px < 0.1 and cal.max_residual_px < 0.4
    assert g.optical_center_px == pytest.approx(TRUE.optical_center_px, abs=0.05)
    assert g.nadir_pixel_mm == pytest.approx(TRUE.nadir_pixel_mm, rel=1e-3)
    assert g.radial_k1 == pytest.approx(TRUE.radial_k1, abs=0.01)
    assert g.working_height_mm == pytest.approx(TRUE.working_height_mm, abs=1.0)
    assert set(cal.uncertainty) == set(cal.parameters)


def test_calibrated_model_is_accurate_on_a_held_out_scan(cal):
    moved = dict(TARGET, center_mm=[11.0, -13.0], rows=13, cols=7)
    scan = make_scan(dot_grid_reflectance(moved), TRUE, NOMINAL, n_bands=3, noise_dn=8.0, seed=5)
    e_cal = _errors_mm(cal.geometry, scan, moved)
    e_nom = _errors_mm(NOMINAL, scan, moved)
    px = NOMINAL.nadir_pixel_mm
    assert e_cal.size >= 60
    assert np.sqrt(np.mean(e_cal**2)) < 0.1 * px
    assert np.sqrt(np.mean(e_nom**2)) > 10 * np.sqrt(np.mean(e_cal**2))


def test_calibration_json_round_trip(cal, tmp_path):
    p = tmp_path / "cal.json"
    cal.save(p)
    back = load_calibration(p)
    assert back.geometry == cal.geometry
    assert back.target == parse_target(TARGET).to_dict()
    assert back.rms_residual_px == pytest.approx(cal.rms_residual_px)
    assert back.n_points == cal.n_points and back.parameters == cal.parameters
    np.testing.assert_allclose(back.points, cal.points)
    m = back.model()
    assert isinstance(m, ExactModel) and m.geometry == cal.geometry
    assert [f.name for f in tmp_path.iterdir()] == ["cal.json"]  # atomic: no temporary left


@pytest.mark.parametrize(
    "edit, pattern",
    [
        (lambda d: d.update(extra=1), "unknown key.*extra"),
        (lambda d: d.pop("geometry"), "'geometry' missing"),
        (lambda d: d.update(format="something"), "'format'"),
        (lambda d: d.update(format_version=99), "format_version"),
        (lambda d: d.update(model_name="poly"), "model_name"),
        (lambda d: d["geometry"].update(focal_mm=8.0), "geometry.*unknown.*focal_mm"),
        (lambda d: d["geometry"].update(working_height_mm=-3.0), "geometry.*working_height_mm"),
        (lambda d: d["fit"].update(rms_residual_px="low"), "fit.rms_residual_px"),
        (lambda d: d.update(target={"kind": "checkerboard"}), "target.*kind.*checkerboard"),
        (lambda d: d.update(target={"kind": "dot_grid", "rows": 3}), "target.*'cols' missing"),
        (lambda d: d.update(points=[[1, 2, 3]]), "points"),
    ],
)
def test_malformed_calibration_files(cal, tmp_path, edit, pattern):
    d = cal.to_dict()
    edit(d)
    p = tmp_path / "bad.json"
    p.write_text(json.dumps(d))
    with pytest.raises(CalibrationError, match=pattern):
        load_calibration(p)


def test_unreadable_calibration_files(tmp_path):
    (tmp_path / "a.json").write_text("{not json")
    with pytest.raises(CalibrationError, match="not valid JSON"):
        load_calibration(tmp_path / "a.json")
    with pytest.raises(CalibrationError, match="cannot read"):
        load_calibration(tmp_path / "missing.json")
    (tmp_path / "b.json").write_text("[1, 2]")
    with pytest.raises(CalibrationError, match="JSON object"):
        load_calibration(tmp_path / "b.json")


@pytest.mark.parametrize(
    "edit, pattern",
    [
        (lambda d: d.pop("pitch_mm"), "'pitch_mm' missing"),
        (lambda d: d.update(kind="checkerboard"), "'kind'.*checkerboard"),
        (lambda d: d.update(rows=0), "'rows'"),
        (lambda d: d.update(cols=2.5), "'cols'"),
        (lambda d: d.update(pitch_mm=-1), "'pitch_mm'"),
        (lambda d: d.update(dot_diameter_mm=40.0), "'dot_diameter_mm'.*smaller"),
        (lambda d: d.update(center_mm=[1.0]), "'center_mm'"),
        (lambda d: d.update(colour="white"), "unknown key.*colour"),
    ],
)
def test_bad_target_json_names_the_key(cal_scan, edit, pattern):
    t = dict(TARGET)
    edit(t)
    with pytest.raises(CalibrationError, match=pattern):
        calibrate_geometry(cal_scan, t)


def test_no_target_is_a_clear_error(cal_scan):
    s = dataclasses.replace(cal_scan, target=None)
    with pytest.raises(CalibrationError, match="no calibration target"):
        calibrate_geometry(s)


def test_too_few_dots_says_how_many_and_why():
    blank = make_scan(lambda x, y: np.full(np.shape(x), 0.3), TRUE, NOMINAL, n_bands=2, noise_dn=3.0)
    with pytest.raises(CalibrationError, match=r"only \d+ usable dots detected.*need at least"):
        calibrate_geometry(blank, TARGET)
    few = dict(TARGET, rows=2, cols=2)
    scan = make_scan(dot_grid_reflectance(few), TRUE, NOMINAL, n_bands=2)
    with pytest.raises(CalibrationError, match=r"only \d+ usable dots detected"):
        calibrate_geometry(scan, few)


def test_wrong_target_position_is_caught(cal_scan):
    far = dict(TARGET, center_mm=[1000.0, 1000.0])
    with pytest.raises(CalibrationError, match="check the target JSON"):
        calibrate_geometry(cal_scan, far)


def test_fewer_parameters_can_be_fitted(cal_scan, cal):
    opts = CalibrationOptions(
        parameters=("working_height_mm", "theta_offset_rad", "optical_center_px", "nadir_pixel_mm")
    )
    c = calibrate_geometry(cal_scan, options=opts)
    assert c.geometry.radial_k1 == 0.0 and c.parameters == opts.parameters
    # without the lens distortion term the fit is visibly worse than the full one
    assert c.rms_residual_px > 2 * cal.rms_residual_px
    with pytest.raises(CalibrationError, match="cannot be fitted"):
        calibrate_geometry(cal_scan, options=CalibrationOptions(parameters=("facets",)))


def test_calibration_object_model_name_checked():
    with pytest.raises(CalibrationError, match="model_name"):
        GeometryCalibration(NOMINAL, model_name="poly").model()
