"""Loaders for user data: MATLAB (v5 and v7.3) benchmark layouts and ENVI, with typed errors."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.io

from spectralgrasp.datasets.loaders import INDIAN_PINES, load_envi, load_labeled, load_mat
from spectralgrasp.errors import CubeFormatError, FieldError

H, W, B = 9, 7, 5


def _cube(seed=0):
    return np.random.default_rng(seed).uniform(0, 8000, (H, W, B)).astype(np.uint16)


def _gt(seed=0):
    return np.random.default_rng(seed + 1).integers(0, 17, (H, W)).astype(np.uint8)


def test_indian_pines_layout_in_two_files(tmp_path):
    cube, gt = _cube(), _gt()
    scipy.io.savemat(tmp_path / "Indian_pines_corrected.mat", {"indian_pines_corrected": cube})
    scipy.io.savemat(tmp_path / "Indian_pines_gt.mat", {"indian_pines_gt": gt})
    lc = load_mat(tmp_path / "Indian_pines_corrected.mat")
    assert lc.cube.dtype == np.float32 and lc.cube.shape == (H, W, B)
    np.testing.assert_array_equal(lc.cube, cube.astype(np.float32))
    np.testing.assert_array_equal(lc.labels, gt)
    assert lc.cube_key == "indian_pines_corrected" and lc.labels_key == "indian_pines_gt"
    assert lc.class_names == INDIAN_PINES and lc.background == 0
    assert lc.labelled().sum() == (gt > 0).sum()
    # the same through the dispatcher, with the labels file named
    lc2 = load_labeled(tmp_path / "Indian_pines_corrected.mat", tmp_path / "Indian_pines_gt.mat")
    np.testing.assert_array_equal(lc2.labels, gt)


def test_heuristic_keys_one_file_with_wavelengths(tmp_path):
    wl_um = np.linspace(0.4, 1.0, B)
    scipy.io.savemat(
        tmp_path / "scene.mat",
        {"data": _cube().astype(np.float64), "map": _gt().astype(np.float64), "wavelength": wl_um},
    )
    lc = load_mat(tmp_path / "scene.mat")
    assert (lc.cube_key, lc.labels_key) == ("data", "map")
    np.testing.assert_allclose(lc.wavelength_nm, wl_um * 1000)
    assert lc.labels.dtype == np.int32


def test_mat_errors(tmp_path):
    p = tmp_path / "two.mat"
    scipy.io.savemat(p, {"a": _cube(0), "b": _cube(1), "gt": _gt()})
    with pytest.raises(FieldError, match="ambiguous.*cube") as e:
        load_mat(p)
    assert "cube_key" in str(e.value)
    lc = load_mat(p, cube_key="b")
    np.testing.assert_array_equal(lc.labels, _gt())
    with pytest.raises(FieldError, match="no variable named 'c'"):
        load_mat(p, cube_key="c")
    # ground truth of another image
    q = tmp_path / "mismatch.mat"
    scipy.io.savemat(q, {"cube": _cube(), "gt": np.zeros((H + 1, W), np.uint8)})
    with pytest.raises(FieldError, match="shape mismatch"):
        load_mat(q)
    with pytest.raises(FieldError, match="label map is 10 x 7 but the cube is 9 x 7"):
        load_mat(q, labels_key="gt")
    # missing ground truth
    r = tmp_path / "alone.mat"
    scipy.io.savemat(r, {"cube": _cube()})
    with pytest.raises(FieldError, match="no ground truth"):
        load_mat(r)
    # wrong dtypes
    s = tmp_path / "complex.mat"
    scipy.io.savemat(s, {"cube": _cube().astype(np.complex64), "gt": _gt()})
    with pytest.raises(CubeFormatError, match="wrong dtype complex64"):
        load_mat(s, cube_key="cube")
    t = tmp_path / "fraclabels.mat"
    scipy.io.savemat(t, {"cube": _cube(), "gt": _gt() + 0.5})
    with pytest.raises(FieldError, match="not whole numbers"):
        load_mat(t, labels_key="gt")
    with pytest.raises(FieldError, match="does not exist"):
        load_mat(tmp_path / "nope.mat")
    (tmp_path / "junk.mat").write_bytes(b"not a mat file at all" * 10)
    with pytest.raises(FieldError, match="not a readable MATLAB file"):
        load_mat(tmp_path / "junk.mat")


def test_mat_v73_via_h5py(tmp_path):
    import h5py

    cube, gt = _cube().astype(np.float64), _gt().astype(np.float64)
    p = tmp_path / "PaviaU.mat"
    # MATLAB v7.3: HDF5 with a 512-byte user block holding the MAT header; arrays column-major.
    with h5py.File(p, "w", userblock_size=512) as h5:
        h5.create_dataset("paviaU", data=cube.T)
        h5.create_dataset("paviaU_gt", data=gt.T)
    with open(p, "r+b") as f:
        f.write(b"MATLAB 7.3 MAT-file, Platform: GLNXA64, Created on: Mon Jan  1 00:00:00 2024 HDF5 schema 1.00 .")
    lc = load_mat(p)
    np.testing.assert_array_equal(lc.cube, cube.astype(np.float32))
    np.testing.assert_array_equal(lc.labels, gt.astype(np.int32))
    assert lc.class_names[1] == "Asphalt"


def _write_envi(tmp_path, cube, wl_um=None):
    import spectral.io.envi as envi

    meta = {}
    if wl_um is not None:
        meta = {"wavelength": [f"{w}" for w in wl_um], "wavelength units": "Micrometers"}
    envi.save_image(
        str(tmp_path / "cube.hdr"), cube, dtype=np.float32, interleave="bil", metadata=meta, ext=".img", force=True
    )
    return tmp_path / "cube.hdr"


def test_envi_cube_and_classification(tmp_path):
    import spectral.io.envi as envi

    cube, gt = _cube().astype(np.float32), _gt() % 4
    wl = np.linspace(0.45, 0.95, B)
    hdr = _write_envi(tmp_path, cube, wl)
    envi.save_classification(
        str(tmp_path / "classes.hdr"), gt, class_names=["none", "a", "b", "c"], ext=".img", force=True
    )
    lc = load_envi(hdr, tmp_path / "classes.hdr")
    np.testing.assert_array_equal(lc.cube, cube)
    np.testing.assert_array_equal(lc.labels, gt)
    np.testing.assert_allclose(lc.wavelength_nm, wl * 1000)
    assert lc.class_names == ("none", "a", "b", "c")
    lc2 = load_envi(hdr, labels=gt.astype(np.int64))
    np.testing.assert_array_equal(lc2.labels, gt)
    with pytest.raises(FieldError, match="label map is"):
        load_envi(hdr, labels=np.zeros((H, W + 2), int))
    with pytest.raises(FieldError, match="labels_hdr"):
        load_envi(hdr)


def test_envi_truncated_and_missing(tmp_path):
    hdr = _write_envi(tmp_path, _cube().astype(np.float32))
    data = tmp_path / "cube.img"
    data.write_bytes(data.read_bytes()[:-40])
    with pytest.raises(CubeFormatError, match="truncated") as e:
        load_envi(hdr, labels=_gt())
    assert "(data file)" in str(e.value)
    data.unlink()
    with pytest.raises(CubeFormatError, match="data file"):
        load_envi(hdr, labels=_gt())
    with pytest.raises(CubeFormatError, match="does not exist"):
        load_envi(tmp_path / "absent.hdr", labels=_gt())


def test_dispatch_rejects_unknown(tmp_path):
    (tmp_path / "x.tif").write_bytes(b"\0")
    with pytest.raises(FieldError, match="unknown kind of file"):
        load_labeled(tmp_path / "x.tif")
