"""Saving and loading pixel classifiers for `perceive --model DIR` (the CLI and experiments do I/O).

A model folder holds either

* a trained network (MNF + one of perception.models), loaded by perception.classify's
  `load_classifier(dir)`, or
* a Gaussian baseline (perception/baselines.py): `baseline.json` (kind, labels, input) +
  `baseline.npz` (the fitted arrays). The recognition experiment writes these for the RGB
  baseline and, when no spectral model is given, for the cube.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from spectralgrasp.errors import FieldError
from spectralgrasp.perception.baselines import GaussianPixelClassifier
from spectralgrasp.perception.modeldir import ModelDir
from spectralgrasp.util_io import atomic_path, write_json

BASELINE_KIND = "spectralgrasp.gaussian_baseline"


def save_baseline(folder: str | Path, clf: GaussianPixelClassifier, input_kind: str = "cube") -> Path:
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    with atomic_path(folder / "baseline.npz") as tmp:
        with open(tmp, "wb") as fh:
            np.savez(fh, **clf.to_arrays())
    write_json(
        folder / "baseline.json",
        {
            "kind": BASELINE_KIND,
            "labels": list(clf.labels),
            "input": input_kind,
            "n_components": clf.n_components,
            "reg_param": clf.reg_param,
        },
    )
    return folder


def load_model(folder: Path | ModelDir) -> Any:
    """The pixel classifier saved in `folder` (either kind, module docstring), or the network of an
    already loaded ModelDir."""
    from spectralgrasp.perception.classify import load_classifier  # ONNX Runtime: only when a network is loaded

    if isinstance(folder, ModelDir):
        return load_classifier(folder)
    folder = Path(folder)
    if not folder.exists():
        raise FieldError(
            str(folder), "(folder)", "does not exist", "train a model first (see docs/perception-scene.md)"
        )
    meta = folder / "baseline.json"
    if meta.exists():
        try:
            m = json.loads(meta.read_text())
        except json.JSONDecodeError as e:
            raise FieldError(str(meta), "(file)", f"not valid JSON ({e})") from e
        if m.get("kind") != BASELINE_KIND:
            raise FieldError(str(meta), "kind", f"expected {BASELINE_KIND!r}, got {m.get('kind')!r}")
        npz = folder / "baseline.npz"
        if not npz.exists():
            raise FieldError(str(npz), "(file)", "does not exist", "save the model again")
        with np.load(npz) as z:
            arrays = {k: z[k] for k in z.files}
        return GaussianPixelClassifier.from_arrays(arrays, m["labels"])
    return load_classifier(folder)


__all__ = ["save_baseline", "load_model", "BASELINE_KIND"]
