"""The `spectralgrasp` command line. Heavy modules are imported inside the commands.

The imager's commands live here; each later stage keeps its commands in a module of its own
(`cli/perception.py`, `cli/cell.py`, `cli/hw.py`, ...), imported at the end of this one, which
registers them on the apps of `cli/common.py`.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Optional

import typer

from spectralgrasp.cli.common import _fail, app, calibrate_app, console, dataset_app, echo_written, experiment_app
from spectralgrasp.errors import FieldError, SpectralGraspError


def _parse_bands(bands: Optional[str]) -> Optional[slice]:
    if bands is None or bands == "all":
        return None
    try:
        a, b = bands.split(":")
        return slice(int(a) if a else None, int(b) if b else None)
    except ValueError:
        raise typer.BadParameter(f"--bands must look like START:STOP (e.g. 49:399) or 'all', got {bands!r}") from None


@app.command()
def demo(
    out: Path = typer.Option(Path("out/demo"), "--out", "-o", help="Folder for everything the demo writes."),
    seed: int = typer.Option(0, help="Seed of the simulated world."),
    quick: bool = typer.Option(False, help="Smaller sensor (fewer bands, narrower) for a fast run."),
    rerun: Optional[Path] = typer.Option(
        None, "--rerun", help="Also save a rerun-sdk recording (.rrd) of the run here."
    ),
) -> None:
    """Run the simulated cell end to end and say what was written."""
    from spectralgrasp.demo import run_demo

    try:
        written = run_demo(out, seed=seed, quick=quick, console=console, rerun=rerun)
    except SpectralGraspError as e:
        _fail(e)
    for label, path in written.items():
        typer.echo(f"{label}: {path}")


@app.command()
def scan(
    output: Path = typer.Option(..., "--output", "-o", help="Raw scan file to write (HDF5)."),
    sim: bool = typer.Option(True, "--sim/--real", help="Simulated PRISM (default) or real hardware."),
    target: str = typer.Option("panel", help="Simulated scene: panel, dot-grid, checkerboard, usaf, textiles."),
    seed: int = typer.Option(0, help="Seed of the simulator's noise and scene."),
    height_mm: Optional[float] = typer.Option(None, help="Working height (default: the reference 348 mm)."),
    layout: str = typer.Option("discrete", help="Textile scenes only: discrete or cluttered."),
    quick: bool = typer.Option(False, help="Smaller sensor for a fast run."),
) -> None:
    """Acquire one facet sweep with dark and white references."""
    if not sim:
        _fail(
            SpectralGraspError(
                "real hardware: use spectralgrasp.devices with your camera and servo drivers (see docs/hardware.md)"
            )
        )
    from spectralgrasp.cube.scanfile import write_scan
    from spectralgrasp.devices.sim_prism import simulate_scan
    from spectralgrasp.sim.targets import make_target

    try:
        if target == "textiles":
            from spectralgrasp.world.scenes import make_scene

            scene = make_scene(seed=seed, layout=layout)
        else:
            scene = make_target(target, seed=seed)
        raw = simulate_scan(scene, seed=seed, working_height_mm=height_mm, quick=quick)
        write_scan(output, raw)
    except (SpectralGraspError, ValueError) as e:
        _fail(e)
    typer.echo(f"wrote {output}: {raw.n_frames} frames x {raw.n_bands} bands x {raw.width} px")


@app.command()
def reconstruct(
    scan_file: Path = typer.Argument(..., help="Raw scan (HDF5)."),
    output: Path = typer.Option(..., "--output", "-o", help="Corrected cube to write (HDF5)."),
    calibration: Optional[Path] = typer.Option(None, help="Geometric calibration JSON (from `calibrate geometry`)."),
    model: str = typer.Option("exact", help="Projection model when no calibration is given: exact or paper."),
    bands: Optional[str] = typer.Option(None, help="Sensor rows to keep, START:STOP (e.g. 49:399), default all."),
    png: Optional[Path] = typer.Option(None, help="Also write a pseudo-RGB PNG here."),
    envi: Optional[Path] = typer.Option(None, help="Also export ENVI (path ending in .hdr)."),
) -> None:
    """Frames + angles -> calibrated, distortion-corrected reflectance cube on a metric grid."""
    from spectralgrasp.cube.cubefile import export_envi, pseudo_rgb, save_png, write_cube
    from spectralgrasp.cube.reconstruct import reconstruct as run_reconstruct
    from spectralgrasp.cube.scanfile import read_scan

    band_slice = _parse_bands(bands)
    try:
        raw = read_scan(scan_file)
        cube = run_reconstruct(raw, model=_projection_model(raw, calibration, model), bands=band_slice)
        cube.attrs.update({"source_scan": str(scan_file), "calibration": str(calibration) if calibration else None})
        write_cube(output, cube)
        if png:
            save_png(png, pseudo_rgb(cube))
        if envi:
            export_envi(cube, envi)
    except (SpectralGraspError, ValueError) as e:
        _fail(e)
    h, w, b = cube.shape
    typer.echo(
        f"wrote {output}: {h} x {w} x {b}, {cube.valid.mean() * 100:.1f} % valid, "
        f"grid {cube.pixel_mm[1]:.3f} x {cube.pixel_mm[0]:.3f} mm (x by y)"
    )


def _projection_model(raw, calibration: Optional[Path], model: str):
    """The fitted model of a calibration file if one is given, else `model` on the scan's geometry.
    (A plain function, not inside the command: mutation testing skips decorated functions.)"""
    if calibration is not None:
        from spectralgrasp.cube.calibration import load_calibration

        return load_calibration(calibration).model()
    from spectralgrasp.cube.geometry import make_model

    return make_model(raw.geometry, model)  # type: ignore[arg-type]


def _read_target(path: Path) -> dict:
    from spectralgrasp.errors import CalibrationError

    try:
        return json.loads(path.read_text())
    except OSError as e:
        raise CalibrationError(f"{path}: cannot read the target file ({e.strerror})") from e
    except json.JSONDecodeError as e:
        raise CalibrationError(
            f"{path}: field 'target': not valid JSON ({e}); expected "
            '{"kind": "dot_grid", "rows": R, "cols": C, "pitch_mm": P, '
            '"dot_diameter_mm": D, "center_mm": [x, y]}'
        ) from e


@calibrate_app.command("geometry")
def calibrate_geometry_cmd(
    target_scan: Path = typer.Argument(..., help="Raw scan of a dot-grid target."),
    output: Path = typer.Option(..., "--output", "-o", help="Calibration JSON to write."),
    target: Optional[Path] = typer.Option(None, help="Target JSON (default: the scan's `target` attribute)."),
) -> None:
    """Fit the projection model (height, facet phase, camera offset, lens) from a target scan."""
    from spectralgrasp.cube.calibration import calibrate_geometry
    from spectralgrasp.cube.scanfile import read_scan

    try:
        raw = read_scan(target_scan)
        tgt = _read_target(target) if target else None
        cal = calibrate_geometry(raw, tgt)
        cal.save(output)
    except (SpectralGraspError, ValueError, OSError) as e:
        _fail(e)
    typer.echo(f"wrote {output}: RMS residual {cal.rms_residual_px:.3f} px over {cal.n_points} dots")


def _experiment(run, json_path: Path, quick: bool) -> None:
    try:
        result = run(json_path, quick=quick)
    except SpectralGraspError as e:
        _fail(e)
    echo_written(result, json_path)


@experiment_app.command("resolution")
def experiment_resolution(
    json_path: Path = typer.Option(Path("out/resolution.json"), "--json"),
    quick: bool = typer.Option(False, help="Reduced version for tests."),
) -> None:
    """USAF 1951 chart at working heights 330-600 mm: finest resolved element per height."""
    from spectralgrasp.experiments.resolution import run

    _experiment(run, json_path, quick)


@experiment_app.command("geometry")
def experiment_geometry(
    json_path: Path = typer.Option(Path("out/geometry.json"), "--json"),
    quick: bool = typer.Option(False, help="Reduced version for tests."),
) -> None:
    """Dot-grid target: position error of the nominal vs the calibrated model."""
    from spectralgrasp.experiments.geometry import run

    _experiment(run, json_path, quick)


@experiment_app.command("textile-separability")
def experiment_textile_separability(
    json_path: Path = typer.Option(Path("out/textile_separability.json"), "--json"),
    quick: bool = typer.Option(False, help="Reduced version for tests."),
) -> None:
    """Nearest class mean (spectral angle) on the four black textiles: noise-free, cube, RGB."""
    from spectralgrasp.experiments.textile_separability import run

    _experiment(run, json_path, quick)


@app.command()
def bench(
    only: Optional[list[str]] = typer.Option(None, "--only", help="Run only these benchmarks (repeatable)."),
    json_path: Optional[Path] = typer.Option(None, "--json", help="Write the results here."),
    model: Optional[Path] = typer.Option(
        None, "--model", help="The perception benchmarks' classifier (a model folder); default: the shipped model."
    ),
) -> None:
    """Run the benchmarks (median of several runs) and print/write JSON."""
    from spectralgrasp.bench import run_benchmarks
    from spectralgrasp.util_io import write_json

    try:
        result = run_benchmarks(only, model_dir=model)
    except ValueError as e:
        _fail(e)
    text = json.dumps(result, indent=2, default=str)
    typer.echo(text)
    if json_path:
        write_json(json_path, result)


def _samples_per_class(text: str) -> tuple[int, int, int]:
    """'24,7,7' -> (24, 7, 7); anything else is a clear error naming the option."""
    parts = [p.strip() for p in text.split(",")]
    try:
        counts = tuple(int(p) for p in parts)
    except ValueError:
        counts = ()
    if len(counts) != 3 or min(counts) < 0 or counts[0] < 1:
        _fail(
            FieldError(
                "dataset make",
                "--samples-per-class",
                f"expected TRAIN,VALIDATION,TEST counts, got {text!r}",
                "three integers, at least one training sample, e.g. 6,2,3",
            )
        )
    return counts  # type: ignore[return-value]


@dataset_app.command("make")
def dataset_make(
    out: Path = typer.Option(..., "--out", help="Dataset folder to create."),
    scenes: int = typer.Option(10, help="Number of scenes."),
    seed: int = typer.Option(0),
    layout: str = typer.Option("mixed", help="discrete, cluttered or mixed."),
    difficulty: str = typer.Option("realistic", help="Material variability preset."),
    quick: bool = typer.Option(False, help="Smaller sensor for a fast run."),
    compression: Optional[str] = typer.Option(None, help="HDF5 compression of the cubes (e.g. gzip, lzf)."),
    samples_per_class: str = typer.Option(
        "6,2,3",
        "--samples-per-class",
        metavar="TRAIN,VALIDATION,TEST",
        help="Physical samples of every (fibre, dye) class in each split (more training samples: a model "
        "that generalises better to new cloth).",
    ),
    rgb: bool = typer.Option(True, help="Also render the RGB camera's picture of every scene."),
    ray: Optional[str] = typer.Option(
        None, "--ray", metavar="ADDRESS|auto", help="One Ray task per scene on this cluster (docs/cluster.md)."
    ),
) -> None:
    """Simulated scenes -> corrected cubes + labels, split by physical sample, with a manifest."""
    from spectralgrasp.datasets.make import make_dataset

    spc = _samples_per_class(samples_per_class)
    if ray is not None:
        from spectralgrasp.cli.cluster import dataset_make_ray

        return dataset_make_ray(
            out, scenes, seed, layout, difficulty, quick, compression, ray, samples_per_class=spc, rgb=rgb
        )

    try:
        manifest = make_dataset(
            out,
            n_scenes=scenes,
            seed=seed,
            layout=layout,
            difficulty=difficulty,
            quick=quick,
            compression=compression,
            samples_per_class=spc,
            rgb=rgb,
        )
    except (SpectralGraspError, ValueError) as e:
        _fail(e)
    typer.echo(f"wrote {out}: {manifest['n_scenes']} scenes; manifest {out / 'manifest.json'}")


@dataset_app.command("pieces")
def dataset_pieces_cmd(
    out: Path = typer.Option(..., "--out", "-o", help="Piece set to write (.npz, datasets/pieces.py)."),
    simulate: Optional[int] = typer.Option(
        None, "--simulate", metavar="SCENES", help="Simulate this many discrete scenes of new physical samples."
    ),
    data: Optional[Path] = typer.Option(None, "--data", help="Or: take the labelled pieces of a dataset folder."),
    split: str = typer.Option("train", help="With --data: the split whose scenes are read."),
    seed: int = typer.Option(0, help="With --simulate: seed of the samples and scenes."),
    dyes: str = typer.Option("black,white,blue,yellow", help="With --simulate: comma-separated dyes."),
    layout: str = typer.Option("discrete", help="With --simulate: discrete, cluttered or mixed (alternating)."),
) -> None:
    """One mean spectrum per textile piece (no cube kept): what `train-objects` fits the object model on."""
    from spectralgrasp.datasets.pieces import dataset_pieces, simulate_pieces, write_pieces

    if (simulate is None) == (data is None):
        _fail(SpectralGraspError("dataset pieces: give exactly one of --simulate SCENES and --data DATASET"))
    try:
        if simulate is not None:
            pieces = simulate_pieces(
                simulate,
                seed,
                dyes=tuple(d.strip() for d in dyes.split(",") if d.strip()),
                progress=typer.echo,
                layout=layout,
            )
        else:
            pieces = dataset_pieces(data, split, progress=typer.echo)  # type: ignore[arg-type]
        write_pieces(out, pieces)
    except (SpectralGraspError, ValueError, OSError) as e:
        _fail(e)
    typer.echo(f"wrote {out}: {len(pieces)} pieces ({pieces.source})")


@app.command()
def pictures(
    cube_file: Path = typer.Argument(..., help="Corrected cube (or a dataset scene folder)."),
    out: Path = typer.Option(Path("out/pictures"), "--out", "-o"),
) -> None:
    """Pseudo-RGB, RGB render, ground-truth overlay and class spectra as PNGs."""
    from spectralgrasp.datasets.pictures import make_pictures

    try:
        written = make_pictures(cube_file, out)
    except (SpectralGraspError, ValueError) as e:
        _fail(e)
    for p in written:
        typer.echo(f"wrote {p}")


# The later stages' commands register themselves on the apps of cli/common.py when imported.
from spectralgrasp.cli import cell, cluster, hw, motion, perception, records, scene  # noqa: E402, F401

if __name__ == "__main__":  # pragma: no cover
    app()
