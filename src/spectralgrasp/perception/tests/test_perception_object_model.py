"""The object-level model: a discriminant on a piece's mean features, saved with the model dir.

The case it exists for: classes whose pixels are each too noisy to tell apart (every pixel's vote
is close to a coin toss) but whose means over a piece differ clearly -- black cloth. Averaging the
pixels' decisions fails there; deciding once on the mean succeeds.
"""

from __future__ import annotations

import numpy as np
import pytest

from spectralgrasp.datasets.interiors import piece_means
from spectralgrasp.errors import FieldError
from spectralgrasp.perception.object_model import ObjectSpectrumModel, fit_object_model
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
    means, _ = detect_objects(
        labels, PixelProbabilities(probs, fg, LABELS, features=feats, object_model=model), grid, cfg
    )
    for o in votes:
        assert o.label is None or o.confidence < 0.6  # averaged votes: not sure
    assert [o.label for o in means] == ["linen", "wool"]
    assert all(o.confidence > 0.95 for o in means)


# --- the dye-gated model on the log mean reflectance --------------------------------------------

DYES = ("black", "white")
WL = np.linspace(420.0, 980.0, 16)


def _reflectance_pieces(rng, n_per_class: int):
    """Mean reflectance of pieces, dye factor x fibre factor (the Kubelka-Munk picture for dark
    cloth): black at ~3 % and white at ~70 %, each fibre a broad NIR absorption of its own; pieces
    differ in brightness (+-10 %) and a little in the fibre's band depth."""
    fibre_band = np.stack([np.exp(-0.5 * ((WL - c) / 60.0) ** 2) for c in (700.0, 800.0, 900.0)])
    dye_level = {"black": 0.03, "white": 0.7}
    r, y, d = [], [], []
    for di, dye in enumerate(DYES):
        for fi in range(len(LABELS)):
            for _ in range(n_per_class):
                depth = 0.3 * (1 + rng.normal(0, 0.05))
                r.append(dye_level[dye] * (1 + rng.normal(0, 0.1)) * (1 - depth * fibre_band[fi]))
                y.append(fi)
                d.append(di)
    return np.array(r), np.array(y), np.array(d)


def test_dye_gated_model_tells_fibres_of_every_dye_and_round_trips():
    from spectralgrasp.perception.object_model import fit_dye_gated_model, load_object_model

    r, y, d = _reflectance_pieces(np.random.default_rng(6), 12)
    m = fit_dye_gated_model(r, y, d, LABELS, DYES)
    rt, yt, dt = _reflectance_pieces(np.random.default_rng(7), 30)
    p = m.predict_proba(rt)
    assert p.shape == (yt.size, 3) and np.allclose(p.sum(1), 1.0)
    for di in range(len(DYES)):
        assert np.mean(p.argmax(1)[dt == di] == yt[dt == di]) > 0.98
    assert m.predict_proba(rt[0]).shape == (3,)
    assert m.input == "log_reflectance" and m.n_features == WL.size and m.labels == LABELS
    m2 = load_object_model(m.to_arrays())
    np.testing.assert_array_equal(m2.predict_proba(rt), p)
    # where the gate is sure of the dye, the answer is that dye's expert's
    g = m.gate.predict_proba(rt)
    sure = g[:, 0] > 1 - 1e-9
    assert sure.any()
    np.testing.assert_allclose(p[sure], m.experts[0].predict_proba(rt[sure]), atol=1e-8)


def test_dye_gated_model_refuses_a_dye_without_two_pieces_of_every_fibre_and_bad_files():
    from spectralgrasp.perception.object_model import fit_dye_gated_model, load_object_model

    r, y, d = _reflectance_pieces(np.random.default_rng(8), 4)
    drop = (d == 1) & (y == 2)
    with pytest.raises(FieldError, match="dye 'white'"):
        fit_dye_gated_model(r[~drop], y[~drop], d[~drop], LABELS, DYES)
    arrays = fit_dye_gated_model(r, y, d, LABELS, DYES).to_arrays()
    with pytest.raises(FieldError, match="expert_coef"):
        load_object_model(dict(arrays, expert_coef=arrays["expert_coef"][:, :2]))
    with pytest.raises(FieldError, match="expert_intercept"):
        load_object_model({k: v for k, v in arrays.items() if k != "expert_intercept"})


def test_an_object_model_file_from_before_the_log_input_reads_as_mnf():
    rng = np.random.default_rng(9)
    x, y = _pieces(rng, 5)
    arrays = fit_object_model(x, y, LABELS).to_arrays()
    del arrays["input"]
    from spectralgrasp.perception.object_model import load_object_model

    assert load_object_model(arrays).input == "mnf"


def test_objects_take_the_log_reflectance_model_s_mean_from_the_cube_itself():
    """With a log-reflectance object model the object stage averages the spectra (not the MNF
    features, which need not exist): two pieces whose pixel votes say the opposite come out right."""
    from spectralgrasp.perception.object_model import fit_dye_gated_model

    r, y, d = _reflectance_pieces(np.random.default_rng(10), 12)
    model = fit_dye_gated_model(r, y, d, LABELS, DYES)
    h, w = 40, 90
    labels = np.zeros((h, w), np.int32)
    labels[5:35, 5:40], labels[5:35, 50:85] = 1, 2
    spectra = np.full((h, w, WL.size), 0.2, np.float32)
    spectra[labels == 1] = r[(y == 2) & (d == 0)][0]  # black silk
    spectra[labels == 2] = r[(y == 0) & (d == 1)][0]  # white linen
    fg = labels > 0
    probs = np.full((h, w, 3), np.nan, np.float32)
    probs[fg] = (0.1, 0.8, 0.1)  # the pixels vote wool
    grid = Grid(np.arange(w) * 0.6, np.arange(h) * 0.6)
    cfg = ObjectConfig(split_min_fraction=1.0)
    objs, _ = detect_objects(
        labels, PixelProbabilities(probs, fg, LABELS, object_model=model, spectra=spectra), grid, cfg
    )
    assert [o.label for o in objs] == ["silk", "linen"]
