"""make_pictures writes readable PNGs of a scene folder and of a lone cube file."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
from PIL import Image

sys.path.insert(0, str(Path(__file__).parent))
from _dataset_fakes import fake_image, fake_imager  # noqa: E402,F401  (fixture)

from spectralgrasp.cube.cubefile import write_cube
from spectralgrasp.datasets.make import make_dataset
from spectralgrasp.datasets.pictures import make_pictures
from spectralgrasp.world.scenes import make_scene


def test_pictures_of_a_scene_folder(tmp_path, fake_imager):
    m = make_dataset(tmp_path / "ds", n_scenes=1, seed=3, layout="cluttered")
    folder = tmp_path / "ds" / m["scenes"][0]["id"]
    written = make_pictures(folder, tmp_path / "pics")
    names = [p.name for p in written]
    assert names == [f"{folder.name}_{k}.png" for k in ("pseudo_rgb", "rgb", "ground_truth", "spectra")]
    for p in written:
        img = np.asarray(Image.open(p))
        assert img.ndim == 3 and img.shape[0] > 50 and img.std() > 5  # not blank
    # the RGB picture is the scene's own render
    np.testing.assert_array_equal(np.asarray(Image.open(written[1])), np.asarray(Image.open(folder / "rgb.png")))


def test_pictures_of_a_lone_cube(tmp_path):
    cube, _, _ = fake_image(make_scene(seed=1), seed=1)
    write_cube(tmp_path / "c.h5", cube)
    written = make_pictures(tmp_path / "c.h5", tmp_path / "pics")
    assert [p.name for p in written] == ["c_pseudo_rgb.png", "c_rgb.png"]
    rgb = np.asarray(Image.open(written[1]))
    assert rgb.shape == cube.valid.shape + (3,) and rgb.std() > 5
