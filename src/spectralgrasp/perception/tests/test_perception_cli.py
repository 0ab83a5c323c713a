"""`classify` on the command line with a trained model dir; `train` errors name the problem."""

from __future__ import annotations

import h5py
import numpy as np
import pytest
from typer.testing import CliRunner

from spectralgrasp.cli.main import app
from spectralgrasp.datasets.make import read_manifest

runner = CliRunner()


def test_classify_command_writes_probabilities_and_png(tiny_model, tiny_dataset, tmp_path):
    scene = read_manifest(tiny_dataset)["splits"]["test"][0]
    out, png = tmp_path / "labels.h5", tmp_path / "labels.png"
    res = runner.invoke(
        app,
        [
            "classify",
            str(tiny_dataset / scene / "cube.h5"),
            "--model",
            str(tiny_model[0]),
            "-o",
            str(out),
            "--png",
            str(png),
            "--threads",
            "1",
        ],
    )
    assert res.exit_code == 0, res.output
    assert "pixels classified" in res.output and png.stat().st_size > 0
    with h5py.File(out) as h5:
        p = h5["probabilities"][()]
        m = h5["mask"][()]
        assert p.shape[2] == 4 and np.isnan(p[~m]).all() and np.allclose(p[m].sum(-1), 1, atol=1e-5)


def test_classify_refuses_a_cube_of_another_camera(tiny_dataset, tmp_path):
    scene = read_manifest(tiny_dataset)["splits"]["test"][0]
    res = runner.invoke(app, ["classify", str(tiny_dataset / scene / "cube.h5"), "-o", str(tmp_path / "x.h5")])
    # the shipped default model is for the full 448-band sensor; the tiny cube has 16 bands
    assert res.exit_code == 2 and "n_bands" in res.output


def test_train_refuses_a_folder_without_data(tmp_path):
    res = runner.invoke(app, ["train", "--data", str(tmp_path), "-o", str(tmp_path / "m")])
    assert res.exit_code == 2 and "error" in res.output


@pytest.mark.slow
def test_experiment_classifiers_quick_runs_the_five_networks_and_the_classical_references(tiny_dataset, tmp_path):
    import json

    out = tmp_path / "classifiers.json"
    res = runner.invoke(
        app, ["experiment", "classifiers", "--quick", "--data", str(tiny_dataset), "--json", str(out), "--threads", "1"]
    )
    assert res.exit_code == 0, res.output
    doc = json.loads(out.read_text())
    assert set(doc["models"]) == {"ours", "hu2015", "li2017", "mei2019", "boulch2017", "svm", "rf"}
    assert doc["models"]["svm"]["cv"].startswith("validation split")  # a dataset: validation is the held-out fold
    for m in doc["models"].values():
        for k in ("oa", "aa", "kappa", "oa_ci95", "train_s", "infer_s_per_image", "pixels_per_s", "params"):
            assert m[k] is not None, k
        assert 0.0 <= m["oa"] <= 1.0 and m["oa_ci95"][0] <= m["oa"] <= m["oa_ci95"][1]
        # the interval over physical samples: from the same test pixels, as many samples as the split has
        counts = m["sample_counts"]
        assert m["test_samples"] == len(counts) > 0 and sum(c[1] for c in counts.values()) == m["test_pixels"]
        assert sum(c[0] for c in counts.values()) == round(m["oa"] * m["test_pixels"])
        lo, hi = m["oa_ci95_by_sample"]
        assert lo <= hi and lo <= m["oa"] + 1e-9 and hi >= m["oa"] - 1e-9
    rival = doc["summary"]["ours_minus_best_other"]
    lo, hi = rival["oa_ci95_by_sample"]
    assert rival["model"] != "ours" and lo <= hi
    assert doc["data"]["kind"] == "dataset" and "machine" in doc and doc["image"]["bands"] == 16
    assert out.with_suffix(".png").stat().st_size > 0


def test_train_keeps_the_mnf_components_asked_for(tiny_dataset, tmp_path):
    import json

    res = runner.invoke(
        app,
        [
            "train",
            "--data",
            str(tiny_dataset),
            "-o",
            str(tmp_path / "m"),
            "--quick",
            "--epochs",
            "1",
            "--components",
            "5",
        ],
    )
    assert res.exit_code == 0, res.output
    cfg = json.loads((tmp_path / "m" / "config.json").read_text())
    assert cfg["n_features"] == 5 and cfg["train"]["n_components"] == 5
    for bad in ("0", "1.5", "abc", "-3"):
        res = runner.invoke(
            app, ["train", "--data", str(tiny_dataset), "-o", str(tmp_path / "bad"), "--components", bad]
        )
        assert res.exit_code != 0 and "--components" in res.output, bad
        assert not (tmp_path / "bad").exists()


def test_experiment_scores_new_samples_and_refuses_shared_ones(tiny_dataset, tiny_dataset_other_samples, tmp_path):
    from spectralgrasp.errors import FieldError
    from spectralgrasp.experiments.classifiers import run

    other = tiny_dataset_other_samples
    doc = run(
        tmp_path / "c.json", data=tiny_dataset, models=["ours", "hu2015"], quick=True, threads=1, new_samples=[other]
    )
    for m in doc["models"].values():
        ns = m["new_samples"]
        assert 0.0 <= ns["oa"] <= 1.0 and ns["n_samples"] == len(ns["sample_counts"]) > 0
        assert sum(c[1] for c in ns["sample_counts"].values()) == ns["n"] == int(np.sum(ns["confusion"]))
        assert sum(c[0] for c in ns["sample_counts"].values()) == int(np.trace(ns["confusion"]))
        assert ns["per_dataset"][str(other)]["oa"] == pytest.approx(ns["oa"])  # one dataset: pooled = its own
    summary = doc["summary"]["new_samples"]
    assert summary["best_model"] == max(summary["oa"], key=summary["oa"].get)
    assert summary["ours_minus_best_other"]["model"] == "hu2015"
    lo, hi = summary["ours_minus_best_other"]["oa_ci95_by_sample"]
    assert lo <= hi
    assert summary["per_dataset"][str(other)]["best_model"] == summary["best_model"]
    # the figure is redrawn from the saved run, with the new samples' column; a file of another kind is refused
    res = runner.invoke(
        app, ["experiment", "classifiers-plot", str(tmp_path / "c.json"), "-o", str(tmp_path / "f.png")]
    )
    assert res.exit_code == 0, res.output
    assert (tmp_path / "f.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    (tmp_path / "other.json").write_text('{"experiment": "sorting", "models": {}}')
    res = runner.invoke(
        app, ["experiment", "classifiers-plot", str(tmp_path / "other.json"), "-o", str(tmp_path / "g.png")]
    )
    assert res.exit_code != 0 and "experiment" in res.output and not (tmp_path / "g.png").exists()
    with pytest.raises(FieldError) as e:  # the training data itself is not new
        run(tmp_path / "d.json", data=tiny_dataset, models=["ours"], quick=True, threads=1, new_samples=[tiny_dataset])
    assert e.value.field == "samples" and not (tmp_path / "d.json").exists()
    with pytest.raises(FieldError) as e:  # nor is a dataset given twice (it would count its samples twice)
        run(tmp_path / "d.json", data=tiny_dataset, models=["ours"], quick=True, threads=1, new_samples=[other, other])
    assert e.value.field == "samples" and "another new-sample dataset" in str(e.value)
