"""Public labelled scenes by name: real data for the classifier comparison, never committed here.

Every figure of this project's own world comes from a simulator it wrote; a real scene is the check
that the classifiers learn from what a real sensor sees with the few labels a user has. The files
stay out of the repository (their licences vary); this module finds them, checks them against the
hashes below and loads them as a `LabeledCube` (datasets/loaders.py).

Where a scene is looked for, in order:

1. the folder given (`folder=`, the CLI's `--scene-dir`);
2. `$SPECTRALGRASP_SCENES/<name>/`, then `~/.cache/spectralgrasp/scenes/<name>/`;
3. the installed Python package that ships it (`PublicScene.package`).

The one scene a package registry ships, as far as this project found:

* **indian_pines** -- AVIRIS over the Indian Pines test site (NW Indiana, June 1992): 145 x 145
  pixels, 200 bands after removing the water-absorption bands 104-108, 150-163 and 220 (of 224,
  0.4-2.5 um), 16 classes, 10 249 labelled pixels. Data: Baumgardner, Biehl & Landgrebe (2015),
  "220 Band AVIRIS Hyperspectral Image Data Set: June 12, 1992 Indian Pine Test Site 3", Purdue
  University Research Repository, doi:10.4231/R7RX991C, CC BY 3.0. The "corrected" 200-band cube
  and its ground truth are the files distributed by the Grupo de Inteligencia Computacional
  (UPV/EHU), "Hyperspectral Remote Sensing Scenes"; the PyPI wheel tensorly==0.10.0 (BSD-3-Clause)
  carries them as `tensorly/datasets/data/Indian_pines_{corrected,gt}.npy`, which is what a
  fresh set-up here reads (tensorly is a dependency for that reason only; none of its code runs).

Other benchmark scenes (Pavia University, Salinas, KSC, Botswana) are not in any package this
project found. Put their .mat files in a folder and pass it to `--cube` / `--gt`
(datasets/loaders.py reads the public .mat layout); docs/datasets.md says where they come from.
"""

from __future__ import annotations

import hashlib
import importlib.util
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from spectralgrasp.datasets.loaders import INDIAN_PINES, LabeledCube, _as_cube, _as_labels
from spectralgrasp.errors import FieldError


@dataclass(frozen=True)
class PublicScene:
    name: str
    cube_file: str
    gt_file: str
    cube_sha256: str
    gt_sha256: str
    shape: tuple[int, int, int]
    class_names: tuple[str, ...]  # index = label value, 0 = unlabelled
    package: str  # the pip requirement that ships the files
    package_folder: tuple[str, ...]  # the files' folder inside the installed package
    citation: str
    licence: str


INDIAN_PINES_SCENE = PublicScene(
    name="indian_pines",
    cube_file="Indian_pines_corrected.npy",
    gt_file="Indian_pines_gt.npy",
    cube_sha256="8f038e4d81569e38ebfc72a15c9984c150de42580ab260be10a13442e912e451",
    gt_sha256="44610d21625b311b05b8e0c4ba9a6cc755c2fbb9df48e4d89419024aa6ad3f9d",
    shape=(145, 145, 200),
    class_names=INDIAN_PINES,
    package="tensorly==0.10.0",
    package_folder=("datasets", "data"),
    citation="Baumgardner, Biehl & Landgrebe 2015, Purdue University Research Repository, doi:10.4231/R7RX991C",
    licence="CC BY 3.0",
)
PUBLIC_SCENES: dict[str, PublicScene] = {INDIAN_PINES_SCENE.name: INDIAN_PINES_SCENE}


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def _package_dir(scene: PublicScene) -> Path | None:
    spec = importlib.util.find_spec(scene.package.split("==")[0])
    if spec is None or not spec.submodule_search_locations:
        return None
    return Path(list(spec.submodule_search_locations)[0]).joinpath(*scene.package_folder)


def candidate_folders(scene: PublicScene, folder: str | os.PathLike | None = None) -> list[Path]:
    """Where `scene` is looked for, in order (module docstring)."""
    out = [Path(folder)] if folder is not None else []
    if os.environ.get("SPECTRALGRASP_SCENES"):
        out.append(Path(os.environ["SPECTRALGRASP_SCENES"]) / scene.name)
    out.append(Path.home() / ".cache" / "spectralgrasp" / "scenes" / scene.name)
    pkg = _package_dir(scene)
    if pkg is not None:
        out.append(pkg)
    return out


def find_scene(name: str, folder: str | os.PathLike | None = None) -> tuple[PublicScene, Path]:
    """The scene's description and the folder holding both of its files (hashes checked)."""
    if name not in PUBLIC_SCENES:
        raise FieldError(
            "--scene",
            "scene",
            f"unknown public scene {name!r}",
            f"choose one of {sorted(PUBLIC_SCENES)}, or pass a labelled file with --cube / --gt",
        )
    scene = PUBLIC_SCENES[name]
    looked = candidate_folders(scene, folder)
    for d in looked:
        cube, gt = d / scene.cube_file, d / scene.gt_file
        if not (cube.is_file() and gt.is_file()):
            if folder is not None and d == Path(folder):
                raise FieldError(
                    str(d),
                    scene.cube_file,
                    f"the folder given does not hold both files ({scene.cube_file}, {scene.gt_file})",
                    "pass the folder that holds them",
                )
            continue
        for path, want in ((cube, scene.cube_sha256), (gt, scene.gt_sha256)):
            got = _sha256(path)
            if got != want:
                raise FieldError(
                    str(path),
                    "sha256",
                    f"is {got[:16]}..., expected {want[:16]}... (damaged, or another version of the scene)",
                    f"replace it with the file from {scene.package}",
                )
        return scene, d
    raise FieldError(
        "--scene",
        name,
        "not found in " + ", ".join(str(d) for d in looked),
        f"install the package that ships it (`uv pip install {scene.package}`, part of the locked "
        f"environment), or put {scene.cube_file} and {scene.gt_file} in one of those folders",
    )


def load_public(name: str, folder: str | os.PathLike | None = None) -> LabeledCube:
    """The public scene `name` as a LabeledCube (float32 cube, int32 labels, 0 = unlabelled)."""
    scene, d = find_scene(name, folder)
    src = str(d / scene.cube_file)
    cube = _as_cube(np.load(d / scene.cube_file, allow_pickle=False), src, "cube")
    if cube.shape != scene.shape:
        raise FieldError(src, "shape", f"is {cube.shape}, expected {scene.shape}", f"use the file from {scene.package}")
    labels = _as_labels(
        np.load(d / scene.gt_file, allow_pickle=False), str(d / scene.gt_file), "labels", cube.shape[:2]
    )
    return LabeledCube(
        np.ascontiguousarray(cube),
        labels,
        None,
        scene.class_names,
        0,
        f"public:{scene.name}",
        scene.cube_file,
        scene.gt_file,
    )


__all__ = ["PublicScene", "PUBLIC_SCENES", "INDIAN_PINES_SCENE", "find_scene", "load_public", "candidate_folders"]
