"""How separable are the four black textiles (linen, wool, silk, acetate)? Same pieces, three views.

One classifier, nothing tuned: nearest class mean by spectral angle (world/spectral_angle.py),
class means fitted on pixels of *training* physical samples, tested on pixels of *test* samples
(split by physical sample, datasets/splits.py). Three inputs for the same pixels:

  (a) noise_free - the scene's reflectance at the pixel centres (world/scenes.py: sample variation,
      weave texture, wrinkles, sheen; no optics, no sensor noise), at the cube's band centres;
  (b) cube       - the corrected cube from the simulated PRISM scan (devices/sim_prism.py ->
      cube/reconstruct.py): optics, illumination, sensor noise, calibration, resampling;
  (c) rgb        - the RGB camera's render of the same scene on the same grid (world/rgb_camera.py).

Pixels: valid cube pixels whose top-most piece is a test/train sample, at least one pixel inside
that piece's visible region (so that a pixel sees one piece only), at most PIXELS_PER_PIECE per
piece (seeded subsample, to bound memory). Discrete scenes, realistic sample variation.

    uv run python -m spectralgrasp.experiments.textile_separability --json out/textile_separability.json
"""

from __future__ import annotations

import argparse
import dataclasses
import time
from pathlib import Path
from typing import Any

import numpy as np

from spectralgrasp.experiments.result import ExperimentResult
from spectralgrasp.util_io import atomic_path, write_json

FIBRES = ("linen", "wool", "silk", "acetate")
DYES = ("black",)
PIXELS_PER_PIECE = 1500
VIEWS = ("noise_free", "cube", "rgb")


@dataclasses.dataclass(frozen=True)
class Setup:
    n_scenes: int
    samples_per_class: tuple[int, int, int]  # train, validation, test physical samples
    quick: bool
    seed: int = 0
    difficulty: str = "realistic"


FULL = Setup(n_scenes=6, samples_per_class=(8, 0, 4), quick=False)
QUICK = Setup(n_scenes=2, samples_per_class=(4, 0, 4), quick=True)


def interior_pixels(
    gt, valid: np.ndarray, rng: np.random.Generator, per_piece: int = PIXELS_PER_PIECE
) -> tuple[np.ndarray, np.ndarray]:
    """(row, col) of the pixels used: inside one piece by >= 1 pixel, valid, at most `per_piece` of
    each piece (a seeded draw, kept in scan order)."""
    from scipy.ndimage import binary_erosion

    rows, cols = [], []
    for i in np.unique(gt.instance_id[gt.instance_id >= 0]):
        m = binary_erosion(gt.instance_id == i, iterations=1) & valid
        r, c = np.nonzero(m)
        if r.size > per_piece:
            keep = np.sort(rng.choice(r.size, per_piece, replace=False))
            r, c = r[keep], c[keep]
        rows.append(r)
        cols.append(c)
    if not rows:
        return np.zeros(0, int), np.zeros(0, int)
    return np.concatenate(rows), np.concatenate(cols)


def collect(setup: Setup) -> dict[str, Any]:
    """Pixels of every view with their class and split, from freshly simulated scenes."""
    from spectralgrasp.datasets.make import generate_scene, plan_dataset

    plan = plan_dataset(
        setup.n_scenes,
        setup.seed,
        layout="discrete",
        difficulty=setup.difficulty,
        fibres=FIBRES,
        dyes=DYES,
        samples_per_class=setup.samples_per_class,
        scene_fractions=(0.5, 0.0, 0.5),
    )
    data: dict[str, list] = {v: [] for v in VIEWS}
    labels, split, scenes = [], [], []
    sample_spectra: dict[str, tuple[int, np.ndarray, str]] = {}
    wl = None
    references = None  # recorded with the first scene, reused after (one session)
    for i in range(setup.n_scenes):
        t0 = time.perf_counter()
        rec, references = generate_scene(plan, i, quick=setup.quick, rgb=True, references=references)
        cube, gt, scene = rec.cube, rec.ground_truth, rec.scene
        wl = cube.wavelength_nm
        r, c = interior_pixels(gt, cube.valid, np.random.default_rng([rec.seed, 3]))
        data["noise_free"].append(scene.reflectance_at(cube.x_mm[c], cube.y_mm[r], wl))
        data["cube"].append(cube.reflectance[r, c].astype(np.float32))
        data["rgb"].append(rec.rgb[r, c].astype(np.float32))
        labels.append(gt.class_id[r, c])
        split.append(np.array([plan.sample_split[gt.instance_sample[k]] for k in gt.instance_id[r, c]]))
        for k, p in enumerate(scene.pieces):
            if p.sample_id not in sample_spectra:
                sample_spectra[p.sample_id] = (p.class_id, scene.surface_spectra(wl)[k], plan.sample_split[p.sample_id])
        scenes.append(
            {
                "id": rec.scene_id,
                "split": rec.split,
                "seed": rec.seed,
                "pixels": int(r.size),
                "seconds": round(time.perf_counter() - t0, 2),
            }
        )
        del rec, cube
    return {
        "views": {v: np.concatenate(data[v]) for v in VIEWS},
        "labels": np.concatenate(labels),
        "split": np.concatenate(split),
        "scenes": scenes,
        "sample_spectra": sample_spectra,
        "wavelength_nm": wl,
        "plan": plan,
    }


def _score(train_x, train_y, test_x, test_y, classes: list[int]) -> dict[str, Any]:
    from spectralgrasp.world.spectral_angle import fit_class_means

    model = fit_class_means(train_x, train_y)
    pred = model.predict(test_x)
    conf = np.zeros((len(classes), len(classes)), dtype=int)
    idx = {c: k for k, c in enumerate(classes)}
    for t, p in zip(test_y, pred):
        conf[idx[int(t)], idx[int(p)]] += 1
    per_class = conf.diagonal() / np.maximum(conf.sum(1), 1)
    return {
        "accuracy": float((pred == test_y).mean()),
        "per_class_accuracy": per_class.tolist(),
        "confusion": conf.tolist(),
        "n_train": int(train_y.size),
        "n_test": int(test_y.size),
    }


def run(json_path: Path, quick: bool = False) -> ExperimentResult:
    """Run the experiment; write the JSON at `json_path` and a PNG beside it; return the JSON."""
    from spectralgrasp.world import materials

    setup = QUICK if quick else FULL
    t0 = time.perf_counter()
    d = collect(setup)
    classes = sorted(materials.material_id(f, "black") for f in FIBRES)
    names = [materials.CLASS_NAMES[c] for c in classes]
    tr, te = d["split"] == "train", d["split"] == "test"
    results = {
        v: _score(d["views"][v][tr], d["labels"][tr], d["views"][v][te], d["labels"][te], classes) for v in VIEWS
    }
    # the same classifier on one texture-free spectrum per physical sample (no pixels at all)
    ss = d["sample_spectra"]
    sx = np.array([s[1] for s in ss.values()])
    sy = np.array([s[0] for s in ss.values()])
    ssplit = np.array([s[2] for s in ss.values()])
    per_sample = _score(
        sx[ssplit == "train"], sy[ssplit == "train"], sx[ssplit == "test"], sy[ssplit == "test"], classes
    )
    json_path = Path(json_path)
    out = {
        "summary": {f"accuracy_{v}": round(results[v]["accuracy"], 4) for v in VIEWS} | {"chance": 1.0 / len(classes)},
        "classes": names,
        "results": results,
        "per_sample_spectra": per_sample,
        "method": "nearest class mean by spectral angle (world/spectral_angle.py), class means from training-sample "
        "pixels, tested on test-sample pixels (split by physical sample); nothing tuned",
        "setup": dataclasses.asdict(setup)
        | {"fibres": FIBRES, "dyes": DYES, "pixels_per_piece": PIXELS_PER_PIECE, "layout": "discrete"},
        "samples": {k: v for k, v in d["plan"].sample_split.items()},
        "scenes": d["scenes"],
        "bands": int(d["wavelength_nm"].size),
        "wavelength_range_nm": [float(d["wavelength_nm"][0]), float(d["wavelength_nm"][-1])],
        "seconds": round(time.perf_counter() - t0, 1),
        "command": f"uv run python -m spectralgrasp.experiments.textile_separability --json {json_path}"
        + (" --quick" if quick else ""),
    }
    write_json(json_path, out)
    _picture(json_path.with_suffix(".png"), out, d)
    return ExperimentResult("textile-separability", out, json_path)


def _picture(path: Path, out: dict[str, Any], d: dict[str, Any]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = [n.split("/")[0] for n in out["classes"]]
    fig, axes = plt.subplots(1, 4, figsize=(15, 3.6), gridspec_kw={"width_ratios": [1.6, 1, 1, 1]})
    ax = axes[0]
    wl = d["wavelength_nm"]
    x = d["views"]["cube"]
    from spectralgrasp.world import materials

    for k, n in enumerate(out["classes"]):
        c = materials.CLASS_NAMES.index(n)
        m = d["labels"] == c
        mu, sd = np.nanmean(x[m], 0), np.nanstd(x[m], 0)
        ax.plot(wl, mu, label=names[k])
        ax.fill_between(wl, mu - sd, mu + sd, alpha=0.2)
    ax.set_xlabel("wavelength (nm)")
    ax.set_ylabel("reflectance (cube)")
    ax.set_title("black textiles: cube pixels, mean ± std")
    ax.legend(fontsize=8)
    for ax, v in zip(axes[1:], VIEWS):
        conf = np.array(out["results"][v]["confusion"], float)
        conf /= np.maximum(conf.sum(1, keepdims=True), 1)
        ax.imshow(conf, vmin=0, vmax=1, cmap="Blues")
        for i in range(len(names)):
            for j in range(len(names)):
                ax.text(
                    j,
                    i,
                    f"{conf[i, j]:.2f}",
                    ha="center",
                    va="center",
                    fontsize=8,
                    color="white" if conf[i, j] > 0.5 else "black",
                )
        ax.set_xticks(range(len(names)), names, fontsize=8, rotation=30)
        ax.set_yticks(range(len(names)), names, fontsize=8)
        ax.set_title(f"{v}: accuracy {out['results'][v]['accuracy']:.3f}", fontsize=10)
        ax.set_xlabel("predicted")
    axes[1].set_ylabel("true")
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=110)
    plt.close(fig)


def main() -> None:  # pragma: no cover - command line
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", type=Path, default=Path("out/textile_separability.json"))
    ap.add_argument("--quick", action="store_true")
    args = ap.parse_args()
    import json

    print(json.dumps(run(args.json, quick=args.quick)["summary"], indent=2))
    print(f"wrote {args.json} and {args.json.with_suffix('.png')}")


if __name__ == "__main__":  # pragma: no cover
    main()
