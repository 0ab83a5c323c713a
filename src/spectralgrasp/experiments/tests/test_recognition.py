"""Recognition experiment: the machinery on a fake imager (fast), and the quick PRISM run (slow)."""

import json

import numpy as np
import pytest

from spectralgrasp.experiments import recognition as rec_exp


def _fake_image(scene, seed, quick=False, references=None, shape=(120, 72), wl=np.linspace(420.0, 980.0, 16)):
    # the scene's reflectance sampled on a ~4 mm grid: no PRISM, just the cloth and a little noise
    from spectralgrasp.cube.cubefile import Cube

    h, w = shape
    x = np.linspace(-150.0, 150.0, w)
    y = np.linspace(-240.0, 250.0, h)
    X, Y = np.meshgrid(x, y)
    r = scene.reflectance_at(X.ravel(), Y.ravel(), wl).reshape(h, w, wl.size)
    r = r + np.random.default_rng(seed).normal(0.0, 0.004, r.shape).astype(np.float32)
    return Cube(r.astype(np.float32), x, y, wl.copy(), np.ones((h, w), bool)), {"imager": "fake"}, "refs"


def test_match_is_one_to_one_at_iou_half():
    labels = np.zeros((10, 10), np.int32)
    gt = np.full((10, 10), -1, np.int16)
    labels[0:5, 0:5] = 1
    gt[0:5, 0:4] = 0  # IoU 0.8
    labels[6:10, 6:10] = 2
    gt[6:10, 8:10] = 1  # IoU 0.5
    gt[0:2, 7:9] = 2  # not found
    pairs = rec_exp.match(labels, gt, np.array([True, True, True]))
    assert sorted((o, g) for o, g, _ in pairs) == [(1, 0), (2, 1)]
    assert rec_exp.match(labels, gt, np.array([False, True, True])) == [(2, 1, 0.5)]


def test_pixel_scores_kappa_and_piece_bootstrap():
    conf = np.array([[90, 10], [20, 80]])
    s = rec_exp.pixel_scores(conf, np.array([45, 45, 40, 40]), np.array([50, 50, 50, 50]), seed=0)
    assert s["oa"] == pytest.approx(0.85) and s["aa"] == pytest.approx(0.85)
    assert s["kappa"] == pytest.approx(0.7)
    lo, hi = s["oa_ci95"]
    assert lo <= 0.85 <= hi and lo >= 0.8 and hi <= 0.9


def test_quick_run_on_a_fake_imager_writes_every_figure(tmp_path, monkeypatch):
    from spectralgrasp.datasets import make

    monkeypatch.setattr(make, "image_scene", _fake_image)
    out = rec_exp.run(tmp_path / "r.json", quick=True, save_models=tmp_path / "models")
    doc = json.loads((tmp_path / "r.json").read_text())
    assert (tmp_path / "r.png").stat().st_size > 0
    assert doc["humans_paper"] == 0.66
    for lay in ("discrete", "cluttered"):
        for inp in ("hsi", "rgb"):
            r = doc[lay][inp]
            assert set(r["pixel"]) >= {"oa", "aa", "kappa", "oa_ci95", "confusion"}
            assert 0.0 <= r["pixel"]["oa"] <= 1.0 and r["pixel"]["n_pixels"] > 0
            assert set(r["object"]) >= {"accuracy", "n", "accuracy_without_abstain", "errors"}
            assert r["object"]["accuracy"] <= r["object"]["accuracy_without_abstain"] + 1e-9
            assert len(r["object"]["errors"]) == round((1 - r["object"]["accuracy"]) * r["object"]["n"])
            assert set(r["segmentation"]) >= {"instance_precision", "instance_recall", "mean_iou"}
            assert 0.0 <= r["suction"]["valid_rate"] <= 1.0
    # one training sample per class and 4 mm pixels: far from the full run, far above chance (1/16)
    assert doc["discrete"]["hsi"]["pixel"]["oa"] > 0.5
    assert doc["discrete"]["hsi"]["segmentation"]["instance_recall"] > 0.8
    assert (tmp_path / "models" / "rgb" / "baseline.npz").exists()
    assert out["summary"]["discrete_object_n"] == doc["discrete"]["hsi"]["object"]["n"]


@pytest.mark.slow
def test_quick_run_through_the_simulated_prism(tmp_path):
    doc = rec_exp.run(tmp_path / "r.json", quick=True)
    assert doc["discrete"]["hsi"]["pixel"]["n_pixels"] > 0
