"""Default segmenter: foreground from the table model, touching pieces split, flaps kept."""

import sys
from pathlib import Path

import numpy as np
import pytest

from spectralgrasp.errors import FieldError
from spectralgrasp.perception.segment import SpectralSegmenter, TableModel

sys.path.insert(0, str(Path(__file__).parent))
from _scene_synth import iou, make_cube, rect  # noqa: E402

SHAPE = (160, 200)


def _best_iou(labels, gt_mask):
    ids, counts = np.unique(labels[gt_mask], return_counts=True)
    k = ids[np.argmax(counts)]
    return iou(labels == k, gt_mask) if k > 0 else 0.0


def test_separate_pieces_are_separate_segments():
    a = rect(SHAPE, 20, 80, 20, 80)
    b = rect(SHAPE, 90, 150, 110, 180)
    cube, inst = make_cube(SHAPE, [(a, "wool/black"), (b, "linen/white")])
    seg = SpectralSegmenter().segment(cube)
    assert seg.labels.max() == 2
    assert _best_iou(seg.labels, a) > 0.9 and _best_iou(seg.labels, b) > 0.9
    assert not seg.foreground[inst < 0].any() or seg.foreground[inst < 0].mean() < 0.01


def test_touching_pieces_of_two_materials_are_two_instances():
    # two pieces sharing a whole edge: one foreground blob, two cloths
    a = rect(SHAPE, 30, 130, 20, 100)
    b = rect(SHAPE, 40, 120, 100, 170)
    cube, _ = make_cube(SHAPE, [(a, "silk/black"), (b, "acetate/black")])
    seg = SpectralSegmenter().segment(cube)
    assert seg.labels.max() == 2
    assert _best_iou(seg.labels, a) > 0.85 and _best_iou(seg.labels, b) > 0.85


def test_overlapping_piece_is_cut_off_its_neighbour():
    under = rect(SHAPE, 20, 110, 20, 110)
    top = rect(SHAPE, 70, 150, 80, 170)
    cube, inst = make_cube(SHAPE, [(under, "wool/blue"), (top, "linen/yellow")])
    seg = SpectralSegmenter().segment(cube)
    assert seg.labels.max() == 2
    assert _best_iou(seg.labels, inst == 0) > 0.85 and _best_iou(seg.labels, inst == 1) > 0.85


def test_folded_flap_stays_with_its_piece():
    # the flap shows the back of the same cloth: same spectral shape, ~15 % lighter
    piece = rect(SHAPE, 30, 130, 40, 140)
    flap = rect(SHAPE, 30, 60, 40, 70)
    cube, _ = make_cube(SHAPE, [(piece, "linen/black"), (flap, "linen/black")], brightness={1: 1.15})
    seg = SpectralSegmenter().segment(cube)
    assert seg.labels.max() == 1
    assert _best_iou(seg.labels, piece) > 0.9


def test_empty_table_gives_no_segment_and_table_model_from_empty_scan():
    empty, _ = make_cube(SHAPE, [], seed=1)
    table = TableModel.from_cube(empty)
    assert table.source == "empty_scan"
    seg = SpectralSegmenter(table=table).segment(empty)
    assert seg.labels.max() == 0
    a = rect(SHAPE, 40, 100, 40, 100)
    cube, _ = make_cube(SHAPE, [(a, "silk/white")], seed=2)
    seg = SpectralSegmenter(table=table).segment(cube)
    assert seg.labels.max() == 1 and _best_iou(seg.labels, a) > 0.9


def test_table_model_of_other_bands_is_refused():
    empty, _ = make_cube(SHAPE, [], wl=np.linspace(420, 980, 8))
    table = TableModel.from_cube(empty, n_bands=4)
    cube, _ = make_cube(SHAPE, [])
    with pytest.raises(FieldError, match="table"):
        SpectralSegmenter(table=table).segment(cube)


def test_no_valid_pixel_is_an_error():
    cube, _ = make_cube((40, 40), [])
    cube.valid[:] = False
    with pytest.raises(FieldError, match="valid"):
        SpectralSegmenter().segment(cube)


def test_touching_pieces_of_the_same_cloth_are_cut_by_shape():
    # no spectral edge between them: only their outline says these are two ~50 mm pieces
    a = rect(SHAPE, 5, 85, 10, 90)
    b = rect(SHAPE, 75, 155, 80, 160)
    cube, _ = make_cube(SHAPE, [(a, "wool/black"), (b, "wool/black")])
    seg = SpectralSegmenter().segment(cube)
    assert seg.labels.max() == 2
    assert _best_iou(seg.labels, a) > 0.8 and _best_iou(seg.labels, b) > 0.8
    # one piece, however irregular, stays whole
    c = rect(SHAPE, 30, 110, 40, 120) | rect(SHAPE, 100, 125, 60, 90)
    cube, _ = make_cube(SHAPE, [(c, "wool/black")])
    assert SpectralSegmenter().segment(cube).labels.max() == 1


@pytest.mark.parametrize("shape,sigma", [((40, 30, 12), 1.0), ((25, 33, 1), 1.0), ((20, 21, 3), 2.2)])
def test_gaussian_blur_is_scipys_gaussian_filter(shape, sigma):
    """The OpenCV blur the segmenter uses is the filter it replaced: scipy's, edges replicated."""
    from scipy.ndimage import gaussian_filter

    from spectralgrasp.perception.segment import gaussian_blur

    f = np.random.default_rng(0).random(shape).astype(np.float32)
    want = gaussian_filter(f, sigma=(sigma, sigma, 0), mode="nearest", truncate=2.5)
    got = gaussian_blur(f, sigma)
    assert got.shape == f.shape and got.dtype == np.float32
    np.testing.assert_allclose(got, want, atol=1e-6)


def test_block_mean_averages_blocks_and_keeps_only_wholly_valid_ones():
    from spectralgrasp.perception.segment import block_mean

    f = np.arange(5 * 7 * 2, dtype=np.float32).reshape(5, 7, 2)
    valid = np.ones((5, 7), bool)
    valid[0, 0] = False
    out, ok = block_mean(f, valid, 2)
    assert out.shape == (3, 4, 2) and ok.shape == (3, 4)
    np.testing.assert_allclose(out[1, 1], f[2:4, 2:4].reshape(-1, 2).mean(0))
    np.testing.assert_allclose(out[2, 3], f[4, 6])  # the edge block repeats the edge pixel
    assert not ok[0, 0] and ok[1:].all() and ok[0, 1:].all()


def test_coarse_to_fine_segmentation_agrees_with_the_full_resolution_one():
    """downsample=2 segments 2 x 2 block means and re-decides the rim on the cube's pixels: the
    same pieces come out, with the same outlines to within a pixel or two."""
    from spectralgrasp.perception.segment import SpectralSegmenterConfig

    shape = (91, 101)  # odd: the last blocks are part edge
    cube, inst = make_cube(
        shape,
        [
            (rect(shape, 10, 40, 10, 45), "wool/black"),
            (rect(shape, 10, 40, 46, 80), "linen/white"),
            (rect(shape, 50, 75, 20, 60), "silk/blue"),
        ],
        seed=3,
    )
    full = SpectralSegmenter().segment(cube)
    coarse = SpectralSegmenter(SpectralSegmenterConfig(downsample=2)).segment(cube)
    assert coarse.labels.shape == full.labels.shape and coarse.labels.max() == full.labels.max() == 3
    assert coarse.info["downsample"] == 2
    for k in range(3):
        t = inst == k
        assert max(iou(coarse.labels == j, t) for j in range(1, 4)) > 0.9
        assert (
            max(
                iou(coarse.labels == j, full.labels == i)
                for j in range(1, 4)
                for i in range(1, 4)
                if iou(full.labels == i, t) > 0.5
            )
            > 0.9
        )
    with pytest.raises(FieldError, match="downsample"):
        SpectralSegmenterConfig(downsample=0)


def test_compiled_pixel_passes_equal_the_numpy_forms():
    """The numba passes (band gather with its finiteness check; table distance + unit spectrum +
    log brightness) give what the numpy forms give, to float32 rounding, NaN pixels included."""
    from types import SimpleNamespace

    from spectralgrasp.perception.segment import _distance_and_shape, _shape_features, band_features, feature_bands

    rng = np.random.default_rng(3)
    wl = np.linspace(400.0, 1000.0, 60)
    refl = rng.uniform(0.0, 0.9, (40, 30, 60)).astype(np.float32)
    refl[3, 4, 17] = np.nan
    refl[5, 6, :] = np.inf
    valid = np.ones((40, 30), bool)
    valid[0, 0] = False
    cube = SimpleNamespace(reflectance=refl, wavelength_nm=wl, valid=valid)
    f, ok = band_features(cube, 12, 0.0)
    idx = feature_bands(wl, 12)
    want = np.take(refl, idx, axis=2)
    want_ok = valid & np.isfinite(want).all(axis=2)
    np.testing.assert_array_equal(ok, want_ok)
    np.testing.assert_array_equal(f[want_ok], want[want_ok])
    # the numpy path (a non-contiguous cube) gives the same features
    cube2 = SimpleNamespace(reflectance=np.asfortranarray(refl), wavelength_nm=wl, valid=valid)
    f2, ok2 = band_features(cube2, 12, 0.0)
    np.testing.assert_array_equal(ok2, ok)
    np.testing.assert_array_equal(f2, f)
    table = TableModel.estimate(f, ok, wl[idx])
    dist, shape, logb = _distance_and_shape(f, table)
    want_shape, want_logb = _shape_features(f, 0.25)
    np.testing.assert_allclose(dist, table.distance(f), rtol=2e-6)
    np.testing.assert_allclose(shape, want_shape, rtol=2e-6, atol=1e-7)
    np.testing.assert_allclose(logb, want_logb, rtol=2e-6, atol=1e-6)
