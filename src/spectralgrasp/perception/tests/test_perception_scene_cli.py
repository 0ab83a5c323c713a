"""`spectralgrasp perceive`: objects JSON + overlay PNG; bad or mismatched input fails clearly."""

import json
import sys
from pathlib import Path

import numpy as np
from typer.testing import CliRunner

from spectralgrasp.cli.main import app
from spectralgrasp.cube.cubefile import write_cube
from spectralgrasp.perception.baselines import GaussianPixelClassifier
from spectralgrasp.perception.model_io import save_baseline
from spectralgrasp.perception.pipeline import rle_to_mask

sys.path.insert(0, str(Path(__file__).parent))
from _scene_synth import make_cube, rect  # noqa: E402

runner = CliRunner()
SHAPE = (150, 160)
NAMES = ("wool/blue", "acetate/yellow")


def _files(tmp_path):
    pieces = [(rect(SHAPE, 15, 85, 15, 85), "wool/blue"), (rect(SHAPE, 80, 140, 90, 150), "acetate/yellow")]
    train, inst = make_cube(SHAPE, pieces, seed=5)
    m = inst >= 0
    clf = GaussianPixelClassifier(n_components=5).fit(train.reflectance[m], inst[m], NAMES, train.wavelength_nm)
    save_baseline(tmp_path / "model", clf)
    cube, _ = make_cube(SHAPE, pieces, seed=6)
    write_cube(tmp_path / "cube.h5", cube)
    return tmp_path / "cube.h5", tmp_path / "model"


def test_perceive_writes_objects_and_overlay(tmp_path):
    cube, model = _files(tmp_path)
    cfg = tmp_path / "cfg.json"
    cfg.write_text(json.dumps({"decision": {"bins": {"wool/blue": "bin A", "acetate/yellow": "bin B"}}}))
    out, png = tmp_path / "objects.json", tmp_path / "overlay.png"
    res = runner.invoke(
        app,
        [
            "perceive",
            str(cube),
            "--model",
            str(model),
            "-o",
            str(out),
            "--png",
            str(png),
            "--config",
            str(cfg),
            "--cup-diameter-mm",
            "25",
        ],
    )
    assert res.exit_code == 0, res.output
    doc = json.loads(out.read_text())
    assert doc["format"] == "spectralgrasp.objects"
    assert sorted(o["label"] for o in doc["objects"]) == sorted(NAMES)
    assert doc["decision"]["bin"] in ("bin A", "bin B") and doc["decision"]["suction_xy_mm"] is not None
    for o in doc["objects"]:
        assert o["suction"] and o["suction"][0]["footprint_fits"]
        px_mm2 = abs(doc["grid"]["dx_mm"] * doc["grid"]["dy_mm"])
        assert abs(rle_to_mask(o["mask_rle"]).sum() * px_mm2 - o["area_mm2"]) < 0.1
    assert set(doc["timings_s"]) >= {"segment_s", "classify_s", "total_s"}
    assert png.stat().st_size > 0
    assert "next: object" in res.output


def test_perceive_refuses_bad_and_mismatched_input(tmp_path):
    cube, model = _files(tmp_path)
    out = tmp_path / "o.json"
    # not a cube
    junk = tmp_path / "junk.h5"
    junk.write_bytes(b"not hdf5")
    res = runner.invoke(app, ["perceive", str(junk), "--model", str(model), "-o", str(out)])
    assert res.exit_code == 2 and "junk.h5" in res.output and "HDF5" in res.output
    # a cube of another camera (other band count)
    other, _ = make_cube((40, 40), [], wl=np.linspace(420.0, 980.0, 25))
    write_cube(tmp_path / "other.h5", other)
    res = runner.invoke(app, ["perceive", str(tmp_path / "other.h5"), "--model", str(model), "-o", str(out)])
    assert res.exit_code == 2 and "bands" in res.output
    # no model there
    res = runner.invoke(app, ["perceive", str(cube), "--model", str(tmp_path / "nope"), "-o", str(out)])
    assert res.exit_code == 2 and "does not exist" in res.output
    # SAM without a checkpoint
    res = runner.invoke(app, ["perceive", str(cube), "--model", str(model), "-o", str(out), "--segmenter", "sam"])
    assert res.exit_code == 2 and "--sam-checkpoint" in res.output
    # unknown config key
    cfg = tmp_path / "cfg.json"
    cfg.write_text(json.dumps({"suction": {"cup_size": 3}}))
    res = runner.invoke(app, ["perceive", str(cube), "--model", str(model), "-o", str(out), "--config", str(cfg)])
    assert res.exit_code == 2 and "cup_size" in res.output
    assert not out.exists()


def test_recognition_experiment_is_a_command(monkeypatch, tmp_path):
    from spectralgrasp.experiments import recognition

    seen = {}

    def fake_run(json_path, quick, model_dir, save_models, progress, gaussian):
        seen.update(quick=quick, model_dir=model_dir, save_models=save_models, gaussian=gaussian)
        progress("test scene 1 (discrete): 1.0 s")
        return {"summary": {"discrete_hsi_object_accuracy": 1.0}}

    monkeypatch.setattr(recognition, "run", fake_run)
    res = runner.invoke(
        app,
        [
            "experiment",
            "recognition",
            "--json",
            str(tmp_path / "r.json"),
            "--quick",
            "--save-models",
            str(tmp_path / "m"),
        ],
    )
    assert res.exit_code == 0, res.output
    assert seen == {"quick": True, "model_dir": None, "save_models": tmp_path / "m", "gaussian": False}
    assert "discrete_hsi_object_accuracy" in res.output


def test_perceive_with_the_shipped_model_refuses_a_cube_of_other_bands(tmp_path):
    from spectralgrasp.perception.model_io import load_model
    from spectralgrasp.perception.modeldir import default_model_dir

    clf = load_model(default_model_dir())  # a spectral model folder goes to the classifier package's loader
    assert tuple(clf.labels) == ("linen", "wool", "silk", "acetate")
    cube, _ = _files(tmp_path)
    out = tmp_path / "o.json"
    for extra in ([], ["--model", str(default_model_dir())]):
        res = runner.invoke(app, ["perceive", str(cube), "-o", str(out)] + extra)
        assert res.exit_code == 2 and ("bands" in res.output or "n_bands" in res.output), res.output
    assert not out.exists()
