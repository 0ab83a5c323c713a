"""The object-level model: a discriminant on a piece's mean features, saved with the model dir.

The case it exists for: classes whose pixels are each too noisy to tell apart (every pixel's vote
is close to a coin toss) but whose means over a piece differ clearly -- black cloth. Averaging the
pixels' decisions fails there; deciding once on the mean succeeds.
"""

from __future__ import annotations

import numpy as np
import pytest

from spectralgrasp.errors import FieldError
from spectralgrasp.perception.object_model import ObjectSpectrumModel, fit_object_model, piece_means
from spectralgrasp.perception.objects import Grid, ObjectConfig, detect_objects
from spectralgrasp.perception.types import PixelProbabilities

LABELS = ("linen", "wool", "silk")


def _pieces(rng, n_per_class: int, k: int = 6, sep: float = 1.0):
    """Mean features of pieces: class means `sep` apart along class-specific directions, a
    piece-to-piece spread of 0.15 (physical samples differ)."""
    centres = np.eye(len(LABELS), k) * sep
    y = np.repeat(np.arange(len(LABELS)), n_per_class)
    return centres[y] + rng.normal(0, 0.15, (y.size, k)), y


def test_fits_separable_pieces_and_round_trips_through_arrays():
    rng = np.random.default_rng(0)
    x, y = _pieces(rng, 20)
    m = fit_object_model(x, y, LABELS)
    xt, yt = _pieces(np.random.default_rng(1), 50)
    p = m.predict_proba(xt)
    assert p.shape == (yt.size, 3) and np.allclose(p.sum(1), 1.0)
    assert np.mean(p.argmax(1) == yt) > 0.98
    assert m.predict_proba(xt[0]).shape == (3,)  # one piece
    m2 = ObjectSpectrumModel.from_arrays(m.to_arrays())
    np.testing.assert_array_equal(m2.predict_proba(xt), p)
    assert m2.labels == LABELS and m2.n_train_objects == y.size


def test_equal_priors_whatever_the_class_counts():
    """A class common in the training scenes is not favoured: with a shared covariance, the point
    halfway between two class means scores the same for both (whatever the covariance) unless the
    priors differ -- so it must, though one class had 8x the pieces of the other."""
    rng = np.random.default_rng(2)
    x, y = _pieces(rng, 40)
    keep = (y != 1) | (np.arange(y.size) % 8 == 0)  # class 1: 5 pieces, the others 40
    x, y = x[keep], y[keep]
    m = fit_object_model(x, y, LABELS)
    p = m.predict_proba((x[y == 0].mean(0) + x[y == 1].mean(0)) / 2)
    assert p[0] == pytest.approx(p[1], rel=1e-6)


def test_refuses_too_few_pieces_and_bad_arrays():
    rng = np.random.default_rng(3)
    x, y = _pieces(rng, 3)
    with pytest.raises(FieldError, match="at least 2 pieces of every class"):
        fit_object_model(x[y != 2], y[y != 2], LABELS)
    m = fit_object_model(x, y, LABELS)
    with pytest.raises(FieldError, match="n_features"):
        m.predict_proba(np.zeros(5))
    bad = dict(m.to_arrays(), coef=np.full((3, 6), np.nan))
    with pytest.raises(FieldError, match="coef"):
        ObjectSpectrumModel.from_arrays(bad)
    with pytest.raises(FieldError, match="intercept"):
        ObjectSpectrumModel.from_arrays({k: v for k, v in m.to_arrays().items() if k != "intercept"})


def test_piece_means_average_the_interior_of_each_labelled_piece():
    feats = np.zeros((60, 80, 2), np.float32)
    inst = np.full((60, 80), -1, np.int32)
    targets = np.full((60, 80), -1, np.int16)
    inst[5:35, 5:35], targets[5:35, 5:35], feats[5:35, 5:35] = 0, 1, (1.0, 2.0)
    inst[10:40, 45:75], targets[10:40, 45:75], feats[10:40, 45:75] = 3, 2, (-1.0, 0.5)
    feats[5:35, 5] = 100.0  # the rim of piece 0: left out (two pixels wide)
    inst[50:55, 10:15], targets[50:55, 10:15] = 4, 0  # a sliver: too few interior pixels
    x, y = piece_means(feats, inst, targets)
    assert y.tolist() == [1, 2]
    np.testing.assert_allclose(x, [[1.0, 2.0], [-1.0, 0.5]], atol=1e-6)


def test_objects_decide_black_cloth_from_the_mean_where_pixel_votes_fail():
    """Two pieces of classes 0 and 1 whose pixel features are the class mean plus noise 4x the
    class separation: each pixel's vote is nearly random, so averaging pixel probabilities gets
    confidence ~0.5 and abstains or errs; the object model on the mean features is sure and right."""
    rng = np.random.default_rng(4)
    h, w, k = 60, 120, 6
    labels = np.zeros((h, w), np.int32)
    labels[5:55, 5:55], labels[5:55, 65:115] = 1, 2
    centres = np.eye(3, k) * 0.5
    feats = np.zeros((h, w, k), np.float32)
    truth = {1: 0, 2: 1}
    for sid, c in truth.items():
        m = labels == sid
        feats[m] = centres[c] + rng.normal(0, 2.0, (int(m.sum()), k))
    x, y = _pieces(np.random.default_rng(5), 20, k=k, sep=0.5)
    model = fit_object_model(x, y, LABELS)
    # pixel probabilities of the pixel-level rule (the same discriminant on single pixels)
    fg = labels > 0
    probs = np.full((h, w, 3), np.nan, np.float32)
    probs[fg] = model.predict_proba(feats[fg])
    grid = Grid(np.arange(w) * 0.6, np.arange(h) * 0.6)
    cfg = ObjectConfig(split_min_fraction=1.0)  # no heap splitting in this test
    votes, _ = detect_objects(labels, PixelProbabilities(probs, fg, LABELS), grid, cfg)
    means, _ = detect_objects(labels, PixelProbabilities(probs, fg, LABELS, features=feats, object_model=model), grid, cfg)
    for o in votes:
        assert o.label is None or o.confidence < 0.6  # averaged votes: not sure
    assert [o.label for o in means] == ["linen", "wool"]
    assert all(o.confidence > 0.95 for o in means)
