"""Objects: aggregation over multi-part masks, abstain, heap split, pose, covered."""

import math

import numpy as np

from spectralgrasp.perception.objects import Grid, ObjectConfig, detect_objects, pose_of_mask
from spectralgrasp.perception.types import PixelProbabilities

LABELS = ("a", "b", "c")
SHAPE = (120, 160)
GRID = Grid(np.arange(SHAPE[1]) * 0.5, np.arange(SHAPE[0]) * 0.5)  # 0.5 mm pixels


def _probs(cls_img: np.ndarray, p_top: float = 0.9) -> PixelProbabilities:
    """Pixels of class k get p_top on k and the rest spread evenly; -1 = not classified."""
    C = len(LABELS)
    p = np.full(SHAPE + (C,), (1 - p_top) / (C - 1), np.float32)
    for k in range(C):
        p[cls_img == k, k] = p_top
    m = cls_img >= 0
    p[~m] = np.nan
    return PixelProbabilities(p, m, LABELS)


def test_mask_in_two_parts_is_one_object():
    # one piece seen in two parts (a strip of another piece across it, unlabelled here)
    labels = np.zeros(SHAPE, np.int32)
    labels[20:60, 20:50] = 1
    labels[20:60, 90:120] = 1
    cls = np.where(labels == 1, 1, -1)
    objs, out = detect_objects(labels, _probs(cls), GRID)
    assert len(objs) == 1
    o = objs[0]
    assert o.label == "b" and o.confidence > 0.85
    assert o.area_mm2 == (40 * 30 * 2) * 0.25
    # the centroid of both parts, between them (a contour-mean of one part would sit on it)
    assert abs(o.centroid_mm[0] - GRID.x_mm[[20, 49, 90, 119]].mean()) < 0.5
    assert o.mask.sum() == 2 * 40 * 30


def test_low_confidence_abstains_with_reason():
    labels = np.zeros(SHAPE, np.int32)
    labels[30:90, 30:90] = 1
    p = np.zeros(SHAPE + (3,), np.float32)
    p[...] = (0.45, 0.35, 0.20)
    m = labels > 0
    objs, _ = detect_objects(
        labels, PixelProbabilities(np.where(m[..., None], p, np.nan), m, LABELS), GRID, ObjectConfig(min_confidence=0.6)
    )
    assert objs[0].label is None
    assert "abstained" in objs[0].reason and "0.45" in objs[0].reason
    # the same object is labelled when the threshold allows it
    objs, _ = detect_objects(
        labels, PixelProbabilities(np.where(m[..., None], p, np.nan), m, LABELS), GRID, ObjectConfig(min_confidence=0.4)
    )
    assert objs[0].label == "a"


def test_too_few_classified_pixels_abstains():
    labels = np.zeros(SHAPE, np.int32)
    labels[30:90, 30:90] = 1
    cls = np.full(SHAPE, -1)
    cls[40:43, 40:43] = 0  # 9 classified pixels
    objs, _ = detect_objects(labels, _probs(cls), GRID)
    assert objs[0].label is None and "classified pixels" in objs[0].reason


def test_segment_holding_two_materials_is_split_not_averaged():
    labels = np.zeros(SHAPE, np.int32)
    labels[20:100, 20:140] = 1
    cls = np.where(labels == 1, 0, -1)
    cls[20:100, 80:140] = 2
    # sprinkle pixel errors: the split must follow the coherent regions, not the noise
    rng = np.random.default_rng(0)
    noise = (rng.random(SHAPE) < 0.05) & (labels == 1)
    cls[noise] = 1
    objs, out = detect_objects(labels, _probs(cls), GRID)
    assert len(objs) == 2
    got = sorted((o.label, int(o.mask.sum())) for o in objs)
    assert [g[0] for g in got] == ["a", "c"]
    assert all(abs(n - 80 * 60) < 80 * 4 for _, n in got)
    assert set(np.unique(out)) == {0, 1, 2}


def test_small_speck_of_other_class_does_not_split():
    labels = np.zeros(SHAPE, np.int32)
    labels[20:100, 20:140] = 1
    cls = np.where(labels == 1, 0, -1)
    cls[30:40, 30:40] = 1  # 25 mm^2, far below split_min_mm2
    objs, _ = detect_objects(labels, _probs(cls), GRID)
    assert len(objs) == 1 and objs[0].label == "a"


def test_pose_of_a_rotated_rectangle():
    rr, cc = np.mgrid[0:400, 0:400]
    g = Grid(np.arange(400) * 0.25, np.arange(400) * 0.25)
    x, y = g.x_mm[cc] - 50, g.y_mm[rr] - 50
    ang = math.radians(30)
    u = x * math.cos(ang) + y * math.sin(ang)
    v = -x * math.sin(ang) + y * math.cos(ang)
    m = (np.abs(u) < 30) & (np.abs(v) < 10)
    pose = pose_of_mask(m, g)
    assert abs(pose["axes_rad"] - ang) < 0.01
    major, minor = pose["axis_lengths_mm"]
    # +-2 sigma of a uniform bar of length L is 4 L / sqrt(12)
    assert abs(major - 4 * 60 / math.sqrt(12)) < 0.5 and abs(minor - 4 * 20 / math.sqrt(12)) < 0.5
    assert abs(pose["centroid_mm"][0] - 50) < 0.2 and abs(pose["area_mm2"] - 60 * 20) < 15


def test_piece_under_another_is_covered_and_the_top_one_is_not():
    labels = np.zeros(SHAPE, np.int32)
    labels[10:80, 10:80] = 1  # under
    labels[50:110, 50:120] = 2  # on top (drawn last: hides the corner of 1)
    cls = np.where(labels == 1, 0, np.where(labels == 2, 1, -1))
    objs, _ = detect_objects(labels, _probs(cls), GRID)
    by = {o.object_id: o for o in objs}
    assert by[1].covered and by[1].covered_by == (2,)
    assert not by[2].covered


def test_masked_sum_is_the_sum_over_the_masked_pixels():
    from spectralgrasp.perception.objects import masked_sum

    rng = np.random.default_rng(0)
    v = rng.random((30, 40, 7)).astype(np.float32)
    use = rng.random((30, 40)) < 0.3
    use[5] = False  # an empty row
    total, n = masked_sum(v, use)
    assert n == int(use.sum()) and total.dtype == np.float64
    np.testing.assert_allclose(total, v[use].astype(np.float64).sum(0), rtol=1e-6)
