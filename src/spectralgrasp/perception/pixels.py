"""Where training pixels come from: labelled images, read in row blocks, with a target per pixel.

A `PixelSource` holds, for each split (train / validation / test), a list of `LabelledImage`s:
the image's shape and wavelengths, a function that reads rows r0:r1 of its spectra (from disk
for a dataset scene, so a dataset larger than memory is never loaded whole), and a small int16
target map:

  >= 0       the pixel's class (index into `PixelSource.labels`)
  UNLABELLED valid pixel of this split with no class (the table, a benchmark's "unlabelled"):
             never counted in an accuracy, but usable by the unsupervised parts of a model
  UNUSED     invalid, or a pixel of another split: never touched

Two kinds of source:

* a dataset folder (`datasets/make.py`): the split is by physical sample, read from the manifest;
  a scene's pixels count only where the top-most piece is a sample of the scene's split. The
  class is the **fibre** (what a recycler sorts by); the dye is a nuisance the model must see
  past. Labels are the fibres present in the data, in `world.materials.FIBRES` order.
* one labelled image (`datasets/loaders.py`: .mat, ENVI, a scene folder) with a split spec:
  `random:F` (fraction F of every class for training), `per-class:N` (N pixels per class) or
  `blocks:PX[:F]` (square blocks of PX pixels, fraction F (default 0.5) of labelled pixels for
  training, test pixels within 2 px of a training block dropped so 5 x 5 patches never reach
  them). Validation is a seeded 20 % of every class's training pixels, so it is distinct from
  both the pixels trained on and the test pixels.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterator

import numpy as np

from spectralgrasp.errors import FieldError

UNLABELLED = -1
UNUSED = -2
VALIDATION_FRACTION = 0.2
BLOCK_TRAIN_FRACTION = 0.5
BLOCK_BUFFER_PX = 2  # the patch models' radius (5 x 5 patches)


@dataclass(frozen=True)
class LabelledImage:
    name: str
    shape: tuple[int, int, int]  # (H, W, bands)
    wavelength_nm: np.ndarray | None
    read_rows: Callable[[int, int], np.ndarray]  # rows r0:r1 -> float32 (r1 - r0, W, bands), NaN = invalid
    targets: np.ndarray  # int16 (H, W), see module docstring
    # Optional: int32 (H, W) physical piece of each labelled pixel (-1 none), for the object-level
    # model (perception/object_model.py); dataset scenes have it, single labelled images do not.
    instances: np.ndarray | None = None
    # Optional: the physical sample of each instance id (index = instance id), so accuracies can be
    # bootstrapped over samples, the independent unit (the pieces of one sample share its material).
    samples: tuple[str, ...] | None = None
    # Optional: bool (H, W) pixels whose spectra a patch model may read as neighbourhood context,
    # whatever their split. A single labelled image is one scene seen whole at inference, so every
    # valid pixel is context (only the labels are split); None: the pixels with a target (not
    # UNUSED), as for dataset scenes, where other splits' pieces stay hidden.
    context: np.ndarray | None = None

    def blocks(self, rows: int = 32) -> Iterator[tuple[int, np.ndarray, np.ndarray]]:
        """(r0, spectra (h, W, B), targets (h, W)) for consecutive row blocks."""
        h = self.shape[0]
        for r0 in range(0, h, rows):
            r1 = min(h, r0 + rows)
            if np.any(self.targets[r0:r1] != UNUSED):
                yield r0, self.read_rows(r0, r1), self.targets[r0:r1]


@dataclass(frozen=True)
class PixelSource:
    labels: tuple[str, ...]
    images: dict[str, list[LabelledImage]]  # split -> images
    description: dict[str, Any] = field(default_factory=dict)  # data, split: for the model card

    @property
    def n_bands(self) -> int:
        return self.images["train"][0].shape[2]

    @property
    def wavelength_nm(self) -> np.ndarray | None:
        return self.images["train"][0].wavelength_nm

    def class_counts(self, split: str) -> np.ndarray:
        counts = np.zeros(len(self.labels), np.int64)
        for im in self.images.get(split, []):
            t = im.targets[im.targets >= 0]
            counts += np.bincount(t, minlength=len(self.labels))
        return counts


# --- a dataset folder ----------------------------------------------------------------------------


def _h5_rows(path: Path) -> Callable[[int, int], np.ndarray]:
    def read(r0: int, r1: int) -> np.ndarray:
        import h5py

        with h5py.File(path, "r") as h5:
            return h5["reflectance"][r0:r1]

    return read


def dataset_source(folder: str | Path, max_scenes: dict[str, int] | None = None) -> PixelSource:
    """The train / validation / test images of a dataset folder, split by physical sample."""
    import h5py

    from spectralgrasp.datasets.make import read_labels, read_manifest
    from spectralgrasp.datasets.splits import sample_pixel_masks
    from spectralgrasp.world import materials

    folder = Path(folder)
    m = read_manifest(folder)
    names = m["class_names"]
    fibres_used = {names[c].split("/")[0] for c in m.get("classes_used", range(len(names)))}
    labels = tuple(f for f in materials.FIBRES if f in fibres_used)
    fibre_of_class = np.array(
        [labels.index(n.split("/")[0]) if n.split("/")[0] in labels else -1 for n in names], dtype=np.int16
    )
    images: dict[str, list[LabelledImage]] = {"train": [], "validation": [], "test": []}
    for s in m["scenes"]:
        split = s["split"]
        if max_scenes and len(images[split]) >= max_scenes.get(split, 10**9):
            continue
        cube_path = folder / s["files"]["cube"]
        lab = read_labels(folder / s["files"]["labels"])
        with h5py.File(cube_path, "r") as h5:
            if "reflectance" not in h5 or "valid" not in h5:
                raise FieldError(str(cube_path), "reflectance", "dataset missing", "regenerate the dataset")
            shape = tuple(int(v) for v in h5["reflectance"].shape)
            valid = h5["valid"][()]
            wl = h5["wavelength_nm"][()]
        if lab.class_id.shape != valid.shape:
            raise FieldError(
                str(folder / s["files"]["labels"]),
                "class_id",
                f"shape {lab.class_id.shape} differs from the cube's {valid.shape}",
                "regenerate the scene",
            )
        in_split = sample_pixel_masks(lab.instance_id, list(lab.instances["sample_id"]), m["sample_split"])[split]
        cls = lab.class_id.astype(np.int64)
        targets = np.full(valid.shape, UNUSED, np.int16)
        targets[valid & (cls < 0)] = UNLABELLED
        piece = valid & (cls >= 0) & in_split
        targets[piece] = fibre_of_class[cls[piece]]
        instances = np.where(targets >= 0, lab.instance_id, -1).astype(np.int32)
        images[split].append(
            LabelledImage(
                s["id"],
                shape,
                wl,
                _h5_rows(cube_path),
                targets,
                instances,
                tuple(str(x) for x in lab.instances["sample_id"]),
            )
        )
    if not images["train"]:
        raise FieldError(str(folder), "splits", "the dataset has no training scene", "make it with more scenes")
    desc = {
        "data": {
            "kind": "dataset",
            "path": str(folder),
            "seed": m.get("seed"),
            "n_scenes": m["n_scenes"],
            "layout": m.get("layout"),
            "quick": m.get("quick"),
            "scenes": {k: [im.name for im in v] for k, v in images.items()},
            "cube_shape": list(images["train"][0].shape),
        },
        "split": {
            "kind": "by physical sample (dataset manifest)",
            "validation": "validation scenes",
            "samples_per_split": m.get("parameters", {}).get("samples_per_class"),
        },
        "label": "fibre (dye is a nuisance)",
    }
    return PixelSource(labels, images, desc)


# --- one labelled image (benchmark files) --------------------------------------------------------


def parse_split(spec: str) -> tuple[str, float, float]:
    """'random:0.1' | 'per-class:N' | 'blocks:PX[:F]' -> (kind, value, fraction)."""
    parts = spec.split(":")
    try:
        if parts[0] == "random" and len(parts) == 2:
            return "random", float(parts[1]), float(parts[1])
        if parts[0] == "per-class" and len(parts) == 2:
            return "per-class", float(int(parts[1])), 0.0
        if parts[0] == "blocks" and len(parts) in (2, 3):
            return "blocks", float(int(parts[1])), float(parts[2]) if len(parts) == 3 else BLOCK_TRAIN_FRACTION
    except ValueError:
        pass
    raise FieldError("--split", "split", f"cannot read {spec!r}", "use random:0.1, per-class:N or blocks:PX[:F]")


def labelled_image_source(lc: Any, split: str = "random:0.1", seed: int = 0) -> PixelSource:
    """Train / validation / test of one `datasets.loaders.LabeledCube` by a split spec."""
    from spectralgrasp.datasets import splits

    kind, value, frac = parse_split(split)
    y = np.asarray(lc.labels)
    bg = lc.background
    if kind == "random":
        parts = splits.stratified_fraction(y, value, seed=seed, background=bg)
    elif kind == "per-class":
        parts = splits.fixed_per_class(y, int(value), seed=seed, background=bg)
    else:
        parts = splits.spatial_blocks(y, int(value), frac, seed=seed, background=bg, buffer_px=BLOCK_BUFFER_PX)
    # validation: a seeded fraction of every class's training pixels
    train_labels = np.where(parts["train"], y, -1)
    v = splits.stratified_fraction(train_labels, VALIDATION_FRACTION, seed=seed + 1, background=None)
    val_mask, train_mask = v["train"], parts["train"] & ~v["train"]
    ok = np.isfinite(np.asarray(lc.cube)).all(axis=2)
    values = sorted(int(c) for c in np.unique(y[parts["train"] | parts["test"]]))
    names = tuple(lc.class_names[c] if lc.class_names and c < len(lc.class_names) else str(c) for c in values)
    lut = {c: i for i, c in enumerate(values)}
    index = np.full(y.shape, UNUSED, np.int16)
    for c, i in lut.items():
        index[y == c] = i
    labelled = np.zeros(y.shape, bool)
    for c in values:
        labelled |= y == c
    cube = np.asarray(lc.cube, dtype=np.float32)

    def targets(mask: np.ndarray, unlabelled: bool) -> np.ndarray:
        t = np.full(y.shape, UNUSED, np.int16)
        if unlabelled:  # pixels no split holds: usable without their label by the training split only
            t[ok & ~labelled] = UNLABELLED
        t[mask & ok] = index[mask & ok]
        return t

    read = lambda r0, r1: cube[r0:r1]  # noqa: E731
    wl = lc.wavelength_nm
    name = Path(lc.source).name or "image"
    images = {
        "train": [LabelledImage(name, cube.shape, wl, read, targets(train_mask, True), context=ok)],
        "validation": [LabelledImage(name, cube.shape, wl, read, targets(val_mask, False), context=ok)],
        "test": [LabelledImage(name, cube.shape, wl, read, targets(parts["test"], False), context=ok)],
    }
    desc = {
        "data": {"kind": "labelled image", "path": lc.source, "cube_shape": list(cube.shape)},
        "split": {
            "kind": split,
            "seed": seed,
            "validation": f"{VALIDATION_FRACTION:g} of each class's training pixels",
            "pixels": {k: int(np.sum(im[0].targets >= 0)) for k, im in images.items()},
        },
        "label": "the file's class map",
    }
    return PixelSource(names, images, desc)


def open_source(
    path: str | Path,
    split: str | None = None,
    seed: int = 0,
    labels: str | Path | None = None,
    max_scenes: dict[str, int] | None = None,
) -> PixelSource:
    """A dataset folder (has manifest.json) or a labelled file / scene folder with a --split."""
    p = Path(path)
    if p.is_dir() and (p / "manifest.json").exists():
        return dataset_source(p, max_scenes)
    from spectralgrasp.datasets.loaders import load_labeled

    return labelled_image_source(load_labeled(p, labels), split or "random:0.1", seed)


__all__ = [
    "LabelledImage",
    "PixelSource",
    "UNLABELLED",
    "UNUSED",
    "dataset_source",
    "labelled_image_source",
    "open_source",
    "parse_split",
]
