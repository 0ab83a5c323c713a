"""Scale-out commands: `classify-batch FOLDER [--ray ADDRESS|auto]`, and the Ray path of
`dataset make --ray` (the option lives on `dataset make` in cli/main.py and lands here)."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Optional

import typer

from spectralgrasp.cli.common import _fail, app, console
from spectralgrasp.errors import SpectralGraspError


def dataset_make_ray(
    out: Path,
    scenes: int,
    seed: int,
    layout: str,
    difficulty: str,
    quick: bool,
    compression: Optional[str],
    address: str,
    samples_per_class=(6, 2, 3),
    rgb: bool = True,
) -> None:
    """`dataset make --ray ADDRESS|auto`: the scenes as Ray tasks, with a progress bar."""
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    from spectralgrasp.cluster.datasets import make_dataset_ray

    t0 = time.perf_counter()
    with Progress(
        TextColumn("{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        console=console,
        transient=True,
    ) as bar:
        job = bar.add_task("scenes (Ray)", total=scenes)

        def progress(done: int, total: int, scene_id: str) -> None:
            bar.update(job, completed=done, description=f"scenes (Ray), last {scene_id}")

        try:
            manifest = make_dataset_ray(
                out,
                n_scenes=scenes,
                seed=seed,
                layout=layout,
                difficulty=difficulty,
                quick=quick,
                compression=compression,
                address=address,
                progress=progress,
                samples_per_class=samples_per_class,
                rgb=rgb,
            )
        except (SpectralGraspError, ValueError) as e:
            _fail(e)
    dt = time.perf_counter() - t0
    typer.echo(
        f"wrote {out}: {manifest['n_scenes']} scenes on Ray in {dt:.1f} s "
        f"({manifest['n_scenes'] / dt * 60:.1f} scenes/min); manifest {out / 'manifest.json'}"
    )


@app.command("classify-batch")
def classify_batch_cmd(
    folder: Path = typer.Argument(..., help="Folder of corrected cubes (searched recursively, e.g. a dataset)."),
    model: Optional[Path] = typer.Option(
        None, "--model", help="Model dir (default: the shipped model for the cubes' band count)."
    ),
    out: Path = typer.Option(..., "--out", "-o", help="Folder for the probabilities files and summary.json."),
    ray: Optional[str] = typer.Option(
        None, "--ray", metavar="ADDRESS|auto", help="One Ray task per cube on this cluster (docs/cluster.md)."
    ),
    runtime: str = typer.Option(
        "auto",
        help="auto (numba where the model allows it, else onnx), numba (ours: compiled network), onnx (ONNX Runtime) or torch.",
    ),
    threads: int = typer.Option(1, help="Runtime threads in-process (a Ray task uses the CPUs Ray gives it)."),
) -> None:
    """Classify every cube of a folder (in-process, or as Ray tasks) with progress and a summary table."""
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn
    from rich.table import Table

    from spectralgrasp.cluster.perception import classify_batch

    with Progress(
        TextColumn("{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        console=console,
        transient=True,
    ) as bar:
        job = bar.add_task("cubes", total=None)

        def progress(done: int, total: int, rel: str) -> None:
            bar.update(job, total=total, completed=done, description=f"cubes, last {rel}")

        try:
            summary = classify_batch(
                folder, out, model, runtime=runtime, threads=threads, address=ray, progress=progress
            )
        except (SpectralGraspError, ValueError, OSError) as e:
            _fail(e)
    rows = summary["cubes"]
    table = Table(title=f"classify-batch: {summary['n_cubes']} cubes, {summary['mode']}")
    for col in ("cube", "pixels", "classify s", "kpx/s", "largest classes"):
        table.add_column(col, justify="left" if col in ("cube", "largest classes") else "right")
    for r in rows:
        top = sorted(r["class_fraction"].items(), key=lambda kv: -kv[1])[:3]
        table.add_row(
            r["cube"],
            f"{r['pixels']:,}",
            f"{r['classify_s']:.2f}",
            f"{r['pixels'] / max(r['classify_s'], 1e-9) / 1e3:.0f}",
            ", ".join(f"{k} {v:.0%}" for k, v in top),
        )
    console.print(table)
    typer.echo(
        f"wrote {len(rows)} probabilities files and {out / 'summary.json'}: {summary['pixels']:,} pixels "
        f"in {summary['wall_s']:.1f} s ({summary['pixels'] / max(summary['wall_s'], 1e-9) / 1e3:.0f} kpx/s, "
        "reading and writing included)"
    )
