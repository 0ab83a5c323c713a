"""Commands of the sorting cell: `experiment sorting`, `hw sort`. (The demo is `spectralgrasp demo`.)"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Optional

import typer

from spectralgrasp.cli.common import _fail, console, experiment_app, hw_app
from spectralgrasp.devices.cup import CUP_DIAMETER_MM
from spectralgrasp.errors import SpectralGraspError


@experiment_app.command("sorting")
def experiment_sorting(
    scenario: str = typer.Option("discrete", help="discrete (pieces apart) or cluttered (piles with overlaps)."),
    sensor: str = typer.Option("hsi", help="hsi (simulated PRISM cube) or rgb (RGB render of the same scene)."),
    pieces: int = typer.Option(52, help="Pieces per trial (13 per fibre for 52)."),
    trials: int = typer.Option(5, help="Independent trials (new physical samples each)."),
    json_path: Path = typer.Option(Path("out/sorting.json"), "--json", help="Figures go here; the PNG beside it."),
    quick: bool = typer.Option(False, help="1 trial of 13 pieces (a check, not the experiment)."),
    perception: str = typer.Option(
        "model", help="model (segment + classify + decide) or oracle (ground truth: upper bound)."
    ),
    model: Optional[Path] = typer.Option(
        None, "--model", help="A trained model folder; default: the shipped textile model."
    ),
    gaussian: bool = typer.Option(False, "--gaussian", help="Fit the Gaussian baseline here instead of a network."),
    executor: str = typer.Option("arm", help="arm (simulated 6-axis arm) or kinematic (the cup alone, no arm)."),
    batch_size: int = typer.Option(13, help="Pieces that enter the field of view at once."),
    seed: int = typer.Option(0),
    compare: Optional[list[Path]] = typer.Option(None, "--compare", help="Other runs' JSON to draw beside this one."),
    last_resort: bool = typer.Option(
        True,
        "--last-resort/--no-last-resort",
        help="When nothing is pickable, try the "
        "best piece left (under another but clear of it, or a partial cup footprint) "
        "instead of stopping.",
    ),
    cup_diameter_mm: float = typer.Option(
        CUP_DIAMETER_MM, help="The cup's diameter: the cell's force model, perception's suction points and the decider."
    ),
    record: Optional[Path] = typer.Option(
        None, "--record", help="Folder for the run records, one per batch (default: beside --json, NAME_records/)."
    ),
    no_record: bool = typer.Option(False, "--no-record", help="Write no run records."),
) -> None:
    """The paper's sorting experiment in the simulated cell: success per material, failures by cause."""
    from spectralgrasp.experiments.sorting import SortingSetup, run_and_write

    try:
        setup = SortingSetup(
            scenario=scenario,
            sensor=sensor,
            pieces=pieces,
            trials=trials,
            seed=seed,
            batch_size=batch_size,
            perception=perception,
            model_dir=model,
            gaussian=gaussian,
            executor=executor,
            quick=quick,
            last_resort=last_resort,
            cup_diameter_mm=cup_diameter_mm,
        )
        record_dir = None if no_record else (record or json_path.parent / f"{json_path.stem}_records")
        result = run_and_write(
            setup, json_path, compare or [], progress=lambda s: console.print(s), record_dir=record_dir
        )
    except (SpectralGraspError, OSError) as e:
        _fail(e)
    summary = {
        k: result[k]
        for k in (
            "scenario",
            "sensor",
            "pieces",
            "trials",
            "overall",
            "picks_per_hour",
            "failures",
            "accounted_for",
            "perception",
            "executor",
        )
    }
    summary["per_material"] = {f: round(v["success_rate_mean"], 4) for f, v in result["per_material"].items()}
    typer.echo(json.dumps(summary, indent=2))
    typer.echo(f"wrote {json_path} and {json_path.with_suffix('.png')}")
    if record_dir is not None:
        typer.echo(f"run records (one per batch; spectralgrasp replay FILE -o DIR): {record_dir}/")


@experiment_app.command("sorting-plot")
def experiment_sorting_plot(
    runs: list[Path] = typer.Argument(..., help="JSON files written by `experiment sorting`."),
    out: Path = typer.Option(Path("out/sorting.png"), "--out", "-o", help="The figure (PNG)."),
) -> None:
    """Redraw the paper's sorting figure from saved runs, side by side (no simulation)."""
    from spectralgrasp.errors import FieldError
    from spectralgrasp.experiments.sorting import plot

    results = []
    for p in runs:
        try:
            r = json.loads(Path(p).read_text())
        except (OSError, json.JSONDecodeError) as e:
            _fail(
                FieldError(
                    str(p),
                    "(file)",
                    f"not a readable JSON file ({e})",
                    "pass files written by `spectralgrasp experiment sorting --json`",
                )
            )
        if not isinstance(r, dict) or "per_material" not in r or "scenario" not in r:
            _fail(
                FieldError(
                    str(p),
                    "per_material",
                    "missing: not a sorting run",
                    "pass files written by `spectralgrasp experiment sorting --json`",
                )
            )
        results.append(r)
    plot(results, out)
    typer.echo(f"wrote {out}")


@hw_app.command("sort")
def hw_sort(
    config: Path = typer.Argument(..., help="Hardware configuration (TOML; see docs/hardware.md)."),
    loopback: bool = typer.Option(
        False,
        "--loopback",
        help="Serve the loopback rig (the SGARM/1 controller on the "
        "MuJoCo arm, the Modbus relay on the MuJoCo cup) on the "
        "configured loopback ports, and drive it with the real drivers.",
    ),
    pieces: int = typer.Option(3, help="Pieces on the simulated table (discrete layout)."),
    seed: int = typer.Option(0),
    time_scale: float = typer.Option(
        1.0, "--time-scale", help="Loopback rig: simulated seconds per wall second when the arm is not streaming."
    ),
    json_path: Optional[Path] = typer.Option(None, "--json", help="Write the outcome here."),
    record: Path = typer.Option(Path("out/hw_sort.mcap"), "--record", help="The run record (MCAP) to write."),
    no_record: bool = typer.Option(False, "--no-record", help="Write no run record."),
) -> None:
    """Run the sorting loop on the arm and valve CONFIG names (oracle perception, simulated world).

    A real arm needs robot.calibration (spectralgrasp calibrate robot). Exit status: 0 every piece
    in its bin, 1 the run ended with pieces elsewhere (the outcome says why), 2 refused."""
    import logging

    from spectralgrasp.cell.hardware import hardware_cell
    from spectralgrasp.cell.layout import CellLayout, fibre_bins
    from spectralgrasp.cell.loop import LoopConfig, ScanFeed, run_sorting
    from spectralgrasp.cell.oracle import OraclePerceiver
    from spectralgrasp.cell.safety import Safety
    from spectralgrasp.devices.config import load_config
    from spectralgrasp.records.writer import RunRecorder
    from spectralgrasp.util_io import write_json
    from spectralgrasp.world.scenes import make_scene

    logging.getLogger("pymodbus").setLevel(logging.CRITICAL)  # the typed errors say it once
    bins = fibre_bins(CellLayout())
    try:
        cfg = load_config(config)
        scene = make_scene(seed=seed, layout="discrete", n_pieces=pieces)
        with hardware_cell(cfg, scene, loopback=loopback, time_scale=time_scale) as hw:
            console.print(f"sorting {pieces} pieces: {hw.description}")
            feed = ScanFeed()
            safety = Safety(hw.cell)
            settings = {"config": str(config), "pieces": pieces, "seed": seed, "loopback": loopback}
            recorder = None if no_record else RunRecorder(record, {"hw_sort": settings}, hw.cell, bins)
            try:
                res = run_sorting(
                    hw.cell,
                    OraclePerceiver(lambda: feed.scene, bins, grid_mm=2.0),
                    hw.executor,
                    bins,
                    feed=feed,
                    config=LoopConfig(),
                    safety=safety,
                    recorder=recorder,
                )
            finally:
                if recorder is not None:
                    recorder.close()
    except (SpectralGraspError, OSError) as e:
        _fail(e)
    out = {
        "config": str(config),
        "executor": hw.executor.name,
        "devices": hw.description,
        "pieces": pieces,
        "seed": seed,
        "success": res.n_success,
        "accounted_for": res.accounted_for,
        "stop_reason": res.stop_reason,
        "failures": res.failures(),
        "picks": len(res.picks),
        "sim_time_s": round(res.sim_time_s, 2),
        "picks_per_hour": round(res.picks_per_hour, 1),
        "outcomes": [
            {
                "sample_id": p.sample_id,
                "fibre": p.fibre,
                "where": p.where,
                "success": p.success,
                "cause": p.cause,
                "detail": p.detail,
            }
            for p in res.pieces
        ],
        "faults": [
            {k: f[k] for k in ("during", "device", "cause", "error", "steps", "safe", "resumed")} for f in safety.faults
        ],
    }
    if json_path:
        write_json(json_path, out)
    typer.echo(
        json.dumps(
            {
                k: out[k]
                for k in ("devices", "success", "pieces", "stop_reason", "failures", "accounted_for", "picks_per_hour")
            },
            indent=2,
        )
    )
    for f in out["faults"]:
        typer.echo(f"fault during {f['during']} ({f['cause']}): {f['error']}; " + "; ".join(f["steps"]))
    if not no_record:
        typer.echo(f"run record: {record} (spectralgrasp replay {record} -o DIR)")
    if res.n_success != pieces:
        raise typer.Exit(1)
