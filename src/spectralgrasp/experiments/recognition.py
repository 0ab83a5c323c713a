"""Experiment 3, textile recognition: pixels, objects, segments and suction points, HSI beside RGB.

Data: simulated scenes (world/scenes.py) imaged by the simulated PRISM (devices/sim_prism.py ->
cube/reconstruct.py), with the RGB camera's render of the same scene on the same grid; split **by
physical sample** (datasets/make.py: no pixel of a test sample is in a training scene). Scenes are
generated, scored and dropped one at a time, so disk and memory stay bounded. Four fibres x four
dyes (the paper's recognition set); the classes are the four *fibres* (the material decides the
bin; the dye is a nuisance), as in the shipped spectral model.

The sample pool and its split are those of `spectralgrasp dataset make --seed SEED` (the same
`plan_dataset` draw); only its test samples are scored, in new scenes. The shipped model never saw
them: it was trained on another draw (seed 1, perception/default_model/README.md), and the
baselines trained here use only this pool's training samples. Classifiers (nothing tuned on the test split):

* hsi: `--model DIR` (a spectral model folder), or by default the shipped model for the cube's
  band count (MNF + 1-D CNN, perception/default_model), or `--gaussian`: the Gaussian
  baseline (PCA 20 + QDA, perception/baselines.py) trained here on the training scenes;
* rgb: the Gaussian baseline on the RGB render's log channels (an RGB pixel classifier trained
  on the same training scenes). YOLO11 (the paper's RGB detector) is AGPL-3.0 with no weights
  here: not a dependency; `studies/yolo_rgb_baseline.py` trains it from scratch on RGB renders of
  this plan's training samples from a separate environment and scores it the same way (match).

The same pipeline (perception/pipeline.py: segmentation, classification, objects, suction points)
runs on both; the RGB picture is passed as a 3-band "cube" (B, G, R at 460, 550, 640 nm).

Scores per layout (discrete, cluttered) and per input (hsi, rgb):

* pixel: OA, AA, Cohen's kappa and the confusion over every valid pixel whose top-most piece is a
  test sample (segmentation plays no part); `oa_ci95` by a bootstrap over *pieces* (pixels of one
  piece are not independent);
* segmentation: objects matched one-to-one to ground-truth pieces at IoU >= 0.5 (visible masks);
  instance precision / recall, mean IoU of the matches; pieces with under MIN_VISIBLE_MM2 visible
  are not counted (a sliver under a heap is neither detectable nor pickable; counted in `n_tiny`);
* object: label accuracy over matched pieces (an abstention counts as wrong), with n; also the
  end-to-end rate (correct / all counted pieces) and the abstain rate;
* suction: over matched objects with a point, `valid_rate` = share whose whole cup footprint
  (30 mm disk) lies on that piece's visible top surface in the ground truth.

    uv run spectralgrasp experiment recognition --json out/recognition.json [--model DIR] [--quick]
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path
from typing import Any

import numpy as np

from spectralgrasp.experiments.result import ExperimentResult
from spectralgrasp.experiments.textile_separability import interior_pixels
from spectralgrasp.perception.modeldir import ModelDir
from spectralgrasp.util_io import atomic_path, write_json

MIN_VISIBLE_MM2 = 100.0  # assumed: under ~1 cm^2 visible a piece is neither detectable nor pickable
PIXELS_PER_TRAIN_PIECE = 600  # seeded subsample per training piece (bounds memory; ~100 k pixels)
RGB_WAVELENGTH_NM = np.array([460.0, 550.0, 640.0])  # B, G, R as a 3-band "cube"
HUMANS_PAPER = 0.66  # paper, "Textile Recognition Experiment": four trained participants
BOOTSTRAP = 1000


@dataclasses.dataclass(frozen=True)
class Setup:
    train_scenes: dict[str, int]  # per layout
    test_scenes: dict[str, int]  # per layout (>= 200 test pieces each in the full run)
    quick: bool
    seed: int = 0
    difficulty: str = "realistic"
    n_pieces: dict[str, int] | None = None  # None: the scene generator's defaults (16 / 20)


# 13 x 16 = 208 discrete and 11 x 20 = 220 cluttered test pieces (a few fall under MIN_VISIBLE_MM2).
FULL = Setup(train_scenes={"discrete": 3, "cluttered": 3}, test_scenes={"discrete": 13, "cluttered": 11}, quick=False)
QUICK = Setup(
    train_scenes={"discrete": 1, "cluttered": 1},
    test_scenes={"discrete": 1, "cluttered": 1},
    quick=True,
    n_pieces={"discrete": 16, "cluttered": 16},
)
LAYOUTS = ("discrete", "cluttered")
INPUTS = ("hsi", "rgb")


def make_plan(setup: Setup):
    """A dataset plan with the setup's scenes: train scenes first, then test, per layout; samples
    and their split exactly as `dataset make --seed setup.seed` draws them."""
    from spectralgrasp.datasets.make import DatasetPlan, plan_dataset

    base = plan_dataset(1, setup.seed, "mixed", setup.difficulty)
    splits, seeds, layouts = [], [], []
    rng = np.random.SeedSequence([setup.seed, 3])
    for split, counts in (("train", setup.train_scenes), ("test", setup.test_scenes)):
        for lay in LAYOUTS:
            for _ in range(counts.get(lay, 0)):
                splits.append(split)
                layouts.append(lay)
    seeds = [int(s) for s in rng.generate_state(len(splits), dtype=np.uint32)]
    return DatasetPlan(base.samples, base.sample_split, splits, seeds, layouts)


def rgb_cube(rgb: np.ndarray, cube: Any) -> Any:
    """The RGB render as a 3-band cube on the same grid (channels B, G, R: increasing wavelength)."""
    from spectralgrasp.cube.cubefile import Cube

    refl = (rgb[..., ::-1].astype(np.float32) + 0.5) / 256.0
    return Cube(np.ascontiguousarray(refl), cube.x_mm, cube.y_mm, RGB_WAVELENGTH_NM.copy(), cube.valid.copy())


# --- scoring ---------------------------------------------------------------------------------------


def match(labels: np.ndarray, gt_instance: np.ndarray, counted: np.ndarray) -> list[tuple[int, int, float]]:
    """One-to-one (object id, gt instance, IoU) pairs with IoU >= 0.5 among the `counted` pieces
    (IoU > 0.5 is one-to-one by itself; the greedy pass by IoU keeps ties at 0.5 one-to-one)."""
    pairs = []
    obj = labels > 0
    inst = np.where(gt_instance >= 0, gt_instance, -1)
    # joint histogram of (object, instance) over the pixels
    o = labels[obj].astype(np.int64)
    g = inst[obj].astype(np.int64)
    n_o, n_g = int(labels.max()) + 1, int(max(gt_instance.max(), 0)) + 2
    joint = np.bincount(o * n_g + (g + 1), minlength=n_o * n_g).reshape(n_o, n_g)
    area_o = np.bincount(labels.ravel(), minlength=n_o)
    area_g = np.bincount((inst + 1).ravel(), minlength=n_g)
    cand = []
    for oi, gi in zip(*np.nonzero(joint[1:, 1:])):
        oid, gid = oi + 1, gi  # gi indexes instance gi (column gi + 1)
        inter = joint[oid, gi + 1]
        union = area_o[oid] + area_g[gi + 1] - inter
        iou = inter / max(union, 1)
        if iou >= 0.5 and counted[gid]:
            cand.append((float(iou), int(oid), int(gid)))
    used_o, used_g = set(), set()
    for iou, oid, gid in sorted(cand, reverse=True):
        if oid not in used_o and gid not in used_g:
            used_o.add(oid)
            used_g.add(gid)
            pairs.append((oid, gid, iou))
    return pairs


def pixel_scores(conf: np.ndarray, piece_correct: np.ndarray, piece_total: np.ndarray, seed: int) -> dict[str, Any]:
    n = conf.sum()
    oa = float(np.trace(conf) / max(n, 1))
    rows = conf.sum(1)
    present = rows > 0
    aa = float(np.mean(np.diag(conf)[present] / rows[present])) if present.any() else float("nan")
    pe = float((conf.sum(0) * rows).sum() / max(n, 1) ** 2)
    kappa = (oa - pe) / (1 - pe) if pe < 1 else float("nan")
    rng = np.random.default_rng(seed)
    k = piece_total.size
    if k:
        idx = rng.integers(0, k, (BOOTSTRAP, k))
        boots = piece_correct[idx].sum(1) / np.maximum(piece_total[idx].sum(1), 1)
        ci = [float(np.quantile(boots, 0.025)), float(np.quantile(boots, 0.975))]
    else:
        ci = [float("nan"), float("nan")]
    return {
        "oa": oa,
        "aa": aa,
        "kappa": float(kappa),
        "oa_ci95": ci,
        "n_pixels": int(n),
        "n_pieces": int(k),
        "confusion": conf.tolist(),
    }


class _Tally:
    """Running counts of one (layout, input)."""

    def __init__(self, n_classes: int):
        self.conf = np.zeros((n_classes, n_classes), np.int64)
        self.piece_correct: list[int] = []
        self.piece_total: list[int] = []
        self.n_gt = self.n_tiny = self.n_objects = self.n_matched = 0
        self.ious: list[float] = []
        self.correct = self.abstained = self.correct_forced = 0
        self.errors: list[dict[str, Any]] = []  # matched pieces not labelled right: what and where
        self.with_point = self.valid_point = 0
        self.no_point_reasons: dict[str, int] = {}
        self.times: list[dict[str, float]] = []

    def result(self, seed: int) -> dict[str, Any]:
        m = max(self.n_matched, 1)
        return {
            "pixel": pixel_scores(self.conf, np.array(self.piece_correct), np.array(self.piece_total), seed),
            "segmentation": {
                "instance_precision": self.n_matched / max(self.n_objects, 1),
                "instance_recall": self.n_matched / max(self.n_gt, 1),
                "mean_iou": float(np.mean(self.ious)) if self.ious else 0.0,
                "n_pieces": self.n_gt,
                "n_objects": self.n_objects,
                "n_tiny_pieces": self.n_tiny,
            },
            "object": {
                "accuracy": self.correct / m,
                "n": self.n_matched,
                "abstain_rate": self.abstained / m,
                "accuracy_of_labelled": self.correct / max(self.n_matched - self.abstained, 1),
                "accuracy_without_abstain": self.correct_forced / m,
                "end_to_end": self.correct / max(self.n_gt, 1),
                "errors": self.errors,
            },
            "suction": {
                "valid_rate": self.valid_point / max(self.with_point, 1),
                "n": self.with_point,
                "point_rate": self.with_point / m,
                "no_point_reasons": self.no_point_reasons,
            },
            "perceive_median_s": float(np.median([t["total_s"] for t in self.times])) if self.times else None,
        }


def target_lut(names: tuple[str, ...]) -> np.ndarray:
    """materials.CLASS_NAMES index -> index into `names` (fibre names, or fibre/dye names); -1 if absent."""
    from spectralgrasp.world import materials

    lut = np.full(len(materials.CLASS_NAMES) + 1, -1, np.int64)  # the extra last entry serves class -1 (table)
    for c, full in enumerate(materials.CLASS_NAMES):
        for k, n in enumerate(names):
            if n == full or ("/" not in n and n == full.split("/")[0]):
                lut[c] = k
    return lut


def score_scene(
    t: _Tally,
    perception,
    probs_gt,
    gt,
    valid: np.ndarray,
    grid,
    lut: np.ndarray,
    cup_diameter_mm: float,
    test_instances: np.ndarray,
    scene_seed: int = 0,
) -> None:
    """Add one scene's figures to the tally. `probs_gt`: pixel probabilities over the ground-truth
    pieces' pixels (for the pixel scores); `test_instances`: bool per instance (a test sample)."""
    from spectralgrasp.perception.suction import footprint_on

    inst = gt.instance_id
    # pixel level: every valid pixel whose top piece is a test sample
    pix = (inst >= 0) & valid & probs_gt.mask
    pix &= test_instances[np.maximum(inst, 0)]
    pred = probs_gt.label_image()
    true_k = lut[gt.class_id[pix]]
    pk = pred[pix]
    ok = true_k >= 0
    np.add.at(t.conf, (true_k[ok], pk[ok]), 1)
    for i in np.unique(inst[pix]):
        sel = inst[pix] == i
        t.piece_correct.append(int((true_k[sel] == pk[sel]).sum()))
        t.piece_total.append(int(sel.sum()))
    # objects
    px_area = grid.pixel_area_mm2
    area = (
        np.bincount(np.maximum(inst, 0).ravel(), weights=(inst >= 0).ravel(), minlength=test_instances.size) * px_area
    )
    counted = test_instances & (area >= MIN_VISIBLE_MM2)
    t.n_tiny += int((test_instances & (area > 0) & (area < MIN_VISIBLE_MM2)).sum())
    t.n_gt += int(counted.sum())
    t.n_objects += len(perception.objects)
    by_id = {o.object_id: o for o in perception.objects}
    names = perception.class_labels
    for oid, gid, iou in match(perception.labels, inst, counted):
        o = by_id[oid]
        t.n_matched += 1
        t.ious.append(iou)
        true_name = names[lut[int(gt.instance_class[gid])]]
        guess = max(o.class_scores, key=o.class_scores.get) if o.class_scores else None
        t.correct_forced += guess == true_name
        if o.label is None:
            t.abstained += 1
        elif o.label == true_name:
            t.correct += 1
        if o.label != true_name:
            t.errors.append(
                {
                    "scene_seed": scene_seed,
                    "sample": gt.instance_sample[gid],
                    "true": true_name,
                    "label": o.label,
                    "best_guess": guess,
                    "confidence": round(o.confidence, 3),
                    "iou": round(iou, 3),
                    "covered": o.covered,
                }
            )
        if o.suction:
            t.with_point += 1
            t.valid_point += footprint_on(inst == gid, o.suction[0].xy_mm, grid, cup_diameter_mm)
        else:
            key = o.reason.split(":")[-1].split("(")[0].strip() or "none"
            t.no_point_reasons[key] = t.no_point_reasons.get(key, 0) + 1
    t.times.append(dict(perception.timings_s))


# --- the run -------------------------------------------------------------------------------------------


def _fit_gaussian(x: np.ndarray, y: np.ndarray, names, wl, rgb: bool):
    from spectralgrasp.perception.baselines import GaussianPixelClassifier

    clf = GaussianPixelClassifier(n_components=None if rgb else 20, log_input=rgb)
    return clf.fit(x, y, names, wavelength_nm=wl)


def _hsi_classifier(model: Path | ModelDir | None, gaussian: bool, n_bands: int):
    """(classifier or None for 'train the Gaussian baseline', description)."""
    if gaussian:
        return None, "Gaussian baseline: PCA 20 + QDA on cube spectra (perception/baselines.py)"
    if model is None:
        from spectralgrasp.errors import FieldError
        from spectralgrasp.perception.classify import load_classifier

        try:
            return load_classifier(
                None, n_bands=n_bands
            ), f"shipped default model for {n_bands}-band cubes (MNF + 1-D CNN)"
        except FieldError:
            return None, f"Gaussian baseline (no shipped model for {n_bands}-band cubes): PCA 20 + QDA on cube spectra"
    from spectralgrasp.perception.model_io import load_model

    return load_model(model), f"spectral model from {model}"


def run(
    json_path: Path,
    quick: bool = False,
    model_dir: Path | ModelDir | None = None,
    save_models: Path | None = None,
    setup: Setup | None = None,
    progress=None,
    gaussian: bool = False,
) -> ExperimentResult:
    """Run the experiment; write the JSON at `json_path` and a PNG beside it; return the JSON.
    `progress(str)` is told about every scene."""
    say = progress or (lambda msg: None)
    from spectralgrasp.datasets.make import generate_scene
    from spectralgrasp.perception.objects import Grid
    from spectralgrasp.perception.pipeline import PerceptionConfig, perceive
    from spectralgrasp.world import materials
    from spectralgrasp.world.scenes import SceneConfig

    setup = setup or (QUICK if quick else FULL)
    t_start = time.perf_counter()
    plan = make_plan(setup)
    names = tuple(dict.fromkeys(materials.CLASS_NAMES[s.class_id].split("/")[0] for s in plan.samples.values()))
    n_pieces = setup.n_pieces or {}
    config = SceneConfig(
        **({"n_pieces_discrete": n_pieces["discrete"], "n_pieces_cluttered": n_pieces["cluttered"]} if n_pieces else {})
    )
    pcfg = PerceptionConfig()
    references = None
    scenes_log = []
    # 1. training pixels (training scenes only)
    xs: dict[str, list] = {"hsi": [], "rgb": []}
    ys: list = []
    wl = None
    order = list(range(len(plan.scene_seeds)))
    for i in [k for k in order if plan.scene_splits[k] == "train"]:
        t0 = time.perf_counter()
        rec, references = generate_scene(plan, i, quick=setup.quick, rgb=True, config=config, references=references)
        r, c = interior_pixels(
            rec.ground_truth, rec.cube.valid, np.random.default_rng([rec.seed, 7]), PIXELS_PER_TRAIN_PIECE
        )
        wl = rec.cube.wavelength_nm
        xs["hsi"].append(rec.cube.reflectance[r, c].astype(np.float32))
        xs["rgb"].append(rgb_cube(rec.rgb, rec.cube).reflectance[r, c])
        ys.append(rec.ground_truth.class_id[r, c].astype(np.int64))
        scenes_log.append(
            {
                "split": "train",
                "layout": rec.layout,
                "seed": rec.seed,
                "pieces": len(rec.scene.pieces),
                "seconds": round(time.perf_counter() - t0, 1),
            }
        )
        say(f"train scene {len(scenes_log)} ({rec.layout}): {scenes_log[-1]['seconds']} s")
        del rec
    hsi, hsi_kind = _hsi_classifier(model_dir, gaussian, int(wl.size))
    if hsi is not None:
        names = tuple(hsi.labels)  # score in the model's classes (fibres, or fibre/dye)
    lut = target_lut(names)
    if (lut[:-1] < 0).all():
        from spectralgrasp.errors import FieldError

        raise FieldError(
            str(model_dir),
            "labels",
            f"none of the model's classes {names} is a textile of the scenes",
            "use a model trained on the textile classes (fibre or fibre/dye names)",
        )
    y = lut[np.concatenate(ys)]
    keep = y >= 0
    t0 = time.perf_counter()
    if hsi is None:
        hsi = _fit_gaussian(np.concatenate(xs["hsi"])[keep], y[keep], names, wl, rgb=False)
    rgb = _fit_gaussian(np.concatenate(xs["rgb"])[keep], y[keep], names, RGB_WAVELENGTH_NM, rgb=True)
    train_s = time.perf_counter() - t0
    if save_models is not None:
        from spectralgrasp.perception.baselines import GaussianPixelClassifier
        from spectralgrasp.perception.model_io import save_baseline

        if isinstance(hsi, GaussianPixelClassifier):
            save_baseline(Path(save_models) / "hsi", hsi, "cube")
        save_baseline(Path(save_models) / "rgb", rgb, "rgb")
    del xs
    # 2. test scenes, one at a time
    tallies = {lay: {inp: _Tally(len(names)) for inp in INPUTS} for lay in LAYOUTS}
    examples: dict[str, Any] = {}
    for i in [k for k in order if plan.scene_splits[k] == "test"]:
        t0 = time.perf_counter()
        rec, references = generate_scene(plan, i, quick=setup.quick, rgb=True, config=config, references=references)
        gt = rec.ground_truth
        test_inst = np.array([plan.sample_split[s] == "test" for s in gt.instance_sample] + [False])[:-1]
        grid = Grid.of(rec.cube)
        for inp, cube, clf in (("hsi", rec.cube, hsi), ("rgb", rgb_cube(rec.rgb, rec.cube), rgb)):
            p = perceive(cube, clf, None, pcfg)
            probs_gt = clf.predict_proba(cube, gt.instance_id >= 0)
            score_scene(
                tallies[rec.layout][inp],
                p,
                probs_gt,
                gt,
                cube.valid,
                grid,
                lut,
                pcfg.suction.cup_diameter_mm,
                test_inst,
                rec.seed,
            )
            if (rec.layout, inp) not in examples:
                from spectralgrasp.cube.cubefile import pseudo_rgb

                bg = pseudo_rgb(rec.cube) if inp == "hsi" else rec.rgb
                from spectralgrasp.perception.pipeline import overlay

                examples[(rec.layout, inp)] = overlay(p, bg)
        scenes_log.append(
            {
                "split": "test",
                "layout": rec.layout,
                "seed": rec.seed,
                "pieces": len(rec.scene.pieces),
                "seconds": round(time.perf_counter() - t0, 1),
            }
        )
        say(f"test scene {len(scenes_log)} ({rec.layout}): {scenes_log[-1]['seconds']} s")
        del rec, gt
    results: dict[str, Any] = {lay: {inp: tallies[lay][inp].result(setup.seed) for inp in INPUTS} for lay in LAYOUTS}
    json_path = Path(json_path)
    summary = {
        f"{lay}_{inp}_{k}": round(v, 4)
        for lay in LAYOUTS
        for inp in INPUTS
        for k, v in (
            ("pixel_oa", results[lay][inp]["pixel"]["oa"]),
            ("object_accuracy", results[lay][inp]["object"]["accuracy"]),
            ("object_accuracy_without_abstain", results[lay][inp]["object"]["accuracy_without_abstain"]),
            ("suction_valid_rate", results[lay][inp]["suction"]["valid_rate"]),
        )
    }
    summary.update({f"{lay}_object_n": results[lay]["hsi"]["object"]["n"] for lay in LAYOUTS})
    out = {
        **results,
        "humans_paper": HUMANS_PAPER,
        "summary": summary,
        "classes": list(names),
        "method": {
            "hsi": hsi_kind,
            "rgb": "Gaussian baseline: QDA on log RGB of the RGB render (same split)",
            "segmentation": "default spectral segmenter (perception/segment.py), same on both inputs",
            "suction": f"clearance method, {pcfg.suction.cup_diameter_mm:g} mm cup; valid = whole footprint "
            "on the matched piece's visible top surface (ground truth)",
            "matching": "IoU >= 0.5, one to one",
            "min_visible_mm2": MIN_VISIBLE_MM2,
            "pixel_ci": f"bootstrap over pieces ({BOOTSTRAP} resamples)",
        },
        "setup": dataclasses.asdict(setup),
        "scenes": scenes_log,
        "train_s": round(train_s, 1),
        "bands": int(wl.size) if wl is not None else None,
        "seconds": round(time.perf_counter() - t_start, 1),
        "command": "uv run spectralgrasp experiment recognition --json "
        + str(json_path)
        + (f" --model {model_dir}" if model_dir else "")
        + (" --quick" if setup.quick else ""),
        "split": "samples and split of `spectralgrasp dataset make --seed %d` (by physical sample); test scenes "
        "hold test samples only" % setup.seed,
    }
    write_json(json_path, out)
    _picture(json_path.with_suffix(".png"), out, examples)
    return ExperimentResult("recognition", out, json_path)


def _picture(path: Path, out: dict[str, Any], examples: dict) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 4, figsize=(16, 8))
    names = [n.replace("/", "\n") for n in out["classes"]]
    for r, lay in enumerate(LAYOUTS):
        for c, inp in enumerate(INPUTS):
            ax = axes[r, c]
            conf = np.array(out[lay][inp]["pixel"]["confusion"], float)
            conf /= np.maximum(conf.sum(1, keepdims=True), 1)
            ax.imshow(conf, vmin=0, vmax=1, cmap="Blues")
            ax.set_xticks(range(len(names)), names, fontsize=5)
            ax.set_yticks(range(len(names)), names, fontsize=5)
            res = out[lay][inp]
            ax.set_title(
                f"{lay} {inp}: pixel OA {res['pixel']['oa']:.3f}, object {res['object']['accuracy']:.3f}", fontsize=9
            )
        for c, inp in enumerate(INPUTS):
            ax = axes[r, 2 + c]
            if (lay, inp) in examples:
                ax.imshow(examples[(lay, inp)])
            ax.set_title(f"{lay} {inp}: example test scene", fontsize=9)
            ax.axis("off")
    fig.subplots_adjust(left=0.05, right=0.99, top=0.95, bottom=0.05, wspace=0.35, hspace=0.25)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=80)
    plt.close(fig)


__all__ = ["run", "make_plan", "match", "pixel_scores", "rgb_cube", "Setup", "FULL", "QUICK"]
