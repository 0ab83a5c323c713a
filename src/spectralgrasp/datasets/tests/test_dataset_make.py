"""make_dataset: folder, manifest round trip, split by physical sample, atomicity.

The PRISM imager is replaced by `_dataset_fakes.fake_image` (the scene sampled on a small grid), so
these tests check the dataset machinery alone; `test_quick_dataset_with_the_simulator` runs the
real simulator (quick camera, ~3 s).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parent))
from _dataset_fakes import fake_imager  # noqa: E402,F401  (fixture)

from spectralgrasp.cube.cubefile import read_cube
from spectralgrasp.datasets import make
from spectralgrasp.datasets.loaders import load_scene
from spectralgrasp.datasets.make import make_dataset, read_labels, read_manifest
from spectralgrasp.errors import FieldError


def test_dataset_folder_manifest_and_split(tmp_path, fake_imager):
    out = tmp_path / "ds"
    m = make_dataset(out, n_scenes=4, seed=7, layout="mixed", rgb=True)
    assert m["n_scenes"] == 4 and len(m["scenes"]) == 4
    assert read_manifest(out) == m  # round trip
    assert json.loads((out / "manifest.json").read_text()) == m
    assert (out / "README.md").read_text().startswith("# Simulated textile dataset")
    assert {s["layout"] for s in m["scenes"]} == {"discrete", "cluttered"}
    # by physical sample: a test sample never lies in a training scene
    seen: dict[str, set[str]] = {}
    for s in m["scenes"]:
        for sid in s["sample_ids"]:
            seen.setdefault(s["split"], set()).add(sid)
            assert m["sample_split"][sid] == s["split"]
        for f in s["files"].values():
            assert (out / f).exists()
    assert "test" in seen and "train" in seen
    assert not seen["train"] & seen["test"]
    assert not seen["train"] & seen.get("validation", set())
    # labels: shapes, per-instance split column, visible fraction
    s0 = m["scenes"][0]
    cube = read_cube(out / s0["files"]["cube"])
    lab = read_labels(out / s0["files"]["labels"])
    assert lab.class_id.shape == cube.valid.shape
    np.testing.assert_array_equal(lab.x_mm, cube.x_mm)
    assert set(lab.instances["split"]) == {s0["split"]}
    assert list(lab.instances["sample_id"]) == s0["sample_ids"]
    assert np.all((lab.instances["visible_fraction"] >= 0) & (lab.instances["visible_fraction"] <= 1))
    assert (
        lab.class_names[int(lab.instances["class_id"][0])] == f"{lab.instances['fibre'][0]}/{lab.instances['dye'][0]}"
    )
    lc = load_scene(out / s0["id"])
    assert lc.background == -1 and lc.labels.shape == cube.valid.shape
    assert np.all(lc.labels[~cube.valid] == -1)
    # reproducible: the same seed gives the same manifest and the same labels
    m2 = make_dataset(tmp_path / "ds2", n_scenes=4, seed=7, layout="mixed", rgb=True)
    assert m2 == m
    lab2 = read_labels(tmp_path / "ds2" / s0["files"]["labels"])
    np.testing.assert_array_equal(lab2.instance_stack, lab.instance_stack)


def test_dataset_is_written_atomically(tmp_path, fake_imager, monkeypatch):
    out = tmp_path / "ds"
    first = make_dataset(out, n_scenes=2, seed=1, layout="discrete", rgb=False)
    calls = {"n": 0}

    def failing(scene, seed, quick=False, references=None):
        calls["n"] += 1
        if calls["n"] == 2:
            raise RuntimeError("simulated crash")
        return fake_imager(scene, seed, quick)

    monkeypatch.setattr(make, "image_scene", failing)
    with pytest.raises(RuntimeError, match="simulated crash"):
        make_dataset(out, n_scenes=3, seed=2, layout="discrete", rgb=False)
    assert read_manifest(out) == first  # the earlier dataset is untouched
    assert [p.name for p in tmp_path.iterdir()] == ["ds"]  # no partial folder left behind
    calls["n"] = 0
    with pytest.raises(RuntimeError):
        make_dataset(tmp_path / "new", n_scenes=3, seed=2, rgb=False)
    assert not (tmp_path / "new").exists()


def test_dataset_errors(tmp_path, fake_imager):
    with pytest.raises(FieldError, match="layout"):
        make_dataset(tmp_path / "a", n_scenes=1, seed=0, layout="piles")
    with pytest.raises(FieldError, match="n_scenes"):
        make_dataset(tmp_path / "a", n_scenes=0, seed=0)
    with pytest.raises(FieldError, match="difficulty"):
        make_dataset(tmp_path / "a", n_scenes=1, seed=0, difficulty="nightmare")
    busy = tmp_path / "busy"
    busy.mkdir()
    (busy / "thesis.tex").write_text("x")
    with pytest.raises(FieldError, match="not empty"):
        make_dataset(busy, n_scenes=1, seed=0)
    with pytest.raises(FieldError, match="does not exist"):
        read_manifest(tmp_path / "nothing")


def test_quick_dataset_with_the_simulator(tmp_path):
    m = make_dataset(tmp_path / "ds", n_scenes=2, seed=0, quick=True)
    assert m["n_scenes"] == 2
    for s in m["scenes"]:
        cube = read_cube(tmp_path / "ds" / s["files"]["cube"])
        lab = read_labels(tmp_path / "ds" / s["files"]["labels"])
        assert lab.class_id.shape == cube.valid.shape
        assert (lab.class_id >= 0).mean() > 0.05  # pieces are in view
        assert cube.valid.mean() > 0.9


def test_dataset_make_cli_takes_the_sample_counts_and_can_skip_rgb(tmp_path, fake_imager):
    from typer.testing import CliRunner

    from spectralgrasp.cli.main import app

    out = tmp_path / "ds"
    r = CliRunner().invoke(
        app,
        [
            "dataset",
            "make",
            "--out",
            str(out),
            "--scenes",
            "3",
            "--seed",
            "2",
            "--samples-per-class",
            "2,1,1",
            "--no-rgb",
        ],
    )
    assert r.exit_code == 0, r.output
    m = read_manifest(out)
    assert m["parameters"]["samples_per_class"] == {"train": 2, "validation": 1, "test": 1}
    n_classes = len(m["classes_used"])
    splits = list(m["sample_split"].values())
    assert (splits.count("train"), splits.count("validation"), splits.count("test")) == (
        2 * n_classes,
        n_classes,
        n_classes,
    )
    assert not any("rgb" in s["files"] for s in m["scenes"])
    # the default is the library's, and a malformed count names the option
    r = CliRunner().invoke(app, ["dataset", "make", "--help"])
    assert "6,2,3" in r.output and ",".join(map(str, make.SAMPLES_PER_CLASS)) == "6,2,3"
    for bad in ("1,2", "0,1,1", "a,b,c", "1,-1,1"):
        r = CliRunner().invoke(app, ["dataset", "make", "--out", str(tmp_path / "bad"), "--samples-per-class", bad])
        assert r.exit_code != 0 and "--samples-per-class" in r.output, bad
        assert not (tmp_path / "bad").exists()
