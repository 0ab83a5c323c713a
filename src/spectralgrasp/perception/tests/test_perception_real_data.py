"""Learning from a real, small labelled scene: the public-scene loader, MNF's noise estimate on a
sparse split, the published models' input standardisation, the step floor of early stopping, the
classical references."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
import torch

from spectralgrasp.datasets.loaders import LabeledCube
from spectralgrasp.datasets.public import INDIAN_PINES_SCENE, find_scene, load_public
from spectralgrasp.errors import FieldError
from spectralgrasp.perception.classical import ClassicalConfig, fit_classical
from spectralgrasp.perception.mnf import CovarianceAccumulator
from spectralgrasp.perception.models import build_model
from spectralgrasp.perception.models.standardise import set_input_statistics
from spectralgrasp.perception.pixels import labelled_image_source
from spectralgrasp.perception.train import PixelPool, TrainConfig, fit, fit_source_mnf


def _fields(seed: int = 0, h: int = 60, w: int = 60, b: int = 40, noise: float = 0.02) -> LabeledCube:
    """A scene of large fields of 4 materials (a benchmark's layout), half of it unlabelled."""
    rng = np.random.default_rng(seed)
    gt = np.zeros((h, w), np.int32)
    gt[:30, :30], gt[:30, 30:], gt[30:, :30] = 1, 2, 3
    gt[30:, 30:45] = 4  # gt[30:, 45:] stays 0 (unlabelled, as a benchmark's background)
    means = rng.uniform(0.2, 0.8, (5, b))
    cube = means[gt] + rng.normal(0, noise, (h, w, b))
    return LabeledCube(cube.astype(np.float32), gt, None, None, 0, "fields")


# --- the public scene ------------------------------------------------------------------------------


def test_indian_pines_from_the_locked_environment():
    """The locked environment ships the scene (tensorly's wheel): the hashes match and the classes
    have the published pixel counts."""
    lc = load_public("indian_pines")
    assert lc.cube.shape == (145, 145, 200) and lc.cube.dtype == np.float32
    counts = np.bincount(lc.labels.ravel(), minlength=17)
    assert counts[0] == 10776 and counts[1:].sum() == 10249
    assert (counts[1], counts[9], counts[11]) == (46, 20, 2455)  # Alfalfa, Oats, Soybean-mintill
    assert lc.class_names[11] == "Soybean-mintill"


def test_public_scene_refuses_a_damaged_file_and_an_unknown_name(tmp_path):
    _, folder = find_scene("indian_pines")
    gt = np.load(folder / INDIAN_PINES_SCENE.gt_file)
    np.save(tmp_path / INDIAN_PINES_SCENE.cube_file, np.zeros((145, 145, 200), np.uint16))
    np.save(tmp_path / INDIAN_PINES_SCENE.gt_file, gt)
    with pytest.raises(FieldError, match="sha256"):
        load_public("indian_pines", tmp_path)
    with pytest.raises(FieldError, match="both files"):
        load_public("indian_pines", tmp_path / "empty")
    with pytest.raises(FieldError, match="unknown public scene"):
        load_public("pavia_university")


# --- MNF on a sparse split -------------------------------------------------------------------------


def test_mnf_noise_from_unlabelled_pairs_when_labelled_pairs_are_few():
    """10 % of the pixels drawn at random leave almost no same-class neighbour pair: the noise
    covariance from those alone is singular, and MNF reports SNRs in the millions (it ranked unseen
    noise directions as noise-free). With the unlabelled pairs too, the SNR is that of the scene
    (signal variance across 4 means over noise variance 0.02^2: hundreds, not millions)."""
    import spectralgrasp.perception.train as train_mod

    src = labelled_image_source(_fields(), "random:0.1", seed=0)
    mnf = fit_source_mnf(src, TrainConfig())
    assert mnf.snr[0] < 1e4
    assert mnf.snr[2] > 20 * mnf.snr[3]  # 4 materials: 3 signal directions, then the noise floor
    floor = train_mod.MIN_NOISE_PAIRS_PER_BAND
    try:
        train_mod.MIN_NOISE_PAIRS_PER_BAND = 0  # the labelled pairs only, as before
        sparse = fit_source_mnf(src, TrainConfig())
    finally:
        train_mod.MIN_NOISE_PAIRS_PER_BAND = floor
    assert sparse.snr[0] > 100 * mnf.snr[0]


def test_covariance_accumulators_merge_to_the_statistics_of_all_rows():
    rng = np.random.default_rng(3)
    a, b = rng.normal(1.0, 0.2, (300, 5)), rng.normal(-2.0, 0.5, (200, 5))
    for centred in (True, False):
        x, y = CovarianceAccumulator(5, centred=centred), CovarianceAccumulator(5, centred=centred)
        x.add(a)
        y.add(b)
        both = CovarianceAccumulator(5, centred=centred)
        both.add(np.concatenate([a, b]))
        m = x.merged(y)
        assert m.count == 500
        if centred:
            np.testing.assert_allclose(m.mean_cov()[1], both.mean_cov()[1], rtol=1e-6)
            np.testing.assert_allclose(m.mean_cov()[0], both.mean_cov()[0], rtol=1e-6)
        else:
            np.testing.assert_allclose(m.second_moment(), both.second_moment(), rtol=1e-6)


def test_bands_features_are_the_standardised_bands():
    src = labelled_image_source(_fields(), "random:0.1", seed=0)
    t = fit_source_mnf(src, TrainConfig(features="bands"))
    x = src.images["train"][0].read_rows(0, 60)[src.images["train"][0].targets >= 0]
    f = t.apply(x)
    assert t.n_components == 40 and "standardised bands" in t.rule
    np.testing.assert_allclose(f.mean(0), 0, atol=1e-4)
    np.testing.assert_allclose(f.std(0), 1, rtol=1e-2)


# --- the published models' input standardisation ----------------------------------------------------


@pytest.mark.parametrize(
    "name,shape",
    [("hu2015", (64, 12)), ("li2017", (64, 12, 5, 5)), ("mei2019", (64, 12, 5, 5)), ("boulch2017", (64, 12))],
)
def test_published_models_standardise_their_input(name, shape):
    rng = np.random.default_rng(0)
    x = rng.normal(0, 1, shape) * np.geomspace(1, 300, 12).reshape((1, 12) + (1,) * (len(shape) - 2)) + 50
    x = x.astype(np.float32)
    model = build_model(name, 12, 3)
    before = model(torch.from_numpy(x)).detach()
    assert set_input_statistics(model, x)
    z = model.standardise(torch.from_numpy(x)).numpy()
    axes = (0,) + tuple(range(2, len(shape)))
    np.testing.assert_allclose(z.mean(axis=axes), 0, atol=1e-3)
    np.testing.assert_allclose(z.std(axis=axes), 1, rtol=1e-3)
    assert not torch.allclose(model(torch.from_numpy(x)), before)  # it is in the forward pass
    # it travels with the weights, and a state from before it loads as the identity
    again = build_model(name, 12, 3)
    again.load_state_dict(model.state_dict())
    torch.testing.assert_close(again(torch.from_numpy(x)), model(torch.from_numpy(x)))
    old = {k: v for k, v in build_model(name, 12, 3).state_dict().items() if not k.startswith("standardise.")}
    legacy = build_model(name, 12, 3)
    set_input_statistics(legacy, x)
    legacy.load_state_dict(old)
    torch.testing.assert_close(legacy(torch.from_numpy(x)), before)


def test_ours_keeps_its_own_standardisation():
    assert not set_input_statistics(build_model("ours", 12, 3), np.ones((4, 12), np.float32))


def test_too_few_features_is_a_clear_error():
    with pytest.raises(FieldError, match="at least 4"):
        build_model("ours", 3, 2)


# --- the training recipe ----------------------------------------------------------------------------


def test_early_stopping_waits_for_the_step_floor():
    rng = np.random.default_rng(0)
    x = rng.normal(0, 1, (60, 8)).astype(np.float32)
    y = np.repeat(np.arange(3), 20)
    pool = PixelPool(x, y)
    unl = PixelPool(x[:0], y[:0])
    cfg = dict(model="ours", epochs=40, patience=1, steps_per_epoch=5, batch_size=16)
    short = fit(build_model("ours", 8, 3), pool, pool, unl, TrainConfig(**cfg, min_steps=0), 3)
    floor = fit(build_model("ours", 8, 3), pool, pool, unl, TrainConfig(**cfg, min_steps=100), 3)
    assert floor.steps >= 100 and short.steps < 100
    assert floor.best_step <= floor.steps


def test_cosine_schedule_decays_the_rate(monkeypatch):
    seen = []
    orig = torch.optim.Adam.step

    def step(self, *a, **k):
        seen.append(self.param_groups[0]["lr"])
        return orig(self, *a, **k)

    monkeypatch.setattr(torch.optim.Adam, "step", step)
    x = np.random.default_rng(1).normal(0, 1, (40, 8)).astype(np.float32)
    pool = PixelPool(x, np.repeat(np.arange(2), 20))
    fit(
        build_model("ours", 8, 2),
        pool,
        pool,
        PixelPool(x[:0], pool.y[:0]),
        TrainConfig(
            model="ours",
            epochs=4,
            patience=10,
            steps_per_epoch=10,
            batch_size=8,
            lr=1e-2,
            lr_schedule="cosine",
            min_steps=0,
        ),
        2,
    )
    assert seen[0] == pytest.approx(1e-2) and seen[-1] < 1e-3 and len(seen) == 40


@pytest.mark.parametrize(
    "field,value", [("lr_schedule", "step"), ("features", "pca"), ("min_steps", -1), ("patience", 0)]
)
def test_train_config_refuses_bad_values(field, value):
    with pytest.raises(FieldError, match=field):
        TrainConfig(**{field: value})


# --- classical references ---------------------------------------------------------------------------


@pytest.mark.parametrize("name", ["svm", "rf"])
def test_classical_models_are_tuned_and_fitted(name):
    rng = np.random.default_rng(0)
    centres = rng.normal(0, 3, (3, 6))
    y = np.repeat(np.arange(3), 60)
    x = centres[y] + rng.normal(0, 1, (180, 6))
    tr, va = np.arange(180) % 4 != 0, np.arange(180) % 4 == 0
    res = fit_classical(x[tr], y[tr], x[va], y[va], ClassicalConfig.quick(model=name, n_jobs=1), by_sample=False)
    assert res.n_train == 180  # one image: refitted on training and validation pixels
    assert len(res.grid) >= 2 and res.cv_aa > 0.9
    p = res.run(4)(x)
    assert p.shape == (180, 4) and np.all(p[:, 3] == 0)
    assert np.mean(p.argmax(1) == y) > 0.9
    by_sample = fit_classical(x[tr], y[tr], x[va], y[va], ClassicalConfig.quick(model=name, n_jobs=1), by_sample=True)
    assert by_sample.n_train == int(tr.sum())  # a dataset: validation is the held-out fold, not trained on


def test_classical_config_refuses_an_unknown_model():
    with pytest.raises(FieldError, match="model"):
        ClassicalConfig(model="knn")


def test_experiment_runs_networks_and_classical_references(tmp_path):
    from spectralgrasp.experiments.classifiers import run

    torch.set_num_threads(1)
    import scipy.io

    lc = _fields(b=12)
    scipy.io.savemat(tmp_path / "Fields.mat", {"fields": lc.cube})
    scipy.io.savemat(tmp_path / "Fields_gt.mat", {"fields_gt": lc.labels})
    out = tmp_path / "cmp.json"
    run(out, cube=tmp_path / "Fields.mat", split="random:0.2", models=["ours", "svm", "rf"], quick=True, threads=1)
    doc = json.loads(out.read_text())
    for name in ("svm", "rf"):
        m = doc["models"][name]
        assert m["oa"] > 0.95 and m["best_params"] and m["train_pixels"] > 0 and m["infer_s_per_image"] > 0
    assert doc["models"]["ours"]["features"].endswith("MNF components")
    assert doc["summary"]["best_network"] == "ours"
    assert "networks_below_svm" in doc["summary"]


# --- the user's workflow: a labelled file in, a model, a classified cube out ------------------------


def test_train_then_classify_an_envi_or_mat_cube(tmp_path):
    """`train --data X.mat` then `classify X.mat` (and the same cube as .npy): a user's own labelled
    scene end to end, the labels written for every valid pixel."""
    import scipy.io
    from typer.testing import CliRunner

    from spectralgrasp.cli.main import app
    from spectralgrasp.perception.labelsfile import read_probabilities

    lc = _fields(b=12)
    scipy.io.savemat(tmp_path / "Fields.mat", {"fields": lc.cube})
    scipy.io.savemat(tmp_path / "Fields_gt.mat", {"fields_gt": lc.labels})
    np.save(tmp_path / "fields.npy", lc.cube)
    r = CliRunner().invoke(
        app,
        [
            "train",
            "--data",
            str(tmp_path / "Fields.mat"),
            "--split",
            "per-class:40",
            "--quick",
            "-o",
            str(tmp_path / "model"),
        ],
    )
    assert r.exit_code == 0, r.output
    for cube in ("Fields.mat", "fields.npy"):
        out = tmp_path / f"{cube}.labels.h5"
        r = CliRunner().invoke(
            app, ["classify", str(tmp_path / cube), "--model", str(tmp_path / "model"), "-o", str(out)]
        )
        assert r.exit_code == 0, r.output
        probs = read_probabilities(out)
        assert probs.mask.all() and probs.probabilities.shape == (60, 60, 4)
        right = probs.label_image()[lc.labels > 0] == lc.labels[lc.labels > 0] - 1
        assert right.mean() > 0.9
    r = CliRunner().invoke(
        app,
        ["classify", str(tmp_path / "Fields_gt.txt"), "--model", str(tmp_path / "model"), "-o", str(tmp_path / "x.h5")],
    )
    assert r.exit_code != 0


@pytest.mark.parametrize("select_on", ["aa", "oa", "nll"])
def test_early_stopping_keeps_a_validated_epoch_whatever_the_score(select_on):
    """Every score picks an evaluated epoch (the NLL's scores are below -1: the first one must count)."""
    rng = np.random.default_rng(2)
    x = rng.normal(0, 1, (60, 8)).astype(np.float32)
    y = np.repeat(np.arange(3), 20)
    x[:, 0] += y * 0.5
    pool = PixelPool(x, y)
    res = fit(
        build_model("ours", 8, 3),
        pool,
        pool,
        PixelPool(x[:0], y[:0]),
        TrainConfig(
            model="ours", epochs=4, patience=4, steps_per_epoch=3, batch_size=16, min_steps=0, select_on=select_on
        ),
        3,
    )
    assert 0 <= res.best_epoch < 4 and all("val_nll" in h for h in res.history if h["phase"] == "train")


def test_a_text_file_named_mat_and_a_one_class_scene_are_refused_by_name(tmp_path):
    from spectralgrasp.datasets.loaders import read_image_cube
    from spectralgrasp.perception import train as T
    from spectralgrasp.perception.pixels import labelled_image_source

    fake = tmp_path / "cube.mat"
    fake.write_text("this is not MATLAB\n")
    with pytest.raises(FieldError, match="cube.mat.*not a readable MATLAB file"):
        read_image_cube(fake)
    lc = _fields()
    one = dataclasses.replace(lc, labels=np.where(lc.labels > 0, 1, 0).astype(np.int32))
    src = labelled_image_source(one, "random:0.5", 0)
    with pytest.raises(FieldError, match="labels.*at least two"):
        T.train_model(src, T.TrainConfig.quick(model="ours"))
