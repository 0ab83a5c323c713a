"""The sorting experiment's set-up and figure (the runs themselves are in the slow cell tests)."""

import pytest

from spectralgrasp.errors import FieldError
from spectralgrasp.experiments.sorting import SortingSetup, plot, trial_samples


def test_trials_get_52_new_balanced_black_samples():
    setup = SortingSetup()
    a, b = trial_samples(setup, 0), trial_samples(setup, 1)
    assert len(a) == 52 and {s.dye for s in a} == {"black"}
    assert all(sum(s.fibre == f for s in a) == 13 for f in ("linen", "wool", "silk", "acetate"))
    assert not {s.sample_id for s in a} & {s.sample_id for s in b}
    assert [s.sample_id for s in a] == [s.sample_id for s in trial_samples(setup, 0)]  # reproducible


def test_unknown_choices_are_refused_by_name():
    with pytest.raises(FieldError, match="scenario"):
        SortingSetup(scenario="heap")
    with pytest.raises(FieldError, match="sensor"):
        SortingSetup(sensor="thermal")


def test_figure_draws_conditions_side_by_side(tmp_path):
    def run(sc, sensor, rate):
        pm = {
            f: {"success_rate_mean": rate, "success_rate_std": 0.05, "per_trial": [rate - 0.05, rate + 0.05]}
            for f in ("wool", "acetate", "linen", "silk")
        }
        return {"scenario": sc, "sensor": sensor, "pieces": 52, "trials": 2, "per_material": pm, "perception": "model"}

    out = tmp_path / "s.png"
    plot([run("discrete", "hsi", 0.98), run("cluttered", "hsi", 0.8), run("discrete", "rgb", 0.5)], out)
    assert out.stat().st_size > 5000


def test_sorting_plot_command_redraws_saved_runs_and_refuses_other_files(tmp_path):
    import json

    from typer.testing import CliRunner

    from spectralgrasp.cli.main import app

    pm = {
        f: {"success_rate_mean": 0.9, "success_rate_std": 0.05, "per_trial": [0.85, 0.95]}
        for f in ("wool", "acetate", "linen", "silk")
    }
    runs = []
    for sc in ("discrete", "cluttered"):
        p = tmp_path / f"{sc}.json"
        p.write_text(
            json.dumps(
                {"scenario": sc, "sensor": "hsi", "pieces": 52, "trials": 2, "per_material": pm, "perception": "model"}
            )
        )
        runs.append(str(p))
    r = CliRunner().invoke(app, ["experiment", "sorting-plot", *runs, "-o", str(tmp_path / "fig.png")])
    assert r.exit_code == 0, r.output
    assert (tmp_path / "fig.png").stat().st_size > 5000
    (tmp_path / "bad.json").write_text(json.dumps({"picks": 3}))
    r = CliRunner().invoke(
        app, ["experiment", "sorting-plot", str(tmp_path / "bad.json"), "-o", str(tmp_path / "x.png")]
    )
    assert r.exit_code != 0 and "per_material" in r.output and not (tmp_path / "x.png").exists()
