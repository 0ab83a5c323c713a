"""Reconstruction: frames -> rows by encoder angle, columns by the model, masks, streaming."""

import math
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from spectralgrasp.cube.dots import band_mean, detect_dots
from spectralgrasp.cube.geometry import ExactModel, MetricGrid, PaperModel, PrismGeometry, default_grid
from spectralgrasp.cube.reconstruct import (
    ReconstructOptions,
    StreamingReconstructor,
    assemble_raw,
    reconstruct,
)
from spectralgrasp.cube.scanfile import RawScan
from spectralgrasp.errors import StreamError

sys.path.insert(0, str(Path(__file__).parent))
from _prism_synth import dot_grid_reflectance, make_scan  # noqa: E402

G = PrismGeometry(width_px=48, rows=100, nadir_pixel_mm=0.6067 * 512 / 48, optical_center_px=23.5)
DARK, WHITE = 100.0, 3100.0  # gain 1 / 3000 per DN


def _linear_scan(g=G, n_bands=5, jitter=0.0, seed=0, frames_per_row=1.0) -> RawScan:
    """Frames whose reflectance is linear in (theta, u, band): bilinear interpolation is exact,
    so every output pixel has a known value R(theta, u, b)."""
    rng = np.random.default_rng(seed)
    lo, hi = g.theta_range_rad
    n = int(round(g.rows * frames_per_row))
    step = (hi - lo) / (n - 1)
    theta = np.linspace(hi + step, lo - step, n + 2) + rng.normal(0, jitter * step, n + 2)
    u = np.arange(g.width_px)
    r = _linear_r(theta[:, None, None], u[None, None, :], np.arange(n_bands)[None, :, None], g)
    frames = np.rint(DARK + r * (WHITE - DARK)).astype(np.uint16)
    return RawScan(frames=frames, motor_angle_rad=theta, timestamp_s=np.linspace(0, 2, n + 2),
                   wavelength_nm=np.linspace(450, 900, n_bands),
                   dark=np.full((3, n_bands, g.width_px), DARK, np.uint16),
                   white=np.full((3, n_bands, g.width_px), WHITE, np.uint16), geometry=g)


def _linear_r(theta, u, b, g=G):
    lo, hi = g.theta_range_rad
    return 0.2 + 0.4 * (theta - lo) / (hi - lo) + 0.3 * u / (g.width_px - 1) + 0.02 * b


def _expected(model, grid, n_bands):
    theta = model.theta_for_y(grid.y_mm)
    u = model.u_for_x(grid.x_mm[None, :], theta[:, None])
    return _linear_r(theta[:, None, None], u[:, :, None], np.arange(n_bands)[None, None, :], model.geometry)


@pytest.mark.parametrize("model_cls", [ExactModel, PaperModel])
def test_every_pixel_comes_from_the_right_angle_and_column(model_cls):
    scan = _linear_scan(jitter=0.2)
    model = model_cls(G)
    cube = reconstruct(scan, model=model)
    assert cube.reflectance.dtype == np.float32 and cube.shape == (G.rows, G.width_px, 5)
    assert cube.valid.all()
    # quantisation of the frames to integer DN: 0.5 / 3000
    np.testing.assert_allclose(cube.reflectance, _expected(model, default_grid(model), 5), atol=2.5e-4)
    cube.validate()


def test_band_selection_and_a_custom_grid():
    scan = _linear_scan(n_bands=8)
    model = ExactModel(G)
    grid = MetricGrid(np.linspace(-60, 80, 37), np.linspace(-150, 120, 53))
    cube = reconstruct(scan, model=model, grid=grid, bands=slice(2, 7, 2))
    assert cube.shape == (53, 37, 3)
    np.testing.assert_array_equal(cube.wavelength_nm, scan.wavelength_nm[2:7:2])
    exp = _expected(model, grid, 8)[:, :, 2:7:2]
    np.testing.assert_allclose(cube.reflectance, exp, atol=2.5e-4)


def test_points_outside_the_sensor_are_marked_outside_not_zero():
    scan = _linear_scan()
    model = ExactModel(G)
    g = default_grid(model)
    wide = MetricGrid(np.linspace(g.x_mm[0] * 1.5, g.x_mm[-1] * 1.5, 60), g.y_mm)
    cube = reconstruct(scan, model=model, grid=wide)
    u = model.u_for_x(wide.x_mm[None, :], model.theta_for_y(wide.y_mm)[:, None])
    outside = (u < 0) | (u > G.width_px - 1)
    assert outside.any() and (~outside).any()
    np.testing.assert_array_equal(cube.masks["outside"], outside)
    np.testing.assert_array_equal(cube.valid, ~outside)
    assert np.isnan(cube.reflectance[outside]).all()
    assert np.isfinite(cube.reflectance[~outside]).all()


def test_raw_image_rows_are_the_motor_angle_grid():
    scan = _linear_scan(jitter=0.3)
    raw = assemble_raw(scan)
    assert raw.reflectance.shape == (G.rows, G.width_px, 5)
    np.testing.assert_array_equal(raw.theta_rad, G.row_theta_rad())
    exp = _linear_r(raw.theta_rad[:, None, None], raw.u_px[None, :, None], np.arange(5)[None, None, :])
    np.testing.assert_allclose(raw.reflectance, exp, atol=2.5e-4)
    assert raw.valid.all()


def test_frames_out_of_order_and_duplicated_give_the_same_cube():
    scan = _linear_scan(jitter=0.2)
    ref = reconstruct(scan)
    rng = np.random.default_rng(3)
    n = scan.n_frames
    dup = rng.choice(n, n // 20, replace=False)  # 5 % delivered twice
    order = rng.permutation(np.r_[np.arange(n), dup])
    shuffled = RawScan(scan.frames[order], scan.motor_angle_rad[order], scan.timestamp_s[order],
                       scan.wavelength_nm, scan.dark, scan.white, geometry=G)
    out = reconstruct(shuffled)
    np.testing.assert_array_equal(out.reflectance, ref.reflectance)
    np.testing.assert_array_equal(out.valid, ref.valid)
    assert out.attrs["duplicates_dropped"] == dup.size


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), drop_frac=st.floats(0.0, 0.15), dup_frac=st.floats(0.0, 0.1))
def test_random_drops_duplicates_and_permutations(seed, drop_frac, dup_frac):
    """Any permutation, repeats and drops: rows bracketed by close frames are filled with the
    right value; rows in longer holes are gaps (NaN, valid False); nothing is zero-filled."""
    scan = _linear_scan(jitter=0.25, seed=1)  # jitter: no frame sits exactly on a row
    rng = np.random.default_rng(seed)
    n = scan.n_frames
    kept = np.flatnonzero(rng.random(n) >= drop_frac)
    if kept.size < 2:
        return
    dup = rng.choice(kept, int(dup_frac * kept.size))
    order = rng.permutation(np.r_[kept, dup])
    s = RawScan(scan.frames[order], scan.motor_angle_rad[order], scan.timestamp_s[order],
                scan.wavelength_nm, scan.dark, scan.white, geometry=G)
    model = ExactModel(G)
    cube = reconstruct(s, model=model)
    # which rows should be gaps: those whose bracketing kept frames are > 2.5 steps apart
    a = np.sort(scan.motor_angle_rad[kept])
    theta = model.theta_for_y(default_grid(model).y_mm)
    k = np.clip(np.searchsorted(a, theta), 1, a.size - 1)
    spacing = a[k] - a[k - 1]
    step = max(G.theta_step_rad, float(np.median(np.diff(a))))
    beyond = (theta < a[0] - 0.5 * step) | (theta > a[-1] + 0.5 * step)
    gap = (spacing > 2.5 * step) | beyond
    np.testing.assert_array_equal(cube.masks["gap"].any(axis=1), gap)
    assert np.isnan(cube.reflectance[gap]).all() and not cube.valid[gap].any()
    # inside the sweep: interpolated; just beyond its ends (<= 0.5 step): the end frame's value
    grid = default_grid(model)
    u = model.u_for_x(grid.x_mm[None, :], theta[:, None])
    theta_used = np.clip(theta, a[0], a[-1])
    exp = _linear_r(theta_used[:, None, None], u[:, :, None], np.arange(5)[None, None, :])
    np.testing.assert_allclose(cube.reflectance[~gap], exp[~gap], atol=2.5e-4)


def test_five_percent_dropped_in_bursts_are_marked_as_gaps():
    scan = _linear_scan()
    n = scan.n_frames
    drop = np.r_[20:23, 61:63]  # a burst of 3 and one of 2 frames (~5 %)
    keep = np.setdiff1d(np.arange(n), drop)
    s = RawScan(scan.frames[keep], scan.motor_angle_rad[keep], scan.timestamp_s[keep],
                scan.wavelength_nm, scan.dark, scan.white, geometry=G)
    raw = assemble_raw(s)
    gap_rows = np.flatnonzero(raw.masks["gap"].all(axis=1))
    # the burst of 3 leaves a 4-step hole: the rows strictly inside it are gaps;
    # the burst of 2 leaves a 3-step hole (> 2.5): gaps too
    a = scan.motor_angle_rad
    inside = lambda lo_f, hi_f: np.flatnonzero((raw.theta_rad < a[lo_f] - 1e-9) & (raw.theta_rad > a[hi_f] + 1e-9))  # noqa: E731
    expect = np.union1d(inside(19, 23), inside(60, 63))
    np.testing.assert_array_equal(gap_rows, expect)
    assert np.isnan(raw.reflectance[gap_rows]).all()
    assert raw.valid[np.setdiff1d(np.arange(G.rows), gap_rows)].all()
    # a single dropped frame is bridged (spacing 2 <= 2.5 steps)
    s1 = RawScan(np.delete(scan.frames, 40, 0), np.delete(a, 40), np.delete(scan.timestamp_s, 40),
                 scan.wavelength_nm, scan.dark, scan.white, geometry=G)
    assert assemble_raw(s1).valid.all()


def test_gap_tolerance_is_a_parameter():
    scan = _linear_scan()
    keep = np.setdiff1d(np.arange(scan.n_frames), [40])
    s = RawScan(scan.frames[keep], scan.motor_angle_rad[keep], scan.timestamp_s[keep],
                scan.wavelength_nm, scan.dark, scan.white, geometry=G)
    strict = assemble_raw(s, options=ReconstructOptions(gap_tolerance_steps=1.5))
    assert strict.masks["gap"].any() and not assemble_raw(s).masks["gap"].any()


def test_a_slower_camera_is_interpolated_not_all_gaps():
    scan = _linear_scan(frames_per_row=0.5)  # one frame every 2 rows everywhere
    cube = reconstruct(scan)
    assert cube.valid.all()
    np.testing.assert_allclose(cube.reflectance, _expected(ExactModel(G), default_grid(ExactModel(G)), 5), atol=2.5e-4)


def test_reflectance_is_clipped_to_0_2():
    scan = _linear_scan()
    f = scan.frames.copy()
    f[:, :, :10] = 20  # below dark: negative reflectance -> 0
    f[:, :, -10:] = 3100 + 3000 * 3  # reflectance 4 -> 2
    s = RawScan(f, scan.motor_angle_rad, scan.timestamp_s, scan.wavelength_nm, scan.dark, scan.white,
                geometry=G, saturation_dn=65535)
    raw = assemble_raw(s)
    assert np.nanmin(raw.reflectance) == 0.0 and np.nanmax(raw.reflectance) == 2.0
    assert (raw.reflectance[:, :10] == 0).all() and (raw.reflectance[:, -10:] == 2).all()


def test_saturated_and_dead_pixels_are_flagged():
    scan = _linear_scan()
    f = scan.frames.copy()
    f[30, 2, 17] = 4095  # one saturated value in one band of one frame
    white = scan.white.copy()
    white[:, 1, 5] = DARK + 1  # a dead element: no signal in the white
    s = RawScan(f, scan.motor_angle_rad, scan.timestamp_s, scan.wavelength_nm, scan.dark, white, geometry=G)
    raw = assemble_raw(s)
    sat = raw.masks["saturated"]
    # frame 30 (angle index 30 of the sweep incl. 1 run-in frame) lies between rows 28 and 30
    a30 = s.motor_angle_rad[30]
    rows = np.flatnonzero(np.abs(raw.theta_rad - a30) < G.theta_step_rad * 1.0001)
    assert sat[:, 17].any() and set(np.flatnonzero(sat[:, 17])) <= set(rows)
    assert sat.sum() == sat[:, 17].sum()  # only that column
    # the dead element is replaced from its neighbours (bad-pixel replacement): valid, repaired;
    # the reflectance is linear in u, so the interpolation of columns 4 and 6 is exact
    assert raw.masks["repaired"][:, 5].all() and raw.masks["repaired"].sum() == G.rows
    assert not raw.masks["dead"].any()
    exp = _linear_r(raw.theta_rad[:, None], raw.u_px[None, :], 1)
    ok5 = ~sat[:, 5]
    np.testing.assert_allclose(raw.reflectance[ok5, 5, 1], exp[ok5, 5], atol=2.5e-4)
    bad = sat
    np.testing.assert_array_equal(raw.valid, ~bad)
    assert np.isnan(raw.reflectance[bad]).all() and np.isfinite(raw.reflectance[~bad]).all()
    # the batch cube agrees: each flagged pixel is NaN and invalid
    cube = reconstruct(s)
    assert cube.masks["repaired"].any() and cube.masks["saturated"].any() and not cube.masks["dead"].any()
    np.testing.assert_array_equal(np.isnan(cube.reflectance).any(axis=2), ~cube.valid)


def test_valid_pixels_are_finite_and_invalid_ones_all_nan():
    scan = _linear_scan()
    keep = np.setdiff1d(np.arange(scan.n_frames), np.r_[50:55])
    s = RawScan(scan.frames[keep], scan.motor_angle_rad[keep], scan.timestamp_s[keep],
                scan.wavelength_nm, scan.dark, scan.white, geometry=G)
    cube = reconstruct(s)
    assert (~cube.valid).any()
    assert np.isfinite(cube.reflectance[cube.valid]).all()
    assert np.isnan(cube.reflectance[~cube.valid]).all()


def test_per_angle_white_removes_the_lamp_falloff():
    """A flat 50 % panel under light that falls off along the scan: the white sweep divides it out."""
    g = G
    lo, hi = g.theta_range_rad
    n = g.rows + 2
    theta = np.linspace(hi + g.theta_step_rad, lo - g.theta_step_rad, n)
    light = lambda t: 0.5 + 0.5 * np.cos(4.0 * (t - g.theta_nadir_rad))  # noqa: E731  smooth falloff
    bands, w = 3, g.width_px
    frames = np.rint(DARK + 0.5 * 3000 * light(theta)[:, None, None] * np.ones((1, bands, w))).astype(np.uint16)
    wa = np.linspace(hi, lo, 25)
    white = np.rint(DARK + 3000 * light(wa)[:, None, None] * np.ones((1, bands, w))).astype(np.uint16)
    s = RawScan(frames, theta, np.linspace(0, 2, n), np.linspace(500, 800, bands),
                np.full((2, bands, w), DARK, np.uint16), white, geometry=g, white_motor_angle_rad=wa)
    cube = reconstruct(s)
    np.testing.assert_allclose(cube.reflectance, 0.5, atol=2e-3)
    # without the angles the white is averaged and the falloff stays in the image
    s.white_motor_angle_rad = None
    flat = reconstruct(s)
    assert np.ptp(np.nanmean(flat.reflectance, axis=(1, 2))) > 0.1


def test_white_reflectance_scales_the_gain():
    scan = _linear_scan()
    scan.white_reflectance = np.full(scan.n_bands, 0.5)
    half = assemble_raw(scan)
    scan.white_reflectance = None
    full = assemble_raw(scan)
    np.testing.assert_allclose(half.reflectance, 0.5 * full.reflectance, rtol=1e-6)


def test_streaming_equals_batch():
    scan = _linear_scan(jitter=0.3, n_bands=7)
    f = scan.frames.copy()
    f[10, 3, 4] = 4095
    scan.frames = f
    keep = np.setdiff1d(np.arange(scan.n_frames), np.r_[33:37])
    s = RawScan(scan.frames[keep], scan.motor_angle_rad[keep], scan.timestamp_s[keep],
                scan.wavelength_nm, scan.dark, scan.white, geometry=G)
    st_ = StreamingReconstructor(G, s.wavelength_nm, s.dark, s.white, saturation_dn=s.saturation_dn, capacity=300)
    for k in range(s.n_frames):
        st_.push(s.frames[k], float(s.motor_angle_rad[k]), float(s.timestamp_s[k]))
    for model in (None, PaperModel(G)):
        a = st_.finalize(model=model, bands=slice(1, 6))
        b = reconstruct(s, model=model, bands=slice(1, 6))
        np.testing.assert_array_equal(a.reflectance, b.reflectance)
        np.testing.assert_array_equal(a.valid, b.valid)
        for k in b.masks:
            np.testing.assert_array_equal(a.masks[k], b.masks[k])
    st_.reset()
    with pytest.raises(StreamError, match="2"):
        st_.finalize()


def test_streaming_rejects_bad_frames():
    scan = _linear_scan()
    st_ = StreamingReconstructor(G, scan.wavelength_nm, scan.dark, scan.white, capacity=2)
    with pytest.raises(StreamError, match="shape"):
        st_.push(scan.frames[0, :2], 0.5, 0.0)
    with pytest.raises(StreamError, match="angle"):
        st_.push(scan.frames[0], math.nan, 0.0)
    st_.push(scan.frames[0], 0.5, 0.0)
    st_.push(scan.frames[1], 0.49, 0.0)
    with pytest.raises(StreamError, match="full"):
        st_.push(scan.frames[2], 0.48, 0.0)


def test_bad_streams_raise():
    scan = _linear_scan()
    s = RawScan(scan.frames[:3], np.full(3, 0.5), scan.timestamp_s[:3], scan.wavelength_nm,
                scan.dark, scan.white, geometry=G)
    with pytest.raises(StreamError, match="same motor angle"):
        reconstruct(s)
    with pytest.raises(ValueError, match="no band"):
        reconstruct(scan, bands=slice(3, 3))


def test_dot_positions_are_recovered_through_an_independent_ray_trace():
    """A dot grid rendered by a 3-D vector ray trace comes back at its known table positions."""
    g = PrismGeometry(width_px=96, rows=160, nadir_pixel_mm=0.6067 * 512 / 96, optical_center_px=47.5)
    tgt = {"kind": "dot_grid", "rows": 9, "cols": 5, "pitch_mm": 48.0, "dot_diameter_mm": 18.0, "center_mm": [4.0, -7.0]}
    scan = make_scan(dot_grid_reflectance(tgt), g_true=g, g_nominal=g, n_bands=3, target=tgt)
    cube = reconstruct(scan)
    dots = detect_dots(band_mean(cube.reflectance), min_area_px=20)
    x = np.interp(dots.col, np.arange(cube.x_mm.size), cube.x_mm)
    y = np.interp(dots.row, np.arange(cube.y_mm.size), cube.y_mm)
    from spectralgrasp.cube.dots import parse_target

    t = parse_target(tgt)
    node, dist = t.nearest_dot(x, y)
    assert len(dots) >= 30  # most of the 45 dots are inside the swath
    assert np.unique(node).size == node.size  # one detection per dot: no aliasing onto a neighbour
    dy, dx = cube.pixel_mm
    err_px = np.hypot((x - t.positions_mm()[node, 0]) / dx, (y - t.positions_mm()[node, 1]) / dy)
    assert np.sqrt(np.mean(err_px**2)) < 0.15 and err_px.max() < 0.4
    # the paper's model, which ignores the sliding reflection point, is off by more than a pixel
    cube_p = reconstruct(scan, model=PaperModel(g), grid=default_grid(ExactModel(g)))
    dots_p = detect_dots(band_mean(cube_p.reflectance), min_area_px=20)
    yp = np.interp(dots_p.row, np.arange(cube_p.y_mm.size), cube_p.y_mm)
    xp = np.interp(dots_p.col, np.arange(cube_p.x_mm.size), cube_p.x_mm)
    node_p, _ = t.nearest_dot(xp, yp)
    err_p = np.hypot(xp - t.positions_mm()[node_p, 0], yp - t.positions_mm()[node_p, 1])
    assert err_p.max() > 1.5
