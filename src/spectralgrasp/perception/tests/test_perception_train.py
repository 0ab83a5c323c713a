"""Training from a dataset folder, the model dir and its checks, classification through both runtimes."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

from spectralgrasp.cube.cubefile import read_cube
from spectralgrasp.datasets.make import read_manifest
from spectralgrasp.errors import FieldError
from spectralgrasp.perception.classify import Classifier, load_classifier
from spectralgrasp.perception.modeldir import FILES, ModelDir
from spectralgrasp.perception.pixels import UNLABELLED, UNUSED, open_source
from spectralgrasp.perception.train import (
    BalancedSampler,
    TrainConfig,
    gather_pool,
    paired_sample_bootstrap_ci,
    sample_bootstrap_ci,
)


def test_dataset_source_labels_fibres_by_sample_split(tiny_dataset):
    src = open_source(tiny_dataset)
    m = read_manifest(tiny_dataset)
    assert src.labels == ("linen", "wool", "silk", "acetate")  # fibres, not fibre/dye
    for split, images in src.images.items():
        assert [im.name for im in images] == m["splits"][split]
        for im in images:
            # background (table) and invalid pixels are never a class
            assert np.all(im.targets[0, :5] == UNUSED)
            assert set(np.unique(im.targets)) <= {UNUSED, UNLABELLED, 0, 1, 2, 3}


def test_pool_is_capped_per_class_and_sampler_is_balanced(tiny_dataset):
    from spectralgrasp.perception.train import fit_source_mnf

    src = open_source(tiny_dataset)
    cfg = TrainConfig.quick()
    mnf = fit_source_mnf(src, cfg)
    pool, unl = gather_pool(src.images["train"], 4, mnf, 50, 30, seed=0, input_kind="spectrum")
    assert np.all(np.bincount(pool.y, minlength=4) <= 50) and len(unl) <= 30
    again, _ = gather_pool(src.images["train"], 4, mnf, 50, 30, seed=0, input_kind="spectrum")
    np.testing.assert_array_equal(pool.x, again.x)
    y = np.array([0] * 90 + [1] * 10)
    batches = BalancedSampler(y, 100, 20, seed=1).epoch(0)
    frac = np.mean(y[np.concatenate(batches)] == 1)
    assert 0.45 < frac < 0.55  # the rare class is drawn as often as the common one
    # two ranks split one epoch's indices without overlap
    a = np.concatenate(BalancedSampler(y, 50, 20, 1, rank=0, world_size=2).epoch(3))
    b = np.concatenate(BalancedSampler(y, 50, 20, 1, rank=1, world_size=2).epoch(3))
    full = np.concatenate(BalancedSampler(y, 100, 20, 1).epoch(3))
    np.testing.assert_array_equal(np.sort(np.concatenate([a, b])), np.sort(full))


def test_model_dir_round_trip_and_runtimes_agree(tiny_model, tiny_dataset):
    path, result, src = tiny_model
    for f in FILES:
        assert (path / f).is_file()
    md = ModelDir.load(path)
    assert md.labels == src.labels and md.config["n_bands"] == 16
    scene = read_manifest(tiny_dataset)["splits"]["test"][0]
    cube = read_cube(tiny_dataset / scene / "cube.h5")
    p_onnx = load_classifier(path, "onnx").predict_proba(cube)
    p_torch = load_classifier(path, "torch").predict_proba(cube)
    assert (path / "weights.npz").is_file() and load_classifier(path).runtime == "numba"
    p_numba = load_classifier(path, "numba").predict_proba(cube)
    np.testing.assert_allclose(p_numba.probabilities[cube.valid], p_torch.probabilities[cube.valid], atol=1e-5)
    assert np.isnan(p_numba.probabilities[~cube.valid]).all()
    assert p_onnx.labels == src.labels
    np.testing.assert_array_equal(p_onnx.mask, cube.valid)
    assert np.isnan(p_onnx.probabilities[~cube.valid]).all()
    np.testing.assert_allclose(p_onnx.probabilities[cube.valid], p_torch.probabilities[cube.valid], atol=1e-5)
    np.testing.assert_allclose(p_onnx.probabilities[cube.valid].sum(-1), 1, atol=1e-5)
    # only inside a given mask
    sub = np.zeros_like(cube.valid)
    sub[10:20, 10:20] = True
    p = load_classifier(path).predict_proba(cube, sub)
    assert p.mask.sum() == (sub & cube.valid).sum() and np.isnan(p.probabilities[~p.mask]).all()
    # the test split was evaluated on labelled pixels only, and the model learned something
    assert result.test["n"] == sum(int(np.sum(im.targets >= 0)) for im in src.images["test"])
    assert result.test["oa"] > 0.5


@pytest.mark.parametrize("threads", [1, 2])
def test_mnf_in_the_onnx_graph_equals_mnf_then_network(tiny_model, tiny_dataset, threads):
    """The one-graph path (MNF inside ONNX Runtime, row blocks over a thread pool) gives the two-step
    path's probabilities and features, on dense blocks (most pixels wanted, no gather) and on
    sparse ones (a scattered mask), and NaN outside the mask; invalid pixels' NaN spectra stay theirs."""
    path = tiny_model[0]
    md = ModelDir.load(path)
    scene = read_manifest(tiny_dataset)["splits"]["test"][0]
    cube = read_cube(tiny_dataset / scene / "cube.h5")
    spectra = cube.reflectance.copy()
    spectra[~cube.valid] = np.nan
    run = md.onnx_runner(threads=1)
    fused = Classifier(md, "onnx", threads=threads)
    assert fused._run_spectra is not None
    rng = np.random.default_rng(0)
    for mask in (cube.valid, cube.valid & (rng.random(cube.valid.shape) < 0.2)):
        feats = np.zeros(mask.shape + (md.mnf.n_components,), np.float32)
        p = fused.predict_array(spectra, mask, features_out=feats)
        want_f = md.mnf.apply(spectra[mask])
        np.testing.assert_allclose(feats[mask], want_f, rtol=1e-4, atol=1e-3)
        assert (feats[~mask] == 0).all()
        np.testing.assert_allclose(p[mask], run(want_f), atol=1e-5)
        assert np.isnan(p[~mask]).all() and np.isfinite(p[mask]).all()


def test_runtime_choice_without_weights_npz_or_for_another_model(tiny_model, tmp_path):
    """Without weights.npz "auto" falls back to ONNX Runtime and "numba" is refused, naming the
    field; an unknown runtime is refused too."""
    path = tmp_path / "m"
    shutil.copytree(tiny_model[0], path)
    (path / "weights.npz").unlink()
    assert load_classifier(path).runtime == "onnx"
    with pytest.raises(FieldError, match="runtime"):
        load_classifier(path, "numba")
    with pytest.raises(FieldError, match="runtime"):
        load_classifier(path, "tensorrt")
    (path / "weights.npz").write_bytes(b"not an npz")
    with pytest.raises(FieldError, match="weights.npz"):
        load_classifier(path)


@pytest.mark.parametrize("missing", ["mnf.npz", "model.onnx", "labels.json", "weights.pt"])
def test_model_dir_with_a_missing_file_is_refused(tiny_model, tmp_path, missing):
    path = tmp_path / "m"
    shutil.copytree(tiny_model[0], path)
    (path / missing).unlink()
    with pytest.raises(FieldError, match=missing):
        ModelDir.load(path)


def test_model_dir_with_mismatched_files_is_refused(tiny_model, tmp_path):
    path = tmp_path / "m"
    shutil.copytree(tiny_model[0], path)
    cfg = json.loads((path / "config.json").read_text())
    cfg["n_bands"] = 17
    (path / "config.json").write_text(json.dumps(cfg))
    with pytest.raises(FieldError, match="n_bands"):
        ModelDir.load(path)
    cfg["n_bands"] = 16
    cfg["wavelength_nm"] = [w + 3.0 for w in cfg["wavelength_nm"]]
    (path / "config.json").write_text(json.dumps(cfg))
    with pytest.raises(FieldError, match="wavelength_nm"):
        ModelDir.load(path)
    cfg["wavelength_nm"] = [w - 3.0 for w in cfg["wavelength_nm"]]
    cfg["labels"] = ["a", "b", "c", "d"]
    (path / "config.json").write_text(json.dumps(cfg))
    with pytest.raises(FieldError, match="labels"):
        ModelDir.load(path)


def test_cube_with_other_bands_or_grid_is_refused(tiny_model, tiny_dataset):
    clf = Classifier(ModelDir.load(tiny_model[0]))
    scene = read_manifest(tiny_dataset)["splits"]["test"][0]
    cube = read_cube(tiny_dataset / scene / "cube.h5")
    cube.reflectance = cube.reflectance[..., :-1].copy()
    cube.wavelength_nm = cube.wavelength_nm[:-1]
    with pytest.raises(FieldError, match="n_bands"):
        clf.predict_proba(cube)
    cube = read_cube(tiny_dataset / scene / "cube.h5")
    cube.wavelength_nm = cube.wavelength_nm + 2.0
    with pytest.raises(FieldError, match="wavelength_nm"):
        clf.predict_proba(cube)


def test_same_seed_same_weights(tiny_dataset):
    import torch

    from spectralgrasp.perception.train import train_model

    torch.set_num_threads(1)
    src = open_source(tiny_dataset)
    cfg = TrainConfig.quick(model="ours", epochs=2, steps_per_epoch=10, max_train_per_class=300)
    a = train_model(src, cfg, evaluate_test=False).model.state_dict()
    b = train_model(src, cfg, evaluate_test=False).model.state_dict()
    c = train_model(
        src,
        TrainConfig.quick(model="ours", epochs=2, steps_per_epoch=10, max_train_per_class=300, seed=1),
        evaluate_test=False,
    ).model.state_dict()
    assert all(torch.equal(a[k], b[k]) for k in a)
    assert not all(torch.equal(a[k], c[k]) for k in a if a[k].dtype.is_floating_point)


def test_ema_weights_are_validated_and_kept_reproducibly(tiny_dataset):
    import torch

    from spectralgrasp.perception.train import train_model

    torch.set_num_threads(1)
    src = open_source(tiny_dataset)
    kw = dict(model="ours", epochs=2, steps_per_epoch=40, max_train_per_class=300)
    plain = train_model(src, TrainConfig.quick(**kw), evaluate_test=False)
    a = train_model(src, TrainConfig.quick(**kw, ema_decay=0.9), evaluate_test=False)
    b = train_model(src, TrainConfig.quick(**kw, ema_decay=0.9), evaluate_test=False)
    sa, sb, sp = (r.model.state_dict() for r in (a, b, plain))
    assert all(torch.equal(sa[k], sb[k]) for k in sa)  # same seed, same averaged weights
    assert not all(torch.equal(sa[k], sp[k]) for k in sa if sa[k].dtype.is_floating_point)
    assert set(sa) == set(sp) and a.fit.best_val_aa > 0.5  # a plain model's weights, and they classify


def test_sample_bootstrap_interval_spreads_with_the_samples_not_the_pixels():
    # ten samples of 1000 px each, all at 0.9: the interval is that point, however few samples
    same = {f"s{i}": (900, 1000) for i in range(10)}
    assert sample_bootstrap_ci(same) == pytest.approx([0.9, 0.9])
    # the same pixel count and OA, but samples at 0.8 and 1.0: wide, as the per-pixel one is not
    mixed = {f"s{i}": ((800, 1000) if i % 2 else (1000, 1000)) for i in range(10)}
    lo, hi = sample_bootstrap_ci(mixed)
    assert lo < 0.87 < 0.93 < hi and lo <= 0.9 <= hi
    assert sample_bootstrap_ci(mixed, seed=0) == sample_bootstrap_ci(mixed, seed=0)  # seeded
    assert np.isnan(sample_bootstrap_ci({})).all()


def test_paired_sample_bootstrap_cancels_what_the_samples_share():
    # b is right on 10 more pixels of every sample than a; the samples differ a lot in difficulty
    a = {f"s{i}": (500 + 50 * i, 1000) for i in range(10)}
    b = {k: (ok + 10, n) for k, (ok, n) in a.items()}
    assert paired_sample_bootstrap_ci(a, b) == pytest.approx([0.01, 0.01])
    lo, hi = paired_sample_bootstrap_ci(b, a)
    assert hi < 0 and lo == pytest.approx(-0.01)
    assert np.isnan(paired_sample_bootstrap_ci(a, {"other": (1, 2)})).all()  # not the same samples


def test_dataset_test_evaluation_counts_pixels_per_physical_sample(tiny_dataset):
    from spectralgrasp.perception.train import _add_sample_counts

    src = open_source(tiny_dataset)
    im = src.images["test"][0]
    assert im.samples is not None and len(im.samples) >= int(im.instances.max()) + 1
    lab = im.targets >= 0
    counts: dict = {}
    correct = np.zeros(int(lab.sum()), bool)
    correct[::2] = True
    _add_sample_counts(counts, im, lab, correct)
    manifest = read_manifest(tiny_dataset)
    assert sum(c[1] for c in counts.values()) == int(lab.sum())
    assert sum(c[0] for c in counts.values()) == int(correct.sum())
    assert all(manifest["sample_split"][k] == "test" for k in counts)  # only the test split's samples
