"""Calibration and test targets (sim.targets)."""

import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from spectralgrasp.errors import FieldError
from spectralgrasp.sim.scene import Scene
from spectralgrasp.sim.targets import (
    USAF1951,
    Checkerboard,
    DotGrid,
    FlatPanel,
    make_target,
    spectralon_r90,
    usaf_line_width_mm,
)

WL = np.array([450.0, 550.0, 700.0, 900.0])


def test_dot_grid_target_json_matches_the_spec():
    t = make_target("dot-grid")
    d = t.calibration_target
    assert d == {
        "kind": "dot_grid",
        "rows": 13,
        "cols": 9,
        "pitch_mm": 35.0,
        "dot_diameter_mm": 12.0,
        "center_mm": [0.0, 5.0],
    }
    assert json.loads(json.dumps(d)) == d
    assert isinstance(d["rows"], int) and isinstance(d["pitch_mm"], float)
    # The grid lies inside the default metric grid (x +-155, y -248..258) with the dots whole.
    c = t.dot_centers_mm()
    r = 0.5 * d["dot_diameter_mm"]
    assert c[:, 0].min() - r > -155 and c[:, 0].max() + r < 155
    assert c[:, 1].min() - r > -248 and c[:, 1].max() + r < 258


def test_dot_grid_is_bright_dots_on_dark_ground():
    t = DotGrid(rows=3, cols=4, pitch_mm=20.0, dot_diameter_mm=8.0, center_mm=(5.0, -3.0))
    c = t.dot_centers_mm()
    assert c.shape == (12, 2)
    on = t.reflectance_at(c[:, 0], c[:, 1], WL)
    edge = t.reflectance_at(c[:, 0] + 3.9, c[:, 1], WL)
    off = t.reflectance_at(c[:, 0] + 10.0, c[:, 1] + 10.0, WL)
    assert np.all(on == pytest.approx(0.80)) and np.all(edge == pytest.approx(0.80))
    assert np.all(off == pytest.approx(0.04))
    assert on.dtype == np.float32 and on.shape == (12, 4)


def test_checkerboard_alternates():
    t = Checkerboard(rows=4, cols=4, square_mm=10.0, center_mm=(0.0, 0.0))
    x = np.array([-15.0, -5.0, 5.0, 15.0])
    r = t.reflectance_at(x, np.full(4, -15.0), WL)[:, 0]
    assert np.allclose(r, [0.04, 0.80, 0.04, 0.80])


def test_usaf_geometry_follows_mil_std_150a():
    assert usaf_line_width_mm(0, 1) == pytest.approx(0.5)
    assert usaf_line_width_mm(-2, 1) == pytest.approx(2.0)
    assert usaf_line_width_mm(2, 6) == pytest.approx(1 / (2 * 2 ** (2 + 5 / 6)))
    chart = make_target("usaf")
    els = chart.elements()
    assert len(els) == 5 * 6 * 2
    for el in els:
        w = el["line_width_mm"]
        x, y = el["center_mm"]
        across = np.array([1.0, 0.0]) if el["orientation"] == "bars_along_y" else np.array([0.0, 1.0])
        along = across[::-1]
        bars = [np.array([x, y]) + k * w * across for k in (-2, 0, 2)]
        gaps = [np.array([x, y]) + k * w * across for k in (-1, 1)]
        ends = [np.array([x, y]) + 2 * w * along * s for s in (-1, 1)]  # inside the 5w bar length
        outside = [np.array([x, y]) + 3.0 * w * across * s for s in (-1, 1)]
        for p, expect in [(p, 0.8) for p in bars + ends] + [(p, 0.04) for p in gaps]:
            assert chart.reflectance_at(p[:1], p[1:], WL)[0, 0] == pytest.approx(expect), (el, p)
        for p in outside:  # beyond the outer bars: ground (or a neighbouring bar is > w away)
            assert chart.reflectance_at(p[:1], p[1:], WL)[0, 0] == pytest.approx(0.04), (el, p)


@settings(max_examples=25, deadline=None)
@given(angle=st.floats(-0.5, 0.5), cx=st.floats(-20, 20), cy=st.floats(-20, 20))
def test_usaf_bucket_lookup_matches_brute_force(angle, cx, cy):
    chart = USAF1951(center_mm=(cx, cy), orientation_rad=angle, groups=(-1, 0, 1, 2))
    rng = np.random.default_rng(0)
    x = rng.uniform(cx - 45, cx + 45, 20000)
    y = rng.uniform(cy - 45, cy + 45, 20000)
    got = chart.reflectance_at(x, y, WL[:1])[:, 0] > 0.5
    c, s = np.cos(angle), np.sin(angle)
    u, v = c * (x - cx) + s * (y - cy), -s * (x - cx) + c * (y - cy)
    r = chart._rects.rects
    want = np.zeros(x.size, bool)
    for a, b, lo, hi in r:
        want |= (u >= a) & (u < b) & (v >= lo) & (v < hi)
    np.testing.assert_array_equal(got, want)


def test_fiducials_stand_clear_of_the_bars():
    chart = USAF1951()
    els = chart.elements()
    half = 0.5 * chart.fiducial_mm
    for f in chart.fiducials_mm():
        for el in els:
            d = np.abs(np.subtract(el["center_mm"], f)) - 2.5 * el["line_width_mm"] - half
            assert d.max() > 5.0


def test_panel_and_spectralon():
    wl, r = spectralon_r90()
    assert wl[0] <= 400 and wl[-1] >= 1700
    inside = (wl >= 400) & (wl <= 1000)
    assert np.all((r[inside] > 0.9) & (r[inside] < 1.0))
    p = FlatPanel(reflectance=(wl, r))
    out = p.reflectance_at(np.zeros(3), np.zeros(3), WL)
    np.testing.assert_allclose(out[0], np.interp(WL, wl, r), rtol=1e-6)
    np.testing.assert_array_equal(p.uniform_reflectance(WL), out[0])
    with pytest.raises(FieldError):
        FlatPanel(reflectance=3.0).reflectance_at(np.zeros(1), np.zeros(1), WL)


@pytest.mark.parametrize("name", ["panel", "dot-grid", "checkerboard", "usaf"])
def test_named_targets_are_scenes(name):
    t = make_target(name)
    assert isinstance(t, Scene)
    out = t.reflectance_at(np.array([0.0, 10.0]), np.array([0.0, -10.0]), WL)
    assert out.shape == (2, 4) and out.dtype == np.float32


def test_unknown_target_names_the_choices():
    with pytest.raises(FieldError, match="dot-grid"):
        make_target("dotgrid")


def test_textiles_target_comes_from_the_world_package():
    t = make_target("textiles", seed=1)
    assert isinstance(t, Scene)
