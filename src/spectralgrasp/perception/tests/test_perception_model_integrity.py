"""A model dir's files are checked against the hashes its config.json records, and named when bad."""

import json
import shutil

import pytest

from spectralgrasp.errors import FieldError
from spectralgrasp.perception.modeldir import ModelDir, default_model_dir, file_hashes


@pytest.fixture
def model(tmp_path):
    d = tmp_path / "model"
    shutil.copytree(default_model_dir(24), d)
    return d


def test_the_shipped_models_record_and_match_their_hashes():
    for n_bands in (None, 24):
        d = default_model_dir(n_bands)
        cfg = json.loads((d / "config.json").read_text())
        assert cfg["sha256"] == file_hashes(d) and {"weights.pt", "model.onnx", "mnf.npz"} <= set(cfg["sha256"])


@pytest.mark.parametrize("name", ["weights.pt", "model.onnx", "mnf.npz", "weights.npz"])
def test_a_truncated_file_is_named_before_anything_reads_it(model, name):
    data = (model / name).read_bytes()
    (model / name).write_bytes(data[: len(data) // 2])
    with pytest.raises(FieldError, match=f"{name}: field 'sha256'.*damaged, cut short"):
        ModelDir.load(model)


def test_a_file_from_another_model_is_refused(model):
    other = default_model_dir(None)
    shutil.copy(other / "model.onnx", model / "model.onnx")
    with pytest.raises(FieldError, match="model.onnx: field 'sha256'"):
        ModelDir.load(model)


def test_a_model_dir_without_hashes_still_loads_and_a_broken_archive_is_named(model):
    cfg = json.loads((model / "config.json").read_text())
    del cfg["sha256"]  # written before hashes were recorded
    (model / "config.json").write_text(json.dumps(cfg))
    assert ModelDir.load(model).labels
    (model / "mnf.npz").write_bytes(b"PK\x03\x04 not really a zip")
    with pytest.raises(FieldError, match="mnf.npz: field '\\(file\\)': not a readable .npz"):
        ModelDir.load(model)
