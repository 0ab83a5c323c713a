"""Scene-understanding commands: `perceive` and `experiment recognition`."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Optional

import typer

from spectralgrasp.cli.common import _fail, app, console, echo_written, experiment_app
from spectralgrasp.devices.cup import CUP_DIAMETER_MM
from spectralgrasp.errors import FieldError, SpectralGraspError


def _read_config(path: Optional[Path]) -> dict:
    if path is None:
        return {}
    try:
        return json.loads(path.read_text())
    except OSError as e:
        raise FieldError(str(path), "(file)", f"cannot read ({e.strerror})") from e
    except json.JSONDecodeError as e:
        raise FieldError(str(path), "(file)", f"not valid JSON ({e})") from e


def build_config(cfg: dict, cup_diameter_mm: Optional[float], suction: Optional[str], min_confidence: Optional[float]):
    """PerceptionConfig from a config JSON ({"decision": {...}, "suction": {...}, "objects": {...}}) and flags."""
    import dataclasses

    from spectralgrasp.perception.decide import DecisionConfig
    from spectralgrasp.perception.objects import ObjectConfig
    from spectralgrasp.perception.pipeline import PerceptionConfig
    from spectralgrasp.perception.suction import SuctionConfig

    unknown = set(cfg) - {"decision", "suction", "objects"}
    if unknown:
        raise FieldError("config", sorted(unknown)[0], "unknown section", "use decision, suction, objects")

    def section(kls, name, extra):
        d = dict(cfg.get(name, {}))
        d.update({k: v for k, v in extra.items() if v is not None})
        names = {f.name for f in dataclasses.fields(kls)}
        bad = set(d) - names
        if bad:
            raise FieldError("config", f"{name}.{sorted(bad)[0]}", "unknown key", f"use one of {sorted(names)}")
        return kls(**d)

    return PerceptionConfig(
        objects=section(ObjectConfig, "objects", {"min_confidence": min_confidence}),
        suction=section(SuctionConfig, "suction", {"cup_diameter_mm": cup_diameter_mm, "method": suction}),
        decision=DecisionConfig.from_dict(cfg.get("decision", {}), "config: decision"),
    )


def make_segmenter(kind: str, sam_checkpoint: Optional[Path], sam_model: str, table_scan: Optional[Path]):
    from spectralgrasp.perception.segment import SamSegmenter, SpectralSegmenter, TableModel

    table = None
    if table_scan is not None:
        from spectralgrasp.cube.cubefile import read_cube

        table = TableModel.from_cube(read_cube(table_scan))
    if kind == "default":
        return SpectralSegmenter(table=table)
    if kind == "sam":
        if sam_checkpoint is None:
            raise FieldError(
                "perceive",
                "--sam-checkpoint",
                "the SAM segmenter needs a checkpoint file",
                "download sam_vit_b_01ec64.pth (Apache-2.0) elsewhere and pass its path",
            )
        if not sam_checkpoint.exists():
            raise FieldError(str(sam_checkpoint), "(file)", "does not exist")
        from segment_anything import sam_model_registry

        if sam_model not in sam_model_registry:
            raise FieldError(
                "perceive", "--sam-model", f"unknown model {sam_model!r}", f"choose one of {sorted(sam_model_registry)}"
            )
        model = sam_model_registry[sam_model](checkpoint=str(sam_checkpoint)).eval()
        return SamSegmenter(model, table=table)
    raise FieldError("perceive", "--segmenter", f"unknown segmenter {kind!r}", "use default or sam")


@app.command()
def perceive(
    cube_file: Path = typer.Argument(..., help="Corrected cube (HDF5)."),
    output: Path = typer.Option(..., "--output", "-o", help="Objects JSON to write."),
    model: Optional[Path] = typer.Option(
        None,
        "--model",
        help="Pixel-classifier folder (spectral model or saved "
        "baseline); default: the shipped model for the cube's band count.",
    ),
    segmenter: str = typer.Option("default", help="default (table model + spectral watershed) or sam."),
    sam_checkpoint: Optional[Path] = typer.Option(None, help="Segment Anything checkpoint (.pth) for --segmenter sam."),
    sam_model: str = typer.Option("vit_b", help="SAM architecture of the checkpoint: vit_b, vit_l or vit_h."),
    table_scan: Optional[Path] = typer.Option(None, help="Corrected cube of the empty table (else estimated)."),
    config: Optional[Path] = typer.Option(
        None, help="JSON: decision (bins, reject_bin, reachable_mm), suction, objects."
    ),
    cup_diameter_mm: Optional[float] = typer.Option(
        None, help=f"Suction cup diameter (default {CUP_DIAMETER_MM:g} mm, devices.cup)."
    ),
    suction: Optional[str] = typer.Option(None, help="Suction point method: clearance (default) or centroid (paper)."),
    min_confidence: Optional[float] = typer.Option(None, help="Abstain below this object confidence (default 0.6)."),
    png: Optional[Path] = typer.Option(None, help="Also write an overlay PNG over the pseudo-RGB."),
    masks: bool = typer.Option(True, help="Include each object's mask (run-length encoded) in the JSON."),
) -> None:
    """Corrected cube -> objects (material, confidence, pose, suction points) and the next pick."""
    from spectralgrasp.cube.cubefile import pseudo_rgb, read_cube, save_png
    from spectralgrasp.perception.model_io import load_model
    from spectralgrasp.perception.pipeline import overlay, to_json
    from spectralgrasp.perception.pipeline import perceive as run_perceive
    from spectralgrasp.util_io import write_json

    try:
        cfg = build_config(_read_config(config), cup_diameter_mm, suction, min_confidence)
        seg = make_segmenter(segmenter, sam_checkpoint, sam_model, table_scan)
        cube = read_cube(cube_file)
        if model is None:
            from spectralgrasp.perception.classify import load_classifier

            clf = load_classifier(None, n_bands=cube.reflectance.shape[2])
        else:
            clf = load_model(model)
        result = run_perceive(cube, clf, seg, cfg)
        doc = to_json(result, str(cube_file), with_masks=masks)
        write_json(output, doc)
        if png:
            save_png(png, overlay(result, pseudo_rgb(cube)))
    except (SpectralGraspError, ValueError) as e:
        _fail(e)
    d = result.decision
    n_lab = sum(o.label is not None for o in result.objects)
    typer.echo(
        f"wrote {output}: {len(result.objects)} objects ({n_lab} labelled) in "
        f"{result.timings_s['total_s']:.2f} s; next: "
        + (
            f"object {d.object_id} ({d.label}) -> {d.bin_name} at {d.suction_xy_mm[0]:.1f}, {d.suction_xy_mm[1]:.1f} mm"
            if d.object_id is not None
            else d.reason
        )
    )
    left_out = result.input_checks.get("nonfinite_px_removed", 0) + result.input_checks.get(
        "nonfinite_probabilities_px", 0
    )
    if left_out:
        typer.echo(f"left out: {left_out} valid pixels with NaN or inf values (not part of any object)")


@experiment_app.command("recognition")
def experiment_recognition(
    json_path: Path = typer.Option(Path("out/recognition.json"), "--json"),
    quick: bool = typer.Option(False, help="Reduced version for tests."),
    model: Optional[Path] = typer.Option(
        None, help="HSI classifier: a trained model folder; default: the shipped model for the cube's bands."
    ),
    gaussian: bool = typer.Option(False, "--gaussian", help="HSI classifier: the Gaussian baseline, trained here."),
    save_models: Optional[Path] = typer.Option(None, help="Save the trained baselines here (hsi/, rgb/)."),
) -> None:
    """Textile recognition on the by-sample test split: pixel, object, segmentation, suction; HSI and RGB."""
    from spectralgrasp.experiments.recognition import run

    try:
        if model is not None and gaussian:
            raise FieldError(
                "experiment recognition",
                "--gaussian",
                "a model folder and the Gaussian baseline both given",
                "give one",
            )
        result = run(
            json_path, quick=quick, model_dir=model, save_models=save_models, progress=console.print, gaussian=gaussian
        )
    except SpectralGraspError as e:
        _fail(e)
    echo_written(result, json_path)
