"""Train / validation / test splits: by physical sample, and the usual ones for benchmark files.

All functions are pure and seeded: the same inputs and seed give the same split.

* `split_samples` - the split this project uses for its own data: whole *physical samples* go to
  one split (stratified by class), so no pixel of a test sample is ever seen in training (docs/reference-data.md,
  experiment 3; the public release validated on its training set).
* `sample_pixel_masks` - turns such a split into per-pixel masks of one scene.
* For benchmark files (Indian Pines, Pavia, Salinas...) that are one image with a label map:
  `stratified_fraction` (a random fraction of every class), `fixed_per_class` (N pixels per class)
  and `spatial_blocks` (whole square blocks, optionally with a buffer, so that patch-based models
  cannot see test pixels in their training patches). Each returns {"train": mask, "test": mask}
  over the labelled pixels; `background` (default 0, the benchmark files' "unlabelled") and
  negative labels are in neither.
"""

from __future__ import annotations

import math
from typing import Callable, Hashable, Sequence

import numpy as np

from spectralgrasp.errors import FieldError

SPLITS = ("train", "validation", "test")


def _check_fractions(fractions: Sequence[float], n: int, source: str) -> np.ndarray:
    f = np.asarray(fractions, dtype=np.float64)
    if f.shape != (n,) or np.any(f < 0) or not np.isfinite(f).all() or f.sum() <= 0:
        raise FieldError(
            source,
            "fractions",
            f"expected {n} non-negative fractions, got {list(fractions)}",
            "e.g. (0.6, 0.2, 0.2) for train, validation, test",
        )
    return f / f.sum()


def _allocate(n: int, fractions: np.ndarray) -> np.ndarray:
    """Integer counts summing to n, largest remainder; every split with a positive fraction gets
    at least one item while there are enough items (train first, then test, then validation)."""
    raw = fractions * n
    counts = np.floor(raw).astype(int)
    for i in np.argsort(-(raw - counts), kind="stable")[: n - counts.sum()]:
        counts[i] += 1
    # Guarantee presence in the priority order train, test, validation while n allows: take from a
    # split holding several items, else from a lower-priority split holding one.
    priority = [0, len(fractions) - 1] + list(range(1, len(fractions) - 1))
    for rank, i in enumerate(priority):
        if fractions[i] > 0 and counts[i] == 0:
            rich = [j for j in range(len(counts)) if counts[j] > 1]
            poor = [j for j in priority[rank + 1 :] if counts[j] == 1]
            if rich:
                counts[max(rich, key=lambda j: counts[j])] -= 1
            elif poor:
                counts[poor[-1]] -= 1
            else:
                continue
            counts[i] += 1
    return counts


def split_samples(
    sample_ids: Sequence[str],
    class_ids: Sequence[Hashable],
    fractions: Sequence[float] = (0.6, 0.2, 0.2),
    seed: int = 0,
    names: Sequence[str] = SPLITS,
) -> dict[str, str]:
    """Assign whole physical samples to splits, stratified by class -> {sample_id: split name}.

    Within each class the samples are shuffled (seeded) and cut by `fractions` (largest remainder;
    every split gets a sample of the class as long as the class has enough samples).
    """
    ids = list(sample_ids)
    classes = list(class_ids)
    if len(ids) != len(classes):
        raise FieldError(
            "split_samples", "class_ids", f"{len(classes)} classes for {len(ids)} samples", "give one class per sample"
        )
    if len(set(ids)) != len(ids):
        raise FieldError("split_samples", "sample_ids", "sample ids are not unique", "give each physical sample one id")
    f = _check_fractions(fractions, len(names), "split_samples")
    rng = np.random.default_rng(seed)
    out: dict[str, str] = {}
    for c in sorted(set(classes), key=str):
        members = [s for s, k in zip(ids, classes) if k == c]
        members = [members[i] for i in rng.permutation(len(members))]
        counts = _allocate(len(members), f)
        start = 0
        for name, n in zip(names, counts):
            for s in members[start : start + n]:
                out[s] = name
            start += n
    return {s: out[s] for s in ids}


def split_items(
    n: int, fractions: Sequence[float] = (0.6, 0.2, 0.2), seed: int = 0, names: Sequence[str] = SPLITS
) -> list[str]:
    """Split n items (e.g. scenes) into named parts by fractions, seeded -> name per item."""
    f = _check_fractions(fractions, len(names), "split_items")
    counts = _allocate(n, f)
    labels = np.repeat(np.arange(len(names)), counts)
    return [names[i] for i in labels[np.random.default_rng(seed).permutation(n)]]


def sample_pixel_masks(
    instance_id: np.ndarray, instance_sample: Sequence[str], sample_split: dict[str, str], names: Sequence[str] = SPLITS
) -> dict[str, np.ndarray]:
    """Per-pixel masks of one scene: pixels whose top-most piece is a sample of each split."""
    inst = np.asarray(instance_id)
    split_of_instance = np.array([sample_split.get(s, "") for s in instance_sample] + [""], dtype=object)
    missing = [s for s in instance_sample if s not in sample_split]
    if missing:
        raise FieldError(
            "sample_pixel_masks",
            "sample_split",
            f"no split for samples {missing[:5]}",
            "split every physical sample of the scene",
        )
    lookup = split_of_instance[np.where(inst >= 0, inst, len(instance_sample))]
    return {name: lookup == name for name in names}


# --- splits of one labelled image (benchmark files) -------------------------------------------------


def _labelled(labels: np.ndarray, background: int | None) -> np.ndarray:
    y = np.asarray(labels)
    if not np.issubdtype(y.dtype, np.integer):
        raise FieldError("split", "labels", f"expected an integer label map, got {y.dtype}")
    ok = y >= 0
    if background is not None:
        ok &= y != background
    return ok


def _draw_per_class(
    labels: np.ndarray, background: int | None, seed: int, n_train: Callable[[int], int]
) -> dict[str, np.ndarray]:
    """Random training pixels per class, `n_train(class size)` of them; the rest is test."""
    y = np.asarray(labels)
    ok = _labelled(y, background)
    rng = np.random.default_rng(seed)
    train = np.zeros(y.size, dtype=bool)
    flat_y, flat_ok = y.ravel(), ok.ravel()
    for c in np.unique(flat_y[flat_ok]):
        idx = np.flatnonzero(flat_ok & (flat_y == c))
        train[rng.choice(idx, size=min(n_train(idx.size), idx.size), replace=False)] = True
    train = train.reshape(y.shape)
    return {"train": train, "test": ok & ~train}


def stratified_fraction(
    labels: np.ndarray, train_fraction: float, seed: int = 0, background: int | None = 0
) -> dict[str, np.ndarray]:
    """A random `train_fraction` of every class's pixels for training (at least one), the rest test."""
    if not 0.0 < train_fraction < 1.0:
        raise FieldError("stratified_fraction", "train_fraction", f"must be in (0, 1), got {train_fraction}")
    return _draw_per_class(labels, background, seed, lambda n: max(1, int(round(train_fraction * n))))


def fixed_per_class(
    labels: np.ndarray, n_per_class: int, seed: int = 0, background: int | None = 0
) -> dict[str, np.ndarray]:
    """`n_per_class` random training pixels per class; a class with fewer than 2 n gives half of
    its pixels (rounded up), so that every class keeps test pixels. The rest is test."""
    if n_per_class < 1:
        raise FieldError("fixed_per_class", "n_per_class", f"must be >= 1, got {n_per_class}")
    return _draw_per_class(
        labels, background, seed, lambda n: n_per_class if n >= 2 * n_per_class else math.ceil(n / 2)
    )


def spatial_blocks(
    labels: np.ndarray,
    block_px: int,
    train_fraction: float,
    seed: int = 0,
    background: int | None = 0,
    buffer_px: int = 0,
) -> dict[str, np.ndarray]:
    """Spatially disjoint split: the image is cut into block_px x block_px tiles; tiles are taken
    for training in a seeded random order until `train_fraction` of the labelled pixels is reached;
    the other tiles are test. Test pixels within `buffer_px` (Chebyshev distance) of a training
    tile are dropped, so that a patch of radius <= buffer_px around a training pixel never
    contains a test pixel."""
    if block_px < 1:
        raise FieldError("spatial_blocks", "block_px", f"must be >= 1, got {block_px}")
    if not 0.0 < train_fraction < 1.0:
        raise FieldError("spatial_blocks", "train_fraction", f"must be in (0, 1), got {train_fraction}")
    if buffer_px < 0:
        raise FieldError("spatial_blocks", "buffer_px", f"must be >= 0, got {buffer_px}")
    y = np.asarray(labels)
    if y.ndim != 2:
        raise FieldError("spatial_blocks", "labels", f"expected a 2-D label map, got shape {y.shape}")
    ok = _labelled(y, background)
    h, w = y.shape
    by, bx = -(-h // block_px), -(-w // block_px)
    block_of = (np.arange(h)[:, None] // block_px) * bx + (np.arange(w)[None, :] // block_px)
    per_block = np.bincount(block_of[ok], minlength=by * bx)
    order = np.random.default_rng(seed).permutation(by * bx)
    order = order[per_block[order] > 0]
    target = train_fraction * ok.sum()
    cum = np.cumsum(per_block[order])
    n_train = int(np.searchsorted(cum, target) + 1) if order.size else 0
    n_train = min(max(n_train, 1), max(order.size - 1, 1)) if order.size > 1 else order.size
    train_blocks = np.zeros(by * bx, dtype=bool)
    train_blocks[order[:n_train]] = True
    train = ok & train_blocks[block_of]
    test = ok & ~train_blocks[block_of]
    if buffer_px > 0 and train.any():
        from scipy.ndimage import maximum_filter

        near = maximum_filter(train_blocks[block_of].astype(np.uint8), size=2 * buffer_px + 1) > 0
        test &= ~near
    return {"train": train, "test": test}


__all__ = [
    "SPLITS",
    "split_samples",
    "split_items",
    "sample_pixel_masks",
    "stratified_fraction",
    "fixed_per_class",
    "spatial_blocks",
]
