"""Ray tracing through the as-built PRISM (sim.optics)."""

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from spectralgrasp.sim import optics
from spectralgrasp.sim.rig import QUICK, AsBuiltRig, Lens, as_built, nominal_geometry

PERFECT = AsBuiltRig()
BUILT = as_built()
LO, HI = math.pi / 20, math.pi / 4  # one facet, paper convention


@pytest.mark.parametrize("rig", [PERFECT, BUILT, as_built(seed=3)], ids=["perfect", "as-built", "seed3"])
def test_principal_ray_at_nadir_hits_the_origin(rig):
    frame = optics.table_frame(rig)
    hits = optics.trace(rig, frame.theta_nadir_rad, rig.optical_center_px, 0.0)
    assert hits.hit[0]
    assert abs(hits.x_mm[0]) < 1e-9 and abs(hits.y_mm[0]) < 1e-9
    # The frame is orthonormal and its origin lies on the table plane.
    axes = np.stack([frame.x_axis, frame.y_axis, frame.normal])
    np.testing.assert_allclose(axes @ axes.T, np.eye(3), atol=1e-12)
    assert abs((frame.origin_mm - [0, 0, rig.table_height_z_mm]) @ frame.normal) < 1e-9


def test_nominal_nadir_is_the_geometry_docstrings_frame():
    frame = optics.table_frame(PERFECT)
    g = nominal_geometry(PERFECT)
    assert frame.theta_nadir_rad == pytest.approx(g.theta_nadir_rad, abs=1e-12)
    # Origin below the nadir reflection point, working_height below the optical axis.
    y_m = (g.apothem_mm - g.camera_axis_height_mm * math.sin(-math.pi / 4)) / math.cos(-math.pi / 4)
    np.testing.assert_allclose(frame.origin_mm, [0.0, y_m, g.camera_axis_height_mm - g.working_height_mm], atol=1e-9)


@pytest.mark.parametrize("rig", [PERFECT, BUILT], ids=["perfect", "as-built"])
def test_central_pixel_y_is_monotonic_over_the_facet(rig):
    theta = np.linspace(LO - 0.01, HI + 0.01, 2001)
    hits = optics.trace(rig, theta, rig.optical_center_px, 0.0)
    assert hits.hit.all()
    # The facet in use (index 0) is one contiguous range of angles covering almost all of [LO, HI]:
    # as-built errors (camera height, pitch) move the vertex crossings by a fraction of a degree.
    on = np.flatnonzero(hits.facet == 0)
    assert np.all(np.diff(on) == 1)
    assert theta[on[-1]] - theta[on[0]] > math.radians(35.0)
    assert abs(theta[on[0]] - LO) < math.radians(1.0) and abs(theta[on[-1]] - HI) < math.radians(1.0)
    # y increases as theta decreases (gamma = 3 pi / 10 - 2 theta).
    assert np.all(np.diff(hits.y_mm[on]) < 0)


def test_sweep_covers_plus_minus_36_degrees():
    theta = np.array([LO + 1e-6, HI - 1e-6])
    r = optics.trace_rig(PERFECT, theta, PERFECT.optical_center_px, 0.0)
    d = r[:, 6:9]
    gamma = np.degrees(np.arctan2(d[:, 1], -d[:, 2]))  # off the downward vertical, towards +y
    np.testing.assert_allclose(gamma, [36.0, -36.0], atol=1e-3)


@settings(max_examples=40, deadline=None)
@given(
    theta=st.floats(LO + 0.01, HI - 0.01),
    u=st.floats(0, 511),
    v=st.floats(-0.5, 0.5),
    px=st.floats(-0.7, 0.7),
    py=st.floats(-0.7, 0.7),
)
def test_reflection_obeys_angle_of_incidence_equals_reflection(theta, u, v, px, py):
    r = optics.trace_rig(BUILT, np.array([theta]), np.array([u]), np.array([v]), np.array([[px, py]]))[0]
    assert r[10] >= 0
    cam = BUILT.camera_rotation()
    origin = (
        BUILT.camera_center_mm
        + cam[:, 0] * px * 0.5 * BUILT.focal_length_mm / BUILT.lens.f_number
        + cam[:, 1] * py * 0.5 * BUILT.focal_length_mm / BUILT.lens.f_number
    )
    d_in = r[3:6] - origin
    d_in /= np.linalg.norm(d_in)
    d_out = r[6:9]
    psi = -(theta + math.pi / 10) + 2 * math.pi * r[10] / 10
    n = np.array([0.0, math.cos(psi), math.sin(psi)])
    assert abs(np.linalg.norm(d_out) - 1) < 1e-12
    assert abs(r[3:6] @ n - BUILT.apothem_mm) < 1e-9  # the hit lies on the facet plane
    assert -d_in @ n == pytest.approx(d_out @ n, abs=1e-12)  # equal angles to the normal
    assert np.linalg.norm(np.cross(d_out - d_in, n)) < 1e-12  # in the plane of incidence


def test_perfect_rig_agrees_with_the_exact_model():
    """Two independent derivations: the 3-D tracer and the closed-form planar-mirror model."""
    from spectralgrasp.cube.geometry import ExactModel

    g = nominal_geometry(PERFECT)
    model = ExactModel(g)
    theta = np.linspace(LO + 0.01, HI - 0.01, 15)
    for u in (0.0, 100.0, 255.5, 511.0):
        hits = optics.trace(PERFECT, theta, u, 0.0)
        np.testing.assert_allclose(hits.y_mm, model.y_mm(theta), atol=1e-9)
        np.testing.assert_allclose(hits.x_mm, model.x_mm(np.full(theta.size, u), theta), atol=1e-9)


def test_as_built_errors_move_points_by_millimetres():
    from spectralgrasp.cube.geometry import ExactModel

    model = ExactModel(nominal_geometry(BUILT))
    theta_true = np.linspace(LO + 0.01, HI - 0.01, 15)
    hits = optics.trace(BUILT, theta_true, 255.5, 0.0)
    # The encoder reads theta_true - offset; the nominal model is fed that reading.
    err = np.abs(hits.y_mm - model.y_mm(theta_true - BUILT.encoder_zero_offset_rad))
    assert 0.2 < err.max() < 5.0  # what the geometric calibration has to find


def test_footprint_grows_towards_the_sweep_ends():
    theta = np.array([LO + 0.02, 0.5 * (LO + HI), HI - 0.02])
    u = 255.5
    x0 = optics.trace(BUILT, theta, u, 0.0).x_mm
    x1 = optics.trace(BUILT, theta, u + 1.0, 0.0).x_mm
    width = np.abs(x1 - x0)
    assert width[0] > 1.1 * width[1] and width[2] > 1.1 * width[1]
    # Along y: one frame step (871 rows) lands further apart at the ends too.
    step = (HI - LO) / 870
    y0 = optics.trace(BUILT, theta, u, 0.0).y_mm
    y1 = optics.trace(BUILT, theta - step, u, 0.0).y_mm
    dy = np.abs(y1 - y0)
    assert dy[0] > 1.3 * dy[1] and dy[2] > 1.3 * dy[1]


def test_defocus_blur_follows_the_thin_lens_circle():
    rig = dataclasses.replace(BUILT, lens=Lens(radial_k1=0.0, f_number=2.0))
    frame = optics.table_frame(rig)
    ring = np.stack(
        [np.cos(np.linspace(0, 2 * np.pi, 64, endpoint=False)), np.sin(np.linspace(0, 2 * np.pi, 64, endpoint=False))],
        axis=1,
    )
    spreads = []
    for theta in (frame.theta_nadir_rad, HI - 0.06):  # (closer to the end, part of the pupil sees the next facet)
        h = optics.trace(rig, np.full(64, theta), rig.optical_center_px, 0.0, ring)
        assert np.all(h.facet == 0)
        c = optics.trace(rig, theta, rig.optical_center_px, 0.0)
        spreads.append((np.hypot(h.x_mm - c.x_mm[0], h.y_mm - c.y_mm[0]).max(), c.path_mm[0]))
    (s_nadir, l_nadir), (s_end, l_end) = spreads
    assert s_nadir < 1e-6  # in focus at nadir
    pupil_d = rig.focal_length_mm / rig.lens.f_number
    circle = pupil_d * (l_end - l_nadir) / l_nadir  # blur circle diameter in the plane of focus
    # On the table, tilted by gamma against that plane, the blur is up to 1/cos(gamma) longer.
    assert 0.5 * circle < s_end < 1.5 * circle / math.cos(math.radians(36))


def test_subrays_are_stratified_and_reproducible():
    ss = optics.Supersampling(4, 4)
    a = optics.draw_subrays(PERFECT.with_camera(QUICK), ss, np.arange(10), seed=7)
    b = optics.draw_subrays(PERFECT.with_camera(QUICK), ss, np.arange(10), seed=7)
    np.testing.assert_array_equal(a.u_px, b.u_px)
    # Each time stratum holds n_u sub-rays; times stay inside the exposure.
    assert np.all(np.abs(a.t_frac) <= 0.5)
    strata = np.floor((a.t_frac + 0.5) * 4).astype(int)
    assert all((np.sort(strata[f, u]) == np.repeat(np.arange(4), 4)).all() for f in range(10) for u in range(64))
    assert np.all(np.hypot(a.pupil_xy[..., 0], a.pupil_xy[..., 1]) <= 1.0)
    # Without the Gaussian lens blur, u stays inside its pixel.
    sharp = PERFECT.with_camera(QUICK)
    sharp = dataclasses.replace(sharp, lens=Lens(blur_sigma_px=0.0))
    c = optics.draw_subrays(sharp, ss, np.arange(3), seed=1)
    # (diffraction alone is ~0.01 px for 88 um pixels)
    assert np.all(np.abs(c.u_px - np.arange(64)[None, :, None]) < 0.55)
