"""Fit a model dir's object model on a piece set: `spectralgrasp train-objects MODEL_DIR --pieces P.npz`.

The pixel network and its MNF stay as they are; MODEL_DIR/objects.npz is replaced by a
DyeGatedObjectModel (perception/object_model.py: what and why) fitted on the piece set's mean
spectra, config.json's "object_model" entry and the card's "Object model" section are rewritten.
With --validation, the figures on a second piece set (other physical samples) go into both.

Order of writes: objects.npz, then config.json, then README.md, each to a temporary name and
renamed; a reader in between sees a complete objects.npz either way (its own file says its kind).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from spectralgrasp.datasets.pieces import PieceSet
from spectralgrasp.errors import FieldError

CARD_HEADING = "## Object model (train-objects)"
# Pieces must be on the model's own grid, to 0.05 nm: ten times tighter than the 0.5 nm classify
# accepts of a cube (perception.classify.WAVELENGTH_TOL_NM), as the object model is fitted on them.
WAVELENGTH_TOL_NM = 0.05


def _check_grid(pieces: PieceSet, wavelength_nm: np.ndarray, what: str) -> None:
    from spectralgrasp.perception.classify import grid_difference_nm

    wl = np.asarray(wavelength_nm, np.float64)
    if grid_difference_nm(pieces.wavelength_nm, wl) > WAVELENGTH_TOL_NM:
        raise FieldError(
            what,
            "wavelength_nm",
            f"the pieces have {pieces.wavelength_nm.size} bands on another grid than the model's {wl.size}",
            "make the piece set with the camera the model reads",
        )


def fit_pieces(pieces: PieceSet, labels: tuple[str, ...]):
    """The dye-gated model on the pieces whose fibre is one of `labels` (others are left out)."""
    from spectralgrasp.perception.object_model import fit_dye_gated_model

    keep = np.isin(pieces.fibre, labels)
    p = pieces.select(keep)
    if len(p) == 0:
        raise FieldError(
            "pieces",
            "fibre",
            f"no piece of the model's labels {list(labels)}",
            "make the piece set with the model's fibres",
        )
    dyes = tuple(sorted(set(p.dye.tolist())))
    y = np.array([labels.index(f) for f in p.fibre])
    d = np.array([dyes.index(v) for v in p.dye])
    return fit_dye_gated_model(p.mean_reflectance, y, d, labels, dyes)


def score(model, pieces: PieceSet, min_confidence: float) -> dict[str, Any]:
    """Accuracy, the share right and at or above `min_confidence` (what would not abstain), per dye."""
    keep = np.isin(pieces.fibre, model.labels)
    p = pieces.select(keep)
    if len(p) == 0:
        return {"pieces": 0}
    prob = model.predict_proba(p.mean_reflectance)
    y = np.array([model.labels.index(f) for f in p.fibre])
    right = prob.argmax(1) == y
    sure = prob.max(1) >= min_confidence

    def figs(m: np.ndarray) -> dict[str, Any]:
        return {
            "pieces": int(m.sum()),
            "accuracy": float(right[m].mean()),
            "confident_and_right": float(np.mean(right[m] & sure[m])),
            "confident_and_wrong": int(np.sum(~right[m] & sure[m])),
        }

    out = figs(np.ones(len(p), bool))
    out["per_dye"] = {dye: figs(p.dye == dye) for dye in sorted(set(p.dye.tolist()))}
    return out


def _card_section(figures: dict[str, Any], command: str) -> str:
    lines = [
        CARD_HEADING,
        "",
        "A gate over dyes and a linear discriminant over fibres per dye, on the log of a piece's mean "
        "reflectance (perception/object_model.py). It replaces any object model `train` fitted (an "
        "'Object-level model' line above describes that one). Made by:",
        "",
        f"    {command}",
        "",
        f"- Training pieces: {figures['train_pieces']} ({figures['train_source']})",
    ]
    v = figures.get("validation")
    if v and v.get("pieces"):
        lines.append(
            f"- Validation pieces (other physical samples): {v['pieces']} ({figures['validation_source']}); "
            f"right {v['accuracy']:.4f}, right and confident {v['confident_and_right']:.4f}, "
            f"confident and wrong {v['confident_and_wrong']}"
        )
        for dye, f in v["per_dye"].items():
            lines.append(
                f"  - {dye}: {f['pieces']} pieces, right {f['accuracy']:.4f}, confident and wrong "
                f"{f['confident_and_wrong']}"
            )
    return "\n".join(lines) + "\n"


def train_objects(
    model_dir: str | Path, train: PieceSet, validation: PieceSet | None = None, command: str = ""
) -> dict[str, Any]:
    """Fit, score and write (module docstring). Returns the figures."""
    from spectralgrasp.perception.modeldir import ModelDir, object_model_config, record_hashes
    from spectralgrasp.perception.objects import ObjectConfig
    from spectralgrasp.util_io import atomic_path, write_json

    md = ModelDir.load(model_dir)
    _check_grid(train, md.mnf.wavelength_nm, "training pieces")
    if validation is not None:
        _check_grid(validation, md.mnf.wavelength_nm, "validation pieces")
    model = fit_pieces(train, md.labels)
    figures: dict[str, Any] = {
        "train_pieces": model.n_train_objects,
        "train_source": train.source,
        "dyes": list(model.gate.labels),
    }
    if validation is not None:
        figures["validation"] = score(model, validation, ObjectConfig().min_confidence)
        figures["validation_source"] = validation.source
    path = Path(model_dir)
    with atomic_path(path / "objects.npz") as tmp, open(tmp, "wb") as fh:
        np.savez(fh, **model.to_arrays())
    cfg = json.loads((path / "config.json").read_text())
    # the figures of the object model `train` fitted (if any) describe a model no longer in the dir:
    # kept under "replaced", and kept there when train-objects runs again
    trained = cfg.pop("objects", None)
    replaced = cfg.get("object_model", {}).get("replaced") or ({"objects": trained} if trained is not None else None)
    extra = {"replaced": replaced} if replaced else {}
    cfg["object_model"] = object_model_config(model, figures=figures, command=command, **extra)
    write_json(path / "config.json", cfg)
    card = (path / "README.md").read_text()
    card = card.split(CARD_HEADING)[0].rstrip() + "\n\n" + _card_section(figures, command)
    with atomic_path(path / "README.md") as tmp:
        Path(tmp).write_text(card)
    record_hashes(path)  # objects.npz changed
    ModelDir.load(path)  # what was written reads back
    return figures


__all__ = ["train_objects", "fit_pieces", "score"]
