"""The dataset card (README.md of a dataset folder): what is simulated, with which parameters, from
which sources, how it is split, and how to regenerate it."""

from __future__ import annotations

from collections import Counter
from typing import Any


def _table(rows: list[tuple[Any, ...]], header: tuple[str, ...]) -> str:
    out = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    out += ["| " + " | ".join(str(c) for c in r) + " |" for r in rows]
    return "\n".join(out)


def dataset_card(manifest: dict[str, Any]) -> str:
    m = manifest
    names = m["class_names"]
    scenes = m["scenes"]
    per_split = Counter(s["split"] for s in scenes)
    samples = m["samples"]
    sample_rows = []
    for cid in m["classes_used"]:
        c = Counter(v["split"] for v in samples.values() if v["class_id"] == cid)
        sample_rows.append((cid, names[cid], c.get("train", 0), c.get("validation", 0), c.get("test", 0)))
    layouts = Counter(s["layout"] for s in scenes)
    p = m["parameters"]
    sc = p["scene_config"]
    diff = p["difficulty"]
    shape = scenes[0]["cube_shape"] if scenes else None
    quick = " --quick" if m.get("quick") else ""
    return f"""# Simulated textile dataset (SpectralGrasp)

{m["n_scenes"]} scenes ({", ".join(f"{v} {k}" for k, v in sorted(layouts.items()))}) of textile pieces on a
table, imaged by the simulated PRISM line-scan imager and reconstructed into corrected reflectance
cubes ({"x".join(map(str, shape)) if shape else "-"} = H x W x bands), with per-pixel ground truth.

Regenerate (the same arrays, given the same software versions):

    spectralgrasp dataset make --out <folder> --scenes {m["n_scenes"]} --seed {m["seed"]} --layout {m["layout"]} --difficulty {m["difficulty"]}{quick}

## What is simulated

* **Materials** (`spectralgrasp.world.materials`): reflectance of fibre x dye from Kubelka-Munk
  absorption/scattering of the fibre (NIR overtone bands after Workman & Weyer 2012, bound water from
  the ASTM D1909 moisture regain, Hale & Querry 1973 / Pope & Fry 1997 water absorption), dye K/S per dye
  class with its NIR transmission edge, Saunderson surface correction, flat gloss (silk sheen), optical
  brighteners on whites and areal soiling with the median ICRAF-ISRIC soil spectrum (earthlib). Every
  physical sample draws its own variation (difficulty `{m["difficulty"]}`: dye load log-std
  {diff["dye_load_log_std"]}, fibre density log-std {diff["fibre_density_log_std"]}, moisture log-std
  {diff["moisture_log_std"]}, soiling probability {diff["soiling_probability"]} up to {diff["soiling_max"]},
  gloss log-std {diff["gloss_log_std"]}, NIR edge std {diff["nir_edge_std_nm"]} nm).
* **Scenes** (`spectralgrasp.world.scenes`): ~{sc["piece_size_mm"]:g} mm pieces with irregular cut edges
  (edge jitter {sc["edge_jitter_mm"]} mm), folded corners (probability {sc["fold_probability"]}; the flap shows the back
  face, {sc["back_dye_load_factor"]} x dye load), weave texture (the fibre's weave contrast, thread pitch
  {sc["weave_pitch_mm"][0]}-{sc["weave_pitch_mm"][1]} mm), wrinkle shading (+-{sc["wrinkle_amplitude"]}) and sheen, on a grey painted
  table (earthlib `ppawof.002-`). Discrete scenes keep >= {sc["min_gap_mm"]} mm between pieces
  ({sc["n_pieces_discrete"]} pieces); cluttered scenes pile {sc["n_pieces_cluttered"]} pieces in {sc["cluster_count"][0]}-{sc["cluster_count"][1]}
  heaps with stacking.
* **Imaging** (`spectralgrasp.devices.sim_prism`): ray-traced PRISM (decagon mirror, line-scan VNIR
  camera), halogen illumination, sensor noise, dark and white references; then
  `spectralgrasp.cube.reconstruct` (calibration, distortion correction onto the metric grid).
* **RGB** (`rgb.png`): an idealised RGB camera registered to the cube grid (halogen
  {p["rgb_camera"]["lamp_k"] if p.get("rgb_camera") else "-"} K, CIE 1931 observer, sRGB, sensor noise), for RGB baselines.

Numbers marked "assumed" in the code are choices with a stated reason, not fits to any result.
Sources of every number: docs/reference-data.md in the SpectralGrasp repository, and the module docstrings.

## Splits: by physical sample

A pool of physical samples is drawn once; every sample belongs to exactly one split, and every scene
belongs to one split and holds only that split's samples. No pixel of a test sample appears in a
training scene (nor in any patch around a training pixel). Scenes per split: train
{per_split.get("train", 0)}, validation {per_split.get("validation", 0)}, test {per_split.get("test", 0)}.

{_table(sample_rows, ("class id", "class", "train samples", "validation samples", "test samples"))}

## Files

* `manifest.json` - scenes, files, `sample_split`, class names, seeds, parameters, software versions.
* `samples.json` - every physical sample: fibre, dye, variation, outline, split.
* `scene_NNNN/cube.h5` - corrected cube: `reflectance` float32 (H, W, bands), `x_mm`, `y_mm`,
  `wavelength_nm`, `valid` (use it: invalid pixels are NaN).
* `scene_NNNN/labels.h5` - `class_id` (index into `class_names`, -1 = table), `instance_id` (top-most
  piece, -1 = table), `layer_count`, `back_side`, `instance_stack` (top down) and the `instances/` table
  (sample id, class, split, visible fraction, pose).
* `scene_NNNN/rgb.png`, `scene_NNNN/scene.json` - RGB render; pieces with pose, footprint and fold.

Read them with `spectralgrasp.datasets.loaders.load_scene(folder)` (cube + labels) or
`spectralgrasp.datasets.make.read_labels` / `spectralgrasp.cube.cubefile.read_cube`.

## Limits

Simulated data: the material model is physically motivated but its band strengths and dye edges are
assumptions (see the code); fabrics are opaque (no transmission to the table), pieces lie flat
(folds are flat flips, no drape), the RGB camera has no optics of its own.

Software: {", ".join(f"{k} {v}" for k, v in m.get("software", {}).items())}.
"""
