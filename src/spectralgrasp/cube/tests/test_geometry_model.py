"""The projection models against the paper's formulas and an independent vector reflection."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from spectralgrasp.cube.geometry import ExactModel, PaperModel, PrismGeometry, default_grid, make_model

G = PrismGeometry()


def test_reference_scan_range_and_fov():
    lo, hi = G.theta_range_rad
    assert lo == pytest.approx(math.pi / 20) and hi == pytest.approx(math.pi / 4)
    assert G.gamma_rad(lo) == pytest.approx(math.pi / 5)
    assert G.gamma_rad(hi) == pytest.approx(-math.pi / 5)
    assert math.degrees(G.fov_rad) == pytest.approx(72.0)
    theta = np.linspace(lo, hi, 7)
    np.testing.assert_allclose(G.gamma_rad(theta), 3 * math.pi / 10 - 2 * theta)


def test_paper_width_scale_is_the_papers_formula():
    theta = np.linspace(*G.theta_range_rad, 11)
    k_paper = np.sqrt(1 + 1 / np.tan(math.pi / 5 + 2 * theta) ** 2)
    np.testing.assert_allclose(PaperModel(G).k(theta), k_paper, rtol=1e-12)
    # and it is the secant of the scanned angle, as the paper's geometry implies
    np.testing.assert_allclose(k_paper, 1 / np.cos(3 * math.pi / 10 - 2 * theta), rtol=1e-12)


def _vector_trace(g: PrismGeometry, theta: float, u: float) -> tuple[float, float]:
    """Independent check: rotate the facet, reflect the pixel's 3-D ray, hit the table."""
    n = g.facets
    psi = -(theta + g.theta_offset_rad + math.pi / n)
    normal = np.array([0.0, math.cos(psi), math.sin(psi)])  # (x, y, z)
    apothem = g.circumradius_mm * math.cos(math.pi / n)
    origin = np.array([0.0, g.camera_distance_mm, g.camera_axis_height_mm])
    # the nadir reflection point (psi = -pi/4) fixes the table frame's y origin
    psi0 = -math.pi / 4
    y_m0 = (apothem - g.camera_axis_height_mm * math.sin(psi0)) / math.cos(psi0)
    l0 = g.camera_distance_mm - y_m0 + g.working_height_mm
    tan_a = (u - g.optical_center_px) * g.nadir_pixel_mm / l0
    d = np.array([tan_a, -1.0, 0.0])
    d /= np.linalg.norm(d)
    t = (apothem - origin @ normal) / (d @ normal)
    p = origin + t * d
    r = d - 2 * (d @ normal) * normal
    z_table = g.camera_axis_height_mm - g.working_height_mm
    q = p + (z_table - p[2]) / r[2] * r
    return float(q[0]), float(q[1] - y_m0)


@pytest.mark.parametrize("theta_frac", [0.0, 0.1, 0.5, 0.77, 1.0])
@pytest.mark.parametrize("u", [0.0, 100.0, 255.5, 511.0])
def test_exact_model_matches_vector_reflection(theta_frac, u):
    g = PrismGeometry(theta_offset_rad=0.002, camera_distance_mm=140.0)
    lo, hi = g.theta_range_rad
    theta = lo + theta_frac * (hi - lo)
    x_ref, y_ref = _vector_trace(g, theta, u)
    m = ExactModel(g)
    assert m.y_mm(np.array(theta)) == pytest.approx(y_ref, abs=1e-9)
    assert m.x_mm(np.array(u), np.array(theta)) == pytest.approx(x_ref, abs=1e-9)


def test_reflection_point_is_the_vertex_at_both_ends():
    # docs/reference-data.md: the optical axis at -(sqrt2/2) r meets the facet chord; at the sweep ends it meets
    # the vertex at -45 deg, so the whole facet is used.
    from spectralgrasp.cube.geometry import _reflection_y

    r = G.circumradius_mm
    for theta in G.theta_range_rad:
        psi = -(theta + math.pi / G.facets)
        assert _reflection_y(G, psi) == pytest.approx(r * math.sqrt(2) / 2)


def test_paper_and_exact_agree_at_nadir_and_differ_by_the_sliding_mirror_point():
    p, e = PaperModel(G), ExactModel(G)
    th = G.row_theta_rad()
    assert p.y_mm(np.array(G.theta_nadir_rad)) == pytest.approx(0.0, abs=1e-9)
    assert e.y_mm(np.array(G.theta_nadir_rad)) == pytest.approx(0.0, abs=1e-9)
    dy = np.abs(p.y_mm(th) - e.y_mm(th))
    assert 4.0 < dy.max() < 6.0  # the reflection point slides ~5 mm along the facet


@settings(max_examples=60, deadline=None)
@given(
    frac=st.floats(0.02, 0.98),
    u=st.floats(0.0, 511.0),
    k1=st.sampled_from([0.0, 0.05, -0.08]),
    name=st.sampled_from(["paper", "exact"]),
)
def test_inverses_round_trip(frac, u, k1, name):
    m = make_model(PrismGeometry(radial_k1=k1), name)
    lo, hi = m.geometry.theta_range_rad
    theta = np.array(lo + frac * (hi - lo))
    y = m.y_mm(theta)
    assert m.theta_for_y(y) == pytest.approx(float(theta), abs=1e-8)
    x = m.x_mm(np.array(u), theta)
    assert m.u_for_x(x, theta) == pytest.approx(u, abs=1e-6)


def test_default_grid_is_seen_by_every_row():
    for name in ("paper", "exact"):
        m = make_model(G, name)
        grid = default_grid(m)
        assert grid.shape == (871, 512)
        theta = m.theta_for_y(grid.y_mm)
        assert np.all(np.isfinite(theta))
        u = m.u_for_x(grid.x_mm[None, :], theta[:, None])
        assert u.min() >= -1e-4 and u.max() <= G.width_px - 1 + 1e-4  # inverse table: ~1e-5 px


def test_with_working_height_keeps_the_lens_angle():
    e1 = ExactModel(G)
    e2 = ExactModel(G.with_working_height(600.0))
    assert e2.tan_per_px == pytest.approx(e1.tan_per_px)


def test_geometry_dict_round_trip_and_bad_values():
    g = PrismGeometry(working_height_mm=400.0, theta_offset_rad=0.001)
    assert PrismGeometry.from_dict(g.to_dict()) == g
    with pytest.raises(ValueError, match="working_height_mm"):
        PrismGeometry(working_height_mm=-1.0)
