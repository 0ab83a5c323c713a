"""Labelled benchmark images (.mat layout) as training sources, with the usual split specs."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.io

from spectralgrasp.datasets.loaders import load_labeled
from spectralgrasp.errors import FieldError
from spectralgrasp.perception.mnf import CovarianceAccumulator
from spectralgrasp.perception.pixels import UNLABELLED, UNUSED, labelled_image_source, parse_split


def _mat(tmp_path):
    rng = np.random.default_rng(0)
    h, w, b = 40, 30, 10
    gt = np.zeros((h, w), np.uint8)
    gt[5:20, 3:14] = 1
    gt[22:38, 3:14] = 2
    gt[5:38, 16:28] = 3
    means = rng.uniform(0.1, 0.9, (4, b))
    cube = means[gt] + rng.normal(0, 0.01, (h, w, b))
    scipy.io.savemat(tmp_path / "Scene.mat", {"scene": cube.astype(np.float32)})
    scipy.io.savemat(tmp_path / "Scene_gt.mat", {"scene_gt": gt})
    return tmp_path / "Scene.mat", gt


@pytest.mark.parametrize("split", ["random:0.1", "per-class:20", "blocks:8"])
def test_mat_file_splits_are_disjoint_and_exclude_unlabelled(tmp_path, split):
    path, gt = _mat(tmp_path)
    src = labelled_image_source(load_labeled(path), split, seed=0)
    assert src.labels == ("1", "2", "3")
    t = {k: v[0].targets for k, v in src.images.items()}
    used = {k: v >= 0 for k, v in t.items()}
    assert not (used["train"] & used["validation"]).any()
    assert not (used["train"] & used["test"]).any() and not (used["validation"] & used["test"]).any()
    for k in used:
        assert not (used[k] & (gt == 0)).any()  # "unlabelled" is never a class
        assert used[k].any()
    # unlabelled pixels are offered to the training split only (for unsupervised losses)
    assert np.all(t["train"][gt == 0] == UNLABELLED) and np.all(t["test"][gt == 0] == UNUSED)


def test_split_spec_errors_name_the_field():
    assert parse_split("blocks:10:0.3") == ("blocks", 10.0, 0.3)
    with pytest.raises(FieldError, match="split"):
        parse_split("halves")


def test_covariance_accumulator_blockwise_float32_matches_float64():
    rng = np.random.default_rng(1)
    x = 0.5 + rng.normal(0, 1e-3, (5000, 6)) @ rng.normal(size=(6, 6))  # tiny variance on a large mean
    acc = CovarianceAccumulator(6)
    for s in range(0, 5000, 700):
        acc.add(x[s : s + 700])
    mean, cov = acc.mean_cov()
    np.testing.assert_allclose(mean, x.mean(0), rtol=1e-6)
    np.testing.assert_allclose(cov, np.cov(x.T), rtol=1e-3, atol=1e-12)


def test_experiment_on_a_mat_cube_with_a_split(tmp_path):
    import json

    import torch

    from spectralgrasp.experiments.classifiers import run

    torch.set_num_threads(1)
    path, _ = _mat(tmp_path)
    out = tmp_path / "cmp.json"
    run(out, cube=path, split="per-class:30", models=["ours"], quick=True, threads=1)
    doc = json.loads(out.read_text())
    assert doc["split"]["kind"] == "per-class:30" and doc["split"]["seed"] == 0
    assert doc["image"]["shape"] == [40, 30, 10] and doc["models"]["ours"]["oa"] > 0.9  # an easy, separable scene
    assert out.with_suffix(".png").exists()
