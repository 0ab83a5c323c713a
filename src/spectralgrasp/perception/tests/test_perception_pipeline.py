"""perceive(): a synthetic scene end to end; bad and mismatched cubes are refused clearly."""

import sys
from pathlib import Path

import numpy as np
import pytest

from spectralgrasp.errors import FieldError
from spectralgrasp.perception.baselines import GaussianPixelClassifier
from spectralgrasp.perception.pipeline import mask_rle, overlay, perceive, rle_to_mask, to_json

sys.path.insert(0, str(Path(__file__).parent))
from _scene_synth import WL, make_cube, rect  # noqa: E402

SHAPE = (200, 240)
NAMES = ("wool/black", "silk/black", "linen/white")


def _scene(seed=0):
    pieces = [
        (rect(SHAPE, 20, 100, 20, 100), "wool/black"),
        (rect(SHAPE, 110, 190, 130, 220), "silk/black"),
        (rect(SHAPE, 60, 140, 80, 160), "linen/white"),
    ]  # the white one on the black ones
    return make_cube(SHAPE, pieces, seed=seed)


def _classifier():
    cube, inst = _scene(seed=10)  # a different scene (noise, texture) to train on
    m = inst >= 0
    clf = GaussianPixelClassifier(n_components=6)
    return clf.fit(cube.reflectance[m], inst[m], NAMES, wavelength_nm=cube.wavelength_nm)


def test_perceive_finds_labels_poses_points_and_a_pick():
    clf = _classifier()
    cube, inst = _scene(seed=1)
    p = perceive(cube, clf)
    assert len(p.objects) == 3
    labels = sorted(o.label for o in p.objects)
    assert labels == sorted(NAMES)
    by = {o.label: o for o in p.objects}
    assert not by["linen/white"].covered
    assert by["wool/black"].covered and by["silk/black"].covered
    assert p.decision.label == "linen/white" and p.decision.bin_name == "linen"
    assert set(p.timings_s) >= {"segment_s", "classify_s", "objects_s", "suction_s", "decide_s", "total_s"}
    j = to_json(p, "synthetic")
    assert j["decision"]["object_id"] == p.decision.object_id
    o0 = j["objects"][0]
    assert np.array_equal(rle_to_mask(o0["mask_rle"]), p.objects[0].mask)
    img = overlay(p, np.zeros(SHAPE + (3,), np.uint8))
    assert img.shape == SHAPE + (3,) and img.any()
    # on a yellow piece the yellow labels keep a black outline (nothing else in the overlay is black)
    yellow = overlay(p, np.full(SHAPE + (3,), (230, 220, 40), np.uint8))
    assert (yellow == 0).all(axis=2).sum() > 20


def test_rle_round_trip_starting_inside():
    m = np.zeros((5, 7), bool)
    m[0, :3] = True
    m[2:4, 4:] = True
    r = mask_rle(m)
    assert r["counts"][0] == 0
    assert np.array_equal(rle_to_mask(r), m)


def test_mismatched_cube_is_refused():
    clf = _classifier()
    cube, _ = make_cube((60, 60), [], wl=np.linspace(420, 980, WL.size + 3))
    with pytest.raises(FieldError, match="bands"):
        perceive(cube, clf)
    cube, _ = make_cube((60, 60), [], wl=WL + 20.0)
    with pytest.raises(FieldError, match="band centres"):
        perceive(cube, clf)


def test_bad_cube_is_refused():
    clf = _classifier()
    cube, _ = make_cube((60, 60), [])
    cube.valid[:] = False
    with pytest.raises(FieldError, match="valid"):
        perceive(cube, clf)
    with pytest.raises(FieldError, match="reflectance"):
        perceive(object(), clf)


def test_gaussian_baseline_matches_sklearn_and_round_trips():
    from sklearn.decomposition import PCA
    from sklearn.discriminant_analysis import QuadraticDiscriminantAnalysis

    clf = _classifier()
    cube, inst = _scene(seed=3)
    m = inst >= 0
    p = clf.predict_proba(cube, m)
    # the numpy posterior is scikit-learn's
    src, tr = _scene(seed=10)
    tm = tr >= 0
    pca = PCA(6, random_state=0).fit(src.reflectance[tm])
    qda = QuadraticDiscriminantAnalysis(reg_param=clf.reg_param).fit(pca.transform(src.reflectance[tm]), tr[tm])
    ref = qda.predict_proba(pca.transform(cube.reflectance[m]))
    assert np.allclose(p.probabilities[m], ref, atol=2e-3)
    again = GaussianPixelClassifier.from_arrays(clf.to_arrays(), clf.labels)
    assert np.allclose(again.predict_proba(cube, m).probabilities[m], p.probabilities[m])
    assert (p.label_image()[m] == inst[m]).mean() > 0.95


def test_sparser_classification_lattice_gives_the_same_objects():
    from spectralgrasp.perception.pipeline import PerceptionConfig, classify_mask

    clf = _classifier()
    cube, _ = _scene(seed=2)
    full = perceive(cube, clf)
    half = perceive(cube, clf, config=PerceptionConfig(classify_stride=2))
    assert [o.label for o in full.objects] == [o.label for o in half.objects]
    assert all(abs(a.confidence - b.confidence) < 0.05 for a, b in zip(full.objects, half.objects))
    m = classify_mask(full.labels, 2)
    assert abs(m.sum() / (full.labels > 0).sum() - 0.5) < 0.01
