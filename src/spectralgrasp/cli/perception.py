"""Perception commands: `train`, `classify`, `experiment classifiers`.

Heavy modules (torch, onnxruntime) are imported inside the commands.
"""

from __future__ import annotations

import shlex
import sys
from pathlib import Path
from typing import Optional

import typer

from spectralgrasp.cli.common import _fail, app, console, experiment_app
from spectralgrasp.errors import FieldError, SpectralGraspError


def _command_line() -> str:
    return "spectralgrasp " + " ".join(shlex.quote(a) for a in sys.argv[1:])


def _components(text: str) -> int | float:
    """'20' -> 20, '0.3' -> 0.3; anything else is a clear error naming the option."""
    try:
        v = float(text)
    except ValueError:
        v = float("nan")
    if v >= 1 and v == int(v):
        return int(v)
    if 0 < v < 1:
        return v
    _fail(
        SpectralGraspError(
            f"train: option '--components': expected a count >= 1 or a fraction in (0, 1), "
            f"got {text!r} (fix: e.g. --components 20 or --components 0.3)"
        )
    )
    raise AssertionError  # unreachable: _fail exits


@app.command()
def train(
    model: str = typer.Option("ours", help="ours, hu2015, li2017, mei2019 or boulch2017."),
    data: Optional[Path] = typer.Option(
        None, "--data", help="Dataset folder (split by sample from its manifest), or a labelled .mat / ENVI .hdr file."
    ),
    scene: Optional[str] = typer.Option(
        None, "--scene", help="Instead of --data: a public labelled scene by name (indian_pines; datasets/public.py)."
    ),
    features: str = typer.Option("mnf", help="mnf (the MNF components) or bands (every band, standardised)."),
    min_steps: Optional[int] = typer.Option(
        None,
        "--min-steps",
        help="Optimiser steps before early stopping may end training (default 2000; 0 with --quick).",
    ),
    out: Path = typer.Option(..., "--out", "-o", help="Model dir to write."),
    gt: Optional[Path] = typer.Option(None, "--gt", help="Ground-truth file of a .mat / ENVI cube (if separate)."),
    split: str = typer.Option("random:0.1", help="Labelled files only: random:F, per-class:N or blocks:PX[:F]."),
    epochs: Optional[int] = typer.Option(None, help="Maximum epochs (early stopping on validation)."),
    seed: int = typer.Option(0, help="Seed of the split, the pixel draw, the weights and the batches."),
    quick: bool = typer.Option(False, help="Small pixel pools and few epochs, for a fast run."),
    components: Optional[str] = typer.Option(
        None,
        "--components",
        metavar="N|F",
        help="MNF components to keep: a count N, or a fraction F of the bands (the paper keeps ~0.3); "
        "default: every component with SNR >= 1, at most 30.",
    ),
    threads: int = typer.Option(
        1,
        help="Torch threads. The models are too small to gain from more; on the "
        "shared 2-core machine 2 threads made a training step 20x slower.",
    ),
) -> None:
    """Train a pixel classifier: labelled cubes in, a model dir (MNF, weights, ONNX, card) out.

    Runs unchanged under `torchrun --nproc_per_node N` (DDP, docs/cluster.md): --threads is then
    per process, and only rank 0 shows progress and writes the model dir."""
    import time

    import torch
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    from spectralgrasp.cluster import ddp
    from spectralgrasp.perception.pixels import open_source
    from spectralgrasp.perception.train import TrainConfig, save_result, train_model

    torch.set_num_threads(threads)
    try:
        ctx = ddp.init_distributed()
    except (RuntimeError, ValueError) as e:
        _fail(SpectralGraspError(f"torchrun: cannot join the process group ({e})"))
    dist_kw = (
        {
            "rank": ctx.rank,
            "world_size": ctx.world_size,
            "evaluate_test": ctx.is_writer,
            "wrap": lambda m: ddp.wrap_model(m, ctx),
            "sync": lambda v: ddp.all_reduce_mean(v, ctx),
        }
        if ctx.distributed
        else {}
    )
    kw: dict = {"model": model, "seed": seed, "features": features}
    if (data is None) == (scene is None):
        _fail(FieldError("train", "--data", "give exactly one of --data and --scene", "e.g. --scene indian_pines"))
    if min_steps is not None:
        kw["min_steps"] = min_steps
    if components is not None:
        kw["n_components"] = _components(components)
    if epochs is not None:
        kw["epochs"] = epochs
    t0 = time.perf_counter()
    try:
        cfg = TrainConfig.quick(**kw) if quick else TrainConfig(**kw)
        if scene is not None:
            from spectralgrasp.datasets.public import load_public
            from spectralgrasp.perception.pixels import labelled_image_source

            source = labelled_image_source(load_public(scene), split, seed)
        else:
            source = open_source(data, split, seed, gt)
        with Progress(
            TextColumn("{task.description}"),
            BarColumn(),
            TextColumn("{task.completed}/{task.total}"),
            TimeElapsedColumn(),
            console=console,
            transient=False,
            disable=not ctx.is_writer,
        ) as progress:
            task = progress.add_task(
                f"{model}: preparing", total=cfg.epochs + (cfg.pretrain_epochs if model == "mei2019" else 0)
            )

            def on_epoch(h):
                desc = f"{model} {h['phase']} epoch {h['epoch']}: loss {h['loss']:.4f}"
                if "val_aa" in h:
                    desc += f", validation AA {h['val_aa']:.4f}"
                progress.update(task, advance=1, description=desc)

            result = train_model(
                source,
                cfg,
                on_epoch=on_epoch,
                on_stage=lambda s: progress.update(task, description=f"{model}: {s}"),
                **dist_kw,
            )
            progress.update(task, completed=progress.tasks[0].total)
        command = _command_line()
        if ctx.distributed:
            command = f"torchrun (world size {ctx.world_size}, {ctx.backend}) " + command
        save_result(out, result, source, command, rank=ctx.rank)
    except (SpectralGraspError, ValueError, OSError) as e:
        _fail(e)
    finally:
        ddp.shutdown(ctx)
    if not ctx.is_writer:
        return
    t = result.test
    what = "standardised bands" if result.config.features == "bands" else "MNF components"
    msg = f"wrote {out}: {model}, {result.mnf.n_components} {what}, best epoch {result.fit.best_epoch}"
    if t:
        msg += (
            f"; test OA {t['oa']:.4f} (95 % CI {t['oa_ci95'][0]:.4f}-{t['oa_ci95'][1]:.4f}), AA {t['aa']:.4f}, "
            f"kappa {t['kappa']:.4f} over {t['n']} pixels"
        )
    procs = f" on {ctx.world_size} processes" if ctx.distributed else ""
    typer.echo(msg + f"; {time.perf_counter() - t0:.1f} s{procs}")


@app.command("train-objects")
def train_objects_cmd(
    model_dir: Path = typer.Argument(..., help="Model dir whose object model is (re)fitted (its network stays)."),
    pieces: Path = typer.Option(..., "--pieces", help="Training piece set (`spectralgrasp dataset pieces`)."),
    validation: Optional[Path] = typer.Option(
        None, "--validation", help="Piece set of other physical samples, scored and written into the card."
    ),
) -> None:
    """Fit the piece-level model (dye gate + per-dye fibre discriminants on the log mean reflectance)."""
    from spectralgrasp.datasets.pieces import read_pieces
    from spectralgrasp.perception.train_objects import train_objects

    try:
        figs = train_objects(
            model_dir, read_pieces(pieces), read_pieces(validation) if validation else None, _command_line()
        )
    except (SpectralGraspError, ValueError, OSError) as e:
        _fail(e)
    msg = f"wrote {model_dir / 'objects.npz'}: {figs['train_pieces']} training pieces, dyes {figs['dyes']}"
    v = figs.get("validation")
    if v and v.get("pieces"):
        msg += (
            f"; validation {v['pieces']} pieces: right {v['accuracy']:.4f}, confident and wrong "
            f"{v['confident_and_wrong']}; " + ", ".join(f"{d} {f['accuracy']:.4f}" for d, f in v["per_dye"].items())
        )
    typer.echo(msg)


@app.command()
def classify(
    cube_file: Path = typer.Argument(..., help="Corrected cube (HDF5), or an ENVI .hdr, .mat or .npy cube."),
    model: Optional[Path] = typer.Option(
        None, "--model", help="Model dir (default: the shipped textile model for the cube's band count)."
    ),
    out: Path = typer.Option(..., "--out", "-o", help="Labels file to write (HDF5)."),
    png: Optional[Path] = typer.Option(None, help="Also write a colour label picture here."),
    mask: Optional[Path] = typer.Option(None, help="Classify only inside this mask (.npy bool H x W)."),
    runtime: str = typer.Option(
        "auto",
        help="auto (numba where the model allows it, else onnx), numba (ours: compiled network), onnx (ONNX Runtime) or torch.",
    ),
    threads: int = typer.Option(2, help="Threads of the runtime."),
) -> None:
    """Per-pixel class probabilities of the valid pixels of a cube (or inside a mask)."""
    import time

    import numpy as np

    from spectralgrasp.cube.cubefile import read_cube
    from spectralgrasp.perception.classify import load_classifier
    from spectralgrasp.perception.inputs import inspect_reflectance, with_valid
    from spectralgrasp.perception.labelsfile import label_picture, write_probabilities

    try:
        if cube_file.suffix.lower() in (".hdr", ".mat", ".npy"):
            from spectralgrasp.datasets.loaders import read_image_cube

            cube = read_image_cube(cube_file)
        else:
            cube = read_cube(cube_file)
        checked = inspect_reflectance(cube, str(cube_file))
        cube = with_valid(cube, checked.valid)
        clf = load_classifier(
            model, runtime=runtime, threads=threads, n_bands=None if model else cube.reflectance.shape[2]
        )
        m = np.load(mask) if mask else None
        t0 = time.perf_counter()
        probs = clf.predict_proba(cube, m)
        dt = time.perf_counter() - t0
        write_probabilities(
            out, probs, cube, {"model": str(clf.model_dir.path), "runtime": clf.runtime, "cube": str(cube_file)}
        )
        if png:
            from spectralgrasp.cube.cubefile import save_png

            save_png(png, label_picture(probs))
    except (SpectralGraspError, ValueError, OSError) as e:
        _fail(e)
    n = int(probs.mask.sum())
    counts = np.bincount(probs.label_image()[probs.mask].astype(np.int64), minlength=len(probs.labels))
    share = ", ".join(f"{lab} {c / max(n, 1):.1%}" for lab, c in zip(probs.labels, counts))
    typer.echo(
        f"wrote {out}: {n} pixels classified in {dt:.2f} s ({n / max(dt, 1e-9) / 1e6:.2f} Mpx/s, {clf.runtime}); {share}"
    )
    left_out = checked.nonfinite_px + probs.dropped_px
    if left_out:
        typer.echo(f"left out: {left_out} valid pixels with NaN or inf values (not classified)")


@experiment_app.command("classifiers-plot")
def experiment_classifiers_plot(
    run_json: Path = typer.Argument(..., help="A JSON file written by `experiment classifiers`."),
    out: Path = typer.Option(Path("out/classifiers.png"), "--out", "-o", help="The figure (PNG)."),
) -> None:
    """Redraw the classifier comparison's figure from a saved run (no training)."""
    from spectralgrasp.experiments.classifiers import plot, read_run

    try:
        r = read_run(run_json)
    except SpectralGraspError as e:
        _fail(e)
    plot(r, out)
    typer.echo(f"wrote {out}")


@experiment_app.command("classifiers-seeds")
def experiment_classifiers_seeds(
    runs: list[Path] = typer.Argument(
        ..., help="JSON files of `experiment classifiers` runs that differ only in --seed."
    ),
    json_path: Path = typer.Option(Path("out/classifiers_seeds.json"), "--json"),
) -> None:
    """Combine classifier comparisons run with different seeds: OA mean and sd over seeds per model,
    ours against the best other model per seed and paired over the test samples (no training)."""
    import json

    from spectralgrasp.experiments.classifier_seeds import combine, plot
    from spectralgrasp.experiments.classifiers import read_run
    from spectralgrasp.util_io import write_json

    try:
        result = combine([(str(p), read_run(p)) for p in runs])
    except SpectralGraspError as e:
        _fail(e)
    write_json(json_path, result)
    plot(result, json_path.with_suffix(".png"))
    typer.echo(json.dumps(result["summary"], indent=2, default=str))
    typer.echo(f"wrote {json_path} and {json_path.with_suffix('.png')}")


@experiment_app.command("classifiers")
def experiment_classifiers(
    json_path: Path = typer.Option(Path("out/classifiers.json"), "--json"),
    data: Optional[Path] = typer.Option(None, "--data", help="Dataset folder (default: the standard simulated one)."),
    cube: Optional[Path] = typer.Option(None, "--cube", help="A labelled .mat / ENVI cube instead of a dataset."),
    gt: Optional[Path] = typer.Option(None, "--gt", help="Its ground truth, if in a separate file."),
    scene: Optional[str] = typer.Option(
        None, "--scene", help="A public labelled scene by name (indian_pines), found and checked by datasets/public.py."
    ),
    scene_dir: Optional[Path] = typer.Option(
        None,
        "--scene-dir",
        help="The folder holding --scene's files "
        "(default: $SPECTRALGRASP_SCENES, the cache, the package that ships it).",
    ),
    split: str = typer.Option("random:0.1", help="--cube / --scene: random:F, per-class:N or blocks:PX[:F]."),
    models: str = typer.Option(
        "ours,hu2015,li2017,mei2019,boulch2017,svm,rf",
        help="Comma-separated model names: the five networks and the classical svm, rf.",
    ),
    features: str = typer.Option(
        "mnf",
        help="What the networks see: mnf (the MNF components) or bands (every "
        "band, standardised, as the baselines' papers).",
    ),
    seed: int = typer.Option(0),
    cache: Optional[Path] = typer.Option(
        None, help="Where the standard dataset is made or reused (default ~/.cache/spectralgrasp/standard-10-seed0)."
    ),
    quick: bool = typer.Option(False, help="Tiny dataset and pools, for a test."),
    threads: int = typer.Option(2, help="Torch / ONNX Runtime threads."),
    new_samples: Optional[list[Path]] = typer.Option(
        None,
        "--new-samples",
        help="Also score every labelled pixel "
        "of this dataset of other physical samples (dataset make "
        "--seed S); repeat for several, pooled.",
    ),
) -> None:
    """All classifiers on the same split, same machine, same run: accuracy, training and inference time."""
    import json

    from spectralgrasp.experiments.classifiers import run

    try:
        result = run(
            json_path,
            data=data,
            cube=cube,
            gt=gt,
            scene=scene,
            scene_dir=scene_dir,
            split=split,
            models=models.split(","),
            seed=seed,
            cache=cache,
            quick=quick,
            threads=threads,
            new_samples=new_samples,
            features=features,
            console=console,
        )
    except (SpectralGraspError, ValueError, OSError) as e:
        _fail(e)
    typer.echo(json.dumps(result["summary"], indent=2, default=str))
    typer.echo(f"wrote {json_path} and {json_path.with_suffix('.png')}")
