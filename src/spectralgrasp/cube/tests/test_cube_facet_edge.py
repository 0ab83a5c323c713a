"""Facet edge: rows whose ray meets the prism beyond the facet in use (across its vertex) see the
far end of the table through the neighbouring facet; they are masked `off_facet`."""

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from spectralgrasp.cube.geometry import ExactModel, PaperModel, PrismGeometry, default_grid
from spectralgrasp.cube.reconstruct import ReconstructOptions, assemble_raw, reconstruct
from spectralgrasp.cube.scanfile import RawScan


def _meets_facet_by_vertices(g: PrismGeometry, theta: np.ndarray, z_mm: float) -> np.ndarray:
    """Independent test: rotate the polygon, take the two vertices of the facet in use, and ask
    whether the horizontal line z = z_mm passes between their heights."""
    n, r = g.facets, g.circumradius_mm
    psi = -(theta + g.theta_offset_rad + math.pi / n)  # the facet's outward normal (geometry docstring)
    z1, z2 = r * np.sin(psi - math.pi / n), r * np.sin(psi + math.pi / n)  # its vertices' heights
    return (np.minimum(z1, z2) <= z_mm) & (z_mm <= np.maximum(z1, z2))


def _vertex_heights(g: PrismGeometry, theta: np.ndarray) -> np.ndarray:
    psi = -(theta + g.theta_offset_rad + math.pi / g.facets)
    return g.circumradius_mm * np.sin(np.stack([psi - math.pi / g.facets, psi + math.pi / g.facets]))


@settings(max_examples=80, deadline=None)
@given(
    n=st.integers(5, 14),
    r=st.floats(40.0, 120.0),
    z_frac=st.floats(-0.9, 0.2),
    offset=st.floats(-0.03, 0.03),
    margin=st.floats(0.0, 5.0),
    seed=st.integers(0, 2**31 - 1),
)
def test_on_facet_agrees_with_the_rotated_polygon(n, r, z_frac, offset, margin, seed):
    g = PrismGeometry(facets=n, circumradius_mm=r, camera_axis_height_mm=z_frac * r, theta_offset_rad=offset)
    lo, hi = g.theta_range_rad
    span = hi - lo
    theta = np.random.default_rng(seed).uniform(lo - 0.4 * span, hi + 0.4 * span, 400)
    # keep facets that face the camera (normal towards +y), as in a sweep
    psi = -(theta + offset + math.pi / n)
    theta = theta[np.cos(psi) > 0.2]
    model = ExactModel(g)
    z = g.camera_axis_height_mm
    expect = _meets_facet_by_vertices(g, theta, z - margin) & _meets_facet_by_vertices(g, theta, z + margin)
    # skip angles whose beam edge grazes a vertex (within float rounding of the two methods)
    zv = _vertex_heights(g, theta)
    clear = np.all(np.abs(zv[:, None, :] - np.array([z - margin, z + margin])[None, :, None]) > 1e-6, axis=(0, 1))
    got = model.on_facet(theta, margin)
    np.testing.assert_array_equal(got[clear], expect[clear])
    assert PaperModel(g).on_facet(theta, margin).all()


def test_the_nominal_sweep_lies_on_one_facet_and_ends_at_its_vertices():
    g = PrismGeometry()
    model = ExactModel(g)
    assert model.on_facet(g.row_theta_rad()).all()
    assert model.on_facet(model.theta_for_y(default_grid(model).y_mm)).all()
    lo, hi = g.theta_range_rad
    beyond = np.array([hi + 1e-4, lo - 1e-4])
    assert not model.on_facet(beyond).any()
    assert not model.on_facet(np.array([np.nan])).any()
    # the chord's ends are the vertices: half a chord from the facet centre
    np.testing.assert_allclose(
        np.abs(model.facet_offset_mm(np.array([lo, hi]))), g.circumradius_mm * math.sin(math.pi / g.facets), rtol=1e-12
    )
    shape = (3, 4)
    assert PaperModel(g).on_facet(np.zeros(shape)).shape == shape
    with pytest.raises(ValueError, match="margin_mm"):
        model.on_facet(np.array([hi]), -1.0)


def _linear_scan(g: PrismGeometry, n_bands: int = 3) -> RawScan:
    lo, hi = g.theta_range_rad
    step = g.theta_step_rad
    theta = np.linspace(hi + step, lo - step, g.rows + 2)
    r = 0.3 + 0.4 * (theta[:, None, None] - lo) / (hi - lo) + 0.1 * np.arange(g.width_px)[None, None, :] / g.width_px
    frames = np.rint(100 + r * 3000 * np.ones((1, n_bands, 1))).astype(np.uint16)
    return RawScan(
        frames=frames,
        motor_angle_rad=theta,
        timestamp_s=np.linspace(0, 2, theta.size),
        wavelength_nm=np.linspace(500, 800, n_bands),
        dark=np.full((2, n_bands, g.width_px), 100, np.uint16),
        white=np.full((2, n_bands, g.width_px), 3100, np.uint16),
        geometry=g,
    )


def test_rows_off_the_facet_are_masked_in_the_cube_and_the_raw_image():
    g = PrismGeometry(width_px=32, rows=80, nadir_pixel_mm=0.6067 * 512 / 32, optical_center_px=15.5)
    scan = _linear_scan(g)
    nominal = reconstruct(scan)
    assert nominal.valid.all() and not nominal.masks["off_facet"].any()
    # the same frames through a model whose camera sits 1.5 mm higher: the sweep's start crosses
    # the vertex
    g_high = dataclasses.replace(g, camera_axis_height_mm=g.camera_axis_height_mm + 1.5)
    model = ExactModel(g_high)
    cube = reconstruct(scan, model=model)
    off_rows = ~model.on_facet(model.theta_for_y(cube.y_mm))
    assert 3 <= off_rows.sum() < 20
    np.testing.assert_array_equal(cube.masks["off_facet"], np.broadcast_to(off_rows[:, None], cube.valid.shape))
    np.testing.assert_array_equal(cube.valid, ~cube.masks["off_facet"])
    assert np.isnan(cube.reflectance[off_rows]).all() and np.isfinite(cube.reflectance[~off_rows]).all()
    assert cube.attrs["off_facet_rows"] == off_rows.sum()
    # the paper's model knows no facet edge
    assert not reconstruct(scan, model=PaperModel(g_high)).masks["off_facet"].any()
    # the raw image uses the scan's own geometry
    scan.geometry = g_high
    raw = assemble_raw(scan)
    off_raw = ~ExactModel(g_high).on_facet(raw.theta_rad)
    assert off_raw.any()
    np.testing.assert_array_equal(raw.masks["off_facet"].all(axis=1), off_raw)
    np.testing.assert_array_equal(raw.valid.any(axis=1), ~off_raw)


def test_an_off_facet_row_beyond_the_sweep_is_masked_for_both_reasons():
    g = PrismGeometry(width_px=32, rows=80, nadir_pixel_mm=0.6067 * 512 / 32, optical_center_px=15.5)
    scan = _linear_scan(g)
    g_high = dataclasses.replace(g, camera_axis_height_mm=g.camera_axis_height_mm + 1.5)
    model = ExactModel(g_high)
    theta = model.theta_for_y(default_grid(model).y_mm)
    off = ~model.on_facet(theta)
    assert off.any()
    # drop the frames that cover the off-facet rows (and two steps more): those rows are gaps too
    keep = scan.motor_angle_rad < theta[off].min() - 2 * g.theta_step_rad
    s = RawScan(
        scan.frames[keep],
        scan.motor_angle_rad[keep],
        scan.timestamp_s[keep],
        scan.wavelength_nm,
        scan.dark,
        scan.white,
        geometry=g,
    )
    cube = reconstruct(s, model=model)
    assert cube.masks["off_facet"][off].all() and cube.masks["gap"][off].all()
    assert not cube.masks["off_facet"][~off].any()


def test_the_raw_image_applies_the_facet_margin():
    g = PrismGeometry(width_px=32, rows=80, nadir_pixel_mm=0.6067 * 512 / 32, optical_center_px=15.5)
    scan = _linear_scan(g)
    scan.geometry = dataclasses.replace(g, camera_axis_height_mm=g.camera_axis_height_mm + 1.5)
    model = ExactModel(scan.geometry)
    plain = assemble_raw(scan)
    wide = assemble_raw(scan, options=ReconstructOptions(facet_margin_mm=2.0))
    off = ~model.on_facet(wide.theta_rad, 2.0)
    assert off.sum() > plain.masks["off_facet"].all(axis=1).sum()
    np.testing.assert_array_equal(wide.masks["off_facet"].all(axis=1), off)
    np.testing.assert_array_equal(wide.valid.any(axis=1), ~off)


# --- through the simulator (the as-built rig) ----------------------------------------------------


class _FarEnd:
    """Grey 0.2 everywhere but a bright 0.8 band at the far (+y) end of the table."""

    y_bright_mm = 150.0

    def reflectance_at(self, x_mm, y_mm, wavelength_nm):
        v = np.where(np.asarray(y_mm).ravel() > self.y_bright_mm, 0.8, 0.2).astype(np.float32)
        return np.repeat(v[:, None], np.size(wavelength_nm), axis=1)


def _true_geometry(rig) -> PrismGeometry:
    """The as-built rig's geometry (it has only errors that the ExactModel has)."""
    from spectralgrasp.sim.rig import nominal_geometry

    t = rig.truth_dict()
    z_cam = t["camera_axis_height_true_mm"]
    h = z_cam - rig.table_height_z_mm  # optical axis to table
    a = rig.apothem_mm
    y_m = (a - z_cam * math.sin(-math.pi / 4)) / math.cos(-math.pi / 4)  # nadir reflection point
    l0 = t["camera_distance_true_mm"] - y_m + h  # unfolded nadir ray
    return dataclasses.replace(
        nominal_geometry(rig),
        camera_axis_height_mm=z_cam,
        camera_distance_mm=t["camera_distance_true_mm"],
        working_height_mm=h,
        optical_center_px=t["optical_center_px"],
        theta_offset_rad=t["encoder_zero_offset_rad"],
        radial_k1=t["radial_k1"],
        nadir_pixel_mm=l0 * rig.pixel_pitch_mm / t["focal_length_mm"],
    )


@pytest.fixture(scope="module")
def high_camera():
    from spectralgrasp.devices import sim_prism
    from spectralgrasp.sim import rig as rig_mod

    rig = rig_mod.AsBuiltRig(camera=rig_mod.QUICK, camera_height_error_mm=2.0)  # camera mounted 2 mm high
    scan = sim_prism.simulate_scan(_FarEnd(), seed=1, rig=rig, drop_rate=0.0, duplicate_rate=0.0)
    return rig, scan


def test_as_built_off_facet_rows_are_where_the_simulator_hits_the_next_facet(high_camera):
    from spectralgrasp.sim import optics

    rig, scan = high_camera
    model = ExactModel(_true_geometry(rig))
    cube = reconstruct(scan, model=model)
    theta = model.theta_for_y(cube.y_mm)
    # the simulator's own ray trace: which facet does the principal ray meet at these angles?
    hits = optics.trace(
        rig, theta + rig.encoder_zero_offset_rad, np.full(theta.size, rig.optical_center_px), np.zeros(theta.size)
    )
    next_facet = hits.facet != 0
    assert next_facet.sum() >= 5 and next_facet[0]  # the sweep's start (smallest y) crosses the vertex
    np.testing.assert_array_equal(cube.masks["off_facet"][:, 0], next_facet)
    # with the nominal geometry (no calibration) nothing is masked and those rows show the far end
    nominal = reconstruct(scan)
    assert not nominal.masks["off_facet"].any()
    assert np.nanmean(nominal.reflectance[:3]) > 0.6


def test_as_built_valid_rows_show_the_scene_not_the_far_end(high_camera):
    rig, scan = high_camera
    model = ExactModel(_true_geometry(rig))
    # The lens' beam is up to f / 2N high at the facet: with that margin no valid row sees past the vertex.
    pupil_mm = 0.5 * rig.focal_length_mm / rig.lens.f_number
    cube = reconstruct(scan, model=model, options=ReconstructOptions(facet_margin_mm=pupil_mm))
    off = cube.masks["off_facet"].all(axis=1)
    assert off[:10].all() and not off[40:80].any()
    row_mean = np.full(cube.y_mm.size, np.nan)
    row_mean[~off] = np.mean(cube.reflectance[~off], axis=(1, 2))
    assert np.isfinite(row_mean[~off]).all()
    near = (cube.y_mm < 0.0) & ~off  # the scene there is 0.2 grey; the far end is 0.8
    far = (cube.y_mm > _FarEnd.y_bright_mm + 15.0) & ~off
    assert near.sum() >= 40 and far.sum() >= 10
    np.testing.assert_allclose(row_mean[near], 0.2, atol=0.015)
    np.testing.assert_allclose(row_mean[far], 0.8, atol=0.03)
    # the chief-ray criterion alone leaves the rows next to the vertex partly lit by the far end
    chief = reconstruct(scan, model=model)
    first_valid = np.flatnonzero(chief.valid.any(axis=1))[0]
    assert np.nanmean(chief.reflectance[first_valid]) > 0.25
