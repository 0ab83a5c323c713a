"""Commands of the sorting cell: `experiment sorting`. (The demo is `spectralgrasp demo`.)"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Optional

import typer

from spectralgrasp.cli.common import _fail, console, experiment_app
from spectralgrasp.errors import SpectralGraspError


@experiment_app.command("sorting")
def experiment_sorting(
    scenario: str = typer.Option("discrete", help="discrete (pieces apart) or cluttered (piles with overlaps)."),
    sensor: str = typer.Option("hsi", help="hsi (simulated PRISM cube) or rgb (RGB render of the same scene)."),
    pieces: int = typer.Option(52, help="Pieces per trial (13 per fibre for 52)."),
    trials: int = typer.Option(5, help="Independent trials (new physical samples each)."),
    json_path: Path = typer.Option(Path("out/sorting.json"), "--json", help="Figures go here; the PNG beside it."),
    quick: bool = typer.Option(False, help="1 trial of 13 pieces (a check, not the experiment)."),
    perception: str = typer.Option("model", help="model (segment + classify + decide) or oracle (ground truth: upper bound)."),
    model: Optional[str] = typer.Option(None, "--model", help="Model folder, or 'gaussian' (fit the baseline here); default: the shipped textile model."),
    executor: str = typer.Option("arm", help="arm (simulated 6-axis arm) or kinematic (the cup alone, no arm)."),
    batch_size: int = typer.Option(13, help="Pieces that enter the field of view at once."),
    seed: int = typer.Option(0),
    compare: Optional[list[Path]] = typer.Option(None, "--compare", help="Other runs' JSON to draw beside this one."),
) -> None:
    """The paper's sorting experiment in the simulated cell: success per material, failures by cause."""
    from spectralgrasp.experiments.sorting import SortingSetup, run_and_write

    try:
        setup = SortingSetup(scenario=scenario, sensor=sensor, pieces=pieces, trials=trials, seed=seed,
                             batch_size=batch_size, perception=perception, model_dir=str(model) if model else None,
                             executor=executor, quick=quick)
        result = run_and_write(setup, json_path, compare or [], progress=lambda s: console.print(s))
    except (SpectralGraspError, OSError) as e:
        _fail(e)
    summary = {k: result[k] for k in ("scenario", "sensor", "pieces", "trials", "overall", "picks_per_hour",
                                      "failures", "accounted_for", "perception", "executor")}
    summary["per_material"] = {f: round(v["success_rate_mean"], 4) for f, v in result["per_material"].items()}
    typer.echo(json.dumps(summary, indent=2))
    typer.echo(f"wrote {json_path} and {json_path.with_suffix('.png')}")
