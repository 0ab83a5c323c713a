"""The sorting experiment's set-up and figure (the runs themselves are in the slow cell tests)."""

import numpy as np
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


def test_one_cup_diameter_reaches_the_cell_perception_and_the_decider():
    """The cup is given once (SortingSetup.cup_diameter_mm); the cell's force model and collision
    body, the perceivers' suction points and the decider's footprint all follow it."""
    import dataclasses

    from spectralgrasp.cell.cup import CupParams
    from spectralgrasp.cell.loop import ScanFeed
    from spectralgrasp.devices.cup import CUP_DIAMETER_MM
    from spectralgrasp.experiments.sorting import make_cell, make_perceiver
    from spectralgrasp.perception.decide import cell_rules, decide
    from spectralgrasp.perception.suction import SuctionConfig
    from spectralgrasp.perception.types import DetectedObject, SuctionCandidate
    from spectralgrasp.world.scenes import make_scene

    assert (
        SuctionConfig().cup_diameter_mm == CupParams().diameter_mm == SortingSetup().cup_diameter_mm == CUP_DIAMETER_MM
    )
    scene = make_scene(seed=3, n_pieces=2)
    # a piece whose best suction point clears its edges by 10 mm: a partial footprint (>= 0.6 x the
    # radius) for a 30 mm cup, too little for a 40 mm one
    piece = DetectedObject(
        object_id=0,
        label="linen",
        confidence=0.9,
        class_scores={"linen": 0.9},
        mask=np.ones((4, 4), bool),
        area_mm2=2000.0,
        centroid_mm=(0.0, 0.0),
        axes_rad=0.0,
        axis_lengths_mm=(40.0, 40.0),
        bbox_mm=(-20.0, -20.0, 20.0, 20.0),
        covered=False,
        suction=(SuctionCandidate((0.0, 0.0), score=10.0, clearance_mm=10.0, footprint_fits=False),),
    )
    for d in (30.0, 40.0):
        setup = SortingSetup(executor="kinematic", cup_diameter_mm=d)
        cell = make_cell(scene, setup.executor, setup.cup_diameter_mm)
        assert cell.cup_params.radius_mm == d / 2
        model = make_perceiver(setup, cell, classifier=None, bins={"linen": "bin:linen"}, feed=ScanFeed())
        assert model.cup_radius_mm == d / 2 and model.config.suction.cup_diameter_mm == d
        oracle = make_perceiver(dataclasses.replace(setup, perception="oracle"), cell, None, {}, ScanFeed())
        assert oracle.cup_radius_mm == d / 2
        picked = decide([piece], cell_rules({"linen": "bin:linen"}), cup_radius_mm=model.cup_radius_mm).object_id
        assert picked == (0 if d == 30.0 else None)
    with pytest.raises(FieldError, match="cup_diameter_mm"):
        SortingSetup(cup_diameter_mm=0.0)


def test_a_perceiver_whose_config_has_another_cup_than_the_cell_is_refused():
    from spectralgrasp.cell.sensors import PerceptionPerceiver
    from spectralgrasp.perception.pipeline import PerceptionConfig
    from spectralgrasp.perception.suction import SuctionConfig

    with pytest.raises(FieldError, match="config.suction.cup_diameter_mm"):
        PerceptionPerceiver(None, {}, 20.0, config=PerceptionConfig(suction=SuctionConfig(cup_diameter_mm=30.0)))
    assert PerceptionPerceiver(None, {}, 20.0).config.suction.cup_diameter_mm == 40.0


def test_a_model_is_a_folder_and_the_gaussian_baseline_its_own_option(tmp_path):
    from pathlib import Path

    from spectralgrasp.experiments.sorting import _uses_gaussian
    from spectralgrasp.perception.classify import load_classifier
    from spectralgrasp.perception.modeldir import ModelDir, default_model_dir

    with pytest.raises(FieldError, match="gaussian=True"):
        SortingSetup(model_dir=Path("gaussian"))
    with pytest.raises(FieldError, match="both given"):
        SortingSetup(model_dir=tmp_path, gaussian=True)
    assert _uses_gaussian(SortingSetup(gaussian=True)) and not _uses_gaussian(SortingSetup())
    # a model folder or the ModelDir it loads to: the same classifier
    folder = default_model_dir()
    assert load_classifier(ModelDir.load(folder)).labels == load_classifier(folder).labels


def test_a_sorting_batch_leaves_a_record_replay_reads(tmp_path):
    from spectralgrasp.cell.layout import CellLayout, fibre_bins
    from spectralgrasp.cell.replay import replay
    from spectralgrasp.experiments.sorting import run_batch
    from spectralgrasp.records.reader import read_record
    from spectralgrasp.world.scenes import make_scene

    setup = SortingSetup(perception="oracle", executor="kinematic", pieces=2)
    scene = make_scene(seed=5, n_pieces=2)
    path = tmp_path / "records" / "trial0_batch0.mcap"
    _, res = run_batch(scene, setup, None, None, fibre_bins(CellLayout()), record_path=path)
    log = read_record(path)
    assert log.complete and not log.damaged and len(log.picks) == len(res.picks) and log.end is not None
    assert log.meta["settings"]["sorting"]["perception"] == "oracle"
    assert replay(path, tmp_path / "report")["n_success"] == res.n_success
