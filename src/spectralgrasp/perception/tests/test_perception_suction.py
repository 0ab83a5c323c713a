"""Suction points: the footprint lies wholly on the visible target, or there is none and a reason."""

import numpy as np

from spectralgrasp.perception.objects import Grid, ObjectConfig, detect_objects
from spectralgrasp.perception.suction import SuctionConfig, cover_mask, footprint_on, suction_candidates
from spectralgrasp.perception.types import PixelProbabilities

PX = 0.6
SHAPE = (200, 200)
GRID = Grid(np.arange(SHAPE[1]) * PX, np.arange(SHAPE[0]) * PX)


def _objects(labels):
    C = 2
    m = labels > 0
    p = np.full(SHAPE + (C,), np.nan, np.float32)
    p[m] = (0.95, 0.05)
    return detect_objects(labels, PixelProbabilities(p, m, ("x", "y")), GRID, ObjectConfig(split_min_fraction=0.99))


def test_l_shaped_piece_footprint_on_the_piece_where_the_centroid_fails():
    labels = np.zeros(SHAPE, np.int32)
    # an L of 36 mm wide arms, 96 mm long: its centroid lies in the notch, near the inner corner
    labels[20:180, 20:80] = 1
    labels[120:180, 20:180] = 1
    objs, out = _objects(labels)
    o = objs[0]
    cfg = SuctionConfig(cup_diameter_mm=30.0)
    cands, why = suction_candidates(o, GRID, cfg)
    assert cands and why == ""
    for c in cands:
        assert c.footprint_fits and footprint_on(o.mask, c.xy_mm, GRID, cfg.cup_diameter_mm)
    assert [c.score for c in cands] == sorted((c.score for c in cands), reverse=True)
    # the paper's centroid: footprint not on the piece -> no point, and the reason says so
    cands_c, why_c = suction_candidates(o, GRID, SuctionConfig(method="centroid"))
    assert not footprint_on(o.mask, o.centroid_mm, GRID, 30.0)
    assert cands_c == () and "centroid" in why_c


def test_partly_covered_piece_point_on_its_visible_part_away_from_the_cover():
    labels = np.zeros(SHAPE, np.int32)
    labels[20:140, 20:140] = 1  # a 72 mm piece...
    labels[60:180, 90:190] = 2  # ...with another lying across a good part of it
    objs, out = _objects(labels)
    under = next(o for o in objs if o.object_id == 1)
    assert under.covered_by == (2,)
    cfg = SuctionConfig(cup_diameter_mm=20.0, cover_margin_mm=3.0)
    cover = cover_mask(out, under.covered_by)
    cands, why = suction_candidates(under, GRID, cfg, cover)
    assert cands, why
    for c in cands:
        assert footprint_on(under.mask, c.xy_mm, GRID, 20.0)
        # at least the cup radius + the cover margin from the piece on top
        rr, cc = np.nonzero(cover)
        d = np.hypot(GRID.x_mm[cc] - c.xy_mm[0], GRID.y_mm[rr] - c.xy_mm[1]).min()
        assert d >= 10.0 + 3.0
    # the centre of the whole piece (what a detector seeing through the cover would pick) is under it
    assert out[80, 80] == 1 and out[100, 100] == 2
    # the pipeline hands the cover as a function of the window: the same points
    from spectralgrasp.perception.suction import cover_window

    assert suction_candidates(under, GRID, cfg, cover_window(out, under.covered_by)) == (cands, why)
    assert cover_window(out, ()) is None


def test_piece_too_small_for_the_cup_has_no_point_and_a_reason():
    labels = np.zeros(SHAPE, np.int32)
    labels[50:90, 50:90] = 1  # 24 mm square: a 30 mm cup cannot sit on it
    objs, _ = _objects(labels)
    cands, why = suction_candidates(objs[0], GRID, SuctionConfig(cup_diameter_mm=30.0))
    assert cands == ()
    assert "does not fit" in why and "30 mm" in why
    # a smaller cup fits
    cands, why = suction_candidates(objs[0], GRID, SuctionConfig(cup_diameter_mm=15.0))
    assert cands and cands[0].footprint_fits


def test_footprint_on_checks_every_pixel_of_the_disk():
    m = np.zeros(SHAPE, bool)
    m[50:150, 50:150] = True
    assert footprint_on(m, (GRID.x_mm[100], GRID.y_mm[100]), GRID, 30.0)
    m[100, 120] = False  # one hole 12 mm from the centre
    assert not footprint_on(m, (GRID.x_mm[100], GRID.y_mm[100]), GRID, 30.0)
    assert footprint_on(m, (GRID.x_mm[100], GRID.y_mm[100]), GRID, 20.0)
