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
        pm = {f: {"success_rate_mean": rate, "success_rate_std": 0.05, "per_trial": [rate - 0.05, rate + 0.05]}
              for f in ("wool", "acetate", "linen", "silk")}
        return {"scenario": sc, "sensor": sensor, "pieces": 52, "trials": 2, "per_material": pm, "perception": "model"}

    out = tmp_path / "s.png"
    plot([run("discrete", "hsi", 0.98), run("cluttered", "hsi", 0.8), run("discrete", "rgb", 0.5)], out)
    assert out.stat().st_size > 5000
