"""The classification file `classify` writes, and its picture.

probabilities  float32 (H, W, C)  P(class k) where `mask`, NaN elsewhere
label          int16   (H, W)     most probable class, -1 where not classified
mask           bool    (H, W)     the pixels that were classified
x_mm, y_mm     the cube's grid
attrs          format, format_version, labels (JSON), model, runtime, cube
"""

from __future__ import annotations

import json
import os
from typing import Any

import numpy as np

from spectralgrasp.errors import FieldError
from spectralgrasp.perception.types import PixelProbabilities
from spectralgrasp.util_io import atomic_path, open_hdf5

FORMAT_NAME = "spectralgrasp.pixel_probabilities"
FORMAT_VERSION = 1
# Distinct colours for up to 10 classes (tab10); unclassified pixels are black.
PALETTE = np.array(
    [
        [31, 119, 180],
        [255, 127, 14],
        [44, 160, 44],
        [214, 39, 40],
        [148, 103, 189],
        [140, 86, 75],
        [227, 119, 194],
        [127, 127, 127],
        [188, 189, 34],
        [23, 190, 207],
    ],
    np.uint8,
)


def write_probabilities(path: str | os.PathLike, probs: PixelProbabilities, cube: Any, attrs: dict[str, Any]) -> None:
    import h5py

    with atomic_path(path) as tmp:
        with h5py.File(tmp, "w") as h5:
            h5.attrs["format"] = FORMAT_NAME
            h5.attrs["format_version"] = FORMAT_VERSION
            h5.attrs["labels"] = json.dumps(list(probs.labels))
            for k, v in attrs.items():
                h5.attrs[k] = json.dumps(v) if not isinstance(v, str) else v
            h5.create_dataset("probabilities", data=probs.probabilities, chunks=(1,) + probs.probabilities.shape[1:])
            h5.create_dataset("label", data=probs.label_image(), compression="gzip")
            h5.create_dataset("mask", data=probs.mask, compression="gzip")
            if getattr(cube, "x_mm", None) is not None:  # a cube without a metric grid (ENVI, .mat) has none
                h5.create_dataset("x_mm", data=cube.x_mm)
                h5.create_dataset("y_mm", data=cube.y_mm)


def read_probabilities(path: str | os.PathLike) -> PixelProbabilities:
    src = str(path)
    with open_hdf5(src, FieldError, "run `spectralgrasp classify` again") as h5:
        if h5.attrs.get("format") != FORMAT_NAME:
            raise FieldError(src, "format", f"expected {FORMAT_NAME!r}, got {h5.attrs.get('format')!r}")
        for n in ("probabilities", "mask"):
            if n not in h5:
                raise FieldError(src, n, "dataset missing", "run `spectralgrasp classify` again")
        return PixelProbabilities(h5["probabilities"][()], h5["mask"][()], tuple(json.loads(h5.attrs["labels"])))


def label_picture(probs: PixelProbabilities) -> np.ndarray:
    """uint8 (H, W, 3): one colour per class, black where not classified."""
    lab = probs.label_image()
    img = np.zeros(lab.shape + (3,), np.uint8)
    ok = lab >= 0
    img[ok] = PALETTE[lab[ok] % len(PALETTE)]
    return img


__all__ = ["write_probabilities", "read_probabilities", "label_picture", "PALETTE"]
