"""The Typer apps every command module registers on, and the one way a command fails."""

from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path

import typer
from rich.console import Console
from rich.markup import escape

app = typer.Typer(
    help="SpectralGrasp: hyperspectral-imaging-guided robotic sorting (PRISM imager + pipeline).",
    no_args_is_help=True,
    pretty_exceptions_enable=False,
)
calibrate_app = typer.Typer(help="Calibrate the imager and the cell.", no_args_is_help=True)
experiment_app = typer.Typer(
    help="Run an experiment; each writes a JSON of figures and a PNG beside it.", no_args_is_help=True
)
dataset_app = typer.Typer(help="Make or inspect datasets.", no_args_is_help=True)
hw_app = typer.Typer(
    help="Talk to real hardware: check a configuration, switch the suction relay.", no_args_is_help=True
)
app.add_typer(calibrate_app, name="calibrate")
app.add_typer(experiment_app, name="experiment")
app.add_typer(dataset_app, name="dataset")
app.add_typer(hw_app, name="hw")
console = Console(stderr=True)


def _fail(e: Exception) -> None:
    # Messages quote user data such as "[x, y]": print them as plain text, not rich markup.
    console.print("[bold red]error:[/] " + escape(str(e)))
    raise typer.Exit(2)


def echo_written(result: Mapping, json_path: Path) -> None:
    """An experiment's summary (the whole result where it has none) as JSON, and the files it wrote."""
    summary = result.get("summary", result)
    typer.echo(json.dumps(dict(summary) if isinstance(summary, Mapping) else summary, indent=2, default=str))
    typer.echo(f"wrote {json_path} and {json_path.with_suffix('.png')}")
