"""Shared fixtures: a tiny dataset folder made with a stand-in imager, and a model trained on it."""

from __future__ import annotations

import numpy as np
import pytest

from spectralgrasp.cube.cubefile import Cube

WL = np.linspace(420.0, 980.0, 16)


def fake_image(scene, seed, quick=False, references=None, shape=(72, 48), wl=WL):
    """The scene sampled on a small grid at 16 wavelengths, with noise (no simulator: fast)."""
    h, w = shape
    x = np.linspace(-150.0, 150.0, w)
    y = np.linspace(-240.0, 250.0, h)
    X, Y = np.meshgrid(x, y)
    r = scene.reflectance_at(X.ravel(), Y.ravel(), wl).reshape(h, w, wl.size)
    r = r + np.random.default_rng(seed).normal(0.0, 0.004, r.shape)
    valid = np.ones((h, w), bool)
    valid[0, :5] = False
    r[~valid] = np.nan
    return Cube(r.astype(np.float32), x, y, wl.copy(), valid, attrs={"imager": "fake"}), {"imager": "fake"}, "refs"


def _fake_dataset(out, n_scenes: int, seed: int, samples_per_class: tuple[int, int, int]):
    """A discrete-layout dataset folder imaged by fake_image instead of the simulator."""
    from spectralgrasp.datasets import make

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(make, "image_scene", fake_image)
        make.make_dataset(
            out, n_scenes=n_scenes, seed=seed, layout="discrete", rgb=False, samples_per_class=samples_per_class
        )
    return out


@pytest.fixture(scope="session")
def tiny_dataset(tmp_path_factory):
    return _fake_dataset(tmp_path_factory.mktemp("perception") / "ds", 4, 3, (3, 1, 2))


@pytest.fixture(scope="session")
def tiny_dataset_other_samples(tmp_path_factory):
    """Like tiny_dataset, with another seed: none of its physical samples is in tiny_dataset."""
    return _fake_dataset(tmp_path_factory.mktemp("perception") / "ds_other", 2, 4, (1, 0, 1))


@pytest.fixture(scope="session")
def tiny_model(tiny_dataset, tmp_path_factory):
    import torch

    from spectralgrasp.perception.pixels import open_source
    from spectralgrasp.perception.train import TrainConfig, save_result, train_model

    torch.set_num_threads(1)
    source = open_source(tiny_dataset)
    result = train_model(source, TrainConfig.quick(model="ours", epochs=4, steps_per_epoch=30))
    out = tmp_path_factory.mktemp("model") / "m"
    save_result(out, result, source, "test")
    return out, result, source
