"""classify-batch's file handling without a model or a cluster: which files are cubes, where the
results go."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from spectralgrasp.cluster.perception import SUFFIX, find_cubes, output_path
from spectralgrasp.cube.cubefile import Cube, write_cube
from spectralgrasp.errors import FieldError


def _cube(path: Path) -> None:
    r = np.full((4, 3, 2), 0.5, np.float32)
    write_cube(path, Cube(r, np.arange(3.0), np.arange(4.0), np.array([500.0, 600.0]), np.ones((4, 3), bool)))


def test_only_corrected_cubes_are_found_and_results_mirror_the_folder(tmp_path):
    _cube(tmp_path / "b" / "cube.h5")
    _cube(tmp_path / "a.h5")
    (tmp_path / "b" / "labels.h5").write_bytes(b"not even hdf5")
    import h5py

    with h5py.File(tmp_path / "b" / "other.h5", "w") as h5:
        h5.attrs["format"] = "spectralgrasp.labels"
    _cube(tmp_path / "b" / ("old" + SUFFIX))  # an earlier run's output beside the cubes is skipped
    assert find_cubes(tmp_path) == [tmp_path / "a.h5", tmp_path / "b" / "cube.h5"]
    assert (
        output_path(tmp_path / "b" / "cube.h5", tmp_path, tmp_path / "out")
        == tmp_path / "out" / "b" / "cube.classes.h5"
    )


def test_a_folder_without_cubes_is_an_error_naming_it(tmp_path):
    with pytest.raises(FieldError, match="holds no corrected cube"):
        find_cubes(tmp_path)
    with pytest.raises(FieldError, match="is not a folder"):
        find_cubes(tmp_path / "missing")
