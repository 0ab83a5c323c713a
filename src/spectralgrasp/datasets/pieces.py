"""Piece sets: one mean reflectance spectrum per textile piece, the training data of the object model.

A piece-level model (perception/object_model.py) needs many *physical samples*, not many pixels:
a 50 mm piece gives ~6000 pixels whose mean is nearly noise-free, so what limits it is how many
different pieces of a kind it has seen. A piece costs a few seconds to simulate and 2 KB to keep
(its mean spectrum), so piece sets are made without storing any cube: each scene is scanned,
reconstructed, measured and dropped.

Two sources, one format:

* `simulate_pieces`: new physical samples drawn from `seed` (all given fibres x dyes, in turn),
  16 to a scene (discrete, cluttered or alternating), scanned with the simulated PRISM exactly as a dataset scene is
  (datasets.make.image_scene);
* `dataset_pieces`: the labelled pieces of one split of a dataset folder (real or simulated
  cubes with labels.h5), e.g. its training split.

File (`write_pieces` / `read_pieces`, .npz, written atomically):

  format            "spectralgrasp.pieces"
  mean_reflectance  float64 (n, B)  over the piece's interior (visible mask minus a 2-pixel rim,
                                    as the object stage aggregates: datasets.interiors)
  n_px              int64 (n,)      interior pixels used
  fibre, dye        str (n,)
  sample_id         str (n,)
  wavelength_nm     float64 (B,)
  source            str             how the set was made (command, seed)

Seeds: simulated samples come from [seed, 0x9E1C, scene]; no experiment draws from that stream
(the sorting trials use [seed, trial, 0x5017], datasets their own SeedSequence), and the sample
ids carry the prefix P<seed>-<scene>-, so a set never shares a sample with an experiment.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from spectralgrasp.datasets.interiors import MIN_INTERIOR_PX, interior_means
from spectralgrasp.errors import FieldError

FORMAT_NAME = "spectralgrasp.pieces"
PIECES_PER_SCENE = 16  # the recognition experiment's discrete scenes (world.scenes.SceneConfig)
_STREAM = 0x9E1C


@dataclass(frozen=True)
class PieceSet:
    mean_reflectance: np.ndarray  # (n, B) float64
    n_px: np.ndarray  # (n,) int64
    fibre: np.ndarray  # (n,) str
    dye: np.ndarray  # (n,) str
    sample_id: np.ndarray  # (n,) str
    wavelength_nm: np.ndarray  # (B,)
    source: str = ""

    def __len__(self) -> int:
        return int(self.n_px.size)

    def select(self, keep: np.ndarray) -> "PieceSet":
        k = np.asarray(keep)
        return PieceSet(
            self.mean_reflectance[k],
            self.n_px[k],
            self.fibre[k],
            self.dye[k],
            self.sample_id[k],
            self.wavelength_nm,
            self.source,
        )


def _concat(parts: list[dict], wavelength_nm: np.ndarray, source: str) -> PieceSet:
    b = np.asarray(wavelength_nm).size
    if not parts:
        return PieceSet(
            np.zeros((0, b)),
            np.zeros(0, np.int64),
            np.array([], str),
            np.array([], str),
            np.array([], str),
            np.asarray(wavelength_nm, np.float64),
            source,
        )
    cat = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
    return PieceSet(
        cat["mean_reflectance"],
        cat["n_px"],
        cat["fibre"].astype(str),
        cat["dye"].astype(str),
        cat["sample_id"].astype(str),
        np.asarray(wavelength_nm, np.float64),
        source,
    )


def measure_pieces(
    reflectance: np.ndarray,
    valid: np.ndarray,
    instance_id: np.ndarray,
    fibre: Sequence[str],
    dye: Sequence[str],
    sample_id: Sequence[str],
    min_px: int | None = None,
) -> dict:
    """The rows of one labelled image: `instance_id` (H, W) indexes `fibre`, `dye`, `sample_id`;
    pieces with fewer than `min_px` interior pixels (default: the object model's) are left out."""
    inst = np.where(np.asarray(valid, bool), instance_id, -1)
    means, ids, n = interior_means(reflectance, inst, MIN_INTERIOR_PX if min_px is None else min_px)
    pick = lambda v: np.array([str(v[i]) for i in ids], dtype=str)  # noqa: E731
    return {"mean_reflectance": means, "n_px": n, "fibre": pick(fibre), "dye": pick(dye), "sample_id": pick(sample_id)}


LAYOUTS = ("discrete", "cluttered", "mixed")


def simulate_pieces(
    n_scenes: int,
    seed: int,
    fibres: Sequence[str] | None = None,
    dyes: Sequence[str] | None = None,
    progress: Callable[[str], None] | None = None,
    layout: str = "discrete",
) -> PieceSet:
    """Pieces of new physical samples in `n_scenes` simulated scenes (module docstring); `layout`
    "mixed" alternates discrete and cluttered scenes (in a heap a piece's visible part is smaller
    and its rim borders other cloth: the object model should see such pieces too)."""
    from spectralgrasp.datasets.make import image_scene
    from spectralgrasp.world.materials import DYES
    from spectralgrasp.world.scenes import PAPER_FIBRES, make_samples, make_scene

    fibres, dyes = tuple(fibres or PAPER_FIBRES), tuple(dyes or DYES)
    if n_scenes < 1:
        raise FieldError("pieces", "n_scenes", f"must be >= 1, got {n_scenes}")
    if layout not in LAYOUTS:
        raise FieldError("pieces", "layout", f"unknown layout {layout!r}", f"choose one of {list(LAYOUTS)}")
    per = max(1, PIECES_PER_SCENE // (len(fibres) * len(dyes)))
    parts, refs, wl = [], None, None
    for k in range(n_scenes):
        samples = make_samples(np.random.default_rng([seed, _STREAM, k]), fibres, dyes, per, prefix=f"P{seed}-{k}-")
        kind = layout if layout != "mixed" else ("discrete", "cluttered")[k % 2]
        scene = make_scene(seed=seed * 100_003 + k, layout=kind, samples=samples)
        cube, _, refs = image_scene(scene, seed * 100_003 + k, references=refs)
        gt = scene.ground_truth(cube.x_mm, cube.y_mm)
        ok = np.asarray(cube.valid) & np.isfinite(cube.reflectance).all(-1)
        pieces = scene.pieces
        parts.append(
            measure_pieces(
                cube.reflectance,
                ok,
                gt.instance_id,
                [p.fibre for p in pieces],
                [p.dye for p in pieces],
                [p.sample_id for p in pieces],
            )
        )
        wl = np.asarray(cube.wavelength_nm)
        if progress:
            progress(f"scene {k + 1}/{n_scenes}: {len(parts[-1]['n_px'])} pieces")
    return _concat(
        parts, wl, f"simulated: {n_scenes} {layout} scenes, seed {seed}, fibres {list(fibres)}, dyes {list(dyes)}"
    )


def dataset_pieces(
    path: str | os.PathLike,
    split: str = "train",
    progress: Callable[[str], None] | None = None,
    min_px: int | None = None,
) -> PieceSet:
    """The labelled pieces of the `split` scenes of a dataset folder (datasets/make.py layout)."""
    from spectralgrasp.cube.cubefile import read_cube
    from spectralgrasp.datasets.make import read_labels, read_manifest

    ds = Path(path)
    m = read_manifest(ds)
    scenes = [s for s in m["scenes"] if s["split"] == split]
    if not scenes:
        raise FieldError(str(ds / "manifest.json"), "scenes", f"no {split!r} scene", "choose a split the dataset has")
    parts, wl = [], None
    for i, s in enumerate(scenes):
        cube = read_cube(ds / s["files"]["cube"])
        lab = read_labels(ds / s["files"]["labels"])
        inst = lab.instances
        for key in ("instance_id", "fibre", "dye", "sample_id"):
            if key not in inst:
                raise FieldError(
                    str(ds / s["files"]["labels"]), f"instances/{key}", "missing", "regenerate the dataset"
                )
        n = int(np.max(inst["instance_id"])) + 1 if len(inst["instance_id"]) else 0
        table = {k: [""] * n for k in ("fibre", "dye", "sample_id")}
        for r, iid in enumerate(inst["instance_id"]):
            for k in table:
                table[k][int(iid)] = str(inst[k][r])
        ok = np.asarray(cube.valid) & np.isfinite(cube.reflectance).all(-1)
        parts.append(
            measure_pieces(
                cube.reflectance, ok, lab.instance_id, table["fibre"], table["dye"], table["sample_id"], min_px
            )
        )
        wl = np.asarray(cube.wavelength_nm)
        if progress:
            progress(f"{split} scene {i + 1}/{len(scenes)}: {len(parts[-1]['n_px'])} pieces")
    return _concat(parts, wl, f"dataset {ds} ({split} split, {len(scenes)} scenes)")


def write_pieces(path: str | os.PathLike, pieces: PieceSet) -> None:
    from spectralgrasp.util_io import atomic_path

    with atomic_path(path) as tmp, open(tmp, "wb") as fh:
        np.savez(
            fh,
            format=np.array(FORMAT_NAME),
            mean_reflectance=pieces.mean_reflectance,
            n_px=pieces.n_px,
            fibre=pieces.fibre.astype(str),
            dye=pieces.dye.astype(str),
            sample_id=pieces.sample_id.astype(str),
            wavelength_nm=pieces.wavelength_nm,
            source=np.array(pieces.source),
        )


def read_pieces(path: str | os.PathLike) -> PieceSet:
    src = str(path)
    try:
        z = np.load(src, allow_pickle=False)
    except (OSError, ValueError) as e:
        raise FieldError(
            src, "(file)", f"cannot be read as .npz ({e})", "make it with `spectralgrasp dataset pieces`"
        ) from e
    with z:
        if "format" not in z.files or str(z["format"]) != FORMAT_NAME:
            raise FieldError(src, "format", f"expected {FORMAT_NAME!r}", "make it with `spectralgrasp dataset pieces`")
        for k in ("mean_reflectance", "n_px", "fibre", "dye", "sample_id", "wavelength_nm"):
            if k not in z.files:
                raise FieldError(src, k, "missing", "make it again with `spectralgrasp dataset pieces`")
        p = PieceSet(
            np.asarray(z["mean_reflectance"], np.float64),
            np.asarray(z["n_px"], np.int64),
            z["fibre"].astype(str),
            z["dye"].astype(str),
            z["sample_id"].astype(str),
            np.asarray(z["wavelength_nm"], np.float64),
            str(z["source"]) if "source" in z.files else "",
        )
    n = p.n_px.size
    if p.mean_reflectance.shape != (n, p.wavelength_nm.size) or any(
        a.shape != (n,) for a in (p.fibre, p.dye, p.sample_id)
    ):
        raise FieldError(
            src,
            "mean_reflectance",
            f"shape {p.mean_reflectance.shape} does not fit {n} pieces of {p.wavelength_nm.size} bands",
            "make it again with `spectralgrasp dataset pieces`",
        )
    if not np.all(np.isfinite(p.mean_reflectance)):
        raise FieldError(
            src, "mean_reflectance", "holds NaN or inf", "make it again with `spectralgrasp dataset pieces`"
        )
    return p


__all__ = ["PieceSet", "simulate_pieces", "dataset_pieces", "measure_pieces", "write_pieces", "read_pieces"]
