"""Commands of the run records and the soak: `replay RECORD -o DIR`, `experiment soak`."""

from __future__ import annotations

import json
from pathlib import Path

import typer

from spectralgrasp.cli.common import _fail, app, console, experiment_app
from spectralgrasp.errors import SpectralGraspError


@app.command()
def replay(
    record: Path = typer.Argument(
        ..., help="A run record (.mcap) a sorting run wrote; one cut short by a crash reads too."
    ),
    out: Path = typer.Option(
        Path("out/replay"), "--out", "-o", help="Folder for index.html, its pictures and run.json."
    ),
) -> None:
    """Rebuild a sorting run's report from its record."""
    from spectralgrasp.cell.replay import replay as do_replay

    try:
        s = do_replay(record, out)
    except (SpectralGraspError, OSError) as e:
        _fail(e)
    typer.echo(
        json.dumps(
            {
                k: s[k]
                for k in (
                    "record",
                    "complete",
                    "finished",
                    "picks",
                    "picks_ok",
                    "scans",
                    "stop_reason",
                    "n_success",
                    "accounted_for",
                )
            },
            indent=2,
        )
    )
    typer.echo(f"{len(s['faults'])} fault(s); wrote {s['report']} and {out / 'run.json'}")


@experiment_app.command("soak")
def experiment_soak(
    picks: int = typer.Option(1000, help="Picks to make in a row."),
    json_path: Path = typer.Option(Path("out/soak.json"), "--json", help="Figures go here."),
    quick: bool = typer.Option(False, help="30 picks in batches of 6, a fault every 10 (a check, not the soak)."),
    fault_every: int = typer.Option(50, help="Inject a Modbus timeout every N valve switches (0: none)."),
    batch_size: int = typer.Option(13, help="Pieces per batch (a new scene each)."),
    seed: int = typer.Option(0),
    max_wall_s: float = typer.Option(
        None, "--max-wall-s", help="Stop after the batch that passes this wall time (reported as stopped early)."
    ),
    trace_python: bool = typer.Option(
        False, help="Trace the Python heap (tracemalloc) after the warm-up (slow; inflates RSS)."
    ),
    trim_heap: bool = typer.Option(
        True,
        help="Hand the C heap's free pages back to the OS after each batch "
        "(glibc malloc_trim); --no-trim-heap measures the RSS without it.",
    ),
) -> None:
    """Soak the cell: many picks, zero crashes, memory growth under 5 %, every piece accounted for."""
    from spectralgrasp.experiments.soak import SoakSetup, run
    from spectralgrasp.util_io import write_json

    try:
        setup = SoakSetup(
            picks=picks,
            batch_size=batch_size,
            seed=seed,
            fault_every=fault_every,
            quick=quick,
            trace_python=trace_python,
            max_wall_s=max_wall_s,
            trim_heap=trim_heap,
        )
        result = run(setup, progress=lambda s: console.print(s))
        write_json(json_path, result)
    except (SpectralGraspError, OSError) as e:
        _fail(e)
    typer.echo(
        json.dumps(
            {k: v for k, v in result.items() if not k.endswith("per_batch") and not k.endswith("per_batch_mib")},
            indent=2,
        )
    )
    typer.echo(f"wrote {json_path}")
    if not result["passed"]:
        raise typer.Exit(1)
