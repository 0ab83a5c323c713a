"""Simulated textile datasets: scenes -> PRISM scans -> corrected cubes + labels, split by sample.

Folder layout (`make_dataset(out, ...)`):

  out/manifest.json               what is where: scenes, files, sample -> split, classes, seeds,
                                  parameters, software versions (written last: a folder with a
                                  manifest is complete)
  out/README.md                   dataset card (datasets/card.py)
  out/samples.json                every physical sample (fibre, dye, variation, outline, split)
  out/scene_0000/cube.h5          corrected cube (cube/cubefile.py format)
  out/scene_0000/labels.h5        ground truth on the cube's grid (format below)
  out/scene_0000/rgb.png          RGB camera render of the same scene on the same grid
  out/scene_0000/scene.json       the scene: pieces (pose, footprint, fold), config, seed

labels.h5 (`write_labels` / `read_labels`):

  class_id        int16 (H, W)   index into class_names of the top-most piece; -1 = table
  instance_id     int16 (H, W)   top-most piece; -1 = table
  layer_count     int8  (H, W)   pieces stacked at the pixel
  back_side       bool  (H, W)   the top piece shows its back (a folded corner)
  instance_stack  int16 (H, W, K) instances from the top down, -1 padded
  x_mm, y_mm      the grid (the cube's)
  instances/*     one row per instance: instance_id, sample_id, class_id, fibre, dye, split,
                  visible_fraction, visible_area_mm2, full_area_mm2, x_mm, y_mm, z_mm, yaw_rad, layer
  attrs           format, format_version, class_names (JSON), scene_id, scene_split

Splits are by *physical sample*: a pool of samples (`samples_per_class` per split) is drawn once;
every scene belongs to one split and only holds samples of that split, so no pixel (and no patch
around a pixel) of a test sample is in a training scene.
"""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterator, Sequence

import numpy as np

from spectralgrasp.datasets import splits
from spectralgrasp.errors import FieldError
from spectralgrasp.util_io import atomic_path, open_hdf5, write_json
from spectralgrasp.world import materials
from spectralgrasp.world.scenes import (
    PAPER_FIBRES,
    GroundTruth,
    PhysicalSample,
    SceneConfig,
    TextileScene,
    make_samples,
    make_scene,
)

FORMAT_NAME = "spectralgrasp.dataset"
FORMAT_VERSION = 1
LABELS_FORMAT = "spectralgrasp.labels"
LABELS_VERSION = 1
LAYOUT_CHOICES = ("discrete", "cluttered", "mixed")
# assumed: 6 / 2 / 3 physical samples of every class for train / validation / test: enough distinct
# samples that a class mean is not one sample's, and a test set of several unseen samples per class.
SAMPLES_PER_CLASS = (6, 2, 3)
SCENE_FRACTIONS = (0.6, 0.2, 0.2)
RGB_WAVELENGTH_NM = np.arange(380.0, 781.0, 5.0)  # the RGB camera's integration grid (CIE range)
RGB_LAMP_K = 3000.0  # halogen at 3000 K (docs/reference-data.md: 2800-3400 K)


@dataclass
class SceneRecord:
    """One generated scene with everything imaged from it."""

    index: int
    scene_id: str
    split: str
    seed: int
    layout: str
    scene: TextileScene
    cube: Any  # cube.cubefile.Cube
    ground_truth: GroundTruth
    rgb: np.ndarray | None  # uint8 (H, W, 3) on the cube's grid
    scan_metadata: dict[str, Any]


@dataclass
class Labels:
    """A labels.h5 file read back."""

    class_id: np.ndarray
    instance_id: np.ndarray
    layer_count: np.ndarray
    back_side: np.ndarray
    instance_stack: np.ndarray
    x_mm: np.ndarray
    y_mm: np.ndarray
    instances: dict[str, np.ndarray]
    class_names: tuple[str, ...]
    attrs: dict[str, Any]


# --- generation ----------------------------------------------------------------------------------


@dataclass(frozen=True)
class DatasetPlan:
    """Which samples exist, which split each is in, and which scene uses which."""

    samples: dict[str, PhysicalSample]
    sample_split: dict[str, str]
    scene_splits: list[str]
    scene_seeds: list[int]
    scene_layouts: list[str]


def plan_dataset(
    n_scenes: int,
    seed: int,
    layout: str = "mixed",
    difficulty: str = "realistic",
    fibres: Sequence[str] | None = None,
    dyes: Sequence[str] | None = None,
    samples_per_class: Sequence[int] = SAMPLES_PER_CLASS,
    scene_fractions: Sequence[float] = SCENE_FRACTIONS,
    config: SceneConfig | None = None,
) -> DatasetPlan:
    """Draw the sample pool, split it by sample, and give every scene a split, seed and layout."""
    if n_scenes < 1:
        raise FieldError("make_dataset", "n_scenes", f"must be >= 1, got {n_scenes}")
    if layout not in LAYOUT_CHOICES:
        raise FieldError(
            "make_dataset", "layout", f"unknown layout {layout!r}", f"choose one of {list(LAYOUT_CHOICES)}"
        )
    if difficulty not in materials.DIFFICULTY:
        raise FieldError(
            "make_dataset",
            "difficulty",
            f"unknown difficulty {difficulty!r}",
            f"choose one of {sorted(materials.DIFFICULTY)}",
        )
    spc = [int(n) for n in samples_per_class]
    if len(spc) != 3 or min(spc) < 0 or spc[0] < 1:
        raise FieldError(
            "make_dataset",
            "samples_per_class",
            f"expected (train, validation, test) counts, got {spc}",
            "e.g. (6, 2, 3)",
        )
    ss_pool, ss_split, ss_scenes, ss_layout = np.random.SeedSequence(int(seed)).spawn(4)
    pool = make_samples(
        np.random.default_rng(ss_pool), fibres or PAPER_FIBRES, dyes or materials.DYES, sum(spc), difficulty, config
    )
    sample_split = splits.split_samples(
        [s.sample_id for s in pool], [s.class_id for s in pool], spc, seed=int(ss_split.generate_state(1)[0])
    )
    # Scenes: with a single scene there is only training data; otherwise test gets at least one.
    fractions = list(scene_fractions) if n_scenes > 1 else [1.0, 0.0, 0.0]
    if n_scenes == 2:
        fractions = [1.0, 0.0, 1.0]
    scene_splits = splits.split_items(n_scenes, fractions, seed=int(ss_split.generate_state(2)[1]))
    scene_seeds = [int(s) for s in ss_scenes.generate_state(n_scenes, dtype=np.uint32)]
    if layout == "mixed":
        first = int(np.random.default_rng(ss_layout).integers(0, 2))
        layouts = [("discrete", "cluttered")[(i + first) % 2] for i in range(n_scenes)]
    else:
        layouts = [layout] * n_scenes
    return DatasetPlan({s.sample_id: s for s in pool}, sample_split, scene_splits, scene_seeds, layouts)


def scene_samples(plan: DatasetPlan, index: int, config: SceneConfig) -> list[PhysicalSample]:
    """The samples of scene `index`: balanced over classes, each physical sample at most once."""
    split = plan.scene_splits[index]
    layout = plan.scene_layouts[index]
    rng = np.random.default_rng([plan.scene_seeds[index], 1])
    by_class: dict[int, list[PhysicalSample]] = {}
    for sid, s in plan.samples.items():
        if plan.sample_split[sid] == split:
            by_class.setdefault(s.class_id, []).append(s)
    if not by_class:
        raise FieldError(
            "make_dataset",
            "samples_per_class",
            f"no physical samples in split {split!r}",
            "give that split at least one sample per class",
        )
    n = config.n_pieces_discrete if layout == "discrete" else config.n_pieces_cluttered
    n = min(n, sum(len(v) for v in by_class.values()))
    queues = {c: [v[i] for i in rng.permutation(len(v))] for c, v in by_class.items()}
    out: list[PhysicalSample] = []
    classes = sorted(queues)
    while len(out) < n:
        for c in [classes[i] for i in rng.permutation(len(classes))]:
            if queues[c] and len(out) < n:
                out.append(queues[c].pop())
    return out


def render_rgb_on_grid(scene: TextileScene, x_mm: np.ndarray, y_mm: np.ndarray, seed: int) -> np.ndarray:
    """The RGB camera's picture of `scene` on the cube's grid (pixel-registered with the labels).

    An idealised registered camera: halogen light at RGB_LAMP_K, no lens blur; sensor noise from
    world/rgb_camera.py. Rendered in row blocks to bound memory.
    """
    from spectralgrasp.world.rgb_camera import halogen_spectrum, render_rgb

    wl = RGB_WAVELENGTH_NM
    lamp = halogen_spectrum(wl, RGB_LAMP_K)
    rng = np.random.default_rng([int(seed), 2])
    out = np.empty((y_mm.size, x_mm.size, 3), dtype=np.uint8)
    block = max(1, 200_000 // max(x_mm.size, 1))
    for r0 in range(0, y_mm.size, block):
        ys = y_mm[r0 : r0 + block]
        X, Y = np.meshgrid(x_mm, ys)
        refl = scene.reflectance_at(X.ravel(), Y.ravel(), wl).reshape(ys.size, x_mm.size, wl.size)
        out[r0 : r0 + ys.size] = render_rgb(refl, wl, lamp, rng)
    return out


def image_scene(
    scene: TextileScene, seed: int, quick: bool = False, references: Any = None
) -> tuple[Any, dict[str, Any], Any]:
    """Scan `scene` with the simulated PRISM and reconstruct it -> (corrected Cube, scan metadata,
    the references used). Pass the references back in for the next scene: like a real cell, a
    dataset session records dark and white once, not before every scan."""
    from spectralgrasp.cube.reconstruct import reconstruct
    from spectralgrasp.devices.sim_prism import scan_references, simulate_scan

    raw = simulate_scan(scene, seed=seed, quick=quick, references=references)
    cube = reconstruct(raw)
    meta = {
        "n_frames": raw.n_frames,
        "n_bands": raw.n_bands,
        "width_px": raw.width,
        "working_height_mm": raw.geometry.working_height_mm,
        "references_reused": references is not None,
        **{k: v for k, v in raw.metadata.items() if isinstance(v, (int, float, str, bool))},
    }
    return cube, meta, scan_references(raw)


def generate_scene(
    plan: DatasetPlan,
    index: int,
    quick: bool = False,
    rgb: bool = True,
    config: SceneConfig | None = None,
    references: Any = None,
) -> tuple[SceneRecord, Any]:
    """Build scene `index` of the plan, scan it with the simulated PRISM and reconstruct it.

    Returns the record and the references used (to pass to the next scene)."""
    config = config or SceneConfig()
    seed = plan.scene_seeds[index]
    layout = plan.scene_layouts[index]
    scene = make_scene(seed=seed, layout=layout, samples=scene_samples(plan, index, config), config=config)  # type: ignore[arg-type]
    cube, meta, references = image_scene(scene, seed, quick, references)
    gt = scene.ground_truth(cube.x_mm, cube.y_mm)
    picture = render_rgb_on_grid(scene, cube.x_mm, cube.y_mm, seed) if rgb else None
    record = SceneRecord(
        index, f"scene_{index:04d}", plan.scene_splits[index], seed, layout, scene, cube, gt, picture, meta
    )
    return record, references


def iter_scenes(
    plan: DatasetPlan, quick: bool = False, rgb: bool = True, config: SceneConfig | None = None
) -> Iterator[SceneRecord]:
    """Every scene of the plan, one at a time (a full-size cube is ~0.8 GB); the dark and white
    references of the first scan are reused for the rest of the session."""
    references = None
    for i in range(len(plan.scene_seeds)):
        record, references = generate_scene(plan, i, quick=quick, rgb=rgb, config=config, references=references)
        yield record


# --- labels file -------------------------------------------------------------------------------


def write_labels(path: str | os.PathLike, record: SceneRecord, sample_split: dict[str, str]) -> None:
    """Write the scene's ground truth (format: module docstring), atomically."""
    import h5py

    gt, scene = record.ground_truth, record.scene
    with atomic_path(path) as tmp:
        with h5py.File(tmp, "w") as h5:
            h5.attrs["format"] = LABELS_FORMAT
            h5.attrs["format_version"] = LABELS_VERSION
            h5.attrs["class_names"] = json.dumps(list(materials.CLASS_NAMES))
            h5.attrs["scene_id"] = record.scene_id
            h5.attrs["scene_split"] = record.split
            h5.attrs["background_class"] = -1
            for name in ("class_id", "instance_id", "layer_count", "back_side", "instance_stack", "x_mm", "y_mm"):
                arr = getattr(gt, name)
                h5.create_dataset(name, data=arr, compression="gzip" if arr.ndim >= 2 else None)
            g = h5.create_group("instances")
            p = scene.pieces
            cols: dict[str, Any] = {
                "instance_id": np.array([q.instance_id for q in p], dtype=np.int16),
                "class_id": np.array([q.class_id for q in p], dtype=np.int16),
                "visible_fraction": gt.visible_fraction,
                "visible_area_mm2": gt.visible_area_mm2,
                "full_area_mm2": gt.full_area_mm2,
                "x_mm": np.array([q.x_mm for q in p]),
                "y_mm": np.array([q.y_mm for q in p]),
                "z_mm": np.array([q.z_mm for q in p]),
                "yaw_rad": np.array([q.yaw_rad for q in p]),
                "layer": np.array([q.layer for q in p], dtype=np.int16),
            }
            for k, v in cols.items():
                g.create_dataset(k, data=np.asarray(v))
            str_dt = h5py.string_dtype()
            for k, v in (
                ("sample_id", [q.sample_id for q in p]),
                ("fibre", [q.fibre for q in p]),
                ("dye", [q.dye for q in p]),
                ("split", [sample_split[q.sample_id] for q in p]),
            ):
                g.create_dataset(k, data=np.array(v, dtype=object), dtype=str_dt)


def read_labels(path: str | os.PathLike) -> Labels:
    """Read a labels.h5 file; FieldError names a missing or malformed field."""
    src = str(path)
    with open_hdf5(src, FieldError, "regenerate the scene") as h5:
        if h5.attrs.get("format") != LABELS_FORMAT:
            raise FieldError(
                src,
                "format",
                f"expected {LABELS_FORMAT!r}, got {h5.attrs.get('format')!r}",
                "this is not a labels file of a spectralgrasp dataset",
            )
        arrays = {}
        for n in ("class_id", "instance_id", "layer_count", "back_side", "instance_stack", "x_mm", "y_mm"):
            if n not in h5:
                raise FieldError(src, n, "dataset missing", "regenerate the scene")
            arrays[n] = h5[n][()]
        inst = {}
        for k in h5.get("instances", {}):
            v = h5["instances"][k][()]
            if v.dtype.kind in "OS":
                v = np.array([x.decode() if isinstance(x, bytes) else str(x) for x in v], dtype=object)
            inst[k] = v
        attrs = {k: (v.item() if hasattr(v, "item") else v) for k, v in h5.attrs.items()}
    h, w = arrays["class_id"].shape
    for n in ("instance_id", "layer_count", "back_side"):
        if arrays[n].shape != (h, w):
            raise FieldError(src, n, f"shape {arrays[n].shape} differs from class_id's {(h, w)}")
    if arrays["x_mm"].shape != (w,) or arrays["y_mm"].shape != (h,):
        raise FieldError(src, "x_mm/y_mm", "grid axes do not match the label map")
    names = tuple(json.loads(attrs.get("class_names", "[]")))
    return Labels(**arrays, instances=inst, class_names=names, attrs=attrs)


# --- the dataset folder --------------------------------------------------------------------------


def _versions() -> dict[str, str]:
    import importlib.metadata as md

    out = {}
    for pkg in ("spectralgrasp", "numpy", "scipy", "numba", "h5py"):
        try:
            out[pkg] = md.version(pkg)
        except md.PackageNotFoundError:
            out[pkg] = "unknown"
    return out


def _json_ready(obj: Any) -> Any:
    """What the manifest looks like once written and read back (tuples -> lists, numpy -> python)."""
    from spectralgrasp.util_io import _json_default

    return json.loads(json.dumps(obj, default=_json_default))


def _fresh_folder(out: Path) -> tuple[Path, Path | None]:
    """A temporary build folder beside `out`; `out` must be absent, empty or an earlier dataset."""
    out = Path(out)
    if out.exists():
        if not out.is_dir():
            raise FieldError(str(out), "(path)", "exists and is not a folder", "choose another --out")
        if any(out.iterdir()) and not (out / "manifest.json").exists():
            raise FieldError(
                str(out),
                "(path)",
                "exists, is not empty and holds no dataset manifest",
                "choose an empty or new folder",
            )
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".partial", dir=out.parent))
    mask = os.umask(0)
    os.umask(mask)
    os.chmod(tmp, 0o777 & ~mask)  # mkdtemp's folders are private; the dataset should not be
    return tmp, (out if out.exists() else None)


def write_scene(
    folder: Path, rec: SceneRecord, sample_split: dict[str, str], dataset_seed: int, compression: str | None = None
) -> dict[str, Any]:
    """Write one scene's files into `folder` -> its manifest entry (paths relative to the dataset)."""
    from spectralgrasp.cube.cubefile import save_png, write_cube

    folder = Path(folder)
    rec.cube.attrs.update({"scene_id": rec.scene_id, "scene_seed": rec.seed, "dataset_seed": dataset_seed})
    write_cube(folder / "cube.h5", rec.cube, compression=compression)
    write_labels(folder / "labels.h5", rec, sample_split)
    files = {
        "cube": f"{rec.scene_id}/cube.h5",
        "labels": f"{rec.scene_id}/labels.h5",
        "scene": f"{rec.scene_id}/scene.json",
    }
    if rec.rgb is not None:
        save_png(folder / "rgb.png", rec.rgb)
        files["rgb"] = f"{rec.scene_id}/rgb.png"
    write_json(folder / "scene.json", rec.scene.to_dict())
    gt = rec.ground_truth
    return {
        "id": rec.scene_id,
        "index": rec.index,
        "split": rec.split,
        "seed": rec.seed,
        "layout": rec.layout,
        "files": files,
        "sample_ids": [p.sample_id for p in rec.scene.pieces],
        "n_pieces": len(rec.scene.pieces),
        "cube_shape": list(rec.cube.shape),
        "valid_fraction": float(rec.cube.valid.mean()),
        "max_layers": int(gt.layer_count.max()),
        "mean_visible_fraction": float(np.mean(gt.visible_fraction)) if gt.visible_fraction.size else None,
        "scan": rec.scan_metadata,
    }


def dataset_manifest(
    plan: DatasetPlan,
    scenes: list[dict[str, Any]],
    *,
    seed: int,
    layout: str,
    difficulty: str,
    quick: bool,
    samples_per_class: Sequence[int],
    rgb: bool,
    compression: str | None,
    config: SceneConfig,
) -> dict[str, Any]:
    """The manifest of a dataset from its plan and the scene entries of `write_scene`, in scene order."""
    classes_used = sorted({s.class_id for s in plan.samples.values()})
    return _json_ready(
        {
            "format": FORMAT_NAME,
            "format_version": FORMAT_VERSION,
            "n_scenes": len(scenes),
            "seed": seed,
            "layout": layout,
            "difficulty": difficulty,
            "quick": quick,
            "class_names": list(materials.CLASS_NAMES),
            "classes_used": classes_used,
            "background_class": -1,
            "splits": {name: [s["id"] for s in scenes if s["split"] == name] for name in splits.SPLITS},
            "sample_split": plan.sample_split,
            "samples": {
                sid: {"fibre": s.fibre, "dye": s.dye, "class_id": s.class_id, "split": plan.sample_split[sid]}
                for sid, s in plan.samples.items()
            },
            "scenes": scenes,
            "parameters": {
                "scene_config": dataclasses.asdict(config),
                "samples_per_class": {
                    "train": samples_per_class[0],
                    "validation": samples_per_class[1],
                    "test": samples_per_class[2],
                },
                "scene_split_fractions": list(SCENE_FRACTIONS),
                "difficulty": dataclasses.asdict(materials.DIFFICULTY[difficulty]),
                "rgb_camera": {
                    "lamp_k": RGB_LAMP_K,
                    "wavelength_nm": [float(RGB_WAVELENGTH_NM[0]), float(RGB_WAVELENGTH_NM[-1]), 5.0],
                }
                if rgb
                else None,
                "cube_compression": compression,
            },
            "software": _versions(),
        }
    )


def publish_dataset(tmp: Path, out: Path, previous: Path | None, plan: DatasetPlan, manifest: dict[str, Any]) -> None:
    """Write the folder-level files into the build folder `tmp` (the manifest last) and rename it to
    `out`, replacing the `previous` dataset there; the caller removes `tmp` if this raises."""
    from spectralgrasp.datasets.card import dataset_card

    write_json(
        tmp / "samples.json", [dict(s.to_dict(), split=plan.sample_split[sid]) for sid, s in plan.samples.items()]
    )
    with atomic_path(tmp / "README.md") as p:
        p.write_text(dataset_card(manifest))
    write_json(tmp / "manifest.json", manifest)
    if previous is not None:
        trash = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".old", dir=out.parent))
        os.replace(previous, trash / "old")
        os.replace(tmp, out)
        shutil.rmtree(trash, ignore_errors=True)
    else:
        os.replace(tmp, out)


def make_dataset(
    out: Path,
    n_scenes: int,
    seed: int,
    layout: str = "mixed",
    difficulty: str = "realistic",
    quick: bool = False,
    *,
    fibres: Sequence[str] | None = None,
    dyes: Sequence[str] | None = None,
    samples_per_class: Sequence[int] = SAMPLES_PER_CLASS,
    rgb: bool = True,
    compression: str | None = None,
    config: SceneConfig | None = None,
) -> dict[str, Any]:
    """Make a dataset folder (layout: module docstring); returns the manifest.

    The folder is built beside `out` and renamed into place at the end, so `out` is either the
    previous dataset or the complete new one, never half of it.
    """
    config = config or SceneConfig()
    plan = plan_dataset(n_scenes, seed, layout, difficulty, fibres, dyes, samples_per_class, config=config)
    out = Path(out)
    tmp, previous = _fresh_folder(out)
    try:
        scenes = []
        for rec in iter_scenes(plan, quick=quick, rgb=rgb, config=config):
            scenes.append(write_scene(tmp / rec.scene_id, rec, plan.sample_split, seed, compression))
            del rec
        manifest = dataset_manifest(
            plan,
            scenes,
            seed=seed,
            layout=layout,
            difficulty=difficulty,
            quick=quick,
            samples_per_class=samples_per_class,
            rgb=rgb,
            compression=compression,
            config=config,
        )
        publish_dataset(tmp, out, previous, plan, manifest)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return manifest


def read_manifest(path: str | os.PathLike) -> dict[str, Any]:
    """The manifest of a dataset folder (or of manifest.json itself)."""
    p = Path(path)
    if p.is_dir():
        p = p / "manifest.json"
    if not p.exists():
        raise FieldError(str(p), "(file)", "does not exist", "point to a folder made by `spectralgrasp dataset make`")
    try:
        m = json.loads(p.read_text())
    except json.JSONDecodeError as e:
        raise FieldError(str(p), "(file)", f"not valid JSON ({e})") from e
    if m.get("format") != FORMAT_NAME:
        raise FieldError(str(p), "format", f"expected {FORMAT_NAME!r}, got {m.get('format')!r}")
    for k in ("n_scenes", "scenes", "sample_split", "class_names"):
        if k not in m:
            raise FieldError(str(p), k, "missing from the manifest", "regenerate the dataset")
    return m


__all__ = [
    "make_dataset",
    "read_manifest",
    "read_labels",
    "write_labels",
    "plan_dataset",
    "iter_scenes",
    "write_scene",
    "dataset_manifest",
    "publish_dataset",
    "generate_scene",
    "image_scene",
    "render_rgb_on_grid",
    "DatasetPlan",
    "SceneRecord",
    "Labels",
]
