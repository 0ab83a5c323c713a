"""The data that flows between the perception stages, and from perception to the cell.

Plain frozen dataclasses over numpy arrays, units in the names. Positions are in the cube's
table frame (mm): x along the slit, y along the scan, z up, origin at the nadir point. Image
arrays are indexed [row, col] = [y index, x index] of the cube's grid.

Stages may add fields (with defaults) but not rename these: the cell and the drivers are
written against them.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import numpy as np


@dataclass(frozen=True)
class PixelProbabilities:
    """Per-pixel class probabilities of one cube.

    `probabilities[i, j, k]` is P(class `labels[k]` | spectrum at pixel (i, j)) where `mask[i, j]`;
    NaN elsewhere (background, invalid or outside the requested mask is never a class).
    """

    probabilities: np.ndarray  # float32 (H, W, C)
    mask: np.ndarray  # bool (H, W): the pixels that were classified
    labels: tuple[str, ...]  # class names; channel k is labels[k]
    # Optional, from classifiers with an object-level model (perception/object_model.py): the
    # model that labels a piece from a mean over its pixels, and what it takes the mean of: the
    # pixels' MNF features (float32 (H, W, k), 0 where not classified; input "mnf") or the cube's
    # reflectance itself (the cube's own array, not a copy; input "log_reflectance"). Without them
    # the object stage averages the pixel probabilities.
    features: np.ndarray | None = None
    object_model: object | None = None  # has .input and predict_proba(mean input (k,)) -> (C,)
    spectra: np.ndarray | None = None
    dropped_px: int = 0  # pixels asked for whose probabilities came out NaN or inf: not in `mask`

    def object_input(self) -> np.ndarray | None:
        """The (H, W, k) array the object model averages, or None when there is no object model."""
        if self.object_model is None:
            return None
        return self.spectra if getattr(self.object_model, "input", "mnf") == "log_reflectance" else self.features

    def label_image(self) -> np.ndarray:
        """int16 (H, W): index of the most probable class, -1 where not classified."""
        out = np.full(self.mask.shape, -1, np.int16)
        if self.mask.any():
            out[self.mask] = np.argmax(self.probabilities[self.mask], axis=-1)
        return out


class PixelClassifier(Protocol):
    """Anything that turns a cube (and an optional mask) into pixel probabilities."""

    labels: tuple[str, ...]

    def predict_proba(self, cube, mask: np.ndarray | None = None) -> PixelProbabilities: ...


@dataclass(frozen=True)
class SuctionCandidate:
    """A place to put the cup's centre, on the table plane."""

    xy_mm: tuple[float, float]
    score: float  # higher is better; candidates of one object are sorted by it
    clearance_mm: float  # distance from the centre to the nearest edge of the visible part or a covering piece
    footprint_fits: bool  # the whole cup footprint lies on the visible part


@dataclass(frozen=True)
class DetectedObject:
    """One piece on the table as perception sees it."""

    object_id: int  # the segment id in the instance image
    label: str | None  # material, or None when the object abstains
    confidence: float  # in [0, 1]
    class_scores: dict[str, float]  # aggregated probability per class
    mask: np.ndarray  # bool (H, W): the visible part of the piece
    area_mm2: float  # visible area
    centroid_mm: tuple[float, float]  # of the visible part
    axes_rad: float  # orientation of the major principal axis from +x
    axis_lengths_mm: tuple[float, float]  # major, minor (2 sigma extents)
    bbox_mm: tuple[float, float, float, float]  # x_min, y_min, x_max, y_max
    covered: bool  # something lies on it
    suction: tuple[SuctionCandidate, ...] = ()  # ranked, best first; empty when none fits
    reason: str = ""  # why it abstained or has no suction point
    covered_by: tuple[int, ...] = ()  # object ids of the pieces seen lying on it
    n_pixels: int = 0  # classified pixels its class scores were aggregated over


@dataclass(frozen=True)
class PickDecision:
    """Which piece to pick next and where it goes, or why nothing is picked."""

    object_id: int | None  # None: nothing to pick now
    label: str | None
    bin_name: str | None
    suction_xy_mm: tuple[float, float] | None
    reason: str  # why this piece (or why none)
    skipped: tuple[tuple[int, str], ...] = field(default_factory=tuple)  # (object_id, why) of pieces left
