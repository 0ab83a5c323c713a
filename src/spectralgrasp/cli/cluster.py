"""Commands that run on a Ray cluster: `dataset make --ray` (the option lives on `dataset make` in
cli/main.py and lands here)."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Optional

import typer

from spectralgrasp.cli.common import _fail, console
from spectralgrasp.errors import SpectralGraspError


def dataset_make_ray(out: Path, scenes: int, seed: int, layout: str, difficulty: str, quick: bool,
                     compression: Optional[str], address: str) -> None:
    """`dataset make --ray ADDRESS|auto`: the scenes as Ray tasks, with a progress bar."""
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    from spectralgrasp.cluster.datasets import make_dataset_ray

    t0 = time.perf_counter()
    with Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
                  console=console, transient=True) as bar:
        job = bar.add_task("scenes (Ray)", total=scenes)

        def progress(done: int, total: int, scene_id: str) -> None:
            bar.update(job, completed=done, description=f"scenes (Ray), last {scene_id}")

        try:
            manifest = make_dataset_ray(out, n_scenes=scenes, seed=seed, layout=layout, difficulty=difficulty,
                                        quick=quick, compression=compression, address=address, progress=progress)
        except (SpectralGraspError, ValueError) as e:
            _fail(e)
    dt = time.perf_counter() - t0
    typer.echo(f"wrote {out}: {manifest['n_scenes']} scenes on Ray in {dt:.1f} s "
               f"({manifest['n_scenes'] / dt * 60:.1f} scenes/min); manifest {out / 'manifest.json'}")
