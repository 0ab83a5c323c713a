"""Bad-pixel replacement: dead / hot sensor elements are replaced by their spatial neighbours in
the same band, per frame; the pixels that used them are `repaired` and stay valid."""

import dataclasses

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from spectralgrasp.cube.geometry import ExactModel, PrismGeometry, default_grid
from spectralgrasp.cube.radiometry import COLUMN_DEAD, COLUMN_REPAIRED, bad_pixel_replacement
from spectralgrasp.cube.reconstruct import StreamingReconstructor, assemble_raw, reconstruct
from spectralgrasp.cube.scanfile import RawScan

G = PrismGeometry(width_px=48, rows=100, nadir_pixel_mm=0.6067 * 512 / 48, optical_center_px=23.5)
DARK, WHITE, SAT = 100.0, 3100.0, 4095
N_BANDS = 6
# (band, column) of the dead elements used below: isolated, an adjacent pair, both sensor ends,
# and one hot element (stuck at saturation).
DEAD = [(1, 5), (2, 20), (2, 21), (3, 0), (0, 47)]
HOT = (4, 30)


def _linear_r(theta, u, b, g=G):
    """Reflectance linear in (theta, u, band): interpolating between two columns is exact."""
    lo, hi = g.theta_range_rad
    return 0.2 + 0.4 * (theta - lo) / (hi - lo) + 0.3 * u / (g.width_px - 1) + 0.02 * b


def _scan(jitter=0.2, seed=0) -> RawScan:
    """A linear scene with the DEAD elements (no signal in the white) and the HOT one (stuck at
    saturation in every frame, dark and white included)."""
    rng = np.random.default_rng(seed)
    lo, hi = G.theta_range_rad
    n = G.rows
    step = (hi - lo) / (n - 1)
    theta = np.linspace(hi + step, lo - step, n + 2) + rng.normal(0, jitter * step, n + 2)
    r = _linear_r(theta[:, None, None], np.arange(G.width_px)[None, None, :], np.arange(N_BANDS)[None, :, None])
    frames = np.rint(DARK + r * (WHITE - DARK)).astype(np.uint16)
    dark = np.full((3, N_BANDS, G.width_px), DARK, np.uint16)
    white = np.full((3, N_BANDS, G.width_px), WHITE, np.uint16)
    for b, u in DEAD:
        white[:, b, u] = DARK
        frames[:, b, u] = 0  # a dead element reads nothing useful
    for arr in (frames, dark, white):
        arr[:, HOT[0], HOT[1]] = SAT
    return RawScan(
        frames=frames,
        motor_angle_rad=theta,
        timestamp_s=np.linspace(0, 2, n + 2),
        wavelength_nm=np.linspace(450, 900, N_BANDS),
        dark=dark,
        white=white,
        geometry=G,
    )


def _bad_columns() -> np.ndarray:
    cols = np.zeros(G.width_px, dtype=bool)
    for _, u in DEAD + [HOT]:
        cols[u] = True
    return cols


# --- the replacement table --------------------------------------------------------------------


@settings(max_examples=60, deadline=None)
@given(bands=st.integers(1, 5), width=st.integers(1, 30), p=st.floats(0.0, 1.0), seed=st.integers(0, 2**31 - 1))
def test_replacement_table_matches_a_brute_force_search(bands, width, p, seed):
    dead = np.random.default_rng(seed).random((bands, width)) < p
    rep = bad_pixel_replacement(dead)
    state = np.zeros(width, dtype=np.uint8)
    for b in range(bands):
        good = np.flatnonzero(~dead[b])
        for u in range(width):
            if not dead[b, u]:
                exp = (u, u, 0.0)
            elif good.size == 0:
                exp = (-1, -1, 0.0)
                state[u] |= COLUMN_DEAD
            else:
                left, right = good[good < u], good[good > u]
                if left.size and right.size:
                    lo, hi = left[-1], right[0]
                    exp = (lo, hi, (u - lo) / (hi - lo))
                else:
                    one = left[-1] if left.size else right[0]
                    exp = (one, one, 0.0)
                state[u] |= COLUMN_REPAIRED
            assert (rep.lo_px[b, u], rep.hi_px[b, u]) == exp[:2]
            assert rep.w[b, u] == pytest.approx(exp[2], abs=1e-7)
        np.testing.assert_array_equal(rep.cols[rep.band_start[b] : rep.band_start[b + 1]], np.flatnonzero(dead[b]))
    np.testing.assert_array_equal(rep.column_state, state)
    assert rep.n_replaced == dead.sum()


# --- reconstruction ---------------------------------------------------------------------------


def test_dead_and_hot_elements_are_replaced_on_the_motor_angle_grid():
    scan = _scan()
    raw = assemble_raw(scan)
    assert raw.valid.all() and not raw.masks["dead"].any() and not raw.masks["saturated"].any()
    # exactly the sensor columns with a replaced element are repaired, in every row
    np.testing.assert_array_equal(raw.masks["repaired"], np.broadcast_to(_bad_columns(), raw.valid.shape))
    exp = _linear_r(raw.theta_rad[:, None, None], raw.u_px[None, :, None], np.arange(N_BANDS)[None, None, :])
    got = raw.reflectance
    # interior elements: linear in u, so their neighbours' interpolation is the truth (to DN rounding)
    for b, u in [(1, 5), (2, 20), (2, 21), HOT]:
        np.testing.assert_allclose(got[:, u, b], exp[:, u, b], atol=2.5e-4)
    # at the sensor's ends only one neighbour exists: its value is used
    np.testing.assert_array_equal(got[:, 0, 3], got[:, 1, 3])
    np.testing.assert_array_equal(got[:, 47, 0], got[:, 46, 0])
    # every good element is untouched
    good = np.ones((G.width_px, N_BANDS), dtype=bool)
    for b, u in DEAD + [HOT]:
        good[u, b] = False
    np.testing.assert_allclose(got[:, good], exp[:, good], atol=2.5e-4)


def test_the_corrected_cube_has_no_invalid_curves_and_marks_exactly_the_repaired_pixels():
    scan = _scan()
    model = ExactModel(G)
    grid = default_grid(model)
    cube = reconstruct(scan, model=model, grid=grid)
    assert cube.valid.all()
    theta = model.theta_for_y(grid.y_mm)
    u = np.clip(model.u_for_x(grid.x_mm[None, :], theta[:, None]), 0, G.width_px - 1)
    c = np.minimum(np.floor(u).astype(int), G.width_px - 2)
    w = u - c
    bad = _bad_columns()
    expect = ((w < 1) & bad[c]) | ((w > 0) & bad[c + 1])
    assert expect.any() and (~expect).any()
    np.testing.assert_array_equal(cube.masks["repaired"], expect)
    truth = _linear_r(theta[:, None, None], u[:, :, None], np.arange(N_BANDS)[None, None, :])
    # all bands but 0 and 3 (one-sided at the sensor ends) are exact to DN rounding
    inner = [1, 2, 4, 5]
    np.testing.assert_allclose(cube.reflectance[..., inner], truth[..., inner], atol=2.5e-4)
    # at the ends the neighbour's value is off by at most one column of the gradient
    slope = 0.3 / (G.width_px - 1)
    assert np.abs(cube.reflectance[..., [0, 3]] - truth[..., [0, 3]]).max() <= slope + 2.5e-4


def test_a_saturated_neighbour_used_for_the_replacement_makes_the_pixel_invalid():
    scan = _scan(jitter=0.0)
    f = scan.frames.copy()
    f[30, 1, 6] = SAT  # the right-hand neighbour of the dead element (1, 5), in one frame
    scan.frames = f
    raw = assemble_raw(scan)
    sat = raw.masks["saturated"]
    assert sat[:, 6].any()
    # the replaced element read that value: same rows saturated at column 5, and nowhere else
    np.testing.assert_array_equal(sat[:, 5], sat[:, 6])
    assert sat.sum() == 2 * sat[:, 6].sum()
    np.testing.assert_array_equal(raw.valid, ~sat)
    assert np.isnan(raw.reflectance[sat]).all()


def test_a_whole_dead_band_stays_nan_and_invalid():
    scan = _scan()
    white = scan.white.copy()
    white[:, 2, :] = DARK  # no good element anywhere in spectral row 2
    scan.white = white
    raw = assemble_raw(scan)
    assert not raw.valid.any() and raw.masks["dead"].all()
    assert np.isnan(raw.reflectance).all()
    cube = reconstruct(scan)
    assert not cube.valid.any() and np.isnan(cube.reflectance).all()
    # without that band the rest is fine
    other = reconstruct(scan, bands=slice(3, 6))
    assert other.valid.all() and other.masks["repaired"].any()


def test_streaming_equals_batch_with_dead_elements():
    scan = _scan(jitter=0.3)
    keep = np.setdiff1d(np.arange(scan.n_frames), np.r_[40:44])  # and a gap
    s = RawScan(
        scan.frames[keep],
        scan.motor_angle_rad[keep],
        scan.timestamp_s[keep],
        scan.wavelength_nm,
        scan.dark,
        scan.white,
        geometry=G,
    )
    stream = StreamingReconstructor(G, s.wavelength_nm, s.dark, s.white, saturation_dn=s.saturation_dn, capacity=300)
    for k in range(s.n_frames):
        stream.push(s.frames[k], float(s.motor_angle_rad[k]), float(s.timestamp_s[k]))
    for bands in (None, slice(1, 5)):
        a = stream.finalize(bands=bands)
        b = reconstruct(s, bands=bands)
        np.testing.assert_array_equal(a.reflectance, b.reflectance)
        np.testing.assert_array_equal(a.valid, b.valid)
        assert set(a.masks) == set(b.masks)
        for k in b.masks:
            np.testing.assert_array_equal(a.masks[k], b.masks[k])
        assert b.masks["repaired"].any() and b.masks["gap"].any()


# --- through the simulator ----------------------------------------------------------------------


class _Gradient:
    """A grey ramp along x (the slit): smooth, so the replacement should recover it."""

    def value(self, x_mm):
        return np.clip(0.45 + 0.35 * np.asarray(x_mm, dtype=np.float64) / 150.0, 0.1, 0.8)

    def reflectance_at(self, x_mm, y_mm, wavelength_nm):
        v = self.value(np.asarray(x_mm).ravel()).astype(np.float32)
        return np.repeat(v[:, None], np.size(wavelength_nm), axis=1)


def test_simulated_camera_with_bad_elements_gives_a_complete_cube():
    from spectralgrasp.devices import sim_prism
    from spectralgrasp.sim import rig as rig_mod

    camera = dataclasses.replace(rig_mod.QUICK, n_dead=6, n_hot=3, unit_seed=11)
    rig = rig_mod.AsBuiltRig(camera=camera)  # no assembly errors: the nominal geometry is the truth
    scene = _Gradient()
    scan = sim_prism.simulate_scan(scene, seed=2, rig=rig, drop_rate=0.0, duplicate_rate=0.0)
    cube = reconstruct(scan)
    assert cube.attrs["replaced_elements"] >= 9
    # no invalid curves: every pixel is valid, the bad elements' pixels are repaired
    assert cube.valid.all()
    rep = cube.masks["repaired"]
    assert rep.any(axis=0).sum() >= 9  # whole output columns draw on replaced elements
    truth = scene.value(cube.x_mm)[None, :, None]
    err = cube.reflectance - truth
    # repaired pixels are as close to the truth as the others (noise, blur, white panel)
    rms_rep = np.sqrt(np.mean(err[rep] ** 2))
    rms_ok = np.sqrt(np.mean(err[~rep] ** 2))
    assert rms_rep <= 1.5 * rms_ok and rms_rep < 0.02
