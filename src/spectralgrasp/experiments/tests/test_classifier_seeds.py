"""`experiment classifiers-seeds`: the figures over seeds are the runs' own, combined right, and runs of
different comparisons (or one run twice) are refused naming the field."""

from __future__ import annotations

import json
import statistics

import pytest
from typer.testing import CliRunner

from spectralgrasp.cli.main import app
from spectralgrasp.errors import FieldError
from spectralgrasp.experiments.classifier_seeds import combine

runner = CliRunner()

# correct pixels per test sample (each of 100 labelled pixels) for three seeds
OK = {
    "ours": [(90, 80, 70), (95, 85, 60), (92, 81, 71)],
    "mei2019": [(91, 84, 73), (90, 80, 70), (93, 86, 69)],
    "li2017": [(60, 50, 40), (61, 52, 41), (59, 55, 45)],
}
INFER_S = {"ours": 0.2, "mei2019": 25.0, "li2017": 3.0}


def _run(run_seed: int, i: int, **over) -> dict:
    models = {}
    for n, per_seed in OK.items():
        ok = per_seed[i]
        counts = {f"S{k}": [c, 100] for k, c in enumerate(ok)}
        models[n] = {
            "oa": sum(ok) / 300,
            "aa": sum(ok) / 300 - 0.01,
            "kappa": 0.5,
            "best_epoch": i + 1,
            "train_s": 10.0 + i,
            "infer_s_per_image": INFER_S[n] * (1 + 0.1 * i),
            "params": 100,
            "sample_counts": counts,
        }
    r = {
        "experiment": "classifiers",
        "quick": False,
        "seed": run_seed,
        "labels": ["a", "b"],
        "data": {"kind": "dataset", "path": "/d"},
        "split": {"kind": "by physical sample"},
        "models": models,
    }
    r.update(over)
    return r


def test_figures_over_seeds_are_the_runs_combined():
    res = combine([(f"s{s}.json", _run(s, i)) for i, s in enumerate((4, 0, 2))])
    ours = res["models"]["ours"]
    oa = [sum(t) / 300 for t in OK["ours"]]
    assert ours["oa_by_seed"] == {"4": oa[0], "0": oa[1], "2": oa[2]}
    assert ours["oa_mean"] == pytest.approx(statistics.fmean(oa))
    assert ours["oa_sd"] == pytest.approx(statistics.stdev(oa))
    assert (ours["oa_min"], ours["oa_max"]) == (min(oa), max(oa))
    # pooled over seeds: every sample's correct pixels summed, its labelled pixels too
    assert ours["sample_counts"]["S0"] == [90 + 95 + 92, 300] and ours["test_samples"] == 3
    assert ours["oa_pooled"] == pytest.approx(ours["oa_mean"])  # same test pixels in every run
    lo, hi = ours["oa_ci95_by_sample"]
    assert lo <= ours["oa_pooled"] <= hi
    s = res["summary"]
    assert s["seeds"] == [0, 2, 4] and res["runs"] == ["s0.json", "s2.json", "s4.json"]
    mei = statistics.fmean(sum(t) / 300 for t in OK["mei2019"])
    assert s["best_model"] == "mei2019" and s["ours_vs_best_mean_pp"] == pytest.approx((ours["oa_mean"] - mei) * 100)
    assert s["best_model_by_seed"] == {"4": "mei2019", "0": "ours", "2": "mei2019"}
    vs = s["ours_minus_best_other"]
    assert vs["model"] == "mei2019" and vs["mean_pp"] == pytest.approx(s["ours_vs_best_mean_pp"])
    assert vs["by_seed_pp"]["0"] == pytest.approx((240 - 240) / 3)  # seed 0: ours 240 / 300, mei 240 / 300
    lo, hi = vs["oa_ci95_by_sample"]
    assert lo <= vs["mean_pp"] / 100 <= hi
    assert s["li2017_over_ours_inference_time"] == pytest.approx(3.3 / 0.22)  # the medians
    assert s["li2017_over_ours_inference_time_by_seed"]["2"] == pytest.approx(3.6 / 0.24)
    assert "li2017_over_ours_inference_time_default_runtimes_by_seed" not in s  # runs from before that field


def test_inference_ratios_per_seed_in_each_models_default_runtime():
    """Newer runs also time each model in its default runtime (ours: numba); the ratio to Li
    is given per seed for both, from each run's own times."""
    runs = []
    for i, s in enumerate((0, 1)):
        r = _run(s, i)
        for n, m in r["models"].items():
            m["infer_s_per_image_default_runtime"] = m["infer_s_per_image"] / (2 if n == "ours" else 1)
        runs.append((f"s{s}.json", r))
    s = combine(runs)["summary"]
    assert s["li2017_over_ours_inference_time_default_runtimes_by_seed"] == pytest.approx(
        {"0": 3.0 / 0.1, "1": 3.3 / 0.11}
    )
    assert s["li2017_over_ours_inference_time_by_seed"] == pytest.approx({"0": 3.0 / 0.2, "1": 3.3 / 0.22})


def test_repeated_random_splits_have_no_interval_over_samples():
    # a labelled cube: its split names the seed, and a random split draws other test pixels with every seed
    runs = [_run(s, s, split={"kind": "random:0.1", "seed": s}) for s in range(3)]
    for i, r in enumerate(runs):
        for m in r["models"].values():
            m["sample_counts"] = {f"P{i}": [1, 2]}
    res = combine([(str(i), r) for i, r in enumerate(runs)])
    assert "sample_counts" not in res["models"]["ours"]
    assert res["summary"]["ours_minus_best_other"]["oa_ci95_by_sample"] is None


@pytest.mark.parametrize(
    "field,over",
    [
        ("data", {"data": {"kind": "dataset", "path": "/other"}}),
        ("split", {"split": {"kind": "random:0.1"}}),
        ("quick", {"quick": True}),
        ("seed", {"seed": 0}),
    ],
)
def test_runs_of_other_comparisons_or_the_same_seed_are_refused(field, over):
    with pytest.raises(FieldError) as e:
        combine([("a.json", _run(0, 0)), ("b.json", _run(1, 1, **over))])
    assert e.value.field == field and "b.json" in str(e.value)


def test_other_models_and_a_single_run_are_refused():
    other = _run(1, 1)
    del other["models"]["li2017"]
    with pytest.raises(FieldError) as e:
        combine([("a.json", _run(0, 0)), ("b.json", other)])
    assert e.value.field == "models"
    with pytest.raises(FieldError) as e:
        combine([("a.json", _run(0, 0))])
    assert e.value.field == "runs"
    broken = _run(1, 1)
    del broken["models"]["ours"]["oa"]
    with pytest.raises(FieldError) as e:
        combine([("a.json", _run(0, 0)), ("b.json", broken)])
    assert e.value.field == "models.ours.oa" and "b.json" in str(e.value)


def test_command_writes_json_and_figure_and_names_a_bad_file(tmp_path):
    paths = []
    for i in range(2):
        p = tmp_path / f"seed{i}.json"
        p.write_text(json.dumps(_run(i, i)))
        paths.append(str(p))
    out = tmp_path / "seeds.json"
    res = runner.invoke(app, ["experiment", "classifiers-seeds", *paths, "--json", str(out)])
    assert res.exit_code == 0, res.output
    assert json.loads(out.read_text())["summary"]["seeds"] == [0, 1]
    assert out.with_suffix(".png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    (tmp_path / "bad.json").write_text('{"experiment": "sorting", "models": {}}')
    res = runner.invoke(
        app,
        ["experiment", "classifiers-seeds", paths[0], str(tmp_path / "bad.json"), "--json", str(tmp_path / "x.json")],
    )
    assert res.exit_code == 2 and "experiment" in res.output and not (tmp_path / "x.json").exists()
