"""A stand-in for the PRISM imager: the dataset machinery is tested without the simulator.

`fake_imager` samples the scene's reflectance on a small metric grid at a few wavelengths and adds
noise, returning a real `Cube`; monkeypatched over `datasets.make.image_scene`.
"""

from __future__ import annotations

import numpy as np
import pytest

from spectralgrasp.cube.cubefile import Cube


def fake_image(scene, seed, quick=False, references=None, shape=(120, 70), wl=np.linspace(420.0, 980.0, 12)):
    h, w = shape
    x = np.linspace(-150.0, 150.0, w)
    y = np.linspace(-240.0, 250.0, h)
    X, Y = np.meshgrid(x, y)
    r = scene.reflectance_at(X.ravel(), Y.ravel(), wl).reshape(h, w, wl.size)
    r = r + np.random.default_rng(seed).normal(0.0, 0.005, r.shape).astype(np.float32)
    valid = np.ones((h, w), bool)
    valid[0, :3] = False  # a few invalid pixels, as real cubes have
    r[~valid] = np.nan
    return Cube(r.astype(np.float32), x, y, wl.copy(), valid, attrs={"imager": "fake"}), {"imager": "fake"}, "refs"


@pytest.fixture
def fake_imager(monkeypatch):
    from spectralgrasp.datasets import make

    monkeypatch.setattr(make, "image_scene", fake_image)
    return fake_image
