"""studies/classifier_runs_merge.py: two runs of one seed become one comparison only when a model they
share gives the same figures in both, and the merged file takes each model from the right run."""

from __future__ import annotations

import copy
import importlib.util
from pathlib import Path

import pytest

_TOOL = Path(__file__).resolve().parents[4] / "studies" / "classifier_runs_merge.py"
spec = importlib.util.spec_from_file_location("classifier_runs_merge", _TOOL)
merge_tool = importlib.util.module_from_spec(spec)
spec.loader.exec_module(merge_tool)


def _model(oa: float, new_oa: float | None = None) -> dict:
    m = {
        "oa": oa,
        "aa": oa - 0.01,
        "kappa": 0.5,
        "sample_counts": {"S1": [int(oa * 100), 100]},
        "train_s": 1.0,
        "infer_s_per_image": 0.2,
        "pixels_per_s": 1e6,
        "params": 10,
        "best_epoch": 0,
    }
    if new_oa is not None:
        m["new_samples"] = {
            "oa": new_oa,
            "aa": new_oa,
            "kappa": 0.4,
            "oa_ci95": [0, 1],
            "oa_ci95_by_sample": [0, 1],
            "n_samples": 3,
            "sample_counts": {"N1": [int(new_oa * 100), 100]},
        }
    return m


def _runs():
    head = {
        "experiment": "classifiers",
        "data": {"path": "/d"},
        "split": {"kind": "by sample"},
        "labels": ["a", "b"],
        "seed": 3,
        "quick": False,
        "image": {"shape": [8, 8, 4]},
        "mnf": {"n_components": 4, "rule": "r"},
    }
    base = {
        **head,
        "models": {"ours": _model(0.80), "hu2015": _model(0.90), "li2017": _model(0.85)},
        "summary": {"best_model": "hu2015"},
    }
    update = {
        **copy.deepcopy(head),
        "models": {"ours": _model(0.92, 0.95), "li2017": _model(0.85, 0.93)},
        "summary": {"new_samples": {"paths": ["/n7", "/n8"]}},
    }
    base_new = {
        **copy.deepcopy(head),
        "split": {"kind": "new samples", "datasets": ["/n7", "/n8"]},
        "models": {
            n: {k: v for k, v in _model(o).items()} for n, o in (("ours", 0.90), ("hu2015", 0.91), ("li2017", 0.93))
        },
    }
    base_new["models"]["li2017"]["sample_counts"] = {"N1": [93, 100]}
    base_new["models"]["li2017"].update(kappa=0.4, oa_ci95=[0, 1], oa_ci95_by_sample=[0, 1], n_samples=3, aa=0.93)
    return update, base, base_new


def test_merge_takes_the_changed_models_from_the_update_and_the_rest_from_the_base():
    update, base, base_new = _runs()
    out = merge_tool.merge(update, base, "u.json", "b.json")
    assert list(out["models"]) == ["ours", "hu2015", "li2017"]
    assert out["models"]["ours"]["oa"] == 0.92 and out["models"]["hu2015"]["oa"] == 0.90
    assert out["merged_from"] == {"ours": "u.json", "hu2015": "b.json", "li2017": "u.json"}
    assert "summary" not in out  # it was over the update's models only
    new = merge_tool.merge_new(update, base_new, "u.json", "bn.json")
    assert new["models"]["ours"]["oa"] == 0.95 and new["models"]["hu2015"]["oa"] == 0.91
    assert new["merged_from"]["hu2015"] == "bn.json" and new["split"]["datasets"] == ["/n7", "/n8"]


@pytest.mark.parametrize(
    "spoil,match",
    [
        (lambda u, b: u.update(seed=4), "`seed`"),
        (lambda u, b: u["mnf"].update(n_components=5), "mnf.n_components"),
        (lambda u, b: u["models"]["li2017"].update(oa=0.86), "li2017 gives another `oa`"),
        (lambda u, b: u["models"].pop("li2017"), "no unchanged model in both"),
        (lambda u, b: u["models"].pop("ours"), "no \\['ours'\\], named as changed"),
    ],
)
def test_runs_that_are_not_the_same_comparison_are_refused(spoil, match):
    update, base, _ = _runs()
    spoil(update, base)
    with pytest.raises(SystemExit, match=match):
        merge_tool.merge(update, base, "u.json", "b.json")


def test_new_sample_merge_refuses_other_datasets_or_figures():
    update, _, base_new = _runs()
    base_new["split"]["datasets"] = ["/n7"]
    with pytest.raises(SystemExit, match="scored new samples"):
        merge_tool.merge_new(update, base_new, "u.json", "bn.json")
    update, _, base_new = _runs()
    update["models"]["li2017"]["new_samples"]["sample_counts"] = {"N1": [92, 100]}
    with pytest.raises(SystemExit, match="on the new samples"):
        merge_tool.merge_new(update, base_new, "u.json", "bn.json")
