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
    return RawScan(
        frames=frames,
        motor_angle_rad=theta,
        timestamp_s=np.linspace(0, 2, n + 2),
        wavelength_nm=np.linspace(450, 900, n_bands),
        dark=np.full((3, n_bands, g.width_px), DARK, np.uint16),
        white=np.full((3, n_bands, g.width_px), WHITE, np.uint16),
        geometry=g,
    )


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
    shuffled = RawScan(
        scan.frames[order],
        scan.motor_angle_rad[order],
        scan.timestamp_s[order],
        scan.wavelength_nm,
        scan.dark,
        scan.white,
        geometry=G,
    )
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
    s = RawScan(
        scan.frames[order],
        scan.motor_angle_rad[order],
        scan.timestamp_s[order],
        scan.wavelength_nm,
        scan.dark,
        scan.white,
        geometry=G,
    )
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
    s = RawScan(
        scan.frames[keep],
        scan.motor_angle_rad[keep],
        scan.timestamp_s[keep],
        scan.wavelength_nm,
        scan.dark,
        scan.white,
        geometry=G,
    )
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
    s1 = RawScan(
        np.delete(scan.frames, 40, 0),
        np.delete(a, 40),
        np.delete(scan.timestamp_s, 40),
        scan.wavelength_nm,
        scan.dark,
        scan.white,
        geometry=G,
    )
    assert assemble_raw(s1).valid.all()


def test_gap_tolerance_is_a_parameter():
    scan = _linear_scan()
    keep = np.setdiff1d(np.arange(scan.n_frames), [40])
    s = RawScan(
        scan.frames[keep],
        scan.motor_angle_rad[keep],
        scan.timestamp_s[keep],
        scan.wavelength_nm,
        scan.dark,
        scan.white,
        geometry=G,
    )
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
    s = RawScan(
        f,
        scan.motor_angle_rad,
        scan.timestamp_s,
        scan.wavelength_nm,
        scan.dark,
        scan.white,
        geometry=G,
        saturation_dn=65535,
    )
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
    s = RawScan(
        scan.frames[keep],
        scan.motor_angle_rad[keep],
        scan.timestamp_s[keep],
        scan.wavelength_nm,
        scan.dark,
        scan.white,
        geometry=G,
    )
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
    s = RawScan(
        frames,
        theta,
        np.linspace(0, 2, n),
        np.linspace(500, 800, bands),
        np.full((2, bands, w), DARK, np.uint16),
        white,
        geometry=g,
        white_motor_angle_rad=wa,
    )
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
    s = RawScan(
        scan.frames[keep],
        scan.motor_angle_rad[keep],
        scan.timestamp_s[keep],
        scan.wavelength_nm,
        scan.dark,
        scan.white,
        geometry=G,
    )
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
    s = RawScan(
        scan.frames[:3], np.full(3, 0.5), scan.timestamp_s[:3], scan.wavelength_nm, scan.dark, scan.white, geometry=G
    )
    with pytest.raises(StreamError, match="same motor angle"):
        reconstruct(s)
    with pytest.raises(ValueError, match="no band"):
        reconstruct(scan, bands=slice(3, 3))


def test_dot_positions_are_recovered_through_an_independent_ray_trace():
    """A dot grid rendered by a 3-D vector ray trace comes back at its known table positions."""
    g = PrismGeometry(width_px=96, rows=160, nadir_pixel_mm=0.6067 * 512 / 96, optical_center_px=47.5)
    tgt = {
        "kind": "dot_grid",
        "rows": 9,
        "cols": 5,
        "pitch_mm": 48.0,
        "dot_diameter_mm": 18.0,
        "center_mm": [4.0, -7.0],
    }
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


# --- the contract, from the mutation run's survivors (docs/mutation.md) -------------------------


def _with_bands_that_differ(scan: RawScan) -> RawScan:
    """The same frames with a dark, a white level and a dead element that differ from band to
    band, so that a band subset calibrated with another band's references shows."""
    b = np.arange(scan.n_bands)
    dark = (scan.dark.astype(np.int64) + 7 * b[None, :, None]).astype(np.uint16)
    white = (scan.white.astype(np.int64) + 150 * b[None, :, None]).astype(np.uint16)
    white[:, 2, 11] = dark[:, 2, 11]  # dead in band 2 only
    return RawScan(
        scan.frames, scan.motor_angle_rad, scan.timestamp_s, scan.wavelength_nm, dark, white, geometry=scan.geometry
    )


def test_order_frames_sorts_drops_repeats_and_refuses_what_is_not_a_sweep():
    from spectralgrasp.cube.reconstruct import order_frames

    o = order_frames(np.array([0.5, 0.4], dtype=np.float32), G)  # two frames are a sweep
    np.testing.assert_array_equal(o.index, [1, 0])
    assert o.angle_rad.dtype == np.float64 and o.n_duplicates == 0
    o = order_frames(np.array([0.5, 0.4, 0.5]), G)  # two left after the repeat is dropped
    np.testing.assert_array_equal(o.index, [1, 0])
    assert o.n_duplicates == 1
    for bad in (np.array([0.5]), np.zeros((2, 2))):
        with pytest.raises(StreamError, match="at least 2 frames with angles"):
            order_frames(bad, G)
    with pytest.raises(StreamError, match=r"1 frames have non-finite motor angles \(first: frame 1\)"):
        order_frames(np.array([0.5, np.nan, 0.4]), G)
    with pytest.raises(StreamError, match="same motor angle"):
        order_frames(np.array([0.5, 0.5]), G)


def test_bracket_rows_on_a_hand_made_sweep():
    from spectralgrasp.cube.kernel import FLAG_GAP, FLAG_OUTSIDE
    from spectralgrasp.cube.reconstruct import FrameOrder, bracket_rows

    s = 0.5  # the angle step (rad); defaults: gaps beyond 2.5 steps, edges within 0.5 step
    index = np.array([4, 0, 6, 2, 5, 1, 3])  # frame numbers in the scan, not positions
    a = s * np.array([10.0, 11, 12, 14.5, 15.5, 19, 20])
    rows = {  # row angle (steps): (position of f_lo, of f_hi, w, flag)
        9.4: (0, 1, 0.0, FLAG_GAP),  # 0.6 step before the first frame: beyond the edge
        9.6: (0, 1, 0.0, 0),  # 0.4 step before it: takes its value
        10.0: (0, 0, 0.0, 0),  # at a frame: that frame
        10.25: (0, 1, 0.25, 0),
        11.0: (1, 1, 0.0, 0),
        13.0: (2, 3, 0.4, 0),  # frames 2.5 steps apart: bridged ("at most")
        17.0: (4, 5, 3 / 7, FLAG_GAP),  # 3.5 steps apart: a gap
        19.0: (5, 5, 0.0, 0),  # a frame's angle at the end of a gap: that frame
        20.0: (6, 6, 0.0, 0),
        20.4: (5, 6, 1.0, 0),  # 0.4 step after the last frame: its value
        20.6: (5, 6, 1.0, FLAG_GAP),
    }
    theta = np.r_[s * np.array(list(rows)), np.nan]
    f_lo, f_hi, w, flag = bracket_rows(theta, FrameOrder(index, a, s, 0))
    exp = np.array(list(rows.values()))
    np.testing.assert_array_equal(f_lo[:-1], index[exp[:, 0].astype(int)])
    np.testing.assert_array_equal(f_hi[:-1], index[exp[:, 1].astype(int)])
    np.testing.assert_allclose(w[:-1], exp[:, 2], atol=1e-6)
    np.testing.assert_array_equal(flag, np.r_[exp[:, 3], FLAG_OUTSIDE])  # NaN: off the facet
    # a row at the first frame is that frame even when the next one is a gap away
    f_lo, f_hi, w, flag = bracket_rows(
        np.array([5.0]), FrameOrder(np.array([2, 0, 1]), s * np.array([10.0, 13, 14]), s, 0)
    )
    assert (f_lo[0], f_hi[0], w[0], flag[0]) == (2, 2, 0.0, 0)


def test_a_band_subset_is_those_bands_of_the_full_cube():
    scan = _with_bands_that_differ(_linear_scan(n_bands=6, jitter=0.2))
    full, raw = reconstruct(scan), assemble_raw(scan)
    assert full.masks["repaired"].any()
    for bands in (slice(1, 4), slice(2, 3), slice(0, 6, 2)):
        np.testing.assert_array_equal(reconstruct(scan, bands=bands).reflectance, full.reflectance[..., bands])
        sub = assemble_raw(scan, bands=bands)
        np.testing.assert_array_equal(sub.reflectance, raw.reflectance[..., bands])
        np.testing.assert_array_equal(sub.wavelength_nm, scan.wavelength_nm[bands])


def test_attrs_describe_the_run():
    scan = _linear_scan(jitter=0.2)
    n = scan.n_frames
    keep = np.setdiff1d(np.arange(n), np.r_[40:44])  # a hole of 5 steps: gap rows
    order = np.r_[keep, keep[:3]]  # and three frames delivered twice
    wl32 = scan.wavelength_nm.astype(np.float32)
    s = RawScan(
        scan.frames[order],
        scan.motor_angle_rad[order],
        scan.timestamp_s[order],
        wl32,
        scan.dark,
        scan.white,
        geometry=G,
    )
    model = ExactModel(G)
    cube = reconstruct(s, model=model, bands=slice(0, 5, 2))
    gap_rows = int(cube.masks["gap"].any(axis=1).sum())
    assert gap_rows > 0
    step = max(G.theta_step_rad, float(np.median(np.diff(np.sort(scan.motor_angle_rad[keep])))))
    expect = {
        "projection_model": model.name,
        "bands": [0, 5],
        "frames_used": keep.size,
        "duplicates_dropped": 3,
        "gap_rows": gap_rows,
        "off_facet_rows": 0,
        "replaced_elements": 0,
        "white": "static",
    }
    for k, v in expect.items():
        assert cube.attrs[k] == v, k
    assert cube.attrs["angle_step_rad"] == pytest.approx(step, rel=1e-12)
    assert cube.attrs["geometry"] == G.to_dict()
    assert cube.wavelength_nm.dtype == np.float64
    np.testing.assert_array_equal(cube.wavelength_nm, wl32[0:5:2].astype(np.float64))
    raw = assemble_raw(s, bands=slice(0, 5, 2))
    assert raw.attrs["bands"] == [0, 5] and raw.attrs["frames_used"] == keep.size and raw.attrs["white"] == "static"
    assert raw.attrs["gap_rows"] == int(raw.masks["gap"].any(axis=1).sum()) > 0
    assert raw.wavelength_nm.dtype == np.float64 and raw.u_px.dtype == np.float64
    np.testing.assert_array_equal(raw.u_px, np.arange(G.width_px))
    s.white_motor_angle_rad = np.linspace(*G.theta_range_rad, s.white.shape[0])
    assert reconstruct(s).attrs["white"] == "sweep" and assemble_raw(s).attrs["white"] == "sweep"


def test_the_given_calibration_and_options_are_used():
    from spectralgrasp.cube.radiometry import RadiometryOptions, calibrate_radiometry

    scan = _linear_scan()
    half = calibrate_radiometry(scan.dark, scan.white, scan.saturation_dn, white_reflectance=np.full(5, 0.5))
    np.testing.assert_allclose(
        reconstruct(scan, calibration=half).reflectance, 0.5 * reconstruct(scan).reflectance, rtol=1e-6
    )
    np.testing.assert_allclose(
        assemble_raw(scan, calibration=half).reflectance, 0.5 * assemble_raw(scan).reflectance, rtol=1e-6
    )
    # options.radiometry: an element at 30 % of the white signal is dead only above dead_fraction 0.3
    white = scan.white.copy()
    white[:, 1, 9] = DARK + 0.3 * (WHITE - DARK)
    scan.white = white
    strict = ReconstructOptions(radiometry=RadiometryOptions(dead_fraction=0.4))
    assert not assemble_raw(scan).masks["repaired"].any() and not reconstruct(scan).masks["repaired"].any()
    assert assemble_raw(scan, options=strict).masks["repaired"][:, 9].all()
    assert reconstruct(scan, options=strict).masks["repaired"].any()
    # the duplicate tolerance: frames 0.3 step after others are repeats at 0.5, not at the default 0.05
    extra = np.arange(10, 20)
    s = RawScan(
        np.r_[scan.frames, scan.frames[extra]],
        np.r_[scan.motor_angle_rad, scan.motor_angle_rad[extra] + 0.3 * G.theta_step_rad],
        np.r_[scan.timestamp_s, scan.timestamp_s[extra]],
        scan.wavelength_nm,
        scan.dark,
        scan.white,
        geometry=G,
    )
    assert reconstruct(s).attrs["duplicates_dropped"] == 0
    assert reconstruct(s, options=ReconstructOptions(duplicate_tolerance_steps=0.5)).attrs["duplicates_dropped"] == 10


def test_errors_name_the_caller_and_the_problem():
    from spectralgrasp.cube.radiometry import calibrate_radiometry
    from spectralgrasp.errors import ScanFormatError

    scan = _linear_scan()
    scan.saturation_dn = 70000
    with pytest.raises(ScanFormatError, match=r"^reconstruct: field 'saturation_dn'"):
        reconstruct(scan)
    with pytest.raises(ScanFormatError, match=r"^assemble_raw: field 'saturation_dn'"):
        assemble_raw(scan)
    scan.saturation_dn = 4095
    other = calibrate_radiometry(scan.dark[:, :3], scan.white[:, :3], 4095)
    with pytest.raises(StreamError, match=r"calibration is for frames \(3, 48\), the scan's are \(5, 48\)"):
        reconstruct(scan, calibration=other)
    with pytest.raises(ValueError, match="must be a slice of sensor rows"):
        reconstruct(scan, bands=[1, 2])
    with pytest.raises(ValueError, match="increasing wavelength order"):
        reconstruct(scan, bands=slice(4, 1, -1))
    g1 = PrismGeometry(width_px=1, rows=10)
    one = RawScan(
        np.full((4, 2, 1), 1000, np.uint16),
        np.linspace(0.7, 0.2, 4),
        np.arange(4.0),
        np.array([500.0, 600.0]),
        np.full((1, 2, 1), 100, np.uint16),
        np.full((1, 2, 1), 3100, np.uint16),
        geometry=g1,
    )
    with pytest.raises(StreamError, match="1 pixel wide; interpolation along the slit needs at least 2"):
        assemble_raw(one)
    g2 = PrismGeometry(width_px=2, rows=10)  # two pixels are enough
    two = RawScan(
        np.full((12, 2, 2), 1600, np.uint16),
        np.linspace(*g2.theta_range_rad, 12)[::-1],
        np.arange(12.0),
        np.array([500.0, 600.0]),
        np.full((1, 2, 2), 100, np.uint16),
        np.full((1, 2, 2), 3100, np.uint16),
        geometry=g2,
    )
    np.testing.assert_allclose(assemble_raw(two).reflectance, 0.5, atol=1e-6)


def _sweep_scan(saturation_dn=4000) -> RawScan:
    """A scan with a white sweep, a grey panel grade, an element that only a strict dead fraction
    kills, one value at a non-default saturation, and frames 0.3 step after others."""
    scan = _linear_scan(jitter=0.2)
    f = scan.frames.copy()
    f[20, 2, 30] = saturation_dn
    white = np.concatenate([scan.white, scan.white - 200]).astype(np.uint16)
    white[:, 1, 9] = DARK + 0.3 * (WHITE - DARK)
    extra = np.arange(50, 56)
    return RawScan(
        np.r_[f, f[extra]],
        np.r_[scan.motor_angle_rad, scan.motor_angle_rad[extra] + 0.3 * G.theta_step_rad],
        np.r_[scan.timestamp_s, scan.timestamp_s[extra]],
        scan.wavelength_nm,
        scan.dark,
        white,
        geometry=G,
        saturation_dn=saturation_dn,
        white_motor_angle_rad=np.linspace(*G.theta_range_rad, 6),
        white_reflectance=np.linspace(0.9, 0.99, 5),
    )


def test_the_stream_keeps_the_white_sweep_panel_saturation_and_options():
    from _same import assert_same

    from spectralgrasp.cube.radiometry import RadiometryOptions

    s = _sweep_scan()
    opts = ReconstructOptions(duplicate_tolerance_steps=0.5, radiometry=RadiometryOptions(dead_fraction=0.4))
    st_ = StreamingReconstructor(
        G,
        s.wavelength_nm,
        s.dark,
        s.white,
        saturation_dn=s.saturation_dn,
        white_motor_angle_rad=s.white_motor_angle_rad,
        white_reflectance=s.white_reflectance,
        capacity=300,
        options=opts,
    )
    for k in range(s.n_frames):
        st_.push(s.frames[k], float(s.motor_angle_rad[k]), float(s.timestamp_s[k]))
    assert_same(st_.to_scan(), s)
    grid = MetricGrid(np.linspace(-60, 80, 37), np.linspace(-150, 120, 53))
    for kw in ({}, {"grid": grid, "bands": slice(1, 4)}):
        a, b = st_.finalize(**kw), reconstruct(s, options=opts, **kw)
        np.testing.assert_array_equal(a.reflectance, b.reflectance)
        for k in b.masks:
            np.testing.assert_array_equal(a.masks[k], b.masks[k])
        assert a.attrs == b.attrs
        if not kw:
            assert a.masks["saturated"].any() and a.masks["repaired"].any()
            # they matter: the same frames with the default options differ
            assert not np.array_equal(a.reflectance, reconstruct(s).reflectance, equal_nan=True)
    assert a.shape == (53, 37, 3) and a.attrs["white"] == "sweep" and a.attrs["duplicates_dropped"] >= 6


def test_stream_defaults_capacity_saturation_and_reuse():
    scan = _linear_scan(jitter=0.2)
    st_ = StreamingReconstructor(G, scan.wavelength_nm, scan.dark, scan.white)
    assert st_.capacity == 2 * G.rows  # room for a sweep with run-in and jitter
    f = scan.frames.copy()
    f[10, 3, 4] = 4095  # a 12-bit sensor's ceiling: saturated by default
    for k in range(scan.n_frames):
        st_.push(f[k], float(scan.motor_angle_rad[k]), float(scan.timestamp_s[k]))
    assert st_.finalize().masks["saturated"].any()
    for k in range(2 * G.rows - scan.n_frames):
        st_.push(f[k % scan.n_frames], 0.4, 0.0)
    with pytest.raises(StreamError, match=rf"stream buffer full \({2 * G.rows} frames\)"):
        st_.push(f[0], 0.4, 0.0)
    # reset: the next sweep starts empty and reuses the buffer
    st_.reset()
    keep = np.r_[0:30, 60 : scan.n_frames]
    for k in keep:
        st_.push(scan.frames[k], float(scan.motor_angle_rad[k]), float(scan.timestamp_s[k]))
    assert st_.n_frames == st_.to_scan().n_frames == keep.size
    batch = reconstruct(
        RawScan(
            scan.frames[keep],
            scan.motor_angle_rad[keep],
            scan.timestamp_s[keep],
            scan.wavelength_nm,
            scan.dark,
            scan.white,
            geometry=G,
        )
    )
    np.testing.assert_array_equal(st_.finalize().reflectance, batch.reflectance)
    # two frames are enough to finalize (most rows are then gaps)
    st_.reset()
    for k in (40, 41):
        st_.push(scan.frames[k], float(scan.motor_angle_rad[k]), float(scan.timestamp_s[k]))
    two = st_.finalize()
    assert two.masks["gap"].any() and two.valid.any()
    with pytest.raises(StreamError, match="4 wavelengths for 5 spectral rows"):
        StreamingReconstructor(G, scan.wavelength_nm[:4], scan.dark, scan.white)
    with pytest.raises(StreamError, match="capacity must be >= 2 frames, got 1"):
        StreamingReconstructor(G, scan.wavelength_nm, scan.dark, scan.white, capacity=1)
    with pytest.raises(StreamError, match=r"frame shape \(2, 48\), expected \(5, 48\)"):
        st_.push(scan.frames[0, :2], 0.5, 0.0)
