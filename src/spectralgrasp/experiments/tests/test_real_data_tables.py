"""studies/real_data_tables.py: the real-data tables say what the runs hold -- the per-seed OA, the mean
and sd, and which networks fall below the classical references."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import pytest

_TOOL = Path(__file__).resolve().parents[4] / "studies" / "real_data_tables.py"
spec = importlib.util.spec_from_file_location("real_data_tables", _TOOL)
tables = importlib.util.module_from_spec(spec)
spec.loader.exec_module(tables)


def _run(tmp_path: Path, seed: int, oa: dict[str, float]) -> Path:
    models = {
        n: {
            "oa": v,
            "aa": v - 0.05,
            "kappa": v - 0.1,
            "oa_ci95": [v - 0.01, v + 0.01],
            "train_s": 10.0,
            "infer_s_per_image": 0.1,
            "features": "30 MNF components",
        }
        for n, v in oa.items()
    }
    doc = {"experiment": "classifiers", "seed": seed, "models": models, "machine": {"git_commit": "abc"}}
    p = tmp_path / f"seed{seed}.json"
    p.write_text(json.dumps(doc))
    return p


def test_table_reports_seeds_means_and_the_networks_below_the_svm(tmp_path):
    runs = [
        _run(tmp_path, 0, {"ours": 0.60, "li2017": 0.90, "svm": 0.80}),
        _run(tmp_path, 1, {"ours": 0.70, "li2017": 0.78, "svm": 0.80}),
    ]
    out = tables.table(runs)
    assert "| ours | 30 MNF components | 60.00 / 70.00 | **65.00 ± 7.07** |" in out
    assert "| li2017 | 30 MNF components | 90.00 / 78.00 | **84.00 ± 8.49** |" in out
    # li2017 is above the SVM on the mean but not at seed 1; ours is below on the mean
    assert "at or above the SVM in every seed: none; below it on the mean: ours." in out
    assert "ours minus that seed's best other network: -30.00, -8.00 pp" in out
    assert "commit abc" in out


def test_table_refuses_runs_of_different_models(tmp_path):
    runs = [_run(tmp_path, 0, {"ours": 0.6, "svm": 0.8}), _run(tmp_path, 1, {"ours": 0.6})]
    with pytest.raises(SystemExit, match="models"):
        tables.table(runs)
