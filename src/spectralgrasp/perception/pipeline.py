"""perceive(): corrected cube -> objects (material, confidence, pose, suction points) -> next pick.

    segment (a few bands)  ->  classify (only the foreground pixels)  ->  objects (aggregate,
    split heaps, pose, covered)  ->  suction candidates  ->  decision

Each stage is timed (`Perception.timings_s`). The classifier is anything with `labels` and
`predict_proba(cube, mask)` (perception.types.PixelClassifier); its MNF (or other) band reduction
is its own business. A cube that does not fit the classifier (other bands, other wavelengths)
is refused before any work, with what to do about it.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from spectralgrasp.errors import FieldError
from spectralgrasp.perception.decide import DecisionConfig, decide
from spectralgrasp.perception.inputs import inspect_reflectance, with_valid
from spectralgrasp.perception.objects import Grid, ObjectConfig, detect_objects, with_suction
from spectralgrasp.perception.segment import Segmenter, SpectralSegmenter
from spectralgrasp.perception.suction import SuctionConfig, cover_window, suction_candidates
from spectralgrasp.perception.types import DetectedObject, PickDecision, PixelClassifier


@dataclass(frozen=True)
class PerceptionConfig:
    objects: ObjectConfig = ObjectConfig()
    suction: SuctionConfig = SuctionConfig()
    decision: DecisionConfig = DecisionConfig()
    # Classify every pixel of the foreground (1) or one in `classify_stride` (a diagonal lattice):
    # an object's label is a mean over thousands of pixels, so a sparser lattice changes it little
    # and divides the classifier's time by the stride.
    classify_stride: int = 1

    def __post_init__(self) -> None:
        if self.classify_stride < 1:
            raise FieldError("PerceptionConfig", "classify_stride", f"must be >= 1, got {self.classify_stride}")


def classify_mask(labels: np.ndarray, stride: int) -> np.ndarray:
    """The pixels handed to the classifier: the foreground, on a diagonal lattice of `stride`."""
    m = labels > 0
    if stride > 1:
        r, c = np.ogrid[: m.shape[0], : m.shape[1]]
        m &= (r + c) % stride == 0
    return m


@dataclass(frozen=True)
class Perception:
    objects: tuple[DetectedObject, ...]
    decision: PickDecision
    labels: np.ndarray  # int32 (H, W) final object ids (after heap splits), 0 = table
    grid: Grid
    timings_s: dict[str, float]
    segmentation_info: dict[str, Any] = field(default_factory=dict)
    class_labels: tuple[str, ...] = ()
    input_checks: dict[str, int] = field(default_factory=dict)  # perception.inputs: what was taken out


def check_cube(cube: Any, classifier: PixelClassifier, source: str = "cube") -> None:
    """Refuse a cube that is not a corrected cube or does not fit the classifier."""
    for name in ("reflectance", "valid", "x_mm", "y_mm", "wavelength_nm"):
        if not hasattr(cube, name):
            raise FieldError(source, name, "missing: not a corrected cube", "reconstruct the scan first")
    r = cube.reflectance
    if getattr(r, "ndim", 0) != 3:
        raise FieldError(source, "reflectance", f"expected (H, W, bands), got shape {getattr(r, 'shape', None)}")
    h, w, b = r.shape
    if cube.valid.shape != (h, w) or len(cube.x_mm) != w or len(cube.y_mm) != h or len(cube.wavelength_nm) != b:
        raise FieldError(source, "valid/x_mm/y_mm/wavelength_nm", "do not match the reflectance's shape")
    if h < 2 or w < 2:
        raise FieldError(source, "reflectance", f"image {h} x {w} is too small to segment")
    if not np.asarray(cube.valid).any():
        raise FieldError(source, "valid", "no valid pixel in the cube", "check the scan and its references")
    wl = getattr(classifier, "wavelength_nm", None)
    if wl is not None:
        wl = np.asarray(wl, np.float64)
        if wl.shape != (b,):
            raise FieldError(
                source,
                "wavelength_nm",
                f"the cube has {b} bands, the classifier expects {wl.size}",
                "use a cube from the camera and band range the model was trained on (reconstruct --bands)",
            )
        off = float(np.max(np.abs(wl - np.asarray(cube.wavelength_nm, np.float64))))
        if off > 1.0:
            raise FieldError(
                source,
                "wavelength_nm",
                f"band centres differ from the classifier's by up to {off:.1f} nm",
                "use a cube from the camera and band range the model was trained on",
            )


def perceive(
    cube: Any,
    classifier: PixelClassifier,
    segmenter: Segmenter | None = None,
    config: PerceptionConfig = PerceptionConfig(),
) -> Perception:
    """Run the whole scene understanding on one corrected cube (module docstring)."""
    check_cube(cube, classifier)
    checked = inspect_reflectance(cube)
    if checked.nonfinite_px:  # those pixels are not part of the scene: out of the valid mask, counted
        cube = with_valid(cube, checked.valid)
    segmenter = segmenter if segmenter is not None else SpectralSegmenter()
    t: dict[str, float] = {}
    t0 = time.perf_counter()
    seg = segmenter.segment(cube)
    t["segment_s"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    probs = classifier.predict_proba(cube, classify_mask(seg.labels, config.classify_stride))
    t["classify_s"] = time.perf_counter() - t0
    if probs.mask.shape != seg.labels.shape:
        raise FieldError(
            "classifier", "predict_proba", f"returned a {probs.mask.shape} mask for a {seg.labels.shape} cube"
        )
    grid = Grid.of(cube)
    t0 = time.perf_counter()
    objs, labels = detect_objects(seg.labels, probs, grid, config.objects)
    t["objects_s"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    with_points = []
    for o in objs:
        cands, why = suction_candidates(o, grid, config.suction, cover_window(labels, o.covered_by))
        with_points.append(with_suction(o, cands, why))
    t["suction_s"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    decision = decide(with_points, config.decision, labels=probs.labels)
    t["decide_s"] = time.perf_counter() - t0
    t["total_s"] = sum(t.values())
    checks = {**checked.to_json(), "nonfinite_probabilities_px": probs.dropped_px}
    return Perception(tuple(with_points), decision, labels, grid, t, dict(seg.info), tuple(probs.labels), checks)


# --- JSON ------------------------------------------------------------------------------------------


def mask_rle(mask: np.ndarray) -> dict[str, Any]:
    """Run-length encoding in row-major order: counts alternate background, foreground, ...,
    starting with background (possibly 0)."""
    flat = np.asarray(mask, bool).ravel()
    change = np.flatnonzero(np.diff(flat.astype(np.int8))) + 1
    edges = np.concatenate([[0], change, [flat.size]])
    counts = np.diff(edges).tolist()
    if flat.size and flat[0]:
        counts = [0] + counts
    return {"size": list(mask.shape), "order": "row-major", "counts": counts}


def rle_to_mask(rle: dict[str, Any]) -> np.ndarray:
    h, w = rle["size"]
    vals = np.zeros(h * w, bool)
    pos, on = 0, False
    for n in rle["counts"]:
        if on:
            vals[pos : pos + n] = True
        pos += n
        on = not on
    return vals.reshape(h, w)


def to_json(p: Perception, source: str = "", with_masks: bool = True) -> dict[str, Any]:
    """The `perceive` command's objects file (documented in docs/perception-scene.md)."""
    objs = []
    for o in p.objects:
        d = {
            "object_id": o.object_id,
            "label": o.label,
            "confidence": round(o.confidence, 4),
            "class_scores": {k: round(v, 4) for k, v in o.class_scores.items()},
            "area_mm2": round(o.area_mm2, 1),
            "centroid_mm": [round(v, 2) for v in o.centroid_mm],
            "axes_rad": round(o.axes_rad, 4),
            "axis_lengths_mm": [round(v, 2) for v in o.axis_lengths_mm],
            "bbox_mm": [round(v, 2) for v in o.bbox_mm],
            "covered": o.covered,
            "covered_by": list(o.covered_by),
            "n_pixels": o.n_pixels,
            "suction": [
                {
                    "xy_mm": [round(v, 2) for v in s.xy_mm],
                    "score": round(s.score, 3),
                    "clearance_mm": round(s.clearance_mm, 2),
                    "footprint_fits": s.footprint_fits,
                }
                for s in o.suction
            ],
            "reason": o.reason,
        }
        if with_masks:
            d["mask_rle"] = mask_rle(o.mask)
        objs.append(d)
    dec = p.decision
    return {
        "format": "spectralgrasp.objects",
        "format_version": 1,
        "source": source,
        "grid": {
            "x0_mm": float(p.grid.x_mm[0]),
            "y0_mm": float(p.grid.y_mm[0]),
            "dx_mm": p.grid.dx_mm,
            "dy_mm": p.grid.dy_mm,
            "width": int(p.grid.x_mm.size),
            "height": int(p.grid.y_mm.size),
        },
        "class_labels": list(p.class_labels),
        "objects": objs,
        "decision": {
            "object_id": dec.object_id,
            "label": dec.label,
            "bin": dec.bin_name,
            "suction_xy_mm": None if dec.suction_xy_mm is None else [round(v, 2) for v in dec.suction_xy_mm],
            "reason": dec.reason,
            "skipped": [{"object_id": i, "why": w} for i, w in dec.skipped],
        },
        "timings_s": {k: round(v, 4) for k, v in p.timings_s.items()},
        "segmentation": {k: v for k, v in p.segmentation_info.items() if isinstance(v, (int, float, str, bool))},
        "input_checks": dict(p.input_checks),
    }


def overlay(p: Perception, background: np.ndarray) -> np.ndarray:
    """uint8 (H, W, 3): segment outlines, label + confidence, suction points, next pick, over
    `background` (the pseudo-RGB)."""
    from PIL import Image, ImageDraw
    from skimage.segmentation import find_boundaries

    img = np.asarray(background, np.uint8).copy()
    if img.ndim == 2:
        img = np.repeat(img[..., None], 3, axis=2)
    b = find_boundaries(p.labels, mode="inner")
    img[b] = (255, 0, 255)
    im = Image.fromarray(img)
    dr = ImageDraw.Draw(im)
    g = p.grid

    def px(xy):
        return ((xy[0] - g.x_mm[0]) / g.dx_mm, (xy[1] - g.y_mm[0]) / g.dy_mm)

    for o in p.objects:
        cx, cy = px(o.centroid_mm)
        text = f"{o.object_id}: {o.label or 'abstain'} {o.confidence:.2f}" + (" (covered)" if o.covered else "")
        # a black outline keeps the yellow text legible on yellow (and white) pieces
        dr.text((cx - 30, cy - 18), text, fill=(255, 255, 0), stroke_width=2, stroke_fill=(0, 0, 0))
        for k, s in enumerate(o.suction):
            u, v = px(s.xy_mm)
            rad = 4 if k == 0 else 2
            dr.ellipse((u - rad, v - rad, u + rad, v + rad), outline=(0, 255, 0) if k == 0 else (0, 160, 0), width=2)
    d = p.decision
    if d.suction_xy_mm is not None:
        u, v = px(d.suction_xy_mm)
        dr.line((u - 10, v, u + 10, v), fill=(255, 0, 0), width=2)
        dr.line((u, v - 10, u, v + 10), fill=(255, 0, 0), width=2)
        dr.text((u + 8, v + 4), f"next -> {d.bin_name}", fill=(255, 64, 64), stroke_width=2, stroke_fill=(0, 0, 0))
    return np.asarray(im)


__all__ = [
    "PerceptionConfig",
    "Perception",
    "perceive",
    "check_cube",
    "classify_mask",
    "to_json",
    "overlay",
    "mask_rle",
    "rle_to_mask",
]
