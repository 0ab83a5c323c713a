"""`train-objects`: a model dir's object model refitted on a piece set, written safely, read back."""

from __future__ import annotations

import shutil

import numpy as np
import pytest

from spectralgrasp.datasets.pieces import PieceSet, dataset_pieces, write_pieces
from spectralgrasp.errors import FieldError
from spectralgrasp.perception.tests.conftest import WL


def _pieces(labels, dyes=("black", "white"), n=6, seed=0, wl=WL) -> PieceSet:
    rng = np.random.default_rng(seed)
    rows, fib, dye = [], [], []
    for d in dyes:
        for fi, f in enumerate(labels):
            band = np.exp(-0.5 * ((wl - (600.0 + 80.0 * fi)) / 50.0) ** 2)
            for _ in range(n):
                rows.append((0.03 if d == "black" else 0.6) * (1 + rng.normal(0, 0.05)) * (1 - 0.3 * band))
                fib.append(f)
                dye.append(d)
    k = len(rows)
    return PieceSet(
        np.array(rows),
        np.full(k, 900),
        np.array(fib),
        np.array(dye),
        np.array([f"q{seed}-{i}" for i in range(k)]),
        np.asarray(wl, float),
        f"synthetic seed {seed}",
    )


def test_train_objects_replaces_the_object_model_and_keeps_the_network(tiny_model, tmp_path):
    from spectralgrasp.perception.classify import Classifier
    from spectralgrasp.perception.modeldir import ModelDir
    from spectralgrasp.perception.object_model import DyeGatedObjectModel
    from spectralgrasp.perception.train_objects import CARD_HEADING, train_objects

    src, _, _ = tiny_model
    md = tmp_path / "m"
    shutil.copytree(src, md)
    before = (md / "model.onnx").read_bytes()
    labels = ModelDir.load(md).labels
    figs = train_objects(md, _pieces(labels), _pieces(labels, seed=1), command="test")
    assert figs["train_pieces"] == 2 * len(labels) * 6
    assert figs["validation"]["accuracy"] == 1.0 and set(figs["validation"]["per_dye"]) == {"black", "white"}
    loaded = ModelDir.load(md)
    assert isinstance(loaded.object_model, DyeGatedObjectModel) and loaded.object_model.input == "log_reflectance"
    assert loaded.config["object_model"]["figures"]["validation"]["pieces"] == 2 * len(labels) * 6
    assert (md / "model.onnx").read_bytes() == before
    # the figures of the object model `train` fitted are kept apart: they describe the replaced model
    import json

    old_cfg = json.loads((src / "config.json").read_text())
    assert "objects" not in loaded.config
    assert loaded.config["object_model"].get("replaced") == (
        {"objects": old_cfg["objects"]} if "objects" in old_cfg else None
    )
    train_objects(md, _pieces(labels, seed=2))  # again: the card's section is replaced, not repeated
    assert (md / "README.md").read_text().count(CARD_HEADING) == 1
    assert not [p for p in md.iterdir() if p.name.startswith(".")]  # no temporary left behind
    # the classifier hands the cube's own spectra to the object stage, and no MNF features
    clf = Classifier(ModelDir.load(md))

    class C:
        reflectance = np.full((8, 9, WL.size), 0.3, np.float32)
        valid = np.ones((8, 9), bool)
        wavelength_nm = WL

    pp = clf.predict_proba(C())
    assert pp.spectra is C.reflectance and pp.features is None and pp.object_model is clf.object_model


def test_train_objects_refuses_pieces_of_another_camera_and_names_it(tiny_model, tmp_path):
    from spectralgrasp.perception.modeldir import ModelDir
    from spectralgrasp.perception.train_objects import train_objects

    src, _, _ = tiny_model
    md = tmp_path / "m"
    shutil.copytree(src, md)
    labels = ModelDir.load(md).labels
    with pytest.raises(FieldError, match="wavelength_nm"):
        train_objects(md, _pieces(labels, wl=np.linspace(400.0, 1000.0, 30)))
    with pytest.raises(FieldError, match="no piece of the model's labels"):
        train_objects(md, _pieces(("cotton", "polyester")))
    assert (
        (md / "objects.npz").read_bytes() == (src / "objects.npz").read_bytes()
        if (src / "objects.npz").exists()
        else not (md / "objects.npz").exists()
    )


def test_dataset_pieces_reads_the_labelled_pieces_of_a_split(tiny_dataset):
    from spectralgrasp.datasets.make import read_manifest

    p = dataset_pieces(tiny_dataset, "train", min_px=5)  # the tiny dataset's pieces are ~7 x 7 px
    m = read_manifest(tiny_dataset)
    assert len(p) > 0 and p.wavelength_nm.size == WL.size
    assert set(p.dye.tolist()) <= {"black", "white", "blue", "yellow"}
    assert all(m["sample_split"][s] == "train" for s in p.sample_id)
    with pytest.raises(FieldError, match="no 'nosuch' scene"):
        dataset_pieces(tiny_dataset, "nosuch")
    none = dataset_pieces(tiny_dataset, "train", min_px=10**6)  # no piece that large: an empty set, not an error
    assert len(none) == 0 and none.mean_reflectance.shape == (0, WL.size) and none.fibre.shape == (0,)
    assert none.n_px.dtype == np.int64


def test_cli_dataset_pieces_and_train_objects(tiny_model, tmp_path):
    from typer.testing import CliRunner

    from spectralgrasp.cli.main import app
    from spectralgrasp.perception.modeldir import ModelDir

    src, _, _ = tiny_model
    md = tmp_path / "m"
    shutil.copytree(src, md)
    labels = ModelDir.load(md).labels
    write_pieces(tmp_path / "tr.npz", _pieces(labels))
    r = CliRunner().invoke(
        app, ["train-objects", str(md), "--pieces", str(tmp_path / "tr.npz"), "--validation", str(tmp_path / "tr.npz")]
    )
    assert r.exit_code == 0, r.output
    assert "validation" in r.output and "black 1.0000" in r.output
    r = CliRunner().invoke(app, ["dataset", "pieces", "-o", str(tmp_path / "x.npz")])
    assert r.exit_code != 0 and "exactly one of --simulate" in r.output
